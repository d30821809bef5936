"""ecpid.sim.expectations: [expect] bounds checked against a result, and their unmet ones
described.

The shipped scenarios' own bounds are checked by ecpid's pytest plugin
(``ecpid_scenarios = ["scenarios"]`` in pyproject.toml: an item per scenario and
controller, through the same ``check_expectations`` as ``ecpid check``); the bounds live
in the scenario files, each with the measured value and the margin.
"""

import numpy as np
import pytest

from ecpid.errors import ConfigError
from ecpid.sim.expectations import (Failure, check_expectations, checks_made, describe_failure, expectation_bounds,
                                    format_failures)
from ecpid.experiment.runner import run_scenario
from ecpid.sim.results import ControllerRun, ScenarioResult


EXPECT = """
[expect.pid.pan]
overshoot_pct = { min = 1.0 }
settling_time = { nan = true }
rms_error = { max = 0.1 }

[expect.pid_aw]
diverged = true

[expect.ecpidunn_ref.tilt]
rms_error = { max = 1e9 }
"""


def test_unmet_expectations_are_listed_one_per_line(short_scenario):
    s = short_scenario(extra=EXPECT)
    bounds = expectation_bounds(s, "pid")
    assert set(bounds) == {"pan"} and bounds["pan"]["overshoot_pct"].min == 1.0
    assert expectation_bounds(s, "ecpidunn") == {}
    result = run_scenario(s, ["pid", "pid_aw", "ecpidunn_ref"])
    pid = result.runs["pid"].metrics["pan"]
    # In 1 s the textbook PID has not yet risen: no overshoot, never settled, RMS ~0.25 rad.
    assert pid["overshoot_pct"] == 0.0 and pid["rms_error"] > 0.1 and pid["settling_time"] != pid["settling_time"]
    failures = check_expectations(result)
    assert failures == [
        Failure("pid", "pan", "overshoot_pct", 0.0, ">= 1"),
        Failure("pid", "pan", "rms_error", pid["rms_error"], "<= 0.1"),
        Failure("pid_aw", "-", "diverged", False, "True"),
    ]
    lines = format_failures(failures).splitlines()
    assert lines[0].split() == ["controller", "loop", "metric", "value", "expected"]
    assert len(lines) == 4 and lines[3].split() == ["pid_aw", "-", "diverged", "False", "True"]
    # One divergence check per controller; pid_aw's bounds (none) are skipped, pid's 3 and
    # ecpidunn_ref's 1 are checked.
    assert checks_made(result) == (3, 4)
    # Each as the pytest plugin prints it: value, bound and unit; a divergence check as a sentence.
    assert [describe_failure(result, f) for f in failures] == [
        "pan overshoot_pct = 0 % < min 1 %",
        f"pan rms_error = {pid['rms_error']:.4g} rad > max 0.1 rad",
        "did not diverge (100 control steps), but [expect.pid_aw] says diverged = true",
    ]
    assert check_expectations(run_scenario(s, ["ecpidunn_ref"])) == []  # only what ran is checked


@pytest.mark.parametrize("where, bound", [
    ("file", "overshoot_pct = { min = 5.0, max = 1.0 }"),
    ("file", "overshoot_pct = { nan = true, max = 1.0 }"),
    ("set", "overshoot_pct.min=50"),
])
def test_impossible_bounds_are_refused(short_scenario, where, bound):
    extra = "[expect.pid.pan]\n" + ("overshoot_pct = { max = 40.0 }" if where == "set" else bound)
    with pytest.raises(ConfigError, match="expect.pid.pan.overshoot_pct: impossible bound"):
        short_scenario(extra=extra, overrides=[f"expect.pid.pan.{bound}"] if where == "set" else None)


def test_an_unknown_key_of_a_bound_lists_the_bound_keys(short_scenario):
    with pytest.raises(ConfigError) as raised:
        short_scenario(extra="[expect.pid.pan]\novershoot_pct = { max = 40.0, mx = 3.0 }")
    assert str(raised.value).endswith("expect.pid.pan.overshoot_pct.mx: unknown key 'mx' (did you mean 'max'?); "
                                      "allowed keys: max, min, nan")  # not the scenario's top-level keys


def test_each_kind_of_unmet_expectation_reads_as_one_line(short_scenario):
    s = short_scenario(extra="[expect.pid.pan]\nsettling_time = { min = 0.5, max = 2.0 }\nrise_time = { nan = true }\n"
                             "[expect.pid.tilt]\nsettling_time = { max = 1.0 }\n")
    stepped = {"pan": [{"start": 0.1}], "tilt": []}  # the tilt loop holds a constant: no step
    run = ControllerRun("pid", np.zeros(0), {}, steps_done=100, segments=stepped,
                        metrics={"pan": {"settling_time": None, "rise_time": 0.31}, "tilt": {"settling_time": None}})
    gone = ControllerRun("pid_aw", np.zeros(0), {}, steps_done=57, diverged=True, diverged_at=57 * 0.01,
                         reason="loop 'pan': controller output is not finite (inf)")
    result = ScenarioResult(s, s.seed, {}, {"pid": run, "pid_aw": gone})
    assert [describe_failure(result, f) for f in check_expectations(result)] == [
        "pan settling_time = never, expected >= 0.5 and <= 2 s",
        "pan rise_time = 0.31 s, expected NaN (never)",
        "tilt settling_time = n/a, expected <= 1 s",
        "diverged at 0.57 s, not expected: loop 'pan': controller output is not finite (inf)",
    ]
