"""Running a scenario: every selected controller on a plant of its own, in lockstep, with its outputs.

``run_scenario`` builds a plant and the controllers per controller, samples the control
grid once (:class:`~ecpid.sim.plan.Plan`), runs all of them in one closed loop
(:class:`~ecpid.sim.loop.ClosedLoop`), computes their metrics, and, when asked, writes
``results.json`` and streams the Rerun recording. It is the one path a run takes,
from the CLI, sweeps, tuning, tests and the Python API.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ecpid.analysis.linearize import SETTLE_S, Linearization, operating_point
from ecpid.experiment.metrics import compute_metrics
from ecpid.controllers import registry as _controllers
from ecpid.checks import check_positive, check_seed
from ecpid.errors import ConfigError, Interrupted, checked, one_of, suggest
from ecpid.files import WriteError, run_folder, write_parquet
from ecpid.interrupts import InterruptShield
from ecpid.plants import registry as _plants
from ecpid.recording.options import FRAME_RATE, check_live_view
from ecpid.resources import memory_limit
from ecpid.sim.loading import check_list
from ecpid.sim.loop import ClosedLoop, RunSetup
from ecpid.sim.plan import Plan, random_streams
from ecpid.sim.results import Frames, ScenarioResult
from ecpid.sim.schema import Randomize, Scenario
from ecpid.sim.scenario import load_scenario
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
    or without a file. The controllers run in lockstep, each on a plant of its own, and
    are recorded when they have all finished. ``progress`` is called with the number of
    control steps just simulated (summed over the controllers); with ``frame_rate`` (Hz)
    the plant state is captured at least that often (``run.frames``) even without a
    recording. A Ctrl-C stops the run: every controller keeps its traces up to the same
    step, the result says ``interrupted`` and is written at once; the recording of what
    ran is saved after that, its camera images within the recorder's
    ``interrupted_render_budget`` (shared by the interrupted controllers; an event says
    from when the rest are missing). A Ctrl-C while a finished run's recording renders
    its images stops that rendering, saves the other controllers without theirs and
    raises :class:`~ecpid.errors.Interrupted` (a KeyboardInterrupt saying that the run
    had finished and where its results are; ``notify`` is told each step, one line). A Ctrl-C before any simulation
    raises KeyboardInterrupt and leaves no folder. A run whose estimated memory
    (:func:`estimate_memory`) exceeds ``memory_limit`` bytes (default
    :func:`ecpid.resources.memory_limit`) is refused before anything is allocated.
    """
    if isinstance(scenario, str | Path):  # a name or file, as make_env and the studies take
        scenario = load_scenario(scenario)
    elif not isinstance(scenario, Scenario):
        raise ConfigError(f"must be a Scenario (ecpid.load_scenario), a shipped name or a file path "
                          f"(got {type(scenario).__name__})", argument="scenario")
    if seed is not None:
        scenario = with_seed(scenario, seed)
    names = select_controllers(scenario, controllers)
    check_live_view(view)
    for argument, rate in (("frame_rate", frame_rate), ("recording_options", (recording_options or {}).get(
            "frame_rate"))):
        if rate is not None:
            checked("frame_rate", check_positive, rate, argument=argument)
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
        # One plant per controller: the runs advance in lockstep (``sim.loop``).
        plants = {name: make_run_plant(scenario, params) for name in names}
        plant = plants[names[0]]
        built = {name: build_controllers(scenario, name) for name in names}
        capture = frame_rate
        if (recording or view is not None) and (recording_options or {}).get("scene", True):
            capture = max(frame_rate or 0.0, (recording_options or {}).get("frame_rate", FRAME_RATE))
        check_memory(scenario, built, plant, frame_rate=capture, limit=memory_limit)
        plan = Plan(scenario, plant)
        result = ScenarioResult(scenario, scenario.seed, params, {}, folder=folder)
        if recording or view is not None:
            # Rerun takes about 0.5 s to import: only a run that records or streams loads it
            # (a sweep's worker processes, ``ecpid check`` and a mistyped command do not).
            from ecpid.recording.recorder import Recorder

            known = set(inspect.signature(Recorder).parameters) - {"path", "scenario", "plant", "scene_plant",
                                                                   "controllers", "internals", "view"}
            unknown = sorted(set(recording_options or {}) - known)
            if unknown:
                raise ConfigError(f"unknown option '{unknown[0]}'{suggest(unknown[0], known)}; allowed: "
                                  f"{one_of(sorted(known))}", argument="recording_options")
            recorder = Recorder(recording or None, scenario, plant, _plants.scene_plant(plant),
                                controllers=names,
                                internals={loop: {name: built[name][i].signal_names for name in names}
                                           for i, loop in enumerate(scenario.loops)},
                                view=view, **(recording_options or {}))
            if recorder.frame_rate is not None:
                frame_rate = recorder.frame_rate if frame_rate is None else max(frame_rate, recorder.frame_rate)
        setups = [RunSetup(name, scenario, plants[name], plan, built[name],
                           None if frame_rate is None else _new_frames(scenario, plants[name], frame_rate))
                  for name in names]
        loop = ClosedLoop(setups, progress=progress)
    except BaseException:  # nothing ran: leave no empty folder behind
        if recorder is not None:
            recorder.close()
        _discard_if_empty(folder, recording if recording else None)
        raise

    try:
        try:
            loop.run()
        except KeyboardInterrupt:
            result.interrupted = True
        for run in loop.runs:  # those still running when Ctrl-C came
            run.interrupted = result.interrupted and not run.diverged and run.steps_done < loop.n
            result.runs[run.name] = run
        try:
            for run in loop.runs:
                compute_metrics(scenario, run)
        except KeyboardInterrupt:  # results first, whatever else is cut short
            result.interrupted = True
            for run in loop.runs:
                run.interrupted = True
                if not run.metrics:
                    compute_metrics(scenario, run)
        held = False  # a Ctrl-C while the files were written: they are whole, then it acts
        if folder is not None:
            try:
                with InterruptShield():
                    _write_outputs(result, folder, traces)
            except KeyboardInterrupt:
                held = True
            if result.interrupted:
                say(f"interrupted: results saved to {folder / 'results.json'}")
        # What a Ctrl-C after a finished run leaves: the run is whole and saved.
        finished = Interrupted("the run had finished" + (f" and its results are saved to {folder / 'results.json'}"
                                                         if folder is not None else "")
                               + ("; its recording was cut short" if recorder is not None else ""))
        if held and recorder is None and not result.interrupted:
            raise finished
        if recorder is not None and held and result.interrupted:  # a second Ctrl-C: no recording
            say("recording: skipped (a second Ctrl-C); the file holds none of the run")
        elif recorder is not None:
            interrupted = [run for run in loop.runs if run.interrupted]
            if interrupted:  # one budget for their images, shared: the program ends within 2 s
                recorder.interrupted_render_budget /= len(interrupted)
                say("saving the recording of what ran...")
            cut_short = held  # a Ctrl-C while the files of a finished run were written
            if held:
                recorder.interrupted_render_budget = 0.0
                say("recording: Ctrl-C; the controllers are saved without their images")
            for run in loop.runs:
                try:
                    recorder.log_run(run, short=cut_short or run.interrupted)
                except KeyboardInterrupt:
                    if cut_short or result.interrupted:
                        say("recording: the rest was skipped; the file holds what was recorded before")
                        if result.interrupted:
                            break
                        raise finished from None
                    cut_short = True  # a Ctrl-C while a run's images rendered: the rest without them
                    recorder.interrupted_render_budget = 0.0
                    say("recording: Ctrl-C; the controllers not yet recorded are saved without their images")
                except MemoryError:  # a long run's results are saved by now: say so, in one line
                    saved = f"; the results are saved: {folder / 'results.json'}" if folder is not None else ""
                    raise WriteError(f"out of memory while recording '{run.name}' into "
                                     f"{recorder.path or 'the live view'}, which holds the controllers "
                                     f"before it{saved}; --no-record runs without a recording") from None
            if cut_short:
                raise finished
    except Exception as error:
        # Keep the controllers that finished (the failing one has no metrics), unless what
        # failed is the writing itself, which says what it saved.
        if folder is not None and not isinstance(error, WriteError):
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


def run_batch(runs: Sequence[tuple[Scenario, str]], *,
              progress: Callable[[int], None] | None = None) -> list[ScenarioResult | Exception]:
    """Runs of one control grid in lockstep, in memory: each ``(scenario, controller)`` on
    a plant of its own, all in one closed loop (the scenarios may differ in seed, model
    parameters, disturbances, controllers' options; not in duration, control period or
    loops). Returns per run its :class:`ScenarioResult` (that one controller), or the
    exception its setup raised (the others still run). A Ctrl-C raises KeyboardInterrupt."""
    out: list[ScenarioResult | Exception | None] = [None] * len(runs)
    built, plans = [], {}
    for j, (scenario, name) in enumerate(runs):
        try:
            params = resolved_model_params(scenario)
            plant = make_run_plant(scenario, params)
            if id(scenario) not in plans:  # one plan per scenario object (seed): shared
                plans[id(scenario)] = Plan(scenario, plant)
            setup = RunSetup(name, scenario, plant, plans[id(scenario)], build_controllers(scenario, name))
            built.append((j, params, setup))
        except Exception as error:  # a bad run is a result of the batch, not its end
            out[j] = error
    if built:
        loop = ClosedLoop([setup for *_, setup in built], progress=progress)
        loop.run()
        for (j, params, setup), run in zip(built, loop.runs):
            compute_metrics(setup.scenario, run)
            out[j] = ScenarioResult(setup.scenario, setup.scenario.seed, params, {run.name: run})
    return out


def make_run_plant(scenario: Scenario, params: Mapping[str, float | str]):
    """The plant a run of ``scenario`` uses, with its resolved model parameters."""
    return _plants.make_plant(scenario.model_ref, params, timestep=scenario.timestep,
                              backend=scenario.plant, integrator=scenario.physics.integrator)


def select_controllers(scenario: Scenario, names: Sequence[str] | None) -> list[str]:
    """The controllers to run: ``names`` (each checked against the scenario), or all
    of them for None; an empty selection is an error."""
    if names is None:
        return list(scenario.controllers)
    check_list("controllers", names, "controller names")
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
    if isinstance(recording, (str, Path)) and folder is not None and Path(recording).parent == folder \
            and not Path(recording).is_dir():  # a folder there is not the file just opened
        Path(recording).unlink(missing_ok=True)
    if folder is not None:
        try:
            folder.rmdir()  # only if empty: an earlier run's files are never removed
        except OSError:
            pass


def _write_outputs(result: ScenarioResult, folder: Path, traces: bool) -> None:
    """``results.json`` first (small, and what a person looks for), then the traces; a
    WriteError of the traces says that the results are saved."""
    result.write(folder / "results.json")
    if traces:
        try:
            write_parquet(folder / "traces.parquet", schema=result.trace_schema(), batches=result.trace_batches())
        except WriteError as error:
            raise WriteError(f"{error}; the results are saved: {folder / 'results.json'}") from None


def with_seed(scenario: Scenario, seed: int) -> Scenario:
    """``scenario`` with another seed, recorded among its overrides like ``--seed``."""
    seed = checked("seed", check_seed, seed)  # numpy's integers too, as an int
    return scenario.model_copy(update={"seed": seed, "overrides": (*scenario.overrides, f"seed={seed}")})


def build_controllers(scenario: Scenario, name: str) -> list:
    """Per loop, in loop order, the controller that drives it in a run of ``name``: one
    single-loop controller per loop, or a multi-loop controller (the same object on each
    loop it drives) and its ``rest`` on the others; network seeds resolved, a multi-loop
    class that takes ``linear_model`` given the plant's linearisation."""
    dt = scenario.physics.control_period
    drivers = scenario.drivers(name)
    built, multi = [], None
    for loop, (entry, is_multi) in drivers.items():
        if is_multi:
            if multi is None:
                spec = multi_loop_spec(scenario, name)
                if "linear_model" in _controllers.controller_options(spec["kind"], scenario.folder):
                    spec["linear_model"] = linear_model(scenario, spec["drives"], spec["observe"])
                multi = _adapted(_controllers.make_controller(spec, dt=dt, search_path=scenario.folder), spec)
            built.append(multi)
        else:
            built.append(_adapted(_controllers.make_controller(controller_spec(scenario, entry, loop), dt=dt,
                                                               search_path=scenario.folder)))
    return built


class _Plain:
    """A controller written to the bare contract (``update``, ``reset``), given what the
    loop reads: its own ``signal_names``/``signals`` if it has them (none otherwise),
    actuator limits passed on if it takes them, and a multi-loop one's ``drives`` and
    ``observe``. ``update`` is the controller's own bound method: no cost per step."""

    def __init__(self, controller, spec=None):
        self.controller = controller
        self.update = controller.update
        self.reset = controller.reset
        self.signal_names = tuple(getattr(controller, "signal_names", ()))
        self._none = np.zeros(0)
        if spec is not None and "drives" in spec:
            self.drives, self.observe = tuple(spec["drives"]), tuple(spec["observe"])

    @property
    def signals(self):
        return self.controller.signals if self.signal_names else self._none

    def set_actuator_limits(self, *limits) -> None:
        tell = getattr(self.controller, "set_actuator_limits", None)
        if tell is not None:
            tell(*limits)


def _adapted(controller, spec=None):
    """``controller`` itself if it has everything the loop reads, else a :class:`_Plain`."""
    needed = ("signal_names", "signals", "set_actuator_limits", *(("drives", "observe") if spec else ()))
    if all(hasattr(controller, a) for a in needed):
        return controller
    return _Plain(controller, spec)


def linear_model(scenario: Scenario, drives, observe) -> Linearization:
    """The plant's one-period map linearised at the scenario's initial operating point,
    the driven loops' actuators as inputs, their measured signals then the observed ones
    as outputs (trimmed on the measured ones): what ``ecpid analyze`` computes. Kept per
    process for each plant, operating point and loops (a sweep's seeds share it)."""
    loops = [scenario.loops[d] for d in drives]
    return _linear_model(scenario.model_ref, tuple(sorted(resolved_model_params(scenario).items())),
                         scenario.timestep, scenario.plant, scenario.physics.integrator,
                         tuple(sorted(scenario.initial.items())), tuple(loop.actuator for loop in loops),
                         tuple(loop.measure for loop in loops), tuple(observe), scenario.control_substeps,
                         scenario.physics.control_period)


@functools.lru_cache(maxsize=64)
def _linear_model(model_ref, params, timestep, backend, integrator, initial, actuators, measured, observed,
                  nsub, dt) -> Linearization:
    plant = _plants.make_plant(model_ref, dict(params), timestep=timestep, backend=backend,
                               integrator=integrator)
    return operating_point(plant, dict(initial), actuators, measured, nsub, dt, settle=SETTLE_S[backend],
                           observed=observed)


def resolved_model_params(scenario: Scenario) -> dict[str, float | str]:
    """The scenario's model parameters with seeded randomisation applied."""
    params = dict(scenario.model_params)
    rng = np.random.default_rng(derive_seed(scenario.seed, "randomize"))
    for d in scenario.disturbances:
        if isinstance(d, Randomize):
            params[d.param] = float(rng.uniform(d.low, d.high))
    return params


def _takes_seed(scenario: Scenario, spec: dict) -> bool:
    """Whether the class of factory dict ``spec`` takes a ``seed`` option."""
    return "seed" in _controllers.controller_options(spec["kind"], scenario.folder)


def controller_spec(scenario: Scenario, controller: str, loop: str) -> dict:
    """The factory dict of one controller on one loop, with its network seed resolved."""
    spec = scenario.controller_spec(controller, loop)
    if _takes_seed(scenario, spec):
        pinned = spec.get("seed")
        spec["seed"] = (derive_seed(int(pinned), loop) if pinned is not None
                        else derive_seed(scenario.seed, "controller", controller, loop))
    return spec


def multi_loop_spec(scenario: Scenario, controller: str) -> dict:
    """The factory dict of a multi-loop controller, with its seed (if it takes one) resolved."""
    spec = scenario.multi_loop_spec(controller)
    if _takes_seed(scenario, spec):
        pinned = spec.get("seed")
        spec["seed"] = (derive_seed(int(pinned), "multi") if pinned is not None
                        else derive_seed(scenario.seed, "controller", controller))
    return spec


def random_parts(scenario: Scenario, controller: str) -> list[str]:
    """What draws on the scenario's seed in a run of ``controller``, named by its place in
    the scenario: the plan's random streams (``sim.plan.random_streams``), randomised model
    parameters, and each controller entry the run uses whose class takes a seed that the
    entry does not pin, or that may draw without one (a class's ``draws_unseeded(options)``,
    as a policy callable). Empty: the run is the same, bit for bit, at every seed."""
    parts = random_streams(scenario)
    parts += [f"disturbances[{j}] (randomize)" for j, d in enumerate(scenario.disturbances)
              if isinstance(d, Randomize)]
    for loop, (entry, is_multi) in scenario.drivers(controller).items():
        spec = scenario.multi_loop_spec(entry) if is_multi else scenario.controller_spec(entry, loop)
        unseeded = getattr(_controllers.controller_class(spec["kind"], scenario.folder), "draws_unseeded", None)
        if (_takes_seed(scenario, spec) and spec.get("seed") is None) or (unseeded is not None and unseeded(spec)):
            parts.append(f"controllers.{entry}" if is_multi else f"controllers.{entry} (loop {loop})")
    return list(dict.fromkeys(parts))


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
