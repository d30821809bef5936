"""A controller written outside ecpid, to the bare contract (no ecpid import needed).

ecpid builds it with its keyword options and ``dt`` (the control period, s), calls
``update(setpoint, measurement) -> command`` once per control step and ``reset()``
before each run. ``signal_names``/``signals`` (internal signals for recordings) and
``set_actuator_limits(low, high)`` are optional.
"""

import math


class LeadLag:
    """Lead-lag compensator ``k (s + zero) / (s + pole)`` on the error, plus an integral
    term ``integral * int(e) dt``; Tustin discretisation at ``dt``.

    ``zero`` and ``pole`` in rad/s (lead: zero < pole); ``k`` in command units per
    error unit; ``integral`` in command units per error unit per second.
    """

    signal_names = ("lead", "integral")

    def __init__(self, *, dt, k, zero, pole, integral=0.0):
        if not (zero > 0 and pole > 0):
            raise ValueError(f"zero and pole must be > 0 rad/s (got {zero}, {pole})")
        self.dt, self.k, self.zero, self.pole, self.ki = float(dt), float(k), float(zero), float(pole), float(integral)
        # Tustin: s = 2/dt (z - 1)/(z + 1)
        c = 2.0 / self.dt
        self._b0 = self.k * (c + self.zero) / (c + self.pole)
        self._b1 = self.k * (self.zero - c) / (c + self.pole)
        self._a1 = (self.pole - c) / (c + self.pole)
        self.signals = [0.0, 0.0]
        self.reset()

    def reset(self):
        self._e1 = self._u1 = self._i = 0.0
        self.signals[:] = [0.0, 0.0]

    def update(self, setpoint, measurement):
        e = setpoint - measurement
        lead = self._b0 * e + self._b1 * self._e1 - self._a1 * self._u1
        self._e1, self._u1 = e, lead
        self._i += self.ki * e * self.dt
        self.signals[0], self.signals[1] = lead, self._i
        u = lead + self._i
        return u if math.isfinite(u) else math.nan
