"""Pan-tilt camera head (``models/pan_tilt.xml``).

Design notes and definitions: ``docs/design.md`` (section ``ecpid.plants.pan_tilt``).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ecpid.plants.base import Parameter, Plant

XML = "pan_tilt.xml"

PARAMETERS: dict[str, Parameter] = {
    "pan_inertia": Parameter(0.3, "kg m^2", "inertia about the pan axis at tilt 0 (whole head)", 0.0),
    "tilt_inertia": Parameter(0.7, "kg m^2", "inertia of the tilt link about the tilt axis", 0.0),
    "pan_damping": Parameter(0.3, "N m s/rad", "viscous damping of the pan joint", 0.0, inclusive=True),
    "tilt_damping": Parameter(0.7, "N m s/rad", "viscous damping of the tilt joint", 0.0, inclusive=True),
    "pan_frictionloss": Parameter(0.0, "N m", "Coulomb friction torque of the pan joint", 0.0, inclusive=True),
    "tilt_frictionloss": Parameter(0.0, "N m", "Coulomb friction torque of the tilt joint", 0.0, inclusive=True),
    "com_offset": Parameter(
        0.002, "m", "tilt-link centre of mass ahead of the tilt axis (negative: behind)", -0.1, 0.1
    ),
    "tilt_mass": Parameter(2.0, "kg", "mass of the tilt link (camera payload)", 0.0),
    "target_depth": Parameter(10.0, "m", "target distance ahead of the pivot", 0.0),
    "pan_torque_limit": Parameter(20.0, "N m", "pan actuator torque limit (both signs)", 0.0),
    "tilt_torque_limit": Parameter(20.0, "N m", "tilt actuator torque limit (both signs)", 0.0),
}

TIMESTEP = 0.001  # s
#: SI units of the signals and actuators (tables and headers).
UNITS = {"pan": "rad", "tilt": "rad", "pan_rate": "rad/s", "tilt_rate": "rad/s",
         "pan_torque": "N m", "tilt_torque": "N m"}
PIVOT = (0.0, 0.0, 1.0)  # m, world position of the axes' intersection
#: What the ideal twin takes from this model: where to draw its target in the scene.
TWIN_OPTIONS = {"pivot": PIVOT}
PAN_LINK_MASS = 1.5  # kg
MAX_RATE = 100.0  # rad/s; faster is "spinning absurdly"


def aim_angles(depth: float, lateral: float, vertical: float) -> tuple[float, float]:
    """Pan and tilt (rad) that put a target at (depth, lateral, vertical) from the pivot
    exactly on the optical axis of this pan-over-tilt head."""
    return math.atan2(lateral, depth), math.atan2(vertical, math.hypot(depth, lateral))


def link_inertias(p: dict[str, float]) -> dict[str, np.ndarray]:
    """Central inertias of the pan and tilt links that realise the named inertias."""
    offset2 = p["tilt_mass"] * p["com_offset"] ** 2
    tilt_yy = p["tilt_inertia"] - offset2
    tilt_zz = 2.0 / 3.0 * p["pan_inertia"] - offset2
    if tilt_yy <= 0.0 or tilt_zz <= 0.0:
        raise ValueError(
            f"com_offset: tilt_mass*com_offset^2 = {offset2:g} kg m^2 must stay below "
            "tilt_inertia and 2/3 of pan_inertia"
        )
    # Any triple obeying the triangle inequality is a real body; this one has Ixx != Izz
    # so that the pan inertia depends on tilt.
    tilt_xx = abs(tilt_yy - tilt_zz) + 0.5 * min(tilt_yy, tilt_zz)
    return {
        "tilt": np.array([tilt_xx, tilt_yy, tilt_zz]),
        "pan": np.full(3, p["pan_inertia"] / 3.0),
    }


def apply(root, p: dict[str, float], timestep: float) -> None:
    """Write parameters ``p`` into the parsed ``dm_control.mjcf`` model ``root``."""
    root.option.timestep = timestep
    inertia = link_inertias(p)
    pan_link = root.find("body", "pan_link")
    pan_link.pos = list(PIVOT)
    pan_link.inertial.mass = PAN_LINK_MASS
    pan_link.inertial.diaginertia = inertia["pan"]
    tilt_link = root.find("body", "tilt_link")
    tilt_link.inertial.mass = p["tilt_mass"]
    tilt_link.inertial.pos = [p["com_offset"], 0.0, 0.0]
    tilt_link.inertial.diaginertia = inertia["tilt"]
    for axis in ("pan", "tilt"):
        joint = root.find("joint", axis)
        joint.damping = p[f"{axis}_damping"]
        joint.frictionloss = p[f"{axis}_frictionloss"]
        limit = p[f"{axis}_torque_limit"]
        root.find("actuator", f"{axis}_torque").ctrlrange = [-limit, limit]
    root.find("body", "target").pos = [PIVOT[0] + p["target_depth"], PIVOT[1], PIVOT[2]]


class PanTiltPlant(Plant):
    """Adapter for the pan-tilt head.

    Signals: ``pan``, ``tilt`` (rad), ``pan_rate``, ``tilt_rate`` (rad/s).
    """

    name = "pan_tilt"
    signals = ("pan", "tilt", "pan_rate", "tilt_rate")
    actuators = ("pan_torque", "tilt_torque")
    initial_state_keys = ("pan", "tilt", "pan_rate", "tilt_rate")
    units = UNITS

    def __init__(self, model: mujoco.MjModel, params):
        super().__init__(model, params)
        m = model
        self.target_depth = float(self.params["target_depth"])
        self.pivot = PIVOT
        self._target = self.data.mocap_pos[int(m.body("target").mocapid[0])]
        self._q = {axis: int(m.joint(axis).qposadr[0]) for axis in ("pan", "tilt")}
        self._v = {axis: int(m.joint(axis).dofadr[0]) for axis in ("pan", "tilt")}
        self._rates = (self._v["pan"], self._v["tilt"])
        self._rate_dofs, self._max_rate = np.array(self._rates, dtype=np.int64), MAX_RATE
        self._readers = {
            "pan": self._qpos_reader("pan"),
            "tilt": self._qpos_reader("tilt"),
            "pan_rate": self._qvel_reader("pan"),
            "tilt_rate": self._qvel_reader("tilt"),
        }
        self.reset()

    def set_target(self, lateral: float, vertical: float) -> None:
        """Move the target to pivot + (target_depth, lateral, vertical) in world (m)."""
        self._target[1] = PIVOT[1] + lateral
        self._target[2] = PIVOT[2] + vertical

    def _apply_initial(self, state: dict[str, float]) -> None:
        data = self.data
        for axis in ("pan", "tilt"):
            data.qpos[self._q[axis]] = state[axis]
            data.qvel[self._v[axis]] = state[f"{axis}_rate"]

    def insane(self) -> str | None:
        if not self._state_finite():
            return "non-finite state (qpos or qvel)"
        rate = self.data.qvel.item
        pan, tilt = self._rates
        if abs(rate(pan)) > MAX_RATE or abs(rate(tilt)) > MAX_RATE:
            axis, dof = ("pan", pan) if abs(rate(pan)) > MAX_RATE else ("tilt", tilt)
            return f"{axis} spinning absurdly: {rate(dof):.0f} rad/s"
        return None
