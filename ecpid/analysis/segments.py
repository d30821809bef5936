"""A run's metrics from its traces: per setpoint segment, then summarised per loop.

Takes a validated scenario and a ``sim.results.ControllerRun`` (duck-typed, so this
floor needs neither); fills ``run.metrics`` and ``run.segments`` in place.

The error metrics (``ERROR_METRICS``) read the error as ``[metrics] error_sampling``
says: ``"control"`` (default) the error the controller reads at step k,
``setpoint(t_k) - measured(t_k)``; ``"after_step"`` the authors' notebook's,
``setpoint(t_k) - measured(t_{k+1})`` (after the plant step, against the setpoint it
was aimed at), at times t_k for k = 0 .. n-2 (the last step has no sample after it).
Step and control metrics are the same under both.
"""

from __future__ import annotations

import math

import numpy as np

from ecpid.analysis import metrics as _metrics


def segment_bounds(scenario, loop: str) -> list[tuple[int, int]] | None:
    """Control-step index ranges of the setpoint's constant segments, or None if the
    setpoint does not step (sinusoids, target tracking)."""
    sp = scenario.loops[loop].setpoint
    if sp.type not in ("constant", "steps", "piecewise"):
        return None
    dt = scenario.physics.control_period
    n = scenario.n_control_steps
    starts = [0] + [int(round(c / dt)) for c in sp.change_times(scenario.duration)]
    starts = sorted({x for x in starts if x < n})
    return list(zip(starts, starts[1:] + [n]))


def compute_metrics(scenario, run) -> None:
    """Fill ``run.metrics`` and ``run.segments`` from the traces (in place).

    Tracking metrics always; step metrics per setpoint segment whose step is not
    zero, summarised by the worst segment (largest rise time, settling time and
    overshoot; NaN if any segment never rose or never settled). A diverged run has
    no metrics (None): its numbers would describe a simulation that broke.
    """
    n = run.steps_done
    for name in scenario.loops:
        if run.diverged or n < 2:
            run.metrics[name] = {m: None for m in (*_metrics.STEP_METRICS, *_metrics.TRACKING_METRICS)}
            run.segments[name] = []
            continue
        trace = run.trimmed(name)
        t = run.time[:n]
        values: dict[str, float | None] = dict(
            _metrics.tracking_metrics(t, trace.error, trace.applied, u_limits=trace.limits))
        if scenario.metrics.error_sampling == "after_step":
            after = _metrics.tracking_metrics(t[:-1], after_step_error(trace, scenario.loops[name].angle))
            values.update({m: after[m] for m in _metrics.ERROR_METRICS})
        segments = []
        for start, stop in segment_bounds(scenario, name) or []:
            stop = min(stop, n)
            if stop - start < 2:
                continue
            y = trace.measured[start:stop]
            target = float(trace.setpoint[start])
            if abs(target - y[0]) <= 1e-9 * max(1.0, abs(target)):
                continue
            info = _metrics.step_info(t[start:stop], y, y0=float(y[0]), yfinal=target)
            segments.append({"start": float(t[start]), "end": float(t[stop - 1]),
                             "y0": float(y[0]), "target": target, **info})
        run.segments[name] = segments
        for metric in _metrics.STEP_METRICS:
            column = [seg[metric] for seg in segments]
            if not column:
                values[metric] = None
            elif metric in ("rise_time", "settling_time", "overshoot_pct", "undershoot_pct"):
                values[metric] = math.nan if any(math.isnan(v) for v in column) else max(column)
            else:  # peak, peak_time, steady_state_error: those of the last segment
                values[metric] = column[-1]
        run.metrics[name] = {k: _clean(v) for k, v in values.items()}


def after_step_error(trace, angle: bool) -> np.ndarray:
    """``setpoint(t_k) - measured(t_{k+1})`` for k = 0 .. n-2 of a trimmed loop trace;
    wrapped to (-pi, pi] for an angle loop."""
    error = trace.setpoint[:-1] - trace.measured[1:]
    if angle:
        error = np.pi - np.mod(np.pi - error, 2.0 * np.pi)
    return error


def _clean(value) -> float | None:
    if value is None:
        return None
    return float(value)
