"""ecpid.controllers.ecpidunn and .networks, pinned where mutation testing found them
unwatched: the ``maximum``/``minimum`` helpers of ``controllers.base`` (nan on either side), the gain clamp at values
below, at, inside and above distinct per-gain limits, the authors' law and Algorithm 1's
kernel (anti-windup in every direction, the diverged lane) on hand-chosen rho against
the formulas written out plainly here, tau != 1, the bank's lanes against the single
controllers bit for bit, the exact one-line messages, and the networks' forward passes
against plain numpy evaluations of the same weights (biases in every layer, the ReLU's
-0.0). No MuJoCo: every test is a few kernel calls or a few steps of one controller."""

import math
import re

import numpy as np
import pytest

from ecpid.compiled import compiling, kernel_named
from ecpid.controllers import ECPIDUNN
from ecpid.controllers import ecpidunn as mod
from ecpid.controllers.base import maximum, minimum
from ecpid.controllers.ecpidunn import ECPIDUNNBank, _gains, paper_law, reference_law
from ecpid.controllers.networks import DenseStack, ZeroStateLSTMStack, init_dense, init_lstm
from tests.controllers.test_ecpidunn import literal_lstm, literal_mlp

INF, NAN = math.inf, math.nan


def bits(x) -> np.ndarray:
    """The float64 bit patterns (signed zeros and nan told apart from numbers)."""
    return np.asarray(x, dtype=np.float64).view(np.int64)


def params(lanes: list[dict]) -> np.ndarray:
    """A kernel's parameter matrix, one row per lane, laid out by the module's column
    names (the kernels' interface): K0, dt and its derived ratios, limits, gain limits."""
    P = np.zeros((len(lanes), 17))
    for j, c in enumerate(lanes):
        dt, tau = c.get("dt", 0.1), c.get("tau", 1.0)
        P[j, mod._KP0], P[j, mod._KI0], P[j, mod._KD0] = c.get("k0", (0.0, 0.0, 0.0))
        P[j, mod._DT], P[j, mod._INV_DT] = dt, 1.0 / dt
        P[j, mod._INV_TAU], P[j, mod._TAU_OVER_DT], P[j, mod._DT_OVER_TAU] = 1.0 / tau, tau / dt, dt / tau
        P[j, mod._LOW], P[j, mod._HIGH] = c.get("limits", (-INF, INF))
        if "gain_limits" in c:
            P[j, mod._CLAMPED] = 1.0
            for k, (lo, hi) in enumerate(c["gain_limits"]):
                P[j, mod._GAIN_LOW + k], P[j, mod._GAIN_HIGH + k] = lo, hi
    return P


# ---------------------------------------------------------------- maximum / minimum


@pytest.mark.parametrize("a, b, low, high", [
    (1.0, 2.0, 1.0, 2.0), (2.0, 1.0, 1.0, 2.0), (-3.5, -3.5, -3.5, -3.5),
    (-INF, 5.0, -INF, 5.0), (INF, -INF, -INF, INF), (0.25, -1e300, -1e300, 0.25)])
def test_max_min_of_numbers(a, b, low, high):
    """``maximum``/``minimum`` give the larger/smaller operand whichever side it is on."""
    assert maximum(a, b) == high and minimum(a, b) == low


@pytest.mark.parametrize("a, b", [(0.0, -0.0), (-0.0, 0.0), (2.0, 2.0)])
def test_max_min_of_a_tie_are_numpys_bit_for_bit(a, b):
    """On a tie (zeros of either sign) the second operand, as np.maximum/np.minimum give."""
    for ours, theirs in ((maximum, np.maximum), (minimum, np.minimum)):
        assert np.float64(ours(a, b)).tobytes() == theirs(np.float64(a), np.float64(b)).tobytes()
        assert np.float64(ours(a, b)).tobytes() == theirs(np.array([a] * 9), np.array([b] * 9))[4].tobytes()


@pytest.mark.parametrize("a, b", [(NAN, 1.0), (1.0, NAN), (NAN, -INF), (INF, NAN), (NAN, NAN)])
def test_max_min_propagate_nan_from_either_side(a, b):
    """As np.maximum/np.minimum: a nan operand on either side gives nan."""
    assert math.isnan(maximum(a, b)) and math.isnan(minimum(a, b))
    assert math.isnan(np.maximum(a, b)) and math.isnan(np.minimum(a, b))


# ---------------------------------------------------------------- _gains

# Distinct limits per gain, none equal to another's or to the clamp flag's 1.0, so a
# limit read from the wrong column gives a different number.
LIMITS = ((1.5, 2.5), (3.25, 4.75), (6.125, 7.875))


@pytest.mark.parametrize("k0, expected", [
    ((0.1, 0.2, 0.3), (1.5, 3.25, 6.125)),            # all below: each to its own low
    ((1.5, 3.25, 6.125), (1.5, 3.25, 6.125)),         # exactly at the lows
    ((2.0, 4.0, 7.0), (2.0, 4.0, 7.0)),               # inside: untouched
    ((2.5, 4.75, 7.875), (2.5, 4.75, 7.875)),         # exactly at the highs
    ((9.0, 10.0, 11.0), (2.5, 4.75, 7.875)),          # all above: each to its own high
    ((-INF, INF, -INF), (1.5, 4.75, 6.125)),          # infinite gains clamp too
    ((0.1, 10.0, 7.0), (1.5, 4.75, 7.0)),             # mixed
])
def test_gains_clamped_to_each_gains_own_limits(k0, expected):
    """K = K0 + rho * factor, then clamped per gain; the signals log K and rho."""
    rho = np.array([[0.0, 0.0, 0.0], [0.5, -0.25, 2.0]])
    P = params([dict(k0=(0.0, 0.0, 0.0)), dict(k0=k0, gain_limits=LIMITS)])
    signals = np.zeros((2, 9))
    # factor 0 on lane 1 keeps K = K0 exactly (rho * 0 = 0 for finite rho)
    assert _gains(1, rho, 0.0, P, signals) == expected
    np.testing.assert_array_equal(signals[1], [0, 0, 0, *expected, 0.5, -0.25, 2.0])
    assert not signals[0].any()  # lane 0 untouched


def test_gains_from_rho_and_factor_clamped_and_unclamped():
    """With a factor: K = K0 + rho * factor; unclamped lanes are not limited at all."""
    rho = np.array([[3.0, -2.0, 0.5], [3.0, -2.0, 0.5]])
    P = params([dict(k0=(1.0, 4.0, 7.0)), dict(k0=(1.0, 4.0, 7.0), gain_limits=LIMITS)])
    signals = np.zeros((2, 9))
    free = (1.0 + 3.0 * 0.25, 4.0 - 2.0 * 0.25, 7.0 + 0.5 * 0.25)  # exact in binary
    assert _gains(0, rho, 0.25, P, signals) == free
    assert _gains(1, rho, 0.25, P, signals) == (1.75, 3.5, 7.125)  # all inside LIMITS
    assert _gains(1, rho, 100.0, P, signals) == (2.5, 3.25, 7.875)  # 301, -196, 57
    assert _gains(0, rho, 100.0, P, signals) == (301.0, -196.0, 57.0)


def test_gains_nan_propagates_through_the_clamp():
    """A nan gain stays nan through the limits (np.minimum/np.maximum semantics)."""
    rho = np.array([[NAN, 0.0, NAN]])
    P = params([dict(k0=(1.0, 4.0, 7.0), gain_limits=LIMITS)])
    kp, ki, kd = _gains(0, rho, 1.0, P, np.zeros((1, 9)))
    assert math.isnan(kp) and ki == 4.0 and math.isnan(kd)


# ---------------------------------------------------------------- reference_law


def plain_reference(e, rho, k0, dt, tau, low, high, gain_limits=None):
    """The authors' law: K = K0 + rho e; u = Kp e + Ki e dt/tau + Kd tau/dt e, clipped."""
    K = np.array(k0, dtype=float) + np.array(rho) * e
    if gain_limits is not None:
        K = np.array([min(max(k, lo), hi) for k, (lo, hi) in zip(K, gain_limits)])
    kp, ki, kd = K
    p, i, d = kp * e, ki * e * dt / tau, kd * tau / dt * e
    return min(max(p + i + d, low), high), [p, i, d, *K, *rho]


def test_reference_law_saturates_to_the_lane_limits():
    """Per lane: unclamped inside the limits or exactly at them, the limit beyond them,
    nan stays nan; p, i, d, K and rho logged."""
    k0, dt, tau = (1.2, 0.7, 0.05), 0.1, 0.8
    rho = np.array([[0.03, 0.02, 0.01]] * 6)
    e = np.array([0.5, 4.0, -4.0, 0.5, -0.5, NAN])
    u_free = [plain_reference(x, rho[0], k0, dt, tau, -INF, INF)[0] for x in e[:5]]
    limits = [(-2.0, 2.0), (-2.0, 2.0), (-2.0, 2.0),
              # lanes 3 and 4 exactly at a limit (the kernel's own number for it)
              (-2.0, None), (None, 2.0), (-2.0, 2.0)]
    P = params([dict(k0=k0, dt=dt, tau=tau, limits=lim) for lim in limits])
    u, signals = np.zeros(6), np.zeros((6, 9))
    free_P = params([dict(k0=k0, dt=dt, tau=tau)] * 6)
    reference_law(e, rho, free_P, u, signals)
    np.testing.assert_allclose(u[:5], u_free, rtol=1e-13)
    P[3, mod._HIGH], P[4, mod._LOW] = u[3], u[4]
    reference_law(e, rho, P, u, signals)
    assert u[0] == pytest.approx(u_free[0], rel=1e-13) and -2.0 < u[0] < 2.0
    assert u[1] == 2.0 and u[2] == -2.0
    assert u_free[1] > 2.0 and u_free[2] < -2.0  # about 8.6 and -5.0
    assert bits(u[3]) == bits(P[3, mod._HIGH]) and bits(u[4]) == bits(P[4, mod._LOW])
    assert math.isnan(u[5])
    for j in range(5):
        np.testing.assert_allclose(signals[j], plain_reference(e[j], rho[j], k0, dt, tau, -INF, INF)[1],
                                   rtol=1e-13)


def test_reference_mode_controller_with_output_limits():
    """ECPIDUNN(mode="reference", output_limits): u is the authors' law clipped to the
    limits intersected with the actuator's; the terms are logged unclipped."""
    ctl = ECPIDUNN(700.0, 100.0, 20.0, dt=0.1, tau=0.5, mode="reference", hidden=(4, 3), seed=2,
                   output_limits=(-50.0, 80.0))
    ctl.set_actuator_limits(-40.0, 100.0)
    for e in (0.001, 0.5, -0.5, 3.0, -3.0):
        u = ctl.update(e, 0.0)
        rho = ctl.signals[6:9]
        expected, logged = plain_reference(e, rho, (700.0, 100.0, 20.0), 0.1, 0.5, -40.0, 80.0)
        assert u == pytest.approx(expected, rel=1e-12)
        np.testing.assert_allclose(ctl.signals, logged, rtol=1e-12)
    assert ctl.update(3.0, 0.0) == 80.0 and ctl.update(-3.0, 0.0) == -40.0


# ---------------------------------------------------------------- paper_law

K0, DT, TAU = (2.0, 3.0, 0.5), 0.1, 0.5
RHO = (0.2, 0.1, 0.3)
D_EPS = 0.05  # x[:, 2], this step's d_eps: factor d_eps / dt = 0.5


def plain_paper_step(e, e_prev, integral_prev, rho=RHO, d_eps=D_EPS, k0=K0, dt=DT, tau=TAU,
                     low=-1.0, high=1.0):
    """One step of Algorithm 1 after the network, with the documented anti-windup: while
    integrating pushes u beyond a limit, integrate only up to where u reaches it."""
    kp, ki, kd = np.array(k0) + np.array(rho) * d_eps / dt
    p, d = kp * e, tau * kd * (e - e_prev) / dt
    integral = integral_prev + e * dt
    u = p + (ki / tau) * integral + d
    if u > high or u < low:
        held = p + (ki / tau) * integral_prev + d
        limit = high if u > high else low
        if (u > high and u > held) or (u < low and u < held):
            integral = integral_prev + max(0.0, (limit - held) / (u - held)) * e * dt
        u = min(max(p + (ki / tau) * integral + d, low), high)
    return u, integral, [p, (ki / tau) * integral, d, kp, ki, kd, *rho]


def run_paper_law(lanes, rho=None):
    """Call the kernel once on lanes ``(e, e_prev, integral_prev, P-dict)``; return u,
    signals, the state and the inputs buffer after it."""
    n = len(lanes)
    P = params([lane[3] for lane in lanes])
    e = np.array([lane[0] for lane in lanes])
    S = np.zeros((n, 5))
    S[:, mod._E_PREV] = [lane[1] for lane in lanes]
    S[:, mod._INTEGRAL] = [lane[2] for lane in lanes]
    x = np.zeros((n, 1, 7))[:, 0, :]  # the bank's own layout
    x[:, 2] = D_EPS
    rho = np.array([RHO] * n) if rho is None else rho
    u, signals = np.zeros(n), np.zeros((n, 9))
    with np.errstate(all="ignore"):
        paper_law(e, x, rho, P, S, u, signals)
    return u, signals, S, x, (e, rho, P)


LAW = dict(k0=K0, dt=DT, tau=TAU, limits=(-1.0, 1.0))

# (e, e_prev, integral_prev): kp = 2.1, ki = 3.05 (ki/tau = 6.1), kd = 0.65 (tau kd/dt = 3.25)
ANTI_WINDUP = {
    "inside": (0.1, 0.1, 0.0),
    "above, pushing out, held inside": (0.3, 0.28, 0.03),     # held 0.878, u 1.061
    "above, held above already": (0.3, 0.28, 0.1),            # held 1.305: no integration
    "above, integrating back": (-0.05, -0.5, 0.1),            # held 1.9675 > u 1.937 > 1
    "below, pushing out, held inside": (-0.3, -0.28, -0.03),  # mirror images
    "below, held below already": (-0.3, -0.28, -0.1),
    "below, integrating back": (0.05, 0.5, -0.1),
}


@pytest.mark.parametrize("case", sorted(ANTI_WINDUP))
def test_paper_law_anti_windup_in_every_direction(case):
    """u, the integral kept and the logged terms against the plain law, for each way u
    can meet a limit (tau = 0.5, dt = 0.1, so tau and dt enter as themselves)."""
    e, e_prev, integral_prev = ANTI_WINDUP[case]
    u, signals, S, x, _ = run_paper_law([(e, e_prev, integral_prev, LAW)])
    u_exp, integral_exp, logged = plain_paper_step(e, e_prev, integral_prev)
    assert u[0] == pytest.approx(u_exp, rel=1e-12, abs=1e-15)
    assert S[0, mod._INTEGRAL] == pytest.approx(integral_exp, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(signals[0], logged, rtol=1e-12, atol=1e-15)
    assert (S[0, mod._U_PREV], S[0, mod._E_PREV]) == (u[0], e)
    np.testing.assert_array_equal(x[0, 3:6], RHO)  # rho fed back as the next inputs
    # the cases are what they say: the fraction strictly between 0 and 1 where u was
    # pushed out from inside, else the full step or none
    full, none = integral_prev + e * DT, integral_prev
    if "pushing out" in case:
        assert abs(u_exp) == pytest.approx(1.0) and min(abs(none), abs(full)) < abs(integral_exp) < max(
            abs(none), abs(full))
    elif "already" in case:
        assert integral_exp == none and abs(u_exp) == 1.0
    else:
        assert integral_exp == full


def test_paper_law_lanes_in_lockstep_are_each_lane_alone():
    """All the anti-windup cases as lanes of one call give each lane's numbers alone."""
    cases = [ANTI_WINDUP[c] + (LAW,) for c in sorted(ANTI_WINDUP)]
    together = run_paper_law(cases)
    for j, case in enumerate(cases):
        alone = run_paper_law([case])
        for a, b in zip(together[:4], alone[:4]):
            assert np.array_equal(bits(a[j]), bits(b[0]))


@pytest.mark.parametrize("e", [1.0, -1.0])
def test_paper_law_zero_integral_gain_integrates_fully_while_saturated(e):
    """With K_i = 0 integrating moves u not at all: the integrator is not pushing u out,
    so it integrates the full step (u clipped to the limit all the same)."""
    lane = dict(k0=(2.0, 0.0, 0.0), dt=DT, limits=(-1.0, 1.0))
    u, signals, S, _, _ = run_paper_law([(e, e, 0.5, lane)], rho=np.zeros((1, 3)))
    assert u[0] == e  # 2 e clipped to +-1
    assert S[0, mod._INTEGRAL] == 0.5 + e * DT
    assert signals[0, 1] == 0.0


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_paper_law_u_exactly_at_a_limit_is_not_beyond_it(side):
    """u equal to a limit is not saturated: the full step is integrated. Shown where the
    held command overflows (K_i 1e200 times the held integral -+1e200): there taking the
    fraction path would give 0 / inf -> no step, an infinite term and the other limit."""
    limits = (-1.0, 0.0) if side > 0 else (0.0, 1.0)
    lane = dict(k0=(0.0, 1e200, 0.0), dt=1.0, limits=limits)
    e = side * 1e200
    u, signals, S, _, _ = run_paper_law([(e, e, -e, lane)], rho=np.zeros((1, 3)))
    # integral -+1e200 + +-1e200 = 0 exactly; p = 0 e, i = 1e200 * 0, d = 0
    assert u[0] == 0.0 and S[0, mod._INTEGRAL] == 0.0
    assert signals[0, 1] == 0.0


def test_paper_law_tau_divides_ki_and_multiplies_kd():
    """u = Kp e + (Ki / tau) I + tau Kd (e - e_prev) / dt with tau 0.25 (no limits)."""
    lane = dict(k0=K0, dt=DT, tau=0.25)
    u, signals, S, _, _ = run_paper_law([(0.3, 0.1, 0.2, lane)])
    kp, ki, kd = np.array(K0) + np.array(RHO) * D_EPS / DT
    integral = 0.2 + 0.3 * DT
    expected = kp * 0.3 + (ki / 0.25) * integral + 0.25 * kd * (0.3 - 0.1) / DT
    assert u[0] == pytest.approx(expected, rel=1e-12)
    assert signals[0, 1] == pytest.approx(ki / 0.25 * integral, rel=1e-12)


def test_paper_law_non_finite_rho_or_u_diverges_the_lane():
    """A lane whose rho or u is non-finite returns this step's u (here the limit: an
    infinite gain saturates) and from the next step on nan, all signals nan, its state
    and inputs kept; huge but finite values (1e150) do not diverge; other lanes go on."""
    lane = dict(k0=K0, dt=DT, tau=TAU, limits=(-1.0, 1.0))
    rho = np.array([[INF, 0.1, 0.3], [0.2, INF, 0.3], [0.2, 0.1, INF], [0.2, 0.1, -INF],
                    [NAN, 0.1, 0.3], [0.2, NAN, 0.3], [0.2, 0.1, NAN], list(RHO),
                    [1e150, -1e150, 1e150]])
    n = len(rho)
    e = np.full(n, 0.3)
    e[7] = NAN  # a nan error: u nan with rho finite
    P = params([lane] * n)
    S = np.zeros((n, 5))
    S[:, mod._E_PREV] = 0.1
    x = np.zeros((n, 1, 7))[:, 0, :]
    x[:, 2] = D_EPS
    u, signals = np.zeros(n), np.zeros((n, 9))
    with np.errstate(all="ignore"):
        paper_law(e, x, rho, P, S, u, signals)
    # inf gains with e > e_prev > 0 and a zero held integral: u = +-inf, clipped
    assert np.array_equal(u[:4], [1.0, 1.0, 1.0, -1.0])
    assert np.all(np.isnan(u[4:8]))
    # lane 8: K = K0 + 1e150 * 0.5: finite and saturated, a live lane
    assert u[8] == -1.0 or u[8] == 1.0
    state, inputs = S.copy(), x.copy()
    # next step: finite rho and error everywhere; the diverged lanes stay nan
    rho2 = np.array([RHO] * n)
    e2 = np.full(n, 0.2)
    with np.errstate(all="ignore"):
        paper_law(e2, x, rho2, P, S, u, signals)
    assert np.all(np.isnan(u[:8])) and np.all(np.isnan(signals[:8]))
    assert np.array_equal(bits(S[:8]), bits(state[:8]))
    assert np.array_equal(bits(x[:8]), bits(inputs[:8]))
    assert math.isfinite(u[8]) and np.all(np.isfinite(signals[8]))
    np.testing.assert_array_equal(x[8, 3:6], RHO)


# ---------------------------------------------------------------- ECPIDUNN / ECPIDUNNBank


def plain_paper(ctl, errors, limits=(-INF, INF)):
    """Algorithm 1 (the paper's law), gain and output limits with the anti-windup."""
    net = ((lambda v: literal_mlp(ctl.weights, v, ctl.output_activation)) if ctl.network == "mlp"
           else (lambda v: literal_lstm(ctl.weights, v)))
    u_prev = e_prev = integral = 0.0
    rho = np.array(ctl.rho0)
    out = []
    low, high = limits
    for e in errors:
        d_eps = e - u_prev
        rho = net(np.array([e, u_prev, d_eps, *rho]))
        K = np.array([ctl.kp, ctl.ki, ctl.kd]) + rho * d_eps / ctl.dt
        if ctl.gain_limits is not None:
            K = np.array([min(max(k, lo), hi) for k, (lo, hi) in zip(K, ctl.gain_limits)])
        kp, ki, kd = K
        p, d = kp * e, ctl.tau * kd * (e - e_prev) / ctl.dt
        new = integral + e * ctl.dt
        u = p + ki / ctl.tau * new + d
        if u > high or u < low:
            held = p + ki / ctl.tau * integral + d
            limit = high if u > high else low
            if (u > high and u > held) or (u < low and u < held):
                new = integral + max(0.0, (limit - held) / (u - held)) * e * ctl.dt
            u = min(max(p + ki / ctl.tau * new + d, low), high)
        integral, u_prev, e_prev = new, u, e
        out.append(u)
    return np.array(out)


ERRORS = 1e-3 * np.sin(np.arange(40) * 0.3)


@pytest.mark.parametrize("network", ["mlp", "lstm"])
def test_paper_mode_with_tau_not_one_is_algorithm_1(network):
    """tau = 0.3 divides K_i and multiplies K_d (the existing checks all had tau = 1)."""
    ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, tau=0.3, network=network, hidden=(6, 3), seed=4)
    u = np.array([ctl.update(x, 0.0) for x in ERRORS])
    np.testing.assert_allclose(u, plain_paper(ctl, ERRORS), rtol=1e-10, atol=1e-14)


def test_paper_mode_gain_limits_per_gain_below_inside_above():
    """Three distinct gain limit pairs: the logged gains are K0 + rho d_eps/dt clamped
    each to its own pair (K_p below its low, K_i inside, K_d above its high)."""
    ctl = ECPIDUNN(0.5, 4.0, 9.0, dt=0.01, hidden=(5, 3), seed=1, gain_limits=LIMITS)
    e = 1e-6  # first step: d_eps = e, rho d_eps / dt tiny
    ctl.update(e, 0.0)
    rho = ctl.signals[6:9]
    free = np.array([0.5, 4.0, 9.0]) + rho * e / 0.01
    assert free[0] < 1.5 and 3.25 < free[1] < 4.75 and free[2] > 7.875
    assert (ctl.signals[3], ctl.signals[5]) == (1.5, 7.875)
    assert ctl.signals[4] == pytest.approx(free[1], rel=1e-15)  # e / dt vs e * (1 / dt)
    low = ECPIDUNN(0.1, 0.2, 0.3, dt=0.01, hidden=(5, 3), seed=1, gain_limits=LIMITS)
    low.update(e, 0.0)
    np.testing.assert_array_equal(low.signals[3:6], [1.5, 3.25, 6.125])
    high = ECPIDUNN(9.0, 9.0, 9.0, dt=0.01, hidden=(5, 3), seed=1, gain_limits=LIMITS)
    high.update(e, 0.0)
    np.testing.assert_array_equal(high.signals[3:6], [2.5, 4.75, 7.875])


def test_paper_mode_with_all_guards_is_the_plain_law():
    """Gain limits and output limits together, over a saturating run: the plain law."""
    ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, tau=0.6, hidden=(6, 3), seed=2,
                   gain_limits=[(2.0, 3.0), (1.0, 2.0), (3.0, 4.0)], output_limits=(-0.004, 0.003))
    errors = 2e-3 * np.sign(np.sin(np.arange(60) * 0.2)) + 1e-4
    u = np.array([ctl.update(x, 0.0) for x in errors])
    assert u.max() == 0.003 and u.min() == -0.004
    np.testing.assert_allclose(u, plain_paper(ctl, errors, (-0.004, 0.003)), rtol=1e-10, atol=1e-14)


def controllers():
    return [ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, seed=1, hidden=(5, 3)),
            ECPIDUNN(1.0, 0.5, 2.0, dt=0.02, tau=0.4, rho0=(0.2, 0.0, -0.1), seed=2, hidden=(5, 3)),
            ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, tau=2.0, seed=3, hidden=(5, 3),
                     gain_limits=LIMITS, output_limits=(-0.01, 0.02)),
            ECPIDUNN(0.5, 4.0, 9.0, dt=0.01, seed=1, hidden=(5, 3), gain_limits=(0.5, 5.0))]


def test_bank_lanes_are_the_single_controllers_bit_for_bit():
    """A bank of four differently set controllers: each lane's u and signals are those
    of its controller run alone, bit for bit, and again after reset."""
    singles, bank = controllers(), ECPIDUNNBank(controllers())
    setpoints = 3e-3 * np.sin(np.arange(30) * 0.4)
    for _ in range(2):
        for s in setpoints:
            with np.errstate(over="ignore", invalid="ignore"):  # a bank leaves them to its caller
                u = bank.update(np.full(4, s), np.zeros(4)).copy()
            alone = [c.update(s, 0.0) for c in singles]
            assert np.array_equal(bits(u), bits(alone))
            assert np.array_equal(bits(bank.signals), bits([c.signals for c in singles]))
        bank.reset()
        for c in singles:
            c.reset()
        assert not bank.signals.any()


def test_bank_of_mixed_groups_is_refused_with_its_message():
    """Controllers of different bank_group: the exact one-line message."""
    a = ECPIDUNN(1.0, 1.0, 1.0, dt=0.01)
    b = ECPIDUNN(1.0, 1.0, 1.0, dt=0.01, mode="reference")
    message = "an ECPIDUNN bank takes controllers of one bank_group (mode, network, hidden)"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        ECPIDUNNBank([a, b])


# ---------------------------------------------------------------- networks


def random_dense(rng, sizes, n_in=6):
    """Dense weights with non-zero biases in every layer (the initialiser's are zero)."""
    out = []
    for units in sizes:
        out.append((rng.normal(size=(n_in, units)), rng.normal(size=units)))
        n_in = units
    return out


def random_lstm(rng, sizes, n_in=6):
    out = []
    for units in sizes:
        out.append((rng.normal(size=(n_in, 4 * units)), rng.normal(size=(units, 4 * units)),
                    rng.normal(size=4 * units)))
        n_in = units
    return out


def inputs_buffer(rng, lanes, n=6):
    x = np.zeros((lanes, 1, n + 1))
    x[:, 0, :n] = rng.normal(size=(lanes, n))
    x[:, 0, n] = 1.0
    return x


@pytest.mark.parametrize("activation", ["relu", "linear", "tanh", "sigmoid"])
def test_dense_stack_is_plain_numpy_with_biases_in_every_layer(activation):
    """Each lane's forward pass is x @ W + b layer by layer (ReLU hidden, the chosen
    output activation) with its own weights; outputs are (lanes, 3)."""
    rng = np.random.default_rng(11)
    lanes = 4
    weights = [random_dense(rng, (5, 4, 3)) for _ in range(lanes)]
    x = inputs_buffer(rng, lanes)
    net = DenseStack(weights, activation=activation, inputs=x)
    assert net.inputs is x and net.activation == activation and net.lanes == lanes
    for _ in range(2):  # new inputs in the same buffer
        out = net.forward()
        assert out.shape == (lanes, 3)
        expected = [literal_mlp(weights[j], x[j, 0, :6], activation) for j in range(lanes)]
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-14)
        x[:, 0, :6] = rng.normal(size=(lanes, 6))


def test_zero_state_lstm_stack_is_plain_numpy_with_biases_in_every_layer():
    """Each lane's forward pass is the Keras LSTM cell from zero state, layer by layer,
    biases (all four gates) in every layer; outputs are (lanes, 3)."""
    rng = np.random.default_rng(12)
    lanes = 3
    weights = [random_lstm(rng, (5, 4, 3)) for _ in range(lanes)]
    x = inputs_buffer(rng, lanes)
    net = ZeroStateLSTMStack(weights, inputs=x)
    assert net.inputs is x and net.lanes == lanes
    out = net.forward()
    assert out.shape == (lanes, 3)
    expected = [literal_lstm(weights[j], x[j, 0, :6]) for j in range(lanes)]
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-14)
    assert np.count_nonzero(out) >= 5  # mostly not relu-cut: the comparison has substance


def test_seeded_initial_weights_reproducible_and_different_per_seed():
    """init_dense/init_lstm from one seed: the same arrays; another seed: others."""
    for init in (init_dense, init_lstm):
        a, b, c = (init(np.random.default_rng(s), 6, (4, 3)) for s in (7, 7, 8))
        assert all(np.array_equal(p, q) for la, lb in zip(a, b) for p, q in zip(la, lb))
        assert not np.array_equal(a[0][0], c[0][0])


def one_layer(z, cols):
    """A dense network of one layer whose pre-activations are ``z`` (lanes, cols) exactly:
    inputs ``[z..., 1]`` through the identity over a zero bias row."""
    lanes = z.shape[0]
    x = np.ones((lanes, 1, cols + 1))
    x[:, 0, :cols] = z
    return x, [[(np.eye(cols), np.zeros(cols))] for _ in range(lanes)]


def test_dense_output_activations_and_relu_signed_zero():
    """The output layer: ReLU maps negatives to +0.0 and keeps nan; linear, tanh and
    sigmoid are the scalar formulas with math.tanh, bit for bit."""
    z = np.array([[-1.0, -2.0, 1.5], [3.0, 0.25, -0.5]])
    expected = {"relu": lambda v: 0.0 if v <= 0.0 else v, "linear": lambda v: v,
                "tanh": math.tanh, "sigmoid": lambda v: 0.5 + 0.5 * math.tanh(0.5 * v)}
    for activation, law in expected.items():
        x, weights = one_layer(z, 3)
        out = DenseStack(weights, activation=activation, inputs=x).forward()
        want = np.array([[law(v) for v in row] for row in z])
        assert np.array_equal(bits(out), bits(want)), activation
    x, weights = one_layer(z, 3)
    net = DenseStack(weights, activation="relu", inputs=x)
    assert np.array_equal(bits(net.forward()[0]), bits([0.0, 0.0, 1.5]))
    x[1, 0, 0] = NAN  # times every weight: nan in each output, which ReLU keeps
    assert np.all(np.isnan(net.forward()[1]))


def test_relu_maps_an_exact_negative_zero_to_positive_zero():
    """A pre-activation of exactly -0.0 (every product -0.0: positive inputs through -0.0
    weights) leaves ReLU as +0.0, in the dense output layer, a dense hidden layer and an
    LSTM cell, and linear keeps it -0.0: the sign is part of the numbers."""
    off = np.full((3, 3), -0.0)
    np.fill_diagonal(off, 1.0)
    x = np.ones((1, 1, 4))
    x[0, 0, :3] = [-0.0, 2.0, 0.5]
    dense = [[(off, np.full(3, -0.0))]]
    assert np.array_equal(bits(DenseStack(dense, activation="relu", inputs=x).forward()[0]), bits([0.0, 2.0, 0.5]))
    assert np.array_equal(bits(DenseStack(dense, activation="linear", inputs=x).forward()[0]), bits([-0.0, 2.0, 0.5]))
    # Hidden ReLU: +0.0 then times -1 is -0.0 (a -0.0 kept by the hidden layer would give +0.0).
    hidden = [[(off, np.full(3, -0.0)), (-np.eye(3), np.full(3, -0.0))]]
    assert bits(DenseStack(hidden, activation="linear", inputs=x).forward()[0, 0]) == bits(-0.0)
    # LSTM: an input of 1 through -0.0 cell weights and bias; the gates are positive.
    kernel_, bias = np.full((1, 12), 0.3), np.full(12, 0.1)
    kernel_[:, 6:9], bias[6:9] = -0.0, -0.0
    lstm = [[(kernel_, np.zeros((3, 12)), bias)]]
    out = ZeroStateLSTMStack(lstm, inputs=np.ones((1, 1, 2))).forward()
    assert np.array_equal(bits(out[0]), bits([0.0, 0.0, 0.0]))


def every_form(net) -> np.ndarray:
    """``net``'s outputs from the network kernel's loops as Python, its whole-array twin and,
    where numba is installed, the compiled kernel, asserted the same bit for bit."""
    k = kernel_named("ecpid.controllers.networks", "stack_forward")
    outputs = []
    for form in [k.py_func, k.interpreted] + ([k.compiled()] if compiling() else []):
        out = np.full((net.lanes, 3), 9.0)
        with np.errstate(all="ignore"):  # inf * 0 on purpose
            form(net.inputs, net._weights, net._layers, net._lstm, net._code, net._a, net._z, net._t, out)
        outputs.append(out)
    for out in outputs[1:]:
        assert np.array_equal(bits(out), bits(outputs[0]))
    return outputs[0]


def test_a_zero_input_still_counts_where_the_output_shows_a_zeros_sign():
    """The kernel skips rows whose input is 0 only where no activation sees a zero's sign:
    a linear or tanh output of -0.0 (the first row) + 0 * 1 (+0.0) + -0.0 (the bias) is
    +0.0, which skipping the zero row would leave -0.0; ReLU gives +0.0 either way."""
    x = np.ones((1, 1, 3))
    x[0, 0, :2] = [1.0, 0.0]
    kernel_ = np.array([[-0.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    dense = [[(kernel_, np.array([-0.0, 0.0, 0.0]))]]
    for activation in ("linear", "tanh", "relu"):
        out = every_form(DenseStack(dense, activation=activation, inputs=x))
        assert bits(out[0, 0]) == bits(0.0), activation


def test_a_network_refuses_weights_that_are_not_finite():
    """The kernel's shortcuts rely on finite weights (0 * w = +-0): a stack refuses others."""
    x = np.ones((1, 1, 2))
    for bad in (INF, NAN):
        with pytest.raises(ValueError, match=r"^weights must be finite$"):
            DenseStack([[(np.array([[bad, 1.0, 1.0]]), np.zeros(3))]], activation="relu", inputs=x)


def test_an_lstm_cell_at_or_below_zero_is_zero_unless_a_gate_is_nan():
    """A cell with z_c <= 0 gives h = 0.0 without its gates' tanh, and a gate's nan (its
    bits: the same nan as evaluating it all) where a gate is nan: an infinite input
    through a 0 input-gate weight (inf * 0) and a -1 cell weight."""
    kernel_, bias = np.full((1, 12), 0.3), np.zeros(12)
    kernel_[0, 0:3] = [0.0, 0.3, 0.3]  # input gate: cell 0's is inf * 0 = nan
    kernel_[0, 6:9] = -1.0  # cells: -inf
    kernel_[0, 9:12] = [0.3, 0.0, 0.3]  # output gate: cell 1's is nan
    x = np.ones((1, 1, 2))
    x[0, 0, 0] = math.inf
    out = every_form(ZeroStateLSTMStack([[(kernel_, np.zeros((3, 12)), bias)]], inputs=x))
    assert np.isnan(out[0, 0]) and np.isnan(out[0, 1]) and bits(out[0, 2]) == bits(0.0)


def test_lstm_output_relu_signed_zero_and_nan():
    """h = (1 + tanh a)(1 + tanh b) relu(c) with a, b, c the halved gate and quartered
    cell pre-activations: a negative cell gives +0.0 exactly, nan stays nan, the rest
    within 1e-14 (the literal pre-activations are BLAS's sums, in another order)."""
    rng = np.random.default_rng(4)
    weights = [random_lstm(rng, (3,))]
    x = inputs_buffer(rng, 1)
    net = ZeroStateLSTMStack(weights, inputs=x)
    kernel_, _recurrent, bias = weights[0][0]
    zi, _zf, zc, zo = np.split(x[0, 0, :6] @ kernel_ + bias, 4)
    out = net.forward()
    assert (zc <= 0.0).any() and (zc > 0.0).any()  # both branches of relu
    for k in range(3):
        c = zc[k] / 4
        want = (math.tanh(zi[k] / 2) + 1.0) * (math.tanh(zo[k] / 2) + 1.0) * (0.0 if c <= 0.0 else c)
        assert out[0, k] == pytest.approx(want, rel=1e-14)
        if c <= 0.0:
            assert bits(out[0, k]) == bits(0.0)
    x[0, 0, 0] = NAN
    assert np.all(np.isnan(net.forward()))


@pytest.mark.parametrize("make", [
    lambda: np.ones((2, 1, 7), dtype=np.float32),   # wrong dtype
    lambda: np.ones((2, 1, 7, 1)),                  # wrong rank (last entries 1)
    lambda: np.ones((2, 7)),                        # wrong rank
    lambda: np.ones((2, 2, 7)),                     # more than one step
    lambda: np.zeros((2, 1, 7)),                    # no constant 1
])
def test_networks_refuse_bad_input_buffers_with_the_message(make):
    """A bad inputs buffer: the exact one-line message, for both network kinds."""
    message = "inputs must be a (lanes, 1, n + 1) float64 buffer ending with the constant 1"
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        DenseStack([random_dense(rng, (4, 3))] * 2, activation="relu", inputs=make())
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        ZeroStateLSTMStack([random_lstm(rng, (4, 3))] * 2, inputs=make())


def test_dense_stack_refuses_unknown_activation_with_the_message():
    """The exact message names the field and its allowed values."""
    message = "activation must be one of ('relu', 'linear', 'tanh', 'sigmoid'), got 'softmax'"
    x = inputs_buffer(np.random.default_rng(0), 1)
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        DenseStack([random_dense(np.random.default_rng(0), (4, 3))], activation="softmax", inputs=x)


def test_networks_refuse_a_last_layer_without_3_units():
    """The last layer gives rho: 3 units, else the exact message with the count."""
    rng = np.random.default_rng(0)
    x = inputs_buffer(rng, 1)
    with pytest.raises(ValueError, match=r"^the last layer must have 3 units, got 4$"):
        DenseStack([random_dense(rng, (5, 4))], activation="relu", inputs=x)
    with pytest.raises(ValueError, match=r"^the last layer must have 3 units, got 2$"):
        ZeroStateLSTMStack([random_lstm(rng, (5, 2))], inputs=x)


# ---------------------------------------------------------------- ECPIDUNN options


def ctl_args(**kwargs):
    args = dict(kp=1.0, ki=1.0, kd=0.1, dt=0.01) | kwargs
    return (args.pop("kp"), args.pop("ki"), args.pop("kd")), args


@pytest.mark.parametrize("kwargs, message", [
    (dict(dt=0.0), "dt must be > 0, got 0.0"),
    (dict(kp=math.nan), "kp must be finite, got nan"),
    (dict(ki=math.inf), "ki must be finite, got inf"),
    (dict(kd="x"), "kd must be a number, got 'x'"),
    (dict(tau=-1.0), "tau must be > 0, got -1.0"),
    (dict(mode="reference", network="mlp"),
     "network: mode 'reference' is the authors' LSTM law, it takes network 'lstm' (or None), got 'mlp'"),
    (dict(network="lstm", output_activation="tanh"),
     "output_activation: the LSTM's activation is 'relu'; other output activations apply to "
     "network 'mlp', got 'tanh'"),
    (dict(output_limits=(1.0, 1.0)), "output_limits must satisfy low < high, got (1.0, 1.0)"),
    (dict(gain_limits=5.0), "gain_limits must be a (low, high) pair or three pairs, got 5.0"),
    (dict(hidden=5), "hidden must be a sequence of layer sizes, got 5"),
    (dict(hidden=(20, 16, 4)), "hidden: the last layer gives rho and must have 3 units, got 4"),
    (dict(hidden=(True, 3)), "hidden must be positive integer layer sizes, got (True, 3)"),
    (dict(hidden=(2.5, 3)), "hidden must be positive integer layer sizes, got (2.5, 3)"),
    (dict(hidden=(0, 3)), "hidden must be positive integer layer sizes, got (0, 3)"),
])
def test_bad_options_give_their_one_line_message(kwargs, message):
    """Each bad option: the exact message, naming the field (and what it allows)."""
    gains, args = ctl_args(**kwargs)
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        ECPIDUNN(*gains, **args)


def test_a_one_unit_hidden_layer_is_allowed():
    """hidden=(1, 3): one unit is a positive size; the controller runs its plain law."""
    ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, hidden=(1, 3), seed=5)
    assert ctl.hidden == (1, 3) and ctl.weights[0][0].shape == (6, 1)
    u = np.array([ctl.update(x, 0.0) for x in ERRORS[:10]])
    np.testing.assert_allclose(u, plain_paper(ctl, ERRORS[:10]), rtol=1e-10, atol=1e-14)


def test_output_limits_not_overlapping_the_actuator_are_refused():
    """Limits whose intersection with the actuator range is empty or one point: refused
    with the exact message; an overlap is taken as the intersection."""
    ctl = ECPIDUNN(1.0, 1.0, 0.1, dt=0.01, output_limits=(0.0, 1.0))
    ctl.set_actuator_limits(-2.0, 0.5)
    assert ctl.limits == (0.0, 0.5)
    for low, high in ((1.0, 2.0), (1.5, 2.0)):  # one common point, none
        message = f"output_limits (0.0, 1.0) do not overlap the actuator limits ({low}, {high})"
        with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
            ctl.set_actuator_limits(low, high)


@pytest.mark.parametrize("network, init, hidden", [("mlp", init_dense, (20, 16, 3)),
                                                    ("lstm", init_lstm, (20, 16, 3))])
def test_default_seed_is_zero(network, init, hidden):
    """Without seed the weights are those default_rng(0) draws."""
    ctl = ECPIDUNN(1.0, 1.0, 0.1, dt=0.01, network=network)
    assert ctl.seed == 0
    expected = init(np.random.default_rng(0), 6, hidden)
    assert all(np.array_equal(a, b) for la, lb in zip(ctl.weights, expected) for a, b in zip(la, lb))


# ---------------------------------------------------------------- check_weights / orthogonal


def test_check_weights_returns_float64_copies():
    """Integer weights come back as float64 arrays, copies of the input."""
    from ecpid.controllers.networks import check_weights
    kernel, bias = np.ones((6, 3), dtype=np.int64), [1, 2, 3]
    (k, b), = check_weights([(kernel, bias)], "mlp", 6, (3,))
    assert k.dtype == np.float64 and b.dtype == np.float64
    np.testing.assert_array_equal(b, [1.0, 2.0, 3.0])
    k[0, 0] = 5.0
    assert kernel[0, 0] == 1


@pytest.mark.parametrize("network, weights, message", [
    ("mlp", 5, "weights must be a sequence of per-layer ('kernel', 'bias') tuples"),
    ("lstm", 5, "weights must be a sequence of per-layer ('kernel', 'recurrent_kernel', 'bias') tuples"),
    ("mlp", [(np.zeros((6, 3)), "x")],
     "weights[0] must be a tuple of numeric arrays ('kernel', 'bias')"),
    ("lstm", [(np.zeros((6, 12)), np.zeros((3, 12)), [1, [2]])],
     "weights[0] must be a tuple of numeric arrays ('kernel', 'recurrent_kernel', 'bias')"),
    ("mlp", [(np.zeros((6, 3)), np.zeros(3), np.zeros(3))],
     "weights[0] must have 2 arrays ('kernel', 'bias'), got 3"),
    ("lstm", [(np.zeros((6, 12)), np.zeros(12))],
     "weights[0] must have 3 arrays ('kernel', 'recurrent_kernel', 'bias'), got 2"),
    ("mlp", [(np.zeros((5, 3)), np.zeros(3))], "weights[0] kernel must have shape (6, 3), got (5, 3)"),
    ("mlp", [(np.zeros((6, 3)), np.zeros(4))], "weights[0] bias must have shape (3,), got (4,)"),
    ("lstm", [(np.zeros((6, 8)), np.zeros((3, 12)), np.zeros(12))],
     "weights[0] kernel must have shape (6, 12), got (6, 8)"),
    ("lstm", [(np.zeros((6, 12)), np.zeros((4, 12)), np.zeros(12))],
     "weights[0] recurrent_kernel must have shape (3, 12), got (4, 12)"),
    ("lstm", [(np.zeros((6, 12)), np.zeros((3, 12)), np.zeros(3))],
     "weights[0] bias must have shape (12,), got (3,)"),
])
def test_check_weights_messages_name_the_arrays(network, weights, message):
    """Each layout error: the exact message with the Keras names of the arrays."""
    from ecpid.controllers.networks import check_weights
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        check_weights(weights, network, 6, (3,))


@pytest.mark.parametrize("rows, cols", [(5, 3), (3, 5), (4, 4), (1, 4)])
def test_orthogonal_is_keras_qr_with_sign_correction(rows, cols):
    """Keras Orthogonal: QR of a (max, min) normal draw, columns times sign(diag r),
    transposed only when rows < cols; shape (rows, cols), orthonormal along the shorter side."""
    from ecpid.controllers.networks import orthogonal
    q = orthogonal(np.random.default_rng(3), rows, cols)
    a = np.random.default_rng(3).standard_normal((max(rows, cols), min(rows, cols)))
    qq, r = np.linalg.qr(a)
    expected = qq * np.sign(np.diag(r))
    expected = expected.T if rows < cols else expected
    assert q.shape == (rows, cols)
    np.testing.assert_array_equal(q, expected)
    small = q @ q.T if rows < cols else q.T @ q
    np.testing.assert_allclose(small, np.eye(min(rows, cols)), atol=1e-12)
