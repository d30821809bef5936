"""The control-grid plan of one run: everything time-dependent sampled before the loop.

:class:`Plan` samples a run's setpoints, disturbances and noise on the control grid once
(seeded by the scenario's seed, one stream per component: ``sim.seeds``), so the
per-step loop (``sim.loop``) only indexes arrays.
"""

from __future__ import annotations

import numpy as np

from ecpid.sim.schema import (
    ActuatorDelay, ActuatorNoise, ActuatorOffset, Force, JointTorque, Scenario, SensorDelay,
    SensorNoise, TargetSetpoint, Torque, Wind,
)
from ecpid.sim.seeds import derive_seed

#: The disturbances that carry a signal (``signal``), and the noises.
_SIGNALLED = (ActuatorOffset, Wind, JointTorque, Force, Torque)
_NOISES = (SensorNoise, ActuatorNoise)


def random_streams(scenario: Scenario) -> list[str]:
    """The parts of ``scenario``'s plan that draw from its seed (noise, a random signal of
    the target, a setpoint or a disturbance), named by their place in the scenario; empty
    when the plan is the same at every seed."""
    s = scenario
    parts = []
    if s.target is not None:
        parts += [f"target.{axis}" for axis, signal in (("lateral", s.target.lateral),
                                                       ("vertical", s.target.vertical)) if signal.random]
    parts += [f"loops.{name}.setpoint" for name, loop in s.loops.items()
              if not isinstance(loop.setpoint, TargetSetpoint) and loop.setpoint.random]
    parts += [f"disturbances[{j}] ({d.type})" for j, d in enumerate(s.disturbances)
              if isinstance(d, _NOISES) or (isinstance(d, _SIGNALLED) and d.signal.random)]
    return parts


class Plan:
    """Everything sampled on the control grid before the loop, shared by all controllers."""

    def __init__(self, scenario: Scenario, plant):
        s = scenario
        n = s.n_control_steps
        self.n = n
        self.time = np.arange(n) * s.physics.control_period
        loops = list(s.loops.values())
        nl = len(loops)
        t = self.time

        self.target = None
        if s.target is not None:
            rng_t = np.random.default_rng(derive_seed(s.seed, "target"))
            self.target = np.stack([s.target.lateral.sample(t, rng_t),
                                    s.target.vertical.sample(t, rng_t)], axis=1)
        self.setpoint = np.empty((nl, n))
        for i, loop in enumerate(loops):
            sp = loop.setpoint
            if isinstance(sp, TargetSetpoint):
                column = 0 if sp.axis == "lateral" else 1
                self.setpoint[i] = np.arctan2(self.target[:, column], plant.target_depth)
            else:
                self.setpoint[i] = sp.sample(t, np.random.default_rng(derive_seed(s.seed, "setpoint", str(i))))

        names = list(s.loops)
        self.sensor_add = np.zeros((nl, n))
        self.actuator_add = np.zeros((nl, n))
        self.sensor_delay = [0] * nl
        self.actuator_delay = [0] * nl
        self.wind = None
        # Only the bodies and joints a disturbance names get a column over the grid, so the
        # plan grows with the duration times what is disturbed, not times the model's size.
        world_wrench: dict[int, np.ndarray] = {}  # body -> (6, n) world-frame wrench
        body_frame: list[tuple[int, int, np.ndarray, np.ndarray]] = []  # (body, offset, axis, values)
        joint_torque: dict[int, np.ndarray] = {}  # dof -> (n,) generalised force
        for j, d in enumerate(s.disturbances):
            rng = np.random.default_rng(derive_seed(s.seed, "disturbance", str(j)))
            if isinstance(d, _NOISES):
                target = self.sensor_add if isinstance(d, SensorNoise) else self.actuator_add
                target[names.index(d.loop)] += d.std * rng.standard_normal(n)
            elif isinstance(d, ActuatorOffset):
                self.actuator_add[names.index(d.loop)] += d.signal.sample(t, rng)
            elif isinstance(d, SensorDelay):
                self.sensor_delay[names.index(d.loop)] += d.steps
            elif isinstance(d, ActuatorDelay):
                self.actuator_delay[names.index(d.loop)] += d.steps
            elif isinstance(d, Wind):
                direction = np.asarray(d.direction) / np.linalg.norm(d.direction)
                wind = np.outer(d.signal.sample(t, rng), direction)
                self.wind = wind if self.wind is None else self.wind + wind
            elif isinstance(d, JointTorque):
                dof = plant.joint_dof(d.joint)
                column = joint_torque.setdefault(dof, np.zeros(n))
                column += d.signal.sample(t, rng)
            elif isinstance(d, (Force, Torque)):
                body = plant.body_index(d.body)
                offset = 0 if isinstance(d, Force) else 3
                axis = np.asarray(d.axis, dtype=float)
                values = d.signal.sample(t, rng)
                if d.frame == "world":
                    wrench = world_wrench.setdefault(body, np.zeros((6, n)))
                    wrench[offset:offset + 3] += np.outer(axis, values)
                else:
                    body_frame.append((body, offset, axis, values))
        used = [b for b, wrench in world_wrench.items() if np.any(wrench)]
        self.wrench_bodies = np.asarray(sorted(set(used) | {b for b, *_ in body_frame}), dtype=int)
        # Row k: the (n_bodies, 6) world-frame wrenches to hold during step k.
        self.world_wrench = np.zeros((n, len(self.wrench_bodies), 6))
        for i, body in enumerate(self.wrench_bodies):
            if body in world_wrench:
                self.world_wrench[:, i] = world_wrench[body].T
        self.body_frame = body_frame
        self.joint_dofs = np.asarray(sorted(d for d, column in joint_torque.items() if np.any(column)), dtype=int)
        self.joint_torque = np.zeros((n, len(self.joint_dofs)))
        for i, dof in enumerate(self.joint_dofs):
            self.joint_torque[:, i] = joint_torque[dof]
