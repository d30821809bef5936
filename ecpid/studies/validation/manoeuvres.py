"""The validation manoeuvres and their figures of merit, for any simulated car.

A simulator is ``sim(steer, speed, duration) -> Trace`` (``drive.simulate_car`` with
fixed parameters, or ``oracle.simulate_oracle`` for one CommonRoad model).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np

from ecpid.plants import registry as plants
from ecpid.studies.validation import oracle
from ecpid.studies.validation.drive import Trace, simulate_car

Simulator = Callable[[Callable[[float], float], float, float], Trace]

GRAVITY = 9.81  # m/s^2
WHEELBASE = plants.model_parameters("ackermann_car")["wheelbase"]

#: The compared cars: name -> MuJoCo parameters, or a CommonRoad model.
CARS: dict[str, dict | str] = {
    "MuJoCo contact": {"tyre_model": "contact"},
    "MuJoCo Magic Formula": {},
    "MuJoCo Magic Formula, parallel steer": {"ackermann_fraction": 0.0},
    "CommonRoad MB": "mb",
    "CommonRoad ST": "st",
    "CommonRoad KS": "ks",
}

CIRCLE_SPEEDS = (10.0, 15.0, 20.0)  # m/s
CIRCLE_ACCELERATIONS = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)  # m/s^2, aimed at
CIRCLE_TIME, CIRCLE_AVERAGE = 6.0, 1.0  # s: steer ramped in over 1 s, mean of the last second
STEP_SPEED, STEP_ANGLE, STEP_AT, STEP_TIME = 15.0, math.radians(2.0), 0.5, 4.5
SINE_SPEED, SINE_AMPLITUDE = 15.0, math.radians(1.0)
SINE_FREQUENCIES = (0.2, 0.5, 1.0, 2.0)  # Hz
SINE_SETTLE = 2.0  # s before the analysed whole cycles
RAMP_SPEED, RAMP_RATE, RAMP_END = 15.0, math.radians(0.5), math.radians(12.0)  # m/s, rad/s, rad
GAIN_DROP = 0.03  # the yaw gain's drop below its largest that marks the approach to the limit
ROLL_AT = 8.0  # m/s^2


def simulator(car: str) -> Simulator:
    """The simulator of ``car`` (a key of ``CARS``)."""
    spec = CARS[car]
    if isinstance(spec, str):
        return functools.partial(oracle.simulate_oracle, spec)
    return lambda steer, speed, duration: simulate_car(steer, speed, duration, spec)


def steady_circle(sim: Simulator, speeds: Sequence[float] = CIRCLE_SPEEDS,
                  accelerations: Sequence[float] = CIRCLE_ACCELERATIONS) -> list[dict]:
    """Constant steer and speed: per point the steer (the neutral-steer angle for the
    aimed lateral acceleration), and the steady yaw rate, sideslip, roll and lateral
    acceleration (means over the last ``CIRCLE_AVERAGE`` s)."""
    points = []
    for speed in speeds:
        for aim in accelerations:
            steer = math.atan(WHEELBASE * aim / speed**2)
            trace = sim(lambda t, s=steer: s * min(1.0, t), speed, CIRCLE_TIME)
            last = trace.t >= CIRCLE_TIME - CIRCLE_AVERAGE - 1e-9
            points.append({"speed": speed, "aim": aim, "steer": steer,
                           **{k: float(np.mean(getattr(trace, k)[last])) for k in ("yaw_rate", "sideslip", "roll")},
                           "lateral": float(np.mean(trace.lateral_acceleration[last]))})
    return points


def understeer_gradient(points: list[dict], speed: float) -> float:
    """Slope (rad per g) of steer minus the kinematic angle ``L r / V`` against lateral
    acceleration, least squares over the circle points at ``speed``."""
    rows = [p for p in points if p["speed"] == speed]
    ay = np.array([p["lateral"] for p in rows]) / GRAVITY
    excess = np.array([p["steer"] - WHEELBASE * p["yaw_rate"] / p["speed"] for p in rows])
    return float(np.polyfit(ay, excess, 1)[0])


def step_steer(sim: Simulator) -> dict:
    """Steer step of ``STEP_ANGLE`` at ``STEP_SPEED``: yaw-rate 10-90 % rise time (s,
    from the step command) and overshoot (% of the final value, mean of the last second)."""
    trace = sim(lambda t: STEP_ANGLE if t >= STEP_AT else 0.0, STEP_SPEED, STEP_TIME)
    after = trace.t >= STEP_AT
    t, r = trace.t[after] - STEP_AT, trace.yaw_rate[after]
    final = float(np.mean(r[t >= t[-1] - 1.0]))
    rise = _crossing(t, r, 0.9 * final) - _crossing(t, r, 0.1 * final)
    return {"rise_time": rise, "overshoot_pct": 100.0 * (float(r.max()) - final) / final,
            "final": final, "trace": trace}


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` reaches ``level`` (linear interpolation between samples)."""
    i = int(np.argmax(y >= level))
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))


def sine_steer(sim: Simulator, frequencies: Sequence[float] = SINE_FREQUENCIES) -> list[dict]:
    """Sinusoidal steer of ``SINE_AMPLITUDE`` at ``SINE_SPEED``: per frequency the gain
    (1/s) and phase (rad) of the yaw rate's fundamental against the steer command, over
    whole cycles after ``SINE_SETTLE`` s."""
    rows = []
    for f in frequencies:
        w = 2.0 * math.pi * f
        cycles = max(3, math.ceil(3.0 * f))
        duration = SINE_SETTLE + cycles / f
        trace = sim(lambda t, w=w: SINE_AMPLITUDE * math.sin(w * t), SINE_SPEED, duration + 0.02)
        use = (trace.t >= SINE_SETTLE - 1e-9) & (trace.t < duration - 1e-9)
        t = trace.t[use]
        basis = np.c_[np.sin(w * t), np.cos(w * t), np.ones_like(t)]
        (s, c, _), *_ = np.linalg.lstsq(basis, trace.yaw_rate[use], rcond=None)
        rows.append({"frequency": f, "gain": math.hypot(s, c) / SINE_AMPLITUDE, "phase": math.atan2(c, s)})
    return rows


def ramp(sim: Simulator) -> dict:
    """Steer ramped at ``RAMP_RATE`` to ``RAMP_END`` at ``RAMP_SPEED``: the largest
    lateral acceleration, the lateral acceleration where the yaw gain (yaw rate per
    steer) has dropped ``GAIN_DROP`` below its largest value on the way (early in the
    ramp the gain is low by the yaw response's lag, not by the tyres), and the roll at
    ``ROLL_AT`` m/s^2 (rad; NaN if never reached)."""
    trace = sim(lambda t: min(RAMP_RATE * t, RAMP_END), RAMP_SPEED, RAMP_END / RAMP_RATE)
    ay = trace.lateral_acceleration
    steer = np.maximum(trace.steer, 1e-9)
    gain = trace.yaw_rate / steer
    peak = int(np.argmax(ay))
    best = int(np.argmax(gain[: peak + 1]))
    reference = float(gain[best])
    beyond = best + np.flatnonzero(gain[best:] < (1.0 - GAIN_DROP) * reference)
    rising = slice(0, peak + 1)
    roll = (float(np.interp(ROLL_AT, ay[rising], trace.roll[rising])) if ay[peak] >= ROLL_AT
            else math.nan)
    return {"max_lateral": float(ay[peak]), "gain_drop_at": float(ay[beyond[0]]) if len(beyond) else math.nan,
            "roll_at": roll, "reference_gain": reference, "trace": trace}


def evaluate(car: str) -> dict:
    """Every manoeuvre on ``car``: circle points and understeer gradients, step, sine, ramp."""
    sim = simulator(car)
    circle = steady_circle(sim)
    return {"circle": circle,
            "understeer": {v: understeer_gradient(circle, v) for v in CIRCLE_SPEEDS},
            "step": step_steer(sim), "sine": sine_steer(sim), "ramp": ramp(sim)}
