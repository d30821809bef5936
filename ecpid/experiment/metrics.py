"""A run's metrics from its traces: per setpoint segment, then summarised per loop.

The error metrics (``ERROR_METRICS``) read the error as ``[metrics] error_sampling``
says: ``"control"`` (default) the error the controller reads at step k,
``setpoint(t_k) - measured(t_k)``; ``"after_step"`` the authors' notebook's,
``setpoint(t_k) - measured(t_{k+1})`` (after the plant step, against the setpoint it
was aimed at), at times t_k for k = 0 .. n-2 (the last step has no sample after it).
Step and control metrics are the same under both.
"""

from __future__ import annotations

from ecpid.analysis import metrics as _metrics
from ecpid.analysis.segments import after_step_error, step_segments, worst_segment_metrics
from ecpid.sim.results import ControllerRun
from ecpid.sim.schema import Scenario


def segment_bounds(scenario: Scenario, loop: str) -> list[tuple[int, int]] | None:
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


def compute_metrics(scenario: Scenario, run: ControllerRun) -> None:
    """Fill ``run.metrics`` and ``run.segments`` from the traces (in place).

    Tracking metrics always; step metrics per setpoint segment whose step is not
    zero, summarised by the worst segment (``analysis.segments.worst_segment_metrics``).
    A diverged run has no metrics (None): its numbers would describe a simulation that
    broke.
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
            error = after_step_error(trace.setpoint, trace.measured, scenario.loops[name].angle)
            after = _metrics.tracking_metrics(t[:-1], error)
            values.update({m: after[m] for m in _metrics.ERROR_METRICS})
        segments = step_segments(t, trace.measured, trace.setpoint, segment_bounds(scenario, name) or [])
        run.segments[name] = segments
        values.update(worst_segment_metrics(segments))
        run.metrics[name] = {k: None if v is None else float(v) for k, v in values.items()}
