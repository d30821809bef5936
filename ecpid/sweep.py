"""Parameter sweeps: many normal scenario runs, in parallel, resumable, in one table.

``ecpid sweep SCENARIO --seeds N --grid key.path=v1,v2,...`` runs the cartesian
product of the grid values and the seeds. Each point is loaded exactly as
``ecpid run SCENARIO --set key.path=v --seed s`` would load it (same overrides, same
validation; the options of ``ecpid run``, such as ``--set``, ``--duration``,
``--overlay`` and ``--controllers``, apply to every point), and every point is
validated before the first run starts. Each
selected controller of each point is one *run*: one call of
:func:`ecpid.job.execute` on one worker. Grid values are TOML (``0.5``,
``[0.1,0.3,0.4]``, ``"textbook"``); the list is split on commas outside brackets
and quotes only, so ``--grid 'controllers.ecpidunn.rho0=[0.1,0.3,0.4],[0.2,0.2,0.2]'``
sweeps two vectors.

Output, in ``DIR/<sweep-name>/`` (``--out DIR``, default ``runs``; ``--name``,
default ``<scenario>-sweep``):

* ``runs/<hash>.json``: one file per finished run, written atomically as soon as
  it completes: ``{"hash", "seed", "controller", "config", "error", "results"}``
  where ``results`` is the run's ``results.json`` document
  (:func:`ecpid.results.results_dict`) and ``config`` what the hash is taken of.
  ``hash`` is the SHA-256 (first 16 hex digits) of the run's full resolved
  configuration: the validated scenario (``Scenario.model_dump``, overrides and
  seed included, the entries of the other controllers left out), the controller,
  and the ecpid and MuJoCo versions. Running the same sweep again computes only
  the runs whose file is missing (a run that raised an error is not stored, so it
  is tried again); a changed configuration has another hash and is computed afresh; points that resolve to the same configuration (a PID under a
  sweep of EC-PIDUNN's options) share one run. With ``--record`` each run also
  keeps ``runs/<hash>/<scenario>/{results.json,recording.rrd}``.
* ``results.parquet``: the table, one row per run (point x seed x controller),
  in the order grid (first key slowest), seed, controller; read it with
  ``pandas.read_parquet``, ``polars.read_parquet`` or ``pyarrow.parquet.read_table``.
  Columns:

  ============================  ===========================================================
  ``<key.path>``                the swept value of each ``--grid`` key (the TOML value: number,
                                string, bool or list; as JSON text if the column mixes kinds)
  ``seed``                      scenario seed (int): noise, randomisation, untrained weights
  ``controller``                controller name (str)
  ``<loop>.<metric>``           every metric of :mod:`ecpid.metrics` for every loop
                                (float, SI units: s, %, signal units); null when it does
                                not exist (never rose or settled, diverged run, error)
  ``diverged``                  bool; null when the run raised an error
  ``diverged_at``               time of divergence (s), else null
  ``reason``                    why it diverged (str), else null
  ``error``                     exception text when the run raised, else null (such runs
                                and those of a lost worker are not stored: the next run
                                of the sweep retries them)
  ``hash``                      the run's hash: its file is ``runs/<hash>.json``
  ============================  ===========================================================

A printed summary gives, per controller and loop, the median and the 5-95 %
range (``numpy.percentile``, linear) of overshoot, settling time and RMS error
over the runs where the metric exists (their count ``n``), and the fraction of
runs that diverged (over the runs that did not fail with an error).

Backends: ``local`` (default) is a process pool of ``--jobs`` workers (default: all
cores) started with ``forkserver`` (``spawn`` where that does not exist), never
``fork``: a forked copy of a parent holding threads or MuJoCo state is unsafe.
``--jobs 1`` runs in the calling process. ``ray`` (extra ``ecpid[ray]``) submits
the same tasks to a local Ray instance with ``--jobs`` CPUs or, when
``RAY_ADDRESS`` is set, to that cluster (every node needs the same ecpid
installed; with ``--record`` recordings are written on the node that ran them).
Results, and so the table, do not depend on the backend or the number of jobs.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ecpid.errors import ConfigError, one_of

#: Metrics the printed summary reports, per loop.
SUMMARY_METRICS = ("overshoot_pct", "settling_time", "rms_error")
#: Percentiles of the summary's range.
SUMMARY_RANGE = (5.0, 95.0)
TABLE_NAME = "results.parquet"
_HASH_DIGITS = 16


# ------------------------------------------------------------------ grid parsing


def split_top_level(text: str) -> list[str]:
    """Split ``text`` on the commas that are outside brackets, braces and quotes."""
    items: list[str] = []
    stack: list[str] = []
    quote, start = None, 0
    opening = {"]": "[", "}": "{"}
    for i, char in enumerate(text):
        if quote:
            if char == quote:
                quote = None
        elif char in "\"'":
            quote = char
        elif char in "[{":
            stack.append(char)
        elif char in "]}":
            if not stack or stack.pop() != opening[char]:
                raise ValueError(f"unbalanced '{char}' at position {i}")
        elif char == "," and not stack:
            items.append(text[start:i])
            start = i + 1
    if quote or stack:
        raise ValueError("unclosed quote or bracket")
    items.append(text[start:])
    return [item.strip() for item in items]


def parse_grid(items: Sequence[str]) -> dict[str, list[str]]:
    """``["key.path=v1,v2", ...]`` -> ``{"key.path": ["v1", "v2"]}`` (values as text)."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not all(key.split(".")):
            raise ConfigError(f"expects key.path=v1,v2,..., got '{item}'", key="--grid")
        if key in grid:
            raise ConfigError(f"key '{key}' is swept twice", key="--grid")
        try:
            texts = split_top_level(values)
        except ValueError as error:
            raise ConfigError(f"{key}: {error}", key="--grid") from None
        if not all(texts):
            raise ConfigError(f"{key}: empty value in '{values}'", key="--grid")
        grid[key] = texts
    return grid


def parse_seed_list(text: str) -> list[int]:
    """``"0,3,7"`` -> ``[0, 3, 7]``."""
    try:
        seeds = [int(s) for s in split_top_level(text)]
    except ValueError:
        raise ConfigError(f"expects comma-separated integers, got '{text}'", key="--seed-list") from None
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"repeats a seed: '{text}'", key="--seed-list")
    return seeds


# ---------------------------------------------------------------------- planning


@dataclass(frozen=True)
class Task:
    """One run: one controller of one validated sweep point.

    ``scenario`` is the validated :class:`~ecpid.scenario.Scenario`; ``record_dir``
    is where ``execute`` writes its files (None: in memory).
    """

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
    import mujoco

    from ecpid import __version__

    dump = scenario.model_dump(mode="json")
    # A run of one controller reads no other controller's entry: leaving the others out
    # lets a sweep over one controller's options compute the other controllers once.
    dump["controllers"] = {controller: dump["controllers"][controller]}
    return {"scenario": dump, "controllers": [controller],
            "ecpid_version": __version__, "mujoco_version": mujoco.__version__}


def run_hash(config: dict) -> str:
    """First 16 hex digits of the SHA-256 of ``config`` as canonical JSON."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:_HASH_DIGITS]


def run_options(args: argparse.Namespace | None = None, **values) -> argparse.Namespace:
    """The options of ``ecpid run`` (``--set``, ``--seed``, ``--duration``,
    ``--controllers``, ``--overlay``, ...) with their defaults, taken from ``args``
    (parsed ``ecpid sweep`` arguments) where it has them, then from ``values``."""
    from ecpid.cli import add_run_options  # the run options, whatever they become

    parser = argparse.ArgumentParser(add_help=False)
    add_run_options(parser, out_default=None)
    options = parser.parse_args([])
    for name in vars(options):
        if args is not None and hasattr(args, name):
            setattr(options, name, getattr(args, name))
    for name, value in values.items():
        if not hasattr(options, name):
            raise TypeError(f"unknown run option '{name}'; allowed: {', '.join(sorted(vars(options)))}")
        setattr(options, name, value)
    return options


def load_point(request: tuple) -> tuple:
    """Load one sweep point exactly as ``ecpid run`` would (in a worker, or here).

    ``request`` is ``(scenario, options, point_overrides, seed)`` with ``options``
    from :func:`run_options`; the point's overrides follow the ``--set`` ones and
    ``seed`` (unless None) replaces ``--seed``. Returns ``(scenario, controllers)``
    or ``(None, (message, source, key))``.
    """
    from ecpid.cli import load_scenarios  # the loading and checks of `ecpid run`, not a copy

    scenario, options, point_overrides, seed = request
    args = argparse.Namespace(**vars(options))
    args.scenarios = [scenario]
    args.set = [*(options.set or []), *point_overrides]
    if seed is not None:
        args.seed = seed
    try:
        (loaded,), names = load_scenarios(args)
    except ConfigError as error:  # sent back as plain fields: any process can rebuild it
        return None, (error.message, error.source, error.key)
    return loaded, names or list(loaded.controllers)


def plan_sweep(
    scenario: str | Path,
    options: argparse.Namespace | None = None,
    *,
    grid: dict[str, list[str]] | None = None,
    seeds: Sequence[int] | None = None,
    progress: bool = False,
    mapper=map,
) -> list[Task]:
    """Load and validate every point of the sweep; return its runs in table order.

    ``options`` are ``ecpid run``'s (:func:`run_options`), applied to every point;
    ``grid`` maps key paths to TOML value texts; ``seeds=None`` keeps the scenario's
    seed (or ``--seed``). ``mapper(load_point, requests)`` does the loading (``map``,
    or a backend's parallel map). Raises ConfigError, naming the point, for the
    first point that does not validate.
    """
    from ecpid.scenario import parse_override

    options = options if options is not None else run_options()
    grid = dict(grid or {})
    if (seeds is not None or options.seed is not None) and "seed" in grid:
        raise ConfigError("'seed' is swept by --grid and set by --seed/--seeds/--seed-list; use one",
                          key="--grid")
    if seeds is not None and options.seed is not None:
        raise ConfigError("use one of --seed, --seeds and --seed-list", key="--seed")
    if seeds is not None and not len(seeds):
        raise ConfigError("no seeds to run", key="--seeds")
    keys = list(grid)
    parsed = {k: [parse_override(f"{k}={v}")[1] for v in grid[k]] for k in keys}
    seed_list = list(seeds) if seeds is not None else [None]
    points = []  # (point overrides, swept values, seed)
    for point in itertools.product(*(range(len(grid[k])) for k in keys)):
        point_overrides = [f"{k}={grid[k][i]}" for k, i in zip(keys, point)]
        values = tuple((k, parsed[k][i]) for k, i in zip(keys, point) if k != "seed")
        points += [(point_overrides, values, seed) for seed in seed_list]
    requests = [(str(scenario), options, point_overrides, seed) for point_overrides, _, seed in points]

    bar = _bar(len(points), "validating", progress, leave=False, unit="point")
    tasks: list[Task] = []
    try:
        for (point_overrides, values, seed), (loaded, names) in zip(points, mapper(load_point, requests)):
            if loaded is None:
                message, source, key = names
                where = " ".join([*point_overrides, *([f"seed={seed}"] if seed is not None else [])])
                raise ConfigError(f"{message} (sweep point {where})" if where else message,
                                  source=source, key=key)
            for name in names:
                config = run_config(loaded, name)
                tasks.append(Task(len(tasks), run_hash(config), values, loaded.seed, name, loaded, config))
            bar.update(1)
    finally:
        bar.close()
    return tasks


# ----------------------------------------------------------------------- running


def run_task(task: Task) -> dict:
    """Run one task (in a worker) and return its stored document.

    An exception from the run is caught and becomes the document's ``error``; the
    sweep goes on.
    """
    from ecpid.job import execute
    from ecpid.results import results_dict

    document = {"hash": task.key, "seed": task.seed, "controller": task.controller,
                "config": task.config, "error": None, "results": None}
    try:
        result = execute(task.scenario, task.record_dir, record=task.record_dir is not None,
                         controllers=[task.controller])
    except Exception as error:  # a failed run is a result of the sweep, not its end
        document["error"] = f"{type(error).__name__}: {error}"
        return document
    if result.interrupted:  # only in-process (jobs=1): workers ignore SIGINT
        raise KeyboardInterrupt
    document["results"] = results_dict(result)
    return document


def _unstored(task: Task, why: str) -> dict:
    """Document of a run without a result (worker lost, not run): never stored."""
    return {"hash": task.key, "seed": task.seed, "controller": task.controller,
            "config": task.config, "error": why, "results": None}


# ------------------------------------------------------------------------ storage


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


def table_rows(tasks: Sequence[Task], documents: dict[int, dict]) -> list[dict]:
    """The table's rows (see the module docstring) from the runs' stored documents."""
    from ecpid.metrics import METRICS

    loops: list[str] = []
    for task in tasks:
        loops += [name for name in task.scenario.loops if name not in loops]
    rows = []
    for task in tasks:
        document = documents[task.index]
        run = (document["results"] or {}).get("controllers", {}).get(task.controller)
        row: dict[str, Any] = dict(task.values)
        row["seed"] = task.seed
        row["controller"] = task.controller
        for loop in loops:
            metrics = (run or {}).get("loops", {}).get(loop, {})
            for metric in METRICS:
                value = metrics.get(metric)
                row[f"{loop}.{metric}"] = None if value is None else float(value)
        row["diverged"] = run["diverged"] if run else None
        row["diverged_at"] = run["diverged_at"] if run else None
        row["reason"] = run["reason"] if run else None
        row["error"] = document["error"]
        row["hash"] = task.key
        rows.append(row)
    return rows


def write_table(rows: list[dict], path: Path, swept: Sequence[str]) -> None:
    """Write the rows as Parquet, atomically, with fixed column types."""
    import pyarrow as pa
    import pyarrow.parquet as pq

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
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(pa.table(arrays), tmp)
    os.replace(tmp, path)


# ------------------------------------------------------------------------ summary


def summarize(rows: Sequence[dict]) -> dict[str, dict]:
    """Per controller: ``runs``, ``failed``, ``diverged``, ``diverged_fraction`` and,
    per loop and summary metric, ``{"n", "median", "p5", "p95"}`` over finite values."""
    import numpy as np

    loops = [c[: -len(".rms_error")] for c in (rows[0] if rows else {}) if c.endswith(".rms_error")]
    summary: dict[str, dict] = {}
    for controller in dict.fromkeys(row["controller"] for row in rows):
        mine = [row for row in rows if row["controller"] == controller]
        ok = [row for row in mine if row["error"] is None]
        diverged = sum(bool(row["diverged"]) for row in ok)
        stats: dict[str, dict] = {}
        for loop in loops:
            stats[loop] = {}
            for metric in SUMMARY_METRICS:
                values = [row[f"{loop}.{metric}"] for row in mine]
                values = np.array([v for v in values if v is not None and math.isfinite(v)])
                if values.size:
                    p5, median, p95 = np.percentile(values, [SUMMARY_RANGE[0], 50.0, SUMMARY_RANGE[1]])
                    stats[loop][metric] = {"n": int(values.size), "median": float(median),
                                           "p5": float(p5), "p95": float(p95)}
                else:
                    stats[loop][metric] = {"n": 0, "median": None, "p5": None, "p95": None}
        summary[controller] = {"runs": len(mine), "failed": len(mine) - len(ok), "diverged": diverged,
                               "diverged_fraction": diverged / len(ok) if ok else None, "loops": stats}
    return summary


def _layout(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in [header, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return lines


def format_summary(summary: dict[str, dict]) -> str:
    """The printed summary: per controller and loop, ``median [5%, 95%]`` of each
    summary metric (``n=`` when some runs lack it), then the divergence counts."""
    from ecpid.results import _fmt  # the number format of `ecpid run`'s table

    low, high = (f"{p:g}%" for p in SUMMARY_RANGE)
    stats = []
    for controller, entry in summary.items():
        complete = entry["runs"] - entry["failed"]
        for loop, metrics in entry["loops"].items():
            cells = []
            for s in metrics.values():
                cell = "-" if s["median"] is None else (
                    f"{_fmt(s['median'])} [{_fmt(s['p5'])}, {_fmt(s['p95'])}]")
                cells.append(cell + (f" n={s['n']}" if s["n"] != complete else ""))
            stats.append([controller, loop, *cells])
    status = []
    for controller, entry in summary.items():
        fraction = entry["diverged_fraction"]
        status.append([controller, str(entry["runs"]),
                       "-" if fraction is None else f"{fraction:.3g} ({entry['diverged']})",
                       str(entry["failed"])])
    return "\n".join([
        *_layout(["controller", "loop", *(f"{m} median [{low}, {high}]" for m in SUMMARY_METRICS)], stats),
        "", *_layout(["controller", "runs", "diverged", "failed"], status),
    ])


# -------------------------------------------------------------------------- sweep


@dataclass
class SweepResult:
    """What a sweep produced: its rows (table order), files, and counts of runs
    (distinct configurations; rows of equal configuration share one run)."""

    folder: Path
    table: Path
    rows: list[dict]
    summary: dict[str, dict]
    computed: int  # runs simulated and stored by this call
    cached: int  # runs found stored
    failed: int  # runs that raised (not stored)
    lost: int  # runs whose worker was lost (not stored)


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def run_sweep(
    scenario: str | Path,
    *,
    grid: dict[str, list[str]] | None = None,
    seeds: Sequence[int] | None = None,
    controllers: Sequence[str] | None = None,
    overrides: Sequence[str] = (),
    duration: float | None = None,
    overlays: Sequence[str | Path] = (),
    options: argparse.Namespace | None = None,
    jobs: int | None = None,
    backend: str = "local",
    out: str | Path = "runs",
    name: str | None = None,
    record: bool = False,
    progress: bool = False,
    limit: int | None = None,
) -> SweepResult:
    """Validate, run what is not stored yet, write the table; see the module docstring.

    ``controllers``, ``overrides`` (``--set``), ``duration`` and ``overlays`` apply
    to every run; ``options`` (:func:`run_options`, as the CLI passes them) gives
    all of ``ecpid run``'s options at once instead.

    ``limit`` computes at most that many missing runs and then stops (their rows
    say ``error = "not run"``): to try a sweep, or to test resuming one.
    A Ctrl-C stops the sweep (KeyboardInterrupt); the finished runs stay stored.
    """
    from ecpid.results import write_atomic
    from ecpid.job import prepare_output
    from ecpid.sweep_backends import BACKENDS, Lost, import_ray, open_backend

    jobs = default_jobs() if jobs is None else jobs
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"must be a positive integer (got {jobs!r})", key="--jobs")
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend '{backend}'; allowed: {one_of(BACKENDS)}", key="--backend")
    if name is not None and (not name or name in (".", "..") or any(c in name for c in "/\\")):
        raise ConfigError(f"must be a plain folder name (got '{name}')", key="--name")
    if backend == "ray":
        import_ray()  # a missing extra is bad input, found before any work

    pool = open_backend(backend, jobs)
    clean = False
    try:
        if options is None:
            options = run_options(set=list(overrides), duration=duration, overlay=list(overlays) or None,
                                  controllers=",".join(controllers) if controllers is not None else None)
        tasks = plan_sweep(scenario, options, grid=grid, seeds=seeds, progress=progress, mapper=pool.map)
        name = name if name is not None else f"{tasks[0].scenario.name}-sweep"
        # prepare_output only reads ``.name``: the sweep's folder is checked like a run's.
        folder = prepare_output(out, argparse.Namespace(name=name))
        runs_dir = folder / "runs"
        runs_dir.mkdir(exist_ok=True)
        if record:
            tasks = [Task(t.index, t.key, t.values, t.seed, t.controller, t.scenario, t.config,
                          str(runs_dir / t.key)) for t in tasks]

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
                documents[same.index] = _unstored(same, "not run")

        bar = _bar(len(tasks), name, progress, initial=done_rows)
        computed = lost = failed = 0
        try:
            for task, document in pool.run(run_task, to_run):
                if isinstance(document, Lost):
                    document = _unstored(task, document.why)
                    lost += 1
                elif document["error"] is None:
                    write_atomic(runs_dir / f"{task.key}.json", json.dumps(document, indent=1) + "\n")
                    computed += 1
                else:  # not stored: the next run of the sweep tries it again
                    failed += 1
                for same in sharing[task.key]:
                    documents[same.index] = document
                bar.update(len(sharing[task.key]))
        finally:
            bar.close()
        clean = True
    finally:
        pool.close(clean=clean)

    swept = [k for k in (grid or {}) if k != "seed"]
    rows = table_rows(tasks, documents)
    table = folder / TABLE_NAME
    write_table(rows, table, swept)
    return SweepResult(folder, table, rows, summarize(rows), computed, cached, failed, lost)


def _bar(total: int, desc: str, enabled: bool, *, initial: int = 0, leave: bool = True,
         unit: str = "run"):
    from tqdm import tqdm

    # delay: a sweep that is over in a moment shows no bar.
    return tqdm(total=total, initial=initial, desc=desc, unit=unit, disable=not enabled,
                delay=0.5, leave=leave, file=sys.stderr, dynamic_ncols=True)


# ---------------------------------------------------------------------------- CLI


def cmd_sweep(args) -> int:
    """``ecpid sweep``: run, print where the table is and the summary."""
    seeds = None
    if args.seeds is not None and args.seed_list is not None:
        raise ConfigError("use one of --seeds and --seed-list", key="--seeds")
    if args.seeds is not None:
        if args.seeds < 1:
            raise ConfigError(f"must be at least 1 (got {args.seeds})", key="--seeds")
        seeds = list(range(args.seeds))
    elif args.seed_list is not None:
        seeds = parse_seed_list(args.seed_list)
    try:
        result = run_sweep(
            args.scenario, grid=parse_grid(args.grid or []), seeds=seeds, options=run_options(args),
            jobs=args.jobs, backend=args.backend, out=args.out, name=args.name, record=args.record,
            progress=True,
        )
    except KeyboardInterrupt:
        print("ecpid: sweep interrupted; finished runs are stored, run the same command again "
              "to complete it", file=sys.stderr)
        return 130
    runs = len({row["hash"] for row in result.rows})
    print(f"{len(result.rows)} rows ({runs} runs): {result.computed} computed, {result.cached} stored before"
          + (f", {result.failed} failed" if result.failed else "")
          + (f", {result.lost} lost" if result.lost else ""))
    if result.failed or result.lost:
        print(f"ecpid: {result.failed + result.lost} runs have no result (see the table's error "
              "column); running the sweep again retries them", file=sys.stderr)
    print(f"table: {result.table}\n")
    print(format_summary(result.summary))
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to the ``ecpid`` parser."""
    p = subparsers.add_parser(
        "sweep", help="run a scenario over a grid of values and seeds, in parallel, into one table",
        description="Run the cartesian product of --grid values and seeds; each finished run is "
                    "stored at once, so running the same sweep again only computes what is missing.")
    from ecpid.cli import add_run_options  # the options of `ecpid run`, meaning the same

    p.add_argument("scenario", metavar="SCENARIO", help="shipped name or path to a .toml")
    add_run_options(p, out_default="runs")
    p.add_argument("--seeds", type=int, metavar="N", help="seeds 0..N-1 (default: the scenario's seed)")
    p.add_argument("--seed-list", metavar="S1,S2", help="these seeds")
    p.add_argument("--grid", action="append", metavar="KEY.PATH=V1,V2",
                   help="sweep a scenario value over TOML values (commas inside [...] do not split); "
                        "repeatable, the sweep is the product")
    p.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default: all cores)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local process pool (default) or ray (RAY_ADDRESS, else a local instance)")
    p.add_argument("--name", help="sweep folder name (default: <scenario>-sweep)")
    p.add_argument("--record", action="store_true", help="keep a recording.rrd of every run")
    p.set_defaults(handler=cmd_sweep)
    return p


__all__ = ["Task", "SweepResult", "add_parser", "format_summary", "parse_grid", "parse_seed_list",
           "load_point", "plan_sweep", "run_config", "run_options", "run_hash", "run_sweep", "run_task",
           "split_top_level", "summarize", "table_rows", "write_table", "SUMMARY_METRICS"]
