"""The closed-loop simulation of a scenario: every controller on the same plant.

``run_scenario`` runs each controller of a scenario in turn on a fresh copy of the
plant state, at the control period, with ``mj_step(..., nstep)`` physics substeps in
between. Everything time-dependent (setpoints, disturbances, noise) is sampled on
the control grid before the loop, so the loop itself only reads sensors, calls the
controllers, writes the plant's controls and steps it. Traces go to preallocated arrays.

Timing convention: at control step k (time ``t_k = k * control_period``) the
sensors are read, the controllers compute ``u_k``, and ``u_k`` is held on the
actuators over ``[t_k, t_{k+1})``.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ecpid import controllers as _controllers
from ecpid import metrics as _metrics
from ecpid import models as _models
from ecpid.scenario import (
    ActuatorDelay, ActuatorNoise, ActuatorOffset, Force, JointTorque, Randomize, Scenario, SensorDelay,
    SensorNoise, TargetSetpoint, Torque, Wind,
)

_TWO_PI = 2.0 * math.pi


@dataclass
class LoopTrace:
    """Time series of one loop under one controller, one row per control step.

    ``setpoint`` is the setpoint as the loop pursues it (for angle loops: shifted by
    whole turns to the branch nearest the measurement), ``measured`` the true
    signal, ``error = setpoint - measured`` (wrapped for angle loops), ``command``
    the controller's output and ``applied`` what reached the actuator after delay,
    actuator disturbances and saturation. ``internals`` holds the controller's
    internal signals (columns named by ``internal_names``).
    """

    setpoint: np.ndarray
    measured: np.ndarray
    error: np.ndarray
    command: np.ndarray
    applied: np.ndarray
    internals: np.ndarray
    internal_names: tuple[str, ...]
    limits: tuple[float, float]


@dataclass
class Frames:
    """Plant state snapshots for replay (3D scene, camera), at ``frame_rate`` or faster.

    ``qpos[j]`` and ``mocap_pos[j]`` are the state at ``time[j]``; ``count`` rows are
    filled. Replaying them through ``mj_forward`` reproduces every body pose.
    """

    time: np.ndarray
    qpos: np.ndarray
    mocap_pos: np.ndarray
    substeps: int  # physics steps between frames within a control step
    every: int = 1  # control steps between frames, when control is faster than frames
    count: int = 0


@dataclass
class ControllerRun:
    """One controller's run of a scenario: traces, metrics and how it ended."""

    name: str
    time: np.ndarray
    loops: dict[str, LoopTrace]
    steps_done: int = 0
    diverged: bool = False
    diverged_at: float | None = None
    reason: str | None = None
    interrupted: bool = False
    wall_time_s: float = 0.0
    metrics: dict[str, dict[str, float | None]] = field(default_factory=dict)
    segments: dict[str, list[dict[str, float | None]]] = field(default_factory=dict)
    frames: Frames | None = None

    def trimmed(self, name: str) -> LoopTrace:
        """Loop trace cut to the steps actually simulated."""
        trace, n = self.loops[name], self.steps_done
        return LoopTrace(trace.setpoint[:n], trace.measured[:n], trace.error[:n],
                         trace.command[:n], trace.applied[:n], trace.internals[:n],
                         trace.internal_names, trace.limits)


@dataclass
class ScenarioResult:
    """Everything a scenario run produced; ``results.json`` is written from this."""

    scenario: Scenario
    seed: int
    model_params: dict[str, float]
    runs: dict[str, ControllerRun]
    interrupted: bool = False


def derive_seed(seed: int, *names: str) -> int:
    """A stable 32-bit seed for one named component of a run (noise, a network...).

    Independent components get independent streams, and adding one component does
    not change the streams of the others.
    """
    words = [seed & 0xFFFFFFFF, seed >> 32, *(zlib.crc32(n.encode()) for n in names)]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def resolved_model_params(scenario: Scenario) -> dict[str, float]:
    """The scenario's model parameters with seeded randomisation applied."""
    params = dict(scenario.model_params)
    rng = np.random.default_rng(derive_seed(scenario.seed, "randomize"))
    for d in scenario.disturbances:
        if isinstance(d, Randomize):
            params[d.param] = float(rng.uniform(d.low, d.high))
    return params


def signal_names(scenario: Scenario, controller: str, loop: str) -> tuple[str, ...]:
    """Names of the internal signals one controller logs on one loop (from its class)."""
    kind = scenario.controller_spec(controller, loop)["kind"]
    return tuple(_controllers.CONTROLLER_KINDS[kind].signal_names)


def controller_spec(scenario: Scenario, controller: str, loop: str) -> dict:
    """The factory dict of one controller on one loop, with its network seed resolved."""
    spec = scenario.controller_spec(controller, loop)
    if "seed" in _controllers.controller_options(spec["kind"]):
        pinned = spec.get("seed")
        spec["seed"] = (derive_seed(int(pinned), loop) if pinned is not None
                        else derive_seed(scenario.seed, "controller", controller, loop))
    return spec


class _Plan:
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
        nbody, nv = plant.xfrc_applied.shape[0], plant.qfrc_applied.shape[0]
        world_wrench = np.zeros((nbody, 6, n))
        body_frame: list[tuple[int, int, np.ndarray, np.ndarray]] = []  # (body, offset, axis, values)
        joint_torque = np.zeros((n, nv))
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
                joint_torque[:, plant.joint_dof(d.joint)] += d.signal.sample(t, rng)
            elif isinstance(d, (Force, Torque)):
                body = plant.body_index(d.body)
                offset = 0 if isinstance(d, Force) else 3
                axis = np.asarray(d.axis, dtype=float)
                values = d.signal.sample(t, rng)
                if d.frame == "world":
                    world_wrench[body, offset:offset + 3] += np.outer(axis, values)
                else:
                    body_frame.append((body, offset, axis, values))
        used = [b for b in range(nbody) if np.any(world_wrench[b])]
        self.wrench_bodies = np.asarray(sorted(set(used) | {b for b, *_ in body_frame}), dtype=int)
        # Row k: the (n_bodies, 6) world-frame wrenches to hold during step k.
        self.world_wrench = np.ascontiguousarray(
            np.moveaxis(world_wrench[self.wrench_bodies], 2, 0))
        self.body_frame = body_frame
        self.joint_dofs = np.flatnonzero(np.any(joint_torque, axis=0))
        self.joint_torque = np.ascontiguousarray(joint_torque[:, self.joint_dofs])


def run_scenario(
    scenario: Scenario,
    *,
    controllers: list[str] | None = None,
    on_run_done: Callable[[ControllerRun, ScenarioResult], None] | None = None,
    progress: Callable[[int], None] | None = None,
    frame_rate: float | None = None,
) -> ScenarioResult:
    """Run the scenario's controllers (all, or the named ones) one after another.

    ``on_run_done`` is called after each controller finishes (to record it at once);
    ``progress`` with the number of control steps just simulated. With ``frame_rate``
    (Hz) the plant state is also captured at least that often (``run.frames``), on
    physics steps that divide the control period evenly. A Ctrl-C stops the
    run: the controller in progress keeps its partial traces, the rest do not run,
    and the result says ``interrupted``.
    """
    names = list(scenario.controllers) if controllers is None else controllers
    params = resolved_model_params(scenario)
    plant = _models.make_plant(scenario.model, params, timestep=scenario.timestep,
                               backend=scenario.plant, integrator=scenario.physics.integrator)
    plan = _Plan(scenario, plant)
    result = ScenarioResult(scenario, scenario.seed, params, {})
    for name in names:
        run = _new_run(scenario, name, plan, plant)
        if frame_rate is not None:
            run.frames = _new_frames(scenario, plant, frame_rate)
        result.runs[name] = run
        try:
            _simulate(scenario, run, plan, plant, progress)
        except KeyboardInterrupt:
            run.interrupted = result.interrupted = True
        compute_metrics(scenario, run)
        if on_run_done is not None:
            on_run_done(run, result)
        if result.interrupted:
            break
    return result


def _new_run(scenario: Scenario, name: str, plan: _Plan, plant) -> ControllerRun:
    n = plan.n
    loops = {}
    for loop_name, loop in scenario.loops.items():
        internal = signal_names(scenario, name, loop_name)
        loops[loop_name] = LoopTrace(
            *(np.full(n, np.nan) for _ in range(5)),
            internals=np.full((n, len(internal)), np.nan),
            internal_names=tuple(internal), limits=_loop_limits(plant, loop))
    return ControllerRun(name=name, time=plan.time, loops=loops)


def frame_substeps(scenario: Scenario, frame_rate: float) -> int:
    """Physics steps between captured frames: the largest divisor of the control
    substeps that still gives at least ``frame_rate`` frames per second."""
    nsub = scenario.control_substeps
    for stride in range(nsub, 0, -1):
        if nsub % stride == 0 and stride * scenario.timestep * frame_rate <= 1.0 + 1e-9:
            return stride
    return 1


def frame_every(scenario: Scenario, frame_rate: float) -> int:
    """Control steps between captured frames: 1, unless control alone is faster than
    ``frame_rate``. Then the largest number of steps that still gives ``frame_rate``
    and divides a tenth of a second, so frames fall on every 0.1 s (the camera's
    10 Hz images, whole tenths of the timeline): the pan-tilt's 100 Hz control gives
    a frame every second step, 50 Hz."""
    per_tenth = round(0.1 / scenario.physics.control_period)
    if per_tenth < 2 or abs(per_tenth * scenario.physics.control_period - 0.1) > 1e-9:
        return 1
    fitting = [d for d in range(1, per_tenth + 1)
               if per_tenth % d == 0 and d * scenario.physics.control_period * frame_rate <= 1.0 + 1e-9]
    return max(fitting)


def _new_frames(scenario: Scenario, plant, frame_rate: float) -> Frames:
    stride = frame_substeps(scenario, frame_rate)
    every = frame_every(scenario, frame_rate) if stride == scenario.control_substeps else 1
    n = -(-scenario.n_control_steps // every) * (scenario.control_substeps // stride) + 1
    return Frames(time=np.full(n, np.nan), qpos=np.zeros((n, len(plant.qpos))),
                  mocap_pos=np.zeros((n, *np.shape(plant.mocap_pos))), substeps=stride, every=every)


def _loop_limits(plant, loop) -> tuple[float, float]:
    low, high = plant.actuator_range(loop.actuator)
    if loop.limits is not None:
        low, high = max(low, loop.limits[0]), min(high, loop.limits[1])
    return float(low), float(high)


def _simulate(scenario: Scenario, run: ControllerRun, plan: _Plan, plant, progress) -> None:
    s = scenario
    plant.reset(**s.initial)

    loop_names = list(s.loops)
    ctrls, readers, act_index, lows, highs, traces, angle = [], [], [], [], [], [], []
    for name in loop_names:
        loop = s.loops[name]
        ctrl = _controllers.make_controller(controller_spec(s, run.name, name),
                                            dt=s.physics.control_period)
        trace = run.loops[name]
        ctrl.set_actuator_limits(*trace.limits)
        ctrls.append(ctrl)
        readers.append(plant.reader(loop.measure))
        act_index.append(plant.actuator_index(loop.actuator))
        lows.append(trace.limits[0])
        highs.append(trace.limits[1])
        traces.append(trace)
        angle.append(loop.angle)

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
                u = ctrl.update(sp, seen)
                trace.command[k] = u
                trace.internals[k] = ctrl.signals
                if not math.isfinite(u):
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


def _diverge(run: ControllerRun, k: int, reason: str) -> None:
    run.diverged = True
    run.diverged_at = float(k) * float(run.time[1] - run.time[0]) if len(run.time) > 1 else 0.0
    run.reason = reason
    run.steps_done = max(run.steps_done, min(k + 1, len(run.time)))


# --------------------------------------------------------------------------- metrics


def segment_bounds(scenario: Scenario, loop: str) -> list[tuple[int, int]] | None:
    """Control-step index ranges of the setpoint's constant segments, or None if the
    setpoint does not step (sinusoids, target tracking)."""
    sp = scenario.loops[loop].setpoint
    if sp.type not in ("constant", "steps", "piecewise"):
        return None
    dt = scenario.physics.control_period
    n = scenario.n_control_steps
    starts = [0] + [int(round(c / dt)) for c in sp.change_times(scenario.duration)]
    starts = sorted({x for x in starts if x < n})
    return list(zip(starts, starts[1:] + [n]))


def compute_metrics(scenario: Scenario, run: ControllerRun) -> None:
    """Fill ``run.metrics`` and ``run.segments`` from the traces (in place).

    Tracking metrics always; step metrics per setpoint segment whose step is not
    zero, summarised by the worst segment (largest rise time, settling time and
    overshoot; NaN if any segment never rose or never settled). A diverged run has
    no metrics (None): its numbers would describe a simulation that broke.
    """
    n = run.steps_done
    for name in scenario.loops:
        if run.diverged or n < 2:
            run.metrics[name] = {m: None for m in (*_metrics.STEP_METRICS, *_metrics.TRACKING_METRICS)}
            run.segments[name] = []
            continue
        trace = run.trimmed(name)
        t = run.time[:n]
        values: dict[str, float | None] = dict(
            _metrics.tracking_metrics(t, trace.error, trace.applied, u_limits=trace.limits))
        segments = []
        for start, stop in segment_bounds(scenario, name) or []:
            stop = min(stop, n)
            if stop - start < 2:
                continue
            y = trace.measured[start:stop]
            target = float(trace.setpoint[start])
            if abs(target - y[0]) <= 1e-9 * max(1.0, abs(target)):
                continue
            info = _metrics.step_info(t[start:stop], y, y0=float(y[0]), yfinal=target)
            segments.append({"start": float(t[start]), "end": float(t[stop - 1]),
                             "y0": float(y[0]), "target": target, **info})
        run.segments[name] = segments
        for metric in _metrics.STEP_METRICS:
            column = [seg[metric] for seg in segments]
            if not column:
                values[metric] = None
            elif metric in ("rise_time", "settling_time", "overshoot_pct", "undershoot_pct"):
                values[metric] = math.nan if any(math.isnan(v) for v in column) else max(column)
            else:  # peak, peak_time, steady_state_error: those of the last segment
                values[metric] = column[-1]
        run.metrics[name] = {k: _clean(v) for k, v in values.items()}


def _clean(value) -> float | None:
    if value is None:
        return None
    return float(value)


__all__ = ["run_scenario", "ScenarioResult", "ControllerRun", "LoopTrace", "compute_metrics",
           "derive_seed", "controller_spec", "signal_names", "resolved_model_params", "segment_bounds"]
