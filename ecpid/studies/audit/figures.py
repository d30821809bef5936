"""A small figure per claim: the per-seed values of each of its controllers (and the
baseline) on each plant (columns) and loop (rows), the rule's bound, and the seeds
without a value at the top edge (never: triangle, diverged: cross).

Drawn with matplotlib's object API (``matplotlib.figure.Figure`` rendered by Agg), so
nothing needs a display and no global pyplot state is touched. A figure whose data
did not change since it was drawn (``figures.json`` keeps a digest of each) is kept.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ecpid.files import write_json
from ecpid.resources import __version__
from ecpid.sim.schema import Scenario
from ecpid.studies.audit.evidence import unit_of
from ecpid.studies.audit.result import Verdict
from ecpid.studies.audit.samples import Sample
from ecpid.studies.audit.statistics import DIVERGED, NEVER, OK

FIGURE_DPI = 100
DIGESTS = "figures.json"
_COLORS = ("#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
_BASELINE_COLOR = "#d62728"


def figure_name(claim_id: str) -> str:
    return f"claim-{claim_id}.png"


def _series(verdicts: Sequence[Verdict], plant: str, key: str) -> list[tuple[str, Sample, str, bool]]:
    """``(name, sample, color, is_baseline)`` drawn in one panel: each controller, then the baseline."""
    out = [(v.target.controller, v.plants[plant].samples[key][0], _COLORS[i % len(_COLORS)], False)
           for i, v in enumerate(verdicts) if plant in v.plants]
    base = next((v for v in verdicts if plant in v.plants and v.target.baseline is not None), None)
    if base is not None:
        out.append((base.target.baseline, base.plants[plant].samples[key][1], _BASELINE_COLOR, True))
    return out


def _limits(values: list[np.ndarray], bounds: list[float]) -> tuple[float, float, bool]:
    data = np.concatenate([v[np.isfinite(v)] for v in values] + [np.array(bounds, float)])
    if not data.size:
        return 0.0, 1.0, False
    lo, hi = float(data.min()), float(data.max())
    if lo > 0 and hi / lo > 100.0:
        return lo / 1.5, hi * 1.5, True
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi) * 0.1, 1e-9)
    return lo - pad, hi + pad, False


def _digest(verdicts: Sequence[Verdict], document: dict) -> str:
    text = json.dumps({"version": __version__, "claim": verdicts[0].target.claim.model_dump(mode="json"),
                       "values": document, "outcomes": [v.verdict for v in verdicts]}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def claim_figure(verdicts: Sequence[Verdict], scenario: Scenario, labels: dict[str, str], folder: Path) -> str:
    """Draw the figure of one claim's verdicts (``scenario``: what they were judged on,
    for units; ``labels``: the plants' names) into ``folder``; returns the file name."""
    from matplotlib.figure import Figure  # heavy optional import: only a report draws figures

    claim = verdicts[0].target.claim
    rule = claim.rule
    plants = list(dict.fromkeys(p for v in verdicts for p in v.plants))
    keys = list(next(iter(verdicts[0].plants.values())).loops)
    width, height = 3.3 * len(plants), 1.9 * len(keys) + 0.6
    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(left=0.7 / width * 1.4, right=0.98, bottom=0.45 / height, top=1 - 0.45 / height,
                        wspace=0.3, hspace=0.55)
    axes = np.atleast_2d(fig.subplots(len(keys), len(plants), squeeze=False))
    for col, plant in enumerate(plants):
        for row, key in enumerate(keys):
            ax = axes[row, col]
            series = _series(verdicts, plant, key)
            offsets = np.linspace(-0.2, 0.2, len(series)) if len(series) > 1 else [0.0]
            if rule.form == "divergence":
                lo, hi = -0.15, 1.15
                for (name, s, color, _), dx in zip(series, offsets):
                    ax.plot(np.arange(len(s.seeds)) + dx, (s.status == DIVERGED).astype(float), "o", ms=3,
                            color=color, label=name)
                ax.set_yticks([0, 1], ["ran", "diverged"])
            else:
                bounds = [b for b in (rule.max, rule.min) if b is not None]
                if rule.form == "reference":
                    bounds += [rule.near * (1 - rule.rel), rule.near * (1 + rule.rel)]
                lo, hi, log = _limits([s.values for _, s, _, _ in series], bounds)
                for (name, s, color, base), dx in zip(series, offsets):
                    x = np.arange(len(s.seeds)) + dx
                    ok = s.status == OK
                    ax.plot(x[ok], s.values[ok], "s" if base else "o", ms=3, color=color,
                            mfc="none" if base else color, label=name + (" (baseline)" if base else ""))
                    for status, marker in ((NEVER, "^"), (DIVERGED, "x")):
                        mask = s.status == status
                        if mask.any():
                            ax.plot(x[mask], np.full(mask.sum(), hi), marker, ms=4, color=color, clip_on=False)
                for bound in (rule.max, rule.min):
                    if bound is not None:
                        ax.axhline(bound, color="k", ls="--", lw=0.8)
                if rule.form == "reference":
                    ax.axhspan(rule.near * (1 - rule.rel), rule.near * (1 + rule.rel), color="0.88", zorder=0)
                if log:
                    ax.set_yscale("log")
                ax.set_ylim(lo, hi)
                unit = unit_of(scenario, key, rule.metric)
                ax.set_ylabel(rule.metric + (f" ({unit})" if unit else ""), fontsize=6)
            n = max(len(s.seeds) for _, s, _, _ in series)
            ax.set_xlim(-0.7, n - 0.3)
            ax.tick_params(labelsize=5)
            ax.grid(alpha=0.3)
            outcomes = ", ".join(v.plants[plant].loops[key].outcome for v in verdicts if plant in v.plants)
            ax.set_title(f"{labels.get(plant, plant)}, {key}: {outcomes}", fontsize=6)
            if row == len(keys) - 1:
                ax.set_xlabel("seed", fontsize=6)
    axes[0, 0].legend(fontsize=5, loc="upper left", framealpha=0.7)
    marks = "" if rule.form == "divergence" else " (top edge: ^ never, x diverged; dashed: bound)"
    fig.suptitle(f"{claim.id} on {claim.scenario}: per seed{marks}", fontsize=7)
    name = figure_name(claim.id)
    fig.savefig(folder / name, dpi=FIGURE_DPI)
    return name


def claim_figures(groups: dict[str, list[Verdict]], scenarios: dict[str, Scenario], documents: dict[str, dict],
                  labels: dict[str, str], folder: Path) -> dict[str, str]:
    """Every claim's figure (``groups``: claim id -> its verdicts; ``documents``: claim
    id -> its ``values.json`` entries), redrawn only where its data changed."""
    path = folder / DIGESTS
    try:
        drawn = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        drawn = {}
    names = {}
    for claim_id, verdicts in groups.items():
        digest = _digest(verdicts, documents[claim_id])
        name = figure_name(claim_id)
        if drawn.get(name) != digest or not (folder / name).is_file():
            claim_figure(verdicts, scenarios[claim_id], labels, folder)
            drawn[name] = digest
        names[claim_id] = name
    write_json(path, drawn)
    return names
