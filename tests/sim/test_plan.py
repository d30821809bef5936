"""ecpid.sim.plan: a run's setpoints, disturbances and noise sampled on the control grid."""

import math

import numpy as np
import pytest

from ecpid.plants.registry import make_plant
from ecpid.sim.plan import Plan, random_streams
from ecpid.sim.seeds import derive_seed


@pytest.fixture(scope="module")
def plant():
    return make_plant("pan_tilt")


def _plan(short_scenario, plant, disturbances, duration=1.0, overrides=()):
    s = short_scenario(duration=duration, overrides=[f"disturbances={disturbances}", *overrides])
    return s, Plan(s, plant)


def test_the_grid_and_the_setpoints(short_scenario, plant):
    s, plan = _plan(short_scenario, plant, "[]")
    assert plan.n == 100
    np.testing.assert_array_equal(plan.time, np.arange(100) * 0.01)
    np.testing.assert_array_equal(plan.setpoint[0], np.where(plan.time >= 0.1, 0.4, 0.0))  # pan steps
    np.testing.assert_array_equal(plan.setpoint[1], np.full(100, 0.2))
    assert plan.target is None and plan.wind is None
    assert (plan.sensor_delay, plan.actuator_delay) == ([0, 0], [0, 0])
    assert not plan.sensor_add.any() and not plan.actuator_add.any()
    assert plan.wrench_bodies.size == 0 and plan.joint_dofs.size == 0 and plan.body_frame == []


def test_a_random_target_is_drawn_from_its_own_seeded_stream_lateral_first(short_scenario, plant):
    s, plan = _plan(short_scenario, plant, "[]", overrides=[
        "target={lateral={type='gaussian', std=2.0}, vertical={type='gaussian', std=0.5, mean=1.0}}"])
    rng = np.random.default_rng(derive_seed(s.seed, "target"))  # the stream named "target"
    lateral, vertical = 2.0 * rng.standard_normal(100), 1.0 + 0.5 * rng.standard_normal(100)
    np.testing.assert_array_equal(plan.target, np.stack([lateral, vertical], axis=1))


def test_target_setpoints_point_the_head_at_the_seeded_target(short_scenario, plant):
    s, plan = _plan(short_scenario, plant, "[]", overrides=[
        "target={lateral={type='sinusoid', amplitude=2.0, omega=1.0}, vertical={type='constant', value=-3.0}}",
        "loops.pan.setpoint={type='target', axis='lateral'}", "loops.tilt.setpoint={type='target', axis='vertical'}"])
    np.testing.assert_allclose(plan.target[:, 0], 2.0 * np.sin(plan.time), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(plan.target[:, 1], np.full(100, -3.0))
    np.testing.assert_array_equal(plan.setpoint[0], np.arctan2(plan.target[:, 0], plant.target_depth))
    np.testing.assert_array_equal(plan.setpoint[1], np.arctan2(-3.0, plant.target_depth))
    assert plant.target_depth == 10.0


def test_noise_has_its_standard_deviation_on_its_own_loop_and_stream(short_scenario, plant):
    s, plan = _plan(short_scenario, plant, "[{type='sensor_noise', loop='pan', std=0.05}, "
                                           "{type='actuator_noise', loop='tilt', std=0.2}, "
                                           "{type='actuator_noise', loop='tilt', std=0.1}]", duration=20.0)
    n = plan.n
    assert n == 2000
    sensor, actuator = plan.sensor_add, plan.actuator_add
    assert not sensor[1].any() and not actuator[0].any()
    # Sample std within 4 standard errors (std / sqrt(2 n)), mean within 4 (std / sqrt(n)).
    assert abs(sensor[0].std() - 0.05) < 4 * 0.05 / math.sqrt(2 * n)
    assert abs(sensor[0].mean()) < 4 * 0.05 / math.sqrt(n)
    both = math.hypot(0.2, 0.1)  # two independent noises on one loop add
    assert abs(actuator[1].std() - both) < 4 * both / math.sqrt(2 * n)
    # Disturbance j draws from its own stream: seed and index, nothing else.
    def draw(j):
        return np.random.default_rng(derive_seed(s.seed, "disturbance", str(j))).standard_normal(n)
    np.testing.assert_array_equal(sensor[0], 0.05 * draw(0))
    np.testing.assert_array_equal(actuator[1], 0.2 * draw(1) + 0.1 * draw(2))


def test_delays_add_up_per_loop_in_steps(short_scenario, plant):
    _, plan = _plan(short_scenario, plant, "[{type='sensor_delay', loop='pan', steps=5}, "
                                           "{type='actuator_delay', loop='tilt', steps=2}, "
                                           "{type='actuator_delay', loop='tilt', steps=1}, "
                                           "{type='sensor_delay', loop='tilt', steps=4}]")
    assert plan.sensor_delay == [5, 4] and plan.actuator_delay == [0, 3]


def test_an_actuator_offset_and_the_wind_are_their_signals_on_the_grid(short_scenario, plant):
    _, plan = _plan(short_scenario, plant, "[{type='actuator_offset', loop='tilt', signal={type='steps', times=[0.5], values=[0.3]}}, "
                                           "{type='wind', direction=[3.0, 4.0, 0.0], signal={type='constant', value=10.0}}, "
                                           "{type='wind', direction=[0.0, 0.0, -2.0], signal={type='impulse', magnitude=1.0, start=0.2, width=0.1}}]")
    np.testing.assert_array_equal(plan.actuator_add[1], np.where(plan.time >= 0.5, 0.3, 0.0))
    assert not plan.actuator_add[0].any()
    # The direction is normalised: 10 m/s along (0.6, 0.8, 0), plus 1 m/s down in the gust.
    gust = (plan.time >= 0.2) & (plan.time < 0.2 + 0.1)  # the impulse (test_profiles)
    expected = np.stack([np.full(100, 6.0), np.full(100, 8.0), np.where(gust, -1.0, 0.0)], axis=1)
    np.testing.assert_allclose(plan.wind, expected, rtol=1e-15, atol=0)


def test_forces_and_torques_fill_only_the_bodies_and_joints_they_name(short_scenario, plant):
    pan_link, tilt_link = plant.body_index("pan_link"), plant.body_index("tilt_link")
    tilt_dof = plant.joint_dof("tilt")
    _, plan = _plan(short_scenario, plant, "[{type='force', body='tilt_link', axis=[0.0, 1.0, 0.0], signal={type='constant', value=2.0}}, "
                                           "{type='torque', body='tilt_link', axis=[1.0, 0.0, 0.0], signal={type='steps', times=[0.5], values=[-0.5]}}, "
                                           "{type='force', body='pan_link', axis=[1.0, 0.0, 0.0], signal={type='constant', value=0.0}}, "
                                           "{type='torque', body='base', axis=[0.0, 0.0, 1.0], frame='body', signal={type='constant', value=0.7}}, "
                                           "{type='joint_torque', joint='tilt', signal={type='constant', value=0.25}}, "
                                           "{type='joint_torque', joint='tilt', signal={type='constant', value=0.5}}, "
                                           "{type='joint_torque', joint='pan', signal={type='constant', value=0.0}}]")
    base = plant.body_index("base")
    # A body whose world wrench is zero throughout is left out; a body-frame load is kept.
    assert list(plan.wrench_bodies) == sorted([tilt_link, base]) and pan_link not in plan.wrench_bodies
    row = list(plan.wrench_bodies).index(tilt_link)
    wrench = plan.world_wrench[:, row]
    np.testing.assert_array_equal(wrench[:, :3], np.tile([0.0, 2.0, 0.0], (100, 1)))  # force: offset 0
    np.testing.assert_array_equal(wrench[:, 3], np.where(plan.time >= 0.5, -0.5, 0.0))  # torque: offset 3
    assert not wrench[:, 4:].any() and not plan.world_wrench[:, list(plan.wrench_bodies).index(base)].any()
    ((body, offset, axis, values),) = plan.body_frame
    assert (body, offset, list(axis)) == (base, 3, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(values, np.full(100, 0.7))
    # Joint torques on one joint add; a joint whose torque is zero is left out.
    assert list(plan.joint_dofs) == [tilt_dof]
    np.testing.assert_array_equal(plan.joint_torque[:, 0], np.full(100, 0.75))


def test_random_signals_draw_from_their_own_streams_and_add_up(short_scenario, plant):
    # Each disturbance j draws from the stream ("disturbance", j), a setpoint i from
    # ("setpoint", i); two disturbances on one loop, body or joint are summed.
    tilt_link, pan = plant.body_index("tilt_link"), plant.joint_dof("pan")
    gauss = "signal={type='gaussian', std=0.5, mean=0.25}"
    s, plan = _plan(short_scenario, plant,
                    f"[{{type='actuator_offset', loop='pan', signal={{type='constant', value=1.0}}}}, "
                    f"{{type='actuator_offset', loop='pan', {gauss}}}, "
                    f"{{type='wind', direction=[0.0, 3.0, 4.0], {gauss}}}, "
                    f"{{type='joint_torque', joint='pan', signal={{type='constant', value=2.0}}}}, "
                    f"{{type='joint_torque', joint='pan', {gauss}}}, "
                    f"{{type='force', body='tilt_link', axis=[1.0, 0.0, 0.0], signal={{type='constant', value=3.0}}}}, "
                    f"{{type='force', body='tilt_link', axis=[1.0, 0.0, 0.0], {gauss}}}, "
                    f"{{type='torque', body='tilt_link', axis=[0.0, 0.0, 1.0], frame='body', {gauss}}}]",
                    overrides=["loops.tilt.setpoint={type='gaussian', std=0.5, mean=0.25}"])

    def drawn(*stream):
        return 0.25 + 0.5 * np.random.default_rng(derive_seed(s.seed, *stream)).standard_normal(100)

    np.testing.assert_array_equal(plan.setpoint[1], drawn("setpoint", "1"))
    np.testing.assert_array_equal(plan.actuator_add[0], 1.0 + drawn("disturbance", "1"))
    np.testing.assert_array_equal(plan.wind, np.outer(drawn("disturbance", "2"), [0.0, 0.6, 0.8]))
    np.testing.assert_array_equal(plan.joint_torque[:, list(plan.joint_dofs).index(pan)],
                                  2.0 + drawn("disturbance", "4"))
    row = list(plan.wrench_bodies).index(tilt_link)
    np.testing.assert_array_equal(plan.world_wrench[:, row, 0], 3.0 + drawn("disturbance", "6"))
    (body, offset, axis, values), = plan.body_frame
    assert (body, offset) == (tilt_link, 3) and axis.tolist() == [0.0, 0.0, 1.0]
    np.testing.assert_array_equal(values, drawn("disturbance", "7"))


GAUSS = "{type='gaussian', std=0.5}"
STEP = "{type='steps', times=[0.5], values=[0.3]}"


@pytest.mark.parametrize("disturbances, overrides, parts", [
    ("[]", [], []),
    (f"[{{type='actuator_offset', loop='tilt', signal={STEP}}}, {{type='sensor_delay', loop='pan', steps=2}}, "
     f"{{type='wind', direction=[1.0, 0.0, 0.0], signal={STEP}}}, {{type='randomize', param='pan_damping', low=0.1, high=0.2}}]",
     [], []),  # randomize is not the plan's (experiment.runner.random_parts)
    ("[{type='sensor_noise', loop='pan', std=0.01}]", [], ["disturbances[0] (sensor_noise)"]),
    ("[{type='actuator_delay', loop='pan', steps=1}, {type='actuator_noise', loop='tilt', std=0.01}]", [],
     ["disturbances[1] (actuator_noise)"]),
    (f"[{{type='actuator_offset', loop='pan', signal={GAUSS}}}, {{type='wind', direction=[1.0, 0.0, 0.0], signal={GAUSS}}}, "
     f"{{type='joint_torque', joint='pan', signal={GAUSS}}}, {{type='force', body='tilt_link', axis=[1.0, 0.0, 0.0], signal={GAUSS}}}, "
     f"{{type='torque', body='tilt_link', axis=[1.0, 0.0, 0.0], frame='body', signal={GAUSS}}}]", [],
     [f"disturbances[{j}] ({kind})" for j, kind in enumerate(["actuator_offset", "wind", "joint_torque", "force", "torque"])]),
    ("[]", [f"loops.tilt.setpoint={GAUSS}"], ["loops.tilt.setpoint"]),
    ("[]", [f"target={{lateral={GAUSS}, vertical={STEP}}}"], ["target.lateral"]),
])
def test_random_streams_name_what_draws_on_the_seed(short_scenario, plant, disturbances, overrides, parts):
    """Exactly the parts named differ between two seeds' plans: a plan without random
    streams is the same at every seed, bit for bit."""
    s, plan = _plan(short_scenario, plant, disturbances, overrides=overrides)
    assert random_streams(s) == parts
    other = Plan(s.model_copy(update={"seed": s.seed + 1}), plant)
    arrays = ["setpoint", "sensor_add", "actuator_add", "world_wrench", "joint_torque"]
    same = [np.array_equal(getattr(plan, a), getattr(other, a)) for a in arrays]
    same += [np.array_equal(plan.target, other.target) if plan.target is not None else True,
             np.array_equal(plan.wind, other.wind) if plan.wind is not None else True,
             all(np.array_equal(a[3], b[3]) for a, b in zip(plan.body_frame, other.body_frame))]
    assert all(same) == (not parts)
