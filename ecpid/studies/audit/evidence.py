"""The evidence of a verdict in sentences built from its numbers, and the one number
format of the audit and reproduction reports (:func:`cell`).

A value that does not exist is written as what it means ("never settled", "diverged"),
never as NaN; an infinite statistic stands for never or diverged runs, and is said so.
"""

from __future__ import annotations

import math

from ecpid.analysis.units import metric_unit
from ecpid.sim.schema import Scenario
from ecpid.studies.audit.rules import FAILS, HOLDS, LoopOutcome
from ecpid.studies.audit.schema import Rule

#: What a seed without a value of a metric means.
NEVER_PHRASES = {"rise_time": "never rose", "settling_time": "never settled"}


def finite(value) -> bool:
    return value is not None and isinstance(value, (int, float)) and math.isfinite(value)


def cell(value, unit: str = "", missing: str = "n/a") -> str:
    """A number for the reports: 3 significant digits and unit, or ``missing``.

    The reports' own format (not :func:`ecpid.text.format_number`, which gives 4 digits
    and "NaN" for terminal tables): every number of the markdown goes through it.
    """
    if not finite(value):
        return missing
    return f"{value:.3g} {unit}".rstrip()


def table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c).replace("|", "/") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def unit_of(scenario: Scenario, loop_key: str, metric: str | None) -> str:
    """The unit of ``metric`` on a loop entry (``a+b``: the first loop's)."""
    if metric is None:
        return ""
    loop = scenario.loops[loop_key.split("+")[0]]
    return metric_unit(metric, scenario.units.get(loop.measure, ""), scenario.units.get(loop.actuator, ""))


def _worst_counts(diverged: int, never: int, metric: str | None, n: int) -> str:
    """``12 of 50 diverged, 3 of 50 never settled`` (empty when none)."""
    parts = []
    if diverged:
        parts.append(f"{diverged} of {n} diverged")
    if never:
        parts.append(f"{never} of {n} {NEVER_PHRASES.get(metric, 'had no value')}")
    return ", ".join(parts)


def _value(value, unit: str, counts: str) -> str:
    """A statistic with the seeds that count as the worst: ``0.3 s (2 of 50 diverged,
    counted as the worst)``, or ``worst (50 of 50 diverged)`` when it is one of them."""
    if value is not None and isinstance(value, float) and math.isinf(value):
        return f"worst ({counts})" if counts else "worst"
    return cell(value, unit) + (f" ({counts}, counted as the worst)" if counts else "")


def _p(p: float | None) -> str:
    return "n/a" if p is None else f"{p:.2g}"


def sentence(rule: Rule, outcome: LoopOutcome, *, plant: str, loop: str, unit: str, baseline: str | None,
             alpha: float) -> str:
    """The evidence of one loop (or loops combined) on one plant (``plant``: its label),
    ending in its outcome."""
    where = f"{plant}, {loop}" if rule.form != "divergence" else plant
    metric = rule.metric
    n = outcome.n
    failed = f"; {outcome.failed} runs failed and are left out" if outcome.failed else ""
    if not n:
        return f"{where}: no run to judge{failed}: {outcome.outcome}."
    form = rule.form
    if form == "divergence":
        bound = rule.diverged_fraction.max
        return (f"{where}: {outcome.diverged} of {n} runs diverged ({100 * outcome.value:.3g} %), "
                f"{'within' if outcome.value <= bound else 'above'} the bound {100 * bound:g} %{failed}: "
                f"{outcome.outcome}.")
    value = _value(outcome.value, unit, _worst_counts(outcome.diverged, outcome.never, metric, n))
    if form == "threshold":
        stat = "every seed's worst" if outcome.statistic == "every" else outcome.statistic
        bound = f"<= {cell(rule.max, unit)}" if rule.max is not None else f">= {cell(rule.min, unit)}"
        return (f"{where}: {stat} {metric} {value} over {n} seeds, "
                f"bound {bound}{failed}: {outcome.outcome}.")
    if form == "reference":
        off = (f"{100 * abs(outcome.value - rule.near) / abs(rule.near):.3g} % from" if finite(outcome.value)
               else "nowhere near")
        return (f"{where}: median {metric} {value} over {n} seeds, {off} the "
                f"reported {cell(rule.near, unit)} (tolerance {100 * rule.rel:g} %){failed}: {outcome.outcome}.")
    # comparison
    theirs = _value(outcome.baseline_value, unit,
                    _worst_counts(outcome.baseline_diverged, outcome.baseline_never, metric, n))
    text = f"{where}: median {metric} {value} against `{baseline}`'s {theirs} over {n} seeds"
    if not outcome.nonzero:
        return text + f"; every pair is tied, so there is no test{failed}: {outcome.outcome}."
    text += f"; lower in {outcome.lower} of {n} pairs ({n - outcome.nonzero} tied)"
    if finite(outcome.difference):
        ci = outcome.ci95
        text += f", median difference {outcome.difference:+.3g} {unit}".rstrip()
        if ci is not None and finite(ci[0]) and finite(ci[1]):
            text += f" (bootstrap 95 % interval {ci[0]:+.3g} to {ci[1]:+.3g})"
    elif outcome.difference is not None and not math.isnan(outcome.difference):
        text += f", median difference {'worse' if outcome.difference > 0 else 'better'} by rank (never or diverged)"
    if outcome.outcome == HOLDS:
        test = f"lower at one-sided signed-rank p = {_p(outcome.p_lower)} <= {alpha:g}"
    elif outcome.outcome == FAILS:
        test = f"higher at one-sided signed-rank p = {_p(outcome.p_higher)} <= {alpha:g}"
    else:
        test = (f"neither lower (p = {_p(outcome.p_lower)}) nor higher (p = {_p(outcome.p_higher)}) "
                f"at alpha {alpha:g}")
    return text + f"; {test}{failed}: {outcome.outcome}."
