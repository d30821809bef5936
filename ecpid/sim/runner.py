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

from ecpid.analysis.segments import compute_metrics
from ecpid.controllers import registry as _controllers
from ecpid.errors import ConfigError, one_of, suggest
from ecpid.files import output_folder
from ecpid.plants import registry as _plants
from ecpid.recording.recorder import Recorder, check_view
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
    recording: bool | str | Path | None = None,
    recording_options: Mapping[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
    frame_rate: float | None = None,
    view: str | None = None,
) -> ScenarioResult:
    """Run the scenario's controllers (all, or the named ones) one after another.

    ``seed`` replaces the scenario's seed. With ``out`` the run writes
    ``<out>/<scenario>/results.json`` (also when interrupted, or with the controllers that
    finished when one raises);
    ``recording`` is True for ``<out>/<scenario>/recording.rrd``, or a file path, or
    None for none, with ``recording_options`` the keyword options of
    :class:`~ecpid.recording.recorder.Recorder` (``scene``, ``cameras``, ``camera_rate``,
    ``follow``, ...). ``view`` streams the recording live, to a Rerun viewer spawned on
    this machine (``"spawn"``) or at a gRPC URL (``rerun+http://HOST:PORT/proxy``), with
    or without a file. Each controller is recorded as soon as it finishes. ``progress`` is
    called with the number of control steps just simulated; with ``frame_rate`` (Hz)
    the plant state is captured at least that often (``run.frames``) even without a
    recording. A Ctrl-C stops the run: the controller in progress keeps its partial
    traces, the rest do not run, and the result says ``interrupted``.
    """
    if seed is not None:
        scenario = with_seed(scenario, seed)
    names = select_controllers(scenario, controllers)
    folder = output_folder(out, scenario.name) if out is not None else None
    if recording is True:
        if folder is None:
            raise ConfigError("recording=True writes into the output folder: give out as well",
                              argument="recording")
        recording = folder / "recording.rrd"
    check_view(view)
    params = resolved_model_params(scenario)
    plant = _plants.make_plant(scenario.model, params, timestep=scenario.timestep,
                               backend=scenario.plant, integrator=scenario.physics.integrator)
    plan = Plan(scenario, plant)
    built = {name: _build_controllers(scenario, name) for name in names}
    result = ScenarioResult(scenario, scenario.seed, params, {})
    recorder = None
    if recording or view is not None:
        recorder = Recorder(recording or None, scenario, plant, _plants.scene_plant(plant),
                            controllers=names,
                            internals={loop: {name: built[name][i].signal_names for name in names}
                                       for i, loop in enumerate(scenario.loops)},
                            view=view, **(recording_options or {}))
        if recorder.frame_rate is not None:
            frame_rate = recorder.frame_rate if frame_rate is None else max(frame_rate, recorder.frame_rate)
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
            if recorder is not None:
                recorder.log_run(run)
            if result.interrupted:
                break
        if folder is not None:
            result.write(folder / "results.json")
    except Exception:
        if folder is not None:  # keep the controllers that finished; the failing one has no metrics
            result.runs = {n: r for n, r in result.runs.items() if r.metrics}
            result.write(folder / "results.json")
        raise
    finally:
        if recorder is not None:
            recorder.close()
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


def with_seed(scenario: Scenario, seed: int) -> Scenario:
    """``scenario`` with another seed, recorded among its overrides like ``--seed``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ConfigError(f"must be an integer in [0, 2**63) (got {seed!r})", argument="seed")
    return scenario.model_copy(update={"seed": seed, "overrides": (*scenario.overrides, f"seed={seed}")})


def _build_controllers(scenario: Scenario, name: str) -> list:
    """One controller ``name`` per loop, in loop order, its network seeds resolved."""
    dt = scenario.physics.control_period
    return [_controllers.make_controller(controller_spec(scenario, name, loop), dt=dt)
            for loop in scenario.loops]


def resolved_model_params(scenario: Scenario) -> dict[str, float]:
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
    if "seed" in _controllers.controller_options(spec["kind"]):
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
