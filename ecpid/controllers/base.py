"""The controller contracts: one loop (``Controller``), several loops (``MultiLoopController``),
and a bank of controllers of one kind advanced together (``Bank``).

A controller is built with its control period ``dt`` (s). ``update`` advances exactly
one control step; ``reset`` returns it to its initial state, so the same inputs give
the same outputs again. Internal signals for logging are exposed without allocation:
``signal_names`` is a fixed tuple and ``signals`` a preallocated float64 array,
refreshed in place by every ``update`` (read it, do not keep a reference expecting old
values).

The closed loop (``ecpid.sim.loop``) runs many runs in lockstep. A class that can
advance many of its instances at once with array arithmetic says so by its classmethod
``bank(controllers) -> Bank``; a built-in controller's own ``update`` is then a bank of
one, so a run's numbers never depend on what it is batched with. A class without one
(a user's) is called once per controller and step (:class:`Each`).
"""

from __future__ import annotations

import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from ecpid.compiled import inline


class Controller(ABC):
    """A discrete-time single-input single-output controller: ``u = update(setpoint,
    measurement)`` (floats, the loop's units)."""

    #: Names of the entries of ``signals``, in order. Subclasses override.
    signal_names: tuple[str, ...] = ()

    def __init__(self, *, dt: float):
        self.dt = float(dt)  # validated by the subclass or the registry (checks.check_positive)
        self.signals = np.zeros(len(self.signal_names))
        # Limits of the actuator this controller drives, told by the runner. A
        # controller uses them only where its own design says so (anti-windup).
        self.actuator_limits: tuple[float, float] = (-math.inf, math.inf)

    @abstractmethod
    def update(self, setpoint: float, measurement: float) -> float:
        """Advance one control step and return the control signal."""

    @abstractmethod
    def reset(self) -> None:
        """Return exactly to the initial state."""

    def set_actuator_limits(self, low: float, high: float) -> None:
        """Tell the controller the range its output is clipped to downstream."""
        if not (low < high):
            raise ValueError(f"actuator limits: low ({low}) must be below high ({high})")
        self.actuator_limits = (float(low), float(high))


class MultiLoopController(ABC):
    """A controller that drives several loops at once (a scenario's ``drives = [...]``).

    ``update(setpoints, measurements, observed) -> commands``: float64 arrays, the first
    two and the result one entry per driven loop in ``drives`` order (what each loop's
    controller would see: after sensor noise and delay, angle setpoints on the branch
    nearest the measurement), ``observed`` one entry per signal of ``observe`` (read
    from the plant at the same instant). Built with ``dt`` (s), ``drives`` and
    ``observe`` (names), and its options.
    """

    signal_names: tuple[str, ...] = ()

    def __init__(self, *, dt: float, drives: Sequence[str], observe: Sequence[str] = ()):
        self.dt = float(dt)
        self.drives = tuple(drives)
        self.observe = tuple(observe)
        self.signals = np.zeros(len(self.signal_names))
        self.actuator_limits = np.array([[-math.inf, math.inf]] * len(self.drives))

    @abstractmethod
    def update(self, setpoints: np.ndarray, measurements: np.ndarray, observed: np.ndarray) -> np.ndarray:
        """Advance one control step; return one command per driven loop."""

    @abstractmethod
    def reset(self) -> None:
        """Return exactly to the initial state."""

    def set_actuator_limits(self, limits) -> None:
        """Tell the controller the ranges (one ``(low, high)`` per driven loop) its
        commands are clipped to downstream."""
        limits = np.asarray(limits, dtype=float).reshape(len(self.drives), 2)
        if not np.all(limits[:, 0] < limits[:, 1]):
            raise ValueError(f"actuator limits: each low must be below its high, got {limits.tolist()}")
        self.actuator_limits = limits


@inline
def maximum(a: float, b: float) -> float:
    """``numpy.maximum`` of two floats, for kernels: a nan operand is the result, and on
    a tie (0.0 and -0.0) the second operand, as numpy 2 gives."""
    return a if (a > b or a != a) else b


@inline
def minimum(a: float, b: float) -> float:
    """``numpy.minimum`` of two floats, for kernels: a nan operand is the result, and on
    a tie the second operand, as numpy 2 gives."""
    return a if (a < b or a != a) else b


class Bank(ABC):
    """``n`` controllers of one kind advanced together, one lane each.

    ``update(setpoints, measurements)`` takes float64 arrays of ``n`` (a multi-loop
    bank: ``(n, loops)`` arrays and ``observed`` ``(n, signals)``) and returns the
    commands in a buffer the bank owns (valid until the next call); ``signals`` is the
    ``(n, len(signal_names))`` array of internal signals after the last call. Lane ``j``
    computes exactly what controller ``j`` alone would.
    """

    signal_names: tuple[str, ...] = ()

    def __init__(self, n: int):
        self.n = int(n)
        self.signals = np.zeros((self.n, len(self.signal_names)))

    @abstractmethod
    def update(self, setpoints: np.ndarray, measurements: np.ndarray, observed=None) -> np.ndarray:
        """Advance every lane one control step; return the commands."""

    @abstractmethod
    def reset(self) -> None:
        """Every lane back to its initial state."""


class Each(Bank):
    """Controllers without a bank of their own, each called in turn (a user's class).

    ``update`` also takes ``live``, the lanes to advance (the others keep their last
    command). A controller that raises is that lane's failure, not the bank's:
    ``errors`` maps the lanes that raised in the last call to the message, and their
    commands and signals are nan.
    """

    def __init__(self, controllers: Sequence, *, multi: bool = False):
        self.controllers = list(controllers)
        self.signal_names = tuple(self.controllers[0].signal_names)
        super().__init__(len(self.controllers))
        self.multi = multi
        self._updates = [c.update for c in self.controllers]
        self._signalled = [len(c.signal_names) > 0 for c in self.controllers]
        self.commands = np.zeros((self.n, len(self.controllers[0].drives))) if multi else np.zeros(self.n)
        self.errors: dict[int, str] = {}

    def update(self, setpoints, measurements, observed=None, live=None):
        commands, signals, errors = self.commands, self.signals, self.errors
        errors.clear()
        for j, update in enumerate(self._updates):
            if live is not None and not live[j]:
                continue
            try:
                if self.multi:
                    result = np.asarray(update(setpoints[j], measurements[j], observed[j]), dtype=float)
                    if result.shape != commands[j].shape:
                        raise ValueError(f"returned an array of shape {result.shape} for the {commands.shape[1]} "
                                         f"loops it drives ({', '.join(self.controllers[j].drives)}); it "
                                         f"returns one command per loop, shape ({commands.shape[1]},)")
                    commands[j] = result
                else:
                    command = update(setpoints.item(j), measurements.item(j))
                    # A number (numpy's included); numpy would take "1.0" or True as 1.0. A
                    # float, the usual command, skips the abstract-class check.
                    if type(command) is not float and (isinstance(command, bool | str | bytes)
                                                       or not isinstance(command, numbers.Real)):
                        raise TypeError(f"returned {type(command).__name__} {command!r:.40}; a command is a float")
                    commands[j] = command
                if self._signalled[j]:
                    own = self.controllers[j].signals
                    if len(own) != signals.shape[1]:  # numpy would broadcast one value to all
                        raise ValueError(f"its signals hold {len(own)} values for its {signals.shape[1]} "
                                         f"signal_names ({', '.join(self.signal_names)})")
                    signals[j] = own
            except Exception as error:  # a controller's bug ends its own run, not the batch
                errors[j] = f"controller update raised {type(error).__name__}: {error}"
                commands[j] = math.nan
                signals[j] = math.nan
        return commands

    def reset(self) -> None:
        for controller in self.controllers:
            controller.reset()
        self.signals[:] = 0.0
