"""The evidence of ``ecpid reproduce``: records read from runs, their cells and summaries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecpid.analysis.summary import summarize
from ecpid.sim.results import ControllerRun, ScenarioResult
from ecpid.experiment.runner import run_scenario
from ecpid.studies.reproduce.evidence import Record, Sweep, cell, combined_rms, grid_cell


def _run(name="c", diverged=False, metrics=None, segments=None):
    return ControllerRun(name, np.zeros(0), {}, diverged=diverged, diverged_at=0.5 if diverged else None,
                         reason="output not finite" if diverged else None, metrics=metrics or {},
                         segments=segments or {})


def test_a_record_takes_the_first_steps_metrics_not_the_worst():
    first = {"start": 0.0, "end": 5.0, "y0": 0.0, "target": 1.0,
             "rise_time": 1.0, "settling_time": math.nan, "overshoot_pct": 2.0}
    later = {**first, "start": 5.0, "rise_time": 3.0, "settling_time": 4.0, "overshoot_pct": 9.0}
    worst = {"rise_time": 3.0, "settling_time": None, "overshoot_pct": 9.0, "peak": 1.1, "rms_error": 0.2}
    record = Record.of("s", "mujoco", _run(metrics={"yaw": worst}, segments={"yaw": [first, later]}),
                       seed=4, values={"k": 1})
    assert record.get("yaw", "rise_time") == 1.0 and record.get("yaw", "overshoot_pct") == 2.0
    assert math.isnan(record.get("yaw", "settling_time"))  # never settled: NaN, not None
    assert record.get("yaw", "peak") == 1.1 and record.get("yaw", "rms_error") == 0.2
    assert (record.seed, record.controller, record.values) == (4, "c", {"k": 1})


def test_a_loop_without_a_step_has_no_step_metrics_and_a_diverged_run_none():
    tracking = Record.of("s", "ideal", _run(metrics={"pan": {"rms_error": 0.1, "rise_time": None}},
                                            segments={"pan": []}), seed=0)
    assert tracking.get("pan", "rise_time") is None and tracking.get("pan", "rms_error") == 0.1
    diverged = Record.of("s", "ideal", _run(diverged=True, metrics={"pan": {"rms_error": None}}), seed=0)
    assert diverged.diverged and diverged.metrics == {} and diverged.get("pan", "rms_error") is None
    failed = Record.failed("s", "ideal", "c", seed=2, error="not run")
    assert failed.error == "not run" and not failed.diverged and failed.metrics == {}


def test_a_stored_run_gives_the_same_record_as_the_run_in_memory(short_scenario):
    scenario = short_scenario(duration=0.6)
    result = run_scenario(scenario, ["pid", "ecpidunn_ref"])
    stored = ScenarioResult.from_dict(result.to_dict(), scenario)  # as a sweep reads its store
    assert any(math.isnan(v) for run in result.runs.values() for m in run.metrics.values()
               for v in m.values() if v is not None)  # the short run does not settle: NaN to null
    for name in result.runs:
        a = Record.of("s", "mujoco", result.runs[name], seed=result.seed)
        b = Record.of("s", "mujoco", stored.runs[name], seed=stored.seed)
        assert (a.diverged, a.seed) == (b.diverged, b.seed)
        assert a.metrics.keys() == b.metrics.keys() and a.metrics
        for loop in a.metrics:  # bit for bit, NaN where the metric does not exist
            assert a.metrics[loop].keys() == b.metrics[loop].keys()
            np.testing.assert_array_equal(list(a.metrics[loop].values()), list(b.metrics[loop].values()))


def test_sweep_summary_matches_summarize_over_the_same_values():
    records, rows = [], []
    for seed in range(7):
        for controller in ("a", "b"):
            diverged = controller == "b" and seed % 3 == 0
            settling = math.nan if seed == 2 else 1.0 + seed
            loops = {} if diverged else {"x": {"overshoot_pct": 0.5 * seed, "settling_time": settling,
                                               "rms_error": 0.1 * seed}}
            records.append(Record("s", "mujoco", controller, seed, diverged, None, None, loops))
            rows.append({"controller": controller, "error": None, "diverged": diverged,
                         **{f"x.{m}": (None if diverged else v) for m, v in
                            {"overshoot_pct": 0.5 * seed, "settling_time": settling,
                             "rms_error": 0.1 * seed}.items()}})
    records.append(Record.failed("s", "mujoco", "a", seed=9, error="boom"))
    rows.append({"controller": "a", "error": "boom", "diverged": None,
                 "x.overshoot_pct": None, "x.settling_time": None, "x.rms_error": None})
    records.append(Record("s", "ideal", "a", 0, True, 1.0, "r", {}))  # another plant: left out
    sweep = Sweep("n", "s", records, None, 0, 0, 0)
    assert sweep.summary("mujoco", ["x"]) == summarize(rows)


def test_combined_rms_is_the_rms_of_the_pointing_error_vector():
    pan, tilt = np.array([0.1, -0.2, 0.3]), np.array([0.05, 0.0, -0.1])
    rms = lambda x: float(np.sqrt(np.mean(x * x)))  # noqa: E731
    norm = np.sqrt(pan * pan + tilt * tilt)  # the error vector's length at each sample
    assert combined_rms(rms(pan), rms(tilt)) == pytest.approx(rms(norm))
    assert combined_rms(None, 0.1) is None


def test_cells_say_what_a_missing_number_means():
    assert cell(0.012345, "rad") == "0.0123 rad"
    assert cell(84.94, "%") == "84.9 %"
    assert cell(12.0) == "12"
    assert cell(math.nan, "s", "not settled") == "not settled"
    assert cell(None) == "n/a" and cell(math.inf) == "n/a"
    assert grid_cell(-math.inf, "s", "not settled") == "diverged"
    assert grid_cell(math.nan, "s", "not settled") == "not settled"
