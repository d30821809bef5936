"""PID presets: the textbook law by hand and against python-control, the fair PID's
derivative, filter and anti-windup, reset, invalid arguments."""

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecpid.controllers import PID


def run(controller, errors):
    """Drive with setpoint = error, measurement = 0."""
    return np.array([controller.update(e, 0.0) for e in errors])


def test_textbook_matches_hand_computed_sequence():
    pid = PID(2.0, 0.5, 0.1, dt=0.1)
    pid.set_actuator_limits(-0.1, 0.1)  # the textbook PID ignores them
    # (setpoint, measurement) -> e = 1, 0.5, -0.25, 0. By hand, I += e*dt, D = (e - e_prev)/dt:
    #   e=1:     I=0.1,   D=10,   u = 2 + 0.05 + 1        = 3.05
    #   e=0.5:   I=0.15,  D=-5,   u = 1 + 0.075 - 0.5     = 0.575
    #   e=-0.25: I=0.125, D=-7.5, u = -0.5 + 0.0625 - 0.75 = -1.1875
    #   e=0:     I=0.125, D=2.5,  u = 0 + 0.0625 + 0.25   = 0.3125
    steps = [(3.0, 2.0), (1.0, 0.5), (0.0, 0.25), (-2.0, -2.0)]
    u = [pid.update(s, m) for s, m in steps]
    np.testing.assert_allclose(u, [3.05, 0.575, -1.1875, 0.3125], rtol=1e-14)
    np.testing.assert_allclose(pid.signals, [0.0, 0.0625, 0.25], rtol=1e-14)
    assert all(type(v) is float for v in u)


def test_textbook_matches_python_control_transfer_function():
    kp, ki, kd, dt = 1.7, 0.9, 0.05, 0.02
    # C(z) = kp + ki dt z/(z-1) + (kd/dt)(z-1)/z, over the common denominator z(z-1).
    num = np.polyadd(np.polyadd(kp * np.array([1.0, -1.0, 0.0]), ki * dt * np.array([1.0, 0.0, 0.0])),
                     kd / dt * np.array([1.0, -2.0, 1.0]))
    tf = control.tf(num, [1.0, -1.0, 0.0], dt)
    errors = np.random.default_rng(1).normal(size=200)
    expected = control.forced_response(tf, T=np.arange(200) * dt, U=errors).outputs
    # Measured max difference 7e-15 (|u| up to ~100); bound 1e-9: rounding only.
    np.testing.assert_allclose(run(PID(kp, ki, kd, dt=dt), errors), expected, rtol=1e-9, atol=1e-9)


def test_fair_has_no_derivative_kick_on_setpoint_step():
    kp, ki, kd, dt = 2.0, 1.0, 0.5, 0.01
    fair = PID(kp, ki, kd, dt=dt, preset="fair")
    on_error = PID(kp, ki, kd, dt=dt, preset="fair", derivative_on="error")
    measurement = 0.3  # bumpless start from a nonzero measurement: no kick either
    for pid in (fair, on_error):
        pid.update(0.0, measurement)
        pid.update(1.0, measurement)  # setpoint step
    assert fair.signals[2] == 0.0
    # On the error the step passes through the filter: d = kd * 1 / (Tf + dt).
    assert on_error.signals[2] == pytest.approx(kd / (on_error.derivative_filter + dt), rel=1e-12)


def test_textbook_kicks_on_first_step():
    pid = PID(1.0, 0.0, 0.2, dt=0.01)
    pid.update(0.0, -0.5)  # e_prev starts at 0, as the authors' code
    assert pid.signals[2] == pytest.approx(0.2 * 0.5 / 0.01, rel=1e-12)


def test_derivative_filter_ramp_response():
    kd, dt, tf = 0.4, 0.01, 0.05
    pid = PID(0.0, 0.0, kd, dt=dt, derivative_filter=tf)
    a = tf / (tf + dt)
    d = []
    for k in range(1, 101):
        pid.update(k * dt, 0.0)  # error ramp of slope 1/s
        d.append(pid.signals[2])
    # Backward Euler of Tf d' + d = kd e' on a unit ramp: d_n = kd (1 - a^n).
    n = np.arange(1, 101)
    np.testing.assert_allclose(d, kd * (1.0 - a ** n), rtol=1e-12)


def test_derivative_filter_attenuates_alternating_noise():
    kd, dt, tf = 1.0, 0.01, 0.1
    filtered = PID(0.0, 0.0, kd, dt=dt, preset="fair", derivative_filter=tf)
    raw = PID(0.0, 0.0, kd, dt=dt, preset="fair", derivative_filter=0.0)
    for k in range(300):
        y = (-1.0) ** k
        filtered.update(0.0, y)
        raw.update(0.0, y)
    # Steady-state amplitude for input (-1)^k: 2 kd / (2 Tf + dt) vs 2 kd / dt unfiltered.
    assert abs(filtered.signals[2]) == pytest.approx(2 * kd / (2 * tf + dt), rel=1e-9)
    assert abs(raw.signals[2]) == pytest.approx(2 * kd / dt, rel=1e-12)


def test_auto_filter_time_constant():
    assert PID(2.9, 1.5, 3.5, dt=0.01, preset="fair").derivative_filter == pytest.approx(3.5 / 29)
    # kd/(10 kp) = 0.0029 s is below dt: bounded at dt.
    assert PID(700.0, 100.0, 20.0, dt=0.1, preset="fair").derivative_filter == 0.1
    assert PID(0.0, 1.0, 1.0, dt=0.05, preset="fair").derivative_filter == 0.05
    assert PID(1.0, 1.0, 1.0, dt=0.05).derivative_filter == 0.0
    # A denormal kp makes Tf overflow to inf (found by hypothesis): d must stay finite (0).
    tiny = PID(2.2250738585072014e-308, 0.0, 40.0, dt=1.0, preset="fair")
    assert tiny.update(1.0, 0.5) == pytest.approx(1.1125369292536007e-308)
    assert tiny.signals[2] == 0.0


def test_default_tracking_time():
    # sqrt(Ti Td) = sqrt(kd / ki); Ti = kp / ki without derivative; at least dt.
    assert PID(2.0, 0.5, 0.125, dt=0.01, anti_windup="back_calculation").tracking_time == 0.5
    assert PID(2.0, 0.5, 0.0, dt=0.01, anti_windup="back_calculation").tracking_time == 4.0
    assert PID(2.0, 0.0, 0.1, dt=0.01, anti_windup="back_calculation").tracking_time == 0.01


def saturate(pid, steps=2000):
    """Setpoint far beyond reach, measurement stuck: sustained saturation at the top."""
    pid.set_actuator_limits(-1.0, 1.0)
    out = [pid.update(10.0, 0.0) for _ in range(steps)]
    return np.array(out)


def test_clamping_bounds_the_integrator():
    kp, ki, dt = 0.05, 2.0, 0.01
    pid = PID(kp, ki, 0.0, dt=dt, preset="fair")
    u = saturate(pid)
    assert np.all(u <= 1.0) and u[-1] == 1.0
    # The integrator stops where u reaches the limit: i = 1 - p.
    assert pid.signals[1] == pytest.approx(1.0 - kp * 10.0, rel=1e-12)
    free = PID(kp, ki, 0.0, dt=dt, preset="fair", anti_windup="none")
    saturate(free)
    assert free.signals[1] == pytest.approx(ki * 10.0 * dt * 2000, rel=1e-9)  # wound up: 400


def test_clamping_recovers_fast_after_saturation():
    def steps_to_leave(pid):
        saturate(pid, steps=500)
        for k in range(1, 100000):
            if pid.update(0.0, 0.5) < 1.0:  # the error turns negative
                return k
        return math.inf

    clamped = steps_to_leave(PID(0.05, 2.0, 0.0, dt=0.01, preset="fair"))
    wound = steps_to_leave(PID(0.05, 2.0, 0.0, dt=0.01, preset="fair", anti_windup="none"))
    assert clamped == 1
    assert wound > 100  # must unwind ~99 of integral at ki e dt = -0.01 per step


def test_back_calculation_settles_at_its_fixed_point():
    kp, ki, dt, tt = 0.05, 2.0, 0.01, 0.2
    pid = PID(kp, ki, 0.0, dt=dt, preset="fair", anti_windup="back_calculation", tracking_time=tt)
    saturate(pid)
    # Fixed point of i <- i + ki e dt + (dt/Tt)(high - v): v = high + ki e Tt.
    v = pid.signals.sum()
    assert v == pytest.approx(1.0 + ki * 10.0 * tt, rel=1e-9)


def test_output_limits_intersect_actuator_limits():
    pid = PID(1.0, 0.0, 0.0, dt=0.1, preset="fair", output_limits=(-5.0, 0.5))
    pid.set_actuator_limits(-2.0, 3.0)
    assert pid.limits == (-2.0, 0.5)
    assert pid.update(10.0, 0.0) == 0.5
    assert pid.update(-10.0, 0.0) == -2.0
    with pytest.raises(ValueError, match="output_limits"):
        pid.set_actuator_limits(1.0, 2.0)


@pytest.mark.parametrize("preset", ["textbook", "fair"])
def test_reset_reproduces_outputs(preset):
    pid = PID(1.2, 0.7, 0.3, dt=0.01, preset=preset)
    pid.set_actuator_limits(-1.0, 1.0)
    rng = np.random.default_rng(2)
    steps = list(zip(rng.normal(size=300), rng.normal(size=300)))
    first = [pid.update(s, m) for s, m in steps]
    signals = pid.signals.copy()
    pid.reset()
    assert not pid.signals.any()
    assert [pid.update(s, m) for s, m in steps] == first
    assert np.array_equal(pid.signals, signals)


@pytest.mark.parametrize("kwargs, name", [
    (dict(dt=0.0), "dt"),
    (dict(dt=-1.0), "dt"),
    (dict(dt=math.nan), "dt"),
    (dict(kp=math.inf), "kp"),
    (dict(ki="x"), "ki"),
    (dict(kd=math.nan), "kd"),
    (dict(preset="fancy"), "preset"),
    (dict(derivative_on="setpoint"), "derivative_on"),
    (dict(derivative_filter=-0.1), "derivative_filter"),
    (dict(derivative_filter="fast"), "derivative_filter"),
    (dict(derivative_filter=math.inf), "derivative_filter"),
    (dict(anti_windup="clip"), "anti_windup"),
    (dict(tracking_time=0.0), "tracking_time"),
    (dict(tracking_time=0.001), "tracking_time"),  # below dt
    (dict(output_limits=(1.0, -1.0)), "output_limits"),
    (dict(output_limits=(0.0, math.nan)), "output_limits"),
    (dict(output_limits=3.0), "output_limits"),
    (dict(use_actuator_limits="yes"), "use_actuator_limits"),
    (dict(bumpless=1), "bumpless"),
])
def test_invalid_arguments_name_the_argument(kwargs, name):
    args = dict(kp=1.0, ki=1.0, kd=0.1, dt=0.01) | kwargs
    with pytest.raises(ValueError, match=name):
        PID(args.pop("kp"), args.pop("ki"), args.pop("kd"), **args)


finite = st.floats(-1e6, 1e6)


@settings(max_examples=60, deadline=None)
@given(gains=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
       dt=st.floats(1e-4, 1.0), preset=st.sampled_from(["textbook", "fair"]),
       steps=st.lists(st.tuples(finite, finite), min_size=1, max_size=40))
def test_finite_inputs_give_finite_outputs(gains, dt, preset, steps):
    pid = PID(*gains, dt=dt, preset=preset)
    pid.set_actuator_limits(-1e3, 1e3)
    for s, m in steps:
        u = pid.update(s, m)
        assert type(u) is float and math.isfinite(u)
        assert np.all(np.isfinite(pid.signals))


# --- the bank's kernel against numpy's array form ------------------------------------------------

def _numpy_update(bank, state, setpoints, measurements):
    """The bank's step as numpy array code (how ``PIDBank.update`` was written before
    its kernel): ``state`` holds integral, derivative, source_prev and unstarted."""
    integral, d, source_prev = state["integral"], state["derivative"], state["source_prev"]
    e = setpoints - measurements
    source = -measurements
    np.copyto(source, e, where=~bank._on_measurement)
    if state["unstarted"]:
        np.copyto(source_prev, source, where=bank._bumpless)
        state["unstarted"] = False
    work = bank._d_gain * (source - source_prev)
    np.multiply(bank._d_decay, d, d)
    np.add(d, work, d)
    np.copyto(source_prev, source)
    p = bank._kp * e
    i = integral + bank._ki_dt * e
    u = p + i
    np.add(u, d, u)
    high, low, clamping = bank._high, bank._low, bank._clamping
    above, below = u > high, u < low
    saturated = above | below
    if saturated.any():
        clamp = saturated & clamping
        up = clamp & above & (i > integral)
        down = clamp & below & (i < integral)
        np.copyto(i, np.maximum(integral, high - p - d), where=up)
        np.copyto(i, np.minimum(integral, low - p - d), where=down)
        np.copyto(u, np.minimum(np.maximum(p + i + d, low), high), where=clamp)
        back = saturated & ~clamping
        limited = np.minimum(np.maximum(u, low), high)
        np.copyto(integral, i + bank._back_gain * (limited - u), where=back)
        np.copyto(u, limited, where=back)
        np.copyto(integral, i, where=~saturated | clamp)
    else:
        np.copyto(integral, i)
    return u, np.stack([p, i, d], axis=1)


LANE_OPTIONS = [
    dict(preset="textbook"),
    dict(preset="fair", output_limits=(-0.5, 0.4)),
    dict(preset="textbook", anti_windup="clamping", output_limits=(-0.3, 0.3)),
    dict(preset="textbook", anti_windup="back_calculation", output_limits=(-0.4, 0.6)),
    dict(preset="textbook", output_limits=(-0.2, 0.2)),  # saturated without anti-windup
    dict(preset="fair", derivative_filter=0.0, bumpless=False, output_limits=(-1.0, 1.0)),
    dict(preset="fair", derivative_on="error", anti_windup="back_calculation", tracking_time=0.05,
         output_limits=(-0.7, 0.2)),
]


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "interpreted"])
@settings(max_examples=40, deadline=None)
@given(gains=st.lists(st.tuples(st.floats(0.0, 20.0), st.floats(0.0, 20.0), st.floats(0.0, 2.0)),
                      min_size=len(LANE_OPTIONS), max_size=len(LANE_OPTIONS)),
       seed=st.integers(0, 2**31))
def test_the_banks_kernel_computes_what_numpy_did_bit_for_bit(compiled, gains, seed):
    from ecpid.compiled import kernel_named
    from ecpid.controllers import pid as pid_module

    law = kernel_named("ecpid.controllers.pid", "_pid_law")
    run = law.compiled() if compiled else law.py_func
    bank = pid_module.PIDBank([PID(kp, ki, kd, dt=0.01, **options)
                               for (kp, ki, kd), options in zip(gains, LANE_OPTIONS)])
    n = bank.n
    state = {"integral": np.zeros(n), "derivative": np.zeros(n), "source_prev": np.zeros(n), "unstarted": True}
    rng = np.random.default_rng(seed)
    unstarted = bank._any_bumpless
    for k in range(80):
        setpoints = rng.choice([0.0, 0.5, -1.0, 3.0], n) + 0.01 * rng.standard_normal(n)
        measurements = rng.standard_normal(n) * (1e3 if k == 50 else 1.0)
        if k == 70:
            measurements[2] = np.nan  # a lane gone non-finite stays so, the others go on
        expected_u, expected_signals = _numpy_update(bank, state, setpoints, measurements)
        run(setpoints, measurements, unstarted, bank._on_measurement, bank._bumpless, bank._clamping, bank._kp,
            bank._ki_dt, bank._d_decay, bank._d_gain, bank._back_gain, bank._low, bank._high, bank._integral,
            bank._derivative, bank._source_prev, bank.signals, bank._u)
        unstarted = False
        assert bank._u.tobytes() == expected_u.tobytes(), k
        assert bank.signals.tobytes() == expected_signals.tobytes(), k
        for name in ("integral", "derivative", "source_prev"):
            assert getattr(bank, f"_{name}").tobytes() == state[name].tobytes(), (k, name)
