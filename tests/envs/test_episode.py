"""ecpid.envs.episode through the Gymnasium environment: an agent that computes what a
controller would computes what ``ecpid run`` computes, bit for bit; the reward, the end
of an episode, its seeds."""

import math
from pathlib import Path

import numpy as np
import pytest

import ecpid
from ecpid.controllers.policy import MLP
from ecpid.experiment.runner import build_controllers

ARM = Path(__file__).resolve().parents[2] / "examples" / "two_link_arm" / "arm_step.toml"
SERIES = ("setpoint", "measured", "error", "command", "applied")
#: Every way a controller's view of the plant differs from the plant: noise, delays, offsets.
NOISY = {"disturbances": [
    {"type": "sensor_noise", "loop": "pan", "std": 0.002},
    {"type": "sensor_delay", "loop": "tilt", "steps": 3},
    {"type": "actuator_delay", "loop": "pan", "steps": 2},
    {"type": "actuator_noise", "loop": "tilt", "std": 0.05},
    {"type": "actuator_offset", "loop": "pan", "signal": {"type": "constant", "value": 0.3}},
]}


def drive(env, act, seed):
    """Run one episode of ``env`` with ``act(observation) -> action``; the rewards."""
    obs, info = env.reset(seed=seed)
    assert info["seed"] == seed
    rewards = []
    while True:
        obs, reward, terminated, truncated, info = env.step(act(obs))
        rewards.append(reward)
        if terminated or truncated:
            return rewards, terminated, info


def assert_same_traces(run, reference, loops):
    assert run.steps_done == reference.steps_done and run.diverged == reference.diverged
    for loop in loops:
        for series in SERIES:
            a, b = getattr(run.loops[loop], series), getattr(reference.loops[loop], series)
            assert np.array_equal(a, b, equal_nan=True), (loop, series, np.flatnonzero(a != b)[:5])


def siso_agent(controllers, env):
    """The agent that computes, on each loop of the action, what ``controllers`` (one per
    scenario loop) compute, told the same limits as in a run."""
    names = list(env.scenario.loops)
    mine = [controllers[names.index(loop)] for loop in env.layout.loops]
    for controller, low, high in zip(mine, env.layout.low, env.layout.high):
        controller.set_actuator_limits(low, high)
    return lambda obs: np.array([c.update(obs[3 * i], obs[3 * i + 1]) for i, c in enumerate(mine)])


@pytest.mark.parametrize("controller", ["pid_aw", "pid", "ecpidunn_ref"])
def test_a_single_loop_controller_through_the_env_is_its_ecpid_run(controller):
    scenario = ecpid.load_scenario("pan_tilt_step", {"duration": 1.5, **NOISY})
    env = ecpid.make_env(scenario)
    drive(env, siso_agent(build_controllers(scenario.model_copy(update={"seed": 4}), controller), env), seed=4)
    reference = ecpid.run(scenario, controllers=[controller], seed=4).runs[controller]
    assert_same_traces(env.run, reference, scenario.loops)


def test_the_lqr_through_the_env_is_its_ecpid_run():
    scenario = ecpid.load_scenario("pan_tilt_step", {"duration": 1.0, **NOISY})
    env = ecpid.make_env(scenario, observe=["pan_rate", "tilt_rate"])
    lqr = build_controllers(scenario, "lqr")[0]
    lqr.set_actuator_limits(np.stack([env.layout.low, env.layout.high], axis=1))
    drive(env, lambda obs: lqr.update(obs[[0, 3]], obs[[1, 4]], obs[6:]), seed=0)
    assert_same_traces(env.run, ecpid.run(scenario, controllers=["lqr"]).runs["lqr"], scenario.loops)


def test_a_loop_held_by_a_named_controller_runs_as_in_ecpid_run():
    # The car's speed held by pid_aw (its [env] table), the agent steering like pid_aw.
    scenario = ecpid.load_scenario("ackermann_step", {"duration": 2.0})
    env = ecpid.make_env(scenario)
    assert env.layout.loops == ("yaw",) and env.layout.held == {"speed": "pid_aw"}
    drive(env, siso_agent(build_controllers(scenario, "pid_aw"), env), seed=0)
    assert_same_traces(env.run, ecpid.run(scenario, controllers=["pid_aw"]).runs["pid_aw"], scenario.loops)


def test_a_users_model_with_a_randomised_mass_through_the_env_is_its_ecpid_run():
    scenario = ecpid.load_scenario(ARM, {"duration": 0.5})
    env = ecpid.make_env(scenario)
    for seed in (1, 2):  # the forearm's mass is drawn per seed: a plant per seed
        drive(env, siso_agent(build_controllers(ecpid.load_scenario(ARM, {"duration": 0.5, "seed": seed}), "pid"),
                              env), seed=seed)
        assert_same_traces(env.run, ecpid.run(scenario, controllers=["pid"], seed=seed).runs["pid"], scenario.loops)


def test_a_policy_sees_in_ecpid_run_exactly_the_envs_observation(tmp_path):
    rng = np.random.default_rng(5)
    mlp = MLP([rng.normal(0, 0.5, (6, 8)), rng.normal(0, 0.5, (2, 6))], [rng.normal(0, 0.1, 6), np.zeros(2)],
              loops=["pan", "tilt"], observe=["pan_rate", "tilt_rate"], output_activation="tanh",
              action_scale=np.array([3.0, 2.0]))
    mlp.save(tmp_path / "policy.npz")
    (tmp_path / "s.toml").write_text('extends = "pan_tilt_step"\nduration = 1.0\n[controllers.net]\nkind = "policy"\n'
                                     'policy = "policy.npz"\ndrives = ["pan", "tilt"]\n'
                                     'observe = ["pan_rate", "tilt_rate"]\n')
    scenario = ecpid.load_scenario(tmp_path / "s.toml", NOISY)
    env = ecpid.make_env(scenario)
    drive(env, mlp, seed=0)
    assert_same_traces(env.run, ecpid.run(scenario, controllers=["net"]).runs["net"], scenario.loops)


def test_the_reward_is_the_normalised_squared_error_and_effort_of_the_next_state():
    scenario = ecpid.load_scenario("pan_tilt_step", {"duration": 0.8})
    env = ecpid.make_env(scenario, reward={"effort": 0.5})
    rng = np.random.default_rng(0)
    rewards, terminated, info = drive(env, lambda obs: rng.uniform(-30, 30, 2), seed=0)  # saturated too
    assert not terminated and len(rewards) == scenario.n_control_steps and math.isclose(info["time"], 0.8)
    run = env.run
    error = np.stack([run.loops[l].error for l in ("pan", "tilt")])
    applied = np.stack([run.loops[l].applied for l in ("pan", "tilt")])
    assert np.all(np.abs(applied) <= 20.0)  # saturated to the torque limits, as in a run
    ranges = np.array([[0.5], [0.3]])  # the steps' heights
    expected = -(np.sum((error[:, 1:] / ranges) ** 2, axis=0) + 0.5 * np.sum((applied[:, :-1] / 20.0) ** 2, axis=0))
    np.testing.assert_allclose(rewards[:-1], expected, rtol=1e-12)


def test_an_episode_ends_at_the_duration_with_the_state_then():
    env = ecpid.make_env("pan_tilt_step", {"duration": 0.05})
    obs, _ = env.reset(seed=0)
    for k in range(5):
        obs, reward, terminated, truncated, info = env.step(np.array([20.0, -20.0]))
        assert truncated == (k == 4) and not terminated
    plant = env._episode.plant
    pan, tilt = plant.reader("pan")(), plant.reader("tilt")()
    assert obs[1] == pan and obs[4] == tilt and obs[0] == 0.0 and obs[2] == -pan  # the setpoint held at 0
    assert obs[6] == plant.reader("pan_rate")() and pan > env.run.loops["pan"].measured[-1] > 0.0
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2))


def test_a_divergence_terminates_with_the_reason():
    # Algorithm 1 holding the tilt diverges at 0.57 s (the scenario's expectation).
    env = ecpid.make_env("pan_tilt_step", controllers={"tilt": "ecpidunn"})
    rewards, terminated, info = drive(env, lambda obs: np.zeros(1), seed=0)
    assert terminated and "reason" in info
    assert info["reason"].startswith("loop 'tilt': controller output is not finite")
    assert env.run.diverged and 0.5 < env.run.diverged_at < 0.7 and len(rewards) == round(env.run.diverged_at / 0.01) + 1


def test_reset_seeds_follow_gymnasium_and_the_scenario():
    env = ecpid.make_env("pan_tilt_step", {"duration": 0.1})
    assert env.reset(seed=7)[1]["seed"] == 7
    drawn = [env.reset()[1]["seed"] for _ in range(3)]
    env.reset(seed=7)
    assert [env.reset()[1]["seed"] for _ in range(3)] == drawn and len(set(drawn)) == 3
    dm = ecpid.make_dm_env("pan_tilt_step", {"duration": 0.1}, seed=7)
    seeds = []
    for _ in range(4):
        dm.reset()
        seeds.append(dm.seed)
    assert seeds == [7, *drawn]  # the same episodes as the Gymnasium environment's
