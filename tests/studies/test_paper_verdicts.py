"""The paper's verdicts over the seeds (docs/reproduce, written by ``ecpid reproduce``)
against the seed-0 rules they replaced: each changed verdict named, with why, and every
other one still what the seed-0 rule gives on the same runs' seed 0.

No simulation: it reads ``docs/reproduce/verdicts.json`` and ``values.json`` (every
per-seed value judged) and re-judges them, with the audit's rules over the seeds and
with the old rule on seed 0 alone.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ecpid.studies.audit.loading import claims_dir
from ecpid.studies.audit.rules import FAILS, HOLDS, combine, judge_plant
from ecpid.studies.audit.samples import Sample
from ecpid.studies.audit.schema import ClaimsFile
from ecpid.studies.audit.statistics import DIVERGED, FAILED, NEVER, OK

DOCS = Path(__file__).resolve().parents[2] / "docs" / "reproduce"
STATUS = {"ok": OK, "never": NEVER, "diverged": DIVERGED, "failed": FAILED}

#: The seed-0 report's verdicts (docs/reproduce before issue 19: one run per claim and
#: plant, seed 0; "no training" over 100 seeds), by the claims that replace each.
SEED0 = {
    ("zero-overshoot", "ecpidunn"): "does not hold", ("zero-overshoot", "ecpidunn_ref"): "does not hold",
    ("faster-settling", "ecpidunn"): "does not hold", ("faster-settling", "ecpidunn_ref"): "does not hold",
    ("critically-damped", "ecpidunn"): "does not hold", ("critically-damped", "ecpidunn_ref"): "does not hold",
    ("critically-damped", "ecpidunn_tuned"): "does not hold",
    ("lower-rms", "ecpidunn"): "does not hold", ("lower-rms", "ecpidunn_ref"): "holds only on the ideal twin",
    ("lower-rms-tuned", "ecpidunn_tuned"): "does not hold",
    ("no-training-pan-tilt", "ecpidunn"): "does not hold",
    ("no-training-pan-tilt", "ecpidunn_ref"): "holds only on the ideal twin",
    ("no-training-car", "ecpidunn"): "does not hold", ("no-training-car", "ecpidunn_ref"): "holds only on the ideal twin",
}
#: Verdicts that changed from the seed-0 version, and why (the report's numbers say so).
CHANGED = {
    # Neither the reference law nor the textbook PID settles the yaw step within its
    # segment on any plant and seed (nor the speed under MuJoCo): every pair is tied at
    # "never", so the paired test has no evidence either way. The seed-0 rule counted
    # "both never settle" as the claim failing.
    ("faster-settling", "ecpidunn_ref"): "inconclusive",
}
#: Claims the seed-0 report had no verdict for: the halves of its conjunctive rules now
#: judged on their own (the rise the "0 %" needs; "no training": no seed diverges), and
#: the figures the paper reports, judged as references.
NEW = {("rises", "ecpidunn"), ("rises", "ecpidunn_ref"),
       ("never-diverges-pan-tilt", "ecpidunn"), ("never-diverges-pan-tilt", "ecpidunn_ref"),
       ("never-diverges-car", "ecpidunn"), ("never-diverges-car", "ecpidunn_ref"),
       ("reported-rms", "ecpidunn"), ("reported-rms", "ecpidunn_ref"), ("reported-rms-pid", "pid")}


@pytest.fixture(scope="module")
def paper():
    import tomllib

    verdicts = json.loads((DOCS / "verdicts.json").read_text())
    values = json.loads((DOCS / "values.json").read_text())
    model = ClaimsFile.model_validate(tomllib.loads((claims_dir() / "ecpidunn_paper.toml").read_text()))
    return verdicts, values, model


def _sample(entry, seeds) -> Sample | None:
    if entry is None:
        return None
    return Sample(tuple(seeds), np.array([math.nan if v is None else v for v in entry["values"]]),
                  np.array([STATUS[s] for s in entry["status"]], np.int8))


def _phrases(model):
    from ecpid.studies.audit.rules import plant_phrase

    return {p: plant_phrase(p, entry) for p, entry in model.plants.items()}


def _seed0_outcome(rule, mine: Sample, base: Sample | None) -> str:
    """The seed-0 rules: one run decides; a diverged run or a missing value never meets a claim."""
    x, xs = mine.values[0], mine.status[0]
    if rule.form == "divergence":
        return FAILS if xs == DIVERGED else HOLDS
    if xs != OK:
        return FAILS
    if rule.form == "comparison":
        y, ys = base.values[0], base.status[0]
        return HOLDS if ys != OK or x < y else FAILS
    if rule.form == "reference":
        return HOLDS if abs(x - rule.near) <= rule.rel * abs(rule.near) else FAILS
    return HOLDS if (x <= rule.max if rule.max is not None else x >= rule.min) else FAILS


def test_every_verdict_is_accounted_for(paper):
    verdicts, _, _ = paper
    keys = {(c["id"], c["controller"]) for c in verdicts["claims"]}
    assert keys == set(SEED0) | NEW and not set(SEED0) & NEW
    assert set(CHANGED) <= set(SEED0)
    assert verdicts["seeds"] == 50


def test_the_verdicts_are_the_rules_over_the_stored_values(paper):
    verdicts, values, model = paper
    rules = {c.id: c.rule for c in model.claims}
    for entry, claim in zip(values["claims"], verdicts["claims"]):
        assert (entry["id"], entry["controller"]) == (claim["id"], claim["controller"])
        plants = {}
        for plant, loops in entry["plants"].items():
            samples = {k: (_sample(x["controller"], values["seeds"]), _sample(x["baseline"], values["seeds"]))
                       for k, x in loops.items()}
            plants[plant] = judge_plant(rules[claim["id"]], model.alpha, samples)
            assert plants[plant].outcome == claim["plants"][plant]["outcome"]
        assert combine({p: r.outcome for p, r in plants.items()}, _phrases(model)) == claim["verdict"]


def test_each_changed_verdict_is_named_and_the_others_agree_with_the_seed0_rule(paper):
    verdicts, values, model = paper
    rules = {c.id: c.rule for c in model.claims}
    by = {(c["id"], c["controller"]): c for c in verdicts["claims"]}
    for entry in values["claims"]:
        key = (entry["id"], entry["controller"])
        rule = rules[entry["id"]]
        outcomes = {}
        for plant, loops in entry["plants"].items():
            loop_outcomes = [_seed0_outcome(rule, _sample(x["controller"], values["seeds"]),
                                            _sample(x["baseline"], values["seeds"])) for x in loops.values()]
            outcomes[plant] = HOLDS if all(o == HOLDS for o in loop_outcomes) else FAILS
        seed0 = combine(outcomes, _phrases(model))
        new = by[key]["verdict"]
        if key in CHANGED:
            assert new == CHANGED[key] != SEED0[key] == seed0, key
        elif key in SEED0:
            assert new == SEED0[key] == seed0, (key, new, seed0)
        else:
            assert new == seed0, (key, new, seed0)  # a new claim: over the seeds as on seed 0
