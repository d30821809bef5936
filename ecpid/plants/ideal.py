"""Ideal-equation twins: the paper's own plant equations, integrated like the authors' notebook.

One Euler step per control period, in the update order ``integrator`` names; the same
signal, actuator and parameter names as the MuJoCo plants. No MuJoCo here.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.plants.ideal``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from ecpid.errors import one_of
from ecpid.plants.base import Plant

#: The authors' control periods (s), the default Euler step of each twin.
TIMESTEP = {"ackermann_car": 0.1, "pan_tilt": 0.01}

#: Update orders (module docstring): classic explicit Euler, or rates first.
INTEGRATORS = ("euler", "semi_implicit")

#: Sane bounds used by ``insane``.
MAX_SPEED = 1000.0  # m/s
MAX_RATE = 1e4  # rad/s


class IdealPlant:
    """What both twins share: names, controls, loads, time and the initial state.

    Subclasses set the class attributes, fill ``_readers`` and implement
    ``_apply_initial``, ``_euler_step``, ``_state_finite``, ``insane`` and ``qpos``.
    """

    name: str = ""
    signals: tuple[str, ...] = ()
    actuators: tuple[str, ...] = ()
    initial_state_keys: tuple[str, ...] = ()
    body_names: tuple[str, ...] = ()  # besides "world", which every plant has
    joint_names: tuple[str, ...] = ()
    n_mocap: int = 0
    batchable = False  # a twin is no MuJoCo model (``Plant.batchable``)

    # The MuJoCo adapter's lookups use only the names above and these tables.
    reader = Plant.reader
    actuator_index = Plant.actuator_index

    def __init__(self, params: Mapping[str, float], timestep: float, *, integrator: str = "euler"):
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be {one_of(INTEGRATORS)}, got {integrator!r}")
        self.params = dict(params)
        self.integrator = integrator
        self._semi = integrator == "semi_implicit"
        self._timestep = float(timestep)
        self._actuator_ids = {name: i for i, name in enumerate(self.actuators)}
        self._ctrl = np.zeros(len(self.actuators))
        self._low = np.zeros(len(self.actuators))
        self._high = np.zeros(len(self.actuators))
        self._readers: dict[str, Callable[[], float]] = {}
        self._xfrc = np.zeros((1 + len(self.body_names), 6))
        self._qfrc = np.zeros(len(self.joint_names))
        self._wind = np.zeros(3)
        self._mocap = np.zeros((self.n_mocap, 3))
        self._identity = np.eye(3)
        self._steps = 0

    def _set_range(self, actuator: str, limit: float) -> None:
        i = self._actuator_ids[actuator]
        self._low[i], self._high[i] = -limit, limit

    def actuator_range(self, name: str) -> tuple[float, float]:
        """Control range ``(low, high)`` of actuator ``name``, in its control units."""
        i = self.actuator_index(name)
        return (float(self._low[i]), float(self._high[i]))

    def _control(self, i: int) -> float:
        """Control ``i`` clamped to its range (MuJoCo clamps ``ctrl`` the same way)."""
        u = self._ctrl.item(i)
        low, high = self._low.item(i), self._high.item(i)
        return low if u < low else high if u > high else u

    # -- state -----------------------------------------------------------------

    def reset(self, **initial: float) -> None:
        """Reset to the initial state given by keyword (SI units; others zero), time 0."""
        state = Plant.initial_state(self, initial)
        self._ctrl[:] = 0.0
        self.clear_loads()
        self._steps = 0
        self._apply_initial(state)

    def _apply_initial(self, state: dict[str, float]) -> None:
        raise NotImplementedError

    def scene_qpos(self, states, scene_plant: Plant):
        """MuJoCo ``qpos`` rows posing the MJCF model of the same name at these ideal
        states (``scene_plant.ideal_qpos``), for the 3D scene of a recording."""
        return scene_plant.ideal_qpos(states)

    # -- the plant protocol the runner drives ----------------------------------

    @property
    def timestep(self) -> float:
        """Euler step (s)."""
        return self._timestep

    @property
    def ctrl(self) -> np.ndarray:
        """Control inputs, indexed by ``actuator_index`` (writable array)."""
        return self._ctrl

    def step(self, nstep: int) -> None:
        """Advance ``nstep`` Euler steps with the current controls and loads."""
        for _ in range(nstep):
            self._euler_step()
        self._steps += nstep

    def _euler_step(self) -> None:
        raise NotImplementedError

    def unstable(self) -> str | None:
        """Why the integration broke down (non-finite state), else ``None``."""
        if not self._state_finite():
            return f"non-finite state at t={self.time:.4g} s"
        return None

    def _state_finite(self) -> bool:
        raise NotImplementedError

    def insane(self) -> str | None:
        """Why the state left sane bounds, or ``None`` while it is sane."""
        raise NotImplementedError

    def check(self) -> str | None:
        """``unstable() or insane()``: why the run must stop now, else ``None``."""
        return self.unstable() or self.insane()

    def body_index(self, name: str) -> int:
        """Row of body ``name`` in ``xfrc_applied`` (0 is ``world``)."""
        if name == "world":
            return 0
        try:
            return 1 + self.body_names.index(name)
        except ValueError:
            raise ValueError(
                f"the ideal {self.name} has no body '{name}'; "
                f"bodies: {one_of(('world', *self.body_names))}"
            ) from None

    def joint_dof(self, name: str) -> int:
        """Index of joint ``name`` in ``qfrc_applied``."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ValueError(
                f"the ideal {self.name} has no joint '{name}'"
                + (f"; joints: {one_of(self.joint_names)}" if self.joint_names else "")
            ) from None

    @property
    def xfrc_applied(self) -> np.ndarray:
        """External wrenches (force N, torque N m), world frame, one row per body."""
        return self._xfrc

    @property
    def qfrc_applied(self) -> np.ndarray:
        """Generalised forces added to the joints (N m)."""
        return self._qfrc

    def body_rotation(self, index: int) -> np.ndarray:
        """Rotation matrix (3x3, body to world) of body ``index``."""
        return self._identity

    @property
    def wind(self) -> np.ndarray:
        """Wind velocity (m/s, world frame) (writable)."""
        return self._wind

    def clear_loads(self) -> None:
        """Remove external wrenches, joint torques and wind."""
        self._xfrc[:] = 0.0
        self._qfrc[:] = 0.0
        self._wind[:] = 0.0

    @property
    def time(self) -> float:
        """Simulated time (s): steps taken since ``reset`` times the timestep."""
        return self._steps * self._timestep

    @property
    def mocap_pos(self) -> np.ndarray:
        return self._mocap


class IdealCarPlant(IdealPlant):
    """Kinematic bicycle with ``m v' = F - b v|v|`` (module docstring)."""

    name = "ackermann_car"
    signals = ("speed", "heading", "yaw_rate", "x", "y", "steer_angle")
    actuators = ("steer", "drive")
    initial_state_keys = ("x", "y", "heading", "speed")
    body_names = ("chassis",)

    def __init__(self, params: Mapping[str, float], timestep: float, *, integrator: str = "euler"):
        super().__init__(params, timestep, integrator=integrator)
        p = self.params
        self.mass = p["mass"]
        self.wheelbase = p["wheelbase"]
        self.drag = p["drag_coefficient"]
        self._set_range("steer", p["steer_limit"])
        self._set_range("drive", p["force_limit"])
        self._steer = self._actuator_ids["steer"]
        self._drive = self._actuator_ids["drive"]
        self._rotation = np.eye(3)
        self._qpos = np.zeros(5)
        self._readers = {
            "speed": lambda: self._v,
            "heading": lambda: self._th,
            "yaw_rate": lambda: self._v * math.tan(self._phi) / self.wheelbase,
            "x": lambda: self._x,
            "y": lambda: self._y,
            "steer_angle": lambda: self._phi,
        }
        self.reset()

    def _apply_initial(self, state: dict[str, float]) -> None:
        self._x, self._y = state["x"], state["y"]
        self._th, self._v = state["heading"], state["speed"]
        self._phi = 0.0
        self._s = 0.0

    def _euler_step(self) -> None:
        x, y, th, v = self._x, self._y, self._th, self._v
        phi = self._control(self._steer)
        cos_th, sin_th = math.cos(th), math.sin(th)
        xfrc, wind = self._xfrc, self._wind
        force = self._control(self._drive) + (xfrc.item(1, 0) * cos_th + xfrc.item(1, 1) * sin_th)
        airspeed = v - (wind.item(0) * cos_th + wind.item(1) * sin_th)
        dt = self._timestep
        dv = (force - self.drag * (airspeed * abs(airspeed))) / self.mass
        if self._semi:  # v, then heading, then position, each from the ones just updated
            v = v + dt * dv
            th = th + dt * (v * math.tan(phi) / self.wheelbase)
            cos_th, sin_th = math.cos(th), math.sin(th)
            self._v, self._th = v, th
        else:
            self._v = v + dt * dv
            self._th = th + dt * (v * math.tan(phi) / self.wheelbase)
        self._x = x + dt * (v * cos_th)
        self._y = y + dt * (v * sin_th)
        self._s += dt * v
        self._phi = phi

    def body_rotation(self, index: int) -> np.ndarray:
        if index != 1:
            return self._identity
        c, s = math.cos(self._th), math.sin(self._th)
        r = self._rotation
        r[0, 0], r[0, 1], r[1, 0], r[1, 1] = c, -s, s, c
        return r

    @property
    def qpos(self) -> np.ndarray:
        """The drawn state ``(x, y, heading, steer_angle, distance)`` (m, rad, m)."""
        q = self._qpos
        q[0], q[1], q[2], q[3], q[4] = self._x, self._y, self._th, self._phi, self._s
        return q

    def _state_finite(self) -> bool:
        return math.isfinite(self._x + self._y + self._th + self._v + self._s)

    def insane(self) -> str | None:
        if not self._state_finite():
            return "non-finite state"
        if abs(self._v) > MAX_SPEED:
            return f"absurd speed: {self._v:.0f} m/s"
        return None


class IdealPanTiltPlant(IdealPlant):
    """Two independent axes ``I w' + b w = torque`` (module docstring)."""

    name = "pan_tilt"
    signals = ("pan", "tilt", "pan_rate", "tilt_rate")
    actuators = ("pan_torque", "tilt_torque")
    initial_state_keys = ("pan", "tilt", "pan_rate", "tilt_rate")
    joint_names = ("pan", "tilt")
    n_mocap = 1

    def __init__(self, params: Mapping[str, float], timestep: float, *, integrator: str = "euler",
                 pivot: tuple[float, float, float]):
        super().__init__(params, timestep, integrator=integrator)
        p = self.params
        self.target_depth = float(p["target_depth"])
        self.pivot = pivot  # m, world: where the MJCF head's axes meet (pan_tilt.PIVOT)
        self.inertia = (p["pan_inertia"], p["tilt_inertia"])
        self.damping = (p["pan_damping"], p["tilt_damping"])
        self._set_range("pan_torque", p["pan_torque_limit"])
        self._set_range("tilt_torque", p["tilt_torque_limit"])
        self._axes = (self._actuator_ids["pan_torque"], self._actuator_ids["tilt_torque"])
        self._qpos = np.zeros(2)
        self._readers = {
            "pan": lambda: self._angle[0],
            "tilt": lambda: self._angle[1],
            "pan_rate": lambda: self._rate[0],
            "tilt_rate": lambda: self._rate[1],
        }
        self.reset()
        self.set_target(0.0, 0.0)

    def set_target(self, lateral: float, vertical: float) -> None:
        """Move the target to pivot + (target_depth, lateral, vertical) in world (m)."""
        target = self._mocap[0]
        target[0] = self.pivot[0] + self.target_depth
        target[1] = self.pivot[1] + lateral
        target[2] = self.pivot[2] + vertical

    def _apply_initial(self, state: dict[str, float]) -> None:
        self._angle = [state["pan"], state["tilt"]]
        self._rate = [state["pan_rate"], state["tilt_rate"]]

    def _euler_step(self) -> None:
        dt, angle, rate, qfrc = self._timestep, self._angle, self._rate, self._qfrc
        for axis in (0, 1):
            w = rate[axis]
            torque = self._control(self._axes[axis]) + qfrc.item(axis)
            rate[axis] = w + dt * ((torque - self.damping[axis] * w) / self.inertia[axis])
            angle[axis] = angle[axis] + dt * (rate[axis] if self._semi else w)

    @property
    def qpos(self) -> np.ndarray:
        """``(pan, tilt)`` (rad), the MJCF model's ``qpos`` layout."""
        q = self._qpos
        q[0], q[1] = self._angle
        return q

    def _state_finite(self) -> bool:
        return math.isfinite(self._angle[0] + self._angle[1] + self._rate[0] + self._rate[1])

    def insane(self) -> str | None:
        if not self._state_finite():
            return "non-finite state"
        for axis, w in zip(("pan", "tilt"), self._rate):
            if abs(w) > MAX_RATE:
                return f"{axis} spinning absurdly: {w:.0f} rad/s"
        return None


_TWINS: dict[str, type[IdealPlant]] = {"ackermann_car": IdealCarPlant, "pan_tilt": IdealPanTiltPlant}


def make_ideal_plant(
    name: str, params: dict[str, float], timestep: float | None, *, integrator: str = "euler", **options
) -> IdealPlant:
    """The ideal twin of model ``name`` with resolved ``params``; ``timestep`` None gives
    the authors' control period; ``integrator`` one of ``INTEGRATORS``; ``options`` what
    the twin takes from its MJCF kind (the pan-tilt's ``pivot``)."""
    return _TWINS[name](params, TIMESTEP[name] if timestep is None else timestep,
                        integrator=integrator, **options)


__all__ = ["IdealPlant", "IdealCarPlant", "IdealPanTiltPlant", "INTEGRATORS", "TIMESTEP", "make_ideal_plant"]
