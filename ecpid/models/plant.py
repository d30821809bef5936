"""What every model kind shares: parameter declarations and the plant adapter base.

A :class:`Plant` owns one ``mujoco.MjModel`` and one ``mujoco.MjData``. The runner
reads measured signals through zero-argument closures (``reader``), writes ``ctrl``,
applies loads (``xfrc_applied``, ``qfrc_applied``, ``wind``) and calls ``step``; that
is the whole plant protocol, which the ideal-equation twins implement too. Nothing
here runs per physics step. Readers compute from ``qpos``/``qvel`` at precomputed addresses and allocate
nothing. They do not read ``sensordata``: ``mj_step`` evaluates sensors before it
integrates, so after a step ``sensordata`` describes the state one substep earlier,
while ``qpos``/``qvel`` are the state now. (The models keep their sensors for tools
that log them.)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from typing import NamedTuple

import mujoco

from ecpid.controllers.base import check_finite
from ecpid.errors import one_of, suggest


_BAD_STATE_WARNINGS = (
    int(mujoco.mjtWarning.mjWARN_BADQACC),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
)


class Parameter(NamedTuple):
    """One named model parameter: default value, SI unit, meaning and allowed range."""

    default: float
    unit: str
    doc: str
    minimum: float | None = None  # allowed values are > minimum (or >= if inclusive)
    maximum: float | None = None  # allowed values are < maximum
    inclusive: bool = False


def resolve_parameters(
    model: str, spec: Mapping[str, Parameter], params: Mapping[str, float] | None
) -> dict[str, float]:
    """Defaults overridden by ``params``, each validated; ``ValueError`` names the culprit."""
    values = {key: p.default for key, p in spec.items()}
    for key, value in (params or {}).items():
        if key not in spec:
            raise ValueError(
                f"unknown {model} parameter '{key}'{suggest(key, spec)}; "
                f"valid parameters: {one_of(spec)}"
            )
        p = spec[key]
        value = check_finite(key, value)
        if p.minimum is not None:
            if p.inclusive and value < p.minimum:
                raise ValueError(f"{key} must be >= {p.minimum} {p.unit}, got {value}")
            if not p.inclusive and value <= p.minimum:
                raise ValueError(f"{key} must be > {p.minimum} {p.unit}, got {value}")
        if p.maximum is not None and value >= p.maximum:
            raise ValueError(f"{key} must be < {p.maximum} {p.unit}, got {value}")
        values[key] = value
    return values


def initial_state(plant: str, keys: tuple[str, ...], given: Mapping[str, float]) -> dict[str, float]:
    """Every initial-state key of ``plant``: zero unless ``given``; ``ValueError`` names a
    key that is unknown or a value that is not finite."""
    state = dict.fromkeys(keys, 0.0)
    for key, value in given.items():
        if key not in state:
            raise ValueError(f"unknown {plant} initial state '{key}'{suggest(key, keys)}; "
                             f"valid keys: {one_of(keys)}")
        state[key] = check_finite(key, value)
    return state


def wrap_to_pi(angle: float) -> float:
    """``angle`` mapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Plant:
    """A compiled model with named signals, actuators and a settable initial state.

    Subclasses fill ``_readers`` (signal name -> zero-argument callable) and
    ``_initial_defaults`` and implement ``_apply_initial`` and ``insane``.
    """

    name: str = ""
    signals: tuple[str, ...] = ()
    actuators: tuple[str, ...] = ()  # the ones a controller drives
    initial_state_keys: tuple[str, ...] = ()

    def __init__(self, model: mujoco.MjModel, params: Mapping[str, float]):
        self.model = model
        self.data = mujoco.MjData(model)
        self._warning_counts = self.data.warning.number  # a live view: no wrapper per read
        self.params = dict(params)
        self._actuator_ids = {name: int(model.actuator(name).id) for name in self.actuators}
        self._readers: dict[str, Callable[[], float]] = {}

    # -- signals ---------------------------------------------------------------

    def reader(self, signal: str) -> Callable[[], float]:
        """Zero-argument callable returning the current value of ``signal`` (SI units)."""
        try:
            return self._readers[signal]
        except KeyError:
            raise ValueError(
                f"unknown {self.name} signal '{signal}'{suggest(signal, self.signals)}; "
                f"valid signals: {one_of(self.signals)}"
            ) from None

    def _qpos_reader(self, joint: str) -> Callable[[], float]:
        """Reader of a hinge joint's position (rad), bound to its address in ``qpos``."""
        # ndarray.item returns a Python float without building an array.
        return functools.partial(self.data.qpos.item, int(self.model.joint(joint).qposadr[0]))

    def _qvel_reader(self, joint: str) -> Callable[[], float]:
        """Reader of a hinge joint's velocity (rad/s), bound to its address in ``qvel``."""
        return functools.partial(self.data.qvel.item, int(self.model.joint(joint).dofadr[0]))

    # -- actuators -------------------------------------------------------------

    def actuator_index(self, name: str) -> int:
        """Index of actuator ``name`` into ``data.ctrl``."""
        try:
            return self._actuator_ids[name]
        except KeyError:
            raise ValueError(
                f"unknown {self.name} actuator '{name}'{suggest(name, self.actuators)}; "
                f"valid actuators: {one_of(self.actuators)}"
            ) from None

    def actuator_range(self, name: str) -> tuple[float, float]:
        """Control range ``(low, high)`` of actuator ``name``, in its control units."""
        low, high = self.model.actuator_ctrlrange[self.actuator_index(name)]
        return (float(low), float(high))

    # -- state -----------------------------------------------------------------

    def reset(self, **initial: float) -> None:
        """Reset the simulation to the initial state given by keyword (SI units).

        Keys not given take their defaults (zero). Calls ``mj_forward`` so sensors and
        readers reflect the new state at once.
        """
        state = initial_state(self.name, self.initial_state_keys, initial)
        mujoco.mj_resetData(self.model, self.data)  # also clears the warning counters
        self.clear_loads()
        self._apply_initial(state)
        mujoco.mj_forward(self.model, self.data)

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
        """Wind velocity (m/s, world frame) seen by the fluid model (writable)."""
        return self.model.opt.wind

    def clear_loads(self) -> None:
        """Remove external wrenches, joint torques and wind."""
        self.data.xfrc_applied[:] = 0.0
        self.data.qfrc_applied[:] = 0.0
        self.model.opt.wind[:] = 0.0

    def scene_qpos(self, states):
        """MuJoCo ``qpos`` rows that pose this model's MJCF bodies at captured ``qpos``
        rows (``runner.Frames``): here they are MuJoCo's own; the ideal twins map theirs."""
        return states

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
        # A sum is non-finite if any term is; no temporary arrays are built.
        data = self.data
        return math.isfinite(float(data.qpos.sum()) + float(data.qvel.sum()))

    def insane(self) -> str | None:
        """Why the state left sane bounds, or ``None`` while it is sane."""
        raise NotImplementedError
