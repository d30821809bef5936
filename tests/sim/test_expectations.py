"""The pytest checks of overshoot and settling under full physics, and ecpid.sim.expectations.

Each shipped scenario's ``[expect]`` bounds are checked through the same code as
``ecpid check`` (``run_scenario`` + ``check_expectations``). The bounds live in the
scenario files, each with the measured value and the margin.
"""

import pytest

from ecpid.errors import ConfigError
from ecpid.sim.expectations import Failure, check_expectations, checks_made, expectation_bounds, format_failures
from ecpid.sim.loading import shipped_scenarios
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_shipped_scenario_meets_its_expectations(name):
    scenario = load_scenario(name)
    assert scenario.expect, f"{name} states no expectations"
    failures = check_expectations(run_scenario(scenario))
    assert not failures, "\n" + format_failures(failures)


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
