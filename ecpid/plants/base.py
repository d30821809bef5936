"""What every model kind shares: parameter declarations and the plant adapter base.

Readers compute signals from ``qpos``/``qvel`` (the state now), never ``sensordata``
(one substep old after ``mj_step``). This module imports only ``ecpid.compiled``.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.plants.base``).
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Callable, Mapping
from typing import NamedTuple

import mujoco
import numpy as np

from ecpid.compiled import inline, kernel


_BAD_STATE_WARNINGS = (
    int(mujoco.mjtWarning.mjWARN_BADQACC),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
)
BAD_WARNING_INDICES = np.array(_BAD_STATE_WARNINGS, dtype=np.int64)
_NO_DOFS = np.zeros(0, dtype=np.int64)


@kernel
def _quick_check(qpos, qvel, warnings, bad, rate_dofs, max_rate) -> bool:
    """The common case of ``Plant.check`` (:func:`state_ok`), in one compiled call."""
    return state_ok(qpos, qvel, warnings, bad, rate_dofs, max_rate)


@inline
def state_ok(qpos, qvel, warnings, bad, rate_dofs, max_rate) -> bool:
    """Whether no bad-state warning (``bad``, indices into the counts ``warnings``) was
    counted, every coordinate is finite and no dof of ``rate_dofs`` moves faster than
    ``max_rate`` (rad/s or m/s)."""
    for w in bad:
        if warnings[w]:
            return False
    for v in qpos:
        if not math.isfinite(v):
            return False
    for v in qvel:
        if not math.isfinite(v):
            return False
    for d in rate_dofs:
        if abs(qvel[d]) > max_rate:
            return False
    return True


class Parameter(NamedTuple):
    """One named model parameter: default value, SI unit, meaning and allowed range,
    or for a choice (a structural variant of the model) its allowed names."""

    default: float | str
    unit: str
    doc: str
    minimum: float | None = None  # allowed values are > minimum (or >= if inclusive)
    maximum: float | None = None  # allowed values are < maximum
    inclusive: bool = False
    choices: tuple[str, ...] | None = None  # a choice: one of these names, no number


class Plant:
    """A compiled model with named signals, actuators and a settable initial state.

    Subclasses fill ``_readers`` (signal name -> zero-argument callable) and
    ``_initial_defaults`` and implement ``_apply_initial`` and ``insane``.
    """

    name: str = ""
    signals: tuple[str, ...] = ()
    actuators: tuple[str, ...] = ()  # the ones a controller drives
    initial_state_keys: tuple[str, ...] = ()
    units: Mapping[str, str] = {}  # SI unit of each signal and actuator control, for display

    def __init__(self, model: mujoco.MjModel, params: Mapping[str, float]):
        self.model = model
        self.data = mujoco.MjData(model)
        self._warning_counts = self.data.warning.number  # a live view: no wrapper per read
        self._state = (self.data.qpos, self.data.qvel)  # live views too
        self.params = dict(params)
        self._actuator_ids = {name: int(model.actuator(name).id) for name in self.actuators}
        self._readers: dict[str, Callable[[], float]] = {}
        self._addresses: dict[Callable[[], float], tuple[str, int]] = {}  # reader -> (field, index)

    # -- signals ---------------------------------------------------------------

    def reader(self, signal: str) -> Callable[[], float]:
        """Zero-argument callable returning the current value of ``signal`` (SI units)."""
        try:
            return self._readers[signal]
        except KeyError:
            raise ValueError(
                f"unknown {self.name} signal '{signal}'; valid signals: {', '.join(map(repr, sorted(self.signals)))}"
            ) from None

    def _qpos_reader(self, joint: str) -> Callable[[], float]:
        """Reader of a hinge joint's position (rad), bound to its address in ``qpos``."""
        return self._state_reader("qpos", int(self.model.joint(joint).qposadr[0]))

    def _qvel_reader(self, joint: str) -> Callable[[], float]:
        """Reader of a hinge joint's velocity (rad/s), bound to its address in ``qvel``."""
        return self._state_reader("qvel", int(self.model.joint(joint).dofadr[0]))

    def _state_reader(self, field: str, index: int) -> Callable[[], float]:
        # ndarray.item returns a Python float without building an array.
        reader = functools.partial(getattr(self.data, field).item, index)
        self._addresses[reader] = (field, index)
        return reader

    def state_address(self, signal: str) -> tuple[str, int] | None:
        """Where ``signal`` is read: ``(field, index)`` of a joint's coordinate in ``qpos``
        or ``qvel``, or None for a signal computed from the state."""
        return self._addresses.get(self.reader(signal))

    # -- actuators -------------------------------------------------------------

    def actuator_index(self, name: str) -> int:
        """Index of actuator ``name`` into ``data.ctrl``."""
        try:
            return self._actuator_ids[name]
        except KeyError:
            raise ValueError(
                f"unknown {self.name} actuator '{name}'; valid actuators: {', '.join(map(repr, sorted(self.actuators)))}"
            ) from None

    def actuator_range(self, name: str) -> tuple[float, float]:
        """Control range ``(low, high)`` of actuator ``name``, in its control units;
        ``(-inf, inf)`` for one the model leaves unlimited (``ctrllimited`` false)."""
        i = self.actuator_index(name)
        if not self.model.actuator_ctrllimited[i]:
            return (-math.inf, math.inf)
        low, high = self.model.actuator_ctrlrange[i]
        return (float(low), float(high))

    # -- state -----------------------------------------------------------------

    def reset(self, **initial: float) -> None:
        """Reset the simulation to the initial state given by keyword (SI units).

        Keys not given take their defaults (zero). Calls ``mj_forward`` so sensors and
        readers reflect the new state at once.
        """
        state = self.initial_state(initial)
        mujoco.mj_resetData(self.model, self.data)  # also clears the warning counters
        self.clear_loads()
        self._apply_initial(state)
        mujoco.mj_forward(self.model, self.data)

    def initial_state(self, given: Mapping[str, float]) -> dict[str, float]:
        """Every initial-state key: zero unless ``given``; ``ValueError`` for an unknown
        key or a value that is not a finite number."""
        state = dict.fromkeys(self.initial_state_keys, 0.0)
        for key, value in given.items():
            if key not in state:
                raise ValueError(f"unknown {self.name} initial state '{key}'; "
                                 f"valid keys: {', '.join(map(repr, sorted(self.initial_state_keys)))}")
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ValueError(f"{key} must be a finite number, got {value!r}")
            state[key] = float(value)
        return state

    def _apply_initial(self, state: dict[str, float]) -> None:
        raise NotImplementedError

    # -- the plant protocol the runner drives ----------------------------------

    @property
    def timestep(self) -> float:
        """Physics timestep (s)."""
        return float(self.model.opt.timestep)

    @property
    def ctrl(self):
        """Control inputs, indexed by ``actuator_index`` (writable array)."""
        return self.data.ctrl

    def step(self, nstep: int) -> None:
        """Advance ``nstep`` physics steps with the current controls and loads."""
        mujoco.mj_step(self.model, self.data, nstep=nstep)

    @property
    def batchable(self) -> bool:
        """Whether ``step`` is ``mj_step`` alone and ``check`` reads nothing but ``MjData``'s
        state and warnings: then runs of this plant may share one ``mujoco.batch.Batch``
        (``ecpid.sim.physics``)."""
        return type(self).step is Plant.step and type(self)._bounds is Plant._bounds

    #: State that ``step`` reads and keeps outside ``MjData`` (none here), as coordinates
    #: of the plant's state (the linear analysis perturbs and differentiates them).
    hidden_state_names: tuple[str, ...] = ()

    def hidden_state(self) -> np.ndarray:
        """A copy of everything ``step`` reads besides ``MjData``'s state: the values of
        :attr:`hidden_state_names`, then any memory that is restored as it was but is no
        coordinate. A snapshot of the plant is ``MjData``'s state and these values."""
        return np.zeros(0)

    def set_hidden_state(self, values) -> None:
        """Set what :meth:`hidden_state` returned (after any ``mj_forward``)."""

    def unstable(self) -> str | None:
        """Why MuJoCo found the simulation unstable since the last reset, else ``None``.

        MuJoCo resets the state itself on a bad acceleration, so the warning counters
        are the only trace of it.
        """
        counts = self._warning_counts
        for warning in _BAD_STATE_WARNINGS:
            if counts[warning]:
                return (f"MuJoCo reported an unstable simulation ({mujoco.mjtWarning(warning).name}"
                        f" at t={self.data.time:.4g} s)")
        return None

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(self.model.body(i).name for i in range(1, self.model.nbody))

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.model.joint(i).name for i in range(self.model.njnt))

    def body_index(self, name: str) -> int:
        """Row of body ``name`` in ``xfrc_applied``."""
        return int(self.model.body(name).id)

    def joint_dof(self, name: str) -> int:
        """Index of hinge ``name`` in ``qfrc_applied``."""
        return int(self.model.joint(name).dofadr[0])

    @property
    def xfrc_applied(self):
        """External wrenches (force N, torque N m), world frame, one row per body."""
        return self.data.xfrc_applied

    @property
    def qfrc_applied(self):
        """Generalised forces added to the joints (N m on hinges)."""
        return self.data.qfrc_applied

    def body_rotation(self, index: int):
        """Rotation matrix (3x3, body to world) of body ``index``."""
        return self.data.xmat[index].reshape(3, 3)

    @property
    def wind(self):
        """Wind velocity (m/s, world frame) seen by the fluid model, and by the car's drag
        law (writable)."""
        return self.model.opt.wind

    def clear_loads(self) -> None:
        """Remove external wrenches, joint torques and wind."""
        self.data.xfrc_applied[:] = 0.0
        self.data.qfrc_applied[:] = 0.0
        self.model.opt.wind[:] = 0.0

    def scene_qpos(self, states, scene_plant: "Plant"):
        """MuJoCo ``qpos`` rows that pose ``scene_plant``'s MJCF bodies at captured ``qpos``
        rows (``Frames``): here they are MuJoCo's own; the ideal twins map theirs."""
        return states

    def ideal_qpos(self, states):
        """``qpos`` rows posing this model at an ideal twin's states (``qpos`` rows of the
        twin): the same layout here; the car maps its bicycle states."""
        return np.array(states, dtype=float)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def qpos(self):
        return self.data.qpos

    @property
    def mocap_pos(self):
        return self.data.mocap_pos

    def _state_finite(self) -> bool:
        # A sum is non-finite if any term is (Python floats: cheaper than two numpy
        # reductions on the few coordinates of these models).
        data = self.data
        return math.isfinite(sum(data.qpos.tolist()) + sum(data.qvel.tolist()))

    def insane(self) -> str | None:
        """Why the state left sane bounds, or ``None`` while it is sane."""
        raise NotImplementedError

    #: Dofs whose speed ``insane`` bounds by ``_max_rate`` (rad/s or m/s), checked by
    #: ``check``'s compiled common case; the other bounds are ``_bounds``.
    _rate_dofs: np.ndarray = _NO_DOFS
    _max_rate: float = math.inf

    def _bounds(self) -> str | None:
        """What ``insane`` checks besides a finite state and ``_rate_dofs``' speeds."""
        return None

    def check(self) -> str | None:
        """``unstable() or insane()``: why the run must stop now, else ``None`` (asked after
        every control step; one compiled call while the state is finite and in bounds)."""
        qpos, qvel = self._state
        if _quick_check(qpos, qvel, self._warning_counts, BAD_WARNING_INDICES, self._rate_dofs, self._max_rate):
            return self._bounds()
        return self.unstable() or self.insane()
