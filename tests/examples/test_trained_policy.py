"""examples/trained_policy: the training script (seeded, on a tiny budget), the shipped
policy in its scenarios, and the conclusions the README and docs/environments.md draw
from the measured table."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

import ecpid
from ecpid.controllers.policy import MLP

FOLDER = Path(__file__).resolve().parents[2] / "examples" / "trained_policy"
COMPARED = ["trained", "ecpidunn_ref", "ecpidunn_tuned", "pid_tuned", "lqr"]


def _train_module():
    spec = importlib.util.spec_from_file_location("trained_policy_train", FOLDER / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_training_is_seeded_and_saves_a_policy_the_scenario_runs(tmp_path):
    train = _train_module()
    budget = dict(iterations=2, directions=2, top=1, step_size=0.03, noise=0.05, hidden=4, duration=0.2,
                  variants_count=2, report=lambda line: None)
    first, history = train.train(seed=1, **budget)
    again, _ = train.train(seed=1, **budget)
    other, _ = train.train(seed=2, **budget)
    assert len(history) == 2 and all(math.isfinite(h) for h in history)
    obs = np.linspace(-1.0, 1.0, 8)
    assert np.array_equal(first(obs), again(obs)) and not np.array_equal(first(obs), other(obs))
    loaded = MLP.load(first.save(tmp_path / "policy.npz"))
    assert loaded.loops == ("pan", "tilt") and loaded.observe == ("pan_rate", "tilt_rate")
    assert np.array_equal(loaded(obs), first(obs))


def test_the_shipped_policy_is_the_layout_of_its_scenario():
    policy = MLP.load(FOLDER / "policy.npz")
    scenario = ecpid.load_scenario(FOLDER / "pan_tilt_policy.toml")
    entry = scenario.controllers["trained"]
    assert (list(policy.loops), list(policy.observe)) == (entry.drives, entry.observe)
    assert [w.shape for w in policy.weights] == [(8, 8), (2, 8)]  # the README's 90 parameters
    assert sum(w.size + b.size for w, b in zip(policy.weights, policy.biases)) == 90
    assert ecpid.load_scenario(FOLDER / "pan_tilt_policy_ideal.toml").plant == "ideal"


@pytest.fixture(scope="module")
def compared():
    return {plant: ecpid.run(ecpid.load_scenario(FOLDER / name), controllers=COMPARED).metrics
            for plant, name in (("mujoco", "pan_tilt_policy.toml"), ("ideal", "pan_tilt_policy_ideal.toml"))}


@pytest.mark.slow
def test_the_measured_table_and_its_conclusions(compared):
    mujoco, ideal = compared["mujoco"], compared["ideal"]
    # The table's values (seed 0), to 1 %: a change of the policy, physics or metrics shows up.
    assert mujoco["trained"]["pan"]["rms_error"] == pytest.approx(0.0433, rel=0.01)
    assert mujoco["trained"]["tilt"]["rms_error"] == pytest.approx(0.0496, rel=0.01)
    assert ideal["trained"]["pan"]["rms_error"] == pytest.approx(0.0424, rel=0.01)
    for plant in (mujoco, ideal):
        trained = plant["trained"]
        for loop in ("pan", "tilt"):
            # Training helps against the untrained networks ...
            assert trained[loop]["rms_error"] < plant["ecpidunn_tuned"][loop]["rms_error"]
            assert trained[loop]["rms_error"] < 1.05 * plant["ecpidunn_ref"][loop]["rms_error"]
            # ... but never settles (its offsets), where the tuned PID and the LQR do.
            assert math.isnan(trained[loop]["settling_time"])
            assert plant["pid_tuned"][loop]["settling_time"] < 1.1 and plant["lqr"][loop]["settling_time"] < 0.5
    # Trained under MuJoCo, it does the same on the ideal equations; the untrained law does not.
    assert ideal["trained"]["pan"]["rms_error"] == pytest.approx(mujoco["trained"]["pan"]["rms_error"], rel=0.03)
    assert mujoco["ecpidunn_ref"]["pan"]["rms_error"] > 3 * ideal["ecpidunn_ref"]["pan"]["rms_error"]
