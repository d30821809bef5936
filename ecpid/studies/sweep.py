"""Parameter sweeps: many normal scenario runs, in parallel, resumable, in one table.

:func:`sweep` runs the cartesian product of grid values (scenario key paths) and seeds;
each point is loaded like ``load_scenario`` with the point's values as overrides and
validated before anything runs. Each finished run is stored at once under
``<out>/<name>/runs/<hash>.json``, keyed by its full resolved configuration, so running
the same sweep again computes only what is missing (:class:`SweepResult` describes the
files and the table). The configuration of a run with no random parts
(``experiment.runner.random_parts``) leaves out the seed: its seeds share one run.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ecpid.analysis.metrics import METRICS
from ecpid.analysis.summary import format_summary, summarize_points
from ecpid.checks import check_positive_int, check_seeds
from ecpid.controllers.imports import modules_beside
from ecpid.controllers.registry import kind_source, option_sources
from ecpid.errors import ConfigError, Interrupted, checked, one_of
from ecpid.files import output_folder, write_json, write_parquet
from ecpid.plants.mjcf import model_files
from ecpid.resources import __version__, mujoco_version, source_digest
from ecpid.sim.loading import check_list, override_texts, scenario_name, toml_value
from ecpid.sim.results import ControllerRun, ScenarioResult
from ecpid.experiment.runner import random_parts, run_batch, run_scenario, select_controllers, with_seed
from ecpid.sim.scenario import load_scenario
from ecpid.studies.backends import BACKENDS, Lost, default_jobs, import_ray, open_backend
from ecpid.text import progress_bar

TABLE_NAME = "results.parquet"
#: What a sweep folder's table is of: the scenario, grid, seeds, controllers, overrides
#: and overlays of the sweep that wrote it (another sweep is refused there without force).
DEFINITION_NAME = "sweep.json"
_HASH_DIGITS = 16


# ---------------------------------------------------------------------- planning


@dataclass(frozen=True)
class Task:
    """One run: one controller of one validated sweep point; ``record_dir`` is where
    its files go (None: in memory)."""

    index: int
    key: str
    values: tuple[tuple[str, Any], ...]
    seed: int
    controller: str
    scenario: Any
    config: dict = field(repr=False)
    record_dir: str | None = None


def run_config(scenario, controller: str) -> dict:
    """The full resolved configuration of one run: what its hash is taken of."""
    return run_configs(scenario, [controller])[controller]


def run_configs(scenario, controllers: Sequence[str]) -> dict[str, dict]:
    """:func:`run_config` of each of ``controllers`` on ``scenario`` (dumped once: about
    1 ms a dump, and a sweep has a run per controller and seed)."""
    dump = scenario.model_dump(mode="json")
    return {controller: _run_config(scenario, dump, controller) for controller in controllers}


def _run_config(scenario, dump: dict, controller: str) -> dict:
    # A run of one controller reads no other controller's entry (but the one that drives
    # the rest of its loops): leaving the others out lets a sweep over one controller's
    # options compute the other controllers once.
    used = dict.fromkeys(entry for entry, _ in scenario.drivers(controller).values())
    dump = {**dump, "controllers": {name: dump["controllers"][name] for name in (controller, *used)}}
    # A run with no random parts is the same at every seed: without its seed the seeds of
    # a sweep share one configuration, so one run (and one stored document) serves them.
    if not random_parts(scenario, controller):
        del dump["seed"]
    # The versions, and the package's source and shipped models: an edited plant or
    # controller is never served a stale stored run.
    config = {"scenario": dump, "controllers": [controller], "ecpid_version": __version__,
              "mujoco_version": mujoco_version(), "source": source_digest()}
    # A user's model or controller file can change under the same scenario: its content
    # is part of the configuration, so an edited file is never served a stale result.
    files = {}
    if scenario.model_ref != scenario.model:  # with what it includes and names (meshes, ...)
        model, *parts = model_files(scenario.model_ref)
        files["model"] = model
        files.update((f"model:{part}", part) for part in parts)
    for name in used:
        entry = scenario.controllers[name]
        source = kind_source(entry.kind, scenario.folder)
        suffix = "" if name == controller else f":{name}"
        if source is not None:  # with the helpers it imported from its folder
            files["controller" + suffix] = source
            files.update((f"controller{suffix}:{helper}", helper) for helper in modules_beside(source))
        files.update({key + suffix: path for key, path in  # a policy's file
                      option_sources(entry.kind, entry.options, scenario.folder).items()})
    if files:
        config["files"] = {k: hashlib.sha256(p.read_bytes()).hexdigest() for k, p in files.items()}
    return config


@contextlib.contextmanager
def counting_stored(folder: Path) -> Iterator[None]:
    """Around sweeps made one after another into ``folder`` (an audit's, a reproduction's):
    a Ctrl-C in one says how many runs all of them have stored, then what that one has."""
    try:
        yield
    except Interrupted as stop:
        stored = sum(1 for _ in Path(folder).glob("*/runs/*.json"))
        raise Interrupted(f"{stored} runs are stored in {folder}; of the sweep in flight, {stop.saved}") from None


def run_hash(config: dict) -> str:
    """First 16 hex digits of the SHA-256 of ``config`` as canonical JSON."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:_HASH_DIGITS]


def load_point(request: tuple) -> tuple:
    """Load one sweep point (in a worker, or here): ``request`` is ``(scenario,
    overrides, overlays, controllers)``. Returns ``(scenario, controllers)`` or
    ``(None, (message, source, key, argument))``, plain fields any process can send."""
    name, overrides, overlays, controllers = request
    try:
        loaded = load_scenario(name, overrides, overlays=overlays)
        return loaded, select_controllers(loaded, controllers)
    except ConfigError as error:
        return None, (error.message, error.source, error.key, error.argument)


def plan_sweep(
    scenario: str | Path,
    *,
    grid: Mapping[str, Sequence[Any]] | None = None,
    seeds: Sequence[int] | None = None,
    controllers: Sequence[str] | None = None,
    overrides: Mapping[str, Any] | Sequence[str] | None = None,
    overlays: Sequence[str | Path] | None = None,
    progress: bool = False,
    mapper=map,
) -> list[Task]:
    """Load and validate every point of the sweep; return its runs in table order.

    ``grid`` maps key paths to lists of values (Python values, written as TOML
    overrides after ``overrides``); ``seeds=None`` keeps the scenario's seed.
    ``mapper(load_point, requests)`` does the loading (``map`` or a backend's parallel
    map). Raises ConfigError, naming the point, for the first point that does not validate.
    """
    scenario = scenario_name(scenario)
    if grid is not None and not isinstance(grid, Mapping):
        raise ConfigError(f"must be a mapping of key paths to lists of values (got {type(grid).__name__})",
                          argument="grid")
    for key, values in (grid or {}).items():
        check_list("grid", values, f"values of {key}")
    if isinstance(seeds, int) and not isinstance(seeds, bool):  # a count, as tune and audit take
        raise ConfigError(f"must be a list of seeds (got {seeds}: range({seeds}) for seeds 0..{seeds - 1}, "
                          f"[{seeds}] for that seed)", argument="seeds")
    if seeds is not None:
        check_list("seeds", seeds, "seeds")  # one string, a bool (an int too), a float
        seeds = checked("seeds", check_seeds, seeds)
    if controllers is not None:
        check_list("controllers", controllers, "controller names")
    grid = {k: list(v) for k, v in (grid or {}).items()}
    base = override_texts(overrides)
    if seeds is not None and "seed" in grid:
        raise ConfigError("'seed' is both swept by the grid and given as seeds; use one",
                          argument="grid")
    if seeds is not None and any(o.split("=", 1)[0].strip() == "seed" for o in base):
        raise ConfigError("a seed is given both as an override and as seeds; use one", argument="seeds")
    if seeds is not None and not len(seeds):
        raise ConfigError("no seeds to run", argument="seeds")
    for key, values in grid.items():
        if not values:
            raise ConfigError(f"{key}: no values to sweep", argument="grid")
    keys = list(grid)
    seed_list = list(seeds) if seeds is not None else [None]
    points = []  # (point overrides, swept values)
    for point in itertools.product(*(range(len(grid[k])) for k in keys)):
        point_overrides = [f"{k}={toml_value(grid[k][i])}" for k, i in zip(keys, point)]
        points.append((point_overrides, tuple((k, grid[k][i]) for k, i in zip(keys, point) if k != "seed")))
    # A point is validated once: what validation checks does not depend on the seed, and
    # each seed is then the point with its seed set as ``--seed`` sets it.
    requests = [(str(scenario), [*base, *point_overrides], list(overlays or []),
                 None if controllers is None else list(controllers)) for point_overrides, _ in points]

    bar = progress_bar(len(points), "validating", unit="point", delay=0.5, enabled=progress)
    tasks: list[Task] = []
    try:
        for (point_overrides, values), (loaded, names) in zip(points, mapper(load_point, requests)):
            if loaded is None:
                message, source, key, argument = names
                where = " ".join(point_overrides)
                raise ConfigError(f"{message} (sweep point {where})" if where else message,
                                  source=source, key=key, argument=argument)
            for seed in seed_list:
                seeded = loaded if seed is None else with_seed(loaded, seed)
                for name, config in run_configs(seeded, names).items():
                    tasks.append(Task(len(tasks), run_hash(config), values, seeded.seed, name, seeded, config))
            bar.update(1)
    finally:
        bar.close()
    return tasks


# ----------------------------------------------------------------------- running


def run_task(task: Task) -> dict:
    """Run one task with its recording (in a worker) and return its stored document; an
    exception from the run becomes the document's ``error`` and the sweep goes on."""
    document = _document(task, None)
    try:
        result = run_scenario(task.scenario, [task.controller], out=task.record_dir, overwrite=True,
                              recording=task.record_dir is not None or None)
    except Exception as error:  # a failed run is a result of the sweep, not its end
        document["error"] = f"{type(error).__name__}: {error}"
        return document
    if result.interrupted:  # only in-process (jobs=1): workers ignore SIGINT
        raise KeyboardInterrupt
    document["results"] = result.to_dict()
    return document


def run_tasks(tasks: tuple[Task, ...]) -> list[dict]:
    """Run tasks of one control grid in lockstep (``experiment.runner.run_batch``, in a
    worker) and return their stored documents; a run whose setup raised gets its
    ``error``, the others their results."""
    documents = [_document(task, None) for task in tasks]
    try:
        results = run_batch([(task.scenario, task.controller) for task in tasks])
    except Exception as error:  # the batch itself failed: every run of it did
        for document in documents:
            document["error"] = f"{type(error).__name__}: {error}"
        return documents
    for document, result in zip(documents, results):
        if isinstance(result, Exception):
            document["error"] = f"{type(result).__name__}: {result}"
        else:
            document["results"] = result.to_dict()
    return documents


#: The most runs one batch advances in lockstep: enough to spread the loop's fixed cost
#: per step thin, few enough that a Ctrl-C loses little and workers share the work;
#: and the most memory a batch's traces may take (bytes, estimated).
BATCH_SIZE = 128
BATCH_MEMORY = 512 * 2**20


def batches(tasks: Sequence[Task], jobs: int) -> list[tuple[Task, ...]]:
    """The tasks as lockstep batches: runs of one control grid and loops together (a
    task with a recording alone), each batch at most :data:`BATCH_SIZE` runs and
    :data:`BATCH_MEMORY` of traces, the work split so that each of ``jobs`` workers gets
    a share."""
    groups: dict = {}
    for task in tasks:
        s = task.scenario
        key = (task.index,) if task.record_dir is not None else (
            s.n_control_steps, s.physics.control_period, s.control_substeps, tuple(s.loops))
        groups.setdefault(key, []).append(task)
    out = []
    for group in groups.values():
        s = group[0].scenario
        per_run = 8 * s.n_control_steps * len(s.loops) * 16  # five series and a few internals per loop
        size = max(1, min(BATCH_SIZE, BATCH_MEMORY // per_run, -(-len(group) // jobs)))
        out += [tuple(group[i:i + size]) for i in range(0, len(group), size)]
    return out


def _document(task: Task, error: str | None) -> dict:
    """A run's stored document (without results yet); one without results is never stored."""
    return {"hash": task.key, "seed": task.seed, "controller": task.controller,
            "config": task.config, "error": error, "results": None}


def _stored(task: Task, runs_dir: Path) -> dict | None:
    """The stored document of ``task`` if it is complete and of the same configuration."""
    path = runs_dir / f"{task.key}.json"
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if document.get("config") != task.config:  # a hash collision must not reuse a stale run
        return None
    if task.record_dir is not None and not (Path(task.record_dir) / task.scenario.name
                                            / "recording.rrd").is_file():
        return None
    return document


def _run(batch: tuple[Task, ...]) -> list[dict]:
    """A batch's documents: a task with a recording through the runner with its files,
    the others in lockstep (a module-level function: workers import it by name)."""
    if len(batch) == 1 and batch[0].record_dir is not None:
        return [run_task(batch[0])]
    return run_tasks(batch)


# ------------------------------------------------------------------------ results


@dataclass
class SweepRun:
    """One row of the sweep: one controller of one grid point and seed.

    ``result`` is the run as the store holds it (``ScenarioResult.from_dict``: metrics,
    no traces), None when it raised (``error``) or was not run.
    """

    values: dict[str, Any]
    seed: int
    controller: str
    hash: str
    result: ScenarioResult | None
    error: str | None

    @property
    def run(self) -> ControllerRun | None:
        return None if self.result is None else self.result.runs[self.controller]


def table_rows(runs: Sequence[SweepRun], loops: Sequence[str]) -> list[dict]:
    """The table's rows: swept values, ``seed``, ``controller``, ``<loop>.<metric>`` for
    every metric of every loop (None where it does not exist), ``diverged``,
    ``diverged_at``, ``reason``, ``error``, ``hash``."""
    rows = []
    for sweep_run in runs:
        run = sweep_run.run
        row: dict[str, Any] = dict(sweep_run.values)
        row["seed"] = sweep_run.seed
        row["controller"] = sweep_run.controller
        for loop in loops:
            metrics = run.metrics.get(loop, {}) if run is not None else {}
            for metric in METRICS:
                value = metrics.get(metric)
                row[f"{loop}.{metric}"] = None if value is None or value != value else float(value)
        row["diverged"] = run.diverged if run is not None else None
        row["diverged_at"] = run.diverged_at if run is not None else None
        row["reason"] = run.reason if run is not None else None
        row["error"] = sweep_run.error
        row["hash"] = sweep_run.hash
        rows.append(row)
    return rows


def write_table(rows: list[dict], path: Path, swept: Sequence[str]) -> None:
    """Write the rows as Parquet, atomically, with fixed column types."""
    import pyarrow as pa  # Parquet only when a table is written

    columns = list(rows[0]) if rows else []
    arrays = {}
    for name in columns:
        values = [row[name] for row in rows]
        if name in swept:
            try:
                arrays[name] = pa.array(values)
            except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: keep the text
                arrays[name] = pa.array([json.dumps(v) if not isinstance(v, str) else v for v in values])
        elif name == "seed":
            arrays[name] = pa.array(values, pa.int64())
        elif name == "diverged":
            arrays[name] = pa.array(values, pa.bool_())
        elif name in ("controller", "reason", "error", "hash"):
            arrays[name] = pa.array(values, pa.string())
        else:
            arrays[name] = pa.array(values, pa.float64())
    write_parquet(path, pa.table(arrays))


@dataclass
class SweepResult:
    """What a sweep produced, in ``folder`` (``<out>/<name>``).

    ``runs`` and ``rows`` are in table order (grid, first key slowest; seed; controller).
    Files: ``runs/<hash>.json`` per finished run (``{"hash", "seed", "controller",
    "config", "error", "results"}``, ``results`` its ``results.json`` document,
    ``config`` what the hash is taken of: the validated scenario with the other
    controllers left out, the controller, the ecpid and MuJoCo versions); with
    ``record``, ``runs/<hash>/<scenario>/{results.json,recording.rrd}``; and ``table``,
    ``results.parquet`` (the rows; swept columns hold the values, as JSON text if a
    column mixes kinds). Counts are of runs (distinct configurations; rows of equal
    configuration share one run).
    """

    folder: Path
    table: Path
    runs: list[SweepRun]
    rows: list[dict]
    summary: list[dict]  # analysis.summary.summarize_points: per grid point and controller
    computed: int  # runs simulated and stored by this call
    cached: int  # runs found stored
    failed: int  # runs that raised (not stored)
    lost: int  # runs whose worker was lost (not stored)
    units: dict[str, str] = field(default_factory=dict)  # loop -> unit of its measured signal
    stepped: list[str] = field(default_factory=list)  # loops with a setpoint step in some run

    def format_summary(self) -> str:
        """The printed summary (``analysis.summary.format_summary``) with the loops' units."""
        return format_summary(self.summary, units=self.units, stepped=self.stepped)


def claim_folder(folder: Path, definition: dict, *, force: bool) -> None:
    """Write ``definition`` as the folder's ``sweep.json``; ConfigError, before any run,
    if the folder holds the table of a sweep of another definition and not ``force``."""
    path = folder / DEFINITION_NAME
    try:
        before = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        before = None
    if before is not None and before != json.loads(json.dumps(definition)) and not force:
        changed = [k for k in definition if before.get(k) != json.loads(json.dumps(definition[k]))]
        raise ConfigError(f"holds the table of another sweep (other {' and '.join(changed)}: see "
                          f"{DEFINITION_NAME}); give another --name, or --force to replace its table "
                          "(its stored runs are kept and reused)", source=str(folder))
    write_json(path, definition)


def sweep(
    scenario: str | Path,
    *,
    grid: Mapping[str, Sequence[Any]] | None = None,
    seeds: Sequence[int] | None = None,
    controllers: Sequence[str] | None = None,
    overrides: Mapping[str, Any] | Sequence[str] | None = None,
    overlays: Sequence[str | Path] | None = None,
    jobs: int | None = None,
    backend: str = "local",
    out: str | Path = "runs",
    name: str | None = None,
    record: bool = False,
    progress: bool = False,
    limit: int | None = None,
    force: bool = False,
) -> SweepResult:
    """Validate every point, run what is not stored yet, write the table.

    ``grid``: key path -> values; ``seeds``: the seeds of every point (None: the
    scenario's); ``controllers``, ``overrides`` and ``overlays`` apply to every run.
    ``jobs`` workers (default: all cores; 1 runs here) on ``backend`` (``local`` or
    ``ray``); results go to ``<out>/<name>`` (default name ``<scenario>-sweep``), with a
    recording per run if ``record``. ``limit`` computes at most that many missing runs
    (the others' rows say ``error = "not run"``). A Ctrl-C stops the sweep
    (KeyboardInterrupt); the finished runs stay stored. A folder holding the table of
    another sweep (other grid, seeds, controllers, overrides or overlays: its
    ``sweep.json``) is refused (ConfigError) unless ``force``, which replaces the table
    and reuses the stored runs; the same sweep again resumes.
    """
    jobs = default_jobs() if jobs is None else checked("jobs", check_positive_int, jobs)
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend '{backend}'; allowed: {one_of(BACKENDS)}", argument="backend")
    if limit is not None:
        checked("limit", check_positive_int, limit)
    if name is not None:
        output_folder(out, name)  # a bad name or folder is found before any work
    if backend == "ray":
        import_ray()  # a missing extra is bad input, found before any work

    with open_backend(backend, jobs) as pool:
        tasks = plan_sweep(scenario, grid=grid, seeds=seeds, controllers=controllers, overrides=overrides,
                           overlays=overlays, progress=progress, mapper=pool.map)
        folder = output_folder(out, name if name is not None else f"{tasks[0].scenario.name}-sweep")
        definition = {"scenario": tasks[0].scenario.name, "source": tasks[0].scenario.source,
                      "grid": {k: list(v) for k, v in (grid or {}).items()},
                      "seeds": None if seeds is None else [int(s) for s in seeds],
                      "controllers": None if controllers is None else list(controllers),
                      "overrides": override_texts(overrides), "overlays": [str(o) for o in overlays or []]}
        claim_folder(folder, definition, force=force)
        runs_dir = output_folder(folder, "runs")
        if record:
            tasks = [replace(t, record_dir=str(runs_dir / t.key)) for t in tasks]

        documents: dict[int, dict] = {}
        missing = []
        for task in tasks:
            stored = _stored(task, runs_dir)
            if stored is None:
                missing.append(task)
            else:
                documents[task.index] = stored
        cached = len({tasks[i].key for i in documents})
        done_rows = len(documents)
        # Points that resolve to the same configuration (same hash) share one run.
        sharing: dict[str, list[Task]] = {}
        for task in missing:
            sharing.setdefault(task.key, []).append(task)
        unique = [same[0] for same in sharing.values()]
        to_run = unique if limit is None else unique[:limit]
        for task in unique[len(to_run):]:
            for same in sharing[task.key]:
                documents[same.index] = _document(same, "not run")

        bar = progress_bar(len(tasks), folder.name, unit="run", delay=0.5, leave=True,
                           initial=done_rows, enabled=progress)
        computed = lost = failed = 0
        try:
            for batch, outcome in pool.run(_run, batches(to_run, jobs)):
                for task, document in zip(batch, outcome if not isinstance(outcome, Lost) else batch):
                    if isinstance(outcome, Lost):
                        document = _document(task, outcome.why)
                        lost += 1
                    elif document["error"] is None:
                        # One line: json's C encoder (with indent it takes its Python one,
                        # about 1 ms more a run).
                        write_json(runs_dir / f"{task.key}.json", document, indent=None)
                        computed += 1
                    else:  # not stored: the next run of the sweep tries it again
                        failed += 1
                    for same in sharing[task.key]:
                        documents[same.index] = document
                    bar.update(len(sharing[task.key]))
        except KeyboardInterrupt:
            raise Interrupted(f"{cached + computed} of {len(unique) + cached} runs are stored in {runs_dir}") from None
        finally:
            bar.close()

    # A shared run (no random parts) was computed at one of its seeds: each row is at its own.
    runs = [SweepRun(dict(t.values), t.seed, t.controller, t.key,
                     None if documents[t.index]["results"] is None
                     else ScenarioResult.from_dict({**documents[t.index]["results"], "seed": t.seed}, t.scenario),
                     documents[t.index]["error"]) for t in tasks]
    loops: list[str] = []
    for task in tasks:
        loops += [loop for loop in task.scenario.loops if loop not in loops]
    rows = table_rows(runs, loops)
    table = folder / TABLE_NAME
    swept = [k for k in (grid or {}) if k != "seed"]
    write_table(rows, table, swept)
    units = {}
    for task in tasks:
        for loop, spec in task.scenario.loops.items():
            units.setdefault(loop, task.scenario.units.get(spec.measure, ""))
    stepped = [loop for loop in loops if any(r.run is not None and r.run.segments.get(loop) for r in runs)]
    return SweepResult(folder, table, runs, rows, summarize_points(rows, swept), computed, cached, failed, lost,
                       units, stepped)
