"""What every model kind shares: parameter declarations and the plant adapter base.

A :class:`Plant` owns one ``mujoco.MjModel`` and one ``mujoco.MjData``. The runner
reads measured signals through zero-argument closures (``reader``), writes
``data.ctrl`` and calls ``mujoco.mj_step`` itself, so nothing here runs per physics
step. Readers compute from ``qpos``/``qvel`` at precomputed addresses and allocate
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
        state = dict.fromkeys(self.initial_state_keys, 0.0)
        for key, value in initial.items():
            if key not in state:
                raise ValueError(
                    f"unknown {self.name} initial state '{key}'"
                    f"{suggest(key, self.initial_state_keys)}; "
                    f"valid keys: {one_of(self.initial_state_keys)}"
                )
            state[key] = check_finite(key, value)
        mujoco.mj_resetData(self.model, self.data)
        self._apply_initial(state)
        mujoco.mj_forward(self.model, self.data)

    def _apply_initial(self, state: dict[str, float]) -> None:
        raise NotImplementedError

    def _state_finite(self) -> bool:
        # A sum is non-finite if any term is; no temporary arrays are built.
        data = self.data
        return math.isfinite(float(data.qpos.sum()) + float(data.qvel.sum()))

    def insane(self) -> str | None:
        """Why the state left sane bounds, or ``None`` while it is sane."""
        raise NotImplementedError
