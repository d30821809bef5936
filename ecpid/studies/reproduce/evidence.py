"""The evidence a reproduction report is written from: its runs, their numbers, its verdicts.

A :class:`Record` is one controller's run of one scenario on one plant, read straight
from the run's :class:`~ecpid.sim.results.ControllerRun`; a metric that does not exist
(never rose or settled) is NaN, and :func:`cell` writes it as what it means, never "nan".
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
from ecpid.studies.reproduce.settings import PAN_TILT_SCENARIO, PLANTS, SENSITIVITY_SCENARIO, Settings

#: Table 2 uses this segment of each loop: the first with a non-zero step.
TABLE_SEGMENT = 0
#: The step metrics a record takes from that segment.
STEP_KEYS = ("rise_time", "settling_time", "overshoot_pct")
#: What a missing step metric means, in a report cell.
MISSING = {"rise_time": "not reached", "settling_time": "not settled", "overshoot_pct": "n/a"}


def finite(value) -> bool:
    return value is not None and math.isfinite(value)


def cell(value, unit: str = "", missing: str = "n/a") -> str:
    """A metric for the report and the verdicts: 3 significant digits and unit, or ``missing``.

    The report's own format (not :func:`ecpid.text.format_number`, which gives 4 digits
    and "NaN"): every number of the markdown and of the verdicts' evidence goes through it.
    """
    if not finite(value):
        return missing
    return f"{value:.3g} {unit}".rstrip()


def grid_cell(value: float, unit: str, missing: str) -> str:
    """A sensitivity grid value (:func:`sensitivity_values`): -inf is "diverged"."""
    if value == -np.inf:
        return "diverged"
    return cell(value, unit, missing)


def combined_rms(pan: float | None, tilt: float | None) -> float | None:
    """Pan-tilt pointing error: ``analysis.metrics.combined_rms`` of the two axes; None if missing."""
    if not (finite(pan) and finite(tilt)):
        return None
    return pointing_rms(pan, tilt)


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


def pan_tilt_rms(record: Record | None) -> float | None:
    """RMS pointing error over both axes (rad); None for a diverged, failed or missing run."""
    if record is None or record.diverged or record.error:
        return None
    return combined_rms(record.get("pan", "rms_error"), record.get("tilt", "rms_error"))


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
    #: Car claims: the verdict with the car's other tyre model in MuJoCo's place, else None.
    tyre_variant: str | None = None

    @property
    def tyre_dependence(self) -> str:
        """Whether the verdict depends on the car's tyre model, for the report."""
        if self.tyre_variant is None:
            return "n/a (no car)"
        if self.tyre_variant == self.verdict:
            return "no"
        return f"yes: with contact tyres it {self.tyre_variant}"


@dataclass
class Reproduction:
    """Everything the report is written from."""

    settings: Settings
    plants: dict[str, str | None]  # plant -> None if available, else why not
    controllers: list[str]  # every controller of the direct scenarios, in order
    runs: dict[tuple[str, str], ScenarioResult]  # (scenario, plant) -> the run, with traces
    records: dict[tuple[str, str, str], Record]  # (scenario, plant, controller)
    paths: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]  # (plant, controller) -> car x, y (m)
    seeds: dict[str, Sweep] = field(default_factory=dict)  # by scenario
    sensitivity: dict[str, Sweep] = field(default_factory=dict)  # by controller
    robustness: dict[str, Sweep] = field(default_factory=dict)  # by scenario
    verdicts: list[Verdict] = field(default_factory=list)
    wall_time_s: float = 0.0
    variants: list[str] = field(default_factory=list)  # the car's other tyre model, if run
    # The authors' error sampling on the twin: (scenario, controller) -> record.
    after_step: dict[tuple[str, str], Record] = field(default_factory=dict)
    # ``ecpid analyze`` entries: (scenario, variant) -> {controller: entry} (experiment.linear).
    analysis: dict[tuple[str, str], dict] = field(default_factory=dict)
    # Control-period study: scenario -> sweep over physics.control_period (records' plant is
    # the variant); (scenario, variant, period, controller) -> worst spectral radius.
    periods: dict[str, Sweep] = field(default_factory=dict)
    period_radius: dict[tuple[str, str, float, str], float | None] = field(default_factory=dict)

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


# ---------------------------------------------------------- views shared by figures and text


def sensitivity_values(rep: Reproduction, controller: str, plant: str, metric: str) -> np.ndarray:
    """Grid (tau rows, rho0-scale columns) of the worse loop's ``metric``; NaN where it
    does not exist; -inf marks a diverged or failed run."""
    sweep = rep.sensitivity[controller]
    tau_key, rho_key = f"controllers.{controller}.tau", f"controllers.{controller}.rho0"
    taus = [float(t) for t in rep.settings.tau_values]
    base = _sensitivity_base(rep, controller)
    grid = np.full((len(taus), len(rep.settings.rho0_scales)), np.nan)
    for r in sweep.records:
        if r.plant != plant:
            continue
        i = _nearest(taus, float(r.values[tau_key]))
        j = _nearest(list(rep.settings.rho0_scales), float(r.values[rho_key][0]) / base)
        if r.diverged or r.error:
            grid[i, j] = -np.inf
            continue
        values = [r.get(loop, metric) for loop in r.metrics]
        grid[i, j] = max(values) if all(finite(v) for v in values) else np.nan
    return grid


def _sensitivity_base(rep: Reproduction, controller: str) -> float:
    result = next(res for (s, _), res in rep.runs.items() if s == SENSITIVITY_SCENARIO)
    return float(result.scenario.controllers[controller].options["rho0"][0])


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


def headline(record: Record | None, scenario: str, loop: str | None = None) -> float | None:
    """The robustness metric: pan-tilt RMS over both axes (rad), a car loop's RMS."""
    if record is None or record.diverged or record.error:
        return None
    if scenario == PAN_TILT_SCENARIO:
        return pan_tilt_rms(record)
    return record.get(loop, "rms_error")
