"""ecpid's pytest plugin (ecpid.testing): scenario files' [expect] bounds as test items,
run by pytest inside pytest (``pytester``) on a 0.3 s pan step."""

import json
import shutil
import subprocess
import sys
import textwrap
from collections import Counter
from pathlib import Path

import pytest

import ecpid.testing.scenarios  # imported once here, not again by each inner pytest run

ROOT = Path(__file__).resolve().parents[2]

#: A 0.3 s pan step: the textbook PID has not risen yet (overshoot 0 %, RMS error about
#: 0.3 rad), and a controller of the test's own whose output goes infinite at step 11.
TINY = """
name = "{name}"
description = "a 0.3 s pan step for the plugin's tests"
model = "pan_tilt"
duration = 0.3
seed = 3
[physics]
control_period = 0.01
[loops.pan]
measure = "pan"
actuator = "pan_torque"
setpoint = {{ type = "steps", initial = 0.0, times = [0.05], values = [0.4] }}
gains = {{ kp = 2.9, ki = 1.5, kd = 3.5 }}
[controllers.pid]
kind = "pid"
[controllers.blowup]
kind = "blowup:Blowup"
"""

BLOWUP = '''
class Blowup:
    """Zero for ten steps, then an infinite command."""

    def __init__(self, *, dt):
        self.reset()

    def reset(self):
        self.steps = 0

    def update(self, setpoint, measurement):
        self.steps += 1
        return float("inf") if self.steps > 10 else 0.0
'''

MET = """
[expect.pid.pan]
overshoot_pct = { max = 1.0 }
rise_time = { nan = true }
[expect.blowup]
diverged = true
"""

UNMET = """
[expect.pid.pan]
overshoot_pct = { min = 1.0 }
rms_error = { max = 0.1 }
rise_time = { nan = true }
"""


#: Left out of the inner pytest runs: Hypothesis's plugin imports Hypothesis (2 s a run).
QUIET = ("-p", "no:hypothesispytest")


def write(folder: Path, name: str, expect: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "blowup.py").write_text(BLOWUP)
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(TINY).format(name=name) + expect)
    return path


def test_one_item_per_scenario_and_controller_each_failure_one_line_per_bound(pytester):
    write(pytester.path / "scenarios", "met", MET)
    write(pytester.path / "scenarios", "unmet", UNMET)
    (pytester.path / "scenarios" / "no_expectations.toml").write_text(textwrap.dedent(TINY).format(name="plain"))
    (pytester.path / "scenarios" / "_base.toml").write_text("[expect.pid]\ndiverged = true\n")  # a base
    result = pytester.runpytest(*QUIET, "--ecpid", "scenarios")
    result.assert_outcomes(passed=2, failed=2)
    out = result.stdout.str()
    assert "collected 4 items" in out
    result.stdout.fnmatch_lines([
        "*_ [[]ecpid[]] unmet.toml::pid _*",
        "pid on unmet (seed 3, plant mujoco): 2 of 4 checks failed (the divergence rule and 3 metric bounds)",
        "  pan overshoot_pct = 0 % < min 1 %",
        "  pan rms_error = 0.* rad > max 0.1 rad",
        "*_ [[]ecpid[]] unmet.toml::blowup _*",
        "blowup on unmet (seed 3, plant mujoco): 1 of 1 check failed (the divergence rule)",
        "  diverged at 0.1 s, not expected: loop 'pan': controller output is not finite (inf)",
        "FAILED scenarios/unmet.toml::pid - *",
        "FAILED scenarios/unmet.toml::blowup - *",
    ])
    assert "Traceback" not in out and "rise_time" not in out  # a met bound is not listed


def test_bounds_a_divergence_other_than_expected_leaves_unchecked_are_not_counted_as_checked(pytester):
    """It said "1 of 4 checks failed (the divergence rule and 3 metric bounds)"."""
    write(pytester.path, "unmet", UNMET.replace("[expect.pid.pan]", "[expect.pid]\ndiverged = true\n[expect.pid.pan]"))
    result = pytester.runpytest(*QUIET, "--ecpid")
    result.assert_outcomes(failed=2)  # and blowup, which diverges unexpected
    result.stdout.fnmatch_lines([
        "pid on unmet (seed 3, plant mujoco): 1 of 1 check failed (the divergence rule); it was expected to "
        "diverge, so its 3 metric bounds were not checked",
        "  did not diverge (* control steps), but [[]expect.pid[]] says diverged = true",
    ])


def test_bad_input_is_one_failing_item_and_the_others_still_run(pytester):
    write(pytester.path, "good", MET)
    write(pytester.path, "impossible", "[expect.pid.pan]\novershoot_pct = { min = 5.0, max = 1.0 }\n")
    (pytester.path / "broken.toml").write_text("name = 'broken'\n[expect.pid\n")
    write(pytester.path, "unknown", "[expect.pdi]\ndiverged = false\n")
    result = pytester.runpytest(*QUIET, "--ecpid")
    result.assert_outcomes(passed=2, failed=3)
    result.stdout.fnmatch_lines([
        "*_ [[]ecpid[]] broken.toml::load _*",
        "*broken.toml: *",
        "*_ [[]ecpid[]] impossible.toml::load _*",
        "*impossible.toml: expect.pid.pan.overshoot_pct: impossible bound: min 5 is above max 1*",
        "*_ [[]ecpid[]] unknown.toml::load _*",
        "*unknown.toml: expect.pdi: unknown controller (did you mean 'pid'?)*",
    ])
    failures = result.stdout.str().split("= FAILURES =")[1].split("= short test summary")[0]
    # Under each item's header, its one line: the ConfigError's, no traceback.
    lines = [line for line in failures.strip().splitlines() if not line.startswith(("_", "="))]
    assert len(lines) == 3 and all(line.startswith(str(pytester.path)) for line in lines)


def test_seeds_are_items_and_the_twin_runs_them(pytester):
    write(pytester.path, "met", MET)
    (pytester.path / "arm").mkdir()
    for name in ("arm.xml", "arm_step.toml", "my_controllers.py"):  # the scenario alone
        shutil.copy(ROOT / "examples" / "two_link_arm" / name, pytester.path / "arm")
    result = pytester.runpytest(*QUIET, "--ecpid", "--ecpid-seeds", "2", "--ecpid-plant", "ideal", "-v", "-rs",
                                )
    # met: pid and blowup for seeds 0 and 1, on the twin; the arm has no twin: skipped.
    result.assert_outcomes(passed=4, skipped=4)
    result.stdout.fnmatch_lines_random([
        "*met.toml::pid[[]seed0[]] PASSED*", "*met.toml::pid[[]seed1[]] PASSED*",
        "*met.toml::blowup[[]seed0[]] PASSED*", "*met.toml::blowup[[]seed1[]] PASSED*",
        "arm/arm_step.toml::leadlag[[]seed1[]] SKIPPED*",
        "SKIPPED [[]4[]] *arm_step.toml: plant ideal: the ideal twin exists for 'ackermann_car' or 'pan_tilt' only*",
    ])
    usage = pytester.runpytest(*QUIET, "--ecpid", "--ecpid-seeds", "0")
    assert usage.ret == pytest.ExitCode.USAGE_ERROR
    usage.stderr.fnmatch_lines(["*--ecpid-seeds: must be a positive integer (got 0)*"])


def test_a_seed_and_the_plant_are_in_the_failure(pytester):
    write(pytester.path, "unmet", UNMET)
    result = pytester.runpytest(*QUIET, "--ecpid", "--ecpid-seeds", "2", "--ecpid-plant", "ideal",
                                "unmet.toml::pid[seed0]", "unmet.toml::pid[seed1]")
    result.assert_outcomes(failed=2)
    result.stdout.fnmatch_lines_random([
        "pid on unmet (seed 0, plant ideal): 2 of 4 checks failed*",
        "pid on unmet (seed 1, plant ideal): 2 of 4 checks failed*",
    ])


JITTER = """
[controllers.jitter]
kind = "blowup:Jitter"
"""

JITTER_CLASS = '''

class Jitter:
    """A small command drawn from its seed: a controller with random parts."""

    def __init__(self, *, dt, seed=0):
        self.seed = seed
        self.reset()

    def reset(self):
        import random
        self.draw = random.Random(self.seed)

    def update(self, setpoint, measurement):
        return 1e-3 * self.draw.random()
'''


def test_a_controller_alike_at_every_seed_runs_once_for_its_seed_items(pytester, monkeypatch):
    path = write(pytester.path, "unmet", UNMET + "[expect.blowup]\ndiverged = true\n")
    path.write_text(path.read_text().replace("[expect.pid.pan]", JITTER + "[expect.pid.pan]"))
    (pytester.path / "blowup.py").write_text(BLOWUP + JITTER_CLASS)
    calls = []
    run = ecpid.testing.scenarios.run_scenario
    monkeypatch.setattr(ecpid.testing.scenarios, "run_scenario", lambda scenario, names, *, seed, **kw:
                        calls.append((tuple(sorted(names)), seed)) or run(scenario, names, seed=seed, **kw))
    result = pytester.runpytest(*QUIET, "--ecpid", "--ecpid-seeds", "3")
    result.assert_outcomes(passed=6, failed=3)  # blowup and jitter pass, pid fails its bounds
    # pid and blowup (no random parts) once for their six items; jitter at each seed.
    assert sorted(calls) == [(("blowup", "pid"), 0), (("jitter",), 0), (("jitter",), 1), (("jitter",), 2)]
    result.stdout.fnmatch_lines_random([
        "pid on unmet (seed 0, plant mujoco): 2 of 4 checks failed (the divergence rule and 3 metric bounds)",
        "pid on unmet (seed 2, plant mujoco): 2 of 4 checks failed (the divergence rule and 3 metric bounds); "
        "no random parts: the same run at every seed, made at seed 0",
    ])


def test_ecpid_scenarios_in_the_ini_adds_them_to_a_plain_run(pytester):
    write(pytester.path / "scenarios", "met", MET)
    pytester.makepyprojecttoml("""
        [tool.pytest.ini_options]
        testpaths = ["tests"]
        ecpid_scenarios = ["scenarios"]
        ecpid_markers = ["slow"]
        markers = ["slow: long"]
    """)
    pytester.mkdir("tests")
    (pytester.path / "tests" / "test_own.py").write_text("def test_own():\n    pass\n")
    plain = pytester.runpytest(*QUIET, "--strict-markers", "-v")
    plain.assert_outcomes(passed=3)
    plain.stdout.fnmatch_lines_random(["tests/test_own.py::test_own PASSED*", "scenarios/met.toml::pid PASSED*",
                                       "scenarios/met.toml::blowup PASSED*"])
    # Named paths are what runs (like testpaths); scenario files among them are items.
    pytester.runpytest(*QUIET, "tests").assert_outcomes(passed=1)
    pytester.runpytest(*QUIET, "scenarios/met.toml").assert_outcomes(passed=2)
    # The markers: -m 'not slow' (or 'not ecpid') leaves the scenario items out.
    pytester.runpytest(*QUIET, "-m", "not slow").assert_outcomes(passed=1, deselected=2)
    pytester.runpytest(*QUIET, "-m", "ecpid").assert_outcomes(passed=2, deselected=1)
    # Without the plugin the ini key is unknown and nothing of ecpid is collected.
    pytester.runpytest(*QUIET, "-p", "no:ecpid").assert_outcomes(passed=1, warnings=2)


def test_failing_items_are_recorded_with_results_traces_and_recording(pytester):
    write(pytester.path, "unmet", UNMET + "[expect.blowup]\ndiverged = true\n")
    write(pytester.path, "met", MET)
    result = pytester.runpytest(*QUIET, "--ecpid", "--ecpid-record", "failed", "--ecpid-seeds", "1")
    result.assert_outcomes(passed=3, failed=1)
    folder = pytester.path / "failed" / "unmet-pid-seed0" / "unmet"
    result.stdout.fnmatch_lines([f"  recorded: failed/unmet-pid-seed0/unmet (results.json, traces.parquet, "
                                 f"recording.rrd; ecpid view failed/unmet-pid-seed0/unmet)"])
    assert {p.name for p in folder.iterdir()} == {"results.json", "traces.parquet", "recording.rrd"}
    # The recorded run is the failing one: same scenario and seed, the same numbers.
    recorded = json.loads((folder / "results.json").read_text())["controllers"]["pid"]["loops"]["pan"]["rms_error"]
    result.stdout.fnmatch_lines([f"  pan rms_error = {recorded:.4g} rad > max 0.1 rad"])
    assert [p.name for p in (pytester.path / "failed").iterdir()] == ["unmet-pid-seed0"]  # only what failed


FIXTURE_TEST = '''
def test_pid_errs_more_with_less_time(ecpid_run):
    short = ecpid_run("unmet.toml", controllers=["pid"], duration=0.2)
    again = ecpid_run("unmet.toml", controllers=["pid"], duration=0.2)
    longer = ecpid_run("unmet.toml", controllers=["pid"], seed=5, **{"loops.pan.gains.kp": 20.0})
    assert again is short and set(short.runs) == {"pid"} and longer.seed == 5
    assert short.runs["pid"].steps_done == 20 and longer.runs["pid"].steps_done == 30
    assert longer.metrics["pid"]["pan"]["rms_error"] < short.metrics["pid"]["pan"]["rms_error"]


def test_bad_input_raises_the_one_line_error(ecpid_run):
    import ecpid
    import pytest
    with pytest.raises(ecpid.ConfigError, match="duration: "):
        ecpid_run("unmet.toml", duration=-1.0)
'''


def test_the_ecpid_run_fixture_returns_the_result(pytester):
    write(pytester.path, "unmet", UNMET)
    pytester.mkdir("tests")
    (pytester.path / "tests" / "test_fixture.py").write_text(FIXTURE_TEST)
    # Relative paths are from the rootdir, whatever the working folder.
    pytester.makeini("[pytest]\n")
    pytester.chdir()
    result = pytester.runpytest(*QUIET, "tests")
    result.assert_outcomes(passed=2)


def test_the_plugin_module_loaded_at_every_pytest_start_imports_no_physics():
    code = ("import sys, ecpid.testing.plugin; heavy = {'mujoco', 'rerun', 'optuna', 'ecpid.sim.scenario'} & "
            "set(sys.modules); print(sorted(heavy)); raise SystemExit(bool(heavy))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


XDIST_CONTROLLER = '''
import os


class Logged:
    """A zero command; each one built logged as "process controller" to built.log."""

    def __init__(self, *, dt, name):
        with open(os.path.join(os.path.dirname(__file__), "built.log"), "a") as log:
            log.write(f"{os.getpid()} {name}\\n")

    def reset(self):
        pass

    def update(self, setpoint, measurement):
        return 0.0
'''


@pytest.mark.slow
def test_under_xdist_each_worker_runs_a_scenario_once(pytester):
    for name in ("one", "two"):
        extra = "".join(f'[controllers.c{i}]\nkind = "logged:Logged"\nname = "{name}.c{i}"\n' for i in range(3))
        write(pytester.path, name, extra + "[expect.c0.pan]\nrms_error = { max = 1.0 }\n" + MET)
    (pytester.path / "logged.py").write_text(XDIST_CONTROLLER)
    result = pytester.runpytest_subprocess(*QUIET, "--ecpid", "-n", "2")
    result.assert_outcomes(passed=10)
    built = Counter(tuple(line.split()) for line in (pytester.path / "built.log").read_text().splitlines())
    # Each worker builds every controller once to validate the files it collects, and once
    # more for the one run of a file whose items it runs, however many they are.
    assert len({process for process, _ in built}) == 2
    assert set(built.values()) <= {1, 2}
    ran = {name for (_, name), count in built.items() if count == 2}
    assert ran == {f"{f}.c{i}" for f in ("one", "two") for i in range(3)}
