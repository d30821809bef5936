"""The one controller interface every controller in ecpid implements."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np


class Controller(ABC):
    """A discrete-time single-input single-output controller.

    Constructed with its control period ``dt`` (s). ``update`` advances exactly one
    control step and returns the control signal; ``reset`` returns the controller to
    its initial state, so the same inputs give the same outputs again.

    Internal signals for logging are exposed without allocation: ``signal_names`` is
    a fixed tuple and ``signals`` a preallocated float64 array, refreshed in place by
    every ``update`` (read it, do not keep a reference expecting old values).
    """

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
