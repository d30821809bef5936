"""ecpid.analysis.linear: controllers as state space, closed loops, poles and margins,
checked against the real controllers and against python-control."""

import math

import control
import numpy as np
import pytest

from ecpid.analysis import linear
from ecpid.controllers.ecpidunn import ECPIDUNN
from ecpid.controllers.pid import PID


def _simulate(system, errors):
    x = np.zeros(system.order)
    out = []
    for e in errors:
        out.append(float((system.C @ x)[0] + system.D[0, 0] * e)) if system.order else out.append(system.D[0, 0] * e)
        x = system.A @ x + system.B[:, 0] * e
    return np.array(out)


@pytest.mark.parametrize("preset", ["textbook", "fair"])
def test_pid_system_is_the_controller_below_its_limits(preset):
    # The fair preset's derivative is on the measurement: with the setpoint held at 0
    # the error is -measurement, so both see the same sequence.
    rng = np.random.default_rng(4)
    errors = 0.01 * rng.standard_normal(300)
    pid = PID(2.9, 1.5, 3.5, dt=0.01, preset=preset)
    pid.reset()
    if preset == "fair":
        # Bumpless start: the first update takes its derivative sample (0) and leaves every
        # term 0, so the PID starts as the state space does, from e_prev = 0.
        pid.update(0.0, 0.0)
    expected = np.array([pid.update(0.0, -e) for e in errors])
    system = linear.pid_system(pid.kp, pid.ki, pid.kd, pid.dt, pid.derivative_filter)
    np.testing.assert_allclose(_simulate(system, errors), expected, rtol=1e-12, atol=1e-13)


def test_reference_law_slope_is_the_finite_difference_of_the_controller():
    c = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, mode="reference", seed=7)
    k = 2.9 + 1.5 * 0.01 + 3.5 / 0.01
    h = 1e-7
    slope = (c.update(h, 0.0) - c.update(-h, 0.0)) / (2 * h)
    assert slope == pytest.approx(k, rel=1e-7)  # central difference: O(h^2) of a smooth law
    assert k == pytest.approx(352.915)  # the README's "about 353"


def _pan_axis(I, b, dt, order):
    """One pan-tilt axis I w' + b w = u, state (angle, rate), one step of ``order``."""
    if order == "zoh":
        sys = control.c2d(control.ss([[0, 1], [0, -b / I]], [[0], [1 / I]], [[1, 0]], [[0]]), dt, "zoh")
        return np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C)
    a = 1 - dt * b / I
    if order == "semi_implicit":
        return np.array([[1, dt * a], [0, a]]), np.array([[dt * dt / I], [dt / I]]), np.array([[1.0, 0.0]])
    return np.array([[1, dt], [0, a]]), np.array([[0.0], [dt / I]]), np.array([[1.0, 0.0]])


@pytest.mark.parametrize("order, radius", [("semi_implicit", math.sqrt(1 - 0.01)), ("euler", None), ("zoh", None)])
def test_reference_law_on_the_pan_axis_matches_the_closed_form(order, radius):
    dt, I, b = 0.01, 0.3, 0.3
    k = 2.9 + 1.5 * dt + 3.5 / dt
    A, B, C = _pan_axis(I, b, dt, order)
    poles = np.linalg.eigvals(linear.closed_loop(A, B, C, [linear.static_gain(k)]))
    if order == "euler":  # |z|^2 = 1 - dt b/I + dt^2 K/I (the characteristic polynomial's constant)
        radius = math.sqrt(1 - dt * b / I + dt * dt * k / I)
    if order == "zoh":  # python-control's own closed loop of the same discretisation
        radius = max(abs(control.feedback(control.ss(A, B, C, 0, dt), k).poles()))
    assert linear.spectral_radius(poles) == pytest.approx(radius, rel=1e-12)
    # The values the issue quotes: 0.995 semi-implicit, about 1.02 ZOH, about 1.05 Euler.
    assert round(linear.spectral_radius(poles), 2) == {"semi_implicit": 0.99, "zoh": 1.02, "euler": 1.05}[order] \
        or order == "semi_implicit" and round(linear.spectral_radius(poles), 3) == 0.995


def test_margins_agree_with_python_control_on_a_pid_loop():
    dt = 0.01
    A, B, C = _pan_axis(0.3, 0.3, dt, "zoh")
    pid = linear.pid_system(2.9, 1.5, 3.5, dt)
    ours = linear.margins(*linear.closed_loop(A, B, C, [pid], broken=0), dt)
    loop = control.ss(pid.A, pid.B, pid.C, pid.D, dt) * control.ss(A, B, C, 0, dt)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(loop, method="poly")
    assert ours["phase_margin_deg"] == pytest.approx(pm, abs=0.05)  # grid of 400 points/decade
    assert ours["gain_margin_db"] == pytest.approx(20 * math.log10(gm), abs=0.05)
    assert ours["gain_crossover_rad_s"] == pytest.approx(wgc, rel=1e-2)


def _same(a, b) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_margins_are_python_controls_frd_margins_bit_for_bit():
    """``_frd_margins`` (the spline evaluated at all frequencies at once) gives what
    python-control's ``stability_margins`` gives for the same ``frd``, bit for bit: the
    head's PID loop and random loops with none, one or several crossings of each kind."""
    dt = 0.01
    A, B, C = _pan_axis(0.3, 0.3, dt, "zoh")
    systems = [linear.closed_loop(A, B, C, [linear.pid_system(2.9, 1.5, 3.5, dt)], broken=0)]
    rng = np.random.default_rng(11)
    for _ in range(40):
        n = int(rng.integers(1, 7))
        A = rng.normal(size=(n, n))
        A *= rng.uniform(0.3, 1.1) / max(abs(np.linalg.eigvals(A)))
        systems.append((A, rng.normal(size=(n, 1)), 10.0 ** rng.uniform(-1, 1.5) * rng.normal(size=(1, n))))
    nyquist = math.pi / dt
    omega = nyquist * np.logspace(-5, 0, 2001)
    omega[-1] = nyquist * (1 - 1e-9)
    kinds = set()
    for A, B, C in systems:
        response = linear.frequency_response(A, B, C, omega, dt)
        ours = linear._frd_margins(response, omega)
        gm, pm, _, wpc, wgc, _ = control.stability_margins(control.frd(response, omega, dt))
        assert all(_same(float(a), float(b)) for a, b in zip(ours, (gm, pm, wpc, wgc))), (ours, (gm, pm, wpc, wgc))
        kinds.add((math.isfinite(ours[0]), math.isfinite(ours[1])))
    assert kinds == {(True, True), (True, False), (False, True), (False, False)}  # every case met


def test_moved_poles_leave_a_decoupled_axis_out():
    dt = 0.01
    A1, B1, C1 = _pan_axis(0.3, 0.3, dt, "semi_implicit")
    A2, B2, C2 = _pan_axis(0.7, 0.7, dt, "semi_implicit")
    A = np.block([[A1, np.zeros((2, 2))], [np.zeros((2, 2)), A2]])
    B = np.block([[B1, np.zeros((2, 1))], [np.zeros((2, 1)), B2]])
    C = np.block([[C1, np.zeros((1, 2))], [np.zeros((1, 2)), C2]])
    pan = linear.pid_system(2.9, 1.5, 3.5, dt)
    closed = np.linalg.eigvals(linear.closed_loop(A, B, C, [pan, None]))
    moved, unmoved = linear.moved_poles(closed, np.concatenate([np.linalg.eigvals(A), np.linalg.eigvals(pan.A)]))
    alone = np.linalg.eigvals(linear.closed_loop(A1, B1, C1, [pan]))
    # The textbook PID's e_prev state keeps a pole at 0 in the closed loop too: it counts
    # as unmoved, which changes no radius.
    alone = alone[np.abs(alone) > 1e-12]
    np.testing.assert_allclose(np.sort_complex(moved), np.sort_complex(alone), atol=1e-9)
    np.testing.assert_allclose(np.sort(np.abs(unmoved)), np.sort([0.0, *np.abs(np.linalg.eigvals(A2))]), atol=1e-9)


def test_dominant_pole_gives_the_continuous_pair():
    wn, zeta, dt = 3.0, 0.2, 0.01
    s = complex(-zeta * wn, wn * math.sqrt(1 - zeta ** 2))
    z = np.exp(s * dt)
    got = linear.dominant([z, z.conjugate(), 0.5], dt)
    assert got == pytest.approx((wn, zeta), rel=1e-12)
