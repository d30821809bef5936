"""The per-seed values a claim is judged on, read from the stored runs of a sweep."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ecpid.sim.results import ControllerRun
from ecpid.studies.audit.statistics import DIVERGED, FAILED, NEVER, OK


@dataclass(frozen=True)
class Sample:
    """One controller's results over the seeds for one claim, plant and loop (or loops
    combined): ``values[i]`` of seed ``seeds[i]`` where ``status[i]`` is OK, else NaN."""

    seeds: tuple[int, ...]
    values: np.ndarray
    status: np.ndarray

    def count(self, status: int) -> int:
        return int(np.count_nonzero(self.status == status))

    @property
    def judged(self) -> int:
        """Seeds whose run did not fail (diverged runs are judged: as the worst)."""
        return len(self.seeds) - self.count(FAILED)


def loop_key(loops: Sequence[str]) -> str:
    """The name of a claim's loop entry: the loop, or ``a+b`` for loops combined."""
    return "+".join(loops)


def run_value(run: ControllerRun, loop: str, metric: str, segment: int | None) -> float | None:
    """``metric`` of ``loop`` in ``run`` (of its ``segment``-th setpoint step, else the
    loop's summary); None when it has no value (never rose or settled, no such step)."""
    if segment is None:
        value = run.metrics.get(loop, {}).get(metric)
    else:
        steps = run.segments.get(loop) or []
        value = steps[segment].get(metric) if segment < len(steps) else None
    if value is None or not math.isfinite(value):
        return None
    return float(value)


def sample(runs: Sequence[tuple[int, ControllerRun | None]], loops: Sequence[str], metric: str | None,
           segment: int | None = None, combine: str | None = None) -> Sample:
    """The sample of ``runs`` (``(seed, run)``, run None when it failed) on ``loops``:
    one per loop unless ``combine`` (``rms``: root of the sum of squares of the loops'
    values; any loop without a value gives none). ``metric`` None: divergence only."""
    seeds, values, status = [], [], []
    for seed, run in runs:
        seeds.append(int(seed))
        if run is None:
            values.append(math.nan), status.append(FAILED)
            continue
        if run.diverged:
            values.append(math.nan), status.append(DIVERGED)
            continue
        if metric is None:
            values.append(math.nan), status.append(OK)
            continue
        parts = [run_value(run, loop, metric, segment) for loop in loops]
        if any(v is None for v in parts):
            values.append(math.nan), status.append(NEVER)
            continue
        value = math.sqrt(sum(v * v for v in parts)) if combine == "rms" else parts[0]
        values.append(value), status.append(OK)
    return Sample(tuple(seeds), np.array(values, float), np.array(status, np.int8))
