"""ecpid.controllers.lqr, pinned where mutation testing found it unwatched, on small
hand-made linear plants (no MuJoCo): the exact one-line message for each bad option, the
gains against python-control's and scipy's own Riccati solutions (the 1e-12 regulariser
that makes a singular weight acceptable included), the Kalman gain, the steady-state
feed-forward and the integral action on a simulated loop, the integrals stopping at the
actuator limits (and not at them exactly), the logged signals, reset, the bank's input
forms, and ``state_space()`` against the design and the simulated law."""

import math

import control
import numpy as np
import pytest
import scipy.linalg

from ecpid.analysis.linearize import Linearization
from ecpid.controllers.lqr import LQR, LQRBank

DT = 0.01
K_SPRING, DAMPING = 4.0, 0.5  # each loop: x'' = -k x - c x' + u (angle, rate)
NAMES = ("a", "b")
U0 = (0.3, -0.2)   # trim commands of the loops
Y0 = (0.1, -0.4)   # the loops' measured angles at the operating point (their rates: 0)


def spring_plant(loops: int) -> tuple[np.ndarray, np.ndarray]:
    """``loops`` independent mass-spring-dampers, zero-order-hold over DT (states: angle,
    rate of each loop in turn)."""
    Ac = np.array([[0.0, 1.0], [-K_SPRING, -DAMPING]])
    Bc = np.array([[0.0], [1.0]])
    block = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * DT)
    A1, B1 = block[:2, :2], block[:2, 2:]
    return scipy.linalg.block_diag(*[A1] * loops), scipy.linalg.block_diag(*[B1] * loops)


def linearization(A, B, C, u0, y0, dt=DT) -> Linearization:
    A, B, C = (np.asarray(x) for x in (A, B, C))
    return Linearization(A=A, B=B, C=C, dt=dt, u0=np.asarray(u0), y0=np.asarray(y0),
                         states=[f"x{i}" for i in range(A.shape[0])], removed=[],
                         trim_residual=np.zeros(C.shape[0]))


def spring_lqr(loops=1, *, rates=True, q=None, r=None, integral=(), noise=None) -> LQR:
    """An LQR on ``spring_plant(loops)``: it sees each loop's angle and, with ``rates``,
    observes the rates too (the whole state: a static estimate); without, a Kalman
    filter estimates the rates."""
    A, B = spring_plant(loops)
    angles = np.eye(2 * loops)[0::2]
    C = np.vstack([angles, np.eye(2 * loops)[1::2]]) if rates else angles
    drives = NAMES[:loops]
    observe = tuple(f"{x}_rate" for x in drives) if rates else ()
    p = C.shape[0]
    y0 = np.concatenate([Y0[:loops], np.zeros(p - loops)])
    q = [100.0] * loops + [1.0] * (p - loops) if q is None else q
    r = [0.01] * loops if r is None else r
    extra = {} if noise is None else {"measurement_noise": noise}
    return LQR(dt=DT, drives=drives, observe=observe, q=q, r=r, integral=integral,
               linear_model=linearization(A, B, C, U0[:loops], y0), **extra)


def simulate(lqr: LQR, setpoint, steps: int, disturbance=0.0):
    """The LQR closing the loop on its own linear model (deviation state x from the
    operating point), with a constant input disturbance; returns the outputs and
    commands of every step and the last signals."""
    lin = lqr.linear_model
    m = len(lqr.drives)
    x = np.zeros(lin.A.shape[0])
    sp = np.broadcast_to(np.asarray(setpoint, dtype=float), (m,)).copy()
    ys, us = [], []
    for _ in range(steps):
        y = lin.y0 + lin.C @ x
        u = lqr.update(sp, y[:m], y[m:])
        x = lin.A @ x + lin.B @ (u - lin.u0 + disturbance)
        ys.append(y)
        us.append(u)
    return np.array(ys), np.array(us)


def reference_gain(A, B, Q, R) -> np.ndarray:
    """K of the discrete LQR from scipy's Riccati solution (independent of python-control)."""
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def message(**kwargs) -> str:
    """The message LQR(...) refuses these options with (no linear model: options only)."""
    options = dict(dt=DT, drives=("a",), observe=("a_rate",), q=[1.0, 1.0], r=[1.0])
    options.update(kwargs)
    with pytest.raises(ValueError) as info:
        LQR(**options)
    return str(info.value)


# --- options ------------------------------------------------------------------------


@pytest.mark.parametrize("options, expected", [
    ({"q": 5}, "q must be a list of 2 numbers, got 5"),
    ({"q": [1.0, "x"]}, "q[1] must be a number, got 'x'"),
    ({"q": [1.0, math.nan]}, "q[1] must be finite, got nan"),
    ({"q": [1.0]}, "q must have 2 entries, got 1"),
    ({"q": [1.0, -1.0]}, "q: every entry must be >= 0, got [1.0, -1.0]"),
    ({"r": [0.0]}, "r: every entry must be > 0, got [0.0]"),
    ({"integral": [-2.0]}, "integral: every entry must be >= 0, got [-2.0]"),
    ({"dt": 0.0}, "dt must be > 0, got 0.0"),
    ({"measurement_noise": 0.0}, "measurement_noise must be > 0, got 0.0"),
    ({"drives": (), "observe": (), "q": [], "r": []}, "drives: an LQR drives at least one loop"),
])
def test_each_bad_option_has_its_own_one_line_message(options, expected):
    """The user reads which field is wrong, which entry, and what is allowed."""
    assert message(**options) == expected


def test_zero_output_and_integral_weights_are_accepted():
    """q and integral only need >= 0 (an output or an integral may be left unweighted);
    r alone must be > 0."""
    lqr = LQR(dt=DT, drives=("a",), observe=("a_rate",), q=[0.0, 1.0], r=[1.0], integral=[0.0])
    assert lqr.q.tolist() == [0.0, 1.0] and lqr.integral.tolist() == [0.0]


def test_a_fresh_controller_has_zero_signals_and_resets_before_any_step():
    """The contract: ``signals`` is a preallocated array from the start; reset works
    before the first update, and the first update after it runs."""
    lqr = spring_lqr(1, integral=[10.0])
    assert isinstance(lqr.signals, np.ndarray) and lqr.signals.tolist() == [0.0, 0.0]
    lqr.reset()
    u = lqr.update(np.array([0.2]), np.array([Y0[0]]), np.array([0.0]))
    assert u.shape == (1,) and np.isfinite(u).all()


# --- the design -----------------------------------------------------------------------


def test_gains_equal_scipy_riccati_and_stabilise_the_plant():
    """Without integrals: Kx is the DARE gain of Q = C' diag(q) C + 1e-12 I; the full gain
    [Kx Kz] is Kx alone (Kz has no columns); the closed loop's eigenvalues are python-
    control's own and inside the unit circle."""
    lqr = spring_lqr(2)
    lin, d = lqr.linear_model, lqr.design
    A, B, C = lin.A, lin.B, lin.C
    Q, R = C.T @ np.diag(lqr.q) @ C + 1e-12 * np.eye(4), np.diag(lqr.r)
    K = reference_gain(A, B, Q, R)
    np.testing.assert_allclose(np.hstack([d.Kx, d.Kz]), K, rtol=1e-9, atol=1e-12)
    _, _, eigs = control.dlqr(A, B, Q, R)
    closed = np.linalg.eigvals(A - B @ d.Kx)
    np.testing.assert_allclose(np.sort_complex(closed), np.sort_complex(eigs), rtol=1e-9)
    assert np.abs(closed).max() < 1.0


def test_a_singular_weight_is_regularised_by_exactly_1e_12():
    """An unweighted marginal mode (an integrator, q = 0) has no LQR solution without
    the regulariser; with Q = 1e-12 the gain is scipy's for exactly that Q (about 1e-6,
    so the regulariser's sign and size show)."""
    A, B, C = np.array([[1.0]]), np.array([[DT]]), np.array([[1.0]])
    lqr = LQR(dt=DT, drives=("a",), q=[0.0], r=[1.0], linear_model=linearization(A, B, C, [0.0], [0.0]))
    K = reference_gain(A, B, np.array([[1e-12]]), np.eye(1))
    np.testing.assert_allclose(lqr.design.Kx, K, rtol=1e-6)
    assert 0.0 < lqr.design.Kx[0, 0] < 1.0  # stabilising, and not a design for Q = I


def test_an_unweighted_integral_is_regularised_by_exactly_1e_12():
    """Same for the integral state: integral = [0] leaves the integrator weighted by the
    regulariser only; the gain equals scipy's on the augmented plant with 1e-12 I."""
    A, B, C = np.array([[0.9]]), np.array([[DT]]), np.array([[1.0]])
    lqr = LQR(dt=DT, drives=("a",), q=[1.0], r=[1.0], integral=[0.0],
              linear_model=linearization(A, B, C, [0.0], [0.0]))
    Aa = np.array([[0.9, 0.0], [-DT, 1.0]])
    Ba = np.array([[DT], [0.0]])
    K = reference_gain(Aa, Ba, np.diag([1.0, 0.0]) + 1e-12 * np.eye(2), np.eye(1))
    np.testing.assert_allclose(np.hstack([lqr.design.Kx, lqr.design.Kz]), K, rtol=1e-6)


def test_integral_gains_solve_the_augmented_riccati_equation():
    """With integrals: z+ = z - dt C_m x (z integrates r - y), weighted by diag(integral);
    [Kx Kz] is scipy's DARE gain of that augmented plant, and it is stable."""
    lqr = spring_lqr(2, integral=[1000.0, 300.0])
    lin, d = lqr.linear_model, lqr.design
    A, B, C = lin.A, lin.B, lin.C
    Aa = np.block([[A, np.zeros((4, 2))], [-DT * C[:2], np.eye(2)]])
    Ba = np.vstack([B, np.zeros((2, 2))])
    Qa = scipy.linalg.block_diag(C.T @ np.diag(lqr.q) @ C, np.diag([1000.0, 300.0])) + 1e-12 * np.eye(6)
    K = reference_gain(Aa, Ba, Qa, np.diag(lqr.r))
    np.testing.assert_allclose(np.hstack([d.Kx, d.Kz]), K, rtol=1e-9)
    assert np.abs(np.linalg.eigvals(Aa - Ba @ K)).max() < 1.0


def test_outputs_that_determine_the_state_give_a_static_estimate():
    """Angles and rates are the whole state: no filter, x = C+ dy exactly."""
    d = spring_lqr(2).design
    assert d.static and d.filter_gain is None
    np.testing.assert_allclose(d.estimate, np.linalg.pinv(d.C), rtol=1e-12)
    np.testing.assert_allclose(d.estimate @ d.C, np.eye(4), atol=1e-12)


def test_the_kalman_gain_is_the_stationary_filter_of_the_riccati_equation():
    """Angles only (rank 2 of 4 states): the current-estimate gain P C'(C P C' + R)^-1,
    P the prediction covariance from scipy's DARE with unit process noise and
    R = measurement_noise I (two outputs, so the noise's matrix form matters)."""
    lqr = spring_lqr(2, rates=False, noise=0.3)
    d = lqr.design
    assert not d.static and d.estimate is None
    A, C = d.A, d.C
    P = scipy.linalg.solve_discrete_are(A.T, C.T, np.eye(4), 0.3 * np.eye(2))
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + 0.3 * np.eye(2))
    np.testing.assert_allclose(d.filter_gain, M, rtol=1e-8, atol=1e-12)
    assert np.abs(np.linalg.eigvals((np.eye(4) - M @ C) @ A)).max() < 1.0


def test_the_steady_state_map_is_the_plants_equilibrium():
    """A spring holds angle dr with force k dr and zero rate (the continuous plant's
    equilibrium, kept by zero-order hold): Nx = [1, 0]', Nu = k."""
    d = spring_lqr(1).design
    np.testing.assert_allclose(d.Nx, [[1.0], [0.0]], atol=1e-9)
    np.testing.assert_allclose(d.Nu, [[K_SPRING]], rtol=1e-9)


def test_the_design_holds_a_float64_operating_point():
    """Integer trims (a linearisation at zero torque, say) are stored as float64."""
    A, B = spring_plant(1)
    lqr = LQR(dt=DT, drives=("a",), observe=("a_rate",), q=[1.0, 1.0], r=[1.0],
              linear_model=linearization(A, B, np.eye(2), [1], [0, 0]))
    assert lqr.design.u0.dtype == np.float64 and lqr.design.y0.dtype == np.float64
    assert lqr.design.u0.tolist() == [1.0] and lqr.design.y0.tolist() == [0.0, 0.0]


def test_an_unstabilisable_plant_is_refused_with_python_controls_reason():
    """A mode the input cannot reach (B = 0) that grows: the message says the design
    failed, the number of states, and python-control's own reason."""
    A, B, C = np.array([[2.0]]), np.array([[0.0]]), np.array([[1.0]])
    with pytest.raises(Exception) as direct:
        control.dlqr(A, B, np.array([[1.0 + 1e-12]]), np.eye(1))
    with pytest.raises(ValueError) as info:
        LQR(dt=DT, drives=("a",), q=[1.0], r=[1.0], linear_model=linearization(A, B, C, [0.0], [0.0]))
    assert str(info.value) == f"LQR design failed on the plant's linearisation (1 states): {direct.value}"


def test_an_undetectable_plant_is_refused_telling_to_observe_more():
    """A growing mode the outputs cannot see: no Kalman filter; the message gives the
    reason (python-control's) and the remedy."""
    A, B, C = np.diag([2.0, 0.5]), np.array([[1.0], [1.0]]), np.array([[0.0, 1.0]])
    with pytest.raises(Exception) as direct:
        control.dlqe(A, np.eye(2), C, np.eye(2), 1e-6 * np.eye(1))
    with pytest.raises(ValueError) as info:
        LQR(dt=DT, drives=("a",), q=[1.0], r=[1.0], linear_model=linearization(A, B, C, [0.0], [0.0]))
    assert str(info.value) == (f"LQR: no Kalman filter for the observed outputs ({direct.value}); "
                               "observe more signals")


# --- the closed loop ----------------------------------------------------------------------


@pytest.mark.parametrize("rates", [True, False])
def test_a_step_is_tracked_with_zero_error_without_integrals(rates):
    """The feed-forward (x_r, u_r) alone makes the linear model settle exactly at the
    setpoint, holding it with the spring's force: u = u0 + k (r - y0)."""
    lqr = spring_lqr(1, rates=rates)
    r = Y0[0] + 0.5
    ys, us = simulate(lqr, r, 1500)
    assert abs(ys[-1, 0] - r) < 1e-9
    assert abs(us[-1, 0] - (U0[0] + K_SPRING * 0.5)) < 1e-7


def test_integral_action_rejects_a_constant_disturbance():
    """A constant input disturbance w: with integrals the error goes to zero and the
    integral term ends at exactly -w (feedback at zero, the state at x_r); without, the
    loop settles off the setpoint."""
    w, r = 0.7, Y0[0] + 0.2
    lqr = spring_lqr(1, integral=[1000.0])
    ys, us = simulate(lqr, r, 1500, disturbance=w)
    assert abs(ys[-1, 0] - r) < 1e-9
    feedback, integral = lqr.signals
    assert abs(integral + w) < 1e-7 and abs(feedback) < 1e-7
    # Without integral action the same loop keeps an offset (the disturbance is not seen).
    ys, _ = simulate(spring_lqr(1), r, 1500, disturbance=w)
    assert abs(ys[-1, 0] - r) > 1e-3


def test_the_signals_are_each_loops_feedback_and_integral_terms():
    """signals = [a.feedback, a.integral, b.feedback, b.integral]: -Kx (x - x_r) from this
    step's outputs, and -Kz z with z the integral of the errors of the steps before
    (dt (r - y) each)."""
    lqr = spring_lqr(2, integral=[1000.0, 300.0])
    d = lqr.design
    sp = np.array([0.5, 0.25])
    y1, y2 = np.array([0.12, -0.38, 0.3, -0.6]), np.array([0.15, -0.35, 0.2, -0.1])
    u1 = lqr.update(sp, y1[:2], y1[2:])
    x_r = d.Nx @ (sp - d.y0[:2])
    feedback = -d.Kx @ (d.estimate @ (y1 - d.y0) - x_r)
    np.testing.assert_allclose(lqr.signals, [feedback[0], 0.0, feedback[1], 0.0], rtol=1e-12)
    np.testing.assert_allclose(u1, d.u0 + d.Nu @ (sp - d.y0[:2]) + feedback, rtol=1e-12)
    lqr.update(sp, y2[:2], y2[2:])
    feedback = -d.Kx @ (d.estimate @ (y2 - d.y0) - x_r)
    integral = -d.Kz @ (DT * (sp - y1[:2]))
    np.testing.assert_allclose(lqr.signals, [feedback[0], integral[0], feedback[1], integral[1]], rtol=1e-12)
    assert np.abs(integral).min() > 1e-3 and np.abs(feedback).min() > 1e-3


def test_reset_restores_the_initial_state():
    """After reset: the signals are zero and the same inputs give the same commands and
    signals again, bit for bit (filter and integrals emptied)."""
    lqr = spring_lqr(1, rates=False, integral=[1000.0])
    rng = np.random.default_rng(4)
    inputs = [(rng.normal(size=1), rng.normal(size=1)) for _ in range(6)]
    empty = np.zeros(0)

    def run():
        out = []
        for sp, y in inputs:
            u = lqr.update(sp, y, empty)
            out.append((u.copy(), lqr.signals.copy()))
        return out

    first = run()
    assert np.abs(first[-1][1]).min() > 0.0
    lqr.reset()
    assert lqr.signals.tolist() == [0.0, 0.0]
    again = run()
    for (u, s), (u2, s2) in zip(first, again):
        assert np.array_equal(u, u2) and np.array_equal(s, s2)


def saturation_run(lqr, sp, y, steps=3):
    """Commands and integral signals of ``steps`` steps at fixed setpoint and outputs."""
    us, integrals = [], []
    for _ in range(steps):
        us.append(lqr.update(np.array([sp]), np.array([y]), np.array([0.0]))[0])
        integrals.append(lqr.signals[1])
    return us, integrals


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_integrals_stop_while_the_command_is_saturated(side):
    """A step far beyond what the actuator gives: the command sits at the limit and the
    integral holds (it stays exactly zero), on either side."""
    lqr = spring_lqr(1, integral=[1000.0])
    lqr.set_actuator_limits([(-1.0, 1.0)])
    us, integrals = saturation_run(lqr, Y0[0] + side * 5.0, Y0[0])
    assert us == [side * 1.0] * 3
    assert integrals == [0.0] * 3


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_command_exactly_at_its_limit_still_integrates(side):
    """Saturated means beyond the limit: a command equal to it is delivered whole, so the
    integral runs on as in the unlimited loop."""
    sp, y = Y0[0] + side * 0.3, Y0[0]
    free = spring_lqr(1, integral=[1000.0])
    us, integrals = saturation_run(free, sp, y, steps=2)
    limited = spring_lqr(1, integral=[1000.0])
    edge = us[0]
    limited.set_actuator_limits([(edge, math.inf)] if side < 0 else [(-math.inf, edge)])
    us_limited, integrals_limited = saturation_run(limited, sp, y, steps=2)
    assert us_limited[0] == edge
    assert integrals_limited[1] == integrals[1] and integrals[1] != 0.0
    # The rate: one step of dt * error through -Kz.
    assert integrals[1] == pytest.approx(-free.design.Kz[0, 0] * DT * (sp - y), rel=1e-12)


def test_a_static_estimate_has_no_memory():
    """With the whole state seen, the command depends on this step's outputs only: after
    a history of large outputs it is the fresh controller's, to rounding of the small
    ones (no filter state carried)."""
    used, fresh = spring_lqr(2), spring_lqr(2)
    sp = np.array([0.5, -0.1])
    for big in ([1e6, -2e6, 3e5, 4e6], [-5e6, 1e6, 2e6, -3e5]):
        used.update(sp, np.array(big[:2]), np.array(big[2:]))
    y = np.array([0.11, -0.39, 0.002, 0.001])
    np.testing.assert_allclose(used.update(sp, y[:2], y[2:]), fresh.update(sp, y[:2], y[2:]),
                               rtol=1e-13, atol=0.0)


def test_a_bank_without_observed_signals_takes_none_and_offsets_by_y0():
    """A controller that observes nothing: the bank takes observed=None or an empty
    array alike, and at the operating point (y = r = y0) commands exactly u0."""
    lqr = spring_lqr(1, rates=False)
    sp, y = np.array([[Y0[0]]]), np.array([[Y0[0]]])
    bank_none, bank_empty = LQRBank([lqr]), LQRBank([lqr])
    u_none = bank_none.update(sp, y).copy()
    assert u_none.tolist() == [[U0[0]]]
    assert np.array_equal(u_none, bank_empty.update(sp, y, np.zeros((1, 0))))
    assert lqr.update(sp[0], y[0], np.zeros(0)).tolist() == [U0[0]]
    rng = np.random.default_rng(5)
    for _ in range(5):
        sp, y = rng.normal(size=(1, 1)), rng.normal(size=(1, 1))
        assert np.array_equal(bank_none.update(sp, y), bank_empty.update(sp, y, np.zeros((1, 0))))


def test_a_bank_starts_with_zero_signals_and_refuses_what_it_cannot_run():
    """A new bank's signals are zero; a lane without a linear model, or lanes of
    different bank groups, are refused with their one-line message."""
    bank = LQRBank([spring_lqr(1), spring_lqr(1)])
    assert bank.signals.shape == (2, 2) and not bank.signals.any()
    bare = LQR(dt=DT, drives=("a",), q=[1.0], r=[1.0])
    with pytest.raises(ValueError) as info:
        LQRBank([bare])
    assert str(info.value) == "an LQR without its linear_model cannot run (the runner gives it)"
    with pytest.raises(ValueError) as info:
        LQRBank([spring_lqr(1), spring_lqr(1, rates=False)])
    assert str(info.value) == "an LQR bank takes LQRs of one bank_group"


# --- state_space() ----------------------------------------------------------------------------


def test_state_space_needs_the_linear_model():
    lqr = LQR(dt=DT, drives=("a",), q=[1.0], r=[1.0])
    with pytest.raises(ValueError) as info:
        lqr.state_space()
    assert str(info.value) == "an LQR without its linear_model has no state space"


def test_a_static_regulator_without_integrals_is_a_pure_gain():
    """No states: A 0x0, B 0xp, C mx0, and D = Kx C+; closing the loop e = -C x through it
    gives A - B Kx, whose eigenvalues are python-control's design."""
    lqr = spring_lqr(2)
    A, B, C, D = lqr.state_space()
    assert (A.shape, B.shape, C.shape, D.shape) == ((0, 0), (0, 4), (2, 0), (2, 4))
    lin = lqr.linear_model
    Q = lin.C.T @ np.diag(lqr.q) @ lin.C + 1e-12 * np.eye(4)
    K, _, eigs = control.dlqr(lin.A, lin.B, Q, np.diag(lqr.r))
    np.testing.assert_allclose(D, K @ np.linalg.pinv(lin.C), rtol=1e-9, atol=1e-12)
    closed = np.linalg.eigvals(lin.A - lin.B @ D @ lin.C)
    np.testing.assert_allclose(np.sort_complex(closed), np.sort_complex(eigs), rtol=1e-9)


def test_a_kalman_regulators_loop_has_the_design_and_filter_eigenvalues():
    """With a filter, the loop closed through state_space() has the regulator's
    eigenvalues (A - B Kx) and the filter's ((I - M C) A): the separation principle."""
    lqr = spring_lqr(1, rates=False)
    Ak, Bk, Ck, Dk = lqr.state_space()
    d = lqr.design
    assert (Ak.shape, Bk.shape, Ck.shape, Dk.shape) == ((2, 2), (2, 1), (1, 2), (1, 1))
    # Plant x+ = A x + B u, e = -C x; controller xc+ = Ak xc + Bk e, u = Ck xc + Dk e.
    loop = np.block([[d.A - d.B @ Dk @ d.C, d.B @ Ck], [-Bk @ d.C, Ak]])
    expected = np.convolve(np.poly(d.A - d.B @ d.Kx), np.poly((np.eye(2) - d.filter_gain @ d.C) @ d.A))
    np.testing.assert_allclose(np.poly(loop), expected, atol=1e-9)


@pytest.mark.parametrize("rates, integral, states", [
    (True, [1000.0], 1), (False, [], 2), (False, [1000.0], 3), (True, [], 0)])
def test_state_space_is_the_law_of_one_loop(rates, integral, states):
    """One driven loop (a single integral included): state_space() has the filter's and
    the integral's states and gives the commands update computes with the setpoint held."""
    lqr = spring_lqr(1, rates=rates, integral=integral)
    A, B, C, D = lqr.state_space()
    p = 2 if rates else 1
    assert (A.shape, B.shape, C.shape, D.shape) == ((states, states), (states, p), (1, states), (1, p))
    d = lqr.design
    rng = np.random.default_rng(6)
    x = np.zeros(states)
    for _ in range(30):
        dy = 1e-2 * rng.normal(size=p)
        u = lqr.update(d.y0[:1], d.y0[:1] + dy[:1], d.y0[1:] + dy[1:]) - d.u0
        e = -dy
        expected = C @ x + D @ e
        x = A @ x + B @ e
        np.testing.assert_allclose(u, expected, rtol=1e-9, atol=1e-12)


# --- the bank's kernels against numpy's array form ---------------------------------------------

def _numpy_update(bank, state, setpoints, measurements, observed):
    """The bank's step as numpy array code (how ``LQRBank.update`` was written before its
    kernels): ``state`` holds its own x and z; returns u_sat and the signals."""
    m, matmul = bank.m, np.matmul
    x, z = state["x"], state["z"]
    dy = np.zeros((bank.n, bank._C.shape[1]))
    dy[:, :m] = measurements
    if observed.shape[1]:
        dy[:, m:] = observed
    np.subtract(dy, bank._y0, dy)
    if bank._static:
        estimate = matmul(bank._gain, dy[:, :, None])[:, :, 0]
    else:
        innovation = dy - matmul(bank._C, x[:, :, None])[:, :, 0]
        estimate = x + matmul(bank._gain, innovation[:, :, None])[:, :, 0]
    dr = setpoints - bank._y0[:, :m]
    dx = estimate - matmul(bank._Nx, dr[:, :, None])[:, :, 0]
    feedback = -matmul(bank._Kx, dx[:, :, None])[:, :, 0]
    integral = -matmul(bank._Kz, z[:, :, None])[:, :, 0] if bank._integrating else np.zeros((bank.n, m))
    u = bank._u0 + matmul(bank._Nu, dr[:, :, None])[:, :, 0]
    u = u + feedback
    u = u + integral
    saturated = (u > bank._high) | (u < bank._low)
    u_sat = np.minimum(np.maximum(u, bank._low), bank._high)
    if bank._integrating:
        step = bank._dt * (setpoints - measurements)
        np.copyto(step, 0.0, where=saturated)
        np.add(z, step, z)
    if not bank._static:
        du = u_sat - bank._u0
        x[:] = matmul(bank._A, estimate[:, :, None])[:, :, 0] + matmul(bank._B, du[:, :, None])[:, :, 0]
    signals = np.zeros((bank.n, 2 * m))
    signals[:, 0::2], signals[:, 1::2] = feedback, integral
    return u_sat, signals


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "interpreted"])
@pytest.mark.parametrize("rates", [True, False], ids=["static", "kalman"])
@pytest.mark.parametrize("integral", [(), (1000.0, 10.0)], ids=["plain", "integrating"])
def test_the_banks_kernels_compute_what_numpy_did_bit_for_bit(compiled, rates, integral, monkeypatch):
    """Three lanes with their own limits (one always saturated, one never), steps that
    saturate, a -0.0 setpoint deviation and a lane gone nan: each step's commands,
    signals and state equal numpy's array form, bit for bit, compiled and interpreted.
    Where two nans meet in a sum, IEEE 754 leaves the sign of the nan it returns open
    (numpy's own scalars and arrays differ in it): nans compare as nan, in place."""
    from ecpid.compiled import kernel_named
    from ecpid.controllers import lqr as lqr_module

    for name in ("_deviations", "_innovation", "_estimate", "_command", "_advance"):
        law = kernel_named("ecpid.controllers.lqr", name)
        monkeypatch.setattr(lqr_module, name, law.compiled() if compiled else law.py_func)
    lanes = []
    for low, high in [(-0.5, 0.5), (-1e9, 1e9), (0.25, 0.3)]:
        lqr = spring_lqr(2, rates=rates, integral=integral)
        lqr.set_actuator_limits([(low, high), (low, high)])
        lanes.append(lqr)
    bank = LQRBank(lanes)
    if rates:
        bank._y0[:, 2:] = [0.3, -0.2]  # an operating point off zero for the observed rates too
    state = {"x": np.zeros((3, bank._A.shape[1])), "z": np.zeros((3, 2))}
    rng = np.random.default_rng(7)
    for k in range(60):
        setpoints = np.array(Y0)[None, :] + rng.choice([0.0, 0.2, -1.0], (3, 2))
        if k == 10:
            setpoints[1, 0] = -0.0 + Y0[0]  # an exact zero deviation
        measurements = np.array(Y0)[None, :] + 0.1 * rng.standard_normal((3, 2))
        if k >= 40:
            measurements[2, 1] = np.nan  # a lane gone non-finite stays so; the others go on
        observed = 0.5 * rng.standard_normal((3, 2)) if rates else np.zeros((3, 0))
        expected_u, expected_signals = _numpy_update(bank, state, setpoints, measurements, observed)
        u = bank.update(setpoints, measurements, observed)
        for got, expected in [(u, expected_u), (bank.signals, expected_signals), (bank._x, state["x"]),
                              (bank._z, state["z"])]:
            assert _nan_as_one(got) == _nan_as_one(expected), k
        assert np.isnan(u[2]).all() == (k >= 40) and np.isfinite(u[:2]).all(), k


def _nan_as_one(values: np.ndarray) -> bytes:
    """The bytes of ``values`` with every nan as numpy's ``nan``."""
    return np.where(np.isnan(values), np.nan, values).tobytes()


def test_a_bank_refuses_observed_signals_of_another_count():
    """The kernels index without bounds checks: observed must have one column per
    observed signal (here two), or the step refuses it."""
    bank = LQRBank([spring_lqr(2, rates=True)])
    with pytest.raises(ValueError, match="observed has 1 signals, the LQRs observe 2"):
        bank.update(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 1)))
