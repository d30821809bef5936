"""The paper's claims and the rules that decide them, as pure functions of the evidence.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.studies.reproduce.claims``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ecpid.studies.reproduce.evidence import (STEP_KEYS, Record, Reproduction, Verdict, cell,
                                              describe_divergence, finite, pan_tilt_rms)
from ecpid.studies.reproduce.settings import (BASELINE, CAR_SCENARIOS, PAN_TILT_DISTURBED, PAN_TILT_STEP,
                                              PLANTS, STEP_SCENARIOS, TABLE_SCENARIO, TUNED_BASELINES,
                                              TYRE_VARIANT, UNTRAINED)

#: Largest overshoot (%) that the paper's "0 %" rounds from.
ZERO_OVERSHOOT_PCT = 0.5
#: Largest overshoot (%) of a "nearly critically damped" step response.
NEAR_CRITICAL_OVERSHOOT_PCT = 5.0
#: Fraction of seeds that must give a working (settling) controller.
SEED_SUCCESS_FRACTION = 0.95

#: The paper's Table 2 (units not stated; seconds assumed), by loop.
PAPER_TABLE2 = {
    "Classical PID": {"yaw": {"rise_time": 9.8, "settling_time": 14.5, "overshoot_pct": 66.0},
                      "speed": {"rise_time": 6.71, "settling_time": 5.6, "overshoot_pct": 19.4}},
    "EC-PIDUNN": {"yaw": {"rise_time": 9.65, "settling_time": 1.9, "overshoot_pct": 0.0},
                  "speed": {"rise_time": 6.65, "settling_time": 3.7, "overshoot_pct": 0.0}},
}
#: The authors' reported RMS tracking error with disturbance (rad).
PAPER_PAN_TILT_RMS = {"Classical PID": 0.0233, "EC-PIDUNN": 0.0022}

#: An outcome and the evidence behind it; None: the claim does not apply (not run).
Outcome = tuple[bool | None, str]


def combine(outcomes: dict[str, bool | None]) -> str:
    """The verdict of a claim from its per-plant outcomes (see the module docstring)."""
    ideal, mujoco = outcomes.get("ideal"), outcomes.get("mujoco")
    if ideal is None and mujoco is None:
        return "not evaluated"
    if ideal is None:
        return ("holds" if mujoco else "does not hold") + " under MuJoCo (ideal twin not run)"
    if mujoco is None:
        return ("holds" if ideal else "does not hold") + " on the ideal twin (MuJoCo not run)"
    if ideal and mujoco:
        return "holds"
    if ideal:
        return "holds only on the ideal twin"
    if mujoco:
        return "holds only under MuJoCo"
    return "does not hold"


_NOT = {"rise_time": "never reached 90 %", "settling_time": "never settled", "overshoot_pct": "no overshoot value"}
_UNIT = {"rise_time": "s", "settling_time": "s", "overshoot_pct": "%"}


def _step_text(record: Record, loop: str, metrics=STEP_KEYS) -> str:
    parts = [f"{m.split('_')[0]} {cell(record.get(loop, m), _UNIT[m])}" if finite(record.get(loop, m))
             else _NOT[m] for m in metrics]
    return f"{loop}: " + ", ".join(parts)


def _missing(scenario: str, *records) -> str | None:
    if any(r is None for r in records):
        return f"not a controller of {scenario}"
    return None


def baseline(rep: Reproduction, scenario: str, controller: str) -> str:
    """The PID a controller is compared with on ``scenario`` (see ``TUNED_BASELINES``)."""
    tuned = TUNED_BASELINES.get(controller)
    if tuned is not None and any((scenario, p, tuned) in rep.records for p in PLANTS):
        return tuned
    return BASELINE


def claim_zero_overshoot(rep: Reproduction, controller: str, plant: str) -> Outcome:
    record = rep.record(TABLE_SCENARIO, plant, controller)
    if _missing(TABLE_SCENARIO, record):
        return None, _missing(TABLE_SCENARIO, record)
    if record.diverged:
        return False, describe_divergence(record)
    ok = all(finite(record.get(loop, "rise_time")) and record.get(loop, "overshoot_pct") <= ZERO_OVERSHOOT_PCT
             for loop in ("speed", "yaw"))
    return ok, "; ".join(_step_text(record, loop, ("overshoot_pct", "rise_time")) for loop in ("speed", "yaw"))


def claim_faster_settling(rep: Reproduction, controller: str, plant: str) -> Outcome:
    base_name = baseline(rep, TABLE_SCENARIO, controller)
    record = rep.record(TABLE_SCENARIO, plant, controller)
    base = rep.record(TABLE_SCENARIO, plant, base_name)
    if _missing(TABLE_SCENARIO, record, base):
        return None, _missing(TABLE_SCENARIO, record, base)
    if record.diverged:
        return False, describe_divergence(record)
    ok, parts = True, []
    for loop in ("speed", "yaw"):
        mine = record.get(loop, "settling_time")
        theirs = None if base.diverged else base.get(loop, "settling_time")
        ok &= finite(mine) and (not finite(theirs) or mine < theirs)
        parts.append(f"{loop}: {cell(mine, 's', 'never settled')} vs {base_name} "
                     f"{'diverged' if base.diverged else cell(theirs, 's', 'never settled')}")
    return ok, "; ".join(parts)


def claim_critically_damped(rep: Reproduction, controller: str, plant: str) -> Outcome:
    record = rep.record(PAN_TILT_STEP, plant, controller)
    if _missing(PAN_TILT_STEP, record):
        return None, _missing(PAN_TILT_STEP, record)
    if record.diverged:
        return False, describe_divergence(record)
    ok = all(finite(record.get(loop, "rise_time"))
             and record.get(loop, "overshoot_pct") <= NEAR_CRITICAL_OVERSHOOT_PCT
             and finite(record.get(loop, "settling_time")) for loop in ("pan", "tilt"))
    return ok, "; ".join(_step_text(record, loop, ("overshoot_pct", "settling_time")) for loop in ("pan", "tilt"))


def claim_lower_rms(rep: Reproduction, controller: str, plant: str) -> Outcome:
    base_name = baseline(rep, PAN_TILT_DISTURBED, controller)
    record = rep.record(PAN_TILT_DISTURBED, plant, controller)
    base = rep.record(PAN_TILT_DISTURBED, plant, base_name)
    if _missing(PAN_TILT_DISTURBED, record, base):
        return None, _missing(PAN_TILT_DISTURBED, record, base)
    if record.diverged:
        return False, describe_divergence(record)
    mine, theirs = pan_tilt_rms(record), pan_tilt_rms(base)
    ok = finite(mine) and (not finite(theirs) or mine < theirs)
    return ok, (f"RMS {cell(mine, 'rad')} vs {base_name} {cell(theirs, 'rad', 'diverged')} "
                f"(authors: 0.0022 vs 0.0233 rad)")


def claim_no_training(rep: Reproduction, controller: str, plant: str) -> Outcome:
    if controller not in UNTRAINED:
        return None, "not swept over seeds"
    def plant_of(scenario: str) -> str:  # the tyre variant is the car's: pan-tilt runs stay MuJoCo's
        return plant if plant != TYRE_VARIANT or scenario in CAR_SCENARIOS else "mujoco"

    mine = [r for sweep in rep.seeds.values() for r in sweep.records
            if r.controller == controller and r.plant == plant_of(r.scenario) and r.error is None]
    if not mine:
        return None, "no seed runs"
    diverged = sum(r.diverged for r in mine)
    seeds = sorted({r.seed for r in mine})
    works = 0
    for seed in seeds:
        step_runs = [r for r in mine if r.seed == seed and r.scenario in STEP_SCENARIOS]
        works += len(step_runs) == len(STEP_SCENARIOS) and all(
            not r.diverged and all(finite(m.get("settling_time")) for m in r.metrics.values())
            for r in step_runs)
    fraction = works / len(seeds)
    ok = diverged == 0 and fraction >= SEED_SUCCESS_FRACTION
    return ok, (f"{diverged} of {len(mine)} seed runs diverged; every step loop settled in "
                f"{works} of {len(seeds)} seeds ({100 * fraction:.0f} %)")


@dataclass(frozen=True)
class Claim:
    key: str
    statement: str  # the paper's claim, with where it is made
    rule: str  # how it is decided (short)
    figure: str  # the figure file that shows it
    evaluate: Callable[[Reproduction, str, str], Outcome]
    car: bool = True  # decided on car runs too: also evaluated with the car's other tyre model


CLAIMS: tuple[Claim, ...] = (
    Claim("zero_overshoot", "0 % overshoot on both car loops (Sec. 4.3.1, Table 2)",
          f"both loops of {TABLE_SCENARIO} rise to 90 % and overshoot <= {ZERO_OVERSHOOT_PCT:g} %",
          "car_steps.png", claim_zero_overshoot),
    Claim("faster_settling", "settles faster than classical PID on both car loops (Table 2)",
          f"settling time of both loops of {TABLE_SCENARIO} exists and is below the PID's "
          "(`pid`; `pid_tuned` for `ecpidunn_tuned`)",
          "car_steps.png", claim_faster_settling),
    Claim("critically_damped", "nearly critically damped pan-tilt response (Sec. 4.3.2, Conclusion)",
          f"both axes of {PAN_TILT_STEP} rise, overshoot <= {NEAR_CRITICAL_OVERSHOOT_PCT:g} % and settle",
          "pan_tilt_step.png", claim_critically_damped, car=False),
    Claim("lower_rms", "lower pan-tilt tracking error than classical PID with disturbance "
                       "(0.0022 vs 0.0233 rad)",
          f"RMS over both axes of {PAN_TILT_DISTURBED} below the PID's "
          "(`pid`; `pid_tuned` for `ecpidunn_tuned`)",
          "pan_tilt_error.png", claim_lower_rms, car=False),
    Claim("no_training", "no training needed: the untrained random-weight network works (Abstract)",
          f"no seed run diverges and every loop of both step scenarios settles in "
          f">= {100 * SEED_SUCCESS_FRACTION:g} % of seeds",
          "seeds_ackermann_step.png, seeds_pan_tilt_step.png", claim_no_training),
)


def evaluate_claims(rep: Reproduction) -> list[Verdict]:
    """Every claim for every EC-PIDUNN controller (untrained modes and any tuned one)."""
    verdicts = []
    targets = [c for c in rep.controllers if rep.kind(c) == "ecpidunn"]
    for claim in CLAIMS:
        for controller in targets:
            outcomes, evidence = {}, {}
            for plant in PLANTS:
                if plant not in rep.available:
                    outcomes[plant], evidence[plant] = None, "not run"
                    continue
                outcomes[plant], evidence[plant] = claim.evaluate(rep, controller, plant)
            if all(v is None for v in outcomes.values()):
                continue  # the claim does not apply to this controller
            variant = None
            if claim.car and TYRE_VARIANT in rep.variants:
                outcomes[TYRE_VARIANT], evidence[TYRE_VARIANT] = claim.evaluate(rep, controller, TYRE_VARIANT)
                variant = combine({"ideal": outcomes.get("ideal"), "mujoco": outcomes[TYRE_VARIANT]})
            verdicts.append(Verdict(claim.key, claim.statement, controller, outcomes, evidence,
                                    combine(outcomes), claim.figure, variant))
    return verdicts
