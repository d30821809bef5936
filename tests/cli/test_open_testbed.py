"""A researcher's own controller and robot through the command line: bad input is one
line and exit 2; outputs are written beside each other, never over each other."""

import json
import textwrap

import numpy as np
import pyarrow.parquet as pq
import pytest

CONTROLLER_MODULE = '''
class Gain:
    """u = k e: the smallest controller the contract allows."""
    def __init__(self, *, dt, k=1.0):
        if k > 1e6:
            raise ValueError("k is absurd")
        self.k = k
    def update(self, setpoint, measurement):
        return self.k * (setpoint - measurement)
    def reset(self):
        pass

class Broken:
    def __init__(self, *, dt):
        pass
    def update(self, setpoint, measurement):
        raise RuntimeError("my bug")
    def reset(self):
        pass

class NotAController:
    def __init__(self, *, dt):
        pass

class Integrating:
    """Keeps its state in the class, set up only by reset(): a run must reset it."""
    total = None
    def __init__(self, *, dt):
        self.dt = dt
    def update(self, setpoint, measurement):
        Integrating.total += (setpoint - measurement) * self.dt
        return 2.0 * (setpoint - measurement) + Integrating.total
    def reset(self):
        Integrating.total = 0.0

class LimitsRaise(Gain):
    def set_actuator_limits(self, low, high):
        raise RuntimeError("limits boom")

class ResetRaises(Gain):
    def reset(self):
        raise RuntimeError("reset boom")
'''


@pytest.fixture
def user_scenario(write_scenario, tmp_path):
    """The short pan-tilt step plus ``[controllers.mine]`` of ``kind``, beside mine.py."""
    (tmp_path / "mine.py").write_text(textwrap.dedent(CONTROLLER_MODULE))

    def write(kind="mine:Gain", options="k = 2.0"):
        return write_scenario(extra=f'\n[controllers.mine]\nkind = "{kind}"\n{options}\n')
    return write


@pytest.mark.parametrize("kind, options, expected", [
    ("nosuchmodule:Gain", "", "cannot import module 'nosuchmodule'"),
    ("mine:Gian", "", "module 'mine' has no class 'Gian' (did you mean 'Gain'?)"),
    ("mine:NotAController", "", "is not a controller: class NotAController has no update()"),
    ("mine:Gain", "kk = 2.0", "controllers.mine.kk: unknown option (did you mean 'k'?)"),
    ("mine:Gain", "k = 1e9", "Gain(...) raised ValueError: k is absurd"),
    ("mine", "", "unknown controller kind 'mine'"),
])
def test_bad_user_controller_is_one_line_and_exit_2(ecpid, user_scenario, kind, options, expected):
    path = user_scenario(kind, options)
    done = ecpid("run", str(path), "--out", "out", "--no-record")
    assert done.returncode == 2
    assert expected in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert "Traceback" not in done.stderr and not (path.parent / "cwd" / "out").exists()


@pytest.mark.parametrize("kind, expected", [
    ("mine:LimitsRaise", "controllers.mine: loop 'pan': set_actuator_limits() raised RuntimeError: limits boom"),
    ("mine:ResetRaises", "controllers.mine: loop 'pan': reset() raised RuntimeError: reset boom"),
])
def test_a_controller_that_raises_as_the_run_starts_is_one_line_and_exit_2(ecpid, user_scenario, kind, expected):
    """Told its limits and reset as the loop is built: its error was a bare traceback."""
    path = user_scenario(kind, "")
    done = ecpid("run", str(path), "--out", "out", "--no-record")
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert expected in done.stderr and "Traceback" not in done.stderr
    assert not list((path.parent / "cwd").rglob("results.json"))  # nothing ran


def test_user_controller_runs_and_a_raising_one_diverges_alone(ecpid, user_scenario, tmp_path):
    path = user_scenario("mine:Gain", "k = 2.0\n[controllers.broken]\nkind = \"mine:Broken\"")
    done = ecpid("run", str(path), "--out", str(tmp_path / "out"), "--no-record")
    assert done.returncode == 0, done.stderr
    results = json.loads((tmp_path / "out" / "pan_test" / "results.json").read_text())
    broken = results["controllers"]["broken"]
    assert broken["diverged"] and "controller update raised RuntimeError: my bug" in broken["reason"]
    assert not results["controllers"]["mine"]["diverged"]
    assert not results["controllers"]["pid"]["diverged"]  # the others still ran


def test_a_second_run_goes_to_a_new_folder_unless_forced(ecpid, write_scenario, tmp_path):
    path = write_scenario()
    out = tmp_path / "out"
    for _ in range(2):
        assert ecpid("run", str(path), "--out", str(out), "--no-record", "--controllers", "pid").returncode == 0
    assert sorted(p.name for p in out.iterdir()) == ["pan_test", "pan_test-2"]
    done = ecpid("run", str(path), "--out", str(out), "--no-record", "--controllers", "pid", "--force")
    assert done.returncode == 0 and sorted(p.name for p in out.iterdir()) == ["pan_test", "pan_test-2"]
    assert f"results: {out / 'pan_test' / 'results.json'}" in done.stdout


def test_no_traces_skips_the_table_and_traces_match_results(ecpid, write_scenario, tmp_path):
    path = write_scenario()
    assert ecpid("run", str(path), "--out", str(tmp_path / "a"), "--no-record", "--no-traces").returncode == 0
    assert not (tmp_path / "a" / "pan_test" / "traces.parquet").exists()
    assert ecpid("run", str(path), "--out", str(tmp_path / "b"), "--no-record").returncode == 0
    table = pq.read_table(tmp_path / "b" / "pan_test" / "traces.parquet").to_pylist()
    results = json.loads((tmp_path / "b" / "pan_test" / "results.json").read_text())
    rows = [r for r in table if r["controller"] == "pid" and r["loop"] == "pan"]
    rms = (sum(r["error"] ** 2 for r in rows) / len(rows)) ** 0.5
    # RMS of the error column, recomputed from the table, is results.json's rms_error.
    assert rms == pytest.approx(results["controllers"]["pid"]["loops"]["pan"]["rms_error"], rel=1e-12)


def test_list_controllers_shows_kinds_and_options(ecpid):
    done = ecpid("list", "--controllers")
    assert done.returncode == 0
    assert "pid  built in" in done.stdout and "tau=1.0" in done.stdout and "module:Class" in done.stdout


def test_a_controller_is_reset_before_each_run_so_runs_repeat(user_scenario):
    """Its state outlives a run (here in the class): without reset() the second run of the
    same scenario and seed started where the first ended, and the first had no state at all."""
    import ecpid

    path = user_scenario("mine:Integrating", "")
    scenario = ecpid.load_scenario(path)
    first = ecpid.run(scenario, ["mine"], seed=0).runs["mine"]
    second = ecpid.run(scenario, ["mine"], seed=0).runs["mine"]
    assert not first.diverged, first.reason
    assert np.array_equal(first.loops["pan"].applied, second.loops["pan"].applied)
