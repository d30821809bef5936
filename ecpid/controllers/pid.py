"""Discrete PID controller with named presets.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.controllers.pid``).
"""

from __future__ import annotations

import math

import numpy as np

from ecpid.checks import check_finite, check_limits, check_positive
from ecpid.compiled import kernel
from ecpid.controllers.base import Bank, Controller, maximum, minimum

PRESETS = {
    "textbook": dict(derivative_on="error", derivative_filter=0.0, anti_windup="none",
                     use_actuator_limits=False, bumpless=False),
    "fair": dict(derivative_on="measurement", derivative_filter="auto", anti_windup="clamping",
                 use_actuator_limits=True, bumpless=True),
}
DERIVATIVE_SOURCES = ("error", "measurement")
ANTI_WINDUP = ("none", "clamping", "back_calculation")
#: Derivative filter divisor N of the "auto" filter, Tf = |kd| / (N |kp|).
FILTER_N = 10.0


class PID(Controller):
    """PID controller u = p + i + d (clipped to the output limits, if any).

    Args:
        kp, ki, kd: gains: u per unit error, u per error*s, u per error/s.
        dt: control period (s).
        preset: "textbook" or "fair" (module docstring); sets the defaults of the options.
        derivative_on: "error" or "measurement" (no derivative kick on setpoint steps).
        derivative_filter: low-pass time constant Tf of the derivative (s), 0 for none, or
            "auto" for max(|kd| / (10 |kp|), dt).
        anti_windup: "none", "clamping" (conditional integration) or "back_calculation".
        tracking_time: back-calculation time constant Tt (s, >= dt); None gives
            max(sqrt(Ti*Td), dt) (Ti = kp/ki, Td = kd/kp; Ti alone when kd = 0).
        output_limits: (low, high) limits of u, actuator units; intersected with the
            actuator limits when use_actuator_limits.
        use_actuator_limits: clip u to the limits told by ``set_actuator_limits``.
        bumpless: start the derivative from the first measurement instead of from 0.

    Options left None take the preset's value. Attributes mirror the arguments and are
    read-only after construction. Signals: p, i, d, the three terms of u (before clipping).
    """

    signal_names = ("p", "i", "d")

    def __init__(self, kp: float, ki: float, kd: float, *, dt: float, preset: str = "textbook",
                 derivative_on: str | None = None, derivative_filter: float | str | None = None,
                 anti_windup: str | None = None, tracking_time: float | None = None,
                 output_limits: tuple[float, float] | None = None,
                 use_actuator_limits: bool | None = None, bumpless: bool | None = None):
        super().__init__(dt=check_positive("dt", dt))
        self.kp, self.ki, self.kd = (check_finite(n, g) for n, g in
                                     (("kp", kp), ("ki", ki), ("kd", kd)))
        if preset not in PRESETS:
            raise ValueError(f"preset must be one of {tuple(PRESETS)}, got {preset!r}")
        self.preset = preset
        defaults = PRESETS[preset]

        def option(name, value, choices=None):
            value = defaults[name] if value is None else value
            if choices is not None and value not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {value!r}")
            return value

        self.derivative_on = option("derivative_on", derivative_on, DERIVATIVE_SOURCES)
        self.anti_windup = option("anti_windup", anti_windup, ANTI_WINDUP)
        self.use_actuator_limits = _check_bool("use_actuator_limits",
                                               option("use_actuator_limits", use_actuator_limits))
        self.bumpless = _check_bool("bumpless", option("bumpless", bumpless))
        self.output_limits = check_limits("output_limits", output_limits)

        tf = option("derivative_filter", derivative_filter)
        if tf == "auto":
            tf = max(abs(self.kd) / (FILTER_N * abs(self.kp)), self.dt) if self.kp else self.dt
        elif isinstance(tf, str):
            raise ValueError(f"derivative_filter must be a time constant (s) or 'auto', got {tf!r}")
        else:
            tf = check_finite("derivative_filter", tf)
            if tf < 0.0:
                raise ValueError(f"derivative_filter must be >= 0 s, got {tf}")
        #: Derivative filter time constant Tf (s).
        self.derivative_filter = tf

        if tracking_time is None:
            tracking_time = self._default_tracking_time()
        else:
            tracking_time = check_positive("tracking_time", tracking_time)
            if tracking_time < self.dt:
                raise ValueError(f"tracking_time must be >= dt ({self.dt} s), got {tracking_time}")
        #: Back-calculation time constant Tt (s); used with anti_windup="back_calculation".
        self.tracking_time = tracking_time

        # Per-step constants.
        self._ki_dt = self.ki * self.dt
        # Written to stay finite for the "auto" Tf = inf of a tiny kp (decay 1, gain 0).
        self._d_decay = 1.0 / (1.0 + self.dt / tf) if tf > 0.0 else 0.0
        self._d_gain = self.kd / (tf + self.dt)
        self._on_measurement = self.derivative_on == "measurement"
        self._clamping = self.anti_windup == "clamping"
        self._back_gain = self.dt / tracking_time if self.anti_windup == "back_calculation" else 0.0
        self._setpoint, self._measurement = np.zeros(1), np.zeros(1)
        self._bank = None
        self._update_limits()

    def _default_tracking_time(self) -> float:
        kp, ki, kd = abs(self.kp), abs(self.ki), abs(self.kd)
        if kp == 0.0 or ki == 0.0:
            return self.dt
        # sqrt(Ti * Td) = sqrt(kd / ki), computed without Td = kd / kp, which can overflow.
        return max(math.sqrt(kd / ki) if kd > 0.0 else kp / ki, self.dt)

    def set_actuator_limits(self, low: float, high: float) -> None:
        super().set_actuator_limits(low, high)
        self._update_limits()

    def _update_limits(self) -> None:
        low, high = self.output_limits or (-math.inf, math.inf)
        if self.use_actuator_limits:
            low = max(low, self.actuator_limits[0])
            high = min(high, self.actuator_limits[1])
            if not low < high:
                raise ValueError(f"output_limits {self.output_limits} do not overlap the "
                                 f"actuator limits {self.actuator_limits}")
        #: Limits u is clipped to (actuator units).
        self.limits = (low, high)
        self._bank = None  # this controller's own update: a bank of one, made on first use

    @classmethod
    def bank(cls, controllers) -> "PIDBank":
        """The controllers (PIDs, any options) as one bank, lane j computing exactly
        what ``controllers[j]`` would."""
        return PIDBank(controllers)

    def reset(self) -> None:
        if self._bank is not None:
            self._bank.reset()

    def update(self, setpoint: float, measurement: float) -> float:
        """Advance one control period and return the control signal u."""
        if self._bank is None:  # the law of ``controllers.base``: a bank of one
            self._bank = PIDBank([self])
            self.signals = self._bank.signals[0]
        self._setpoint[0] = setpoint
        self._measurement[0] = measurement
        return self._bank.update(self._setpoint, self._measurement).item(0)

    def __repr__(self) -> str:
        return (f"PID(kp={self.kp}, ki={self.ki}, kd={self.kd}, dt={self.dt}, "
                f"preset={self.preset!r})")


def _check_bool(name: str, value) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return value


class PIDBank(Bank):
    """The PID law for many PIDs at once, each lane with its own gains, filter,
    anti-windup and limits (``PID.update`` is a bank of one, so a lane's numbers are
    those of its PID alone). Per lane: ``e = setpoint - y``; derivative source ``-y`` or
    ``e``; ``d = decay d + gain (source - source_prev)``; ``p = kp e``; ``i = I + ki dt e``;
    ``u = p + i + d``, and while u is beyond a limit the lane's anti-windup."""

    signal_names = PID.signal_names

    def __init__(self, controllers):
        super().__init__(len(controllers))

        def column(get, dtype=float):
            return np.array([get(c) for c in controllers], dtype=dtype)

        self._kp = column(lambda c: c.kp)
        self._ki_dt = column(lambda c: c._ki_dt)
        self._d_decay = column(lambda c: c._d_decay)
        self._d_gain = column(lambda c: c._d_gain)
        self._back_gain = column(lambda c: c._back_gain)
        self._low = column(lambda c: c.limits[0])
        self._high = column(lambda c: c.limits[1])
        self._on_measurement = column(lambda c: c._on_measurement, bool)
        self._clamping = column(lambda c: c._clamping, bool)
        self._bumpless = column(lambda c: c.bumpless, bool)
        self._any_bumpless = bool(self._bumpless.any())
        n = self.n
        self._integral = np.zeros(n)     # the integral term i itself (actuator units)
        self._derivative = np.zeros(n)   # the filtered derivative term d
        self._source_prev = np.zeros(n)  # previous derivative source sample
        self._u = np.zeros(n)
        self.reset()

    def reset(self) -> None:
        self._integral[:] = 0.0
        self._derivative[:] = 0.0
        self._source_prev[:] = 0.0
        self._unstarted = self._any_bumpless  # lanes still to take their first source sample
        self.signals[:] = 0.0

    def update(self, setpoints, measurements, observed=None):
        _pid_law(setpoints, measurements, self._unstarted, self._on_measurement, self._bumpless, self._clamping,
                 self._kp, self._ki_dt, self._d_decay, self._d_gain, self._back_gain, self._low, self._high,
                 self._integral, self._derivative, self._source_prev, self.signals, self._u)
        self._unstarted = False
        return self._u


@kernel
def _pid_law(setpoints, measurements, unstarted, on_measurement, bumpless, clamping, kp, ki_dt, d_decay, d_gain,
             back_gain, low, high, integral, derivative, source_prev, signals, u):
    """One step of every lane's PID law (``PIDBank``): its state (``integral``,
    ``derivative``, ``source_prev``) advanced, its terms into ``signals`` and its command
    into ``u``. The operations of numpy's array form, lane by lane in the same order, so
    the same numbers bit for bit (``tests/controllers/test_pid.py``)."""
    for j in range(len(u)):
        e = setpoints[j] - measurements[j]
        source = -measurements[j] if on_measurement[j] else e
        if unstarted and bumpless[j]:  # a bumpless lane starts its derivative from its first sample
            source_prev[j] = source
        d = d_decay[j] * derivative[j] + d_gain[j] * (source - source_prev[j])
        derivative[j] = d
        source_prev[j] = source
        p = kp[j] * e
        i = integral[j] + ki_dt[j] * e
        command = p + i + d
        above, below = command > high[j], command < low[j]
        if not (above or below):
            integral[j] = i
        elif clamping[j]:  # integrate no further than to where u reaches the limit it exceeds
            if above and i > integral[j]:
                i = maximum(integral[j], high[j] - p - d)
            elif below and i < integral[j]:
                i = minimum(integral[j], low[j] - p - d)
            command = minimum(maximum(p + i + d, low[j]), high[j])
            integral[j] = i
        else:  # back-calculation
            limited = minimum(maximum(command, low[j]), high[j])
            integral[j] = i + back_gain[j] * (limited - command)
            command = limited
        signals[j, 0] = p
        signals[j, 1] = i
        signals[j, 2] = d
        u[j] = command
