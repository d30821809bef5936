"""PID law edge cases: the law against a plain scalar re-computation, clamping at both
limits with a derivative term, commands exactly at a limit, back-calculation clipping,
mixed banks against single controllers bit for bit, the empty bank."""

import math

import numpy as np
import pytest

from ecpid.controllers import PID


def reference(kp, ki, kd, dt, steps, *, tf=0.0, anti_windup="none", tracking_time=None,
              limits=(-math.inf, math.inf), on_measurement=False, bumpless=False):
    """The documented law, one scalar step at a time: list of (u, p, i, d) per step.

    e = s - y; source -y or e; d = decay d + kd/(Tf+dt) (source - prev), decay =
    1/(1+dt/Tf) (0 without filter); p = kp e; i = I + ki dt e; u = p + i + d; beyond a
    limit: clamping (integrate no further than to where u meets the limit, u clipped) or
    back-calculation (I = i + dt/Tt (clip(u) - u), u clipped; Tt = inf for "none")."""
    decay = 1.0 / (1.0 + dt / tf) if tf > 0.0 else 0.0
    gain = kd / (tf + dt)
    back = dt / tracking_time if anti_windup == "back_calculation" else 0.0
    low, high = limits
    integral = derivative = 0.0
    prev = None
    out = []
    for s, y in steps:
        e = s - y
        source = -y if on_measurement else e
        if prev is None:
            prev = source if bumpless else 0.0
        derivative = decay * derivative + gain * (source - prev)
        prev = source
        p = kp * e
        i = integral + ki * dt * e
        u = p + i + derivative
        if u > high or u < low:
            if anti_windup == "clamping":
                if u > high and i > integral:
                    i = max(integral, high - p - derivative)
                if u < low and i < integral:
                    i = min(integral, low - p - derivative)
                u = min(max(p + i + derivative, low), high)
                integral = i
            else:
                limited = min(max(u, low), high)
                integral = i + back * (limited - u)
                u = limited
        else:
            integral = i
        out.append((u, p, i, derivative))
    return out


def drive(pid, steps):
    """(u, p, i, d) per step from the controller itself."""
    out = []
    for s, y in steps:
        u = pid.update(s, y)
        out.append((u,) + tuple(float(v) for v in pid.signals))
    return out


KP, KI, KD, DT = 1.3, 2.1, 0.07, 0.01
AUTO_TF = max(abs(KD) / (10.0 * abs(KP)), DT)  # the documented "auto" filter


@pytest.mark.parametrize("options, law", [
    (dict(preset="textbook", output_limits=(-0.6, 0.9)), dict()),
    (dict(preset="fair"), dict(tf=AUTO_TF, anti_windup="clamping", on_measurement=True,
                               bumpless=True)),
    (dict(preset="fair", derivative_on="error", derivative_filter=0.02),
     dict(tf=0.02, anti_windup="clamping", bumpless=True)),
    (dict(preset="fair", anti_windup="back_calculation", tracking_time=0.05),
     dict(tf=AUTO_TF, anti_windup="back_calculation", tracking_time=0.05,
          on_measurement=True, bumpless=True)),
    (dict(preset="fair", anti_windup="none", derivative_filter=0.0),
     dict(anti_windup="none", on_measurement=True, bumpless=True)),
])
def test_law_matches_scalar_reference_through_both_limits(options, law):
    """Every step's u, p, i, d equal the scalar law's, saturating at both limits."""
    pid = PID(KP, KI, KD, dt=DT, **options)
    pid.set_actuator_limits(-0.8, 0.7)
    limits = pid.limits
    if options["preset"] == "textbook":
        assert limits == (-0.6, 0.9)  # textbook ignores the actuator limits
    else:
        assert limits == (-0.8, 0.7)
    rng = np.random.default_rng(5)
    # Slow setpoint swings (saturating both ways for long stretches) plus noisy
    # measurements (a nonzero derivative term while saturated).
    k = np.arange(400)
    setpoints = 2.0 * np.sin(k / 40.0) + 0.3 * rng.normal(size=400)
    measurements = 0.05 * rng.normal(size=400)
    steps = list(zip(setpoints.tolist(), measurements.tolist()))
    got = drive(pid, steps)
    expected = reference(KP, KI, KD, DT, steps, limits=limits, **law)
    # Same operations in the same order: equal to the last bit.
    assert got == expected
    u = np.array([g[0] for g in got])
    assert (u == limits[1]).sum() > 20 and (u == limits[0]).sum() > 20  # both limits reached


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_clamping_stops_the_integral_where_u_meets_the_limit_with_derivative(side):
    """Saturated clamping lane: u is exactly the limit, i = limit - p - d (d nonzero)."""
    kp, ki, kd, dt = 0.05, 2.0, 0.01, 0.01
    pid = PID(kp, ki, kd, dt=dt, preset="fair", derivative_filter=0.0, bumpless=False)
    pid.set_actuator_limits(-1.0, 1.0)
    limit = side * 1.0
    for k in range(1, 40):
        # Measurement moves 0.01 per step toward -side (d = side kd 0.01/dt = side 0.01);
        # error |e| = 10 - 0.01 k shrinks, so p shrinks and the clamp target limit - p - d
        # moves away from zero each step: the integral is pulled along it.
        y = -side * 0.01 * k
        e = side * (10.0 - 0.01 * k)
        u = pid.update(e + y, y)
        p, i, d = pid.signals
        assert p == pytest.approx(kp * e, rel=1e-12)
        assert d == pytest.approx(side * kd * 0.01 / dt, rel=1e-9)
        if k >= 3:  # saturated from the second step on (i grows by ki e dt = 0.2 a step)
            assert u == limit
            assert i == pytest.approx(limit - kp * e - side * kd * 0.01 / dt, rel=1e-9)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_command_exactly_at_a_limit_is_not_saturation(side):
    """u equal to the limit (not beyond it): the integral keeps its full step ki dt e."""
    # p = 0.1, i = 0.2: u = 0.1 + 0.2 = 0.30000000000000004, the limit itself. A clamp
    # would rewrite i as limit - p = 0.20000000000000004 (rounding), so i shows whether
    # the lane was taken as saturated.
    limit = side * 0.1 + side * 0.2
    limits = (-1.0, limit) if side > 0 else (limit, 1.0)
    pid = PID(1.0, 2.0, 0.0, dt=1.0, anti_windup="clamping", output_limits=limits)
    u = pid.update(side * 0.1, 0.0)
    assert u == limit
    assert pid.signals[1] == 2.0 * 1.0 * (side * 0.1)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_zero_integration_step_leaves_clamped_integral_alone(side):
    """Saturated with ki dt e below half an ulp of I (i == I): the integral stays I."""
    # kp = 1, ki dt = 2^-60, derivative gain kd/dt = 2^60 on the measurement. Step 1: e =
    # 2^60 - 512 builds I = ki dt e ~ 1 while d = -2^60 cancels p (u = -512, inside).
    # Step 2: |ki dt e| ~ 3e-17 rounds away (i == I), d = 512, u lands just beyond the
    # limit, and limit - p - d rounds above I: only "integral increases" may move it, and
    # it does not increase. (Inputs found by search; mirrored for the low side.)
    ki, dt = 2.0 ** -60, 1.0
    s1, y1 = side * (2.0 ** 60 - 512.0), side * 1.0
    s2, y2 = side * -37.44916066263278, side * (1.0 - 2.0 ** -51)
    limit = side * 474.55083933736717
    limits = (-1512.0, limit) if side > 0 else (limit, 1512.0)
    pid = PID(1.0, ki, 2.0 ** 60, dt=dt, derivative_on="measurement", derivative_filter=0.0,
              anti_windup="clamping", output_limits=limits)
    assert pid.update(s1, y1) == side * -512.0
    i1 = ki * dt * (s1 - y1)
    assert pid.signals[1] == i1
    e2 = s2 - y2
    assert i1 + ki * dt * e2 == i1  # the premise: a zero integration step
    assert pid.update(s2, y2) == limit
    assert pid.signals[1] == i1


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_back_calculation_clips_the_command(side):
    """Back-calculation lane: u never beyond the limit and exactly at it while saturated."""
    pid = PID(0.05, 2.0, 0.0, dt=0.01, preset="fair", anti_windup="back_calculation",
              tracking_time=0.2)
    pid.set_actuator_limits(-1.0, 1.0)
    u = np.array([pid.update(side * 10.0, 0.0) for _ in range(300)])
    assert np.all(np.abs(u) <= 1.0)
    assert np.all(u[u * side > 0.99] == side)  # saturated steps sit on the limit
    assert u[-1] == side
    # The integral settles at the back-calculation fixed point: v = limit + ki e Tt.
    assert pid.signals.sum() == pytest.approx(side * (1.0 + 2.0 * 10.0 * 0.2), rel=1e-6)


def mixed_lanes():
    lanes = [
        PID(KP, KI, KD, dt=DT, preset="fair"),
        PID(KP, KI, KD, dt=DT, preset="fair", anti_windup="back_calculation", tracking_time=0.03),
        PID(KP, KI, KD, dt=DT, preset="fair", anti_windup="none"),
        PID(KP, KI, KD, dt=DT, preset="textbook", output_limits=(-0.5, 0.6)),
        PID(0.4, 5.0, 0.0, dt=DT, preset="fair", derivative_on="error", derivative_filter=0.03,
            bumpless=False),
        PID(KP, KI, KD, dt=DT, preset="fair", anti_windup="back_calculation"),
    ]
    for pid in lanes:
        pid.set_actuator_limits(-0.8, 0.7)
    return lanes


def test_mixed_bank_matches_single_controllers_bit_for_bit():
    """A bank of clamping, back-calculation and plain lanes == each PID alone, bits."""
    rng = np.random.default_rng(11)
    n_steps, lanes = 300, mixed_lanes()
    k = np.arange(n_steps)[:, None]
    # Per-lane phases: at most steps some lanes saturate (either way) while others do not.
    setpoints = 2.0 * np.sin(k / 25.0 + np.arange(6)) + 0.2 * rng.normal(size=(n_steps, 6))
    measurements = 0.05 * rng.normal(size=(n_steps, 6))
    bank = PID.bank(mixed_lanes())
    got_u, got_signals = [], []
    for s, y in zip(setpoints, measurements):
        got_u.append(bank.update(s, y).copy())
        got_signals.append(bank.signals.copy())
    for j, pid in enumerate(lanes):
        alone = drive(pid, zip(setpoints[:, j].tolist(), measurements[:, j].tolist()))
        alone = np.array(alone)
        assert np.array(got_u)[:, j].tobytes() == alone[:, 0].tobytes(), j
        assert np.array(got_signals)[:, j].tobytes() == alone[:, 1:].tobytes(), j
    u = np.array(got_u)
    assert (u == 0.7).any() and (u == -0.8).any() and (np.abs(u) < 0.5).any()


def test_bank_leaves_an_unsaturated_lane_untouched_bit_for_bit():
    """A lane inside its limits keeps its own u bits (0.0 at a -0.0 limit) while another
    lane of the bank saturates under back-calculation."""
    saturating = PID(0.5, 2.0, 0.0, dt=0.01, preset="fair", anti_windup="back_calculation")
    saturating.set_actuator_limits(-1.0, 1.0)
    # u = 0.0 is not beyond the limit -0.0 (0.0 == -0.0): no clipping, u stays +0.0.
    inside = PID(1.0, 1.0, 0.0, dt=0.01, output_limits=(-1.0, -0.0))
    alone = PID(1.0, 1.0, 0.0, dt=0.01, output_limits=(-1.0, -0.0))
    bank = PID.bank([saturating, inside])
    for _ in range(3):
        u = bank.update(np.array([10.0, 0.0]), np.array([0.0, 0.0]))
        assert u[0] == 1.0  # p = 5 alone is beyond the limit 1
        single = alone.update(0.0, 0.0)
        assert math.copysign(1.0, single) == 1.0
        assert np.array([u[1]]).tobytes() == np.array([single]).tobytes()


def test_empty_bank_updates_to_empty_commands():
    """A bank of no PIDs: empty commands and a (0, 3) signals array."""
    bank = PID.bank([])
    u = bank.update(np.zeros(0), np.zeros(0))
    assert u.shape == (0,) and u.dtype == np.float64
    assert bank.signals.shape == (0, 3)
    bank.reset()
    assert bank.update(np.zeros(0), np.zeros(0)).shape == (0,)
