"""Step-response and tracking metrics of sampled signals.

Levels are judged on the normalised response ``z = (y - y0) / step`` (0 to 1 whatever
the sign of the step); times are seconds since ``t[0]``; units follow the signal.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.analysis.metrics``).
"""

from __future__ import annotations

import math

import numpy as np

from ecpid.checks import check_finite, check_limits

#: Keys of the dict returned by `step_info`, in order.
STEP_METRICS: tuple[str, ...] = (
    "rise_time",
    "settling_time",
    "overshoot_pct",
    "undershoot_pct",
    "peak",
    "peak_time",
    "steady_state_error",
)

#: Keys of the dict returned by `tracking_metrics`, in order.
TRACKING_METRICS: tuple[str, ...] = (
    "rms_error",
    "iae",
    "ise",
    "itae",
    "max_abs_error",
    "control_rms",
    "control_tv",
    "saturated_fraction",
)

#: The tracking metrics computed from the error alone (the rest need the control).
ERROR_METRICS: tuple[str, ...] = TRACKING_METRICS[:5]

#: Every metric name this module computes.
METRICS: tuple[str, ...] = STEP_METRICS + TRACKING_METRICS

#: Relative tolerance (of the actuator range) within which a control sample
#: counts as saturated: clipping gives the limit exactly, rounding of a
#: recomputed limit does not.
SATURATION_RTOL = 1e-9

# A step no larger than this many rounding errors of the values involved has
# no direction, so no relative metric.
_ZERO_STEP_ULPS = 4.0


def step_info(
    t,
    y,
    *,
    y0: float | None = None,
    yfinal: float | None = None,
    settling_threshold: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
) -> dict[str, float]:
    """Step response characteristics of a sampled response.

    Parameters
    ----------
    t : array_like
        Sample times (s), 1-D, strictly increasing, at least 2 samples.
    y : array_like
        Response samples, same length as `t`.
    y0 : float, optional
        Value the step starts from; default ``y[0]``.
    yfinal : float, optional
        Value the step goes to (the setpoint); default ``y[-1]``.
    settling_threshold : float, optional
        Half-width of the settling band as a fraction of ``|yfinal - y0|``,
        in (0, 1); default 0.02.
    rise_limits : (float, float), optional
        Fractions of the step between which the rise time is measured,
        ``0 <= low < high <= 1``; default (0.1, 0.9).

    Returns
    -------
    dict
        Floats keyed by `STEP_METRICS`. With ``z = (y - y0) / (yfinal - y0)``:

        - ``rise_time`` (s): first time ``z >= rise_limits[1]`` minus first
          time ``z >= rise_limits[0]``, each crossing linearly interpolated
          between samples (at ``t[0]`` if ``z[0]`` is already past it). NaN if
          ``z`` never reaches ``rise_limits[1]``.
        - ``settling_time`` (s since ``t[0]``): the time after which
          ``|z - 1| <= settling_threshold`` for every later sample, linearly
          interpolated where ``z`` enters the band for the last time; 0 if all
          samples are in the band, NaN if the last sample is outside it.
        - ``overshoot_pct`` (%): ``100 * max(z - 1)``, 0 if ``z <= 1``
          throughout.
        - ``undershoot_pct`` (%): ``100 * max(-z)``, 0 if ``z >= 0``
          throughout.
        - ``peak`` (units of `y`): the sample ``y`` at the first largest
          ``z``; signed, so a negative step has a negative peak below
          `yfinal`.
        - ``peak_time`` (s since ``t[0]``): time of that sample.
        - ``steady_state_error`` (units of `y`): ``yfinal - y[-1]``; 0 when
          `yfinal` is left at its default, so pass the setpoint for it to say
          something.

        For a zero step (``|yfinal - y0|`` within a few rounding errors of
        ``max(|y|, |y0|, |yfinal|)``) all fields but ``steady_state_error`` are
        NaN.

    Raises
    ------
    ValueError
        For bad arguments, naming the argument.

    Notes
    -----
    Unlike `control.step_info`, which measures levels from zero as fractions
    of the final value, every level here is a fraction of the step itself, so
    responses from a non-zero start are judged correctly. For responses from
    zero the two agree within one sample period in the times (this function
    interpolates crossings, python-control takes the next sample) and exactly
    in overshoot and undershoot.
    """
    t, y = _series(t, y, "y")
    settling_threshold = check_finite("settling_threshold", settling_threshold)
    if not 0.0 < settling_threshold < 1.0:
        raise ValueError(f"settling_threshold must be in (0, 1), got {settling_threshold}")
    rise_low, rise_high = _rise_limits(rise_limits)
    y0 = y[0] if y0 is None else check_finite("y0", y0)
    yfinal = y[-1] if yfinal is None else check_finite("yfinal", yfinal)

    info = dict.fromkeys(STEP_METRICS, math.nan)
    info["steady_state_error"] = float(yfinal - y[-1])
    step = yfinal - y0
    scale = max(float(np.abs(y).max()), abs(y0), abs(yfinal))
    if abs(step) <= _ZERO_STEP_ULPS * np.finfo(float).eps * scale:
        return info

    z = (y - y0) / step
    elapsed = t - t[0]

    t_high = _first_crossing(elapsed, z, rise_high)
    if not math.isnan(t_high):
        info["rise_time"] = t_high - _first_crossing(elapsed, z, rise_low)

    outside = np.abs(z - 1.0) > settling_threshold
    if not outside[-1]:
        if not outside.any():
            info["settling_time"] = 0.0
        else:
            k = len(z) - 1 - int(np.argmax(outside[::-1]))  # last sample outside
            edge = 1.0 + settling_threshold if z[k] > 1.0 else 1.0 - settling_threshold
            info["settling_time"] = _interpolate(elapsed, z, k, edge)

    k_peak = int(np.argmax(z))
    info["overshoot_pct"] = 100.0 * max(0.0, float(z[k_peak]) - 1.0)
    info["undershoot_pct"] = 100.0 * max(0.0, -float(z.min()))
    info["peak"] = float(y[k_peak])
    info["peak_time"] = float(elapsed[k_peak])
    return info


def tracking_metrics(t, error, u=None, *, u_limits=None) -> dict[str, float]:
    """Tracking quality of an error signal and effort of a control signal.

    Parameters
    ----------
    t : array_like
        Sample times (s), 1-D, strictly increasing, at least 2 samples.
    error : array_like
        Tracking error samples (setpoint minus measurement, already wrapped
        for angles), same length as `t`.
    u : array_like, optional
        Control signal samples, same length as `t`.
    u_limits : (float, float), optional
        Actuator range ``(low, high)``; either may be infinite. Ignored when
        `u` is None.

    Returns
    -------
    dict
        Floats keyed by `TRACKING_METRICS`; integrals by the trapezoidal rule
        over `t`:

        - ``rms_error``: ``sqrt(mean(error**2))`` over the samples.
        - ``iae`` (error * s): integral of ``|error|``.
        - ``ise`` (error^2 * s): integral of ``error**2``.
        - ``itae`` (error * s^2): integral of ``(t - t[0]) * |error|``.
        - ``max_abs_error``: ``max(|error|)``.
        - ``control_rms``: ``sqrt(mean(u**2))``; NaN without `u`.
        - ``control_tv``: total variation ``sum(|u[k+1] - u[k]|)``; NaN
          without `u`.
        - ``saturated_fraction``: fraction of samples with ``u >= high - tol``
          or ``u <= low + tol``, where ``tol = SATURATION_RTOL * (high - low)``
          (or times the size of the one finite limit); NaN without `u` or
          `u_limits`.

    Raises
    ------
    ValueError
        For bad arguments, naming the argument.
    """
    t, error = _series(t, error, "error")
    abs_error = np.abs(error)
    metrics = dict.fromkeys(TRACKING_METRICS, math.nan)
    metrics["rms_error"] = _rms(error)
    metrics["iae"] = _trapezoid(abs_error, t)
    metrics["ise"] = _trapezoid(error * error, t)
    metrics["itae"] = _trapezoid((t - t[0]) * abs_error, t)
    metrics["max_abs_error"] = float(abs_error.max())
    if u is None:
        return metrics

    _, u = _series(t, u, "u")
    metrics["control_rms"] = _rms(u)
    metrics["control_tv"] = float(np.abs(np.diff(u)).sum())
    limits = check_limits("u_limits", u_limits)
    if limits is not None:
        low, high = limits
        finite = [abs(v) for v in limits if math.isfinite(v)]
        scale = high - low if len(finite) == 2 else max(finite, default=0.0)
        tol = SATURATION_RTOL * scale
        saturated = (u >= high - tol) | (u <= low + tol)
        metrics["saturated_fraction"] = float(np.count_nonzero(saturated)) / len(u)
    return metrics


def _series(t, values, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a time vector and a signal sampled on it; return float arrays."""
    t = _vector("t", t)
    values = _vector(name, values)
    if len(t) < 2:
        raise ValueError(f"t must have at least 2 samples, got {len(t)}")
    if len(values) != len(t):
        raise ValueError(f"{name} must have the same length as t ({len(t)}), got {len(values)}")
    if not np.all(np.diff(t) > 0.0):
        raise ValueError("t must be strictly increasing")
    return t, values


def _vector(name: str, values) -> np.ndarray:
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    if array.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite everywhere")
    return array


def _rise_limits(rise_limits) -> tuple[float, float]:
    try:
        low, high = rise_limits
        low, high = float(low), float(high)
    except (TypeError, ValueError):
        raise ValueError(f"rise_limits must be a (low, high) pair, got {rise_limits!r}") from None
    if not 0.0 <= low < high <= 1.0:
        raise ValueError(f"rise_limits must satisfy 0 <= low < high <= 1, got {rise_limits!r}")
    return low, high


def _first_crossing(elapsed: np.ndarray, z: np.ndarray, level: float) -> float:
    """Interpolated first time ``z >= level``; NaN if never."""
    reached = z >= level
    k = int(np.argmax(reached))
    if not reached[k]:
        return math.nan
    if k == 0:
        return 0.0
    return _interpolate(elapsed, z, k - 1, level)


def _interpolate(elapsed: np.ndarray, z: np.ndarray, k: int, level: float) -> float:
    """Time at which the segment from sample ``k`` to ``k + 1`` passes ``level``."""
    fraction = (level - z[k]) / (z[k + 1] - z[k])
    return float(elapsed[k] + fraction * (elapsed[k + 1] - elapsed[k]))


def _trapezoid(values: np.ndarray, t: np.ndarray) -> float:
    # np.trapezoid is numpy >= 2 only; the project supports numpy 1.26.
    return float(0.5 * np.dot(values[1:] + values[:-1], np.diff(t)))


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values * values)))


def combined_rms(*rms_errors: float) -> float:
    """RMS of the norm of an error vector from its components' RMS values (same samples):
    ``sqrt(sum(rms_k^2))``, e.g. the pan-tilt pointing error from the pan and tilt RMS.

    This is the combination that comes near the authors' single pan-tilt figure
    (0.0233 rad for PID); the pooled RMS over both axes, ``sqrt(mean(rms_k^2))``, is
    smaller by ``sqrt(2)``. NaN if any component is NaN.
    """
    return math.sqrt(sum(r * r for r in rms_errors))

