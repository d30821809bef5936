"""Running a scenario: every selected controller in turn on one plant, with its outputs.

``run_scenario`` builds the plant and the controllers once, samples the control grid
(:class:`~ecpid.sim.loop.Plan`), runs each controller's closed loop from a fresh reset
(:func:`~ecpid.sim.loop.simulate`), computes its metrics, and, when asked, writes
``results.json`` and streams the Rerun recording. It is the one path a run takes,
from the CLI, sweeps, tuning, tests and the Python API.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ecpid.experiment.metrics import compute_metrics
from ecpid.controllers import registry as _controllers
from ecpid.errors import ConfigError, one_of, suggest
from ecpid.files import run_folder, write_parquet
from ecpid.plants import registry as _plants
from ecpid.recording.recorder import FRAME_RATE, Recorder, check_view
from ecpid.resources import memory_limit
from ecpid.sim.loop import Plan, simulate
from ecpid.sim.results import ControllerRun, Frames, LoopTrace, ScenarioResult
from ecpid.sim.schema import Randomize, Scenario
from ecpid.sim.seeds import derive_seed


def run_scenario(
    scenario: Scenario,
    controllers: Sequence[str] | None = None,
    *,
    seed: int | None = None,
    out: str | Path | None = None,
    overwrite: bool = False,
    traces: bool = True,
    recording: bool | str | Path | None = None,
    recording_options: Mapping[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
    notify: Callable[[str], None] | None = None,
    frame_rate: float | None = None,
    memory_limit: float | None = None,
    view: str | None = None,
) -> ScenarioResult:
    """Run the scenario's controllers (all, or the named ones) one after another.

    ``seed`` replaces the scenario's seed. With ``out`` the run writes
    ``<out>/<scenario>/results.json`` and, with ``traces``, ``traces.parquet``
    (:meth:`ScenarioResult.traces`), also when interrupted, or with the controllers that
    finished when one raises; a folder that holds an earlier run is left alone (the run
    goes to ``<scenario>-2``, ...) unless ``overwrite`` (``result.folder`` says where);
    ``recording`` is True for ``<out>/<scenario>/recording.rrd``, or a file path, or
    None for none, with ``recording_options`` the keyword options of
    :class:`~ecpid.recording.recorder.Recorder` (``scene``, ``cameras``, ``camera_rate``,
    ``follow``, ...). ``view`` streams the recording live, to a Rerun viewer spawned on
    this machine (``"spawn"``) or at a gRPC URL (``rerun+http://HOST:PORT/proxy``), with
    or without a file. Each controller is recorded as soon as it finishes. ``progress`` is
    called with the number of control steps just simulated; with ``frame_rate`` (Hz)
    the plant state is captured at least that often (``run.frames``) even without a
    recording. A Ctrl-C stops the run: the controller in progress keeps its partial
    traces, the rest do not run, the result says ``interrupted`` and is written at once;
    the interrupted controller's recording is saved after that, its camera images
    within the recorder's ``interrupted_render_budget`` (an event says from when the
    rest are missing), and a second Ctrl-C skips it (``notify`` is told each step, one
    line). A Ctrl-C before any simulation
    raises KeyboardInterrupt and leaves no folder. A run whose estimated memory
    (:func:`estimate_memory`) exceeds ``memory_limit`` bytes (default
    :func:`ecpid.resources.memory_limit`) is refused before anything is allocated.
    """
    if seed is not None:
        scenario = with_seed(scenario, seed)
    names = select_controllers(scenario, controllers)
    check_view(view)
    folder = run_folder(out, scenario.name, overwrite=overwrite) if out is not None else None
    say = notify or (lambda message: None)
    recorder = None
    try:
        if recording is True:
            if folder is None:
                raise ConfigError("recording=True writes into the output folder: give out as well",
                                  argument="recording")
            recording = folder / "recording.rrd"
        params = resolved_model_params(scenario)
        plant = _plants.make_plant(scenario.model_ref, params, timestep=scenario.timestep,
                                   backend=scenario.plant, integrator=scenario.physics.integrator)
        built = {name: _build_controllers(scenario, name) for name in names}
        capture = frame_rate
        if (recording or view is not None) and (recording_options or {}).get("scene", True):
            capture = max(frame_rate or 0.0, (recording_options or {}).get("frame_rate", FRAME_RATE))
        check_memory(scenario, built, plant, frame_rate=capture, limit=memory_limit)
        plan = Plan(scenario, plant)
        result = ScenarioResult(scenario, scenario.seed, params, {}, folder=folder)
        if recording or view is not None:
            recorder = Recorder(recording or None, scenario, plant, _plants.scene_plant(plant),
                                controllers=names,
                                internals={loop: {name: built[name][i].signal_names for name in names}
                                           for i, loop in enumerate(scenario.loops)},
                                view=view, **(recording_options or {}))
            if recorder.frame_rate is not None:
                frame_rate = recorder.frame_rate if frame_rate is None else max(frame_rate, recorder.frame_rate)
    except BaseException:  # nothing ran: leave no empty folder behind
        if recorder is not None:
            recorder.close()
        _discard_if_empty(folder, recording if recording else None)
        raise

    unrecorded: list[ControllerRun] = []
    try:
        try:
            for name in names:
                run = _new_run(scenario, name, plan, plant, built[name])
                if frame_rate is not None:
                    run.frames = _new_frames(scenario, plant, frame_rate)
                result.runs[name] = run
                try:
                    simulate(scenario, run, plan, plant, built[name], progress)
                except KeyboardInterrupt:
                    run.interrupted = result.interrupted = True
                compute_metrics(scenario, run)
                if result.interrupted:  # results first; its recording after them, skippable
                    unrecorded.append(run)
                    break
                if recorder is not None:
                    recorder.log_run(run)
        except KeyboardInterrupt:  # between simulations (metrics, a finished run's recording)
            result.interrupted = True
            for run in result.runs.values():
                if not run.metrics:
                    run.interrupted = True
                    compute_metrics(scenario, run)
        if folder is not None:
            _write_outputs(result, folder, traces)
            if result.interrupted:
                say(f"interrupted: results saved to {folder / 'results.json'}")
        if recorder is not None and unrecorded:
            say("saving the recording of what ran...")
            try:
                for run in unrecorded:
                    recorder.log_run(run)
            except KeyboardInterrupt:
                say("recording: the interrupted controller's part was skipped; the file holds the rest")
    except Exception:
        if folder is not None:  # keep the controllers that finished; the failing one has no metrics
            result.runs = {n: r for n, r in result.runs.items() if r.metrics}
            _write_outputs(result, folder, traces)
        raise
    finally:
        if recorder is not None:
            report = recorder.camera_report()
            recorder.close()
            if report is not None:
                say(report)
    return result


def select_controllers(scenario: Scenario, names: Sequence[str] | None) -> list[str]:
    """The controllers to run: ``names`` (each checked against the scenario), or all
    of them for None; an empty selection is an error."""
    if names is None:
        return list(scenario.controllers)
    names = [n.strip() for n in names]
    if not names or not all(names):
        raise ConfigError(f"no controller named; allowed: {one_of(scenario.controllers)}",
                          source=scenario.source, argument="controllers")
    for c in names:
        if c not in scenario.controllers:
            raise ConfigError(f"unknown controller '{c}'{suggest(c, scenario.controllers)}; "
                              f"allowed: {one_of(scenario.controllers)}", source=scenario.source,
                              argument="controllers")
    return list(dict.fromkeys(names))


def estimate_memory(scenario: Scenario, controllers: Mapping[str, Sequence], plant, *,
                    frame_rate: float | None) -> dict[str, float]:
    """Bytes a run will hold, by part (what grows with the duration): the control-grid
    plan, every controller's traces (kept for the result), the traces table while it is
    written (one controller's share) and, at ``frame_rate`` Hz, the captured frames.
    ``controllers`` maps names to their built controllers (one per loop)."""
    n = scenario.n_control_steps
    loops = len(scenario.loops)
    disturbed = sum(6 if d.type in ("force", "torque") else 3 if d.type == "wind" else 1
                    for d in scenario.disturbances)
    plan = 8 * n * (1 + 3 * loops + (2 if scenario.target is not None else 0) + disturbed)
    per_controller = [8 * n * sum(5 + len(c.signal_names) for c in built) for built in controllers.values()]
    parts = {"plan": float(plan), "traces": float(sum(per_controller)),
             "traces table": float(max(per_controller, default=0))}
    if frame_rate is not None:
        stride = frame_substeps(scenario, frame_rate)
        every = frame_every(scenario, frame_rate) if stride == scenario.control_substeps else 1
        frames = -(-n // every) * (scenario.control_substeps // stride) + 1
        row = 1 + len(plant.qpos) + int(np.size(plant.mocap_pos))
        parts["frames"] = float(8 * frames * row * len(controllers))
    return parts


def check_memory(scenario: Scenario, controllers: Mapping[str, Sequence], plant, *,
                 frame_rate: float | None, limit: float | None = None) -> None:
    """Refuse, with one line on the scenario's ``duration``, a run that would need more
    than ``limit`` bytes (default :func:`ecpid.resources.memory_limit`)."""
    limit = memory_limit() if limit is None else limit
    parts = estimate_memory(scenario, controllers, plant, frame_rate=frame_rate)
    total = sum(parts.values())
    if total > limit:
        detail = ", ".join(f"{k} {v / 2**30:.3g}" for k, v in parts.items())
        raise ConfigError(f"a run of {scenario.n_control_steps:.3g} control steps x {len(controllers)} "
                          f"controllers needs about {total / 2**30:.3g} GiB ({detail} GiB), over the "
                          f"limit of {limit / 2**30:.3g} GiB (ECPID_MEMORY_LIMIT_GB); shorten the run, "
                          "run fewer controllers at a time, or raise the limit",
                          source=scenario.source, key="duration")


def _discard_if_empty(folder: Path | None, recording) -> None:
    """Remove the run's folder (and a recording file just opened) when nothing was run."""
    if isinstance(recording, (str, Path)) and folder is not None and Path(recording).parent == folder:
        Path(recording).unlink(missing_ok=True)
    if folder is not None:
        try:
            folder.rmdir()  # only if empty: an earlier run's files are never removed
        except OSError:
            pass


def _write_outputs(result: ScenarioResult, folder: Path, traces: bool) -> None:
    """``results.json`` first (small, and what a person looks for), then the traces."""
    result.write(folder / "results.json")
    if traces:
        write_parquet(folder / "traces.parquet", schema=result.trace_schema(), batches=result.trace_batches())


def with_seed(scenario: Scenario, seed: int) -> Scenario:
    """``scenario`` with another seed, recorded among its overrides like ``--seed``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ConfigError(f"must be an integer in [0, 2**63) (got {seed!r})", argument="seed")
    return scenario.model_copy(update={"seed": seed, "overrides": (*scenario.overrides, f"seed={seed}")})


def _build_controllers(scenario: Scenario, name: str) -> list:
    """One controller ``name`` per loop, in loop order, its network seeds resolved."""
    dt = scenario.physics.control_period
    return [_adapted(_controllers.make_controller(controller_spec(scenario, name, loop), dt=dt,
                                                  search_path=scenario.folder))
            for loop in scenario.loops]


class _Plain:
    """A controller written to the bare contract (``update``, ``reset``), given what the
    runner reads: its own ``signal_names``/``signals`` if it has them (none otherwise),
    actuator limits passed on if it takes them. ``update`` is the controller's own bound
    method: no cost per step."""

    def __init__(self, controller):
        self.controller = controller
        self.update = controller.update
        self.reset = controller.reset
        self.signal_names = tuple(getattr(controller, "signal_names", ()))
        self._none = np.zeros(0)

    @property
    def signals(self):
        return self.controller.signals if self.signal_names else self._none

    def set_actuator_limits(self, low: float, high: float) -> None:
        tell = getattr(self.controller, "set_actuator_limits", None)
        if tell is not None:
            tell(low, high)


def _adapted(controller):
    """``controller`` itself if it has everything the runner reads, else a :class:`_Plain`."""
    if all(hasattr(controller, a) for a in ("signal_names", "signals", "set_actuator_limits")):
        return controller
    return _Plain(controller)


def resolved_model_params(scenario: Scenario) -> dict[str, float | str]:
    """The scenario's model parameters with seeded randomisation applied."""
    params = dict(scenario.model_params)
    rng = np.random.default_rng(derive_seed(scenario.seed, "randomize"))
    for d in scenario.disturbances:
        if isinstance(d, Randomize):
            params[d.param] = float(rng.uniform(d.low, d.high))
    return params


def controller_spec(scenario: Scenario, controller: str, loop: str) -> dict:
    """The factory dict of one controller on one loop, with its network seed resolved."""
    spec = scenario.controller_spec(controller, loop)
    if "seed" in _controllers.controller_options(spec["kind"], scenario.folder):
        pinned = spec.get("seed")
        spec["seed"] = (derive_seed(int(pinned), loop) if pinned is not None
                        else derive_seed(scenario.seed, "controller", controller, loop))
    return spec


def _new_run(scenario: Scenario, name: str, plan: Plan, plant, controllers) -> ControllerRun:
    n = plan.n
    loops = {}
    for (loop_name, loop), ctrl in zip(scenario.loops.items(), controllers):
        internal = ctrl.signal_names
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
