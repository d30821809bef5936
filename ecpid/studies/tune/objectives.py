"""Objectives: one number per controller run, the same for every controller; smaller is better.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.studies.tune.objectives``).
"""

from __future__ import annotations

import math

import numpy as np

from ecpid.experiment.metrics import segment_bounds
from ecpid.angles import wrap_angle
from ecpid.errors import ConfigError, one_of, suggest
from ecpid.sim.results import ControllerRun
from ecpid.sim.schema import Scenario
from ecpid.studies.tune.defaults import OBJECTIVES, OVERSHOOT_WEIGHT

#: Cap of finite scores; diverged runs score in (DIVERGED_SCORE, 2 DIVERGED_SCORE].
DIVERGED_SCORE = 1e6
#: Score of a run that raised.
ERROR_SCORE = 2.0 * DIVERGED_SCORE

__all__ = ["DIVERGED_SCORE", "ERROR_SCORE", "OBJECTIVES", "OVERSHOOT_WEIGHT", "check_objective", "score",
           "setpoint_range"]


def setpoint_range(run: ControllerRun, loop: str, *, angle: bool) -> float:
    """R of the ``itae`` objective (loop units): the setpoint's range over the run together
    with the initial measurement (angle loops: wrapped to within pi of the first setpoint);
    1 where that range is zero."""
    trace = run.trimmed(loop)
    values = np.append(trace.setpoint, trace.measured[0])
    if angle:
        first = float(trace.setpoint[0])
        values = np.array([first + wrap_angle(float(v) - first) for v in values])
    spread = float(np.max(values) - np.min(values))
    return spread if spread > 0.0 else 1.0


def score(scenario: Scenario, run: ControllerRun, objective: str) -> float:
    """The ``objective`` of one controller run of ``scenario``; smaller is better.

    ``itae`` is dimensionless, ``step`` in s; a diverged run scores above
    ``DIVERGED_SCORE``. ValueError if a loop has no setpoint step for ``step``.
    """
    duration = scenario.duration
    if run.diverged:
        when = run.diverged_at if run.diverged_at is not None else 0.0
        return DIVERGED_SCORE * (2.0 - min(max(when / duration, 0.0), 1.0))
    total = 0.0
    for loop, metrics in run.metrics.items():
        if objective == "itae":
            scale = setpoint_range(run, loop, angle=scenario.loops[loop].angle) * duration ** 2 / 2.0
            total += metrics["itae"] / scale
        else:
            settling, overshoot = metrics["settling_time"], metrics["overshoot_pct"]
            if settling is None or overshoot is None:
                raise ValueError(f"loop '{loop}' has no setpoint step for the 'step' objective")
            total += (duration if math.isnan(settling) else settling) + OVERSHOOT_WEIGHT * overshoot
    return total if math.isfinite(total) and total < DIVERGED_SCORE else DIVERGED_SCORE


def check_objective(scenario: Scenario, objective: str) -> None:
    """ConfigError on argument ``objective`` unless it exists and applies to every loop
    of ``scenario`` (``step`` needs a stepping setpoint on each)."""
    if objective not in OBJECTIVES:
        raise ConfigError(f"unknown objective '{objective}'{suggest(objective, OBJECTIVES)}; "
                          f"allowed: {one_of(OBJECTIVES)}", argument="objective")
    if objective == "step":
        for loop in scenario.loops:
            if segment_bounds(scenario, loop) is None:
                raise ConfigError(f"loop '{loop}' does not step its setpoint; use the 'itae' objective",
                                  source=scenario.source, argument="objective")
