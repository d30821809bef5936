"""A small figure per verdict: the per-seed values on each plant (columns) and loop
(rows), the baseline's beside them, the rule's bound, and the seeds without a value
drawn at the top edge (never: triangle, diverged: cross).

Drawn with matplotlib's object API (``matplotlib.figure.Figure`` rendered by Agg), so
nothing needs a display and no global pyplot state is touched.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecpid.sim.schema import Scenario
from ecpid.studies.audit.evidence import unit_of
from ecpid.studies.audit.result import Verdict
from ecpid.studies.audit.rules import plant_label
from ecpid.studies.audit.samples import Sample
from ecpid.studies.audit.statistics import DIVERGED, NEVER, OK

FIGURE_DPI = 90
_COLORS = ("#1f77b4", "#d62728")


def figure_name(verdict: Verdict) -> str:
    return f"{verdict.id}-{verdict.target.controller}.png"


def _draw(ax, sample: Sample, color: str, label: str, offset: float, top: float) -> None:
    x = np.arange(len(sample.seeds)) + offset
    ok = sample.status == OK
    if ok.any():
        ax.plot(x[ok], sample.values[ok], "o", ms=3.5, color=color, label=label,
                mfc=color if offset <= 0 else "none")
    for status, marker, what in ((NEVER, "^", "never"), (DIVERGED, "x", "diverged")):
        mask = sample.status == status
        if mask.any():
            ax.plot(x[mask], np.full(mask.sum(), top), marker, ms=5, color=color, clip_on=False,
                    label=f"{label}: {what} ({int(mask.sum())})")


def _limits(values: list[np.ndarray], bounds: list[float]) -> tuple[float, float, bool]:
    data = np.concatenate([v[np.isfinite(v)] for v in values] + [np.array(bounds, float)])
    if not data.size:
        return 0.0, 1.0, False
    lo, hi = float(data.min()), float(data.max())
    log = lo > 0 and hi / lo > 100.0
    if log:
        return lo / 1.5, hi * 1.5, True
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi) * 0.1, 1e-9)
    return lo - pad, hi + pad, False


def verdict_figure(verdict: Verdict, scenario: Scenario, folder: Path) -> str:
    """Draw ``verdict``'s figure (``scenario``: what it was judged on, for units) into
    ``folder``; returns the file name."""
    from matplotlib.figure import Figure  # heavy optional import: only a report draws figures

    target, rule = verdict.target, verdict.target.claim.rule
    plants = list(verdict.plants)
    keys = list(next(iter(verdict.plants.values())).loops)
    fig = Figure(figsize=(3.4 * len(plants), 2.3 * len(keys)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(keys), len(plants), squeeze=False))
    for col, plant in enumerate(plants):
        result = verdict.plants[plant]
        for row, key in enumerate(keys):
            ax = axes[row, col]
            mine, base = result.samples[key]
            samples = [(mine, target.controller)] + ([(base, target.baseline)] if base is not None else [])
            if rule.form == "divergence":
                values = [(s.status == DIVERGED).astype(float) for s, _ in samples]
                lo, hi, log = -0.1, 1.1, False
                for (s, name), v, color in zip(samples, values, _COLORS):
                    ax.plot(np.arange(len(s.seeds)), v, "o", ms=3.5, color=color, label=name)
                ax.set_yticks([0, 1], ["ran", "diverged"])
            else:
                bounds = [b for b in (rule.max, rule.min, rule.near) if b is not None]
                if rule.form == "reference":
                    bounds += [rule.near * (1 - rule.rel), rule.near * (1 + rule.rel)]
                lo, hi, log = _limits([s.values for s, _ in samples], bounds)
                top = hi
                for i, ((s, name), color) in enumerate(zip(samples, _COLORS)):
                    _draw(ax, s, color, name, -0.15 if i == 0 and len(samples) > 1 else (0.15 if i else 0.0), top)
                for bound in (rule.max, rule.min):
                    if bound is not None:
                        ax.axhline(bound, color="k", ls="--", lw=0.9, label=f"{rule.stat} bound")
                if rule.form == "reference":
                    ax.axhspan(rule.near * (1 - rule.rel), rule.near * (1 + rule.rel), color="0.85", zorder=0,
                               label=f"reported {rule.near:g} +-{100 * rule.rel:g} %")
                if log:
                    ax.set_yscale("log")
                ax.set_ylim(lo, hi)
                unit = unit_of(scenario, key, rule.metric)
                ax.set_ylabel(f"{rule.metric}" + (f" ({unit})" if unit else ""), fontsize=7)
            n = len(mine.seeds)
            ax.set_xlim(-0.7, n - 0.3)
            ax.set_xlabel("seed", fontsize=7)
            ax.tick_params(labelsize=6)
            ax.grid(alpha=0.3)
            ax.set_title(f"{plant_label(plant)}, {key}: {result.loops[key].outcome}", fontsize=8)
            ax.legend(fontsize=5, loc="best")
    fig.suptitle(f"{verdict.id}: {target.controller} on {target.claim.scenario}", fontsize=9)
    name = figure_name(verdict)
    fig.savefig(folder / name, dpi=FIGURE_DPI)
    return name
