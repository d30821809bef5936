"""Checks of the arm that are not bounds, with ecpid's ``ecpid_run`` fixture (no import
needed: the plugin comes with ecpid). The scenario's own [expect] bounds are checked as
items of their own (``ecpid_scenarios`` in pyproject.toml)."""

import pytest


@pytest.mark.parametrize("seed", [0, 1, 2])  # the forearm's mass is drawn per seed
def test_the_lead_lag_raises_the_elbow_faster_than_the_pid(ecpid_run, seed):
    res = ecpid_run("arm_step.toml", seed=seed, duration=2.5)
    elbow = {name: res.metrics[name]["elbow"] for name in ("leadlag", "pid")}
    # Measured (seed 0): 0.057 s against 0.115 s.
    assert elbow["leadlag"]["rise_time"] < elbow["pid"]["rise_time"]


def test_the_lead_lag_pays_for_it_in_shoulder_overshoot(ecpid_run):
    res = ecpid_run("arm_step.toml", duration=2.5)
    shoulder = {name: res.metrics[name]["shoulder"] for name in ("leadlag", "pid")}
    # Measured (seed 0): 54 % against 0 % within 2.5 s; claimed: 10 points more at least.
    assert shoulder["leadlag"]["overshoot_pct"] > shoulder["pid"]["overshoot_pct"] + 10.0
