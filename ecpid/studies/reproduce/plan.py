"""The runs of a reproduction: direct runs (traces kept, for figures) and stored sweeps.

The direct runs take seconds and are recomputed each time; the seed, sensitivity and
robustness sweeps (:func:`ecpid.studies.sweep.sweep`) are stored under ``DIR/sweeps/``,
so an interrupted or repeated reproduction only computes the runs it has not stored yet.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ecpid.experiment.linear import analyze, worst_radius
from ecpid.errors import ConfigError
from ecpid.plants import registry as _plants
from ecpid.sim.results import ScenarioResult
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario
from ecpid.studies.reproduce.claims import evaluate_claims
from ecpid.studies.reproduce.evidence import Record, Reproduction, Sweep
from ecpid.studies.reproduce.settings import (ANALYSIS_SCENARIOS, CAR_SCENARIOS, DIRECT_SCENARIOS,
                                              PAN_TILT_DISTURBED, PAN_TILT_SCENARIO, PERIOD_SCENARIOS,
                                              PLANT_LABELS, PLANTS, ROBUSTNESS, SEED_SCENARIOS,
                                              SENSITIVITY_SCENARIO, TABLE_SCENARIO, TYRE_VARIANT, UNTRAINED,
                                              VARIANTS, Settings, make_settings, plant_overrides,
                                              prepare_output)
from ecpid.studies.sweep import sweep
from ecpid.text import progress_bar


def plant_availability() -> dict[str, str | None]:
    """Per plant: None if every direct scenario loads with it, else the reason."""
    status: dict[str, str | None] = {}
    for plant in PLANTS:
        try:
            for name in DIRECT_SCENARIOS:
                load_scenario(name, plant_overrides(plant))
            status[plant] = None
        except ConfigError as error:
            status[plant] = str(error)
    return status


def run_direct(name: str, plant: str) -> ScenarioResult:
    """Run every controller of scenario ``name`` on ``plant`` in memory; frames for cars."""
    scenario = load_scenario(name, plant_overrides(plant))
    frame_rate = 10.0 if scenario.model == "ackermann_car" else None  # Hz: path figure
    return run_scenario(scenario, frame_rate=frame_rate)


def variants(available: Sequence[str]) -> list[str]:
    """The plant variants (:data:`VARIANTS`) whose plant is available."""
    return [v for v, o in VARIANTS.items() if o["plant"] in available]


def lti_controllers(scenario) -> list[str]:
    """The scenario's controllers the linear analysis can take (all but Algorithm 1)."""
    return [n for n, c in scenario.controllers.items()
            if not (c.kind == "ecpidunn" and c.options.get("mode", "paper") == "paper")]


def period_radii(scenario_name: str, variant: str, periods: Sequence[float]) -> dict:
    """``(period, controller) -> worst spectral radius`` over the scenario's operating points."""
    out = {}
    for period in periods:
        scenario = load_scenario(scenario_name, {**VARIANTS[variant], "physics.control_period": period})
        for controller, entry in analyze(scenario, lti_controllers(scenario), margins=False).items():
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


def sweep_plants(settings: Settings, scenario: str, name: str, plants: Sequence[str], *,
                 grid: Mapping[str, Sequence[Any]] | None = None, seeds: Sequence[int] | None = None,
                 controllers: Sequence[str] | None = None, progress: bool = True) -> Sweep:
    """One stored sweep per plant (``DIR/sweeps/<name>-<plant>``) over ``grid`` (key
    path -> Python values) and ``seeds``, as records in plant, then table order."""
    records: list[Record] = []
    computed = cached = failed = 0
    folder = settings.out / "sweeps"
    for plant in plants:
        result = sweep(scenario, grid=grid, seeds=seeds, controllers=controllers,
                       overrides=plant_overrides(plant), jobs=settings.jobs, backend=settings.backend,
                       out=folder, name=f"{name}-{plant}", progress=progress,
                       force=True)  # the report's own folder: its sweeps follow its settings
        computed, cached, failed = computed + result.computed, cached + result.cached, failed + result.failed
        for entry in result.runs:
            run = entry.run
            if entry.error is not None or run is None:
                records.append(Record.failed(scenario, plant, entry.controller, seed=entry.seed,
                                             error=entry.error or "no result", values=entry.values))
            else:
                records.append(Record.of(scenario, plant, run, seed=entry.seed, values=entry.values))
    return Sweep(name, scenario, records, folder, computed, cached, failed)


def sensitivity_grid(settings: Settings, controller: str) -> dict[str, list[Any]]:
    """``controllers.<c>.tau`` x ``controllers.<c>.rho0`` (scales of the scenario's rho0)."""
    base = load_scenario(SENSITIVITY_SCENARIO).controllers[controller].options["rho0"]
    return {f"controllers.{controller}.tau": [float(t) for t in settings.tau_values],
            f"controllers.{controller}.rho0": [[s * r for r in base] for s in settings.rho0_scales]}


def robustness_levels(settings: Settings, scenario: str) -> list[tuple[str, float, list[dict]]]:
    """``(kind, level, disturbances)`` for each level of sensor noise and of the scaled
    disturbances; level 0 is the scenario unchanged (``[]``) for both kinds."""
    noise_std, disturbed = ROBUSTNESS[scenario]
    base = [d.model_dump(mode="json") for d in load_scenario(disturbed).disturbances]
    out = []
    for level in settings.levels:
        noise = [{"type": "sensor_noise", "loop": loop, "std": std * level}
                 for loop, std in noise_std.items()] if level else []
        out.append(("noise", level, noise))
    for level in settings.levels:
        scaled = []
        for entry in base if level else []:
            signal = dict(entry["signal"])
            for key in ("amplitude", "offset", "magnitude", "value", "std"):
                if key in signal and isinstance(signal[key], (int, float)):
                    signal[key] = signal[key] * level
            scaled.append({**entry, "signal": signal})
        out.append(("disturbance", level, scaled))
    return out


def reproduce(settings: Settings | None = None, *, out: str | Path | None = None, seeds: int | None = None,
              jobs: int | None = None, backend: str | None = None, quick: bool = False,
              progress: bool = True) -> Reproduction:
    """Run everything; return the numbers and verdicts (write them with ``report.write_report``).

    Give ``settings`` (``make_settings``) or its options (``out``, ``seeds``, ``jobs``,
    ``backend``, ``quick``), not both. The output folder is checked before any run;
    ``progress`` shows progress bars on stderr.
    """
    options = {"out": out, "seeds": seeds, "jobs": jobs, "backend": backend}
    options = {k: v for k, v in options.items() if v is not None}
    if settings is None:
        settings = make_settings(quick=quick, **options)
    elif options or quick:
        raise ConfigError("give settings or its options, not both", argument="settings")
    started = time.perf_counter()
    prepare_output(settings)
    plants = plant_availability()
    available = [p for p in PLANTS if plants[p] is None]
    if not available:
        raise ConfigError("no plant can run the paper's scenarios: "
                          + "; ".join(f"{p}: {why}" for p, why in plants.items()))
    # The car's other tyre model runs where MuJoCo does, on the car scenarios only.
    tyres = [TYRE_VARIANT] if "mujoco" in available else []
    stages = (len(DIRECT_SCENARIOS) * len(available) + len(CAR_SCENARIOS) * len(tyres)
              + len(SEED_SCENARIOS) + len(UNTRAINED) + len(ROBUSTNESS) + 1 + len(PERIOD_SCENARIOS))
    bar = progress_bar(stages, "reproduce", unit="stage", delay=0.0, leave=True, enabled=progress)
    try:
        runs, records, paths = {}, {}, {}
        controllers: list[str] = []
        for name in DIRECT_SCENARIOS:
            for plant in available + (tyres if name in CAR_SCENARIOS else []):
                bar.set_postfix_str(f"{name} ({PLANT_LABELS[plant]})")
                result = run_direct(name, plant)
                runs[name, plant] = result
                for controller, run in result.runs.items():
                    if controller not in controllers:
                        controllers.append(controller)
                    records[name, plant, controller] = Record.of(name, plant, run, seed=result.seed)
                if name == TABLE_SCENARIO and plant in available:
                    paths.update({(plant, c): xy for c, xy in car_paths(result).items()})
                bar.update(1)
        rep = Reproduction(settings, plants, controllers, runs, records, paths, variants=tyres)
        if "ideal" in available:  # the authors' error sampling, on their equations
            for name in (PAN_TILT_SCENARIO, PAN_TILT_DISTURBED):
                result = run_scenario(load_scenario(name, {**plant_overrides("ideal"),
                                                           "metrics.error_sampling": "after_step"}))
                for controller, run in result.runs.items():
                    rep.after_step[name, controller] = Record.of(name, "ideal", run, seed=result.seed)

        bar.set_postfix_str("linear analysis")
        for name in ANALYSIS_SCENARIOS:
            for variant in variants(available):
                rep.analysis[name, variant] = analyze(load_scenario(name, plant_overrides(variant)))
        bar.update(1)

        seeds = list(range(settings.seeds))
        for name in SEED_SCENARIOS:
            bar.set_postfix_str(f"seeds: {name}")
            plants = available + (tyres if name in CAR_SCENARIOS else [])
            rep.seeds[name] = sweep_plants(settings, name, f"seeds-{name}", plants, seeds=seeds,
                                           controllers=list(UNTRAINED), progress=progress)
            bar.update(1)
        for controller in UNTRAINED:
            bar.set_postfix_str(f"sensitivity: {controller}")
            rep.sensitivity[controller] = sweep_plants(
                settings, SENSITIVITY_SCENARIO, f"sensitivity-{controller}", available,
                grid=sensitivity_grid(settings, controller), controllers=[controller], progress=progress)
            bar.update(1)
        for name in ROBUSTNESS:
            bar.set_postfix_str(f"robustness: {name}")
            levels = robustness_levels(settings, name)
            points: list[list[dict]] = []
            for *_, value in levels:
                if value not in points:  # level 0 of both kinds is one run
                    points.append(value)
            swept = sweep_plants(settings, name, f"robustness-{name}", available,
                                 grid={"disturbances": points}, progress=progress)
            swept.levels = tuple(levels)
            rep.robustness[name] = swept
            bar.update(1)
        for name in PERIOD_SCENARIOS:
            bar.set_postfix_str(f"control periods: {name}")
            periods = list(settings.periods[name])
            rep.periods[name] = sweep_plants(settings, name, f"periods-{name}", variants(available),
                                             grid={"physics.control_period": periods}, progress=progress)
            for variant in variants(available):
                for (period, controller), radius in period_radii(name, variant, periods).items():
                    rep.period_radius[name, variant, period, controller] = radius
            bar.update(1)
    finally:
        bar.close()
    rep.verdicts = evaluate_claims(rep)
    rep.wall_time_s = time.perf_counter() - started
    return rep
