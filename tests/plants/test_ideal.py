"""Ideal-equation twins (``plant = "ideal"``): the paper's equations, integrated like the
authors' notebook, under the same runner, scenarios, metrics and recordings.

Expected values come from hand-written Euler updates of the paper's equations, from
closed-form solutions of the discrete and continuous systems, and from the figures
the authors report (reference README section 3), never from the twins' own code.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from ecpid.analysis.metrics import combined_rms
from ecpid.errors import ConfigError
from ecpid.plants import ackermann, ideal
from ecpid.plants.base import Plant
from ecpid.plants.registry import make_plant, model_parameters, scene_plant
from ecpid.sim.loading import shipped_scenarios
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario

MODELS = ("ackermann_car", "pan_tilt")


def ideal_plant(name, params=None, *, integrator="euler", **kwargs):
    return make_plant(name, params, backend="ideal", integrator=integrator, **kwargs)


# ------------------------------------------------------------------ the protocol


@pytest.mark.parametrize("name", MODELS)
def test_twin_offers_the_mujoco_adapters_names_and_ranges(name):
    params = {"ackermann_car": {"steer_limit": 0.4, "force_limit": 9000.0},
              "pan_tilt": {"pan_torque_limit": 3.0, "tilt_torque_limit": 4.0}}[name]
    twin, full = ideal_plant(name, params), make_plant(name, params)
    assert twin.name == full.name
    assert twin.signals == full.signals
    assert twin.actuators == full.actuators
    assert twin.initial_state_keys == full.initial_state_keys
    for actuator in full.actuators:
        assert twin.actuator_range(actuator) == full.actuator_range(actuator)
    assert np.shape(twin.mocap_pos) == np.shape(full.mocap_pos)
    assert twin.timestep == ideal.TIMESTEP[name]  # the authors' dt unless told otherwise
    assert ideal_plant(name, timestep=0.005).timestep == 0.005


@pytest.mark.parametrize("name", MODELS)
def test_twin_validates_parameters_like_the_mujoco_model(name):
    for key in model_parameters(name):  # every MJCF parameter is accepted
        ideal_plant(name, {key: model_parameters(name)[key]})
    bad = {"ackermann_car": {"wheelbase": 20.0}, "pan_tilt": {"tilt_inertia": -1.0}}[name]
    with pytest.raises(ValueError) as twin_error:
        ideal_plant(name, bad)
    with pytest.raises(ValueError) as full_error:
        make_plant(name, bad)
    assert str(twin_error.value) == str(full_error.value)
    with pytest.raises(ValueError, match="unknown .* parameter 'mas'"):
        ideal_plant(name, {"mas": 1.0})
    with pytest.raises(ValueError, match="backend"):
        make_plant(name, backend="euler")
    with pytest.raises(ValueError, match="integrator"):
        make_plant(name, backend="ideal", integrator="rk4")
    with pytest.raises(ValueError, match="initial state 'spd'"):
        ideal_plant(name).reset(spd=1.0)


def test_loads_map_onto_the_ideal_equations():
    car = ideal_plant("ackermann_car")
    assert car.body_names == ("chassis",) and car.joint_names == ()
    assert car.xfrc_applied.shape == (2, 6) and car.qfrc_applied.shape == (0,)
    chassis = car.body_index("chassis")
    with pytest.raises(ValueError, match="no body 'wheel_rear_left'"):
        car.body_index("wheel_rear_left")
    heading, v0, dt, m, b = 0.7, 10.0, car.timestep, 2140.0, 0.33
    car.reset(heading=heading, speed=v0)
    # 300 N along the heading, 1e4 N sideways and up, a yaw torque: only the 300 N acts.
    c, s = math.cos(heading), math.sin(heading)
    car.xfrc_applied[chassis] = (300 * c - 1e4 * s, 300 * s + 1e4 * c, 1e4, 5.0, 5.0, 1e3)
    car.wind[:] = (4.0 * c, 4.0 * s, 0.0)  # a 4 m/s tailwind: airspeed 6 m/s
    car.step(1)
    assert car.reader("speed")() == pytest.approx(v0 + dt * (300.0 - b * 6.0**2) / m, rel=1e-12)
    assert car.reader("heading")() == heading  # straight ahead: phi = 0
    np.testing.assert_allclose(car.body_rotation(chassis) @ [1, 0, 0], (c, s, 0), atol=1e-15)
    car.clear_loads()
    assert not car.xfrc_applied.any() and not car.wind.any()

    head = ideal_plant("pan_tilt")
    assert head.body_names == () and head.joint_names == ("pan", "tilt")
    assert (head.joint_dof("pan"), head.joint_dof("tilt")) == (0, 1)
    head.reset(tilt_rate=1.0)
    head.qfrc_applied[head.joint_dof("tilt")] = 0.7  # as much as the tilt damping at 1 rad/s
    head.step(5)
    assert head.reader("tilt_rate")() == 1.0  # torque balances damping: steady rate
    head.set_target(2.0, -1.0)
    np.testing.assert_array_equal(head.mocap_pos, [[10.0, 2.0, 0.0]])  # pivot (0, 0, 1) + (10, 2, -1)


def test_controls_are_clamped_to_the_actuator_range():
    car = ideal_plant("ackermann_car")
    car.ctrl[car.actuator_index("steer")] = 2.0
    car.ctrl[car.actuator_index("drive")] = 1e6
    car.step(1)
    assert car.reader("steer_angle")() == model_parameters("ackermann_car")["steer_limit"]
    assert car.reader("speed")() == 0.1 * (22000.0 / 2140.0)  # v += dt * F / m, F clamped


def test_non_finite_and_absurd_states_are_reported():
    car = ideal_plant("ackermann_car")
    assert car.unstable() is None and car.insane() is None
    car.reset(speed=1500.0)
    assert car.unstable() is None and "absurd speed" in car.insane()
    car.ctrl[car.actuator_index("drive")] = math.nan
    car.step(1)
    assert "non-finite" in car.unstable() and "non-finite" in car.insane()
    head = ideal_plant("pan_tilt")
    head.reset(pan_rate=-2e4)
    assert head.unstable() is None and "pan spinning" in head.insane()


# ---------------------------------------------- 1. bit for bit against the equations


def _inputs(rng, n, low, high):
    return rng.uniform(low, high, n).tolist()


@pytest.mark.parametrize("integrator", ideal.INTEGRATORS)
def test_car_is_the_euler_integration_of_the_papers_equations(integrator):
    p = model_parameters("ackermann_car")
    m, L, b, dt = p["mass"], p["wheelbase"], p["drag_coefficient"], 0.1
    car = ideal_plant("ackermann_car", integrator=integrator)
    rng = np.random.default_rng(1)
    n = 300
    phis, forces = _inputs(rng, n, -0.5, 0.5), _inputs(rng, n, 0.0, 22000.0)
    pushes = _inputs(rng, n, -500.0, 500.0)  # a body-frame force along the chassis x
    x, y, th, v = 1.0, -2.0, 0.3, 5.0
    car.reset(x=x, y=y, heading=th, speed=v)
    steer, drive = car.actuator_index("steer"), car.actuator_index("drive")
    chassis = car.body_index("chassis")
    for phi, F, push in zip(phis, forces, pushes):
        car.ctrl[steer], car.ctrl[drive] = phi, F
        car.xfrc_applied[chassis, :3] = car.body_rotation(chassis) @ (push, 0.0, 0.0)
        car.step(1)
        # The push is rotated into the world frame and projected back: 1 ulp of rounding.
        F = F + (push * math.cos(th) * math.cos(th) + push * math.sin(th) * math.sin(th))
        # x' = v cos th, y' = v sin th, th' = v tan(phi)/L, m v' = F - b v^2
        if integrator == "euler":
            x, y, th, v = (x + dt * (v * math.cos(th)), y + dt * (v * math.sin(th)),
                           th + dt * (v * math.tan(phi) / L), v + dt * ((F - b * v**2) / m))
        else:  # v first, then th with the new v, then x, y with the new v and th
            v = v + dt * ((F - b * v**2) / m)
            th = th + dt * (v * math.tan(phi) / L)
            x, y = x + dt * (v * math.cos(th)), y + dt * (v * math.sin(th))
        assert (car.reader("x")(), car.reader("y")(), car.reader("heading")(), car.reader("speed")()) \
            == (x, y, th, v)
        assert car.reader("steer_angle")() == phi
        assert car.reader("yaw_rate")() == v * math.tan(phi) / L
    assert car.time == pytest.approx(n * dt, rel=1e-15)


@pytest.mark.parametrize("integrator", ideal.INTEGRATORS)
def test_pan_tilt_is_the_euler_integration_of_the_papers_equations(integrator):
    I, b, dt = (0.3, 0.7), (0.3, 0.7), 0.01
    head = ideal_plant("pan_tilt", integrator=integrator)
    rng = np.random.default_rng(2)
    n = 400
    torques = [_inputs(rng, n, -20.0, 20.0), _inputs(rng, n, -20.0, 20.0)]
    extra = [_inputs(rng, n, -0.1, 0.1), _inputs(rng, n, -0.1, 0.1)]  # qfrc_applied
    angle, rate = [0.2, 0.1], [-0.5, 0.3]
    head.reset(pan=angle[0], tilt=angle[1], pan_rate=rate[0], tilt_rate=rate[1])
    acts = (head.actuator_index("pan_torque"), head.actuator_index("tilt_torque"))
    for k in range(n):
        for axis in (0, 1):
            head.ctrl[acts[axis]] = torques[axis][k]
            head.qfrc_applied[axis] = extra[axis][k]
        head.step(1)
        for axis in (0, 1):
            tau = torques[axis][k] + extra[axis][k]
            w_next = rate[axis] + dt * ((tau - b[axis] * rate[axis]) / I[axis])  # I w' + b w = tau
            angle[axis] = angle[axis] + dt * (rate[axis] if integrator == "euler" else w_next)
            rate[axis] = w_next
        assert [head.reader("pan")(), head.reader("tilt")()] == angle
        assert [head.reader("pan_rate")(), head.reader("tilt_rate")()] == rate
        np.testing.assert_array_equal(head.qpos, angle)


# ------------------------------------------------------------- 2. analytic limits


def test_pan_tilt_constant_torque_follows_the_discrete_and_continuous_solutions():
    tau, dt = 0.6, 0.01
    head = ideal_plant("pan_tilt")
    head.ctrl[head.actuator_index("pan_torque")] = tau
    head.ctrl[head.actuator_index("tilt_torque")] = tau
    n = 6000  # 60 s: 60 time constants I/b = 1 s (both axes)
    rates, angles = np.empty((n + 1, 2)), np.empty((n + 1, 2))
    rates[0], angles[0] = 0.0, 0.0
    for k in range(1, n + 1):
        head.step(1)
        rates[k] = head.reader("pan_rate")(), head.reader("tilt_rate")()
        angles[k] = head.reader("pan")(), head.reader("tilt")()
    k = np.arange(n + 1)[:, None]
    I, b = np.array([0.3, 0.7]), np.array([0.3, 0.7])
    r = 1.0 - dt * b / I  # classic Euler: w_k = tau/b (1 - r^k), th_k = tau/b (k dt - I/b (1 - r^k))
    np.testing.assert_allclose(rates, tau / b * (1.0 - r**k), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(angles, tau / b * (k * dt - I / b * (1.0 - r**k)), rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(rates[-1], tau / b, rtol=1e-12)  # terminal rate tau/b
    # Against the continuous solution w = tau/b (1 - exp(-b t / I)): Euler's first-order
    # error, largest near t = I/b; measured 3.69e-3 rad/s (w up to 2 rad/s), bound 4e-3.
    t = k * dt
    assert np.max(np.abs(rates - tau / b * (1.0 - np.exp(-b * t / I)))) < 4e-3


def test_car_terminal_speed_is_sqrt_force_over_drag():
    F, b = 5000.0, 0.33
    car = ideal_plant("ackermann_car")
    car.ctrl[car.actuator_index("drive")] = F
    car.step(10000)  # 1000 s, 38 of the 26 s time constants m / (2 b v_terminal)
    assert car.reader("speed")() == pytest.approx(math.sqrt(F / b), rel=1e-12)


def test_constant_steer_drives_the_circle_of_radius_wheelbase_over_tan_phi():
    phi, v, L, dt = 0.2, 8.0, 2.5, 0.1
    car = ideal_plant("ackermann_car", {"drag_coefficient": 0.0})  # no drag, no force: constant v
    car.reset(x=3.0, y=-1.0, heading=0.4, speed=v)
    car.ctrl[car.actuator_index("steer")] = phi
    points = [(3.0, -1.0)]
    for _ in range(200):
        car.step(1)
        points.append((car.reader("x")(), car.reader("y")()))
        assert car.reader("yaw_rate")() == v * math.tan(phi) / L
    points = np.array(points)
    # Euler steps are chords of length v dt turning by w dt: the vertices lie on a circle
    # of radius (v dt / 2) / sin(w dt / 2), which tends to v / w = L / tan(phi).
    a, b_, c = points[0], points[7], points[13]
    d = 2 * (a[0] * (b_[1] - c[1]) + b_[0] * (c[1] - a[1]) + c[0] * (a[1] - b_[1]))
    centre = np.array([
        (a @ a * (b_[1] - c[1]) + b_ @ b_ * (c[1] - a[1]) + c @ c * (a[1] - b_[1])) / d,
        (a @ a * (c[0] - b_[0]) + b_ @ b_ * (a[0] - c[0]) + c @ c * (b_[0] - a[0])) / d])
    radius = np.linalg.norm(points - centre, axis=1)
    w = v * math.tan(phi) / L
    np.testing.assert_allclose(radius, (v * dt / 2) / math.sin(w * dt / 2), rtol=1e-10)
    R = L / math.tan(phi)
    # (x/2)/sin(x/2) - 1 = x^2/24 + ...: 1.75e-4 relative here.
    assert radius[0] / R - 1.0 == pytest.approx((w * dt) ** 2 / 24, rel=1e-2)


# --------------------------------------------- 3. fidelity to the authors' figures


def _combined_rms(run, loops):
    """The pointing error's RMS (``metrics.combined_rms``), checked against the traces."""
    errors = np.stack([run.trimmed(loop).error for loop in loops])
    from_traces = float(np.sqrt(np.mean(np.sum(errors**2, axis=0))))
    combined = combined_rms(*(run.metrics[loop]["rms_error"] for loop in loops))
    assert combined == pytest.approx(from_traces, rel=1e-12)
    return combined


@pytest.fixture(scope="module")
def pan_tilt_ideal():
    return run_scenario(load_scenario("pan_tilt_disturbed", ["plant=ideal"]))


@pytest.fixture(scope="module")
def car_ideal():
    return run_scenario(load_scenario("ackermann_paper_disturbed", ["plant=ideal"]))


def test_pan_tilt_pid_comes_near_the_authors_rms(pan_tilt_ideal):
    # The authors report one figure, 0.0233 rad (textbook PID, with disturbance), without
    # saying how the two axes combine. Measured here (default semi-implicit update): pan
    # 0.01633, tilt 0.01802 rad; RMS of the error vector's norm 0.02432 (4.4 % above
    # theirs); pooled over both axes 26 % below. Only the norm comes near; it is compared.
    run = pan_tilt_ideal.runs["pid"]
    assert not run.diverged
    assert run.metrics["pan"]["rms_error"] == pytest.approx(0.01633, rel=0.01)
    assert run.metrics["tilt"]["rms_error"] == pytest.approx(0.01802, rel=0.01)
    combined = _combined_rms(run, ("pan", "tilt"))
    assert combined == pytest.approx(0.02432, rel=0.01)  # measured 0.024321, margin 1 %
    assert combined == pytest.approx(0.0233, rel=0.06)  # the authors', 4.4 % off


def test_pan_tilt_ecpidunn_matches_only_with_the_semi_implicit_update(pan_tilt_ideal):
    # Default (semi-implicit, rates first): the authors' memoryless law stays stable,
    # combined RMS 0.00170 rad, 23 % below the authors' 0.0022.
    assert pan_tilt_ideal.runs["ecpidunn"].diverged  # paper mode overflows at 0.16 s
    ref = pan_tilt_ideal.runs["ecpidunn_ref"]
    assert _combined_rms(ref, ("pan", "tilt")) == pytest.approx(0.00170, rel=0.02)
    # Classic explicit Euler: the law (gain ~353 N m/rad) makes the sampled loop unstable
    # (|z|^2 = 1.11 pan, 1.04 tilt, see ecpid.plants.ideal); it saturates the +-20 N m
    # torques in a limit cycle: pan RMS 0.536 rad, 240 times the authors' figure. This is
    # why scenarios default to the semi-implicit order; the PID barely moves (0.02441).
    classic = run_scenario(load_scenario("pan_tilt_disturbed",
                                         ["plant=ideal", "physics.integrator=euler"]),
                           controllers=["pid", "ecpidunn_ref"])
    ref = classic.runs["ecpidunn_ref"]
    assert ref.metrics["pan"]["rms_error"] == pytest.approx(0.536, rel=0.02)
    assert ref.metrics["pan"]["saturated_fraction"] > 0.5
    assert _combined_rms(classic.runs["pid"], ("pan", "tilt")) == pytest.approx(0.02441, rel=0.01)


def test_car_rms_figures_match_the_authors(car_ideal):
    # Authors (with disturbance): speed PID 5.76, EC-PIDUNN 5.23 m/s; yaw PID 29.26,
    # EC-PIDUNN 28.14 deg. Measured per loop (rms_error): speed 5.763 / 5.229 m/s,
    # yaw 29.19 / 28.16 deg. The yaw-rate disturbance is the scenario's steering offset
    # (exact at 42 m/s); the reference mode's weights are this project's, seeded.
    pid, ref = car_ideal.runs["pid"], car_ideal.runs["ecpidunn_ref"]
    assert pid.metrics["speed"]["rms_error"] == pytest.approx(5.76, rel=0.002)   # +0.06 %
    assert ref.metrics["speed"]["rms_error"] == pytest.approx(5.23, rel=0.002)   # -0.03 %
    assert math.degrees(pid.metrics["yaw"]["rms_error"]) == pytest.approx(29.26, rel=0.005)  # -0.2 %
    assert math.degrees(ref.metrics["yaw"]["rms_error"]) == pytest.approx(28.14, rel=0.005)  # +0.08 %
    assert car_ideal.runs["ecpidunn"].diverged  # paper mode: non-finite output at 1.0 s


# ------------------------------------------------------ 4. every scenario, recording


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_every_shipped_scenario_runs_on_the_ideal_plant(name):
    scenario = load_scenario(name, ["plant=ideal", "duration=2.0"])
    assert scenario.timestep == scenario.physics.control_period and scenario.control_substeps == 1
    result = run_scenario(scenario)
    for run in result.runs.values():
        if run.diverged:  # only Algorithm 1's unnormalised law may blow up
            assert run.name == "ecpidunn" and "controller output is not finite" in run.reason
        else:
            assert run.steps_done == scenario.n_control_steps
            assert all(m["rms_error"] is not None for m in run.metrics.values())
    again = run_scenario(scenario, controllers=["pid"])
    for loop in scenario.loops:  # deterministic: same numbers bit for bit
        np.testing.assert_array_equal(again.runs["pid"].loops[loop].measured,
                                      result.runs["pid"].loops[loop].measured)


def test_ideal_scenarios_refuse_loads_the_equations_have_no_place_for(tmp_path):
    path = tmp_path / "push.toml"
    path.write_text('extends = "pan_tilt_paper"\nplant = "ideal"\n[[disturbances]]\ntype = "torque"\n'
                    'body = "tilt_link"\naxis = [0, 1, 0]\nsignal = { type = "constant", value = 1.0 }\n')
    load_scenario(str(path), ["plant=mujoco"])  # the MJCF model has the body
    with pytest.raises(ConfigError, match="unknown body 'tilt_link'"):
        load_scenario(str(path))
    with pytest.raises(ConfigError, match="plant"):
        load_scenario("pan_tilt_paper", ["plant=odeint"])


def test_ideal_qpos_poses_the_mjcf_car_at_the_ideal_state():
    full = make_plant("ackermann_car")
    states = np.array([[4.0, -3.0, 2.5, 0.3, 1.65], [np.nan] * 5])
    qpos = full.ideal_qpos(states)
    assert np.isnan(qpos[1]).all()
    full.data.qpos[:] = qpos[0]
    mujoco.mj_kinematics(full.model, full.data)
    chassis = full.model.body("chassis").id
    np.testing.assert_allclose(full.data.xpos[chassis][:2], (4.0, -3.0), atol=1e-12)
    forward = full.data.xmat[chassis].reshape(3, 3) @ [1, 0, 0]
    # The resting attitude carries no yaw: measured difference 0.0 rad, bound 1e-12.
    assert math.atan2(forward[1], forward[0]) == pytest.approx(2.5, abs=1e-12)
    assert full.data.xpos[chassis][2] == pytest.approx(full.rest_height, abs=1e-12)
    left, right = ackermann.ackermann_angles(0.3, 2.5, 1.6)
    for joint, angle in (("steer_bicycle", 0.3), ("steer_left", left), ("steer_right", right),
                         ("wheel_rl", 1.65 / full.rolling_radius)):
        assert qpos[0, full.model.joint(joint).qposadr[0]] == pytest.approx(angle, rel=1e-12)


@pytest.mark.parametrize("name", MODELS)
def test_scene_plant_is_the_mjcf_model_of_the_same_name_and_parameters(name):
    params = {"ackermann_car": {"wheelbase": 3.0, "track": 1.5}, "pan_tilt": {"target_depth": 4.0}}[name]
    twin = ideal_plant(name, params)
    full = scene_plant(twin)
    assert isinstance(full, Plant) and not isinstance(twin, Plant)
    assert full.name == twin.name and full.params == twin.params
    assert scene_plant(full) is full  # a MuJoCo plant draws itself
    states = np.array([twin.qpos, twin.qpos], dtype=float)
    assert np.shape(twin.scene_qpos(states, full)) == (2, full.model.nq)
    frames = np.zeros((2, full.model.nq))
    assert full.scene_qpos(frames, full) is frames  # MuJoCo's own rows, as captured


def test_recording_of_an_ideal_car_run_draws_the_mjcf_car_on_the_ideal_path(tmp_path):
    scenario = load_scenario("ackermann_paper", ["plant=ideal", "duration=3.0"])
    result = run_scenario(scenario, ["pid"], out=tmp_path, recording=True)
    run = result.runs["pid"]
    translations, times = [], []
    path = tmp_path / scenario.name / "recording.rrd"
    for chunk in rr.chunk.RrdReader(path).store().stream().to_chunks():
        if chunk.entity_path != "/scene/pid/bodies/chassis" or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        times.append(batch.column("sim_time").cast(pa.int64()).to_numpy() / 1e9)
        translations += [row[0] for row in batch.column("Transform3D:translation").to_pylist()]
    times, translations = np.concatenate(times), np.array(translations)
    order = np.argsort(times)
    times, translations = times[order], translations[order]
    assert len(times) == run.frames.count == run.steps_done + 1  # one frame per control step
    # Frame j is the state at t_j; the traces read the speed at the same instants.
    x, y = run.frames.qpos[: run.frames.count, 0], run.frames.qpos[: run.frames.count, 1]
    np.testing.assert_allclose(translations[:, :2], np.stack([x, y], axis=1), atol=1e-4)  # float32 storage
    assert x[-1] > 5.0  # the car drove off: measured 38 m in 3 s
