"""The closed loop: B runs advanced one control step at a time, together.

One implementation serves the runner (controllers decide every loop), the environments
(an agent decides the loops left to it) and lockstep batches (many runs at once). Each
run is its own plant (its own ``MjData`` or twin), plan and controllers; the built-in
controllers of all runs advance as banks (``controllers.base.Bank``: one array
operation for every lane), a user's class once per controller; runs of MuJoCo plants
that allow it step in one ``mujoco.batch.Batch`` (``sim.physics``). A run's numbers
never depend on what it is batched with.

Timing convention: at control step k (time ``t_k = k * control_period``) the sensors
are read, the controllers compute ``u_k``, and ``u_k`` is held on the actuators over
``[t_k, t_{k+1})``. One step is :meth:`ClosedLoop.observe` (every loop's signal and the
observed ones; what a controller sees after sensor delay and noise; an angle loop's
setpoint on the branch nearest the measurement), :meth:`~ClosedLoop.decide` (the banks,
and the caller's commands for its loops), :meth:`~ClosedLoop.act` (actuator delay,
offsets, saturation, the plant's controls) and :meth:`~ClosedLoop.advance` (loads,
physics, frames, checks). A run that diverges (a controller raised or gave a
non-finite command; the plant became unstable or insane) stops there; the others go on.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ecpid.compiled import kernel, kernel_with
from ecpid.controllers.base import Each
from ecpid.errors import ConfigError
from ecpid.sim.physics import PhysicsBatch, batchable, batches
from ecpid.sim.plan import Plan
from ecpid.sim.results import ControllerRun, Frames, LoopTrace
from ecpid.sim.schema import Scenario

_PI = math.pi
_TWO_PI = 2.0 * math.pi
#: The series of a loop trace the loop writes every step, in ``ClosedLoop.series`` order.
SERIES = ("setpoint", "measured", "error", "command", "applied")


@dataclass
class RunSetup:
    """One run of a batch: its label, validated scenario, plant (reset by the loop), plan,
    and per loop the object that drives it: a ``Controller``, a ``MultiLoopController``
    (the same object for every loop it drives) or None for a loop the caller drives
    (:meth:`ClosedLoop.decide`'s ``commands``); ``frames`` to capture plant states into."""

    name: str
    scenario: Scenario
    plant: object
    plan: Plan
    controllers: Sequence
    frames: Frames | None = None


def loop_limits(plant, loop) -> tuple[float, float]:
    """The range a loop's command is saturated to: its actuator's, narrowed by the loop's
    ``limits``."""
    low, high = plant.actuator_range(loop.actuator)
    if loop.limits is not None:
        low, high = max(low, loop.limits[0]), min(high, loop.limits[1])
    return float(low), float(high)


class _Lanes:
    """A bank in the loop: where its lanes read and write in the ``(loops, runs)`` arrays."""

    def __init__(self, bank, index: np.ndarray, runs: np.ndarray, loops: list, observed=None, *, cells: int):
        self.bank = bank
        self.index = index            # flat indices into (loops, runs): (lanes,) or (lanes, m)
        self.runs = runs              # run of each lane
        self.loops = loops            # first loop (in loop order) of each lane
        self.observed = observed      # per lane, readers of its observed signals (multi-loop)
        shape = index.shape
        # What the lanes pursue and see: one gather a step from the loop's (2, loops, runs)
        # block of setpoints over seen signals (``cells`` = loops * runs apart).
        self.pair_index = np.stack([index, index + cells]).reshape(-1)
        self.pairs = np.zeros((2, *shape))
        self.setpoints, self.measurements = self.pairs[0], self.pairs[1]
        self.pairs_flat = self.pairs.reshape(-1)  # a view: where the gather writes
        self.pair_order = np.arange(self.pairs.size)
        self.observations = None if observed is None else np.zeros((shape[0], len(observed[0])))
        self.each = isinstance(bank, Each)
        self.live = True  # a lane's run is live (a bank of stopped runs computes nothing)


class ClosedLoop:
    """B runs (``setups``) of scenarios with the same control grid and loops, in lockstep.

    ``runs`` are their :class:`~ecpid.sim.results.ControllerRun` (traces filled as the
    loop goes). :meth:`run` runs every step with the controllers deciding; an
    environment calls :meth:`observe`, :meth:`decide` (with its agent's commands),
    :meth:`act` and :meth:`advance` itself. ``progress(n)`` is told the control steps
    just simulated (summed over runs). With ``batch_physics``, runs whose plants allow it
    (``sim.physics.batchable``) and that capture no frames step together in a
    ``sim.physics.PhysicsBatch`` (the same numbers, bit for bit).
    """

    def __init__(self, setups: Sequence[RunSetup], *, progress: Callable[[int], None] | None = None,
                 batch_physics: bool = True):
        self.setups = list(setups)
        first = self.setups[0].scenario
        self.loop_names = list(first.loops)
        self.n = first.n_control_steps
        self.dt = first.physics.control_period
        self.nsub = first.control_substeps
        for setup in self.setups:
            s = setup.scenario
            if (list(s.loops) != self.loop_names or s.n_control_steps != self.n
                    or s.physics.control_period != self.dt or s.control_substeps != self.nsub):
                raise ValueError(f"run '{setup.name}' of {s.name} has another control grid or other "
                                 "loops: runs of one batch share both")
        self.B = B = len(self.setups)
        L = len(self.loop_names)
        n = self.n
        self.progress = progress
        self.time = self.setups[0].plan.time
        loops = [first.loops[name] for name in self.loop_names]
        self.angle = [loop.angle for loop in loops]

        for setup in self.setups:
            setup.plant.reset(**setup.scenario.initial)
        # Traces: one (loops, runs, steps) block per series; each run's LoopTrace is a view.
        self.series = {s: np.full((L, B, n), np.nan) for s in SERIES}
        limits = np.array([[loop_limits(setup.plant, setup.scenario.loops[name]) for setup in self.setups]
                           for name in self.loop_names]).reshape(L, B, 2)
        self.low, self.high = np.ascontiguousarray(limits[..., 0]), np.ascontiguousarray(limits[..., 1])
        self.physics: list[PhysicsBatch] = batches(self._batchable_runs(), self.nsub) if batch_physics else []
        self._physics_of = {b: physics for physics in self.physics for b in physics.runs}
        self.lanes, self.external = self._banks()
        self._pending: list[tuple[int, int]] = []  # (run, loop) stopped by a controller this step
        self.runs = []
        for b, setup in enumerate(self.setups):
            traces = {}
            for l, name in enumerate(self.loop_names):
                internals, names = self._internals_of(l, b)
                traces[name] = LoopTrace(*(self.series[s][l, b] for s in SERIES), internals=internals,
                                         internal_names=names, limits=(float(self.low[l, b]), float(self.high[l, b])))
            run = ControllerRun(name=setup.name, time=self.time, loops=traces)
            run.frames = setup.frames
            self.runs.append(run)

        plans = [setup.plan for setup in self.setups]
        shared = all(p is plans[0] for p in plans)

        def grid(get):  # (steps, loops, runs): one plan's arrays broadcast, or each run's stacked
            if shared:
                return np.broadcast_to(get(plans[0]).T[:, :, None], (n, L, B))
            return np.ascontiguousarray(np.stack([get(p).T for p in plans], axis=2))

        self._setpoint = grid(lambda p: p.setpoint)
        self._sensor_add = grid(lambda p: p.sensor_add)
        self._actuator_add = grid(lambda p: p.actuator_add)
        # Delays in control steps, (loops, runs); whether each loop is an angle.
        self._sensor_delay = np.ascontiguousarray(np.array([p.sensor_delay for p in plans], dtype=np.int64).T)
        self._actuator_delay = np.ascontiguousarray(np.array([p.actuator_delay for p in plans], dtype=np.int64).T)
        self._angle_loop = np.array(self.angle, dtype=np.bool_)

        # Per run, what the plant side of a step needs, bound once. Each loop's signal (flat
        # (loop, run) order): gathered from a physics batch's state, else read by a call.
        self._bind_reads([self.setups[b].scenario.loops[name].measure for name in self.loop_names for b in range(B)])
        self._ctrl = []
        for b, setup in enumerate(self.setups):
            plant, s = setup.plant, setup.scenario
            # A run of a physics batch has its controls written by _batch_controls instead.
            self._ctrl.append((plant.ctrl, [plant.actuator_index(s.loops[name].actuator) for name in self.loop_names]))
        self._plant_steps = [self._plant_step(b) for b in range(B)]
        self._checks = [setup.plant.check for setup in self.setups]
        self._targets = [(setup.plant.set_target, setup.plan.target) for setup in self.setups
                         if setup.plan.target is not None]
        for b, setup in enumerate(self.setups):
            if setup.plan.target is not None and b in self._physics_of:
                self._physics_of[b].follow_mocap(b)
        self._own = [b for b in range(B) if b not in self._physics_of]  # live runs stepping their own plant
        self._bind_batch_controls()
        # Per physics batch, the loads of its runs that have any: (run, loads(k)).
        self._batch_loads = [[(b, self._plant_steps[b]) for b in physics.runs if self._plant_steps[b] is not None]
                             for physics in self.physics]

        # Step buffers, (loops, runs), and their flat views for the banks' gathers.
        self.measured = np.zeros((L, B))
        self._pursued = np.zeros((2, L, B))
        self.setpoint = self._pursued[0]        # the setpoint a controller pursues
        self.seen = self._pursued[1]            # what a controller sees of each loop
        self.error = np.zeros((L, B))
        self.commands = np.zeros((L, B))
        self.applied = np.zeros((L, B))
        self._commands_flat, self._applied_flat = self.commands.reshape(-1), self.applied.reshape(-1)
        self._pursued_flat = self._pursued.reshape(-1)
        # The series the steps write, bound once (no lookup by name a step).
        self._measured_trace, self._setpoint_trace, self._error_trace, self._command_trace, self._applied_trace = (
            self.series[s] for s in ("measured", "setpoint", "error", "command", "applied"))
        self._y = self.measured.reshape(-1)
        self.k = 0
        self.active = list(range(B))
        self._live = np.ones(B, dtype=bool)
        self._valid_until = [n] * B  # per run: steps after this index hold nothing
        self._started = None
        self._reported = 0
        self._report_every = max(1, n // 200)
        self.wall_time_s = 0.0

    # -- building ----------------------------------------------------------------

    def _batchable_runs(self) -> list[tuple[int, object]]:
        """``(run, plant)`` of every run that may step in a physics batch: no frames, and
        every signal it reads (its loops', its multi-loop controllers' observed) a state
        coordinate of a plant that allows it."""
        runs = []
        for b, setup in enumerate(self.setups):
            signals = [setup.scenario.loops[name].measure for name in self.loop_names]
            for controller in setup.controllers:
                signals.extend(getattr(controller, "observe", None) or ())
            if setup.frames is None and batchable(setup.plant, signals, setup.plan):
                runs.append((b, setup.plant))
        return runs

    def _bind_batch_controls(self) -> None:
        """Per physics batch, where its live runs' controls go: ``(flat ctrl, positions,
        flat (loop, run) indices)``, written by one move a step."""
        self._batch_controls = []
        for physics in self.physics:
            positions, flat = [], []
            for b in physics.live:
                _, indices = self._ctrl[b]
                for l, i in enumerate(indices):
                    positions.append(physics.position(b, "ctrl", i))
                    flat.append(l * self.B + b)
            self._batch_controls.append((physics.flat_field("ctrl"), np.array(positions, dtype=np.int64),
                                         np.array(flat, dtype=np.int64)))

    def _bind_reads(self, signals: list[str]) -> None:
        """Bind the reads of ``signals`` (one per flat (loop, run) index): per physics batch
        and field, ``(flat field, positions, flat indices)`` for one move a step; the rest
        as ``(flat indices, readers)``."""
        B = self.B
        gathered: dict[tuple[int, str], tuple[list[int], list[int]]] = {}
        left, readers = [], []
        for i, signal in enumerate(signals):
            b = i % B
            physics = self._physics_of.get(b)
            if physics is None:
                left.append(i)
                readers.append(self._reader(b, signal))
                continue
            field, position = physics.address(b, signal)
            positions, flat = gathered.setdefault((id(physics), field), ([], []))
            positions.append(position)
            flat.append(i)
        batch_of = {id(physics): physics for physics in self.physics}
        self._gathers = [(batch_of[key[0]].flat_field(key[1]), np.array(positions, dtype=np.int64),
                          np.array(flat, dtype=np.int64))
                         for key, (positions, flat) in gathered.items()]
        self._read_left = (np.array(left, dtype=np.int64), readers)

    def _reader(self, b: int, signal: str) -> Callable[[], float]:
        """Run b's reader of ``signal``: from its physics batch's state, or its plant."""
        physics = self._physics_of.get(b)
        return self.setups[b].plant.reader(signal) if physics is None else physics.reader(b, signal)

    def _banks(self):
        """Group every run's controllers into banks; return the lanes and the flat indices
        of the loops the caller drives."""
        B, L = self.B, len(self.loop_names)
        groups: dict = {}
        external = []
        seen_multi: set[int] = set()
        for b, setup in enumerate(self.setups):
            s = setup.scenario
            for l, (name, controller) in enumerate(zip(self.loop_names, setup.controllers)):
                if controller is None:
                    external.append(l * B + b)
                    continue
                low, high = self.low[l, b], self.high[l, b]
                if getattr(controller, "drives", None) is not None:  # a multi-loop controller
                    if id(controller) in seen_multi:
                        continue
                    seen_multi.add(id(controller))
                    driven = [self.loop_names.index(d) for d in controller.drives]
                    _prepare(controller, ([(self.low[j, b], self.high[j, b]) for j in driven],), setup, name)
                    readers = [self._reader(b, signal) for signal in controller.observe]
                    key = ("multi", type(controller), getattr(controller, "bank_group", None),
                           tuple(driven), len(readers))
                    groups.setdefault(key, []).append((controller, [j * B + b for j in driven], b, driven[0], readers))
                else:
                    _prepare(controller, (low, high), setup, name)
                    key = ("siso", type(controller), getattr(controller, "bank_group", None))
                    groups.setdefault(key, []).append((controller, l * B + b, b, l, None))
        lanes = []
        for (kind, cls, _group, *_), members in groups.items():
            controllers = [m[0] for m in members]
            bank = cls.bank(controllers) if hasattr(cls, "bank") else Each(controllers, multi=kind == "multi")
            index = np.array([m[1] for m in members], dtype=np.int64)
            observed = [m[4] for m in members] if kind == "multi" else None
            lanes.append(_Lanes(bank, index, np.array([m[2] for m in members]), [m[3] for m in members], observed,
                                cells=L * B))
        self._lane_of: dict[int, tuple[_Lanes, int]] = {}  # flat (loop, run) -> its bank and lane
        for entry in lanes:
            entry.internals = np.full((self.n, entry.bank.n, len(entry.bank.signal_names)), np.nan)
            for j, flat in enumerate(entry.index.reshape(entry.bank.n, -1)):
                for f in flat:
                    self._lane_of[int(f)] = (entry, j)
        return lanes, np.array(external, dtype=np.int64)

    def _internals_of(self, l: int, b: int):
        """The internals trace of loop l of run b (a view of its bank's block; a
        multi-loop controller's on every loop it drives) and the signal names."""
        found = self._lane_of.get(l * self.B + b)
        if found is None:  # a loop the caller drives has no internals
            return np.full((self.n, 0), np.nan), ()
        entry, j = found
        return entry.internals[:, j, :], tuple(entry.bank.signal_names)

    def _plant_step(self, b: int):
        """Run b's plant side of a step: loads, physics (and frames), as one callable; for
        a run of a physics batch its loads into the batch's state, or None for none."""
        setup = self.setups[b]
        plant, plan, frames, nsub = setup.plant, setup.plan, setup.frames, self.nsub
        step = plant.step
        physics = self._physics_of.get(b)
        if physics is None:
            xfrc, qfrc, wind = plant.xfrc_applied, plant.qfrc_applied, plant.wind
        else:  # no wind, no body-frame loads (sim.physics.batchable)
            xfrc, qfrc, wind = physics.row(b, "xfrc_applied"), physics.row(b, "qfrc_applied"), None
        bodies, dofs = plan.wrench_bodies, plan.joint_dofs
        body_rotation = plant.body_rotation
        loaded = len(bodies) or len(dofs) or plan.wind is not None

        def loads(k: int) -> None:
            if len(bodies):
                xfrc[bodies] = plan.world_wrench[k]
                for body, offset, axis, values in plan.body_frame:
                    xfrc[body, offset:offset + 3] += body_rotation(body) @ (axis * values[k])
            if len(dofs):
                qfrc[dofs] = plan.joint_torque[k]
            if plan.wind is not None:
                wind[:] = plan.wind[k]

        if physics is not None:
            return loads if loaded else None
        if frames is None:
            if not loaded:
                return lambda k: step(nsub)
            return lambda k: (loads(k), step(nsub))
        chunk = frames.substeps
        chunks = nsub // chunk

        def with_frames(k: int) -> None:
            if loaded:
                loads(k)
            if k % frames.every:
                step(nsub)
                return
            for _ in range(chunks):
                j = frames.count
                frames.time[j] = plant.time
                frames.qpos[j] = plant.qpos
                frames.mocap_pos[j] = plant.mocap_pos
                frames.count = j + 1
                step(chunk)
        return with_frames

    # -- one step ------------------------------------------------------------------

    @property
    def done(self) -> bool:
        """Every run has finished or stopped."""
        return self.k >= self.n or not self.active

    def observe(self) -> None:
        """Read the plants at step k: every loop's signal, what the controllers see, the
        setpoints they pursue and the errors (into the traces), the observed signals."""
        k = self.k
        if self._started is None:
            self._started = time.perf_counter()
        for set_target, target in self._targets:
            set_target(target.item(k, 0), target.item(k, 1))
        y = self._y
        for source, positions, flat in self._gathers:
            _move(source, positions, y, flat)
        left, readers = self._read_left
        if readers:
            y[left] = [read() for read in readers]
        _sense(k, self.measured, self._live, self.seen, self.setpoint, self.error, self._setpoint[k],
               self._sensor_add[k], self._sensor_delay, self._angle_loop,
               self._measured_trace, self._setpoint_trace, self._error_trace)
        for entry in self.lanes:
            if entry.observed is not None and entry.live:
                obs = entry.observations
                for j, readers in enumerate(entry.observed):
                    obs[j] = [read() for read in readers]

    def decide(self, commands=None) -> None:
        """Every bank computes its lanes' commands; ``commands`` (one per loop the caller
        drives, flat in (loop, run) order: ``external``) fills the others. A run whose
        controller raised or gave a non-finite command diverges."""
        if not self.lanes:  # the caller drives every loop: no arithmetic here (errstate costs 2.5 us)
            self._decide(commands)
            return
        with np.errstate(all="ignore"):  # a diverging lane's arithmetic: its nan is checked in _decide
            self._decide(commands)

    def _decide(self, commands=None) -> None:
        """:meth:`decide`, with numpy's floating-point warnings already ignored."""
        k = self.k
        u = self.commands
        failures: dict[int, tuple[int, str]] = {}  # run -> (first failing loop, why)
        if len(self.external):
            self._commands_flat[self.external] = commands
        for entry in self.lanes:
            if entry.live:
                self._update_bank(entry, k, failures)
        if not _record_commands(k, u, self._live, self._command_trace):  # only live runs are told
            finite = np.isfinite(u)
            for b in np.flatnonzero(~finite.all(axis=0) & self._live).tolist():
                l = int(np.flatnonzero(~finite[:, b])[0])
                if b not in failures or failures[b][0] > l:
                    failures[b] = (l, f"controller output is not finite ({u[l, b]})")
        for b, (l, message) in sorted(failures.items()) if failures else ():
            if self._live[b]:
                self._stop_at_controller(b, k, l, f"loop '{self.loop_names[l]}': {message}")

    def _update_bank(self, entry: _Lanes, k: int, failures: dict) -> None:
        _move(self._pursued_flat, entry.pair_index, entry.pairs_flat, entry.pair_order)
        bank = entry.bank
        if entry.each:
            out = bank.update(entry.setpoints, entry.measurements, entry.observations,
                              live=self._live[entry.runs])
            for j, message in bank.errors.items():
                failures.setdefault(int(entry.runs[j]), (entry.loops[j], message))
        else:
            out = bank.update(entry.setpoints, entry.measurements, entry.observations)
        self._commands_flat[entry.index] = out
        entry.internals[k] = bank.signals

    def act(self) -> None:
        """Actuator delay, offsets and saturation; write every live run's controls."""
        k = self.k
        a = self.applied
        _actuate(k, self.commands, self._actuator_delay, self._actuator_add[k], self.low, self.high,
                 self._command_trace, a, self._applied_trace)
        for b, l in self._pending:  # a run stopped in loop l: nothing of loop l or later is applied
            self._applied_trace[l:, b, k] = np.nan
        self._pending.clear()
        for b in self._own:
            ctrl, indices = self._ctrl[b]
            for l, i in enumerate(indices):
                ctrl[i] = a.item(l, b)
        flat = self._applied_flat
        for ctrl, positions, indices in self._batch_controls:
            _move(flat, indices, ctrl, positions)

    def advance(self) -> None:
        """Step every live run's plant over the control period and check it; k += 1."""
        k = self.k
        stopped = []
        runs = self.runs
        for b in self._own:
            self._plant_steps[b](k)
            runs[b].steps_done = k + 1
            reason = self._checks[b]()
            if reason is not None:
                self._stop_at_plant(b, k, reason)
                stopped.append(b)
        live = self._live
        for physics, loaded in zip(self.physics, self._batch_loads):
            for b, loads in loaded:
                if live[b]:
                    loads(k)
            failed = physics.step()  # its live runs' steps_done is physics.steps (finish sets it)
            for b, reason in failed:  # (_stop_at_plant sets a stopped run's)
                self._stop_at_plant(b, k, reason)
                stopped.append(b)
        self.k = k + 1
        for b in stopped:
            self._drop(b)
        if self.progress is not None and self.k % self._report_every == 0:
            self.progress(self._report_every * len(self.active))
            self._reported += self._report_every * len(self.active)

    def run(self) -> None:
        """Every step until each run has finished or stopped (the controllers decide every
        loop); a KeyboardInterrupt passes through with the traces kept. A Ctrl-C (SIGINT
        with Python's default handler, in the main thread) stops at the end of the step in
        progress, so runs in lockstep stop at the same step; a second one stops at once."""
        try:
            # decide()'s errstate held once for the whole run, not entered every step
            with _ctrl_c_at_step_end() as stop, np.errstate(all="ignore"):
                while not self.done:
                    if stop.requested:
                        raise KeyboardInterrupt
                    self.observe()
                    self._decide()
                    self.act()
                    self.advance()
        finally:
            self.finish()

    def finish(self) -> None:
        """Close the runs: what was not simulated is NaN, frames hold the last state,
        loads are cleared, the wall time shared out and the progress completed."""
        elapsed = time.perf_counter() - self._started if self._started is not None else 0.0
        self.wall_time_s = elapsed
        for physics in self.physics:  # each plant as if it had stepped itself
            physics.sync()
            for b in physics.live:
                self.runs[b].steps_done = physics.steps
        for b, (setup, run) in enumerate(zip(self.setups, self.runs)):
            # A stopped run's rows after its last step hold nothing (a Ctrl-C can come
            # between two runs' plant steps: each keeps the steps it completed).
            end = self._valid_until[b] if run.diverged else run.steps_done
            if end < self.n:
                for block in self.series.values():
                    block[:, b, end:] = np.nan
                for entry in self.lanes:
                    entry.internals[end:, entry.runs == b] = np.nan
            frames = run.frames
            if frames is not None and frames.count < len(frames.time):  # the state the run ended in
                plant = setup.plant
                j = frames.count
                frames.time[j], frames.qpos[j], frames.mocap_pos[j] = plant.time, plant.qpos, plant.mocap_pos
                frames.count = j + 1
            run.wall_time_s = elapsed / self.B
            setup.plant.clear_loads()
        if self.progress is not None:  # the rest of the batch's share, even if runs stopped early
            self.progress(self.n * self.B - self._reported)
            self._reported = self.n * self.B

    # -- stopping ------------------------------------------------------------------

    def _stop_at_controller(self, b: int, k: int, l: int, reason: str) -> None:
        """Run b diverges at step k in loop l: nothing of loop l is applied, and the later
        loops of step k were never reached."""
        _diverge(self.runs[b], k, reason)
        for name in ("setpoint", "measured", "error", "command"):
            self.series[name][l + 1:, b, k] = np.nan
        self._pending.append((b, l))
        for entry in self.lanes:
            for j in np.nonzero(entry.runs == b)[0]:
                if entry.loops[j] > l:
                    entry.internals[k, j] = np.nan
        self._valid_until[b] = k + 1
        self._drop(b)

    def _stop_at_plant(self, b: int, k: int, reason: str) -> None:
        """Run b's plant failed its checks after step k."""
        _diverge(self.runs[b], k + 1, reason)
        self._valid_until[b] = k + 1

    def _drop(self, b: int) -> None:
        self._live[b] = False
        self.active = [r for r in self.active if r != b]
        for entry in self.lanes:  # what a stopped run's lanes compute is never used (finish: NaN)
            entry.live = entry.live and bool(self._live[entry.runs].any())
        if b in self._physics_of:
            self._physics_of[b].drop(b)
            self._bind_batch_controls()
        else:
            self._own = [r for r in self._own if r != b]


def _prepare(controller, limits: tuple, setup: RunSetup, loop: str) -> None:
    """Tell ``controller`` its actuator limits (``set_actuator_limits(*limits)``: low and
    high, or a multi-loop controller's list of pairs), then ``reset()`` it, as the controller protocol promises before every run: a
    controller object can outlive a run (a module-level policy, a class's shared state),
    and a run's numbers must not depend on what ran before it. A method that raises is a
    ConfigError naming the controller, as its constructor's error is."""
    for method, args in (("set_actuator_limits", limits), ("reset", ())):
        try:
            getattr(controller, method)(*args)
        except Exception as error:
            raise ConfigError(f"loop '{loop}': {method}() raised {type(error).__name__}: {error}",
                              source=setup.scenario.source,
                              key=f"controllers.{setup.name}") from None


class _StopRequest:
    requested = False


@contextlib.contextmanager
def _ctrl_c_at_step_end() -> Iterator[_StopRequest]:
    """While active, the first SIGINT only sets ``requested`` (the loop raises
    KeyboardInterrupt between steps); a second raises at once. A handler someone else
    installed, or a thread other than the main one, is left alone (``requested`` stays
    False and a KeyboardInterrupt comes as usual)."""
    stop = _StopRequest()
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield stop
        return

    def handler(signum, frame):
        if stop.requested:
            signal.default_int_handler(signum, frame)
        stop.requested = True

    signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


# -- the step's arithmetic, over every (loop, run) ------------------------------------
# Compiled kernels (``ecpid.compiled``): what numpy did element by element, in the same
# order of operations, so the same numbers bit for bit (tests/sim/test_loop.py).


@kernel
def _sense(k, measured, live, seen, setpoint, error, planned, sensor_add, delay, angle,
           measured_trace, setpoint_trace, error_trace):
    """Step k's sensing from ``measured`` (the signals just read; a stopped run's are set
    to 0): what a controller sees (after ``delay`` steps and the added noise), the
    setpoint it pursues and the error (an angle loop's on the setpoint's branch nearest
    the measurement), into the step buffers and the traces at k."""
    L, B = measured.shape
    for l in range(L):
        for b in range(B):
            if not live[b]:  # its controllers compute on zeros, unused
                measured[l, b] = 0.0
            y = measured[l, b]
            measured_trace[l, b, k] = y
            d = delay[l, b]
            s = (y if d == 0 else measured_trace[l, b, max(k - d, 0)]) + sensor_add[l, b]
            seen[l, b] = s
            r = planned[l, b]
            e = r - y
            if angle[l]:
                e = _PI - ((_PI - e) % _TWO_PI)
                setpoint_trace[l, b, k] = y + e
                setpoint[l, b] = s + (_PI - ((_PI - (r - s)) % _TWO_PI))
            else:
                setpoint_trace[l, b, k] = r
                setpoint[l, b] = r
            error[l, b] = e
            error_trace[l, b, k] = e


@kernel
def _record_commands(k, commands, live, command_trace) -> bool:
    """Step k's ``commands`` (loops, runs) into the trace at k; whether every command of
    a ``live`` run is finite (a stopped run's may stay nan)."""
    finite = True
    L, B = commands.shape
    for l in range(L):
        for b in range(B):
            u = commands[l, b]
            command_trace[l, b, k] = u
            if live[b] and not math.isfinite(u):
                finite = False
    return finite


@kernel
def _actuate(k, commands, delay, actuator_add, low, high, command_trace, applied, applied_trace):
    """Step k's actuation: the command of ``delay`` steps ago (0 before the first), plus
    the actuator's offsets and noise, saturated to ``[low, high]`` (a nan stays nan),
    into ``applied`` and its trace at k."""
    L, B = commands.shape
    for l in range(L):
        for b in range(B):
            d = delay[l, b]
            if d == 0:
                a = commands[l, b]
            elif k >= d:
                a = command_trace[l, b, k - d]
            else:
                a = 0.0
            a = a + actuator_add[l, b]
            if a < low[l, b]:
                a = low[l, b]
            if a > high[l, b]:
                a = high[l, b]
            applied[l, b] = a
            applied_trace[l, b, k] = a


def _move_arrays(source, at, target, to):
    """:func:`_move` as numpy (its interpreted twin)."""
    target.put(to, source.take(at))


@kernel_with(_move_arrays)
def _move(source, at, target, to):
    """``target[to[j]] = source[at[j]]`` for every j (1-d arrays): one call where numpy
    takes a gather and a scatter (2-4 us a step each)."""
    for j in range(len(at)):
        target[to[j]] = source[at[j]]


def _diverge(run: ControllerRun, k: int, reason: str) -> None:
    run.diverged = True
    run.diverged_at = float(k) * float(run.time[1] - run.time[0]) if len(run.time) > 1 else 0.0
    run.reason = reason
    run.steps_done = max(run.steps_done, min(k + 1, len(run.time)))
