"""Ackermann-steered, rear-wheel-drive car (``models/ackermann_car.xml``).

Design notes and definitions: ``docs/design.md`` (section ``ecpid.plants.ackermann``).
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np

from ecpid.angles import wrap_to_pi
from ecpid.compiled import kernel
from ecpid.plants.base import Parameter, Plant
from ecpid.plants import tyres as tyre_law  # its kernel looked up each step: numba's dispatcher once compiled
from ecpid.plants.tyres import COMMONROAD_TYRE, SENSOR_BLOCK, coefficients

XML = "ackermann_car.xml"

#: ``tyre_model`` values: the Magic Formula tyres on a sprung suspension (default), or
#: MuJoCo's Coulomb contact friction on the rigid car of issue 16's baseline.
TYRE_MODELS = ("magic_formula", "contact")
CORNERS = ("fl", "fr", "rl", "rr")

PARAMETERS: dict[str, Parameter] = {
    "mass": Parameter(2140.0, "kg", "total vehicle mass, wheels and knuckles included", 150.0),
    "wheelbase": Parameter(2.5, "m", "distance between the axles", 0.5, 10.0),
    "track": Parameter(1.6, "m", "distance between left and right wheel centres", 0.5, 4.0),
    "wheel_radius": Parameter(0.33, "m", "tyre radius (unloaded)", 0.1, 1.5),
    "drag_coefficient": Parameter(
        0.33, "N s^2/m^2", "b in F = b*v^2, i.e. 0.5*Cd*A*rho_air", 0.0, inclusive=True
    ),
    "tyre_model": Parameter(
        "magic_formula", "", "tyre forces: Pacejka's Magic Formula on a suspension, or MuJoCo's "
        "contact friction on the rigid car", choices=TYRE_MODELS,
    ),
    "tire_friction": Parameter(
        1.0, "1", "road grip: Coulomb coefficient (contact) or the Magic Formula's peak scale", 0.0
    ),
    "spring_rate_front": Parameter(45900.0, "N/m", "suspension spring rate at each front wheel", 0.0),
    "spring_rate_rear": Parameter(46700.0, "N/m", "suspension spring rate at each rear wheel", 0.0),
    "damper_rate_front": Parameter(3350.0, "N s/m", "suspension damping at each front wheel", 0.0, inclusive=True),
    "damper_rate_rear": Parameter(3920.0, "N s/m", "suspension damping at each rear wheel", 0.0, inclusive=True),
    "tyre_vertical_rate": Parameter(310000.0, "N/m", "radial stiffness of each tyre", 0.0),
    "ackermann_fraction": Parameter(
        1.0, "1", "steering geometry: 1 exact Ackermann, 0 parallel (both wheels at phi); "
        "the wheel angles are Ackermann's for a track this many times the real one", 0.0, 2.0,
        inclusive=True,
    ),
    "steer_limit": Parameter(
        math.radians(30.0), "rad", "limit of the bicycle steering angle phi", 0.0, 1.0
    ),
    "force_limit": Parameter(22000.0, "N", "limit of the drive force (both signs)", 0.0),
    "steer_stiffness": Parameter(
        20000.0, "N m/rad", "steering servo gain kp; the servo is critically damped", 0.0
    ),
    "rev_limit": Parameter(
        250.0 / 3.6, "m/s", "governor: largest mean rear-wheel surface speed", 1.0
    ),
}

TIMESTEP = 0.002  # s
#: SI units of the signals and actuators (tables and headers): ``steer`` is a position
#: servo commanded in rad, ``drive`` a force on the rear differential.
UNITS = {"speed": "m/s", "heading": "rad", "yaw_rate": "rad/s", "x": "m", "y": "m", "steer_angle": "rad",
         "steer": "rad", "drive": "N"}

# Fixed design constants (documented in the module docstring).
WHEEL_MASS = 20.0  # kg, each
WHEEL_WIDTH = 0.2  # m
WHEEL_SPIN_GYRATION = 0.45  # I_spin = 0.45 * m_w * r^2
KNUCKLE_MASS = 15.0  # kg, each front knuckle
KNUCKLE_INERTIA = 0.1  # kg m^2, each axis, about the wheel centre
STEER_BODY_MASS = 0.001  # kg, virtual steering body
STEER_BODY_INERTIA = 1e-6  # kg m^2
STEER_ARMATURE = 46.52  # kg m^2, steering wheel, column and assist motor reflected onto phi
CG_HEIGHT = 0.55  # m above ground
PITCH_TO_YAW = 0.95
ROLL_GYRATION_PER_TRACK = 0.375
GOVERNOR_DAMPING = 20000.0  # N s/m, beyond the rev limit
FIT_MARGIN = 1.15  # polynomial fitted over this multiple of the steering limit
MAX_FIT_ERROR = math.radians(0.1)  # rad, per wheel, over the steering range
BODY_CLEARANCE = 0.15  # m, ground to chassis underside at rest
REAR_OVERHANG = 1.0  # m
FRONT_OVERHANG = 0.95  # m
BODY_HALF_WIDTH = 0.68  # m, narrower than the track so the wheels show

SUSPENSION_TRAVEL = 0.15  # m, bump and droop stops either side of the static position
SLIP_SPEED_FLOOR = 1.0  # m/s, least speed dividing the slips (standstill, see design.md)
TYRE_SENSOR_BLOCK = SENSOR_BLOCK  # sensor values per wheel: patch x axis, y axis, velocity, spin, load
GRAVITY = 9.81  # m/s^2, MuJoCo's default
SETTLE_TIME = 3.0  # s, for the car on its suspension to come to rest

#: Sane bounds used by ``CarPlant.insane``.
MAX_TILT = math.radians(60.0)  # chassis up-axis from vertical: rolled over beyond this
MAX_LIFT = 0.5  # m above the resting height: left the ground
MAX_SPEED = 150.0  # m/s


def ackermann_angles(phi, wheelbase: float, track: float):
    """Exact Ackermann wheel angles ``(delta_left, delta_right)`` in rad for bicycle angle ``phi``.

    Positive ``phi`` turns left; then the left wheel is the inner one. Both satisfy
    ``cot(delta_right) - cot(delta_left) = track / wheelbase`` (for ``phi > 0``).
    """
    tan_phi = np.tan(phi)
    k = track / (2.0 * wheelbase)
    return (np.arctan2(tan_phi, 1.0 - k * tan_phi), np.arctan2(tan_phi, 1.0 + k * tan_phi))


def steering_polynomials(wheelbase: float, track: float, steer_limit: float):
    """Quartic ``polycoef`` rows (left, right) mapping ``phi`` to each knuckle angle.

    Least squares on Chebyshev nodes over ``FIT_MARGIN * steer_limit``; the constant term
    is pinned to zero so the wheels are straight at ``phi = 0``.
    """
    span = FIT_MARGIN * steer_limit
    phi = span * np.cos(np.linspace(0.0, np.pi, 201))
    basis = np.stack([phi, phi**2, phi**3, phi**4], axis=1)
    rows = []
    for delta in ackermann_angles(phi, wheelbase, track):
        coef, *_ = np.linalg.lstsq(basis, delta, rcond=None)
        rows.append([0.0, *coef])
    return np.array(rows)


def mass_properties(p: dict[str, float]) -> dict[str, np.ndarray | float]:
    """Chassis mass, centre of mass and diagonal inertia, and the unsprung parts.

    Positions are in the chassis frame (origin at the rear-axle centre, wheel-centre
    height). Raises ``ValueError`` when the mass cannot hold the fixed parts.
    """
    m, wheelbase, track, r = p["mass"], p["wheelbase"], p["track"], p["wheel_radius"]
    i_spin = WHEEL_SPIN_GYRATION * WHEEL_MASS * r**2
    i_diam = 0.5 * i_spin + WHEEL_MASS * WHEEL_WIDTH**2 / 12.0
    half = 0.5 * track
    # (mass, position, diagonal inertia) of every part that is not the chassis body.
    wheel = np.array([i_diam, i_spin, i_diam])
    knuckle = np.full(3, KNUCKLE_INERTIA)
    parts = [
        (WHEEL_MASS, (wheelbase, half, 0.0), wheel),
        (WHEEL_MASS, (wheelbase, -half, 0.0), wheel),
        (WHEEL_MASS, (0.0, half, 0.0), wheel),
        (WHEEL_MASS, (0.0, -half, 0.0), wheel),
        (KNUCKLE_MASS, (wheelbase, half, 0.0), knuckle),
        (KNUCKLE_MASS, (wheelbase, -half, 0.0), knuckle),
        (STEER_BODY_MASS, (wheelbase, 0.0, 0.0), np.full(3, STEER_BODY_INERTIA)),
    ]
    m_parts = sum(mp for mp, _, _ in parts)
    m_chassis = m - m_parts
    if m_chassis < 0.5 * m:
        raise ValueError(
            f"mass must be at least {2.0 * m_parts:.0f} kg so the chassis outweighs the "
            f"wheels and knuckles ({m_parts:.0f} kg), got {m}"
        )
    com = np.array([0.5 * wheelbase, 0.0, CG_HEIGHT - r])  # whole vehicle
    moment = sum(mp * np.array(pos) for mp, pos, _ in parts)
    com_chassis = (m * com - moment) / m_chassis

    def about_com(mass, pos, inertia):
        d = np.asarray(pos) - com
        return inertia + mass * np.array([d[1] ** 2 + d[2] ** 2, d[0] ** 2 + d[2] ** 2, d[0] ** 2 + d[1] ** 2])

    yaw = m * (0.5 * wheelbase) ** 2
    total = np.array([m * (ROLL_GYRATION_PER_TRACK * track) ** 2, PITCH_TO_YAW * yaw, yaw])
    inertia_chassis = total - sum(about_com(*part) for part in parts) - about_com(m_chassis, com_chassis, 0.0)
    if np.any(inertia_chassis <= 0.0):
        raise ValueError(f"mass {m} kg is too small for the wheelbase and track given")
    # Inertia the steering servo sees, at phi = 0 (both polynomial slopes are ~1).
    steer_inertia = STEER_ARMATURE + STEER_BODY_INERTIA + 2.0 * (KNUCKLE_INERTIA + i_diam)
    return {
        "chassis_mass": m_chassis,
        "chassis_com": com_chassis,
        "chassis_inertia": inertia_chassis,
        "com": com,
        "wheel_spin_inertia": i_spin,
        "wheel_diameter_inertia": i_diam,
        "steer_inertia": steer_inertia,
    }


def apply(root, p: dict[str, float], timestep: float) -> None:
    """Write parameters ``p`` into the parsed ``dm_control.mjcf`` model ``root``."""
    wheelbase, track, r = p["wheelbase"], p["track"], p["wheel_radius"]
    half = 0.5 * track
    mp = mass_properties(p)
    root.option.timestep = timestep

    chassis = root.find("body", "chassis")
    chassis.pos = [0.0, 0.0, r]
    chassis.inertial.mass = mp["chassis_mass"]
    chassis.inertial.pos = mp["chassis_com"]
    chassis.inertial.diaginertia = mp["chassis_inertia"]
    # Body shell: clearance above ground, overhangs around the axles.
    length = wheelbase + REAR_OVERHANG + FRONT_OVERHANG
    shell = root.find("geom", "body_shell")
    shell.pos = [0.5 * (wheelbase + FRONT_OVERHANG - REAR_OVERHANG), 0.0, BODY_CLEARANCE - r + 0.3]
    shell.size = [0.5 * length, BODY_HALF_WIDTH, 0.3]
    cabin = root.find("geom", "cabin")
    cabin.pos = [0.45 * wheelbase, 0.0, BODY_CLEARANCE - r + 0.82]
    cabin.size = [0.3 * length, BODY_HALF_WIDTH - 0.05, 0.22]

    root.find("site", "drag_point").pos = mp["com"]  # the drag law (CarPlant.step) acts here

    root.find("body", "steer_body").pos = [wheelbase, 0.0, 0.0]
    root.find("body", "knuckle_left").pos = [wheelbase, half, 0.0]
    root.find("body", "knuckle_right").pos = [wheelbase, -half, 0.0]
    root.find("body", "wheel_rear_left").pos = [0.0, half, 0.0]
    root.find("body", "wheel_rear_right").pos = [0.0, -half, 0.0]
    wheel_inertia = [mp["wheel_diameter_inertia"], mp["wheel_spin_inertia"], mp["wheel_diameter_inertia"]]
    for corner in ("front_left", "front_right", "rear_left", "rear_right"):
        body = root.find("body", f"wheel_{corner}")
        body.inertial.mass = WHEEL_MASS
        body.inertial.diaginertia = wheel_inertia
        tyre = root.find("geom", f"tyre_{corner}")
        tyre.size = [r]
        mu = p["tire_friction"]
        pair = root.find("contact", f"road_{corner}")
        pair.friction = [mu, mu, 0.0, 0.0, 0.0]
        pair.condim = 3 if p["tyre_model"] == "contact" else 1
        root.find("geom", f"rim_{corner}").size = [r, 0.5 * WHEEL_WIDTH]

    if p["tyre_model"] == "contact":
        _remove_tyre_model(root)
    else:
        _apply_suspension(root, p, mp)

    steering_track = p["ackermann_fraction"] * track
    left, right = steering_polynomials(wheelbase, steering_track, p["steer_limit"])
    phi = np.linspace(-p["steer_limit"], p["steer_limit"], 401)
    for coef, exact in zip((left, right), ackermann_angles(phi, wheelbase, steering_track)):
        worst = np.abs(np.polynomial.polynomial.polyval(phi, coef) - exact).max()
        if worst > MAX_FIT_ERROR:
            raise ValueError(
                f"steer_limit: a quartic cannot follow the Ackermann angles over "
                f"+-{p['steer_limit']:.3f} rad for wheelbase {wheelbase} m and track {track} m "
                f"(error {math.degrees(worst):.2f} deg)"
            )
    for side, coef in (("left", left), ("right", right)):
        equality = root.find("equality", f"ackermann_{side}")
        equality.polycoef = coef
        equality.solref = [2.0 * timestep, 1.0]

    steer = root.find("actuator", "steer")
    steer.ctrlrange = [-p["steer_limit"], p["steer_limit"]]
    steer.kp = p["steer_stiffness"]
    steer.kv = 2.0 * math.sqrt(p["steer_stiffness"] * mp["steer_inertia"])
    root.find("joint", "steer_bicycle").armature = STEER_ARMATURE

    for joint in root.find("tendon", "rear_differential").get_children("joint"):
        joint.coef = 0.5 * r
    root.find("actuator", "drive").ctrlrange = [-p["force_limit"], p["force_limit"]]
    brake = 2.0 * p["force_limit"]
    for name, sign in (("governor_forward", 1.0), ("governor_reverse", -1.0)):
        governor = root.find("actuator", name)
        governor.biasprm = [sign * GOVERNOR_DAMPING * p["rev_limit"], 0.0, -GOVERNOR_DAMPING]
        governor.forcerange = sorted([0.0, -sign * brake])


def _remove_tyre_model(root) -> None:
    """Take the suspension, tyre actuators and tyre sensors out: the rigid car."""
    for kind, names in (
        ("joint", [f"suspension_{c}" for c in CORNERS]),
        ("site", [f"{what}_{c}" for c in CORNERS for what in ("patch", "load")]),
        ("actuator", [f"tyre_{what}_{c}" for c in CORNERS for what in ("x", "y", "spin")]),
        ("sensor", [f"{what}_{c}" for c in CORNERS
                    for what in ("patch_x", "patch_y", "patch_velocity", "spin", "load")]),
    ):
        for name in names:
            root.find(kind, name).remove()


def corner_loads(p: dict[str, float], mp: dict) -> dict[str, float]:
    """Static load (N) each suspension spring carries: the chassis weight shared by the
    axles by its centre of mass, half to each side (the unsprung parts stand on the tyres)."""
    front = mp["chassis_mass"] * GRAVITY * mp["chassis_com"][0] / p["wheelbase"] / 2.0
    rear = mp["chassis_mass"] * GRAVITY / 2.0 - front
    return {"fl": front, "fr": front, "rl": rear, "rr": rear}


def corner_rates(p: dict[str, float]) -> dict[str, tuple[float, float]]:
    """Slider stiffness (N/m) and damping (N s/m) per corner: the spring in series with the
    tyre's radial rate (MuJoCo's contact is near-rigid), the damper seen through it."""
    kt = p["tyre_vertical_rate"]
    rates = {}
    for c in CORNERS:
        axle = "front" if c[0] == "f" else "rear"
        ks, cs = p[f"spring_rate_{axle}"], p[f"damper_rate_{axle}"]
        share = kt / (ks + kt)
        rates[c] = (ks * share, cs * share * share)
    return rates


def _apply_suspension(root, p: dict[str, float], mp: dict) -> None:
    """Rates, preload and travel of the sliders; patch sites under the wheel centres."""
    r, half = p["wheel_radius"], 0.5 * p["track"]
    loads = corner_loads(p, mp)
    for c, (stiffness, damping) in corner_rates(p).items():
        joint = root.find("joint", f"suspension_{c}")
        joint.stiffness = stiffness
        joint.damping = damping
        # q > 0 lifts the wheel towards the chassis; at q = 0 the spring holds the static load.
        joint.springref = -loads[c] / stiffness
        joint.range = [-SUSPENSION_TRAVEL, SUSPENSION_TRAVEL]
        site = root.find("site", f"patch_{c}")
        # Front: on the knuckle (wheel centre); rear: on the chassis below the wheel.
        site.pos = [0.0, 0.0, -r] if c[0] == "f" else [0.0, half if c[1] == "l" else -half, -r]
        root.find("site", f"load_{c}").size = [1.2 * r]


#: Resting poses found so far, by (parameters, timestep): ``CarPlant._settle``.
_RESTS: dict[tuple, tuple[float, float, np.ndarray, float]] = {}


def _rest(model: mujoco.MjModel, free_q: int, free_v: int, tyres: bool) -> tuple[float, float, np.ndarray, float]:
    """``(rest height, rest yaw, rest attitude without the yaw, rolling radius)`` of the car
    let to settle on flat ground from its model's initial pose."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    settle = SETTLE_TIME if tyres else 1.5  # s; the sprung car rings longer
    for _ in range(int(round(settle / model.opt.timestep))):
        mujoco.mj_step(model, data)
    q = free_q
    if not (abs(data.qvel[free_v + 2]) < 1e-4 and np.isfinite(data.qpos).all()):
        raise RuntimeError(f"the car did not come to rest on the ground within {settle} s")
    # Attitude at rest with the yaw removed (it is ~0 anyway).
    qw, qx, qy, qz = data.qpos[q + 3 : q + 7]
    rest_yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    unyaw = np.array([math.cos(-0.5 * rest_yaw), 0.0, 0.0, math.sin(-0.5 * rest_yaw)])
    rest_quat = np.empty(4)
    mujoco.mju_mulQuat(rest_quat, unyaw, data.qpos[q + 3 : q + 7])
    # Rolling radius: height of the rear wheel centres above the ground.
    wheel = model.body("wheel_rear_left").id
    return float(data.qpos[q + 2]), rest_yaw, rest_quat, float(data.xpos[wheel, 2])


@kernel
def aero_drag(velocity: np.ndarray, wind: np.ndarray, b: float, force: np.ndarray) -> None:
    """The aerodynamic drag ``force = -b |a| a`` (N, world axes) on the airspeed
    ``a = velocity - wind`` (m/s, world axes) of drag coefficient ``b`` (N s^2/m^2)."""
    ax, ay, az = velocity[0] - wind[0], velocity[1] - wind[1], velocity[2] - wind[2]
    scale = -b * math.sqrt(ax * ax + ay * ay + az * az)
    force[0] = scale * ax
    force[1] = scale * ay
    force[2] = scale * az


class CarPlant(Plant):
    """Adapter for the Ackermann car.

    Signals: ``speed`` (forward velocity of the rear-axle centre, m/s), ``heading``
    (yaw, rad, continuous across +-pi: each read unwraps against the previous one, so
    read it at least once per half turn; ``reset`` restarts it at the initial
    heading), ``yaw_rate`` (rad/s, about world z), ``x``, ``y`` (rear-axle centre, m),
    ``steer_angle`` (bicycle angle phi, rad). The chassis frame origin is the rear-axle
    centre, so the free joint's state is the bicycle reference point's (qpos: position
    and orientation, qvel: world-frame linear and body-frame angular velocity).

    ``rest_height`` (m) and ``rolling_radius`` (m, wheel-centre height) are measured
    once, by letting the car settle; ``reset`` starts from that resting pose so the
    car neither drops nor bounces.

    ``step`` computes the aerodynamic drag (:func:`aero_drag`) and, with ``tyre_model =
    "magic_formula"``, the four tyre forces before every physics step (``mj_step1``,
    forces, ``mj_step2``); see docs/design.md.
    """

    name = "ackermann_car"
    signals = ("speed", "heading", "yaw_rate", "x", "y", "steer_angle")
    actuators = ("steer", "drive")
    initial_state_keys = ("x", "y", "heading", "speed")
    units = UNITS

    def __init__(self, model: mujoco.MjModel, params):
        super().__init__(model, params)
        m = model
        self._free_q = int(m.joint("chassis_free").qposadr[0])
        self._free_v = int(m.joint("chassis_free").dofadr[0])
        self._wheel_v = [int(m.joint(j).dofadr[0]) for j in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")]
        # Bound ndarray.item: a Python float from one address, no array built.
        self._qpos_at, self._qvel_at = self.data.qpos.item, self.data.qvel.item
        self._readers = {
            "speed": self._read_speed,
            "heading": self._read_heading,
            "yaw_rate": self._read_yaw_rate,
            "x": functools.partial(self._qpos_at, self._free_q),
            "y": functools.partial(self._qpos_at, self._free_q + 1),
            "steer_angle": self._qpos_reader("steer_bicycle"),
        }
        self._yaw_last = 0.0
        self._heading = 0.0
        self._previous_along = np.zeros(4)
        self._bind_drag()
        self._tyres = self.params["tyre_model"] == "magic_formula"
        if self._tyres:
            self._bind_tyres()
            # What ``step`` reads besides MjData's state, so a snapshot of the plant holds it
            # too: each patch's forward speed a physics step earlier (a state coordinate:
            # the spin damping's speed change is its difference from the speed now), and
            # each patch's load, a touch sensor from the last step's acceleration stage
            # (restored as it was; its finite differences would be the contact solver's
            # rounding, N per 1e-6 m, while the state it stems from is perturbed anyway).
            self.hidden_state_names = tuple(f"patch_speed_{c}" for c in CORNERS)
            self._loads = self._tyre_inputs[TYRE_SENSOR_BLOCK - 1 :: TYRE_SENSOR_BLOCK]  # a view
        self._settle()
        self.reset()

    def _bind_drag(self) -> None:
        """Views the per-physics-step drag law reads and writes (no lookups there)."""
        m, d = self.model, self.data
        first = int(m.sensor("drag_velocity").adr[0])
        self._drag_velocity = d.sensordata[first : first + 3]
        ctrl0 = int(m.actuator("drag_x").id)
        assert [int(m.actuator(f"drag_{axis}").id) for axis in "xyz"] == list(range(ctrl0, ctrl0 + 3))
        self._drag_force = d.ctrl[ctrl0 : ctrl0 + 3]
        self._wind = m.opt.wind  # a view: the wind a plan writes (Plant.wind)
        self._drag_coefficient = float(self.params["drag_coefficient"])

    def _bind_tyres(self) -> None:
        """Views and addresses the per-physics-step tyre loop uses (no lookups there)."""
        m, d = self.model, self.data
        first = int(m.sensor("patch_x_fl").adr[0])
        self._tyre_inputs = d.sensordata[first : first + 4 * TYRE_SENSOR_BLOCK]
        for k, c in enumerate(CORNERS):  # the block layout the loop unpacks
            assert int(m.sensor(f"patch_x_{c}").adr[0]) == first + TYRE_SENSOR_BLOCK * k
            assert int(m.sensor(f"load_{c}").adr[0]) == first + TYRE_SENSOR_BLOCK * (k + 1) - 1
        ctrl0 = int(m.actuator("tyre_x_fl").id)
        assert [int(m.actuator(f"tyre_{w}_{c}").id) for c in CORNERS for w in ("x", "y", "spin")] == list(
            range(ctrl0, ctrl0 + 12))
        self._tyre_ctrl = d.ctrl[ctrl0 : ctrl0 + 12]
        self._spin_damping = m.actuator_biasprm[ctrl0 + 2 : ctrl0 + 12 : 3, 2]  # a view
        self._tyre_set = coefficients(COMMONROAD_TYRE)
        self._tyre_settings = np.array([self.params["tire_friction"], self.params["wheel_radius"],
                                        SLIP_SPEED_FLOOR])

    def step(self, nstep: int) -> None:
        """Advance ``nstep`` physics steps; the drag (:func:`aero_drag`) and the Magic
        Formula tyres (``tyres.tyre_step``) act at each one, both compiled, between
        ``mj_step1`` and ``mj_step2``."""
        m, d = self.model, self.data
        step1, step2, drag = mujoco.mj_step1, mujoco.mj_step2, aero_drag
        velocity, wind, b, force = self._drag_velocity, self._wind, self._drag_coefficient, self._drag_force
        tyres = tyre_law.tyre_step if self._tyres else None
        if tyres is not None:
            inputs, tyre_set, settings = self._tyre_inputs, self._tyre_set, self._tyre_settings
            ctrl, damping, previous = self._tyre_ctrl, self._spin_damping, self._previous_along
        for _ in range(nstep):
            step1(m, d)  # positions, velocities and their sensors, at this state
            if tyres is not None:
                tyres(inputs, tyre_set, settings, ctrl, damping, previous)
            drag(velocity, wind, b, force)
            step2(m, d)

    def hidden_state(self) -> np.ndarray:
        """The Magic Formula tyres' memory (none with contact tyres): each patch's forward
        speed a physics step earlier (m/s, :attr:`hidden_state_names`), then its load (N)
        as the next step reads it."""
        if not self._tyres:
            return np.zeros(0)
        return np.concatenate([self._previous_along, self._loads])

    def set_hidden_state(self, values) -> None:
        """Set the tyres' memory (after any ``mj_forward``, which recomputes the loads)."""
        if self._tyres:
            values = np.asarray(values, dtype=float)
            self._previous_along[:] = values[:4]
            self._loads[:] = values[4:]

    def _settle(self) -> None:
        """Find the resting height, attitude and wheel-centre height on flat ground (kept
        per process for each parameter set and timestep: every run of a sweep's car
        settles alike, in tens of milliseconds that a run of a second would feel)."""
        key = (tuple(sorted(self.params.items())), float(self.model.opt.timestep))
        rest = _RESTS.get(key)
        if rest is None:
            rest = _RESTS[key] = _rest(self.model, self._free_q, self._free_v, self._tyres)
        self.rest_height, self._rest_yaw, rest_quat, self.rolling_radius = rest
        self._rest_quat = rest_quat.copy()
        self._yaw_quat = np.empty(4)

    def _apply_initial(self, state: dict[str, float]) -> None:
        data, q, v = self.data, self._free_q, self._free_v
        heading, speed = state["heading"], state["speed"]
        data.qpos[q : q + 3] = (state["x"], state["y"], self.rest_height)
        self._yaw_quat[:] = (math.cos(0.5 * heading), 0.0, 0.0, math.sin(0.5 * heading))
        mujoco.mju_mulQuat(data.qpos[q + 3 : q + 7], self._yaw_quat, self._rest_quat)
        # Level with the road, scaled so that its component along the chassis x axis (pitched
        # at rest by a fraction of a milliradian on the suspension) reads back ``speed``.
        qw, qx, qy, qz = data.qpos[q + 3 : q + 7]
        c, s = math.cos(heading), math.sin(heading)
        level = speed / ((1.0 - 2.0 * (qy * qy + qz * qz)) * c + 2.0 * (qx * qy + qw * qz) * s)
        data.qvel[v : v + 3] = (level * c, level * s, 0.0)
        self._previous_along[:] = speed  # each patch's forward speed a step earlier (m/s)
        if self._tyres:  # the reset's mj_forward must not see the last run's spin damping
            self._spin_damping[:] = 0.0
        spin = speed / (self.params["wheel_radius"] if self._tyres else self.rolling_radius)
        for dof in self._wheel_v:
            data.qvel[dof] = spin  # rolling without slip
        self._heading = heading
        self._yaw_last = wrap_to_pi(heading)

    def _quaternion(self) -> tuple[float, float, float, float]:
        q, qpos = self._free_q + 3, self._qpos_at
        return qpos(q), qpos(q + 1), qpos(q + 2), qpos(q + 3)

    def _read_speed(self) -> float:
        qw, qx, qy, qz = self._quaternion()
        v, qvel = self._free_v, self._qvel_at
        # Chassis x axis in world coordinates (from the quaternion) dot world velocity.
        return (
            (1.0 - 2.0 * (qy * qy + qz * qz)) * qvel(v)
            + 2.0 * (qx * qy + qw * qz) * qvel(v + 1)
            + 2.0 * (qx * qz - qw * qy) * qvel(v + 2)
        )

    def _read_yaw_rate(self) -> float:
        qw, qx, qy, qz = self._quaternion()
        v, qvel = self._free_v + 3, self._qvel_at
        # World z component of the body-frame angular velocity.
        return (
            2.0 * (qx * qz - qw * qy) * qvel(v)
            + 2.0 * (qy * qz + qw * qx) * qvel(v + 1)
            + (1.0 - 2.0 * (qx * qx + qy * qy)) * qvel(v + 2)
        )

    def _read_heading(self) -> float:
        qw, qx, qy, qz = self._quaternion()
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        self._heading += wrap_to_pi(yaw - self._yaw_last)
        self._yaw_last = yaw
        return self._heading

    def ideal_qpos(self, states):
        """``qpos`` rows posing the car at ideal bicycle states ``(x, y, heading, phi,
        distance)``: the chassis at its resting pose at ``(x, y, heading)``, the bicycle
        steering at ``phi``, the knuckles at the exact Ackermann angles, every wheel turned
        by ``distance / rolling_radius``. A non-finite row gives a NaN row (the scene
        leaves it out). Resets the plant."""
        states = np.asarray(states, dtype=float)
        model, data = self.model, self.data
        address = {j: int(model.joint(j).qposadr[0]) for j in
                   ("steer_bicycle", "steer_left", "steer_right", "wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")}
        wheels = [address[j] for j in ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")]
        out = np.full((len(states), model.nq), np.nan)
        for row, (x, y, heading, phi, distance) in zip(out, states):
            if not np.isfinite((x, y, heading, phi, distance)).all():
                continue
            self.reset(x=x, y=y, heading=heading)
            left, right = ackermann_angles(phi, self.params["wheelbase"],
                                           self.params["ackermann_fraction"] * self.params["track"])
            data.qpos[address["steer_bicycle"]] = phi
            data.qpos[address["steer_left"]] = left
            data.qpos[address["steer_right"]] = right
            data.qpos[wheels] = distance / self.rolling_radius
            row[:] = data.qpos
        return out

    def insane(self) -> str | None:
        if not self._state_finite():
            return "non-finite state (qpos or qvel)"
        return self._bounds()

    def _bounds(self) -> str | None:
        _, qx, qy, _ = self._quaternion()
        up_z = 1.0 - 2.0 * (qx * qx + qy * qy)  # world z of the chassis z axis
        if up_z < math.cos(MAX_TILT):
            return f"rolled over: chassis tilted {math.degrees(math.acos(max(-1.0, up_z))):.0f} deg"
        lift = self._qpos_at(self._free_q + 2) - self.rest_height
        if lift > MAX_LIFT:
            return f"left the ground: chassis {lift:.2f} m above its resting height"
        speed = abs(self._read_speed())
        if speed > MAX_SPEED:
            return f"absurd speed: {speed:.0f} m/s"
        return None
