"""A candidate's evaluation over seeds, and the worker processes that compute them.

A trial runs the scenario at seeds ``0..K-1`` (the scenario's seed is overridden) and its
value is the median of the K scores (``statistics.median_high``: for an even K the upper
middle value, so half the seeds diverging scores as diverged). For EC-PIDUNN the seed
draws the untrained network's weights, so the result describes the method, not one lucky
draw; PID runs differ only in the scenario's noise, and a candidate with no random parts
(``Runner.alike``) runs at the first seed only, its score standing for every seed. The
runs are made by ``study.evaluate`` and ``study.TrialRunner``; this module needs no
simulation.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, field
from collections.abc import Callable
from typing import Protocol

from ecpid.compiled import compile_from_now
from ecpid.studies.backends import Backend, InProcess, ProcessPool


def _sort_key(value: float) -> float:
    """NaN as infinity, so that it sorts last."""
    return math.inf if math.isnan(value) else value


@dataclass
class Evaluation:
    """One controller at several seeds: per-seed scores, divergence, errors and metrics
    (``metrics[i][loop][metric]``, ``{}`` where the run raised); ``wall_s`` in s."""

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


@dataclass(frozen=True)
class Scored:
    """One run of a candidate: its score, whether it diverged, the error it raised (None
    if none) and its metrics (``{}`` where it raised)."""

    score: float
    diverged: bool
    error: str | None
    metrics: dict


def run_seeds(seeds: list[int], alike: bool) -> list[int]:
    """The seeds a candidate runs at: the first only if its runs are ``alike`` at every seed."""
    return list(seeds[:1] if alike else seeds)


def collect(seeds: list[int], scored: list[Scored], wall_s: float = 0.0) -> Evaluation:
    """The evaluation of a candidate from its runs at ``seeds``, in seed order, or from
    its one run for all of them (:func:`run_seeds`)."""
    if len(scored) == 1:
        scored = scored * len(seeds)
    return Evaluation(seeds=list(seeds), scores=[r.score for r in scored], diverged=[r.diverged for r in scored],
                      errors=[r.error for r in scored], metrics=[r.metrics for r in scored], wall_s=wall_s)


class Runner(Protocol):
    """What runs candidates (a picklable object, for worker processes)."""

    def __call__(self, pairs: list[tuple[dict, int]]) -> list[Scored]:
        """The score of each (candidate table, seed) pair, in order."""

    def alike(self, entry: dict) -> bool:
        """Whether candidate ``entry``'s runs are the same at every seed (run once)."""

# Each worker process holds one runner, sent once when it starts.
_WORKER: Runner | None = None


def _init_worker(runner: Runner) -> None:
    """Keep ``runner`` in this worker process (the pool's initializer), whose kernels
    compile from its first run: it runs trial after trial (``compiled.compile_from_now``)."""
    global _WORKER
    _WORKER = runner
    compile_from_now()


def _worker_run(pairs: list[tuple[dict, int]]) -> list[Scored]:
    """Run ``pairs`` with this worker's runner (a module-level function: picklable)."""
    return _WORKER(pairs)


class Workers(Backend):
    """``processes`` worker processes (the sweeps' local pool), or the calling process for
    one, that run candidate tables at ``seeds`` with ``runner``: the runs of all the
    tables of a call are shared out among them, so a trial's seeds use every core
    whatever the number of trials in flight (and each run's numbers are its own). A call
    of a single run makes it in the calling process.

    A context manager, like the backends: leaving it by an exception (Ctrl-C) ends the
    workers at once, leaving it normally lets them finish.
    """

    def __init__(self, processes: int, runner: Runner, seeds: list[int]):
        self.seeds = list(seeds)
        self.processes = processes
        self.runner = runner
        # One process is this one: map then runs every call here.
        self.pool = (ProcessPool(processes, initializer=_init_worker, initargs=(runner,)) if processes > 1
                     else InProcess())

    def map(self, entries: list[dict]) -> list[Evaluation]:
        """The evaluations of ``entries``, in their order."""
        started = time.perf_counter()
        seeds = [run_seeds(self.seeds, self.runner.alike(entry)) for entry in entries]
        pairs = [(entry, seed) for entry, run in zip(entries, seeds) for seed in run]
        # Here: a single run gains nothing from a worker's round trip, and one process is this one.
        scored = iter(self.runner(pairs) if len(pairs) == 1 or self.processes == 1 else self.share(_worker_run, pairs))
        wall = time.perf_counter() - started
        return [collect(self.seeds, [next(scored) for _ in run], wall) for run in seeds]

    def share(self, function: Callable[[list], list], items: list) -> list:
        """``function`` (picklable) over ``items`` in one chunk per worker, the results in
        order (in this process where there is one)."""
        size = -(-len(items) // self.processes)
        chunks = [items[i:i + size] for i in range(0, len(items), size)]
        return [r for chunk in self.pool.map(function, chunks) for r in chunk]

    def close(self, *, clean: bool) -> None:
        """End the workers: wait for them if ``clean``, else terminate them."""
        self.pool.close(clean=clean)
