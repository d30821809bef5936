"""ecpid.sim.results: the result of a run, its ``results.json`` document and its table."""

import json
import math

import numpy as np
import pytest

from ecpid.resources import __version__, mujoco_version
from ecpid.sim import results as results_module
from ecpid.sim.results import ScenarioResult
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario


@pytest.fixture
def result(short_scenario):
    """A short pan-tilt step where one controller diverges and one never settles."""
    s = short_scenario(extra="[controllers.pid.loops.pan]\nkd = 1e308\n", overrides=["seed=5"])
    return run_scenario(s, ["pid", "pid_aw", "ecpidunn_ref"])


def test_the_document_holds_provenance_runs_and_metrics(result):
    doc = result.to_dict()
    assert set(doc) == {"scenario", "plant", "source", "overrides", "overlays", "seed", "ecpid_version",
                        "mujoco_version", "interrupted", "model_params", "controllers"}
    assert (doc["scenario"], doc["plant"], doc["seed"], doc["overrides"]) == ("pan_test", "mujoco", 5, ["seed=5"])
    assert doc["ecpid_version"] == __version__ and doc["mujoco_version"] == mujoco_version()
    assert list(doc["controllers"]) == ["pid", "pid_aw", "ecpidunn_ref"]
    pid, aw = doc["controllers"]["pid"], doc["controllers"]["pid_aw"]
    assert pid["diverged"] is True and "not finite" in pid["reason"]
    assert all(v is None for v in pid["loops"]["pan"].values()) and pid["segments"]["pan"] == []
    assert aw["diverged"] is False and aw["steps"] == result.scenario.n_control_steps
    assert aw["loops"]["pan"] == {k: None if v != v else v for k, v in result.metrics["pid_aw"]["pan"].items()}
    assert aw["loops"]["pan"]["settling_time"] is None  # NaN (never settled in 1 s) is null
    assert [seg["target"] for seg in aw["segments"]["pan"]] == [pytest.approx(0.4)]
    json.dumps(doc, allow_nan=False)  # plain JSON


def test_metrics_are_the_documents_numbers(result):
    assert result.metrics == {name: run.metrics for name, run in result.runs.items()}
    assert result.metrics["pid_aw"]["tilt"]["rms_error"] == result.to_dict()["controllers"]["pid_aw"]["loops"][
        "tilt"]["rms_error"]


def test_write_and_from_dict_round_trip(result, tmp_path):
    (tmp_path / "out").mkdir()
    path = tmp_path / "out" / "results.json"
    result.write(path)
    doc = json.loads(path.read_text())
    assert doc == result.to_dict() and path.read_text().endswith("\n")
    assert list(path.parent.iterdir()) == [path]  # no temporary file left behind
    back = ScenarioResult.from_dict(doc, result.scenario)
    assert back.to_dict() == doc
    assert (back.seed, back.interrupted, back.model_params) == (5, False, result.model_params)
    for name, run in result.runs.items():
        other = back.runs[name]
        assert (other.diverged, other.diverged_at, other.reason, other.steps_done) == \
            (run.diverged, run.diverged_at, run.reason, run.steps_done)
        for loop, metrics in run.metrics.items():
            for metric, value in metrics.items():
                mine = other.metrics[loop][metric]
                assert mine == value or (mine is None and (value is None or math.isnan(value))), metric
        assert other.loops == {} and len(other.time) == 0  # no traces


def test_trimmed_traces_stop_where_the_run_stopped(result):
    run = result.runs["pid"]
    assert 0 < run.steps_done < result.scenario.n_control_steps
    trace = run.trimmed("pan")
    for field in ("setpoint", "measured", "error", "command", "applied"):
        assert len(getattr(trace, field)) == run.steps_done
    assert trace.internals.shape == (run.steps_done, len(trace.internal_names))
    assert np.isnan(run.loops["pan"].measured[run.steps_done:]).all()  # never simulated


def test_trace_batches_are_bounded_and_make_the_same_table(result, monkeypatch):
    whole = result.traces()
    assert whole.num_rows == sum(r.steps_done * len(r.loops) for r in result.runs.values())
    monkeypatch.setattr(results_module, "TRACE_BATCH_ROWS", 7)
    batches = list(result.trace_batches())
    assert max(b.num_rows for b in batches) == 7
    assert len(batches) == sum(-(-r.steps_done // 7) * len(r.loops) for r in result.runs.values())
    sliced = result.traces()
    assert sliced.schema == whole.schema
    for name in whole.column_names:  # the same rows in the same order (NaN where pid diverged)
        np.testing.assert_array_equal(sliced.column(name).to_numpy(), whole.column(name).to_numpy(), err_msg=name)


def test_table_has_a_row_per_controller_and_loop_and_says_why_runs_diverged(result):
    lines = result.table().splitlines()
    assert lines[0].split("  ")[:1] == ["controller"]
    assert [c.strip() for c in lines[0].split("  ") if c.strip()] == [
        "controller", "loop", "rise_time (s)", "settling_time (s)", "overshoot_pct (%)", "rms_error (rad)",
        "control_rms (N m)", "diverged"]
    rows = [line.split() for line in lines[2:8]]
    assert [r[:2] for r in rows] == [[c, loop] for c in ("pid", "pid_aw", "ecpidunn_ref") for loop in ("pan", "tilt")]
    assert rows[0][2:7] == ["div"] * 5 and rows[0][7] == "at"  # diverged: no metrics
    assert rows[2][-1] == "no" and rows[2][3] == "never"  # pid_aw never settled
    assert lines[8].startswith("diverged pid: loop 'pan': controller output is not finite")
    assert lines[9] == ("never: did not reach 90 % of the step (rise_time) or stay within 2 % of it "
                        "(settling_time) before the run ended; div: the controller diverged, so the run "
                        "has no metrics")


def test_table_marks_what_does_not_apply_and_groups_loops_by_unit(short_scenario):
    s = short_scenario(overrides=['loops.tilt.setpoint={ type = "sinusoid", amplitude = 0.1, omega = 1.0 }'])
    table = run_scenario(s, ["pid"]).table().splitlines()
    tilt = table[3].split()
    assert tilt[:5] == ["pid", "tilt", "n/a", "n/a", "n/a"] and float(tilt[5]) > 0  # tracking: rms error
    assert table[-1].endswith("; n/a: no setpoint step in this loop, so step metrics do not apply")
    car = load_scenario("ackermann_step", ["duration=0.5"])
    headers = [line for line in run_scenario(car, ["pid"]).table().splitlines() if line.startswith("controller")]
    assert ["rms_error (m/s)" in h and "control_rms (N)" in h for h in headers] == [True, False]
    assert ["rms_error (rad)" in h and "control_rms (rad)" in h for h in headers] == [False, True]


def test_diverged_at_is_on_the_control_grid():
    # Paper-mode EC-PIDUNN diverges at step 57 of pan_tilt_step: 57 * 0.01 s is
    # 0.5700000000000001 in floating point, 0.57 on the control grid.
    result = run_scenario(load_scenario("pan_tilt_step", ["duration=1"]), ["ecpidunn"])
    run = result.runs["ecpidunn"]
    assert run.diverged and round(run.diverged_at / 0.01) == 57
    assert result.to_dict()["controllers"]["ecpidunn"]["diverged_at"] == 0.57
    assert json.dumps(result.to_dict()["controllers"]["ecpidunn"]["diverged_at"]) == "0.57"
    assert "at 0.57 s" in result.table()
