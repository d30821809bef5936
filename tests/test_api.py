"""The public Python API (``import ecpid``): the documented example, checked against the
``results.json`` that the library and the ``ecpid run`` command write for the same run."""

import json

import numpy as np
import pytest

import ecpid
from ecpid.__main__ import main

CONTROLLERS = ["pid", "ecpidunn_ref"]
TRACES = ("setpoint", "measured", "error", "command", "applied", "internals")


@pytest.fixture(scope="module")
def example():
    """Exactly the example of the documentation."""
    sc = ecpid.load_scenario("pan_tilt_step", overrides={"duration": 4.0}, overlays=[])
    res = ecpid.run(sc, controllers=["pid", "ecpidunn_ref"], seed=0, recording=None)
    return sc, res


def _without_timing(document: dict) -> dict:
    return {name: {k: v for k, v in run.items() if k != "wall_time_s"}
            for name, run in document["controllers"].items()}


def test_the_example_gives_typed_results(example):
    sc, res = example
    assert isinstance(sc, ecpid.Scenario) and isinstance(res, ecpid.ScenarioResult)
    assert sc.duration == 4.0 and sc.n_control_steps == 400 and res.seed == 0
    assert list(res.runs) == CONTROLLERS
    run = res.runs["pid"]
    assert isinstance(run, ecpid.ControllerRun) and isinstance(run.loops["pan"], ecpid.LoopTrace)
    overshoot = res.metrics["pid"]["pan"]["overshoot_pct"]
    assert isinstance(overshoot, float) and overshoot > 0.0  # the step overshoots within 4 s
    error = res.runs["pid"].loops["pan"].error
    assert isinstance(error, np.ndarray) and error.dtype == np.float64
    assert error.shape == (sc.n_control_steps,) and np.isfinite(error).all()
    np.testing.assert_array_equal(run.time, np.arange(sc.n_control_steps) * sc.physics.control_period)
    np.testing.assert_array_equal(error, run.loops["pan"].setpoint - run.loops["pan"].measured)


def test_the_numbers_are_those_of_results_json_from_the_library_and_the_command(example, tmp_path):
    sc, res = example
    ecpid.run(sc, controllers=["pid", "ecpidunn_ref"], seed=0, out=tmp_path / "api")
    assert main(["run", "pan_tilt_step", "--duration", "4", "--seed", "0", "--controllers", "pid,ecpidunn_ref",
                 "--out", str(tmp_path / "cli"), "--no-record"]) == 0
    api = json.loads((tmp_path / "api" / "pan_tilt_step" / "results.json").read_text())
    cli = json.loads((tmp_path / "cli" / "pan_tilt_step" / "results.json").read_text())
    assert not (tmp_path / "cli" / "pan_tilt_step" / "recording.rrd").exists()
    for doc in (api, cli):
        assert doc["scenario"] == "pan_tilt_step" and doc["seed"] == 0 and list(doc["controllers"]) == CONTROLLERS
        assert doc["controllers"]["pid"]["loops"]["pan"]["overshoot_pct"] == res.metrics["pid"]["pan"]["overshoot_pct"]
        for name in CONTROLLERS:
            for loop, metrics in res.metrics[name].items():
                assert doc["controllers"][name]["loops"][loop] == {
                    k: (None if v is None or v != v else v) for k, v in metrics.items()}
    assert _without_timing(api) == _without_timing(cli) == _without_timing(res.to_dict())
    assert sorted(cli["overrides"]) == sorted(api["overrides"]) == ["duration=4.0", "seed=0"]


def test_two_runs_with_the_same_seed_give_bit_identical_traces(example):
    sc, res = example
    again = ecpid.run(sc, controllers=["pid", "ecpidunn_ref"], seed=0, recording=None)
    for name in CONTROLLERS:
        for loop in sc.loops:
            for field in TRACES:
                a, b = getattr(res.runs[name].loops[loop], field), getattr(again.runs[name].loops[loop], field)
                assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), (name, loop, field)
    assert again.metrics == res.metrics


def test_the_package_exports(example):
    assert ecpid.run is ecpid.experiment.runner.run_scenario
    assert callable(ecpid.sweep) and callable(ecpid.load_scenario)
    assert isinstance(ecpid.__version__, str) and ecpid.__version__
    with pytest.raises(ecpid.ConfigError, match="controllers: unknown controller 'pdi'"):
        ecpid.run(example[0], controllers=["pdi"])
    with pytest.raises(ecpid.ConfigError, match="unknown scenario"):
        ecpid.load_scenario("no_such_scenario")
