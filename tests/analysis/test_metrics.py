"""Tests of ecpid.analysis.metrics: step-response and tracking metrics."""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ecpid.analysis.metrics import (
    METRICS,
    SATURATION_RTOL,
    STEP_METRICS,
    TRACKING_METRICS,
    step_info,
    tracking_metrics,
)

TIMES = ("rise_time", "settling_time", "peak_time")
PERCENTAGES = ("overshoot_pct", "undershoot_pct")


def second_order_step(t, zeta, wn):
    """Analytic unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t)
    )


def analytic_overshoot_pct(zeta):
    return 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))


# --- agreement with python-control on responses that start at zero ----------

# (name, transfer function, final time, sample period)
PYTHON_CONTROL_CASES = [
    ("first order", ct.tf([1.0], [0.5, 1.0]), 6.0, 0.01),
    ("first order coarse", ct.tf([1.0], [0.5, 1.0]), 6.0, 0.1),
    ("underdamped", ct.tf([4.0], [1.0, 1.2, 4.0]), 15.0, 0.01),
    ("underdamped coarse", ct.tf([4.0], [1.0, 1.2, 4.0]), 15.0, 0.1),
    ("negative step", ct.tf([-8.0], [1.0, 0.8, 4.0]), 20.0, 0.01),
    ("non-minimum phase", ct.tf([-1.0, 1.0], [1.0, 1.0, 1.0]), 20.0, 0.01),
    ("negative non-minimum phase", ct.tf([3.0, -3.0], [1.0, 1.0, 1.0]), 20.0, 0.05),
]


@pytest.mark.parametrize(
    "system, final_time, dt",
    [case[1:] for case in PYTHON_CONTROL_CASES],
    ids=[case[0] for case in PYTHON_CONTROL_CASES],
)
def test_agrees_with_python_control_from_zero(system, final_time, dt):
    t = np.arange(0.0, final_time + dt / 2, dt)
    response = ct.step_response(system, T=t)
    y = np.squeeze(response.outputs)
    ours = step_info(t, y)
    theirs = ct.step_info(y, t)

    # python-control takes the first sample past each crossing, we interpolate
    # within the sample period before it: the two differ by less than dt.
    assert abs(ours["rise_time"] - theirs["RiseTime"]) < dt
    assert abs(ours["settling_time"] - theirs["SettlingTime"]) < dt
    # Same samples, same formula for a step from zero: rounding only.
    assert ours["overshoot_pct"] == pytest.approx(theirs["Overshoot"], abs=1e-9)
    assert ours["undershoot_pct"] == pytest.approx(theirs["Undershoot"], abs=1e-9)
    # python-control reports |peak|; ours keeps the sign of the step.
    assert abs(ours["peak"]) == pytest.approx(theirs["Peak"], rel=1e-12)
    assert ours["peak_time"] == pytest.approx(theirs["PeakTime"], abs=1e-12)
    assert math.copysign(1.0, ours["peak"]) == math.copysign(1.0, y[-1])
    assert ours["steady_state_error"] == 0.0  # yfinal defaults to y[-1]


def test_negative_step_is_mirror_of_positive():
    t = np.linspace(0.0, 15.0, 1501)
    y = second_order_step(t, 0.3, 2.0)
    up, down = step_info(t, y), step_info(t, -y)
    for name in TIMES + PERCENTAGES:
        assert down[name] == pytest.approx(up[name], rel=1e-12, abs=1e-12)
    assert down["peak"] == -up["peak"]
    assert up["overshoot_pct"] > 30.0  # zeta 0.3 overshoots 37 %: a real test


# --- analytic values ---------------------------------------------------------


def test_first_order_analytic_times():
    tau, dt = 0.5, 0.01
    t = np.arange(0.0, 10.0 * tau, dt)
    info = step_info(t, 1.0 - np.exp(-t / tau), yfinal=1.0)
    # Exact: rise tau*ln(9) = 1.0986 s, 2 % settling tau*ln(50) = 1.9560 s.
    # Linear interpolation of a convex curve errs by up to ~dt^2/(8 tau) of
    # the time to reach a level; measured |error| 0.8e-5 s (rise) and 2.4e-5 s
    # (settling); bound 5e-5 s.
    assert info["rise_time"] == pytest.approx(tau * math.log(9.0), abs=5e-5)
    assert info["settling_time"] == pytest.approx(tau * math.log(50.0), abs=5e-5)
    assert info["overshoot_pct"] == 0.0
    assert info["undershoot_pct"] == 0.0
    assert info["peak_time"] == pytest.approx(t[-1] - t[0])
    # The response has not reached 1 at 10 tau: e^-10 = 4.5e-5 remains.
    assert info["steady_state_error"] == pytest.approx(math.exp(-t[-1] / tau), rel=1e-9)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_from_nonzero_start_matches_analytic_overshoot(zeta):
    wn, dt = 2.0, 0.01
    t = np.arange(0.0, 30.0, dt)
    y = 1.0 + second_order_step(t, zeta, wn)  # a step of size 1 from 1 to 2
    info = step_info(t, y, yfinal=2.0)
    expected = analytic_overshoot_pct(zeta)
    # The sampled peak misses the true one by ~(wd dt)^2/2 of the swing:
    # measured <= 1.1e-3 points (zeta 0.2); the required bound is 0.5 points.
    # Peak value error measured <= 1.1e-5, bound 1e-4.
    assert info["overshoot_pct"] == pytest.approx(expected, abs=0.5)
    wd = wn * math.sqrt(1.0 - zeta**2)
    assert abs(info["peak_time"] - math.pi / wd) <= dt
    assert info["peak"] == pytest.approx(2.0 + expected / 100.0, abs=1e-4)
    assert info["undershoot_pct"] == 0.0
    # Same response from zero: identical judgement.
    from_zero = step_info(t, y - 1.0, yfinal=1.0)
    for name in TIMES + PERCENTAGES:
        assert info[name] == pytest.approx(from_zero[name], rel=1e-9, abs=1e-12)


def test_python_control_misjudges_nonzero_start():
    # Documented contrast: python-control measures levels as fractions of
    # the final value (2) from zero, not of the step (1) from its start.
    zeta, wn, dt = 0.5, 2.0, 0.01
    t = np.arange(0.0, 30.0, dt)
    y = 1.0 + second_order_step(t, zeta, wn)
    expected = analytic_overshoot_pct(zeta)  # 16.3 %
    theirs = ct.step_info(y, t, yfinal=2.0)
    ours = step_info(t, y, yfinal=2.0)
    assert theirs["Overshoot"] == pytest.approx(expected / 2.0, abs=0.5)
    assert abs(theirs["Overshoot"] - expected) > 5.0
    assert ours["overshoot_pct"] == pytest.approx(expected, abs=0.5)
    # Its rise levels 0.2 and 1.8 are 0 % and 80 % of the step: measured
    # 0.95 s against our 0.82 s.
    assert theirs["RiseTime"] > ours["rise_time"] + 0.1
    # Its 2 % band is 2 % of 2, i.e. 4 % of the step: measured settling 2.71 s
    # against our 4.04 s.
    assert theirs["SettlingTime"] < ours["settling_time"] - 1.0


def test_times_are_relative_to_first_sample():
    t = np.linspace(0.0, 15.0, 1501)
    y = second_order_step(t, 0.4, 1.5)
    at_zero, shifted = step_info(t, y), step_info(t + 100.0, y)
    for name in TIMES:
        assert shifted[name] == pytest.approx(at_zero[name], abs=1e-9)


def test_nonuniform_sampling():
    # Dense early, sparse late; an analytic first-order response is judged
    # within the interpolation error of the local sample spacing.
    tau = 1.0
    t = np.concatenate([np.linspace(0.0, 1.0, 201), np.linspace(1.01, 8.0, 300)])
    info = step_info(t, 1.0 - np.exp(-t / tau), yfinal=1.0)
    # Spacing near 3.91 s is 0.0234 s: interpolation error < 0.0234^2/8 = 7e-5 s.
    assert info["settling_time"] == pytest.approx(tau * math.log(50.0), abs=1e-4)


def test_explicit_y0_already_past_low_level():
    # Data that starts above the 10 % level of the stated step: the low
    # crossing is at t[0], the rise time is the time to 90 %.
    t = np.linspace(0.0, 1.0, 11)
    y = np.linspace(0.5, 1.0, 11)
    info = step_info(t, y, y0=0.0, yfinal=1.0)
    assert info["rise_time"] == pytest.approx(0.8)  # y = 0.9 at t = 0.8
    assert info["settling_time"] == pytest.approx(0.96)  # y = 0.98 at t = 0.96


def test_already_settled_gives_zero_times():
    t = np.linspace(0.0, 1.0, 11)
    info = step_info(t, np.ones(11), y0=0.0, yfinal=1.0)
    assert info["rise_time"] == 0.0
    assert info["settling_time"] == 0.0
    assert info["overshoot_pct"] == 0.0


def test_settling_threshold_and_rise_limits_are_used():
    tau, dt = 1.0, 0.001
    t = np.arange(0.0, 10.0, dt)
    y = 1.0 - np.exp(-t / tau)
    info = step_info(t, y, yfinal=1.0, settling_threshold=0.05, rise_limits=(0.05, 0.95))
    assert info["settling_time"] == pytest.approx(math.log(20.0), abs=1e-5)
    assert info["rise_time"] == pytest.approx(math.log(0.95 / 0.05), abs=1e-5)


# --- data that does not rise, does not settle, or does not step -------------


def test_never_rises():
    t = np.linspace(0.0, 10.0, 1001)
    y = 0.5 * (1.0 - np.exp(-t))  # stalls at half the step
    info = step_info(t, y, yfinal=1.0)
    assert math.isnan(info["rise_time"])
    assert math.isnan(info["settling_time"])
    assert info["overshoot_pct"] == 0.0
    assert info["steady_state_error"] == pytest.approx(0.5, abs=1e-4)


def test_never_settles():
    t = np.linspace(0.0, 20.0, 2001)
    y = 1.0 - np.cos(t)  # undamped oscillation about 1
    info = step_info(t, y, yfinal=1.0)
    assert math.isnan(info["settling_time"])
    assert info["rise_time"] == pytest.approx(math.acos(0.1) - math.acos(0.9), abs=1e-4)
    assert info["overshoot_pct"] == pytest.approx(100.0, abs=1e-3)
    assert info["peak_time"] == pytest.approx(math.pi, abs=0.01)


@pytest.mark.parametrize(
    "y, kwargs",
    [
        (np.full(50, 3.0), {}),
        (np.sin(np.linspace(0.0, math.pi, 50)), {}),  # a pulse: ends where it began
        (np.linspace(0.0, 1.0, 50), {"y0": 2.0, "yfinal": 2.0}),
        (np.full(50, 1e6), {"yfinal": 1e6 * (1.0 + 1e-16)}),  # rounding, not a step
    ],
    ids=["constant", "pulse", "explicit", "rounding"],
)
def test_zero_step_gives_nan_without_warning(y, kwargs):
    t = np.linspace(0.0, 1.0, len(y))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        info = step_info(t, y, **kwargs)
    assert tuple(info) == STEP_METRICS
    for name in STEP_METRICS:
        if name != "steady_state_error":
            assert math.isnan(info[name]), name
    assert math.isfinite(info["steady_state_error"])


@pytest.mark.parametrize(
    "t, y, kwargs, argument",
    [
        ([0.0, 1.0, 2.0], [0.0, 1.0], {}, "y"),
        ([0.0, 1.0, 1.0], [0.0, 1.0, 1.0], {}, "t"),
        ([0.0, 2.0, 1.0], [0.0, 1.0, 1.0], {}, "t"),
        ([0.0], [0.0], {}, "t"),
        ([], [], {}, "t"),
        ([0.0, 1.0, 2.0], [0.0, np.nan, 1.0], {}, "y"),
        ([0.0, np.inf, 2.0], [0.0, 1.0, 1.0], {}, "t"),
        ([[0.0, 1.0]], [[0.0, 1.0]], {}, "t"),
        ([0.0, 1.0], ["a", "b"], {}, "y"),
        ([0.0, 1.0], [0.0, 1.0], {"y0": math.nan}, "y0"),
        ([0.0, 1.0], [0.0, 1.0], {"yfinal": math.inf}, "yfinal"),
        ([0.0, 1.0], [0.0, 1.0], {"settling_threshold": 0.0}, "settling_threshold"),
        ([0.0, 1.0], [0.0, 1.0], {"settling_threshold": 1.0}, "settling_threshold"),
        ([0.0, 1.0], [0.0, 1.0], {"rise_limits": (0.9, 0.1)}, "rise_limits"),
        ([0.0, 1.0], [0.0, 1.0], {"rise_limits": (0.1, 1.5)}, "rise_limits"),
        ([0.0, 1.0], [0.0, 1.0], {"rise_limits": 0.5}, "rise_limits"),
    ],
)
def test_step_info_bad_arguments(t, y, kwargs, argument):
    with pytest.raises(ValueError, match=rf"^{argument} "):
        step_info(t, y, **kwargs)


# --- tracking metrics --------------------------------------------------------


def test_constant_error():
    c, t0, duration = -0.3, 2.0, 4.0
    t = np.linspace(t0, t0 + duration, 401)
    m = tracking_metrics(t, np.full_like(t, c))
    assert tuple(m) == TRACKING_METRICS
    assert m["rms_error"] == pytest.approx(abs(c), rel=1e-12)
    assert m["iae"] == pytest.approx(abs(c) * duration, rel=1e-12)
    assert m["ise"] == pytest.approx(c**2 * duration, rel=1e-12)
    # Trapezoid is exact for the linear integrand |c| (t - t0).
    assert m["itae"] == pytest.approx(abs(c) * duration**2 / 2.0, rel=1e-12)
    assert m["max_abs_error"] == pytest.approx(abs(c))
    for name in ("control_rms", "control_tv", "saturated_fraction"):
        assert math.isnan(m[name])


def test_ramp_error_itae():
    # e = t - t0 on [t0, t0 + T] with step h: ITAE = T^3/3 exactly; the
    # trapezoid rule on the quadratic adds exactly T h^2 / 6.
    t0, duration, n = 1.0, 2.0, 201
    h = duration / (n - 1)
    t = np.linspace(t0, t0 + duration, n)
    m = tracking_metrics(t, -(t - t0))
    assert m["itae"] == pytest.approx(duration**3 / 3.0 + duration * h**2 / 6.0, rel=1e-12)
    assert m["iae"] == pytest.approx(duration**2 / 2.0, rel=1e-12)
    assert m["ise"] == pytest.approx(duration**3 / 3.0 + duration * h**2 / 6.0, rel=1e-12)
    assert m["max_abs_error"] == pytest.approx(duration)
    # Mean of k^2 h^2, k = 0..n-1: h^2 (n-1)(2n-1)/6.
    assert m["rms_error"] == pytest.approx(h * math.sqrt((n - 1) * (2 * n - 1) / 6.0), rel=1e-12)


def test_sine_error_integrals():
    # e = sin t over one period: IAE 4, ISE pi; trapezoid error O(h^2) ~ 1e-6.
    t = np.linspace(0.0, 2.0 * math.pi, 2001)
    m = tracking_metrics(t, np.sin(t))
    assert m["iae"] == pytest.approx(4.0, abs=1e-5)
    assert m["ise"] == pytest.approx(math.pi, abs=1e-5)
    # ITAE = integral of t |sin t| over [0, 2 pi] = pi + 3 pi = 4 pi.
    assert m["itae"] == pytest.approx(4.0 * math.pi, abs=1e-4)
    assert m["rms_error"] == pytest.approx(math.sqrt(0.5), abs=1e-3)


def test_control_metrics():
    t = np.linspace(0.0, 1.0, 5)
    u = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
    m = tracking_metrics(t, np.zeros(5), u, u_limits=(-1.0, 1.0))
    assert m["control_rms"] == pytest.approx(math.sqrt(10.0 / 5.0))
    assert m["control_tv"] == pytest.approx(4.0)
    assert m["saturated_fraction"] == pytest.approx(4.0 / 5.0)
    assert math.isnan(tracking_metrics(t, np.zeros(5), u)["saturated_fraction"])


def test_control_total_variation_of_chatter():
    t = np.linspace(0.0, 1.0, 11)
    u = np.where(np.arange(11) % 2 == 0, 1.0, -1.0)
    m = tracking_metrics(t, np.zeros(11), u, u_limits=(-1.0, 1.0))
    assert m["control_tv"] == pytest.approx(20.0)
    assert m["saturated_fraction"] == 1.0
    assert m["control_rms"] == pytest.approx(1.0)


def test_saturation_tolerance():
    t = np.linspace(0.0, 1.0, 4)
    span = 4.0
    near = 0.1 * SATURATION_RTOL * span
    u = np.array([2.0 - near, 2.0 - 1e-3, -2.0 + near, 0.0])
    m = tracking_metrics(t, np.zeros(4), u, u_limits=(-2.0, 2.0))
    assert m["saturated_fraction"] == pytest.approx(2.0 / 4.0)
    # One-sided limits: only the finite side saturates.
    one_sided = tracking_metrics(t, np.zeros(4), [3.0, 0.0, -9.0, 1.0], u_limits=(-math.inf, 1.0))
    assert one_sided["saturated_fraction"] == pytest.approx(2.0 / 4.0)
    unlimited = tracking_metrics(t, np.zeros(4), u, u_limits=(-math.inf, math.inf))
    assert unlimited["saturated_fraction"] == 0.0


@pytest.mark.parametrize(
    "args, kwargs, argument",
    [
        (([0.0, 1.0], [0.0]), {}, "error"),
        (([0.0, 1.0], [0.0, math.nan]), {}, "error"),
        (([1.0, 0.0], [0.0, 0.0]), {}, "t"),
        (([0.0], [0.0]), {}, "t"),
        (([0.0, 1.0], [0.0, 0.0], [1.0]), {}, "u"),
        (([0.0, 1.0], [0.0, 0.0], [1.0, math.inf]), {}, "u"),
        (([0.0, 1.0], [0.0, 0.0], [1.0, 1.0]), {"u_limits": (1.0, -1.0)}, "u_limits"),
        (([0.0, 1.0], [0.0, 0.0], [1.0, 1.0]), {"u_limits": 1.0}, "u_limits"),
    ],
)
def test_tracking_metrics_bad_arguments(args, kwargs, argument):
    with pytest.raises(ValueError, match=rf"^{argument} "):
        tracking_metrics(*args, **kwargs)


def test_metric_names():
    assert METRICS == STEP_METRICS + TRACKING_METRICS
    assert len(set(METRICS)) == len(METRICS)


# --- properties --------------------------------------------------------------

scales = st.floats(1e-3, 1e3).flatmap(lambda a: st.sampled_from([a, -a]))
offsets = st.floats(-1e3, 1e3)


def assert_affine_invariant(t, y, a, b, **kwargs):
    base = step_info(t, y, **kwargs)
    moved_kwargs = {key: a * value + b for key, value in kwargs.items()}
    moved = step_info(t, a * y + b, **moved_kwargs)
    for name in TIMES + PERCENTAGES:
        if math.isnan(base[name]):
            assert math.isnan(moved[name]), name
        else:
            assert moved[name] == pytest.approx(base[name], rel=1e-6, abs=1e-6), name
    assert moved["peak"] == pytest.approx(a * base["peak"] + b, rel=1e-9, abs=1e-9 * abs(a))
    assert moved["steady_state_error"] == pytest.approx(
        a * base["steady_state_error"], rel=1e-6, abs=1e-9 * (abs(a) + abs(b))
    )


@settings(max_examples=60, deadline=None)
@given(
    zeta=st.floats(0.05, 0.95),
    wn=st.floats(0.5, 10.0),
    samples=st.integers(50, 2000),
    a=scales,
    b=offsets,
)
def test_affine_invariance_second_order(zeta, wn, samples, a, b):
    t = np.linspace(0.0, 12.0 / (zeta * wn), samples)
    assert_affine_invariant(t, second_order_step(t, zeta, wn), a, b, yfinal=1.0)


@settings(max_examples=100, deadline=None)
@given(
    values=st.lists(st.floats(-10.0, 10.0), min_size=2, max_size=60),
    a=scales,
    b=offsets,
)
def test_affine_invariance_arbitrary(values, a, b):
    y = np.asarray(values)
    step = y[-1] - y[0]
    assume(abs(step) > 1e-3)
    z = (y - y[0]) / step
    # Keep samples away from the decision levels, where rounding of a*y + b
    # could legitimately flip a comparison.
    levels = np.array([0.1, 0.9, 0.98, 1.02])
    assume(np.min(np.abs(z[:, None] - levels)) > 1e-6)
    # Unique maximum, so the peak sample cannot switch between near ties.
    top = np.sort(z)
    assume(top[-1] - top[-2] > 1e-6)
    t = np.cumsum(np.full(len(y), 0.1))
    assert_affine_invariant(t, y, a, b)


@settings(max_examples=60, deadline=None)
@given(
    values=st.lists(st.floats(-10.0, 10.0), min_size=2, max_size=60),
    scale=st.floats(1e-3, 1e3),
    shift=st.floats(-1e3, 1e3),
)
def test_time_affine_and_bounds(values, scale, shift):
    y = np.asarray(values)
    t = np.arange(len(y), dtype=float)
    base = step_info(t, y)
    moved = step_info(scale * t + shift, y)
    for name in TIMES:
        if math.isnan(base[name]):
            assert math.isnan(moved[name])
        else:
            assert moved[name] == pytest.approx(scale * base[name], rel=1e-9, abs=1e-9 * scale)
    if not math.isnan(base["peak_time"]):
        duration = t[-1] - t[0]
        for name in TIMES:
            assert 0.0 <= base[name] <= duration, name
        assert base["overshoot_pct"] >= 0.0 and base["undershoot_pct"] >= 0.0
        # With the default yfinal = y[-1] the last sample is in the band.
        assert not math.isnan(base["settling_time"])


@settings(max_examples=60, deadline=None)
@given(
    # Tiny magnitudes become 0: below ~1e-150 the squares (ISE, RMS) are subnormal and
    # lose the digits the 1e-9 comparison needs (found by hypothesis: 2.5e-157).
    values=st.lists(st.floats(-10.0, 10.0).map(lambda v: 0.0 if abs(v) < 1e-100 else v),
                    min_size=2, max_size=60),
    a=scales | st.just(0.0),  # not 1e-184, whose squares underflow
)
def test_tracking_scaling(values, a):
    error = np.asarray(values)
    t = np.linspace(0.0, 1.0, len(error))
    base, scaled = tracking_metrics(t, error), tracking_metrics(t, a * error)
    powers = {"rms_error": 1, "iae": 1, "itae": 1, "max_abs_error": 1, "ise": 2}
    for name, power in powers.items():
        assert scaled[name] == pytest.approx(abs(a) ** power * base[name], rel=1e-9, abs=1e-300)
    assert base["ise"] <= base["max_abs_error"] ** 2 * (t[-1] - t[0]) * (1 + 1e-12)


def test_combined_rms_is_the_rms_of_the_error_vectors_norm():
    from ecpid.analysis.metrics import combined_rms

    assert combined_rms(3.0, 4.0) == 5.0
    assert combined_rms(0.0233) == pytest.approx(0.0233, rel=1e-15)
    assert combined_rms() == 0.0
    assert math.isnan(combined_rms(1.0, math.nan))


def test_step_info_at_its_boundaries():
    t = np.arange(6.0)
    # A sample exactly on a rise level has reached it: 0.1 at t = 1, 0.9 at t = 4.
    y = np.array([0.0, 0.1, 0.5, 0.7, 0.9, 1.0])
    assert step_info(t, y)["rise_time"] == 3.0
    # The whole range is a valid pair of rise levels (0 at the start, 1 at t = 5); equal
    # levels, a level below 0 or above 1 are not.
    assert step_info(t, y, rise_limits=(0.0, 1.0))["rise_time"] == 5.0
    for bad in ((0.5, 0.5), (-0.1, 0.9), (0.1, 1.1)):
        with pytest.raises(ValueError, match="0 <= low < high <= 1"):
            step_info(t, y, rise_limits=bad)
    with pytest.raises(ValueError, match="^settling_threshold must be finite"):
        step_info(t, y, settling_threshold=math.nan)
    # Rise levels from 0: a response that sits at 0 for a sample has reached it at t = 0.
    assert step_info(t, [0.0, 0.0, 0.5, 1.0, 1.0, 1.0], rise_limits=(0.0, 1.0))["rise_time"] == 3.0
    # A sample exactly on the edge of the band (here 1 - 0.5) is inside it: settled when
    # the response first reaches 0.5, at t = 1.
    assert step_info(t, [0.0, 0.5, 0.5, 1.0, 1.0, 1.0], settling_threshold=0.5)["settling_time"] == 1.0
    # A step within 4 eps of the response's size is no step: 2 ulps on 1000 (2.3e-13,
    # under 4 eps x 1000 = 8.9e-13).
    assert math.isnan(step_info(t, 1000.0 + np.array([0.0, 0.0, 1.0, 1.0, 1.0, 1.0]) * 2e-13)["rise_time"])
    # Leaving the band above: the last sample outside is above 1, so the band's upper
    # edge is where the response enters it for good (1.5 -> 1.0 crosses 1.1 at t = 2.8).
    y = np.array([0.0, 1.5, 1.5, 1.0, 1.0, 1.0])
    assert step_info(t, y, settling_threshold=0.1)["settling_time"] == pytest.approx(2.8, abs=1e-12)


def test_saturation_counts_samples_within_its_tolerance_of_either_limit():
    tol = SATURATION_RTOL * 2.0  # of the range between the limits
    u = np.array([1.0 - tol, -1.0 + tol, 1.0 - 2.0 * tol, 0.0])
    m = tracking_metrics(np.arange(4.0), np.zeros(4), u, u_limits=(-1.0, 1.0))
    assert m["saturated_fraction"] == 0.5
