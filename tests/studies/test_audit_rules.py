"""Each rule form of ``ecpid audit`` and each outcome, on synthetic per-seed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecpid.studies.audit import rules
from ecpid.studies.audit.rules import FAILS, HOLDS, UNCLEAR, combine, judge, plant_outcome
from ecpid.studies.audit.samples import Sample
from ecpid.studies.audit.schema import Rule
from ecpid.studies.audit.statistics import DIVERGED, FAILED, NEVER, OK


def _sample(values, status=None):
    values = np.array([math.nan if v is None else v for v in values], float)
    if status is None:
        status = [OK if math.isfinite(v) else NEVER for v in values]
    return Sample(tuple(range(len(values))), values, np.array(status, np.int8))


def test_threshold_statistics_and_the_worst():
    rule = Rule(metric="overshoot_pct", max=5.0)
    assert judge(rule, 0.05, _sample([1.0, 2.0, 9.0])).outcome == HOLDS  # median 2
    assert judge(rule, 0.05, _sample([1.0, 9.0, 9.0])).outcome == FAILS
    # never counts as the worst: the median of [1, inf, inf] is inf
    out = judge(rule, 0.05, _sample([1.0, None, None]))
    assert out.outcome == FAILS and out.value == math.inf and out.never == 2
    every = Rule(metric="overshoot_pct", max=5.0, statistic="every")
    assert judge(every, 0.05, _sample([1.0, 2.0, 5.0])).outcome == HOLDS
    assert judge(every, 0.05, _sample([1.0, 2.0, 5.1])).outcome == FAILS
    p95 = Rule(metric="settling_time", max=10.0, statistic="p95")
    nineteen = [1.0] * 19 + [None]  # 19 of 20 seeds settle: the 95 % quantile is a value
    assert judge(p95, 0.05, _sample(nineteen)).outcome == HOLDS
    assert judge(p95, 0.05, _sample([1.0] * 18 + [None, None])).outcome == FAILS
    diverged = _sample([1.0, math.nan, math.nan], [OK, DIVERGED, DIVERGED])
    out = judge(Rule(metric="rms_error", max=5.0, statistic="mean"), 0.05, diverged)
    assert out.outcome == FAILS and out.diverged == 2
    low = Rule(metric="rise_time", min=0.5)  # a lower bound: the worst is -inf
    assert judge(low, 0.05, _sample([1.0, 2.0, 0.6])).outcome == HOLDS
    assert judge(low, 0.05, _sample([1.0, None, None])).outcome == FAILS
    failed = judge(rule, 0.05, _sample([math.nan, math.nan], [FAILED, FAILED]))
    assert failed.outcome == UNCLEAR and failed.n == 0 and failed.failed == 2


def test_reference_is_the_median_within_the_relative_tolerance():
    rule = Rule(metric="rms_error", near=0.0022, rel=0.25)
    assert judge(rule, 0.05, _sample([0.0017, 0.0018, 0.0016])).outcome == HOLDS  # 0.0017: 23 % off
    assert judge(rule, 0.05, _sample([0.0016, 0.0015, 0.0016])).outcome == FAILS  # 27 % off
    assert judge(rule, 0.05, _sample([None, None, 0.0022])).outcome == FAILS  # median: never


def test_divergence_fraction():
    rule = Rule(diverged_fraction={"max": 0.2})
    runs = _sample([math.nan] * 5, [OK, OK, OK, OK, DIVERGED])
    out = judge(rule, 0.05, runs)
    assert out.outcome == HOLDS and out.value == 0.2 and out.statistic == "diverged_fraction"
    runs = _sample([math.nan] * 5, [OK, OK, OK, DIVERGED, DIVERGED])
    assert judge(rule, 0.05, runs).outcome == FAILS
    runs = _sample([math.nan] * 3, [OK, DIVERGED, FAILED])  # a failed run is no evidence
    assert judge(rule, 0.05, runs).value == 0.5


def test_comparison_each_outcome():
    rule = Rule(metric="rms_error", better_than="pid")
    base = _sample([1.0] * 6)
    lower = judge(rule, 0.05, _sample([0.5, 0.6, 0.4, 0.7, 0.5, 0.45]), base)
    assert lower.outcome == HOLDS and lower.p_value == pytest.approx(2.0 ** -6) and lower.lower == 6
    assert lower.value == pytest.approx(0.5) and lower.baseline_value == 1.0
    assert lower.difference == pytest.approx(-0.5) and lower.ci95[0] <= -0.5 <= lower.ci95[1]
    higher = judge(rule, 0.05, _sample([1.5, 1.6, 1.4, 1.7, 1.5, 1.45]), base)
    assert higher.outcome == FAILS and higher.p_value == pytest.approx(2.0 ** -6)
    mixed = judge(rule, 0.05, _sample([0.5, 1.5, 0.4, 1.7, 0.9, 1.1]), base)
    assert mixed.outcome == UNCLEAR and mixed.p_value == mixed.p_lower
    tied = judge(rule, 0.05, base, base)
    assert tied.outcome == UNCLEAR and tied.nonzero == 0 and tied.p_value is None and tied.difference == 0.0
    # both never settle on every seed: all tied, inconclusive, not "does not hold"
    nevers = _sample([None] * 6)
    assert judge(rule, 0.05, nevers, nevers).outcome == UNCLEAR
    # diverged pairs: worse than a value and than never, whatever the numbers
    diverged = _sample([math.nan] * 6, [DIVERGED] * 6)
    assert judge(rule, 0.05, diverged, base).outcome == FAILS
    assert judge(rule, 0.05, diverged, nevers).outcome == FAILS
    assert judge(rule, 0.05, nevers, diverged).outcome == HOLDS


def test_comparison_needs_the_same_seeds():
    with pytest.raises(ValueError):
        judge(Rule(metric="rms_error", better_than="pid"), 0.05, _sample([1.0, 2.0]), _sample([1.0]))


def test_plant_and_verdict_over_plants():
    def o(outcome):
        return rules.LoopOutcome(outcome, 1, 0, None, None)

    assert plant_outcome({"a": o(HOLDS), "b": o(HOLDS)}) == HOLDS
    assert plant_outcome({"a": o(HOLDS), "b": o(UNCLEAR)}) == UNCLEAR
    assert plant_outcome({"a": o(UNCLEAR), "b": o(FAILS)}) == FAILS
    assert combine({"ideal": HOLDS, "mujoco": HOLDS}) == "holds"
    assert combine({"ideal": FAILS, "mujoco": FAILS}) == "does not hold"
    assert combine({"ideal": UNCLEAR, "mujoco": UNCLEAR}) == "inconclusive"
    assert combine({"ideal": HOLDS, "mujoco": FAILS}) == "holds only on the ideal twin"
    assert combine({"ideal": FAILS, "mujoco": HOLDS}) == "holds only under MuJoCo"
    assert combine({"ideal": HOLDS, "mujoco": UNCLEAR}) == "holds on the ideal twin, inconclusive under MuJoCo"
    assert combine({"ideal": FAILS, "mujoco": UNCLEAR}) == "does not hold on the ideal twin, inconclusive under MuJoCo"
    assert (combine({"ideal": HOLDS, "mujoco": FAILS, "contact": FAILS}) == "holds only on the ideal twin")
    assert (combine({"ideal": HOLDS, "mujoco": FAILS, "contact": HOLDS})
            == "holds only on the ideal twin and on contact")


def test_samples_read_runs_and_combine_loops():
    from ecpid.sim.results import ControllerRun
    from ecpid.studies.audit.samples import sample

    def run(diverged=False, pan=None, tilt=None, segments=None):
        return ControllerRun("c", np.zeros(0), {}, diverged=diverged,
                             metrics={"pan": {"rms_error": pan, "settling_time": None},
                                      "tilt": {"rms_error": tilt}},
                             segments=segments or {})

    runs = [(0, run(pan=0.3, tilt=0.4)), (1, run(diverged=True)), (2, None), (3, run(pan=0.1, tilt=None))]
    combined = sample(runs, ["pan", "tilt"], "rms_error", combine="rms")
    assert combined.seeds == (0, 1, 2, 3)
    assert combined.values[0] == pytest.approx(0.5)  # sqrt(0.3^2 + 0.4^2)
    assert list(combined.status) == [OK, DIVERGED, FAILED, NEVER]  # a loop without a value: none
    assert list(sample(runs, ["pan"], "rms_error").status) == [OK, DIVERGED, FAILED, OK]
    steps = {"pan": [{"settling_time": 1.5}, {"settling_time": float("nan")}]}
    stepped = sample([(0, run(pan=0.1, segments=steps))] * 3, ["pan"], "settling_time", segment=0)
    assert list(stepped.values) == [1.5] * 3
    later = sample([(0, run(pan=0.1, segments=steps))], ["pan"], "settling_time", segment=1)
    assert list(later.status) == [NEVER]  # never settled after the second step
    assert list(sample([(0, run(pan=0.1, segments=steps))], ["pan"], "settling_time", segment=5).status) == [NEVER]

