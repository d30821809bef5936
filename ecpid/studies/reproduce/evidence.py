"""The evidence a reproduction report is written from: the audit of the claims, the
study runs and their numbers.

A :class:`Record` is one controller's run of one scenario on one plant, read straight
from the run's :class:`~ecpid.sim.results.ControllerRun`; a metric that does not exist
(never rose or settled) is NaN, and :func:`~ecpid.studies.audit.evidence.cell` writes it
as what it means, never "nan".
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ecpid.analysis.metrics import combined_rms as pointing_rms
from ecpid.analysis.summary import SUMMARY_METRICS, spread
from ecpid.sim.results import ControllerRun, ScenarioResult
from ecpid.studies.audit.evidence import cell, finite
from ecpid.studies.audit.result import AuditResult
from ecpid.studies.reproduce.settings import Settings
from ecpid.studies.reproduce.studies import Paper

#: A record's step metrics come from this setpoint step of each loop (the first: the
#: only one every controller starts from the same state), Table 2's as the paper's.
TABLE_SEGMENT = 0
#: The step metrics a record takes from that segment.
STEP_KEYS = ("rise_time", "settling_time", "overshoot_pct")
#: What a missing step metric means, in a report cell.
MISSING = {"rise_time": "not reached", "settling_time": "not settled", "overshoot_pct": "n/a"}

__all__ = ["MISSING", "STEP_KEYS", "TABLE_SEGMENT", "Record", "Reproduction", "Sweep", "cell", "combined",
           "combined_rms", "finite", "grid_cell", "headline", "robustness_values", "sensitivity_values"]


def grid_cell(value: float, unit: str, missing: str) -> str:
    """A sensitivity grid value (:func:`sensitivity_values`): -inf is "diverged"."""
    if value == -np.inf:
        return "diverged"
    return cell(value, unit, missing)


def combined_rms(*rms: float | None) -> float | None:
    """The pointing error of several axes: ``analysis.metrics.combined_rms``; None if one is missing."""
    if not all(finite(v) for v in rms):
        return None
    return pointing_rms(*rms)


def _nan(value) -> float:
    """A metric as a float: None (never rose or settled, or not stored) becomes NaN."""
    return math.nan if value is None else float(value)


@dataclass
class Record:
    """One controller's run of one scenario on one plant, reduced to its numbers.

    ``metrics[loop]`` holds the step metrics of the Table 2 segment (:data:`TABLE_SEGMENT`;
    NaN: never rose or settled; absent when the loop has no step) and the whole-run
    tracking metrics; empty when the run diverged or failed.
    """

    scenario: str
    plant: str
    controller: str
    seed: int
    diverged: bool
    diverged_at: float | None  # s
    reason: str | None
    metrics: dict[str, dict[str, float]]
    error: str | None = None
    values: dict[str, Any] = field(default_factory=dict)  # swept key path -> value

    @classmethod
    def of(cls, scenario: str, plant: str, run: ControllerRun, *, seed: int,
           values: Mapping[str, Any] | None = None) -> Record:
        """The record of ``run`` (in memory, or read from a store without traces)."""
        metrics: dict[str, dict[str, float]] = {}
        if not run.diverged:
            for loop, loop_metrics in run.metrics.items():
                entry = {m: _nan(v) for m, v in loop_metrics.items() if m not in STEP_KEYS}
                segments = run.segments.get(loop) or []
                if len(segments) > TABLE_SEGMENT:
                    entry.update({m: _nan(segments[TABLE_SEGMENT].get(m)) for m in STEP_KEYS})
                metrics[loop] = entry
        return cls(scenario, plant, run.name, seed, bool(run.diverged), run.diverged_at, run.reason,
                   metrics, values=dict(values or {}))

    @classmethod
    def failed(cls, scenario: str, plant: str, controller: str, *, seed: int, error: str,
               values: Mapping[str, Any] | None = None) -> Record:
        """The record of a run that raised, or was not run (``error`` says which)."""
        return cls(scenario, plant, controller, seed, False, None, None, {}, error=error,
                   values=dict(values or {}))

    def get(self, loop: str, metric: str) -> float | None:
        """The metric, None when the run diverged, failed or the loop has no step."""
        return self.metrics.get(loop, {}).get(metric)


def describe_divergence(record: Record) -> str:
    return f"diverged at {record.diverged_at:.3g} s ({record.reason})"


def combined(record: Record | None, loops: Sequence[str]) -> float | None:
    """The loops' RMS errors combined (the pointing error of several axes); None for a
    diverged, failed or missing run."""
    if record is None or record.diverged or record.error:
        return None
    values = [record.get(loop, "rms_error") for loop in loops]
    if not all(finite(v) for v in values):
        return None
    return pointing_rms(*values)


@dataclass
class Sweep:
    """A finished sweep over every available plant: its records (plant, then table
    order), folder and run counts; ``levels`` names the points of a robustness sweep."""

    name: str
    scenario: str
    records: list[Record]
    folder: Path | None
    computed: int
    cached: int
    failed: int
    levels: tuple[tuple[str, float, Any], ...] = ()  # (kind, level, swept disturbances)

    def summary(self, plant: str, loops: Sequence[str]) -> dict[str, dict]:
        """Per controller on ``plant``, in the shape of :func:`ecpid.analysis.summary.summarize`:
        ``runs``, ``failed``, ``diverged``, ``diverged_fraction`` and per loop and summary
        metric the spread of the records' values (step metrics of the Table 2 segment)."""
        records = [r for r in self.records if r.plant == plant]
        summary: dict[str, dict] = {}
        for controller in dict.fromkeys(r.controller for r in records):
            mine = [r for r in records if r.controller == controller]
            ok = [r for r in mine if r.error is None]
            diverged = sum(r.diverged for r in ok)
            stats = {loop: {m: spread(r.get(loop, m) for r in mine) for m in SUMMARY_METRICS}
                     for loop in loops}
            summary[controller] = {"runs": len(mine), "failed": len(mine) - len(ok), "diverged": diverged,
                                   "diverged_fraction": diverged / len(ok) if ok else None, "loops": stats}
        return summary


@dataclass
class Reproduction:
    """Everything the report is written from: the audit of the claims and the studies."""

    settings: Settings
    paper: Paper
    audit: AuditResult
    controllers: list[str]  # every controller of the studied scenarios, in order
    runs: dict[tuple[str, str], ScenarioResult] = field(default_factory=dict)  # (scenario, plant), with traces
    records: dict[tuple[str, str, str], Record] = field(default_factory=dict)  # (scenario, plant, controller)
    paths: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    seeds: dict[str, Sweep] = field(default_factory=dict)  # by scenario: the audit's runs over the seeds
    sensitivity: dict[str, Sweep] = field(default_factory=dict)  # by controller
    sensitivity_base: dict[str, float] = field(default_factory=dict)  # controller -> its rho0[0]
    robustness: dict[str, Sweep] = field(default_factory=dict)  # by scenario
    wall_time_s: float = 0.0
    # The authors' error sampling on the twin: (scenario, controller) -> record.
    after_step: dict[tuple[str, str], Record] = field(default_factory=dict)
    # ``ecpid analyze`` entries: (scenario, variant) -> {controller: entry} (experiment.linear).
    analysis: dict[tuple[str, str], dict] = field(default_factory=dict)
    # Control-period study: scenario -> sweep over physics.control_period (records' plant is
    # the variant); (scenario, variant, period, controller) -> worst spectral radius.
    periods: dict[str, Sweep] = field(default_factory=dict)
    period_radius: dict[tuple[str, str, float, str], float | None] = field(default_factory=dict)

    @property
    def verdicts(self):
        return self.audit.verdicts

    def record(self, scenario: str, plant: str, controller: str) -> Record | None:
        return self.records.get((scenario, plant, controller))


# ---------------------------------------------------------- views shared by figures and text


def sensitivity_values(rep: Reproduction, controller: str, plant: str, metric: str) -> np.ndarray:
    """Grid (tau rows, rho0-scale columns) of the worse loop's ``metric``; NaN where it
    does not exist; -inf marks a diverged or failed run."""
    sweep = rep.sensitivity[controller]
    tau_key, rho_key = f"controllers.{controller}.tau", f"controllers.{controller}.rho0"
    taus = [float(t) for t in rep.paper.tau]
    scales = list(rep.paper.rho0_scales)
    base = rep.sensitivity_base[controller]
    grid = np.full((len(taus), len(scales)), np.nan)
    for r in sweep.records:
        if r.plant != plant:
            continue
        i = _nearest(taus, float(r.values[tau_key]))
        j = _nearest(scales, float(r.values[rho_key][0]) / base)
        if r.diverged or r.error:
            grid[i, j] = -np.inf
            continue
        values = [r.get(loop, metric) for loop in r.metrics]
        grid[i, j] = max(values) if all(finite(v) for v in values) else np.nan
    return grid


def _nearest(options: list[float], value: float) -> int:
    return int(np.argmin([abs(o - value) for o in options]))


def robustness_values(rep: Reproduction, scenario: str) -> dict:
    """``{(kind, level): {(controller, plant): record}}`` of a robustness sweep (level 0
    of both kinds is the same run)."""
    sweep = rep.robustness[scenario]
    out: dict = {}
    for r in sweep.records:
        for kind, level, value in sweep.levels:
            if value == r.values["disturbances"]:
                out.setdefault((kind, level), {})[r.controller, r.plant] = r
    return out


def headline(rep: Reproduction, record: Record | None, scenario: str, loop: str | None = None) -> float | None:
    """The robustness metric: the loops' RMS combined where the study says so, else one
    loop's RMS; None for a diverged, failed or missing run."""
    if record is None or record.diverged or record.error:
        return None
    entry = rep.paper.studies.robustness.scenarios[scenario]
    if entry.combine == "rms":
        return combined(record, list(record.metrics))
    return record.get(loop, "rms_error")
