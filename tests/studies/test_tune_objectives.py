"""Tuning's objectives: ``itae`` and ``step`` as defined, divergence and where they apply."""

import math

import pytest

from ecpid.errors import ConfigError
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario
from ecpid.studies.tune.objectives import DIVERGED_SCORE, check_objective, score

# pan_tilt_step cut to 3 s: one run of about 0.05 s.
SHORT = ["duration=3"]


def test_objectives_follow_their_definitions():
    s = load_scenario("pan_tilt_step", SHORT)
    run = run_scenario(s, ["pid_aw"]).runs["pid_aw"]
    # itae: each loop's ITAE over that of an error the size of the setpoint step
    # (0.5 rad pan, 0.3 rad tilt; both start at 0) held for the whole 3 s.
    expected = sum(run.metrics[loop]["itae"] / (step * 3.0 ** 2 / 2)
                   for loop, step in (("pan", 0.5), ("tilt", 0.3)))
    assert score(s, run, "itae") == pytest.approx(expected, rel=1e-12)
    # step: settling time (NaN -> the duration) + 0.1 s per % overshoot, summed.
    expected = sum((3.0 if math.isnan(m["settling_time"]) else m["settling_time"])
                   + 0.1 * m["overshoot_pct"] for m in run.metrics.values())
    assert score(s, run, "step") == pytest.approx(expected, rel=1e-12)

    diverged = run_scenario(s, ["ecpidunn"]).runs["ecpidunn"]
    assert diverged.diverged  # paper mode, as in the scenario's expectations
    value = score(s, diverged, "step")
    assert value == pytest.approx(DIVERGED_SCORE * (2 - diverged.diverged_at / 3.0))
    assert DIVERGED_SCORE < value <= 2 * DIVERGED_SCORE


def test_objectives_are_checked_against_the_scenario():
    with pytest.raises(ConfigError, match="does not step its setpoint") as error:
        check_objective(load_scenario("pan_tilt_paper"), "step")
    assert error.value.argument == "objective"
    with pytest.raises(ConfigError, match="unknown objective 'stpe' \\(did you mean 'step'\\?\\)"):
        check_objective(load_scenario("pan_tilt_step"), "stpe")
