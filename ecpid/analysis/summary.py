"""Summaries over many runs (pure numpy): per controller and loop, the median and
5-95 % range of the main metrics, and how many runs diverged."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ecpid.text import format_number, layout_table

SUMMARY_METRICS = ("overshoot_pct", "settling_time", "rms_error")
#: The range reported around the median: percentiles (``numpy.percentile``, linear).
SUMMARY_RANGE = (5.0, 95.0)


def spread(values) -> dict:
    """``{"n", "median", "p5", "p95"}`` over the finite values (``SUMMARY_RANGE``
    percentiles); None statistics when there is none."""
    data = np.array([v for v in values if v is not None and math.isfinite(v)])
    if not data.size:
        return {"n": 0, "median": None, "p5": None, "p95": None}
    p5, median, p95 = np.percentile(data, [SUMMARY_RANGE[0], 50.0, SUMMARY_RANGE[1]])
    return {"n": int(data.size), "median": float(median), "p5": float(p5), "p95": float(p95)}


def summarize(rows: Sequence[dict]) -> dict[str, dict]:
    """Per controller: ``runs``, ``failed``, ``diverged``, ``diverged_fraction`` and,
    per loop and summary metric, ``{"n", "median", "p5", "p95"}`` over finite values.

    ``rows`` are sweep table rows (``controller``, ``error``, ``diverged`` and
    ``<loop>.<metric>`` columns); the fraction diverged counts runs without an error.
    """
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
                stats[loop][metric] = spread(row[f"{loop}.{metric}"] for row in mine)
        summary[controller] = {"runs": len(mine), "failed": len(mine) - len(ok), "diverged": diverged,
                               "diverged_fraction": diverged / len(ok) if ok else None, "loops": stats}
    return summary


def format_summary(summary: dict[str, dict]) -> str:
    """The printed summary: per controller and loop, ``median [5%, 95%]`` of each
    summary metric (``n=`` when some runs lack it), then the divergence counts."""
    low, high = (f"{p:g}%" for p in SUMMARY_RANGE)
    stats = []
    for controller, entry in summary.items():
        complete = entry["runs"] - entry["failed"]
        for loop, metrics in entry["loops"].items():
            cells = []
            for s in metrics.values():
                cell = "-" if s["median"] is None else (
                    f"{format_number(s['median'])} [{format_number(s['p5'])}, {format_number(s['p95'])}]")
                cells.append(cell + (f" n={s['n']}" if s["n"] != complete else ""))
            stats.append([controller, loop, *cells])
    status = []
    for controller, entry in summary.items():
        fraction = entry["diverged_fraction"]
        status.append([controller, str(entry["runs"]),
                       "-" if fraction is None else f"{fraction:.3g} ({entry['diverged']})",
                       str(entry["failed"])])
    return "\n".join([
        layout_table(["controller", "loop", *(f"{m} median [{low}, {high}]" for m in SUMMARY_METRICS)], stats),
        "", layout_table(["controller", "runs", "diverged", "failed"], status),
    ])
