"""Tuned baselines: ``ecpid tune`` searches a controller's parameters with Optuna.

``ecpid tune SCENARIO --controller NAME`` minimises an objective over the
controller's parameters with Optuna's TPE sampler and writes the best ones as an
overlay, so that ``ecpid run SCENARIO --overlay tuned.toml --controllers NAME_tuned``
runs the tuned controller next to the shipped ones.

Search space (the source controller's own values are the first trial, so the best
trial is never worse than them on the tuning seeds; for EC-PIDUNN the weights are
those the seeds draw for the tuned controller's name, not the source's, see
``runner.controller_spec``):

=====================  ==================================================================
``<loop>.kp/ki/kd``    every kind, every loop: log-uniform on ``[|g|/20, 20 |g|]`` around
                       the controller's gain ``g`` on that loop (its per-loop override, else
                       the loop's base gain; the sign of ``g`` is kept); a zero gain is
                       searched on the absolute range ``[1e-3, 1e3]`` (loop units) and starts
                       at 1e-3
``tau``                EC-PIDUNN, shared by the loops: log-uniform on
                       ``[tau/20, 20 tau]``
``rho0_p/i/d``         EC-PIDUNN, shared by the loops: uniform on ``[0, 1]`` (widened to
                       include the start value), the sign of the authors' values and of the
                       network's ReLU output
=====================  ==================================================================

Objectives (the same for every controller; smaller is better):

``itae``
    ``sum over loops of ITAE_loop / (R_loop * T**2 / 2)``, dimensionless, with ``T``
    the run's duration and ``R_loop`` the loop's setpoint range: ``max - min`` of the
    setpoint over the run together with the initial measurement (for angle loops of
    the setpoint wrapped to within pi of its first value; 1 in the loop's units if the
    range is zero). ``R T**2 / 2`` is the ITAE of an error as large as the whole range
    held for the whole run, so each loop's term is a time-weighted mean error as a
    fraction of what the loop is asked to do, and loops in m/s and rad add up.
``step``
    ``sum over loops of settling_time + 0.1 s/% * overshoot_pct`` (s): 2 % settling
    time of the worst setpoint step (``runner.compute_metrics``), the duration ``T``
    if it never settles, plus 1 s per 10 points of overshoot. Every loop needs a
    stepping setpoint.

A run that diverges scores ``DIVERGED_SCORE * (2 - t_div / T)``, above every
finite score (those are capped at ``DIVERGED_SCORE`` = 1e6), and the earlier it
diverges the worse, which leads TPE towards stable regions even when most trials
diverge. A run that raises scores ``2 * DIVERGED_SCORE`` and its error is kept in
the trial's user attributes; the study goes on. TPE ranks values only, so the size
of these constants does not matter, only that they are finite and order correctly.

Seeds: a trial runs the scenario at seeds ``0..K-1`` (``--seeds K``, default 5;
the scenario's seed is overridden); its value is the median of the K scores
(``statistics.median_high``: for an even K the upper middle value, so half the
seeds diverging scores as diverged). For EC-PIDUNN the seed draws the untrained
network's weights, so the result describes the method, not one lucky draw; PID runs
differ only in the scenario's noise. A source controller that pins its network
``seed`` is refused.

Storage, resuming and parallel work: the study lives in an Optuna storage,
``--storage URL`` (any SQLAlchemy URL Optuna's ``RDBStorage`` takes, such as
``sqlite:///path.db`` or ``postgresql://...``), by default
``sqlite:///DIR/<study>/study.db`` (``--out DIR``, default ``runs/tune``; ``--study``,
default ``<scenario>-<name>-<objective>``). ``--trials N`` means "until N trials
are finished in total": running the command again after an interruption continues
where it stopped, and with N finished it only rewrites the outputs. A trial in
flight when the run is interrupted is marked FAIL (not counted, not used by TPE)
and its slot is tried again; one left RUNNING by a killed process is failed once
its heartbeat is older than ``GRACE_PERIOD_S``. The study records its settings
(scenario, controller, objective, seeds, search space) and refuses to continue with
other ones. ``--jobs N`` evaluates N trials at a time in N worker processes (own
interpreters, so MuJoCo runs in parallel; Optuna's thread-based ``n_jobs`` would
not). TPE runs in the calling process, which asks for N trials (the constant liar
keeps them apart), waits for all N and tells them in trial order, so a study is
reproducible bit for bit for a given ``--jobs`` and sampler seed, and resuming an
interrupted study gives the trials an uninterrupted one would have: before each
ask the sampler is seeded from ``--sampler-seed`` and the number of live (complete
or running) trials. Several processes or machines can work on one study by pointing
``--storage`` at one database (a server such as PostgreSQL for machines; SQLite,
which this module opens in write-ahead-log mode, only on a local disk); each counts
the trials running elsewhere towards N, and each should have its own
``--sampler-seed`` so that their random start-up trials differ.

Outputs in ``DIR/<study>/``:

* ``tuned.toml``: overlay defining ``[controllers.<name>]`` (default name
  ``<controller>_tuned``): the source controller's kind and options with the best
  trial's values, per-loop gains in ``[controllers.<name>.loops.<loop>]``; its
  header records the command line. Use it with the same ``--set``/``--overlay``
  options as the study.
* ``trials.csv``: one row per trial: ``number, state, value, start`` (the source's
  values), every parameter as it goes into the overlay (signed), ``seed_<s>``
  scores, ``diverged`` (seeds that diverged), ``error`` and ``duration_s``.
* ``summary.json``: the settings, the best trial, and the default-versus-tuned
  comparison that is also printed: median metrics over the same seeds of the
  source controller as shipped and of the tuned one loaded through the overlay.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import re
import shlex
import statistics
import sys
import threading
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ecpid.errors import ConfigError, one_of, suggest

OBJECTIVES = ("itae", "step")
DEFAULT_TRIALS = 100
DEFAULT_SEEDS = 5
DEFAULT_OUT = "runs/tune"
#: Gains are searched within this factor of their start value, both ways.
GAIN_FACTOR = 20.0
#: Absolute range (loop units) of a gain that starts at zero.
ZERO_GAIN_RANGE = (1e-3, 1e3)
#: tau is searched within this factor of its start value, both ways.
TAU_FACTOR = 20.0
RHO0_RANGE = (0.0, 1.0)
RHO0_NAMES = ("rho0_p", "rho0_i", "rho0_d")
#: Seconds of step cost per percentage point of overshoot.
OVERSHOOT_WEIGHT = 0.1
#: Cap of finite scores; diverged runs score in (DIVERGED_SCORE, 2 DIVERGED_SCORE].
DIVERGED_SCORE = 1e6
#: Score of a run that raised.
ERROR_SCORE = 2.0 * DIVERGED_SCORE
#: TPE's random start-up trials (Optuna's default).
N_STARTUP_TRIALS = 10
#: Seconds between heartbeats of running trials, and age after which a trial
#: without one is failed (its process is gone).
HEARTBEAT_INTERVAL_S = 10
GRACE_PERIOD_S = 60
#: Metrics of the printed comparison, per loop.
COMPARISON_METRICS = ("itae", "settling_time", "overshoot_pct", "rise_time", "rms_error")


# --------------------------------------------------------------------- search space


@dataclass(frozen=True)
class Parameter:
    """One searched value: Optuna samples ``low..high`` (log-uniform if ``log``);
    the controller gets ``sign * value``."""

    name: str
    low: float
    high: float
    log: bool
    start: float
    sign: float = 1.0

    def distribution(self):
        from optuna.distributions import FloatDistribution

        return FloatDistribution(self.low, self.high, log=self.log)


def _gain_parameter(name: str, gain: float) -> Parameter:
    if gain == 0.0:
        low, high = ZERO_GAIN_RANGE
        return Parameter(name, low, high, True, low)
    magnitude = abs(gain)
    return Parameter(name, magnitude / GAIN_FACTOR, magnitude * GAIN_FACTOR, True, magnitude,
                     1.0 if gain > 0 else -1.0)


class SearchSpace:
    """The parameters of one scenario controller that ``ecpid tune`` searches.

    ``entry(params)`` is the tuned controller's table (``[controllers.<name>]``) for
    Optuna's ``params``; ``start`` are the params of the controller as it is.
    """

    def __init__(self, scenario, controller: str):
        from ecpid.controllers import controller_options

        if controller not in scenario.controllers:
            raise ConfigError(f"unknown controller '{controller}'{suggest(controller, scenario.controllers)}; "
                              f"allowed: {one_of(scenario.controllers)}", key="--controller")
        source = scenario.controllers[controller]
        if source.kind not in ("pid", "ecpidunn"):
            raise ConfigError(f"cannot tune kind '{source.kind}'; allowed: 'ecpidunn' or 'pid'",
                              key="--controller")
        if "seed" in source.options or any("seed" in table for table in source.loops.values()):
            raise ConfigError(f"controller '{controller}' pins its network seed; the tuned result would "
                              "describe one draw of weights (remove 'seed', the seeds vary it)",
                              key="--controller")
        self.controller = controller
        self.kind = source.kind
        self.source = source
        self.loops = list(scenario.loops)
        params: list[Parameter] = []
        for loop in self.loops:
            spec = scenario.controller_spec(controller, loop)
            params += [_gain_parameter(f"{loop}.{g}", float(spec[g])) for g in ("kp", "ki", "kd")]
        self.tuned_options: tuple[str, ...] = ("kp", "ki", "kd")
        if self.kind == "ecpidunn":
            defaults = controller_options("ecpidunn")
            spec = {"tau": defaults["tau"], "rho0": defaults["rho0"],
                    **scenario.controller_spec(controller, self.loops[0])}
            tau = float(spec["tau"])
            params.append(Parameter("tau", tau / TAU_FACTOR, tau * TAU_FACTOR, True, tau))
            for name, rho in zip(RHO0_NAMES, spec["rho0"]):
                rho = float(rho)
                params.append(Parameter(name, min(RHO0_RANGE[0], rho), max(RHO0_RANGE[1], rho), False, rho))
            self.tuned_options += ("tau", "rho0")
        self.parameters = params

    @property
    def distributions(self) -> dict:
        return {p.name: p.distribution() for p in self.parameters}

    @property
    def start(self) -> dict[str, float]:
        return {p.name: p.start for p in self.parameters}

    def values(self, params: dict[str, float]) -> dict[str, float]:
        """Optuna's params as the controller gets them (signed gains)."""
        return {p.name: p.sign * float(params[p.name]) for p in self.parameters}

    def describe(self) -> dict[str, list]:
        """``name -> [low, high, "log" or "uniform"]`` (stored with the study)."""
        return {p.name: [p.low, p.high, "log" if p.log else "uniform", p.sign] for p in self.parameters}

    def entry(self, params: dict[str, float]) -> dict[str, Any]:
        """The tuned controller's table: the source's kind and options, the params' values."""
        values = self.values(params)
        entry: dict[str, Any] = {"kind": self.kind}
        entry.update((k, v) for k, v in self.source.options.items() if k not in self.tuned_options)
        if self.kind == "ecpidunn":
            entry["tau"] = values["tau"]
            entry["rho0"] = [values[n] for n in RHO0_NAMES]
        loops = {}
        for loop in self.loops:
            table = {k: v for k, v in self.source.loops.get(loop, {}).items() if k not in self.tuned_options}
            table.update((g, values[f"{loop}.{g}"]) for g in ("kp", "ki", "kd"))
            loops[loop] = table
        entry["loops"] = loops
        return entry


# ------------------------------------------------------------------------ objectives


def _wrap(x: float) -> float:
    return math.pi - ((math.pi - x) % (2.0 * math.pi))


def setpoint_range(run, loop: str, *, angle: bool) -> float:
    """R of the ``itae`` objective: the setpoint's range over the run together with the
    initial measurement (angle loops: wrapped to within pi of the first setpoint)."""
    import numpy as np

    trace = run.trimmed(loop)
    values = np.append(trace.setpoint, trace.measured[0])
    if angle:
        first = float(trace.setpoint[0])
        values = np.array([first + _wrap(float(v) - first) for v in values])
    spread = float(np.max(values) - np.min(values))
    return spread if spread > 0.0 else 1.0


def score(scenario, run, objective: str) -> float:
    """The objective of one controller run (module docstring); smaller is better."""
    duration = scenario.duration
    if run.diverged:
        when = run.diverged_at if run.diverged_at is not None else 0.0
        return DIVERGED_SCORE * (2.0 - min(max(when / duration, 0.0), 1.0))
    total = 0.0
    for loop, metrics in run.metrics.items():
        if objective == "itae":
            scale = setpoint_range(run, loop, angle=scenario.loops[loop].angle) * duration ** 2 / 2.0
            total += metrics["itae"] / scale
        else:
            settling, overshoot = metrics["settling_time"], metrics["overshoot_pct"]
            if settling is None or overshoot is None:
                raise ValueError(f"loop '{loop}' has no setpoint step for the 'step' objective")
            total += (duration if math.isnan(settling) else settling) + OVERSHOOT_WEIGHT * overshoot
    return total if math.isfinite(total) and total < DIVERGED_SCORE else DIVERGED_SCORE


def check_objective(scenario, objective: str) -> None:
    """ConfigError unless ``objective`` exists and applies to every loop of ``scenario``."""
    from ecpid.runner import segment_bounds

    if objective not in OBJECTIVES:
        raise ConfigError(f"unknown objective '{objective}'{suggest(objective, OBJECTIVES)}; "
                          f"allowed: {one_of(OBJECTIVES)}", key="--objective")
    if objective == "step":
        for loop in scenario.loops:
            if segment_bounds(scenario, loop) is None:
                raise ConfigError(f"loop '{loop}' does not step its setpoint; use --objective itae",
                                  source=scenario.source, key="--objective")


def _sort_key(value: float) -> float:
    return math.inf if math.isnan(value) else value


@dataclass
class Evaluation:
    """One controller at several seeds: per-seed scores, divergence, errors and metrics."""

    seeds: list[int]
    scores: list[float] = field(default_factory=list)
    diverged: list[bool] = field(default_factory=list)
    errors: list[str | None] = field(default_factory=list)
    metrics: list[dict[str, dict[str, float | None]]] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def value(self) -> float:
        """The objective: median of the scores (the upper middle one for an even count)."""
        return statistics.median_high(self.scores)

    def median(self, loop: str, metric: str) -> float | None:
        """Median of a metric over the seeds where it exists (NaN sorts last, as never
        settled/rose is worse than any time); None if it exists at no seed."""
        values = [m[loop][metric] for m in self.metrics if m and m[loop].get(metric) is not None]
        if not values:
            return None
        return sorted(values, key=_sort_key)[(len(values)) // 2]


def evaluate(scenario, controller: str, seeds: Sequence[int], objective: str) -> Evaluation:
    """Run ``controller`` of ``scenario`` at each seed (in memory) and score the runs.

    A run that raises scores ``ERROR_SCORE`` with its error kept; a Ctrl-C raises
    KeyboardInterrupt (a partial run is not a result).
    """
    from ecpid.job import execute

    evaluation = Evaluation(seeds=list(seeds))
    started = time.perf_counter()
    for seed in seeds:
        at_seed = scenario.model_copy(update={"seed": int(seed)})
        try:
            result = execute(at_seed, None, record=False, controllers=[controller])
        except Exception as error:  # a bad trial must not end the study
            evaluation.scores.append(ERROR_SCORE)
            evaluation.diverged.append(False)
            evaluation.errors.append(f"{type(error).__name__}: {error}")
            evaluation.metrics.append({})
            continue
        if result.interrupted:
            raise KeyboardInterrupt
        run = result.runs[controller]
        try:
            value = score(at_seed, run, objective)
            error_text = None
        except Exception as error:
            value, error_text = ERROR_SCORE, f"{type(error).__name__}: {error}"
        evaluation.scores.append(value)
        evaluation.diverged.append(run.diverged)
        evaluation.errors.append(error_text)
        evaluation.metrics.append(run.metrics)
    evaluation.wall_s = time.perf_counter() - started
    return evaluation


@dataclass(frozen=True)
class TrialEvaluator:
    """Evaluates a candidate table as controller ``name`` of ``scenario`` (picklable)."""

    scenario: Any
    name: str
    seeds: tuple[int, ...]
    objective: str

    def __call__(self, entry: dict) -> Evaluation:
        from ecpid.scenario import ControllerEntry

        candidate = ControllerEntry.model_validate(entry)  # values are checked when the run builds it
        scenario = self.scenario.model_copy(
            update={"controllers": {**self.scenario.controllers, self.name: candidate}})
        return evaluate(scenario, self.name, self.seeds, self.objective)


# ----------------------------------------------------------------- worker processes

_WORKER: TrialEvaluator | None = None


def _init_worker(evaluator: TrialEvaluator) -> None:
    global _WORKER
    _WORKER = evaluator


def _worker_evaluate(entry: dict) -> Evaluation:
    return _WORKER(entry)


class _Workers:
    """``jobs`` worker processes (the sweeps' local pool), or the calling process for one."""

    def __init__(self, jobs: int, evaluator: TrialEvaluator):
        from ecpid.sweep_backends import InProcess, ProcessPool

        if jobs > 1:
            self.pool = ProcessPool(jobs, initializer=_init_worker, initargs=(evaluator,))
            self.fn = _worker_evaluate
        else:
            self.pool, self.fn = InProcess(), evaluator

    def map(self, entries: list[dict]) -> list[Evaluation]:
        return list(self.pool.map(self.fn, entries))

    def close(self, *, clean: bool) -> None:
        self.pool.close(clean=clean)


class _InterruptShield:
    """Holds a Ctrl-C back while the study's database is written, then raises it.

    A KeyboardInterrupt raised inside a SQLite transaction can leave the connection
    locked, and the clean-up (failing the trials in flight) would then wait on it.
    Outside the shield (while trials are simulated) Ctrl-C acts at once.
    """

    def __init__(self):
        self.depth = 0
        self.pending = False

    def __enter__(self):
        import signal

        if self.depth == 0 and threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._hold)
        self.depth += 1
        return self

    def _hold(self, signum, frame):
        self.pending = True

    def __exit__(self, *exc):
        import signal

        self.depth -= 1
        if self.depth == 0 and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, self._previous)
            if self.pending and exc[0] is None:
                self.pending = False
                raise KeyboardInterrupt
        return False


class _Heartbeat:
    """Records the heartbeat of this process's running trials every HEARTBEAT_INTERVAL_S."""

    def __init__(self, storage):
        self.storage = storage
        self.trial_ids: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True, name="ecpid-tune-heartbeat")
        self._thread.start()

    def add(self, trial_id: int) -> None:
        self.storage.record_heartbeat(trial_id)  # at once: a trial with none is never failed
        with self._lock:
            self.trial_ids.add(trial_id)

    def discard(self, trial_id: int) -> None:
        with self._lock:
            self.trial_ids.discard(trial_id)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_INTERVAL_S):
            with self._lock:
                ids = list(self.trial_ids)
            for trial_id in ids:
                with contextlib.suppress(Exception):  # a finished trial, a busy database
                    self.storage.record_heartbeat(trial_id)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2 * HEARTBEAT_INTERVAL_S)  # a daemon: never hang on it


# --------------------------------------------------------------------------- studies


def default_storage(folder: Path) -> str:
    return f"sqlite:///{(folder / 'study.db').resolve()}"


def open_storage(url: str):
    """Optuna ``RDBStorage`` at ``url`` with heartbeats; ConfigError if it cannot open."""
    import optuna

    sqlite = url.startswith("sqlite")
    engine_kwargs = {"connect_args": {"timeout": 60}} if sqlite else None
    try:
        storage = optuna.storages.RDBStorage(url, engine_kwargs=engine_kwargs,
                                             heartbeat_interval=HEARTBEAT_INTERVAL_S,
                                             grace_period=GRACE_PERIOD_S)
    except Exception as error:
        raise ConfigError(f"cannot open storage '{url}': {type(error).__name__}: {error}",
                          key="--storage") from None
    if sqlite:
        import sqlalchemy

        # A trial writes a dozen small transactions; with the default rollback journal each
        # waits for a disk sync (~10 ms here). Write-ahead logging without a sync per commit
        # survives a crash of the process (a power cut may lose the last trials, not the file).
        def _pragmas(connection, _record):
            cursor = connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA synchronous=NORMAL")
            cursor.close()

        sqlalchemy.event.listen(storage.engine, "connect", _pragmas)
        storage.engine.dispose()  # connections opened before the listener get it too
    return storage


def _fingerprint(scenario, controller: str) -> str:
    import hashlib

    dump = scenario.model_dump(mode="json", exclude={"controllers", "expect"})
    dump["source_controller"] = scenario.controllers[controller].model_dump(mode="json")
    return hashlib.sha256(json.dumps(dump, sort_keys=True).encode()).hexdigest()[:16]


def _sampler(seed: int, slot: int):
    import optuna

    from ecpid.runner import derive_seed

    return optuna.samplers.TPESampler(seed=derive_seed(seed, "tune", str(slot)),
                                      n_startup_trials=N_STARTUP_TRIALS, multivariate=True,
                                      constant_liar=True)


def _quiet_optuna():
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # This module records the heartbeats itself (ask-and-tell, not Study.optimize).
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")


# ---------------------------------------------------------------------------- output


def overlay_text(name: str, entry: dict, header: Sequence[str] = ()) -> str:
    """The overlay defining ``[controllers.<name>]`` as ``entry`` (floats written to
    round-trip exactly)."""
    from ecpid.scenario import toml_value
    lines = [f"# {line}" if line else "#" for line in header]
    lines += ["", f"[controllers.{name}]"]
    lines += [f"{k} = {toml_value(v)}" for k, v in entry.items() if k != "loops"]
    for loop, table in entry.get("loops", {}).items():
        lines += ["", f"[controllers.{name}.loops.{loop}]"]
        lines += [f"{k} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def history_rows(study, space: SearchSpace, seeds: Sequence[int]) -> list[dict]:
    """The trial table (``trials.csv``), one dict per trial in number order."""
    rows = []
    for t in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        attrs = t.user_attrs
        row: dict[str, Any] = {"number": t.number, "state": t.state.name, "value": t.value,
                               "start": bool(attrs.get("start", False))}
        values = space.values(t.params) if set(t.params) >= set(space.start) else {}
        row.update((p.name, values.get(p.name)) for p in space.parameters)
        scores = dict(zip(attrs.get("seeds", []), attrs.get("scores", [])))
        row.update((f"seed_{s}", scores.get(s)) for s in seeds)
        diverged = attrs.get("diverged")
        row["diverged"] = sum(diverged) if diverged is not None else None
        row["error"] = next((e for e in attrs.get("errors", []) if e), None)
        done = t.datetime_complete
        row["duration_s"] = (done - t.datetime_start).total_seconds() if done and t.datetime_start else None
        rows.append(row)
    return rows


def write_history(rows: list[dict], path: Path) -> None:
    from ecpid.results import write_atomic
    if not rows:
        return
    import io

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in rows)
    write_atomic(path, buffer.getvalue())


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _evaluation_summary(evaluation: Evaluation, loops: Sequence[str]) -> dict:
    return {"value": evaluation.value, "scores": evaluation.scores,
            "diverged": sum(evaluation.diverged), "errors": [e for e in evaluation.errors if e],
            "loops": {loop: {m: evaluation.median(loop, m) for m in COMPARISON_METRICS} for loop in loops}}


def format_comparison(result: "TuneResult") -> str:
    """Default-versus-tuned table: objective, divergences and median metrics per loop."""
    k = len(result.seeds)
    header = ["loop", "metric", f"{result.controller} (default)", f"{result.name} (tuned)"]
    rows = [["-", f"{result.objective} objective", _fmt(result.default.value), _fmt(result.tuned.value)],
            ["-", "diverged seeds", f"{sum(result.default.diverged)}/{k}", f"{sum(result.tuned.diverged)}/{k}"]]
    for loop in result.loops:
        for metric in COMPARISON_METRICS:
            rows.append([loop, metric, _fmt(result.default.median(loop, metric)),
                         _fmt(result.tuned.median(loop, metric))])
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in [header, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


# ------------------------------------------------------------------------------ tune


@dataclass
class TuneResult:
    """What a ``tune`` call produced; files are in ``folder``."""

    study_name: str
    storage: str
    folder: Path
    scenario: str
    controller: str
    name: str
    objective: str
    seeds: list[int]
    loops: list[str]
    trials_finished: int
    best_number: int
    best_value: float
    best_params: dict[str, float]
    entry: dict
    overlay_path: Path
    history_path: Path
    summary_path: Path
    default: Evaluation
    tuned: Evaluation


def _open_study(storage, study_name: str, settings: dict, sampler_seed: int):
    """Create or load the study; refuse one that was made with other ``settings``."""
    import optuna

    study = optuna.create_study(storage=storage, study_name=study_name, direction="minimize",
                                load_if_exists=True, sampler=_sampler(sampler_seed, 0))
    stored = study.user_attrs
    if stored:
        differs = [k for k in settings if json.dumps(stored.get(k)) != json.dumps(settings[k])]
        if differs:
            raise ConfigError(f"study '{study_name}' was made with other settings ({', '.join(differs)}); "
                              "use another --study or --out", key="--study")
    else:
        for key, value in settings.items():
            study.set_user_attr(key, value)
    return study


def _optimize(study, storage, space: SearchSpace, evaluator: TrialEvaluator, *, trials: int, jobs: int,
              sampler_seed: int, history_path: Path, progress: bool) -> None:
    """Ask, evaluate and tell batches of ``jobs`` trials until ``trials`` are complete."""
    from optuna.storages import fail_stale_trials
    from optuna.trial import TrialState

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=trials, desc=study.study_name, unit="trial", delay=2.0, leave=False,
                   file=sys.stderr, dynamic_ncols=True)
    seeds = list(evaluator.seeds)
    distributions = space.distributions
    workers = _Workers(jobs, evaluator)
    heartbeat = _Heartbeat(storage)
    in_flight: list = []
    clean = False
    shield = _InterruptShield()
    try:
        while True:
            with shield:  # a Ctrl-C here waits for the database write to finish
                fail_stale_trials(study)
                existing = study.get_trials(deepcopy=False)
                complete = sum(t.state == TrialState.COMPLETE for t in existing)
                running = sum(t.state == TrialState.RUNNING for t in existing)
                if bar is not None:
                    bar.n = min(complete, trials)
                    bar.refresh()
                if complete >= trials:
                    break
                room = trials - complete - running
                if room <= 0:  # the rest are running elsewhere; wait for them (or their heartbeat to stop)
                    time.sleep(HEARTBEAT_INTERVAL_S)
                    continue
                if not any(t.user_attrs.get("start") and t.state != TrialState.FAIL for t in existing):
                    study.enqueue_trial(space.start, user_attrs={"start": True})
                for i in range(min(jobs, room)):
                    # Seeded by the live trials before it: a resumed study asks what an
                    # uninterrupted one would have asked.
                    study.sampler = _sampler(sampler_seed, complete + running + i)
                    trial = study.ask(distributions)
                    heartbeat.add(trial._trial_id)
                    in_flight.append(trial)
            evaluations = workers.map([space.entry(t.params) for t in in_flight])
            with shield:
                for trial, evaluation in zip(in_flight, evaluations):
                    trial.set_user_attr("seeds", evaluation.seeds)
                    trial.set_user_attr("scores", evaluation.scores)
                    trial.set_user_attr("diverged", evaluation.diverged)
                    if any(evaluation.errors):
                        trial.set_user_attr("errors", evaluation.errors)
                    study.tell(trial, evaluation.value)
                    heartbeat.discard(trial._trial_id)
                in_flight = []
                write_history(history_rows(study, space, seeds), history_path)
        clean = True
    finally:
        for trial in in_flight:  # interrupted: these are not results
            with contextlib.suppress(Exception):
                study.tell(trial, state=TrialState.FAIL)
        heartbeat.close()
        workers.close(clean=clean)
        if bar is not None:
            bar.close()
        with contextlib.suppress(Exception):
            write_history(history_rows(study, space, seeds), history_path)


def tune(
    scenario: str | Path,
    controller: str,
    *,
    name: str | None = None,
    objective: str = "itae",
    trials: int = DEFAULT_TRIALS,
    seeds: int = DEFAULT_SEEDS,
    storage: str | None = None,
    study_name: str | None = None,
    jobs: int = 1,
    out: str | Path = DEFAULT_OUT,
    sampler_seed: int = 0,
    overrides: Sequence[str] = (),
    overlays: Sequence[str | Path] = (),
    command: str | None = None,
    progress: bool = False,
) -> TuneResult:
    """Tune ``controller`` of ``scenario`` (loaded like ``ecpid run`` with ``overrides``
    and ``overlays``) until ``trials`` trials are finished in the study, then write
    ``tuned.toml``, ``trials.csv`` and ``summary.json`` and compare default and tuned.

    The overlay's header records ``command``, by default the ``ecpid tune`` command line
    of these arguments (:func:`tune_command`).
    Ctrl-C fails the trials in flight, writes ``trials.csv`` and raises KeyboardInterrupt.
    """
    from ecpid.results import json_safe, write_atomic
    import optuna

    from ecpid.scenario import load_scenario

    for arg, value, least in (("trials", trials, 1), ("seeds", seeds, 1), ("jobs", jobs, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ConfigError(f"must be an integer >= {least}, got {value!r}", key=f"--{arg}")
    base = load_scenario(scenario, list(overrides), overlays=list(overlays))
    check_objective(base, objective)
    space = SearchSpace(base, controller)
    name = name or f"{controller}_tuned"
    if name == controller:
        raise ConfigError(f"the tuned controller needs a name other than '{controller}'", key="--name")
    if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
        raise ConfigError(f"must be letters, digits, '_' or '-', got '{name}'", key="--name")
    seed_list = list(range(seeds))
    study_name = study_name or f"{base.name}-{name}-{objective}"
    folder = Path(out) / study_name
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"output folder is not writable: {error.strerror}", source=str(folder)) from None
    storage_url = storage or default_storage(folder)
    _quiet_optuna()
    rdb = open_storage(storage_url)

    settings = {"scenario": base.name, "scenario_fingerprint": _fingerprint(base, controller),
                "controller": controller, "name": name, "objective": objective, "seeds": seed_list,
                "space": space.describe()}
    study = _open_study(rdb, study_name, settings, sampler_seed)
    evaluator = TrialEvaluator(base, name, tuple(seed_list), objective)
    history_path = folder / "trials.csv"
    _optimize(study, rdb, space, evaluator, trials=trials, jobs=jobs, sampler_seed=sampler_seed,
              history_path=history_path, progress=progress)

    best = study.best_trial
    entry = space.entry(best.params)
    finished = len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
    overlay_path = folder / "tuned.toml"
    from ecpid import __version__

    header = [
        f"Tuned by ecpid tune (ecpid {__version__}, optuna {optuna.__version__}, MuJoCo {_mujoco_version()}):",
        f"controller '{name}' is '{controller}' of {base.name} with the best of {finished} finished",
        f"trials (#{best.number}): objective '{objective}' = {best.value!r},",
        f"the median over seeds {seed_list[0]}..{seed_list[-1]}. Command:",
        "  " + (command or tune_command(scenario, controller, name=name, objective=objective, trials=trials,
                                        seeds=seeds, jobs=jobs, sampler_seed=sampler_seed,
                                        overrides=overrides, overlays=overlays)),
        f"Run it: ecpid run {base.name} --overlay THIS_FILE --controllers {name}"
        + (" (with the same --set/--overlay options)" if overrides or overlays else ""),
    ]
    write_atomic(overlay_path, overlay_text(name, entry, header))

    default = evaluate(base, controller, seed_list, objective)
    replay = load_scenario(scenario, list(overrides), overlays=[*overlays, overlay_path])
    tuned = evaluate(replay, name, seed_list, objective)
    result = TuneResult(
        study_name=study_name, storage=storage_url, folder=folder, scenario=base.name,
        controller=controller, name=name, objective=objective, seeds=seed_list, loops=list(base.loops),
        trials_finished=finished, best_number=best.number, best_value=float(best.value),
        best_params=space.values(best.params), entry=entry, overlay_path=overlay_path,
        history_path=history_path, summary_path=folder / "summary.json", default=default, tuned=tuned)
    summary = {
        "study": study_name, "storage": storage_url, **settings, "trials_finished": finished,
        "sampler_seed": sampler_seed, "best": {"number": best.number, "value": best.value,
                                               "params": result.best_params},
        "default": _evaluation_summary(default, result.loops),
        "tuned": _evaluation_summary(tuned, result.loops),
    }
    write_atomic(result.summary_path, json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n")
    return result


def _mujoco_version() -> str:
    import mujoco

    return mujoco.__version__


def tune_command(scenario, controller: str, *, name: str, objective: str, trials: int, seeds: int,
                 jobs: int = 1, sampler_seed: int = 0, overrides: Sequence[str] = (),
                 overlays: Sequence[str | Path] = ()) -> str:
    """The ``ecpid tune`` command line that reproduces a study (where it is stored aside)."""
    parts = ["ecpid", "tune", str(scenario), "--controller", controller, "--name", name,
             "--objective", objective, "--trials", str(trials), "--seeds", str(seeds)]
    if jobs != 1:
        parts += ["--jobs", str(jobs)]
    if sampler_seed != 0:
        parts += ["--sampler-seed", str(sampler_seed)]
    for o in overrides:
        parts += ["--set", o]
    for o in overlays:
        parts += ["--overlay", str(o)]
    return shlex.join(parts)


# ------------------------------------------------------------------------------- CLI


def cmd_tune(args) -> int:
    try:
        result = tune(args.scenario, args.controller, name=args.name, objective=args.objective,
                      trials=args.trials, seeds=args.seeds, storage=args.storage, study_name=args.study,
                      jobs=args.jobs, out=args.out, sampler_seed=args.sampler_seed,
                      overrides=args.set or [], overlays=args.overlay or [], progress=True)
    except KeyboardInterrupt:
        print("ecpid: interrupted; the study is saved, run the same command to continue", file=sys.stderr)
        return 130
    print(f"\n{result.scenario}: {result.trials_finished} trials finished in study '{result.study_name}'; "
          f"best #{result.best_number}, {result.objective} = {result.best_value:.6g}")
    print(f"median over seeds {result.seeds[0]}..{result.seeds[-1]}:")
    print(format_comparison(result))
    if result.tuned.value != result.best_value:
        print(f"warning: the overlay replays to {result.tuned.value!r}, not the best trial's "
              f"{result.best_value!r}", file=sys.stderr)
    print(f"overlay: {result.overlay_path}\ntrials: {result.history_path}\nsummary: {result.summary_path}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``tune`` subcommand to the ``ecpid`` parser."""
    p = subparsers.add_parser(
        "tune", help="tune a controller's parameters with Optuna (resumable; writes a tuned overlay)",
        description="Minimise an objective over a controller's parameters with Optuna's seeded TPE "
                    "sampler; each trial is the median over seeds 0..K-1. The study is stored, so the "
                    "same command continues an interrupted one; --trials counts all finished trials.")
    p.add_argument("scenario", metavar="SCENARIO", help="shipped name or path to a .toml")
    p.add_argument("--controller", required=True, metavar="NAME", help="the scenario's controller to tune")
    p.add_argument("--name", metavar="NAME", help="name of the tuned controller (default: <controller>_tuned)")
    p.add_argument("--objective", choices=OBJECTIVES, default="itae",
                   help="itae: normalised ITAE summed over loops; step: settling time + "
                        f"{OVERSHOOT_WEIGHT:g} s per %% overshoot (default: itae)")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS, metavar="N",
                   help=f"finished trials in total, including earlier runs (default: {DEFAULT_TRIALS})")
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="K",
                   help=f"each trial is the median over seeds 0..K-1 (default: {DEFAULT_SEEDS})")
    p.add_argument("--storage", metavar="URL",
                   help="Optuna storage URL (default: sqlite:///DIR/<study>/study.db)")
    p.add_argument("--study", metavar="NAME", help="study name (default: <scenario>-<name>-<objective>)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="trials evaluated at a time, in worker processes (default: 1)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--sampler-seed", type=int, default=0, metavar="S", help="TPE sampler seed (default: 0)")
    p.add_argument("--set", action="append", metavar="KEY.PATH=VALUE",
                   help="override any scenario value, as for ecpid run; repeatable")
    p.add_argument("--overlay", action="append", metavar="FILE",
                   help="TOML file merged on top of the scenario, as for ecpid run; repeatable")
    p.set_defaults(handler=cmd_tune)
    return p


__all__ = ["OBJECTIVES", "DIVERGED_SCORE", "ERROR_SCORE", "OVERSHOOT_WEIGHT", "Evaluation", "Parameter",
           "SearchSpace", "TrialEvaluator", "TuneResult", "add_parser", "check_objective", "evaluate",
           "format_comparison", "history_rows", "open_storage", "overlay_text", "score", "setpoint_range",
           "tune", "tune_command"]
