"""Step metrics per setpoint segment and the error after the plant step: functions of arrays.

A segment is a control-step index range ``[start, stop)`` over which the setpoint is
constant. :func:`step_segments` measures each one that steps (its target differs from
the measurement at its start); :func:`worst_segment_metrics` summarises them the way a
run's loop metrics report them. The scenario-level use (which ranges a scenario's
setpoints make, a run's metrics) is ``ecpid.experiment.metrics``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ecpid.analysis import metrics as _metrics

#: Step metrics a loop reports as the worst over its segments (largest; NaN if any is NaN).
WORST_OF = ("rise_time", "settling_time", "overshoot_pct", "undershoot_pct")


def step_segments(t: np.ndarray, measured: np.ndarray, setpoint: np.ndarray,
                  bounds: Sequence[tuple[int, int]]) -> list[dict]:
    """``step_info`` of every segment in ``bounds`` (index ranges into the arrays) that
    holds at least two samples and steps, with its ``start``/``end`` times (s), ``y0``
    and ``target``; a segment whose target equals its first measurement is no step."""
    n = len(measured)
    segments = []
    for start, stop in bounds:
        stop = min(stop, n)
        if stop - start < 2:
            continue
        y = measured[start:stop]
        target = float(setpoint[start])
        if abs(target - y[0]) <= 1e-9 * max(1.0, abs(target)):
            continue
        info = _metrics.step_info(t[start:stop], y, y0=float(y[0]), yfinal=target)
        segments.append({"start": float(t[start]), "end": float(t[stop - 1]),
                         "y0": float(y[0]), "target": target, **info})
    return segments


def worst_segment_metrics(segments: Sequence[dict]) -> dict[str, float | None]:
    """A loop's step metrics from its segments: the worst (largest) rise time, settling
    time, overshoot and undershoot (NaN if any segment never rose or settled), the last
    segment's peak, peak time and steady-state error; None for all without a segment."""
    values: dict[str, float | None] = {}
    for metric in _metrics.STEP_METRICS:
        column = [seg[metric] for seg in segments]
        if not column:
            values[metric] = None
        elif metric in WORST_OF:
            values[metric] = math.nan if any(math.isnan(v) for v in column) else max(column)
        else:
            values[metric] = column[-1]
    return values


def after_step_error(setpoint: np.ndarray, measured: np.ndarray, angle: bool) -> np.ndarray:
    """``setpoint(t_k) - measured(t_{k+1})`` for k = 0 .. n-2; wrapped to (-pi, pi] for
    an angle loop."""
    error = setpoint[:-1] - measured[1:]
    if angle:
        error = np.pi - np.mod(np.pi - error, 2.0 * np.pi)
    return error
