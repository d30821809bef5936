"""``ecpid reproduce``: the paper's experiments on the ideal twin and under MuJoCo, with verdicts.

Runs, for each plant (``ideal``: the authors' equations, selected with the scenario
override ``plant="ideal"``, its integrator pinned to the default; ``mujoco``: the
rigid-body models), every piece of evidence
the report needs and writes ``DIR/report.md`` with its figures (:mod:`ecpid.report`):

1. Table 2 (car step response): ``ackermann_paper``, every controller of the scenario,
   rise time (10-90 %), settling time (2 % band) and overshoot of the *first setpoint
   segment with a non-zero step* of each loop (:data:`TABLE_SEGMENT`): the speed step
   0 -> 42 m/s at t = 0 and the heading step 0 -> 30 deg over 0-16.7 s. It is the only
   segment that starts from the same state for every controller and plant; later yaw
   segments start wherever the previous one left the car. The same metrics of
   ``ackermann_step`` (a step the tyres can follow) are given beside it.
2. Pan-tilt RMS tracking error, ``pan_tilt_paper`` and ``pan_tilt_disturbed``.
3. Seed robustness of the untrained EC-PIDUNN modes over ``--seeds`` seeds (the seed
   draws the networks' weights): :data:`SEED_SCENARIOS`, one sweep each.
4. Sensitivity to ``tau`` and ``rho0`` on :data:`SENSITIVITY_SCENARIO`.
5. Sensor noise and disturbance levels on :data:`ROBUSTNESS`.
6. Verdicts on the paper's claims (:data:`CLAIMS`), computed from those numbers.

The direct runs (sections 1-2, with traces for the figures) take seconds and are
recomputed each time; sections 3-5 are sweeps (:func:`ecpid.sweep.run_sweep`) stored
under ``DIR/sweeps/``, so an interrupted or repeated ``ecpid reproduce`` only computes
the runs it has not stored yet.

Verdict rules (thresholds are the module constants below). A claim is evaluated per
EC-PIDUNN controller and per plant, giving *holds* / *does not hold*; the two plants
combine to "holds" (both), "holds only on the ideal twin", "holds only under MuJoCo"
or "does not hold" (neither). A diverged run never meets a claim.

* ``zero_overshoot``: on both car loops (Table 2 segments) the response reaches 90 %
  of the step (rise time exists) and overshoots by at most :data:`ZERO_OVERSHOOT_PCT`
  (what the paper's "0 %" rounds from). A response that never rises has no overshoot
  but does not count.
* ``faster_settling``: on both car loops the settling time exists and is shorter than
  the classical PID's (:data:`BASELINE`, the authors' textbook PID; a tuned EC-PIDUNN
  is compared with the PID tuned alike, :data:`TUNED_BASELINES`); a PID that never
  settles loses to any finite settling time.
* ``critically_damped``: on ``pan_tilt_step`` both axes rise, overshoot by at most
  :data:`NEAR_CRITICAL_OVERSHOOT_PCT` and settle within the run.
* ``lower_rms``: on ``pan_tilt_disturbed`` the RMS tracking error over both axes is
  below the classical PID's, or the tuned PID's for a tuned EC-PIDUNN (the authors
  report 0.0022 vs 0.0233 rad).
* ``no_training`` (untrained modes only): over all seeds, no run of the seed
  scenarios diverges and in at least :data:`SEED_SUCCESS_FRACTION` of the seeds every
  loop of both step scenarios settles.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ecpid.errors import ConfigError

# ------------------------------------------------------------------ what runs where

#: Plants compared, in report order, and the override selecting each.
PLANTS: tuple[str, ...] = ("ideal", "mujoco")
PLANT_LABELS = {"ideal": "ideal twin", "mujoco": "MuJoCo"}
PLANT_PHRASES = {"ideal": "on the ideal twin", "mujoco": "under MuJoCo"}
#: The paper's car experiment (Table 2).
TABLE_SCENARIO = "ackermann_paper"
#: A Table-2-style step the MuJoCo car's tyres can follow (shown beside Table 2).
CAR_STEP_SCENARIO = "ackermann_step"
PAN_TILT_SCENARIO = "pan_tilt_paper"
PAN_TILT_DISTURBED = "pan_tilt_disturbed"
PAN_TILT_STEP = "pan_tilt_step"
#: Scenarios run directly (traces kept for figures), in report order.
DIRECT_SCENARIOS = (TABLE_SCENARIO, CAR_STEP_SCENARIO, PAN_TILT_SCENARIO, PAN_TILT_DISTURBED,
                    PAN_TILT_STEP)
#: Table 2 uses this segment of each loop: the first with a non-zero step.
TABLE_SEGMENT = 0
#: The paper's classical PID (textbook: no anti-windup, derivative on error).
BASELINE = "pid"
#: A tuned EC-PIDUNN is compared with the PID tuned the same way, where the scenario has it.
TUNED_BASELINES = {"ecpidunn_tuned": "pid_tuned"}
#: The untrained EC-PIDUNN modes whose seeds and options are swept.
UNTRAINED = ("ecpidunn", "ecpidunn_ref")
#: Seed robustness: the paper's two experiments and the two step scenarios.
SEED_SCENARIOS = (TABLE_SCENARIO, CAR_STEP_SCENARIO, PAN_TILT_STEP, PAN_TILT_DISTURBED)
STEP_SCENARIOS = (CAR_STEP_SCENARIO, PAN_TILT_STEP)
#: tau x rho0 sensitivity: the pan-tilt step (see the report for why).
SENSITIVITY_SCENARIO = PAN_TILT_STEP
#: Robustness scenarios: sensor noise std per loop at level 1, and the scenario whose
#: disturbances (scaled by the level) are added.
ROBUSTNESS = {
    PAN_TILT_SCENARIO: ({"pan": 1e-3, "tilt": 1e-3}, PAN_TILT_DISTURBED),  # rad
    CAR_STEP_SCENARIO: ({"speed": 0.1, "yaw": 2e-3}, "ackermann_paper_disturbed"),  # m/s, rad
}

# ------------------------------------------------------------------ verdict thresholds

#: Largest overshoot (%) that the paper's "0 %" rounds from.
ZERO_OVERSHOOT_PCT = 0.5
#: Largest overshoot (%) of a "nearly critically damped" step response.
NEAR_CRITICAL_OVERSHOOT_PCT = 5.0
#: Fraction of seeds that must give a working (settling) controller.
SEED_SUCCESS_FRACTION = 0.95

#: The paper's Table 2 (units not stated; seconds assumed), by loop.
PAPER_TABLE2 = {
    "Classical PID": {"yaw": {"rise_time": 9.8, "settling_time": 14.5, "overshoot_pct": 66.0},
                      "speed": {"rise_time": 6.71, "settling_time": 5.6, "overshoot_pct": 19.4}},
    "EC-PIDUNN": {"yaw": {"rise_time": 9.65, "settling_time": 1.9, "overshoot_pct": 0.0},
                  "speed": {"rise_time": 6.65, "settling_time": 3.7, "overshoot_pct": 0.0}},
}
#: The authors' reported RMS tracking error with disturbance (rad).
PAPER_PAN_TILT_RMS = {"Classical PID": 0.0233, "EC-PIDUNN": 0.0022}

STEP_KEYS = ("rise_time", "settling_time", "overshoot_pct")


# ------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class Settings:
    """What ``ecpid reproduce`` runs; :func:`make_settings` gives the defaults."""

    out: Path
    seeds: int
    jobs: int | None
    backend: str
    quick: bool
    tau_values: tuple[float, ...]
    rho0_scales: tuple[float, ...]
    levels: tuple[float, ...]  # noise and disturbance levels (multiples of level 1)

    def command(self) -> str:
        """The command line that reproduces this report."""
        parts = ["ecpid reproduce"] + ([] if self.out == Path(DEFAULT_OUT) else [f"--out {self.out}"])
        if self.quick:
            parts.append("--quick")
        if self.seeds != (QUICK_SEEDS if self.quick else DEFAULT_SEEDS):
            parts.append(f"--seeds {self.seeds}")
        if self.backend != "local":
            parts.append(f"--backend {self.backend}")
        return " ".join(parts)


DEFAULT_SEEDS = 100
QUICK_SEEDS = 3
DEFAULT_OUT = "runs/reproduce"


def make_settings(*, out: str | Path = DEFAULT_OUT, seeds: int | None = None,
                  jobs: int | None = None, backend: str = "local", quick: bool = False) -> Settings:
    """Defaults (full) or the reduced ``--quick`` set: 3 seeds, 2 x 2 grid, 2 levels."""
    if seeds is None:
        seeds = QUICK_SEEDS if quick else DEFAULT_SEEDS
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"must be a positive integer (got {seeds!r})", key="--seeds")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ConfigError(f"must be a positive integer (got {jobs!r})", key="--jobs")
    from ecpid.sweep_backends import BACKENDS, import_ray

    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend '{backend}'; allowed: {', '.join(BACKENDS)}", key="--backend")
    if backend == "ray":
        import_ray()  # a missing extra is reported before any work
    if quick:
        return Settings(Path(out), seeds, jobs, backend, True, (0.5, 2.0), (0.3, 3.0), (0.0, 3.0))
    return Settings(Path(out), seeds, jobs, backend, False, (0.25, 0.5, 1.0, 2.0, 4.0),
                    (0.1, 0.3, 1.0, 3.0, 10.0), (0.0, 1.0, 3.0, 10.0))


# ---------------------------------------------------------------------- small helpers


def plant_overrides(plant: str) -> list[str]:
    """The ``--set`` overrides that select ``plant`` (``ideal`` or ``mujoco``).

    The ideal twin's integrator needs no pinning: the validated scenario carries the
    resolved order, so a stored sweep run (hashed on it) never stands for another one."""
    return [f'plant="{plant}"']


def finite(value) -> bool:
    return value is not None and math.isfinite(value)


def combined_rms(pan: float | None, tilt: float | None) -> float | None:
    """Pan-tilt pointing error: ``metrics.combined_rms`` of the two axes; None if missing."""
    from ecpid.metrics import combined_rms as pointing_rms  # numpy: not at CLI start-up

    if not (finite(pan) and finite(tilt)):
        return None
    return pointing_rms(pan, tilt)


def _nan(value) -> float:
    """A stored metric: JSON null (never rose or settled) becomes NaN."""
    return math.nan if value is None else float(value)


# ------------------------------------------------------------------------ evidence


@dataclass
class Record:
    """One controller's run of one scenario on one plant, reduced to its numbers.

    ``metrics[loop]`` holds the step metrics of the Table 2 segment (NaN: never rose
    or settled; absent keys when the loop has no step) and the whole-run tracking
    metrics; empty when the run diverged.
    """

    scenario: str
    plant: str
    controller: str
    seed: int
    diverged: bool
    diverged_at: float | None
    reason: str | None
    metrics: dict[str, dict[str, float]]
    error: str | None = None
    values: dict[str, Any] = field(default_factory=dict)  # swept values

    def get(self, loop: str, metric: str) -> float | None:
        """The metric, None when the run diverged, failed or the loop has no step."""
        return self.metrics.get(loop, {}).get(metric)


def record_from_document(scenario: str, plant: str, controller: str, document: dict,
                         values: dict | None = None) -> Record:
    """A :class:`Record` from a ``results.json`` document (a sweep's stored run)."""
    if document.get("error") is not None or document.get("results") is None:
        return Record(scenario, plant, controller, int(document.get("seed", -1)), False, None, None,
                      {}, error=document.get("error") or "no result", values=dict(values or {}))
    results = document["results"]
    run = results["controllers"][controller]
    metrics: dict[str, dict[str, float]] = {}
    if not run["diverged"]:
        for loop, loop_metrics in run["loops"].items():
            entry = {m: _nan(v) for m, v in loop_metrics.items() if m not in STEP_KEYS}
            segments = run["segments"].get(loop) or []
            if len(segments) > TABLE_SEGMENT:
                entry.update({m: _nan(segments[TABLE_SEGMENT].get(m)) for m in STEP_KEYS})
            metrics[loop] = entry
    return Record(scenario, plant, controller, int(results["seed"]), bool(run["diverged"]),
                  run["diverged_at"], run["reason"], metrics, values=dict(values or {}))


def record_from_run(scenario: str, plant: str, result, controller: str) -> Record:
    """A :class:`Record` of one controller of an in-memory ``ScenarioResult``."""
    from ecpid.results import results_dict

    return record_from_document(scenario, plant, controller,
                                {"error": None, "results": results_dict(result)})


@dataclass
class Sweep:
    """A finished sweep: its records (table order), folder and run counts."""

    name: str
    scenario: str
    records: list[Record]
    folder: Path
    computed: int
    cached: int
    failed: int


@dataclass
class Verdict:
    """One claim for one controller: per-plant outcome (True/False/None: not run),
    the evidence per plant, the combined verdict and the figure that shows it."""

    claim: str
    statement: str
    controller: str
    outcomes: dict[str, bool | None]
    evidence: dict[str, str]
    verdict: str
    figure: str


@dataclass
class Reproduction:
    """Everything the report is written from."""

    settings: Settings
    plants: dict[str, str | None]  # plant -> None if available, else why not
    controllers: list[str]  # every controller of the direct scenarios, in order
    runs: dict[tuple[str, str], Any]  # (scenario, plant) -> ScenarioResult
    records: dict[tuple[str, str, str], Record]  # (scenario, plant, controller)
    paths: dict[tuple[str, str], Any]  # (plant, controller) -> (x, y) arrays of the car
    seeds: dict[str, Sweep] = field(default_factory=dict)
    sensitivity: dict[str, Sweep] = field(default_factory=dict)  # by controller
    robustness: dict[str, Sweep] = field(default_factory=dict)  # by scenario
    verdicts: list[Verdict] = field(default_factory=list)
    wall_time_s: float = 0.0

    @property
    def available(self) -> list[str]:
        return [p for p in PLANTS if self.plants.get(p) is None]

    def record(self, scenario: str, plant: str, controller: str) -> Record | None:
        return self.records.get((scenario, plant, controller))

    def kind(self, controller: str) -> str:
        """The controller's kind ("pid", "ecpidunn") in the scenarios that have it."""
        for result in self.runs.values():
            entry = result.scenario.controllers.get(controller)
            if entry is not None:
                return entry.kind
        return ""


# ------------------------------------------------------------------------- running


def plant_availability() -> dict[str, str | None]:
    """Per plant: None if every direct scenario loads with it, else the reason."""
    from ecpid.scenario import load_scenario

    status: dict[str, str | None] = {}
    for plant in PLANTS:
        try:
            for name in DIRECT_SCENARIOS:
                load_scenario(name, plant_overrides(plant))
            status[plant] = None
        except ConfigError as error:
            status[plant] = str(error)
    return status


def car_paths(result) -> dict[str, tuple[Any, Any]]:
    """Per controller, the car's (x, y) path (m) from the run's frames (runs without none)."""
    from ecpid import models as _models

    if result.scenario.plant == "ideal":
        index = 0  # the ideal car's qpos is (x, y, heading, steer, distance): models/ideal.py
    else:  # the chassis free joint's position is the rear-axle centre: models/ackermann.py
        model = _models.build_model(result.scenario.model, result.model_params,
                                    timestep=result.scenario.physics.timestep)
        index = int(model.joint("chassis_free").qposadr[0])
    paths = {}
    for name, run in result.runs.items():
        frames = run.frames
        if frames is not None and frames.count:
            qpos = frames.qpos[: frames.count]
            paths[name] = (qpos[:, index].copy(), qpos[:, index + 1].copy())
    return paths


def run_direct(name: str, plant: str, progress=None):
    """Run every controller of scenario ``name`` on ``plant`` in memory; frames for cars."""
    from ecpid.runner import run_scenario
    from ecpid.scenario import load_scenario

    scenario = load_scenario(name, plant_overrides(plant))
    frame_rate = 10.0 if scenario.model == "ackermann_car" else None  # Hz: path figure
    return run_scenario(scenario, progress=progress, frame_rate=frame_rate)


def run_sweep_records(settings: Settings, scenario: str, name: str, plants: list[str], *,
                      grid: dict[str, list[str]] | None = None, seeds: list[int] | None = None,
                      controllers: list[str] | None = None) -> Sweep:
    """One stored sweep per plant (``DIR/sweeps/<name>-<plant>``) over ``grid`` and
    ``seeds``, as records in plant, then table order."""
    from ecpid.sweep import run_sweep

    records: list[Record] = []
    computed = cached = failed = 0
    folder = settings.out / "sweeps"
    for plant in plants:
        result = run_sweep(scenario, grid=grid, seeds=seeds, controllers=controllers,
                           overrides=plant_overrides(plant), jobs=settings.jobs,
                           backend=settings.backend, out=folder, name=f"{name}-{plant}", progress=True)
        computed, cached, failed = computed + result.computed, cached + result.cached, failed + result.failed
        runs_dir = result.folder / "runs"
        for row in result.rows:
            values = {k: row[k] for k in grid or {}}
            if row["error"] is None:
                document = json.loads((runs_dir / f"{row['hash']}.json").read_text(encoding="utf-8"))
            else:
                document = {"error": row["error"], "results": None, "seed": row["seed"]}
            records.append(record_from_document(scenario, plant, row["controller"], document, values))
    return Sweep(name, scenario, records, folder, computed, cached, failed)


def sensitivity_grid(settings: Settings, controller: str) -> dict[str, list[str]]:
    """``controllers.<c>.tau`` x ``controllers.<c>.rho0`` (scales of the scenario's rho0)."""
    from ecpid.scenario import load_scenario, toml_value

    base = load_scenario(SENSITIVITY_SCENARIO).controllers[controller].options["rho0"]
    return {f"controllers.{controller}.tau": [toml_value(float(t)) for t in settings.tau_values],
            f"controllers.{controller}.rho0": [toml_value([s * r for r in base])
                                               for s in settings.rho0_scales]}


def robustness_levels(settings: Settings, scenario: str) -> list[tuple[str, float, str]]:
    """``(kind, level, disturbances TOML)`` for each level of sensor noise and of the
    scaled disturbances; level 0 is the scenario unchanged (``[]``) for both kinds."""
    from ecpid.scenario import load_scenario, toml_value

    noise_std, disturbed = ROBUSTNESS[scenario]
    base = [d.model_dump(mode="json") for d in load_scenario(disturbed).disturbances]
    out = []
    for level in settings.levels:
        noise = [{"type": "sensor_noise", "loop": loop, "std": std * level}
                 for loop, std in noise_std.items()] if level else []
        out.append(("noise", level, toml_value(noise)))
    for level in settings.levels:
        scaled = []
        for entry in base if level else []:
            signal = dict(entry["signal"])
            for key in ("amplitude", "offset", "magnitude", "value", "std"):
                if key in signal and isinstance(signal[key], (int, float)):
                    signal[key] = signal[key] * level
            scaled.append({**entry, "signal": signal})
        out.append(("disturbance", level, toml_value(scaled)))
    return out


def reproduce(settings: Settings) -> Reproduction:
    """Run everything; return the numbers and verdicts (write them with :mod:`ecpid.report`)."""
    from tqdm import tqdm

    started = time.perf_counter()
    plants = plant_availability()
    available = [p for p in PLANTS if plants[p] is None]
    if not available:
        raise ConfigError("no plant can run the paper's scenarios: "
                          + "; ".join(f"{p}: {why}" for p, why in plants.items()))
    stages = len(DIRECT_SCENARIOS) * len(available) + len(SEED_SCENARIOS) + len(UNTRAINED) + len(ROBUSTNESS)
    bar = tqdm(total=stages, desc="reproduce", unit="stage", file=sys.stderr, dynamic_ncols=True)
    try:
        runs, records, paths = {}, {}, {}
        controllers: list[str] = []
        for name in DIRECT_SCENARIOS:
            for plant in available:
                bar.set_postfix_str(f"{name} ({PLANT_LABELS[plant]})")
                result = run_direct(name, plant)
                runs[name, plant] = result
                for controller in result.runs:
                    if controller not in controllers:
                        controllers.append(controller)
                    records[name, plant, controller] = record_from_run(name, plant, result, controller)
                if name == TABLE_SCENARIO:
                    paths.update({(plant, c): xy for c, xy in car_paths(result).items()})
                bar.update(1)
        rep = Reproduction(settings, plants, controllers, runs, records, paths)

        seeds = list(range(settings.seeds))
        for name in SEED_SCENARIOS:
            bar.set_postfix_str(f"seeds: {name}")
            rep.seeds[name] = run_sweep_records(settings, name, f"seeds-{name}", available,
                                                seeds=seeds, controllers=list(UNTRAINED))
            bar.update(1)
        for controller in UNTRAINED:
            bar.set_postfix_str(f"sensitivity: {controller}")
            rep.sensitivity[controller] = run_sweep_records(
                settings, SENSITIVITY_SCENARIO, f"sensitivity-{controller}", available,
                grid=sensitivity_grid(settings, controller), controllers=[controller])
            bar.update(1)
        for name in ROBUSTNESS:
            bar.set_postfix_str(f"robustness: {name}")
            levels = robustness_levels(settings, name)
            rep.robustness[name] = run_sweep_records(
                settings, name, f"robustness-{name}", available,
                grid={"disturbances": list(dict.fromkeys(text for *_, text in levels))})
            bar.update(1)
    finally:
        bar.close()
    rep.verdicts = evaluate_claims(rep)
    rep.wall_time_s = time.perf_counter() - started
    return rep


# ------------------------------------------------------------------------ verdicts


def combine(outcomes: dict[str, bool | None]) -> str:
    """The verdict of a claim from its per-plant outcomes (see the module docstring)."""
    ideal, mujoco = outcomes.get("ideal"), outcomes.get("mujoco")
    if ideal is None and mujoco is None:
        return "not evaluated"
    if ideal is None:
        return ("holds" if mujoco else "does not hold") + " under MuJoCo (ideal twin not run)"
    if mujoco is None:
        return ("holds" if ideal else "does not hold") + " on the ideal twin (MuJoCo not run)"
    if ideal and mujoco:
        return "holds"
    if ideal:
        return "holds only on the ideal twin"
    if mujoco:
        return "holds only under MuJoCo"
    return "does not hold"


def fmt(value: float | None, unit: str = "", missing: str = "n/a") -> str:
    """A metric for text: 3 significant digits with its unit, or ``missing``."""
    if not finite(value):
        return missing
    text = f"{value:.3g}"
    return f"{text} {unit}".rstrip() if unit != "%" else f"{text} %"


def describe_divergence(record: Record) -> str:
    return f"diverged at {record.diverged_at:.3g} s ({record.reason})"


_NOT = {"rise_time": "never reached 90 %", "settling_time": "never settled", "overshoot_pct": "no overshoot value"}
_UNIT = {"rise_time": "s", "settling_time": "s", "overshoot_pct": "%"}


def _step_text(record: Record, loop: str, metrics=STEP_KEYS) -> str:
    parts = [f"{m.split('_')[0]} {fmt(record.get(loop, m), _UNIT[m])}" if finite(record.get(loop, m))
             else _NOT[m] for m in metrics]
    return f"{loop}: " + ", ".join(parts)


def _missing(scenario: str, *records) -> str | None:
    if any(r is None for r in records):
        return f"not a controller of {scenario}"
    return None


def baseline(rep: Reproduction, scenario: str, controller: str) -> str:
    """The PID a controller is compared with on ``scenario`` (see :data:`TUNED_BASELINES`)."""
    tuned = TUNED_BASELINES.get(controller)
    if tuned is not None and any((scenario, p, tuned) in rep.records for p in PLANTS):
        return tuned
    return BASELINE


def claim_zero_overshoot(rep: Reproduction, controller: str, plant: str) -> tuple[bool | None, str]:
    record = rep.record(TABLE_SCENARIO, plant, controller)
    if _missing(TABLE_SCENARIO, record):
        return None, _missing(TABLE_SCENARIO, record)
    if record.diverged:
        return False, describe_divergence(record)
    ok = all(finite(record.get(loop, "rise_time")) and record.get(loop, "overshoot_pct") <= ZERO_OVERSHOOT_PCT
             for loop in ("speed", "yaw"))
    return ok, "; ".join(_step_text(record, loop, ("overshoot_pct", "rise_time")) for loop in ("speed", "yaw"))


def claim_faster_settling(rep: Reproduction, controller: str, plant: str) -> tuple[bool | None, str]:
    base_name = baseline(rep, TABLE_SCENARIO, controller)
    record = rep.record(TABLE_SCENARIO, plant, controller)
    base = rep.record(TABLE_SCENARIO, plant, base_name)
    if _missing(TABLE_SCENARIO, record, base):
        return None, _missing(TABLE_SCENARIO, record, base)
    if record.diverged:
        return False, describe_divergence(record)
    ok, parts = True, []
    for loop in ("speed", "yaw"):
        mine = record.get(loop, "settling_time")
        theirs = None if base.diverged else base.get(loop, "settling_time")
        ok &= finite(mine) and (not finite(theirs) or mine < theirs)
        parts.append(f"{loop}: {fmt(mine, 's', 'never settled')} vs {base_name} "
                     f"{'diverged' if base.diverged else fmt(theirs, 's', 'never settled')}")
    return ok, "; ".join(parts)


def claim_critically_damped(rep: Reproduction, controller: str, plant: str) -> tuple[bool | None, str]:
    record = rep.record(PAN_TILT_STEP, plant, controller)
    if _missing(PAN_TILT_STEP, record):
        return None, _missing(PAN_TILT_STEP, record)
    if record.diverged:
        return False, describe_divergence(record)
    ok = all(finite(record.get(loop, "rise_time"))
             and record.get(loop, "overshoot_pct") <= NEAR_CRITICAL_OVERSHOOT_PCT
             and finite(record.get(loop, "settling_time")) for loop in ("pan", "tilt"))
    return ok, "; ".join(_step_text(record, loop, ("overshoot_pct", "settling_time")) for loop in ("pan", "tilt"))


def pan_tilt_rms(record: Record | None) -> float | None:
    if record is None or record.diverged or record.error:
        return None
    return combined_rms(record.get("pan", "rms_error"), record.get("tilt", "rms_error"))


def claim_lower_rms(rep: Reproduction, controller: str, plant: str) -> tuple[bool | None, str]:
    base_name = baseline(rep, PAN_TILT_DISTURBED, controller)
    record = rep.record(PAN_TILT_DISTURBED, plant, controller)
    base = rep.record(PAN_TILT_DISTURBED, plant, base_name)
    if _missing(PAN_TILT_DISTURBED, record, base):
        return None, _missing(PAN_TILT_DISTURBED, record, base)
    if record.diverged:
        return False, describe_divergence(record)
    mine, theirs = pan_tilt_rms(record), pan_tilt_rms(base)
    ok = finite(mine) and (not finite(theirs) or mine < theirs)
    return ok, (f"RMS {fmt(mine, 'rad')} vs {base_name} {fmt(theirs, 'rad', 'diverged')} "
                f"(authors: 0.0022 vs 0.0233 rad)")


def claim_no_training(rep: Reproduction, controller: str, plant: str) -> tuple[bool | None, str]:
    if controller not in UNTRAINED:
        return None, "not swept over seeds"
    mine = [r for sweep in rep.seeds.values() for r in sweep.records
            if r.controller == controller and r.plant == plant and r.error is None]
    if not mine:
        return None, "no seed runs"
    diverged = sum(r.diverged for r in mine)
    seeds = sorted({r.seed for r in mine})
    works = 0
    for seed in seeds:
        step_runs = [r for r in mine if r.seed == seed and r.scenario in STEP_SCENARIOS]
        works += len(step_runs) == len(STEP_SCENARIOS) and all(
            not r.diverged and all(finite(m.get("settling_time")) for m in r.metrics.values())
            for r in step_runs)
    fraction = works / len(seeds)
    ok = diverged == 0 and fraction >= SEED_SUCCESS_FRACTION
    return ok, (f"{diverged} of {len(mine)} seed runs diverged; every step loop settled in "
                f"{works} of {len(seeds)} seeds ({100 * fraction:.0f} %)")


@dataclass(frozen=True)
class Claim:
    key: str
    statement: str  # the paper's claim, with where it is made
    rule: str  # how it is decided (short)
    figure: str  # the figure file that shows it
    evaluate: Callable[[Reproduction, str, str], tuple[bool | None, str]]


CLAIMS: tuple[Claim, ...] = (
    Claim("zero_overshoot", "0 % overshoot on both car loops (Sec. 4.3.1, Table 2)",
          f"both loops of {TABLE_SCENARIO} rise to 90 % and overshoot <= {ZERO_OVERSHOOT_PCT:g} %",
          "car_steps.png", claim_zero_overshoot),
    Claim("faster_settling", "settles faster than classical PID on both car loops (Table 2)",
          f"settling time of both loops of {TABLE_SCENARIO} exists and is below the PID's "
          "(`pid`; `pid_tuned` for `ecpidunn_tuned`)",
          "car_steps.png", claim_faster_settling),
    Claim("critically_damped", "nearly critically damped pan-tilt response (Sec. 4.3.2, Conclusion)",
          f"both axes of {PAN_TILT_STEP} rise, overshoot <= {NEAR_CRITICAL_OVERSHOOT_PCT:g} % and settle",
          "pan_tilt_step.png", claim_critically_damped),
    Claim("lower_rms", "lower pan-tilt tracking error than classical PID with disturbance "
                       "(0.0022 vs 0.0233 rad)",
          f"RMS over both axes of {PAN_TILT_DISTURBED} below the PID's "
          "(`pid`; `pid_tuned` for `ecpidunn_tuned`)",
          "pan_tilt_error.png", claim_lower_rms),
    Claim("no_training", "no training needed: the untrained random-weight network works (Abstract)",
          f"no seed run diverges and every loop of both step scenarios settles in "
          f">= {100 * SEED_SUCCESS_FRACTION:g} % of seeds",
          "seeds_ackermann_step.png, seeds_pan_tilt_step.png", claim_no_training),
)


def evaluate_claims(rep: Reproduction) -> list[Verdict]:
    """Every claim for every EC-PIDUNN controller (untrained modes and any tuned one)."""
    verdicts = []
    targets = [c for c in rep.controllers if rep.kind(c) == "ecpidunn"]
    for claim in CLAIMS:
        for controller in targets:
            outcomes, evidence = {}, {}
            for plant in PLANTS:
                if plant not in rep.available:
                    outcomes[plant], evidence[plant] = None, "not run"
                    continue
                outcomes[plant], evidence[plant] = claim.evaluate(rep, controller, plant)
            if all(v is None for v in outcomes.values()):
                continue  # the claim does not apply to this controller
            verdicts.append(Verdict(claim.key, claim.statement, controller, outcomes, evidence,
                                    combine(outcomes), claim.figure))
    return verdicts


# ----------------------------------------------------------------------------- CLI


def cmd_reproduce(args) -> int:
    from ecpid.report import write_report

    settings = make_settings(out=args.out, seeds=args.seeds, jobs=args.jobs, backend=args.backend,
                             quick=args.quick)
    try:
        rep = reproduce(settings)
    except KeyboardInterrupt:
        print("ecpid: reproduce interrupted; finished sweep runs are stored, run the same command "
              "again to complete it", file=sys.stderr)
        return 130
    path = write_report(rep)
    print(f"report: {path} ({rep.wall_time_s:.0f} s)")
    for verdict in rep.verdicts:
        print(f"  {verdict.controller}: {verdict.statement}: {verdict.verdict}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``reproduce`` subcommand to the ``ecpid`` parser."""
    from ecpid.sweep_backends import BACKENDS

    p = subparsers.add_parser(
        "reproduce", help="run the paper's experiments on the ideal twin and MuJoCo; write a report",
        description="Run Table 2, the pan-tilt RMS, seed robustness, tau/rho0 sensitivity and "
                    "noise robustness on the ideal twin and under MuJoCo, and write DIR/report.md "
                    "with figures and verdicts. Sweeps are stored: running it again resumes.")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--seeds", type=int, metavar="N",
                   help=f"seeds of the robustness sweep (default: {DEFAULT_SEEDS}, --quick: {QUICK_SEEDS})")
    p.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default: all cores)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local process pool (default) or ray")
    p.add_argument("--quick", action="store_true",
                   help="reduced version: few seeds, 2 x 2 grid, 2 noise levels")
    p.set_defaults(handler=cmd_reproduce)
    return p


__all__ = ["CLAIMS", "Claim", "Record", "Reproduction", "Settings", "Sweep", "Verdict", "add_parser",
           "combine", "combined_rms", "evaluate_claims", "make_settings", "plant_overrides",
           "reproduce", "robustness_levels", "run_direct", "sensitivity_grid"]
