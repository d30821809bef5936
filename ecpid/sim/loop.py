"""The per-step closed loop: everything time-dependent sampled before it, nothing
allocated or looked up by name inside it.

:class:`Plan` samples setpoints, disturbances and noise on the control grid once, for
all controllers; :func:`simulate` then only reads sensors, calls the controllers,
writes the plant's controls and loads, steps it and stores into preallocated traces.

Timing convention: at control step k (time ``t_k = k * control_period``) the sensors
are read, the controllers compute ``u_k``, and ``u_k`` is held on the actuators over
``[t_k, t_{k+1})``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from ecpid.sim.schema import (
    ActuatorDelay, ActuatorNoise, ActuatorOffset, Force, JointTorque, Scenario, SensorDelay,
    SensorNoise, TargetSetpoint, Torque, Wind,
)
from ecpid.sim.seeds import derive_seed

_TWO_PI = 2.0 * math.pi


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
            if isinstance(d, (SensorNoise, ActuatorNoise)):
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


def simulate(scenario: Scenario, run, plan: Plan, plant, controllers: Sequence, progress) -> None:
    """Run one controller's closed loop on ``plant`` from the scenario's initial state,
    filling ``run``'s preallocated traces (and ``run.frames``, if any) in place.

    ``controllers`` holds one built controller per loop, in the scenario's loop order.
    Stops early, marking ``run`` diverged, on a non-finite command or an unstable or
    insane plant state; a KeyboardInterrupt passes through with the traces kept.
    """
    s = scenario
    plant.reset(**s.initial)

    loop_names = list(s.loops)
    readers, act_index, lows, highs, traces, angle = [], [], [], [], [], []
    for name, ctrl in zip(loop_names, controllers):
        loop = s.loops[name]
        trace = run.loops[name]
        ctrl.set_actuator_limits(*trace.limits)
        readers.append(plant.reader(loop.measure))
        act_index.append(plant.actuator_index(loop.actuator))
        lows.append(trace.limits[0])
        highs.append(trace.limits[1])
        traces.append(trace)
        angle.append(loop.angle)
    ctrls = list(controllers)

    nsub = s.control_substeps
    frames = run.frames
    if frames is not None:
        chunk = frames.substeps
        chunks = nsub // chunk
    ctrl_array = plant.ctrl
    xfrc, qfrc, plant_wind = plant.xfrc_applied, plant.qfrc_applied, plant.wind
    bodies, joint_dofs, wind = plan.wrench_bodies, plan.joint_dofs, plan.wind
    step, unstable, insane, body_rotation = plant.step, plant.unstable, plant.insane, plant.body_rotation
    set_target = plant.set_target if plan.target is not None else None
    report_every = max(1, plan.n // 200)
    loops = list(zip(range(len(loop_names)), ctrls, readers, act_index, lows, highs, traces, angle,
                     plan.sensor_delay, plan.actuator_delay))
    setpoints, sensor_add, actuator_add = plan.setpoint, plan.sensor_add, plan.actuator_add
    started = time.perf_counter()
    reported = 0
    try:
        for k in range(plan.n):
            if set_target is not None:
                set_target(plan.target[k, 0], plan.target[k, 1])
            for i, ctrl, read, act, low, high, trace, is_angle, s_delay, a_delay in loops:
                y = read()
                trace.measured[k] = y
                seen = (trace.measured[k - s_delay] if k >= s_delay else trace.measured[0]) + sensor_add[i, k]
                sp = setpoints[i, k]
                if is_angle:  # pursue the setpoint's branch nearest the measurement
                    error = math.pi - ((math.pi - (sp - y)) % _TWO_PI)
                    trace.setpoint[k] = y + error
                    sp = seen + (math.pi - ((math.pi - (sp - seen)) % _TWO_PI))
                else:
                    error = sp - y
                    trace.setpoint[k] = sp
                trace.error[k] = error
                try:  # free in Python 3.11 unless raised
                    u = ctrl.update(sp, seen)
                    trace.command[k] = u
                    trace.internals[k] = ctrl.signals
                    finite = math.isfinite(u)
                except Exception as error:  # a controller's bug ends its own run, not the scenario
                    _diverge(run, k, f"loop '{loop_names[i]}': controller update raised "
                                     f"{type(error).__name__}: {error}")
                    return
                if not finite:
                    _diverge(run, k, f"loop '{loop_names[i]}': controller output is not finite ({u})")
                    return
                if a_delay:
                    u = trace.command[k - a_delay] if k >= a_delay else 0.0
                u += actuator_add[i, k]
                u = low if u < low else high if u > high else u
                trace.applied[k] = u
                ctrl_array[act] = u
            if len(bodies):
                xfrc[bodies] = plan.world_wrench[k]
                for body, offset, axis, values in plan.body_frame:
                    xfrc[body, offset:offset + 3] += body_rotation(body) @ (axis * values[k])
            if len(joint_dofs):
                qfrc[joint_dofs] = plan.joint_torque[k]
            if wind is not None:
                plant_wind[:] = wind[k]
            if frames is None or k % frames.every:
                step(nsub)
            else:
                for _ in range(chunks):
                    j = frames.count
                    frames.time[j] = plant.time
                    frames.qpos[j] = plant.qpos
                    frames.mocap_pos[j] = plant.mocap_pos
                    frames.count = j + 1
                    step(chunk)
            run.steps_done = k + 1
            reason = unstable() or insane()
            if reason is not None:
                _diverge(run, k + 1, reason)
                return
            if progress is not None and (k + 1) % report_every == 0:
                progress(report_every)
                reported += report_every
    finally:
        if frames is not None and frames.count < len(frames.time):  # the state the run ended in
            j = frames.count
            frames.time[j], frames.qpos[j], frames.mocap_pos[j] = plant.time, plant.qpos, plant.mocap_pos
            frames.count = j + 1
        run.wall_time_s = time.perf_counter() - started
        plant.clear_loads()
        if progress is not None:  # the rest of this controller's share, even if it stopped early
            progress(plan.n - reported)


def _diverge(run, k: int, reason: str) -> None:
    run.diverged = True
    run.diverged_at = float(k) * float(run.time[1] - run.time[0]) if len(run.time) > 1 else 0.0
    run.reason = reason
    run.steps_done = max(run.steps_done, min(k + 1, len(run.time)))
