"""A candidate's evaluation over seeds, and the worker processes that compute them.

A trial runs the scenario at seeds ``0..K-1`` (the scenario's seed is overridden) and its
value is the median of the K scores (``statistics.median_high``: for an even K the upper
middle value, so half the seeds diverging scores as diverged). For EC-PIDUNN the seed
draws the untrained network's weights, so the result describes the method, not one lucky
draw; PID runs differ only in the scenario's noise. The runs are made by
``study.evaluate`` and ``study.TrialEvaluator``; this module needs no simulation.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field

from ecpid.studies.backends import InProcess, ProcessPool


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


#: What evaluates a candidate table (a ``[controllers.<name>]`` dict): picklable.
Evaluator = Callable[[dict], Evaluation]

# Each worker process holds one evaluator, sent once when it starts.
_WORKER: Evaluator | None = None


def _init_worker(evaluator: Evaluator) -> None:
    """Keep ``evaluator`` in this worker process (the pool's initializer)."""
    global _WORKER
    _WORKER = evaluator


def _worker_evaluate(entry: dict) -> Evaluation:
    """Evaluate ``entry`` with this worker's evaluator (a module-level function: picklable)."""
    return _WORKER(entry)


class Workers:
    """``jobs`` worker processes (the sweeps' local pool) that evaluate candidate tables
    with ``evaluator``, or the calling process for one.

    A context manager: leaving it by an exception (Ctrl-C) ends the workers at once,
    leaving it normally lets them finish.
    """

    def __init__(self, jobs: int, evaluator: Evaluator):
        if jobs > 1:
            self.pool = ProcessPool(jobs, initializer=_init_worker, initargs=(evaluator,))
            self.fn = _worker_evaluate
        else:
            self.pool, self.fn = InProcess(), evaluator

    def map(self, entries: list[dict]) -> list[Evaluation]:
        """The evaluations of ``entries``, in their order."""
        return list(self.pool.map(self.fn, entries))

    def close(self, *, clean: bool) -> None:
        """End the workers: wait for them if ``clean``, else terminate them."""
        self.pool.close(clean=clean)

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.close(clean=exc_type is None)
        return False
