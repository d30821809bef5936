"""A scenario's ``[expect]`` bounds checked against a result (``ecpid check``, pytest)."""

from __future__ import annotations

from dataclasses import dataclass

from ecpid.sim.results import ScenarioResult
from ecpid.sim.schema import Bound, Scenario
from ecpid.text import format_number, layout_table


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
    failures = []
    scenario = result.scenario
    for name, run in result.runs.items():
        expectation = scenario.expect.get(name)
        expected_divergence = expectation.diverged if expectation else False
        if run.diverged != expected_divergence:
            failures.append(Failure(name, "-", "diverged", run.diverged, str(expected_divergence)))
            continue
        for loop, bounds in expectation_bounds(scenario, name).items():
            for metric, bound in bounds.items():
                value = run.metrics[loop].get(metric)
                if not bound.check(value):
                    failures.append(Failure(name, loop, metric, value, bound.describe()))
    return failures


def format_failures(failures: list[Failure]) -> str:
    """Table of unmet expectations."""
    rows = [[f.controller, f.loop, f.metric, format_number(f.value), f.expected] for f in failures]
    return layout_table(["controller", "loop", "metric", "value", "expected"], rows, rule=False)
