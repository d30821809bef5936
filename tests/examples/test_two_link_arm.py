"""The shipped example: a user's MJCF robot and a user's controller, from outside ecpid."""

import math
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import ecpid
from ecpid.__main__ import main
from ecpid.analysis.metrics import tracking_metrics

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "two_link_arm" / "arm_step.toml"


@pytest.fixture(scope="module")
def result():
    return ecpid.run(ecpid.load_scenario(EXAMPLE))


def test_user_controller_runs_with_its_internal_signals(result):
    assert set(result.runs) == {"pid", "leadlag"}
    run = result.runs["leadlag"]
    assert not run.diverged and run.steps_done == result.scenario.n_control_steps
    trace = run.loops["shoulder"]
    assert trace.internal_names == ("lead", "integral")
    # The integral term is integral * sum(e) dt, what the class says it computes.
    assert trace.internals[-1, 1] == pytest.approx(60.0 * 0.01 * trace.error[:-1].sum() + 60.0 * 0.01 *
                                                   trace.error[-1], rel=1e-9)


def test_the_loops_measure_in_the_models_own_terms(result):
    shoulder = result.runs["pid"].loops["shoulder"]
    elbow = result.runs["pid"].loops["elbow"]
    # Both reach their steps (0.8 and 0.6 rad) within 2 %, through joint:shoulder and the
    # elbow's jointpos <sensor>.
    assert shoulder.measured[-1] == pytest.approx(0.8, abs=0.016)
    assert elbow.measured[-1] == pytest.approx(0.6, abs=0.012)
    # The motors' ctrlrange [-30, 30] N m are the loops' limits.
    assert shoulder.limits == (-30.0, 30.0)
    assert np.nanmax(np.abs(shoulder.applied)) <= 30.0


def test_cli_run_writes_results_traces_and_recording(tmp_path):
    assert main(["run", str(EXAMPLE), "--out", str(tmp_path), "--duration", "1"]) == 0
    folder = tmp_path / "arm_step"
    assert {p.name for p in folder.iterdir()} >= {"results.json", "traces.parquet", "recording.rrd"}
    table = pq.read_table(folder / "traces.parquet")
    assert set(table.column("controller").to_pylist()) == {"pid", "leadlag"}
    assert {"lead", "integral", "p", "i", "d"} <= set(table.column_names)


@pytest.mark.slow
def test_user_controller_in_a_sweep_with_worker_processes(tmp_path):
    result = ecpid.sweep(EXAMPLE, seeds=[0, 1], controllers=["leadlag"], overrides={"duration": 1.0},
                         jobs=2, out=tmp_path)
    assert result.failed == result.lost == 0 and result.computed == 2
    direct = ecpid.run(ecpid.load_scenario(EXAMPLE, overrides={"duration": 1.0}), ["leadlag"], seed=1)
    row = [r for r in result.rows if r["seed"] == 1][0]
    assert row["shoulder.rms_error"] == direct.metrics["leadlag"]["shoulder"]["rms_error"]


@pytest.mark.slow
def test_user_controller_in_a_tuning_study(tmp_path):
    result = ecpid.tune(EXAMPLE, "leadlag", trials=3, seeds=1, jobs=2, out=tmp_path,
                        overrides={"duration": 1.0}, params=["k", "integral"])
    assert set(result.best_params) == {"k", "integral"}
    assert result.entry["kind"] == "my_controllers:LeadLag" and result.entry["zero"] == 4.0
    assert result.tuned.value <= result.default.value


@pytest.mark.slow
def test_user_controller_and_model_on_ray(tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (extra 'ray' of ecpid)")
    options = dict(seeds=[0, 1], controllers=["leadlag"], overrides={"duration": 1.0})
    serial = ecpid.sweep(EXAMPLE, jobs=1, out=tmp_path / "serial", **options)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = ecpid.sweep(EXAMPLE, backend="ray", jobs=2, out=tmp_path / "ray", **options)
    finally:
        ray.shutdown()
    assert on_ray.failed == 0 and on_ray.rows == serial.rows


def test_the_example_is_a_repository_checked_with_plain_pytest(pytester):
    """A fresh copy of examples/two_link_arm/, as a user's clone: plain ``pytest`` there
    runs its tests/ and checks arm_step.toml's bounds as items (its pyproject.toml)."""
    shutil.copytree(EXAMPLE.parent, pytester.path, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("__pycache__", ".pytest_cache"))
    result = pytester.runpytest("-v", "-p", "no:hypothesispytest", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=6)
    result.stdout.fnmatch_lines_random(["arm_step.toml::pid PASSED*", "arm_step.toml::leadlag PASSED*",
                                        "tests/test_arm.py::test_the_lead_lag_pays_for_it_in_shoulder_overshoot PASSED*"])
