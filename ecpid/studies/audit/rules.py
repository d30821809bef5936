"""Rules and verdicts: each rule form judged on per-seed samples, a plant's outcome from
its loops', and the verdict over plants.

Outcomes are ``holds``, ``does not hold`` and ``inconclusive``. A plant holds when every
loop holds and does not hold when any loop does not; the verdict over plants reads
``holds``, ``does not hold``, ``holds only on the ideal twin``, ``holds on the ideal
twin, inconclusive under MuJoCo`` and so on (:func:`combine`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ecpid.studies.audit.samples import Sample
from ecpid.studies.audit.schema import Rule
from ecpid.studies.audit.statistics import (DIVERGED, FAILED, NEVER, bootstrap_interval, differences, median,
                                            signed_rank, summary, with_worst)

HOLDS, FAILS, UNCLEAR = "holds", "does not hold", "inconclusive"
OUTCOMES = (HOLDS, FAILS, UNCLEAR)
#: How the default plants are named in tables and in a verdict ("holds only on the ideal
#: twin"); another plant by its ``label``, else by its name.
PLANT_LABELS = {"ideal": "ideal twin", "mujoco": "MuJoCo"}
PLANT_PHRASES = {"ideal": "on the ideal twin", "mujoco": "under MuJoCo"}


def plant_label(plant: str, entry: Mapping | None = None) -> str:
    """How tables name ``plant`` (``entry``: its ``[plants]`` table, for a ``label``)."""
    label = (entry or {}).get("label")
    return label if isinstance(label, str) else PLANT_LABELS.get(plant, plant)


def plant_phrase(plant: str, entry: Mapping | None = None) -> str:
    """How a verdict names ``plant``: ``on the ideal twin``, ``under MuJoCo``, ``under
    <label>`` for another MuJoCo plant, else ``on <label>``."""
    entry = entry or {}
    if not isinstance(entry.get("label"), str) and plant in PLANT_PHRASES:
        return PLANT_PHRASES[plant]
    label = plant_label(plant, entry)
    backend = entry.get("plant")
    return ("under " if backend == "mujoco" else "on the " if backend == "ideal" else "on ") + label


@dataclass
class LoopOutcome:
    """A rule judged on one loop (or loops combined) of one plant. The first fields are
    the ``verdicts.json`` entry (None where they do not apply); the rest are counts the
    evidence sentences quote."""

    outcome: str
    n: int  # seeds judged (pairs, for a comparison)
    diverged: int  # of the controller's runs
    statistic: str | None
    value: float | None  # the statistic of the controller's values (median, for a comparison)
    baseline_value: float | None = None  # the baseline's median
    p_value: float | None = None  # one-sided, of the direction decided (the claim's when inconclusive)
    difference: float | None = None  # median paired difference, controller minus baseline
    ci95: tuple[float, float] | None = None  # bootstrap 95 % interval of that median
    never: int = 0
    failed: int = 0
    baseline_diverged: int = 0
    baseline_never: int = 0
    nonzero: int = 0  # pairs that differ (the test's n)
    lower: int = 0  # pairs where the controller is better
    p_lower: float | None = None
    p_higher: float | None = None

    def document(self) -> dict:
        """The ``verdicts.json`` entry (infinite numbers, which stand for never or
        diverged, are null: the counts say which)."""
        def number(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {"outcome": self.outcome, "n": self.n, "diverged": self.diverged, "statistic": self.statistic,
                "value": number(self.value), "baseline_value": number(self.baseline_value),
                "p_value": self.p_value, "difference": number(self.difference),
                "ci95": None if self.ci95 is None else [number(self.ci95[0]), number(self.ci95[1])]}


def judge(rule: Rule, alpha: float, mine: Sample, baseline: Sample | None = None) -> LoopOutcome:
    """The outcome of ``rule`` on ``mine`` (and, for a comparison, ``baseline``: the same
    seeds in the same order)."""
    counts = dict(diverged=mine.count(DIVERGED), never=mine.count(NEVER), failed=mine.count(FAILED))
    form = rule.form
    if form == "comparison":
        return _compare(rule, alpha, mine, baseline, counts)
    n = mine.judged
    if form == "divergence":
        fraction = counts["diverged"] / n if n else None
        outcome = UNCLEAR if fraction is None else HOLDS if fraction <= rule.diverged_fraction.max else FAILS
        return LoopOutcome(outcome, n, statistic="diverged_fraction", value=fraction, **counts)
    worst = -math.inf if form == "threshold" and rule.max is None else math.inf
    values = with_worst(mine.values, mine.status, worst)
    statistic = rule.stat if form == "threshold" else "median"
    value = summary(values, statistic, worst)
    if not n:
        return LoopOutcome(UNCLEAR, 0, statistic=statistic, value=None, **counts)
    if form == "threshold":
        ok = value <= rule.max if rule.max is not None else value >= rule.min
    else:  # reference: the median within rel of the reported figure
        ok = math.isfinite(value) and abs(value - rule.near) <= rule.rel * abs(rule.near)
    return LoopOutcome(HOLDS if ok else FAILS, n, statistic=statistic, value=value, **counts)


def _compare(rule: Rule, alpha: float, mine: Sample, baseline: Sample, counts: dict) -> LoopOutcome:
    if baseline is None or baseline.seeds != mine.seeds:
        raise ValueError("a comparison needs the baseline's sample over the same seeds")
    paired = (mine.status != FAILED) & (baseline.status != FAILED)
    d = differences(mine.values, mine.status, baseline.values, baseline.status)
    p_lower, p_higher, nonzero = signed_rank(d)
    if p_lower is not None and p_lower <= alpha:
        outcome, p = HOLDS, p_lower
    elif p_higher is not None and p_higher <= alpha:
        outcome, p = FAILS, p_higher
    else:
        outcome, p = UNCLEAR, p_lower
    x = with_worst(mine.values[paired], mine.status[paired], math.inf)
    y = with_worst(baseline.values[paired], baseline.status[paired], math.inf)
    ci = bootstrap_interval(d)
    return LoopOutcome(
        outcome, int(paired.sum()), statistic="median", value=summary(x, "median", math.inf),
        baseline_value=summary(y, "median", math.inf), p_value=p, difference=median(d), ci95=ci,
        baseline_diverged=int(np.count_nonzero(baseline.status[paired] == DIVERGED)),
        baseline_never=int(np.count_nonzero(baseline.status[paired] == NEVER)),
        nonzero=nonzero, lower=int(np.count_nonzero(d < 0)), p_lower=p_lower, p_higher=p_higher, **counts)


def plant_outcome(loops: Mapping[str, LoopOutcome]) -> str:
    """A plant holds when every loop holds, does not hold when any loop does not."""
    outcomes = [o.outcome for o in loops.values()]
    if any(o == FAILS for o in outcomes):
        return FAILS
    if outcomes and all(o == HOLDS for o in outcomes):
        return HOLDS
    return UNCLEAR


def combine(outcomes: Mapping[str, str], phrases: Mapping[str, str] | None = None) -> str:
    """The verdict over plants from each plant's outcome (in the order given);
    ``phrases``: how to name each plant (default :func:`plant_phrase`)."""
    def _phrases(plants: list[str]) -> str:
        said = [(phrases or {}).get(p) or plant_phrase(p) for p in plants]
        return said[0] if len(said) == 1 else ", ".join(said[:-1]) + " and " + said[-1]

    holds = [p for p, o in outcomes.items() if o == HOLDS]
    fails = [p for p, o in outcomes.items() if o == FAILS]
    unclear = [p for p, o in outcomes.items() if o == UNCLEAR]
    if not outcomes:
        return "not evaluated"
    if len(holds) == len(outcomes):
        return HOLDS
    if len(fails) == len(outcomes):
        return FAILS
    if len(unclear) == len(outcomes):
        return UNCLEAR
    if holds and fails:
        text = f"holds only {_phrases(holds)}"
    elif holds:
        text = f"holds {_phrases(holds)}"
    else:
        text = f"does not hold {_phrases(fails)}"
    return text + (f", inconclusive {_phrases(unclear)}" if unclear else "")


@dataclass
class PlantResult:
    """A claim about one controller on one plant: its outcome, each loop's, and the
    samples they were judged on (``{loop: (controller's, baseline's or None)}``)."""

    outcome: str
    loops: dict[str, LoopOutcome]
    samples: dict[str, tuple[Sample, Sample | None]] = field(default_factory=dict)


def judge_plant(rule: Rule, alpha: float, samples: Mapping[str, tuple[Sample, Sample | None]]) -> PlantResult:
    """Judge every loop's samples and the plant."""
    loops = {key: judge(rule, alpha, mine, base) for key, (mine, base) in samples.items()}
    return PlantResult(plant_outcome(loops), loops, dict(samples))
