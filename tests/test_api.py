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


SHORT = {"duration": 0.2}


@pytest.mark.parametrize("call, argument, said", [
    (lambda: ecpid.run(None), "scenario", "must be a Scenario (ecpid.load_scenario), a shipped name"),
    (lambda: ecpid.run(ecpid.load_scenario("pan_tilt_step", SHORT), "pid"), "controllers",
     "must be a list of controller names (got 'pid'; give ['pid'])"),
    (lambda: ecpid.sweep(ecpid.load_scenario("pan_tilt_step"), jobs=1), "scenario",
     "must be a shipped scenario's name or a file path (got Scenario"),
    (lambda: ecpid.sweep("pan_tilt_step", seeds=3, jobs=1), "seeds", "range(3) for seeds 0..2"),
    (lambda: ecpid.sweep("pan_tilt_step", seeds=[0, 1.5], jobs=1), "seeds",
     "must hold integers in [0, 2**63) (got 1.5)"),
    (lambda: ecpid.sweep("pan_tilt_step", seeds=[True], jobs=1), "seeds", "must hold integers"),
    (lambda: ecpid.sweep("pan_tilt_step", seeds=[2, 2], jobs=1), "seeds", "repeats a seed (2)"),
    (lambda: ecpid.sweep("pan_tilt_step", grid={"duration": 1.0}, jobs=1), "grid", "must be a list of values"),
    (lambda: ecpid.sweep("pan_tilt_step", grid=["duration=1,2"], jobs=1), "grid", "must be a mapping"),
    (lambda: ecpid.sweep("pan_tilt_step", controllers="pid", jobs=1), "controllers", "must be a list"),
    (lambda: ecpid.sweep("pan_tilt_step", limit=-1, jobs=1), "limit", "must be a positive integer"),
    (lambda: ecpid.tune("pan_tilt_step", "pid", params="pan.kp", trials=1), "params", "must be a list"),
    (lambda: ecpid.load_scenario("pan_tilt_step", overlays="tuned.toml"), "overlays", "must be a list of files"),
    (lambda: ecpid.make_dm_env("pan_tilt_step", seed=-1), "seed", "must be an integer in [0, 2**63)"),
    (lambda: ecpid.run(ecpid.load_scenario("pan_tilt_step", SHORT), ["pid"], frame_rate=-5.0), "frame_rate",
     "must be > 0"),
    (lambda: ecpid.run(ecpid.load_scenario("pan_tilt_step", SHORT), ["pid"], recording="r.rrd",
                       recording_options={"bogus": 1}), "recording_options", "unknown option 'bogus'; allowed: "),
])
def test_a_misused_argument_is_a_config_error_naming_it(tmp_path, monkeypatch, call, argument, said):
    """Each was an AttributeError, TypeError or a string taken character by character."""
    monkeypatch.chdir(tmp_path)  # anything written goes here (nothing should be)
    with pytest.raises(ecpid.ConfigError) as raised:
        call()
    assert raised.value.argument == argument and said in raised.value.message, str(raised.value)


def test_numpy_numbers_are_numbers_to_the_api(tmp_path):
    """np.float64, np.int64 and arrays were written as repr() ('np.float64(1.0)') or refused."""
    sc = ecpid.load_scenario("pan_tilt_step", {"duration": np.float64(0.2), "seed": np.int64(3)})
    assert (sc.duration, sc.seed) == (0.2, 3)
    assert ecpid.run(sc, ["pid"], seed=np.int64(1)).seed == 1
    with pytest.raises(ecpid.ConfigError) as raised:  # not finite: said of its key
        ecpid.load_scenario("pan_tilt_step", {"duration": float("nan")})
    assert str(raised.value) == "duration: must be finite (got nan)"
    result = ecpid.sweep("pan_tilt_step", grid={"loops.pan.gains.kp": np.linspace(1.0, 2.0, 2)}, seeds=[0],
                         controllers=["pid"], overrides=SHORT, jobs=1, out=tmp_path)
    assert [row["loops.pan.gains.kp"] for row in result.rows] == [1.0, 2.0]


def test_a_command_that_is_no_number_ends_that_run_saying_so(tmp_path, monkeypatch):
    """numpy took "1.0" and True as 1.0; an array was numpy's 'setting an array element'."""
    (tmp_path / "odd.py").write_text(
        "class Text:\n    def __init__(self, *, dt): pass\n    def update(self, s, m): return '1.0'\n"
        "    def reset(self): pass\nclass Flag(Text):\n    def update(self, s, m): return True\n"
        "class Numpy(Text):\n    def update(self, s, m):\n        import numpy\n        return numpy.float64(1.0)\n")
    (tmp_path / "odd.toml").write_text('extends = "pan_tilt_step"\nduration = 0.2\n[controllers.text]\n'
                                       'kind = "odd:Text"\n[controllers.flag]\nkind = "odd:Flag"\n'
                                       '[controllers.numpy]\nkind = "odd:Numpy"\n')
    runs = ecpid.run(ecpid.load_scenario(tmp_path / "odd.toml"), ["text", "flag", "numpy"]).runs
    assert runs["text"].reason == "loop 'pan': controller update raised TypeError: returned str '1.0'; a command is a float"
    assert runs["flag"].diverged and "returned bool True" in runs["flag"].reason
    assert not runs["numpy"].diverged  # numpy's numbers are numbers
