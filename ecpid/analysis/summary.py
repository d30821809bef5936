"""Summaries over many runs (pure numpy): per grid point, controller and loop, the
median and 5-95 % range of the main metrics over the seeds, and how many runs diverged."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

import json
from collections.abc import Mapping

from ecpid.analysis.units import metric_unit
from ecpid.text import DIVERGED, NEVER, NOT_APPLICABLE, format_number, layout_table, legend, with_unit

SUMMARY_METRICS = ("overshoot_pct", "settling_time", "rms_error")
#: Units of the summary metrics that do not depend on the loop (``rms_error`` has the
#: loop's measured unit); and which of them are step metrics (``n/a`` without a step).
STEP_SUMMARY_METRICS = ("overshoot_pct", "settling_time")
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


def summarize_points(rows: Sequence[dict], swept: Sequence[str] = ()) -> list[dict]:
    """:func:`summarize` per grid point: one entry per point (the values of the ``swept``
    columns, in the rows' order) and controller, ``{"point": {key: value}, "controller",
    **summarize's entry}``; seeds of a point are pooled, points never are."""
    groups: dict[str, tuple[dict, list[dict]]] = {}
    for row in rows:
        point = {key: row[key] for key in swept}
        groups.setdefault(json.dumps(point, sort_keys=True, default=str), (point, []))[1].append(row)
    return [{"point": point, "controller": controller, **entry}
            for point, mine in groups.values() for controller, entry in summarize(mine).items()]


def format_summary(points: Sequence[dict], *, units: Mapping[str, str] | None = None,
                   stepped: Sequence[str] | None = None) -> str:
    """The printed summary of :func:`summarize_points`: a row per grid point, controller
    and loop with ``median [5%, 95%]`` of each summary metric over the seeds and the
    runs diverged, units in the headers (one table per unit of the loops: ``units`` maps a
    loop to its measured unit), symbols and counts explained under the tables.
    ``stepped``: the loops with a setpoint step (None: all), the others' step metrics ``n/a``."""
    units = dict(units or {})
    low, high = (f"{p:g}%" for p in SUMMARY_RANGE)
    swept = list(points[0]["point"]) if points else []
    loops = list(dict.fromkeys(loop for entry in points for loop in entry["loops"]))
    kinds: dict[str, list[str]] = {}
    for loop in loops:
        kinds.setdefault(units.get(loop, ""), []).append(loop)
    blocks, cells, partial = [], [], False
    for unit, mine in kinds.items():
        header = [*swept, "controller", "loop", "diverged", *(
            with_unit(m, metric_unit(m, unit, "")) + f" median [{low}, {high}]" for m in SUMMARY_METRICS)]
        rows = []
        for entry in points:
            complete = entry["runs"] - entry["failed"]
            ok = complete - entry["diverged"]
            for loop in mine:
                if loop not in entry["loops"]:
                    continue
                row = [*(_point_cell(entry["point"][k]) for k in swept), entry["controller"], loop,
                       f"{entry['diverged']} of {complete}" if complete else "-"]
                for metric, s in entry["loops"][loop].items():
                    if not complete:
                        cell = "-"
                    elif not ok:
                        cell = DIVERGED
                    elif metric in STEP_SUMMARY_METRICS and stepped is not None and loop not in stepped:
                        cell = NOT_APPLICABLE
                    elif s["median"] is None:
                        cell = NEVER if metric in STEP_SUMMARY_METRICS else "-"
                    else:
                        cell = f"{format_number(s['median'])} [{format_number(s['p5'])}, {format_number(s['p95'])}]"
                        if s["n"] < ok:
                            cell += f" ({s['n']} of {ok})"
                            partial = True
                    row.append(cell)
                rows.append(row)
        blocks.append(layout_table(header, rows))
        cells += rows
    notes = ["diverged: runs that diverged of the runs that finished (failed runs are counted apart); "
             f"medians and the {low}-{high} range are over the seeds of the point, without the diverged runs"]
    if partial:
        notes.append("(k of n): only k of the n runs that did not diverge have the value (the others "
                     "never rose or never settled)")
    explained = legend(cells)
    failed = sum(entry["failed"] for entry in points)
    if failed:
        notes.append(f"{failed} rows have no result, their run failed with an error (see the table's error "
                     "column): they are in no statistic")
    return "\n".join(["\n\n".join(blocks), *notes, *([explained] if explained else [])])


def _point_cell(value) -> str:
    """A swept value as a table cell: a string as itself, anything else as JSON (exact:
    two points never look the same)."""
    return value if isinstance(value, str) else json.dumps(value)
