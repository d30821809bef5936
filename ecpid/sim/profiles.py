"""Time signals used by scenarios: setpoints, disturbance profiles, target paths.

Every signal is a small validated record (a pydantic model, so scenario files are
checked strictly) with one method, ``sample(t, rng)``, that evaluates it on a whole
time grid at once. The runner samples everything before the loop starts, so the
per-step loop only indexes arrays.

Values are in the unit of whatever the signal drives (SI); a setpoint may say
``unit = "deg"``, and is converted to radians when sampled.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

_DEG = math.pi / 180.0


class _Signal(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    unit: Literal["si", "deg"] = "si"

    #: Whether ``sample`` draws from its ``rng`` (a signal that does is different at each seed).
    random: ClassVar[bool] = False

    def sample(self, t: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Values at times ``t`` (s); ``rng`` feeds random signals."""
        values = self._sample(np.asarray(t, dtype=float), rng)
        return values * _DEG if self.unit == "deg" else values

    def _sample(self, t: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        raise NotImplementedError

    def change_times(self, duration: float) -> list[float]:
        """Times (s) at which the signal steps; empty for signals without steps."""
        return []


class Constant(_Signal):
    """``value`` at all times."""

    type: Literal["constant"]
    value: float

    def _sample(self, t, rng):
        return np.full_like(t, self.value)


class Steps(_Signal):
    """``initial`` until ``times[0]``, then ``values[k]`` from ``times[k]`` (s) on."""

    type: Literal["steps"]
    initial: float = 0.0
    times: list[Annotated[float, Field(ge=0.0)]]
    values: list[float]

    @model_validator(mode="after")
    def _check(self):
        if len(self.times) != len(self.values):
            raise ValueError("'times' and 'values' must have the same length")
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise ValueError("'times' must be strictly increasing")
        return self

    def _sample(self, t, rng):
        levels = np.array([self.initial, *self.values])
        return levels[np.searchsorted(self.times, t, side="right")]

    def change_times(self, duration):
        return [x for x in self.times if x < duration]


class Piecewise(_Signal):
    """Constant ``values`` on consecutive segments.

    Segment k starts at ``starts[k]`` (s); without ``starts`` the run's duration is
    split into equal segments, as in the paper's yaw targets.
    """

    type: Literal["piecewise"]
    values: Annotated[list[float], Field(min_length=1)]
    starts: list[Annotated[float, Field(ge=0.0)]] | None = None

    @model_validator(mode="after")
    def _check(self):
        if self.starts is not None:
            if len(self.starts) != len(self.values):
                raise ValueError("'starts' and 'values' must have the same length")
            if self.starts[0] != 0.0:
                raise ValueError("'starts' must begin at 0")
            if any(b <= a for a, b in zip(self.starts, self.starts[1:])):
                raise ValueError("'starts' must be strictly increasing")
        return self

    def _starts(self, duration: float) -> np.ndarray:
        if self.starts is not None:
            return np.asarray(self.starts, dtype=float)
        return duration * np.arange(len(self.values)) / len(self.values)

    def _sample(self, t, rng):
        # Equal segments are defined by the grid's extent: the last sample time plus
        # one control period is the duration.
        duration = float(t[-1] + (t[1] - t[0])) if len(t) > 1 else 1.0
        index = np.searchsorted(self._starts(duration), t, side="right") - 1
        return np.asarray(self.values, dtype=float)[np.clip(index, 0, None)]

    def change_times(self, duration):
        return [float(x) for x in self._starts(duration)[1:] if x < duration]


class Sinusoid(_Signal):
    """``offset + amplitude * sin(omega * t + phase)``; omega in rad/s, phase in rad."""

    type: Literal["sinusoid"]
    amplitude: float
    omega: Annotated[float, Field(ge=0.0)]
    phase: float = 0.0
    offset: float = 0.0

    def _sample(self, t, rng):
        return self.offset + self.amplitude * np.sin(self.omega * t + self.phase)


class Impulse(_Signal):
    """``magnitude`` during ``[start, start + width)`` (s), zero elsewhere."""

    type: Literal["impulse"]
    magnitude: float
    start: Annotated[float, Field(ge=0.0)]
    width: Annotated[float, Field(gt=0.0)]

    def _sample(self, t, rng):
        on = (t >= self.start) & (t < self.start + self.width)
        return np.where(on, self.magnitude, 0.0)


class Gaussian(_Signal):
    """White Gaussian noise, ``mean`` and ``std``, one draw per sample (held between)."""

    type: Literal["gaussian"]
    std: Annotated[float, Field(ge=0.0)]
    mean: float = 0.0

    random: ClassVar[bool] = True

    def _sample(self, t, rng):
        if rng is None:
            raise ValueError("a gaussian signal needs a random generator")
        return self.mean + self.std * rng.standard_normal(t.shape)


Signal = Annotated[
    Union[Constant, Steps, Piecewise, Sinusoid, Impulse, Gaussian],
    Field(discriminator="type"),
]
"""Any signal, chosen by its ``type`` key."""

SIGNAL_TYPES = ("constant", "steps", "piecewise", "sinusoid", "impulse", "gaussian")
