"""The Ackermann car model checked against physics and its parametrisation.

Every bound is a measured value plus a stated margin (comments: "measured ...").
"""

import math

import mujoco
import numpy as np
import pytest

from ecpid.plants import ackermann
from ecpid.plants import registry as plants
from ecpid.plants.ackermann import ackermann_angles
from ecpid.resources import models_dir

NAME = "ackermann_car"
DEFAULTS = plants.model_parameters(NAME)
CONTROL_PERIOD = 0.1  # s, the scenarios' car control period


CONTACT = {"tyre_model": "contact"}  # the rigid car on MuJoCo's contact friction
TYRE_MODELS = ["magic_formula", "contact"]


@pytest.fixture(scope="module", params=TYRE_MODELS)
def car(request):
    return plants.make_plant(NAME, {"tyre_model": request.param})


def run(plant, seconds, drive=None, steer=None):
    """Step ``seconds`` of simulation in control periods; yield after each period."""
    n = round(CONTROL_PERIOD / plant.model.opt.timestep)
    ctrl = plant.data.ctrl
    if steer is not None:
        ctrl[plant.actuator_index("steer")] = steer
    if drive is not None:
        ctrl[plant.actuator_index("drive")] = drive
    for _ in range(round(seconds / CONTROL_PERIOD)):
        plant.step(n)
        yield


def rolling_inertia_mass(plant):
    """Mass plus the wheels' spin inertia reflected to the contact patches (kg)."""
    spin = plant.model.body_inertia[plant.model.body("wheel_rear_left").id, 1]
    return plant.params["mass"] + 4.0 * spin / plant.rolling_radius**2


# -- parametrisation -----------------------------------------------------------


def test_shipped_xml_holds_the_defaults():
    raw = mujoco.MjModel.from_xml_path(str(models_dir() / "ackermann_car.xml"))
    built = plants.build_model(NAME)
    for field in (
        "body_mass", "body_inertia", "body_ipos", "body_pos", "geom_size", "geom_pos",
        "geom_friction", "geom_fluid", "eq_data", "eq_solref", "wrap_prm",
        "actuator_gainprm", "actuator_biasprm", "actuator_ctrlrange", "actuator_forcerange",
        "dof_armature", "pair_friction", "pair_solreffriction", "pair_dim", "jnt_stiffness",
        "dof_damping", "qpos_spring", "jnt_range", "site_pos", "site_size",
    ):
        # The XML carries 7-8 significant digits.
        np.testing.assert_allclose(getattr(raw, field), getattr(built, field), rtol=2e-6, atol=1e-9, err_msg=field)
    assert raw.opt.timestep == built.opt.timestep == ackermann.TIMESTEP


@pytest.mark.parametrize("params", [{}, {"mass": 1500.0, "wheelbase": 3.0, "track": 1.5, "wheel_radius": 0.4}])
def test_total_mass_and_centre_of_mass(params):
    p = {**DEFAULTS, **params}
    model = plants.build_model(NAME, params)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    chassis = model.body("chassis").id
    assert model.body_subtreemass[chassis] == pytest.approx(p["mass"], rel=1e-12)
    com = data.subtree_com[chassis] - data.xpos[chassis]
    np.testing.assert_allclose(com, [0.5 * p["wheelbase"], 0.0, ackermann.CG_HEIGHT - p["wheel_radius"]], atol=1e-12)
    # The wheelbase moves the front axle, the track the wheels.
    front = data.xpos[model.body("wheel_front_left").id] - data.xpos[chassis]
    np.testing.assert_allclose(front, [p["wheelbase"], 0.5 * p["track"], 0.0], atol=1e-12)


def test_unknown_parameter_lists_the_valid_ones():
    with pytest.raises(ValueError, match="wheel_base.*did you mean 'wheelbase'.*valid parameters:.*'track'"):
        plants.build_model(NAME, {"wheel_base": 3.0})


def test_unknown_model_lists_the_valid_ones():
    with pytest.raises(ValueError, match="valid models: 'ackermann_car' or 'pan_tilt'"):
        plants.make_plant("ackerman_car")


@pytest.mark.parametrize(
    "params, match",
    [({"mass": -1.0}, "mass must be >"), ({"track": math.nan}, "track must be finite"),
     ({"steer_limit": 1.2}, "steer_limit must be <"), ({"mass": 200.0}, "mass must be at least"),
     ({"steer_limit": 0.9, "track": 3.5, "wheelbase": 1.0}, "steer_limit: a quartic cannot")],
)
def test_bad_parameter_values_name_the_parameter(params, match):
    with pytest.raises(ValueError, match=match):
        plants.build_model(NAME, params)


def test_timestep_override():
    assert plants.default_timestep(NAME) == 0.002
    model = plants.build_model(NAME, timestep=0.001)
    assert model.opt.timestep == 0.001
    # The Ackermann equalities stay as stiff as the timestep resolves.
    np.testing.assert_allclose(model.eq_solref[:, 0], 0.002)
    with pytest.raises(ValueError, match="timestep must be > 0"):
        plants.build_model(NAME, timestep=0.0)


def test_limits_are_the_actuator_ranges(car):
    limit = math.radians(30.0)
    assert car.actuators == ("steer", "drive")
    assert car.actuator_range("steer") == pytest.approx((-limit, limit))
    assert car.actuator_range("drive") == (-22000.0, 22000.0)
    plant = plants.make_plant(NAME, {"steer_limit": 0.3, "force_limit": 8000.0})
    assert plant.actuator_range("steer") == pytest.approx((-0.3, 0.3))
    assert plant.actuator_range("drive") == (-8000.0, 8000.0)
    # MuJoCo clamps the control to the range: asking for 1 rad gets the limit.
    plant.reset()
    for _ in run(plant, 1.5, steer=1.0):
        pass
    assert plant.reader("steer_angle")() == pytest.approx(0.3, abs=1e-5)  # measured 2e-8
    with pytest.raises(ValueError, match="valid actuators: 'drive', 'steer'$"):
        car.actuator_index("throttle")


# -- 1. aerodynamic drag ---------------------------------------------------------


def frictionless_rig(params):
    """The rigid car with contacts and gravity off, at its resting pose: it floats, only
    the drag acts on it. (The drag law is the same with either tyre model; without
    gravity the sprung car's preloaded springs would pitch it.)"""
    plant = plants.make_plant(NAME, {**CONTACT, **params})  # settles with gravity and contacts on
    plant.reset()
    plant.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_GRAVITY
    return plant


@pytest.mark.parametrize("b", [0.33, 0.8])
@pytest.mark.parametrize("speed", [10.0, 20.0, 40.0])
def test_drag_force_is_b_v_squared(b, speed):
    plant = frictionless_rig({"drag_coefficient": b})
    model, data = plant.model, plant.data
    data.qvel[:] = 0.0
    data.qvel[0] = speed  # free joint: world-frame linear velocity first
    for wheel in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr"):
        data.qvel[model.joint(wheel).dofadr[0]] = speed / DEFAULTS["wheel_radius"]
    steps = 10
    plant.step(steps)
    duration = steps * model.opt.timestep
    decel = (speed - data.qvel[0]) / duration
    mid_speed = 0.5 * (speed + data.qvel[0])
    # Measured relative error 3.1e-6 to 3.0e-5, growing with b v: each step's drag is
    # that of its start (explicit), the mid-point speed is half a step later. Bound 3 % (issue).
    assert DEFAULTS["mass"] * decel == pytest.approx(b * mid_speed**2, rel=0.03)
    # Tighter, to catch any stray term (a fluid model's added mass, lift, buoyancy):
    assert DEFAULTS["mass"] * decel == pytest.approx(b * mid_speed**2, rel=1e-4)
    np.testing.assert_allclose(data.qvel[1:6], 0.0, atol=1e-6)  # straight, no pitch/yaw


def test_wind_pushes_a_car_at_rest():
    plant = frictionless_rig({})
    plant.data.qvel[:] = 0.0
    plant.wind[:] = (15.0, 0.0, 0.0)
    plant.step(1)
    force = DEFAULTS["mass"] * plant.data.qacc[0]
    assert force == pytest.approx(DEFAULTS["drag_coefficient"] * 15.0**2, rel=1e-12)  # measured exact
    plant.clear_loads()
    assert not plant.wind.any()


def test_no_fluid_model_and_no_drag_at_rest(car):
    """The drag is the plant's law alone: MuJoCo's fluid model is off (no buoyancy, no
    added mass), and a car at rest in still air feels none."""
    assert car.model.opt.density == car.model.opt.viscosity == 0.0
    car.reset()
    car.step(1)
    assert np.abs(car.data.qfrc_fluid).max() == 0.0
    drag = [car.data.ctrl[car.model.actuator(f"drag_{axis}").id] for axis in "xyz"]
    assert drag == [0.0, 0.0, 0.0]  # measured exactly: the resting pose has zero velocity


# -- 2. Ackermann steering ---------------------------------------------------------


def ackermann_error(delta_left, delta_right, wheelbase, track):
    """Outer wheel angle minus the exact one for the measured inner angle (rad)."""
    if delta_left > 0.0:  # left turn: left wheel inside
        inner, outer = delta_left, delta_right
    else:
        inner, outer = -delta_right, -delta_left
    exact_outer = math.atan(1.0 / (1.0 / math.tan(inner) + track / wheelbase))
    return outer - exact_outer


def test_polynomial_fit_is_accurate():
    p = DEFAULTS
    phi = np.linspace(-p["steer_limit"], p["steer_limit"], 1001)
    for coef, exact in zip(
        ackermann.steering_polynomials(p["wheelbase"], p["track"], p["steer_limit"]),
        ackermann_angles(phi, p["wheelbase"], p["track"]),
    ):
        fitted = np.polynomial.polynomial.polyval(phi, coef)
        assert np.degrees(np.abs(fitted - exact).max()) < 0.03  # measured 0.020 deg


@pytest.mark.parametrize("tyres", TYRE_MODELS)
@pytest.mark.parametrize("params", [{}, {"wheelbase": 3.0, "track": 1.5}])
def test_wheel_angles_satisfy_ackermann(params, tyres):
    p = {**DEFAULTS, **params}
    plant = plants.make_plant(NAME, {**params, "tyre_model": tyres})
    model, data = plant.model, plant.data
    left = model.joint("steer_left").qposadr[0]
    right = model.joint("steer_right").qposadr[0]
    worst = 0.0
    for degrees in (-30.0, -20.0, -10.0, -5.0, 5.0, 10.0, 20.0, 30.0):
        plant.reset(speed=1.0)
        for _ in run(plant, 1.0, steer=math.radians(degrees)):
            pass
        error = ackermann_error(data.qpos[left], data.qpos[right], p["wheelbase"], p["track"])
        worst = max(worst, abs(math.degrees(error)))
        # Each knuckle also sits at its exact angle for the servo's phi.
        exact = ackermann_angles(plant.reader("steer_angle")(), p["wheelbase"], p["track"])
        # measured 0.026 deg (the polynomial fit)
        np.testing.assert_allclose([data.qpos[left], data.qpos[right]], exact, atol=math.radians(0.05))
    # The bound is 0.3 deg; measured 0.0045 deg (defaults) and 0.0029 deg (wheelbase
    # 3.0, track 1.5): bounded at about twice that, so a worse fit shows up.
    assert worst < 0.01


def fit_circle(points):
    """Least-squares circle through ``points`` (N x 2): centre, radius."""
    a = np.c_[2.0 * points, np.ones(len(points))]
    (cx, cy, c), *_ = np.linalg.lstsq(a, (points**2).sum(axis=1), rcond=None)
    return np.array([cx, cy]), math.sqrt(c + cx * cx + cy * cy)


@pytest.mark.parametrize("tyres", TYRE_MODELS)
@pytest.mark.parametrize("params, phi", [({}, 0.3), ({}, -0.2), ({"wheelbase": 3.0, "track": 1.5}, 0.25)])
def test_slow_circle_has_bicycle_radius(params, phi, tyres):
    p = {**DEFAULTS, **params}
    plant = plants.make_plant(NAME, {**params, "tyre_model": tyres})
    speed = 3.0
    radius = p["wheelbase"] / math.tan(abs(phi))
    plant.reset(speed=speed)
    x, y, v = plant.reader("x"), plant.reader("y"), plant.reader("speed")
    drive = plant.actuator_index("drive")
    drag = p["drag_coefficient"] * speed**2
    points, forces = [], []
    settle = 3.0  # s, servo and tyres settle
    lap = 2.0 * math.pi * radius / speed
    for k, _ in enumerate(run(plant, settle + lap, steer=phi)):
        # Cruise control: drag feed-forward plus a 1/s proportional speed loop.
        plant.data.ctrl[drive] = drag + p["mass"] * (speed - v())
        if (k + 1) * CONTROL_PERIOD > settle:
            points.append((x(), y()))
            forces.append(plant.data.ctrl[drive])
    centre, measured = fit_circle(np.array(points))
    # Measured relative errors -0.06 %, -0.20 %, -0.07 %; bound 5 % (issue), and 1 %.
    assert measured == pytest.approx(radius, rel=0.05)
    assert measured == pytest.approx(radius, rel=0.01)
    assert v() == pytest.approx(speed, rel=0.02)  # measured 0.7 % low (P-only loop)
    # Cornering drag: what the tyres dissipate by creeping under side force (MuJoCo's
    # regularised friction; a real tyre's slip angle does the same, ~25 N here).
    # Measured 44 N, 19 N, 21 N at 1.1, 0.7, 0.8 m/s^2 lateral; bound 90 N.
    cornering_drag = np.mean(forces) - drag
    assert 0.0 < cornering_drag < 90.0
    # The turn is to the left for positive phi: centre on the car's left at the start.
    assert math.copysign(1.0, centre[1]) == math.copysign(1.0, phi)
    # Open differential: rear wheels turn at the speeds of their own circles.
    rl = plant.data.qvel[plant.model.joint("wheel_rl").dofadr[0]]
    rr = plant.data.qvel[plant.model.joint("wheel_rr").dofadr[0]]
    inner, outer = (rl, rr) if phi > 0 else (rr, rl)
    half = 0.5 * p["track"]
    assert inner / outer == pytest.approx((radius - half) / (radius + half), rel=0.002)  # measured < 0.03 %


def test_steering_servo_is_a_critically_damped_second_order_lag(car):
    natural = math.sqrt(DEFAULTS["steer_stiffness"] / ackermann.mass_properties(DEFAULTS)["steer_inertia"])
    assert natural == pytest.approx(20.4, abs=0.05)  # the documented bandwidth
    for speed, step in ((0.0, 0.2), (10.0, 0.05)):
        car.reset(speed=speed)
        car.data.ctrl[car.actuator_index("steer")] = step
        phi = car.reader("steer_angle")
        worst = 0.0
        dt = car.model.opt.timestep
        for k in range(1, 500):
            car.step(1)
            t = k * dt
            expected = step * (1.0 - (1.0 + natural * t) * math.exp(-natural * t))
            worst = max(worst, abs(phi() - expected))
        # Measured 0.0008 rad of a 0.2 rad step at rest, 0.0011 rad of 0.05 rad at
        # 10 m/s (the tyres' reaction through the rolling chassis); bounds 2x.
        assert worst < (0.0016 if speed == 0.0 else 0.0026)


# -- 3. traction -------------------------------------------------------------------


@pytest.mark.parametrize("tyres", TYRE_MODELS)
@pytest.mark.parametrize("params", [{}, {"mass": 1500.0, "wheel_radius": 0.4}])
def test_early_acceleration_under_constant_drive(params, tyres):
    p = {**DEFAULTS, **params}
    plant = plants.make_plant(NAME, {**params, "tyre_model": tyres})
    force = 2000.0
    plant.reset()
    speed = plant.reader("speed")
    for _ in run(plant, 1.0, drive=force):
        pass
    v = speed()
    accel = v / 1.0
    mean_drag = p["drag_coefficient"] * v**2 / 3.0  # drag averaged over a linear ramp
    paper = (force - mean_drag) / p["mass"]
    # The paper's model ignores the wheels' spin inertia (36 kg equivalent): measured
    # -1.6 % (defaults), -2.3 % (1500 kg, r = 0.4 m); bound 5 % (issue).
    assert accel == pytest.approx(paper, rel=0.05)
    # With it included, "control = force at the contact patch" holds for any wheel
    # radius: measured 0.04 %, 0.03 % (contact), -0.23 %, -0.33 % (Magic Formula: the
    # whole second runs below its 1 m/s slip-speed floor); bounds 0.2 % and 0.5 %.
    bound = 0.002 if tyres == "contact" else 0.005
    assert accel == pytest.approx((force - mean_drag) / rolling_inertia_mass(plant), rel=bound)


@pytest.mark.slow
def test_top_speed_under_constant_drive(car):
    force, b = 1200.0, DEFAULTS["drag_coefficient"]
    top = math.sqrt(force / b)  # 60.3 m/s, below the 69.4 m/s governor
    tau = rolling_inertia_mass(car) / math.sqrt(force * b)  # 109 s
    car.reset()
    speed = car.reader("speed")
    history = [speed() for _ in run(car, 400.0, drive=force)]
    assert history[-1] == pytest.approx(top, rel=0.05)  # measured -0.11 % (tanh(3.7) = 0.9988)
    # The whole run follows v = top*tanh(t/tau): measured worst 0.04 % after 1 s
    # (contact); 0.25 % at 0.6-0.8 m/s (Magic Formula, below its slip-speed floor), then
    # 0.02 %.
    t = CONTROL_PERIOD * np.arange(1, len(history) + 1)
    np.testing.assert_allclose(history[10:], top * np.tanh(t[10:] / tau), rtol=0.003)
    np.testing.assert_allclose(history[20:], top * np.tanh(t[20:] / tau), rtol=0.002)
    # Rolling losses: none are modelled (no rolling resistance, no bearing friction),
    # so what the drive force does not spend on drag and acceleration is ~0.
    accel = (history[-1] - history[-11]) / 1.0
    loss = force - b * history[-1] ** 2 - rolling_inertia_mass(car) * accel
    assert abs(loss) < 5.0  # N; measured 0.5 N


def test_governor_caps_wheel_speed(car):
    """Beyond the tyres' grip the drive spins the rear wheels, up to the rev limit only."""
    limit = DEFAULTS["rev_limit"]
    car.reset(speed=65.0)
    for _ in run(car, 15.0, drive=3000.0):  # 3 kN > drag 1.6 kN at the limit
        pass
    # kv = 20 kN s/m: 1.4 kN of surplus at the limit, less the wheels' creep; measured
    # +0.04 m/s (contact), -0.38 m/s (Magic Formula: 0.55 % drive slip at 1.6 kN).
    slip = 0.0 if car.params["tyre_model"] == "contact" else 0.0055 * limit
    assert car.reader("speed")() == pytest.approx(limit - slip, abs=0.2)
    # From rest at the full 22 kN (twice the rear tyres' grip) the wheels spin at the
    # limit while the car accelerates at what the tyres transmit, and stays sane.
    car.reset()
    wheel = car.model.joint("wheel_rl").dofadr[0]
    for _ in run(car, 3.0, drive=DEFAULTS["force_limit"]):
        assert car.insane() is None
        assert car.data.qvel[wheel] * car.rolling_radius < limit + 1.5  # measured +1.1 m/s
    # Traction-limited: measured 6.1 m/s^2 (contact: mu*g*rear share, with load
    # transfer), 3.7 m/s^2 (Magic Formula: a tyre spinning at 70 m/s slides at about
    # half its peak force).
    low, high = (4.0, 8.0) if car.params["tyre_model"] == "contact" else (3.0, 5.0)
    assert low < car.reader("speed")() / 3.0 < high


# -- plant adapter -------------------------------------------------------------------


def test_reset_at_speed_sits_on_the_ground_without_bounce(car):
    car.reset(x=5.0, y=-3.0, heading=2.0, speed=20.0)
    read = {s: car.reader(s) for s in car.signals}
    assert read["x"]() == 5.0 and read["y"]() == -3.0
    assert read["heading"]() == pytest.approx(2.0, abs=1e-12)
    assert read["speed"]() == pytest.approx(20.0, rel=1e-6)
    assert read["yaw_rate"]() == 0.0 and read["steer_angle"]() == 0.0
    z0 = car.data.qpos[2]
    worst_z, worst_vz = 0.0, 0.0
    for _ in range(250):
        car.step(1)
        worst_z = max(worst_z, abs(car.data.qpos[2] - z0))
        worst_vz = max(worst_vz, abs(car.data.qvel[2]))
    assert worst_z < 1e-5 and worst_vz < 1e-4  # measured 1e-8 m, 6e-7 m/s (contact); 4e-6 m, 2e-5 m/s (sprung)
    # Coasting: only drag acts.
    assert read["speed"]() == pytest.approx(20.0 - 0.5 * 0.33 * 400 / rolling_inertia_mass(car), rel=1e-4)
    assert read["heading"]() == pytest.approx(2.0, abs=1e-5)


def test_heading_is_continuous_and_reset_restarts_it(car):
    car.reset(speed=5.0, heading=3.0)
    heading = car.reader("heading")
    yaw_rate = car.reader("yaw_rate")
    previous = heading()
    drive = DEFAULTS["drag_coefficient"] * 25.0
    for _ in run(car, 20.0, steer=0.5, drive=drive):
        now = heading()
        assert 0.0 <= now - previous < 0.2  # turning left, never a 2*pi jump
        previous = now
    # Kinematic yaw rate v*tan(phi)/L; measured 1.2 % below it (tyre slip).
    kinematic = car.reader("speed")() * math.tan(0.5) / DEFAULTS["wheelbase"]
    assert yaw_rate() == pytest.approx(kinematic, rel=0.03)
    assert previous > 3.0 + 2.0 * math.pi * 2  # more than two turns (measured 2.9), unwrapped
    car.reset(heading=-3.0)
    assert heading() == pytest.approx(-3.0, abs=1e-12)


def _checked(plant):
    """insane()'s answer, after asserting check() (compiled common case) says the same
    as unstable() or insane()."""
    assert plant.check() == (plant.unstable() or plant.insane())
    return plant.insane()


def test_insane_reasons(car):
    car.reset(speed=10.0)
    assert _checked(car) is None and car.check() is None
    data, q = car.data, 0
    data.qpos[q + 3 : q + 7] = (0.0, 1.0, 0.0, 0.0)  # upside down
    assert _checked(car).startswith("rolled over")
    car.reset()
    data.qpos[2] += 1.0
    assert _checked(car).startswith("left the ground")
    car.reset(speed=200.0)
    assert _checked(car).startswith("absurd speed")
    car.reset()
    data.qvel[7] = math.nan
    assert _checked(car).startswith("non-finite")
    car.reset()
    data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 1
    assert car.check().startswith("MuJoCo reported an unstable simulation (mjWARN_BADQACC")


@pytest.mark.parametrize("tyres", TYRE_MODELS)
def test_same_inputs_give_the_same_numbers_bit_for_bit(tyres):
    runs = []
    for _ in range(2):
        plant = plants.make_plant(NAME, {"tyre_model": tyres})
        plant.reset(speed=15.0, heading=0.3)
        for k, _ in enumerate(run(plant, 5.0, drive=4000.0)):
            plant.data.ctrl[plant.actuator_index("steer")] = 0.3 * math.sin(0.7 * k)
        runs.append((plant.data.qpos.copy(), plant.data.qvel.copy()))
    assert runs[0][0].tobytes() == runs[1][0].tobytes()
    assert runs[0][1].tobytes() == runs[1][1].tobytes()


def test_unknown_signal_and_initial_key(car):
    with pytest.raises(ValueError, match="valid signals:"):
        car.reader("velocity")
    with pytest.raises(ValueError, match="valid keys: 'heading', 'speed', 'x', 'y'$"):
        car.reset(yaw=1.0)


def test_a_reset_forgets_the_last_run():
    """A plant reused for a second run gives the numbers of a fresh one (the tyre loop's
    state lives in the model's actuator bias and in the plant)."""
    fresh = plants.make_plant(NAME)
    used = plants.make_plant(NAME)
    used.reset(speed=5.0)
    for _ in run(used, 2.0, drive=20000.0, steer=0.3):
        pass
    states = []
    for plant in (fresh, used):
        plant.reset(speed=12.0)
        for _ in run(plant, 1.0, drive=3000.0, steer=0.1):
            pass
        states.append(plant.data.qpos.copy())
    assert states[0].tobytes() == states[1].tobytes()
