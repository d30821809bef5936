"""The verdict rules of ``ecpid reproduce``, on hand-made evidence (no simulation)."""

from __future__ import annotations

import math

from ecpid.studies.reproduce import claims
from ecpid.studies.reproduce.evidence import Record, Reproduction, Sweep
from ecpid.studies.reproduce.settings import (PAN_TILT_STEP, STEP_SCENARIOS, TABLE_SCENARIO,
                                              make_settings)


def test_combine_names_every_case():
    assert claims.combine({"ideal": True, "mujoco": True}) == "holds"
    assert claims.combine({"ideal": True, "mujoco": False}) == "holds only on the ideal twin"
    assert claims.combine({"ideal": False, "mujoco": True}) == "holds only under MuJoCo"
    assert claims.combine({"ideal": False, "mujoco": False}) == "does not hold"
    assert claims.combine({"ideal": None, "mujoco": True}) == "holds under MuJoCo (ideal twin not run)"


def _record(scenario, controller, diverged=False, **loops):
    return Record(scenario, "mujoco", controller, 0, diverged, 1.0 if diverged else None,
                  "output not finite" if diverged else None, {} if diverged else loops)


def _fake(records):
    rep = Reproduction(make_settings(quick=True), {"ideal": "x", "mujoco": None}, [], {}, {}, {})
    rep.records = {(r.scenario, r.plant, r.controller): r for r in records}
    return rep


def test_zero_overshoot_needs_the_response_to_rise():
    never_rises = {"rise_time": math.nan, "settling_time": math.nan, "overshoot_pct": 0.0}
    clean = {"rise_time": 3.0, "settling_time": 5.0, "overshoot_pct": 0.4}
    rep = _fake([_record(TABLE_SCENARIO, "a", speed=never_rises, yaw=clean),
                 _record(TABLE_SCENARIO, "b", speed=clean, yaw=clean),
                 _record(TABLE_SCENARIO, "c", speed=clean, yaw={**clean, "overshoot_pct": 0.6}),
                 _record(TABLE_SCENARIO, "d", diverged=True)])
    assert claims.claim_zero_overshoot(rep, "a", "mujoco")[0] is False
    assert claims.claim_zero_overshoot(rep, "b", "mujoco")[0] is True
    assert claims.claim_zero_overshoot(rep, "c", "mujoco")[0] is False  # 0.6 % does not round to 0 %
    ok, text = claims.claim_zero_overshoot(rep, "d", "mujoco")
    assert ok is False and "diverged" in text


def test_faster_settling_against_a_pid_that_never_settles():
    settles = {"rise_time": 1.0, "settling_time": 4.0, "overshoot_pct": 0.0}
    never = {"rise_time": 1.0, "settling_time": math.nan, "overshoot_pct": 10.0}
    slow = {**settles, "settling_time": 9.0}
    rep = _fake([_record(TABLE_SCENARIO, "pid", speed=never, yaw=slow),
                 _record(TABLE_SCENARIO, "fast", speed=settles, yaw=settles),
                 _record(TABLE_SCENARIO, "neither", speed=never, yaw=settles),
                 _record(TABLE_SCENARIO, "slower", speed=settles, yaw={**settles, "settling_time": 9.5})])
    assert claims.claim_faster_settling(rep, "fast", "mujoco")[0] is True
    assert claims.claim_faster_settling(rep, "neither", "mujoco")[0] is False  # both never settle
    assert claims.claim_faster_settling(rep, "slower", "mujoco")[0] is False


def test_tuned_ecpidunn_is_compared_with_the_tuned_pid():
    step = {"rise_time": 1.0, "overshoot_pct": 0.0}
    rep = _fake([_record(TABLE_SCENARIO, "pid", speed={**step, "settling_time": 9.0},
                         yaw={**step, "settling_time": 9.0}),
                 _record(TABLE_SCENARIO, "pid_tuned", speed={**step, "settling_time": 2.0},
                         yaw={**step, "settling_time": 2.0}),
                 _record(TABLE_SCENARIO, "ecpidunn_tuned", speed={**step, "settling_time": 3.0},
                         yaw={**step, "settling_time": 3.0})])
    ok, text = claims.claim_faster_settling(rep, "ecpidunn_tuned", "mujoco")
    assert ok is False and "pid_tuned" in text  # faster than pid, slower than pid_tuned
    del rep.records[TABLE_SCENARIO, "mujoco", "pid_tuned"]  # no tuned PID: the paper's PID
    assert claims.claim_faster_settling(rep, "ecpidunn_tuned", "mujoco")[0] is True


def test_no_training_counts_seeds_that_work():
    settles = {"rise_time": 1.0, "settling_time": 4.0, "overshoot_pct": 0.0, "rms_error": 0.1}
    never = {**settles, "settling_time": math.nan}
    records = []
    for seed in range(20):
        for scenario in STEP_SCENARIOS:
            loops = {"a": never if (seed == 0 and scenario == PAN_TILT_STEP) else settles}
            records.append(Record(scenario, "mujoco", "ecpidunn_ref", seed, False, None, None, loops))
    rep = _fake([])
    rep.seeds = {"x": Sweep("x", "x", records, None, 0, 0, 0)}
    ok, text = claims.claim_no_training(rep, "ecpidunn_ref", "mujoco")
    assert ok is True and "19 of 20 seeds" in text  # 95 % is enough
    records[2].metrics = {"a": never}  # seed 1 fails too: 90 %
    assert claims.claim_no_training(rep, "ecpidunn_ref", "mujoco")[0] is False
    records[2].metrics, records[3].diverged = {"a": settles}, True  # one divergence is too many
    assert claims.claim_no_training(rep, "ecpidunn_ref", "mujoco")[0] is False


def test_no_training_applies_to_the_untrained_modes_only():
    rep = _fake([])
    assert claims.claim_no_training(rep, "ecpidunn_tuned", "mujoco") == (None, "not swept over seeds")
    assert claims.claim_no_training(rep, "ecpidunn_ref", "mujoco") == (None, "no seed runs")


def test_a_claim_on_a_missing_controller_is_not_evaluated():
    rep = _fake([_record(TABLE_SCENARIO, "pid", speed={}, yaw={})])
    ok, text = claims.claim_zero_overshoot(rep, "ecpidunn", "mujoco")
    assert ok is None and TABLE_SCENARIO in text
