"""What every simulated car shares in the validation: the trace it returns, the steering
servo and the speed hold, and the MuJoCo car driven with them."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ecpid.plants import ackermann
from ecpid.plants import registry as plants

#: Speed hold: a PI law on the forward speed giving the longitudinal acceleration
#: command (the oracles' input; the car's drive force is ``mass`` times it, plus drag).
SPEED_KP = 2.0  # 1/s
SPEED_KI = 1.0  # 1/s^2
SAMPLE = 0.01  # s, trace sampling period


@dataclass
class Trace:
    """One simulated manoeuvre, sampled every ``SAMPLE`` s: time (s), commanded steer
    (rad), yaw rate (rad/s), sideslip at the centre of mass (rad, positive towards the
    turn's inside for a left turn), roll (rad, positive right side down), speed (m/s)."""

    t: np.ndarray
    steer: np.ndarray
    yaw_rate: np.ndarray
    sideslip: np.ndarray
    roll: np.ndarray
    speed: np.ndarray

    @property
    def lateral_acceleration(self) -> np.ndarray:
        """Speed times yaw rate (m/s^2): the steady-state lateral acceleration."""
        return self.speed * self.yaw_rate


def servo_frequency(params: dict[str, float] | None = None) -> float:
    """Natural frequency (rad/s) of the car's critically damped steering servo."""
    p = {**plants.model_parameters("ackermann_car"), **(params or {})}
    return math.sqrt(p["steer_stiffness"] / ackermann.mass_properties(p)["steer_inertia"])


def simulate_car(steer: Callable[[float], float], speed: float, duration: float,
                 params: dict | None = None) -> Trace:
    """The MuJoCo car with ``params`` from ``speed`` (m/s) straight ahead, steering
    command ``steer(t)`` (rad, bicycle angle) and the speed hold, both updated every
    physics step (a zero-order hold of half a step's delay)."""
    plant = plants.make_plant("ackermann_car", params or {})
    p = plant.params
    plant.reset(speed=speed)
    model, data = plant.model, plant.data
    dt = model.opt.timestep
    every = round(SAMPLE / dt)
    steer_i, drive_i = plant.actuator_index("steer"), plant.actuator_index("drive")
    forward, yaw_rate = plant.reader("speed"), plant.reader("yaw_rate")
    chassis = model.body("chassis").id
    com = ackermann.mass_properties(p)["com"]  # whole car, chassis frame
    n = round(duration / SAMPLE)
    out = np.empty((6, n))
    integral = 0.0
    for k in range(n * every):
        t = k * dt
        v = forward()
        if k % every == 0:
            j = k // every
            rot = data.xmat[chassis].reshape(3, 3)
            # Velocity of the centre-of-mass point: origin velocity + w x (R com).
            w = rot @ data.qvel[3:6]
            at = np.cross(w, rot @ com) + data.qvel[0:3]
            heading = math.atan2(rot[1, 0], rot[0, 0])
            c, s = math.cos(heading), math.sin(heading)
            out[:, j] = (t, steer(t), yaw_rate(), math.atan2(-at[0] * s + at[1] * c, at[0] * c + at[1] * s),
                         math.atan2(rot[2, 1], rot[2, 2]), v)
        accel = SPEED_KP * (speed - v) + SPEED_KI * integral
        integral += (speed - v) * dt
        data.ctrl[steer_i] = steer(t)
        data.ctrl[drive_i] = p["mass"] * accel + p["drag_coefficient"] * v * abs(v)
        plant.step(1)
    return Trace(*out)
