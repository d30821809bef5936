"""The runs of a reproduction: the audit of the claims file, then its study sections.

The audit's sweeps (one per scenario and plant over the seeds) and the study sweeps
(sensitivity, robustness, control periods) are stored under ``DIR/sweeps/`` and the
linear analysis under ``DIR/analysis/``, so an interrupted or repeated reproduction only
computes what it has not stored yet; the direct runs (traces, for the figures) take
seconds and are recomputed each time. Like the sweeps, the direct runs and the analyses
are shared out over the job pool.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ecpid.errors import ConfigError
from ecpid.experiment.linear import worst_radius
from ecpid.experiment.runner import run_scenario
from ecpid.plants import registry as _plants
from ecpid.sim.results import ScenarioResult
from ecpid.studies.audit.loading import load_claims, with_seeds
from ecpid.studies.audit.plan import run_audit
from ecpid.studies.audit.why import analysis_entries
from ecpid.studies.backends import open_backend
from ecpid.studies.reproduce.evidence import Record, Reproduction, Sweep
from ecpid.studies.reproduce.settings import Settings, make_settings, prepare_output
from ecpid.studies.reproduce.studies import Paper, studies_of
from ecpid.studies.sweep import counting_stored, sweep
from ecpid.text import progress_bar

#: Frames per second kept by a direct run whose figure draws the car's path.
PATH_FRAME_RATE = 10.0  # Hz


def load_paper(settings: Settings) -> Paper:
    """The claims file and its studies as ``settings`` run them (``--quick``: its quick
    seeds unless ``--seeds``); ConfigError before any run."""
    claims = load_claims(settings.claims, seeds=settings.seeds)
    paper = studies_of(claims, quick=settings.quick)
    if settings.quick and settings.seeds is None:
        paper = replace(paper, claims=with_seeds(claims, paper.studies.quick.seeds))
    return paper


def direct_scenarios(paper: Paper) -> dict[str, list[str]]:
    """Scenario -> plants of the direct runs (traces at the scenario's seed) the study
    tables and figures need."""
    s = paper.studies
    out: dict[str, list[str]] = {}

    def add(name: str, plants: Sequence[str]):
        have = out.setdefault(name, [])
        have += [p for p in plants if p not in have]

    if s.table2 is not None:
        for name in [s.table2.scenario, *s.table2.also]:
            add(name, s.table2.plants or paper.plants)
    if s.rms is not None:
        for name in s.rms.scenarios:
            add(name, paper.plants)
    for figure in s.figures.values():
        add(figure.scenario, paper.plants)
    return out


def run_direct(paper: Paper, name: str, plant: str, frames: bool = False) -> ScenarioResult:
    """Run every controller of scenario ``name`` on ``plant`` in memory (with frames for
    a path figure)."""
    return compute(("run", paper.load(name, paper.overrides(plant)), frames))


def compute(task: tuple):
    """One computation of a reproduction besides its sweeps (a worker's item):
    ``("run", scenario, frames)`` -> the ScenarioResult of every controller (frames for
    a path figure), ``("analysis", scenario, store)`` -> ``analysis_entries`` of every
    controller (read from, or stored into, the folder ``store``)."""
    kind, scenario, option = task
    if kind == "run":
        return run_scenario(scenario, frame_rate=PATH_FRAME_RATE if option else None)
    return analysis_entries(scenario, list(scenario.controllers), option)


def compute_all(tasks: Mapping[Any, tuple], settings: Settings, on_done=None) -> dict:
    """``{key: compute(task)}``, shared out over the settings' job pool (a stored linear
    analysis is read, not computed); ``on_done(key)`` after each."""
    keys, done = list(tasks), {}
    with open_backend(settings.backend, settings.jobs) as pool:
        for key, result in zip(keys, pool.map(compute, [tasks[k] for k in keys])):
            done[key] = result
            if on_done is not None:
                on_done(key)
    return done


def lti_controllers(scenario) -> list[str]:
    """The scenario's controllers the linear analysis can take (all but Algorithm 1)."""
    return [n for n, c in scenario.controllers.items()
            if not (c.kind == "ecpidunn" and c.options.get("mode", "paper") == "paper")]


def period_radii(paper: Paper, scenario_name: str, variant: str, periods: Sequence[float],
                 store: Path | None) -> dict:
    """``(period, controller) -> worst spectral radius`` over the scenario's operating points."""
    out = {}
    for period in periods:
        scenario = paper.load(scenario_name, {**paper.variant_overrides(variant), "physics.control_period": period})
        entries = analysis_entries(scenario, lti_controllers(scenario), store, margins=False)
        for controller, entry in entries.items():
            out[period, controller] = worst_radius(entry)
    return out


def car_paths(result: ScenarioResult) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per controller, the car's (x, y) path (m) from the run's frames (runs without none)."""
    if result.scenario.plant == "ideal":
        index = 0  # the ideal car's qpos is (x, y, heading, steer, distance): plants/ideal.py
    else:  # the chassis free joint's position is the rear-axle centre: plants/ackermann.py
        model = _plants.build_model(result.scenario.model, result.model_params,
                                    timestep=result.scenario.physics.timestep)
        index = int(model.joint("chassis_free").qposadr[0])
    paths = {}
    for name, run in result.runs.items():
        frames = run.frames
        if frames is not None and frames.count:
            qpos = frames.qpos[: frames.count]
            paths[name] = (qpos[:, index].copy(), qpos[:, index + 1].copy())
    return paths


def records_of(result, scenario: str, plant: str) -> list[Record]:
    """A sweep's rows as records (failed runs as failed records)."""
    records = []
    for entry in result.runs:
        run = entry.run
        if entry.error is not None or run is None:
            records.append(Record.failed(scenario, plant, entry.controller, seed=entry.seed,
                                         error=entry.error or "no result", values=entry.values))
        else:
            records.append(Record.of(scenario, plant, run, seed=entry.seed, values=entry.values))
    return records


def sweep_plants(settings: Settings, paper: Paper, scenario: str, name: str, plants: Sequence[str], *,
                 grid: Mapping[str, Sequence[Any]] | None = None, seeds: Sequence[int] | None = None,
                 controllers: Sequence[str] | None = None, variants: bool = False, progress: bool = True) -> Sweep:
    """One stored sweep per plant (``DIR/sweeps/<name>-<plant>``; ``variants``: the
    plants are analysis variants) over ``grid`` (key path -> Python values) and
    ``seeds``, as records in plant, then table order."""
    records: list[Record] = []
    computed = cached = failed = 0
    folder = settings.out / "sweeps"
    for plant in plants:
        with counting_stored(folder):
            result = sweep(paper.ref(scenario), grid=grid, seeds=seeds, controllers=controllers,
                           overrides=paper.variant_overrides(plant) if variants else paper.overrides(plant),
                           jobs=settings.jobs, backend=settings.backend,
                           out=folder, name=f"{name}-{plant}", progress=progress,
                           force=True)  # the report's own folder: its sweeps follow its settings
        computed, cached, failed = computed + result.computed, cached + result.cached, failed + result.failed
        records += records_of(result, scenario, plant)
    return Sweep(name, scenario, records, folder, computed, cached, failed)


def seed_sweeps(paper: Paper, audit) -> dict[str, Sweep]:
    """The seed study: the audit's runs over the seeds of each scenario, every plant the
    claims judged it on."""
    out = {}
    refs = {t.claim.scenario: t.scenario for t in paper.claims.targets}
    for name in paper.studies.seeds.scenarios:
        records, computed, cached, failed, folder = [], 0, 0, 0, None
        for (ref, plant), result in audit.sweeps.items():
            if ref != refs[name]:
                continue
            records += [r for r in records_of(result, name, plant)
                        if r.controller in paper.studies.seeds.controllers]
            computed, cached, failed = computed + result.computed, cached + result.cached, failed + result.failed
            folder = result.folder.parent
        out[name] = Sweep(f"seeds-{name}", name, records, folder, computed, cached, failed)
    return out


def sensitivity_grid(paper: Paper, controller: str) -> dict[str, list[Any]]:
    """``controllers.<c>.tau`` x ``controllers.<c>.rho0`` (scales of the scenario's rho0)."""
    base = paper.load(paper.studies.sensitivity.scenario).controllers[controller].options["rho0"]
    return {f"controllers.{controller}.tau": [float(t) for t in paper.tau],
            f"controllers.{controller}.rho0": [[s * r for r in base] for s in paper.rho0_scales]}


def robustness_levels(paper: Paper, scenario: str) -> list[tuple[str, float, list[dict]]]:
    """``(kind, level, disturbances)`` for each level of sensor noise and of the scaled
    disturbances; level 0 is the scenario unchanged (``[]``) for both kinds."""
    entry = paper.studies.robustness.scenarios[scenario]
    base = [d.model_dump(mode="json") for d in paper.load(entry.disturbances).disturbances]
    out = []
    for level in paper.levels:
        noise = [{"type": "sensor_noise", "loop": loop, "std": std * level}
                 for loop, std in entry.noise.items()] if level else []
        out.append(("noise", level, noise))
    for level in paper.levels:
        scaled = []
        for disturbance in base if level else []:
            signal = dict(disturbance["signal"])
            for key in ("amplitude", "offset", "magnitude", "value", "std"):
                if key in signal and isinstance(signal[key], (int, float)):
                    signal[key] = signal[key] * level
            scaled.append({**disturbance, "signal": signal})
        out.append(("disturbance", level, scaled))
    return out


def reproduce(settings: Settings | None = None, *, out: str | Path | None = None, seeds: int | None = None,
              jobs: int | None = None, backend: str | None = None, quick: bool = False,
              claims: str | Path | None = None, progress: bool = True) -> Reproduction:
    """Audit the claims file and run its studies; return the numbers and verdicts
    (write them with ``report.write_report``).

    Give ``settings`` (``make_settings``) or its options (``out``, ``seeds``, ``jobs``,
    ``backend``, ``quick``, ``claims``), not both. The claims, studies and output folder
    are checked before any run; ``progress`` shows progress bars on stderr.
    """
    options = {"out": out, "seeds": seeds, "jobs": jobs, "backend": backend, "claims": claims}
    options = {k: v for k, v in options.items() if v is not None}
    if settings is None:
        settings = make_settings(quick=quick, **options)
    elif options or quick:
        raise ConfigError("give settings or its options, not both", argument="settings")
    started = time.perf_counter()
    prepare_output(settings)
    paper = load_paper(settings)
    s = paper.studies
    store = settings.out / "analysis"
    direct = direct_scenarios(paper)
    stages = (1 + sum(map(len, direct.values())) + (1 if s.analysis else 0)
              + (len(s.sensitivity.controllers) if s.sensitivity else 0)
              + (len(s.robustness.scenarios) if s.robustness else 0) + len(paper.periods))
    bar = progress_bar(stages, "reproduce", unit="stage", delay=0.0, leave=True, enabled=progress)
    try:
        bar.set_postfix_str("audit of the claims")
        audit = run_audit(paper.claims, settings.out, jobs=settings.jobs, backend=settings.backend,
                          progress=progress)
        bar.update(1)
        rep = Reproduction(settings, paper, audit, [])
        path_scenarios = {f.scenario for f in s.figures.values() if f.path}
        # The direct runs (traces for the figures), the same runs with the authors' error
        # sampling and the linear analysis are independent computations: shared out over
        # the job pool like a sweep (the analyses, the longest, first), read in file order.
        tasks: dict[tuple, tuple] = {}
        if s.analysis is not None:
            for name in s.analysis.scenarios:
                for variant in paper.variants:
                    tasks["analysis", name, variant] = ("analysis", paper.load(name, paper.variant_overrides(variant)),
                                                        store)
        for name, plants in direct.items():
            for plant in plants:
                tasks["direct", name, plant] = ("run", paper.load(name, paper.overrides(plant)),
                                                name in path_scenarios)
        if s.rms is not None:  # the authors' error sampling, in the same runs
            for name in s.rms.scenarios:
                for plant in paper.plants:
                    tasks["rms", name, plant] = ("run", paper.load(name, {**paper.overrides(plant),
                                                                         "metrics.error_sampling": "after_step"}),
                                                 False)

        def computed(key):
            if key[0] == "direct":
                bar.update(1)

        bar.set_postfix_str("direct runs" + (" and linear analysis" if s.analysis is not None else ""))
        done = compute_all(tasks, settings, on_done=computed)
        for name, plants in direct.items():
            for plant in plants:
                result = done["direct", name, plant]
                rep.runs[name, plant] = result
                for controller, run in result.runs.items():
                    if controller not in rep.controllers:
                        rep.controllers.append(controller)
                    rep.records[name, plant, controller] = Record.of(name, plant, run, seed=result.seed)
                if name in path_scenarios:
                    rep.paths.update({(name, plant, c): xy for c, xy in car_paths(result).items()})
        if s.rms is not None:
            for name in s.rms.scenarios:
                for plant in paper.plants:
                    result = done["rms", name, plant]
                    for controller, run in result.runs.items():
                        rep.after_step[name, plant, controller] = Record.of(name, plant, run, seed=result.seed)
        if s.analysis is not None:
            for name in s.analysis.scenarios:
                for variant in paper.variants:
                    rep.analysis[name, variant] = done["analysis", name, variant]
            bar.update(1)
        if s.seeds is not None:
            rep.seeds = seed_sweeps(paper, audit)
        if s.sensitivity is not None:
            for controller in s.sensitivity.controllers:
                bar.set_postfix_str(f"sensitivity: {controller}")
                rep.sensitivity_base[controller] = float(
                    paper.load(s.sensitivity.scenario).controllers[controller].options["rho0"][0])
                rep.sensitivity[controller] = sweep_plants(
                    settings, paper, s.sensitivity.scenario, f"sensitivity-{controller}", paper.plants,
                    grid=sensitivity_grid(paper, controller), controllers=[controller], progress=progress)
                bar.update(1)
        if s.robustness is not None:
            for name in s.robustness.scenarios:
                bar.set_postfix_str(f"robustness: {name}")
                levels = robustness_levels(paper, name)
                points: list[list[dict]] = []
                for *_, value in levels:
                    if value not in points:  # level 0 of both kinds is one run
                        points.append(value)
                swept = sweep_plants(settings, paper, name, f"robustness-{name}", paper.plants,
                                     grid={"disturbances": points}, progress=progress)
                swept.levels = tuple(levels)
                rep.robustness[name] = swept
                bar.update(1)
        for name, periods in paper.periods.items():
            bar.set_postfix_str(f"control periods: {name}")
            rep.periods[name] = sweep_plants(settings, paper, name, f"periods-{name}", paper.variants,
                                             grid={"physics.control_period": list(periods)}, variants=True,
                                             progress=progress)
            for variant in paper.variants:
                for (period, controller), radius in period_radii(paper, name, variant, periods, store).items():
                    rep.period_radius[name, variant, period, controller] = radius
            bar.update(1)
    finally:
        bar.close()
    rep.wall_time_s = time.perf_counter() - started
    return rep
