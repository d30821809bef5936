"""A scenario's ``[expect]`` bounds checked against a result (``ecpid check``, pytest).

The divergence rule: every controller that ran is expected not to diverge unless its
``[expect.<controller>]`` says ``diverged = true`` (then it must diverge); a controller
whose divergence is not as expected fails that check and its metric bounds are not
checked (a diverged run has no metrics).
"""

from __future__ import annotations

from dataclasses import dataclass

from ecpid.analysis.metrics import STEP_METRICS
from ecpid.analysis.units import metric_unit
from ecpid.sim.results import ScenarioResult, metric_cell, on_grid
from ecpid.sim.schema import Bound, Scenario
from ecpid.text import format_number, layout_table, metric_text


def expectation_bounds(s: Scenario, controller: str) -> dict[str, dict[str, Bound]]:
    """Validated metric bounds of one controller, per loop."""
    expectation = s.expect.get(controller)
    if expectation is None:
        return {}
    return {loop: {m: Bound.model_validate(b) for m, b in bounds.items()}
            for loop, bounds in expectation.loops.items()}


@dataclass(frozen=True)
class Failure:
    """One unmet expectation."""

    controller: str
    loop: str
    metric: str
    value: float | bool | None
    expected: str


def check_expectations(result: ScenarioResult) -> list[Failure]:
    """Every expectation of the scenario that this result does not meet."""
    return _evaluate(result)[0]


def checks_made(result: ScenarioResult) -> tuple[int, int]:
    """``(divergence checks, metric bounds checked)`` that :func:`check_expectations`
    makes for ``result``: one divergence check per controller that ran, and the bounds
    of each controller whose divergence was as expected."""
    _, divergence, bounds = _evaluate(result)
    return divergence, bounds


def _evaluate(result: ScenarioResult) -> tuple[list[Failure], int, int]:
    """The failures, the divergence checks and the metric bounds checked (module docstring)."""
    failures = []
    checked = 0
    scenario = result.scenario
    for name, run in result.runs.items():
        expectation = scenario.expect.get(name)
        expected_divergence = expectation.diverged if expectation else False
        if run.diverged != expected_divergence:
            failures.append(Failure(name, "-", "diverged", run.diverged, str(expected_divergence)))
            continue
        for loop, bounds in expectation_bounds(scenario, name).items():
            for metric, bound in bounds.items():
                checked += 1
                value = run.metrics[loop].get(metric)
                if not bound.check(value):
                    failures.append(Failure(name, loop, metric, value, bound.describe()))
    return failures, len(result.runs), checked


def format_failures(failures: list[Failure]) -> str:
    """Table of unmet expectations."""
    rows = [[f.controller, f.loop, f.metric, metric_text(f.value, step=f.metric in STEP_METRICS), f.expected]
            for f in failures]
    return layout_table(["controller", "loop", "metric", "value", "expected"], rows, rule=False)


def describe_failure(result: ScenarioResult, failure: Failure) -> str:
    """One unmet expectation as a line, with units: ``pan overshoot_pct = 47.2 % > max 40 %``,
    ``pan settling_time = never, expected >= 1.5 and <= 2 s``; a divergence that is not as
    expected says when and why."""
    run = result.runs[failure.controller]
    scenario = result.scenario
    if failure.metric == "diverged":
        if run.diverged:
            when = format_number(on_grid(run.diverged_at, scenario.physics.control_period))
            return f"diverged at {when} s, not expected: {run.reason}"
        return (f"did not diverge ({run.steps_done} control steps), but [expect.{failure.controller}] "
                "says diverged = true")
    loop = scenario.loops[failure.loop]
    unit = metric_unit(failure.metric, scenario.units.get(loop.measure, ""), scenario.units.get(loop.actuator, ""))
    bound = expectation_bounds(scenario, failure.controller)[failure.loop][failure.metric]
    head = f"{failure.loop} {failure.metric} = "
    value = failure.value
    if value is None or value != value:  # no number: never reached, or no step to measure
        return head + f"{metric_cell(run, failure.loop, failure.metric)}, expected {bound.describe()} {unit}".rstrip()
    shown = format_number(value, unit)
    if bound.nan:
        return head + f"{shown}, expected NaN (never)"
    if bound.max is not None and value > bound.max:
        return head + f"{shown} > max {format_number(bound.max, unit)}"
    return head + f"{shown} < min {format_number(bound.min, unit)}"
