"""EC-PIDUNN: golden data of the authors' implementation, Algorithm 1 against a literal
re-implementation, seeds, reset, non-finite behaviour, guards, invalid arguments."""

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecpid.controllers import ECPIDUNN
from ecpid.controllers.networks import init_dense, init_lstm

DATA = Path(__file__).parent.parent / "data"
GOLDEN = np.load(DATA / "ecpidunn_reference_golden.npz")
CASES = json.loads((DATA / "ecpidunn_reference_golden.json").read_text())["cases"]


def golden_weights(case):
    return [tuple(GOLDEN[f"{case}/lstm{k}/{name}"] for name in ("kernel", "recurrent_kernel", "bias"))
            for k in range(3)]


def golden_controller(case):
    c = CASES[case]
    return ECPIDUNN(c["kp"], c["ki"], c["kd"], dt=c["dt"], rho0=c["pt"], tau=c["tau"],
                    mode="reference", weights=golden_weights(case))


# Literal re-implementations, written from the formulas and not optimised.

def sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


def literal_lstm(weights, x):
    """Keras LSTM stack, one time step from zero state, recurrent kernel and forget gate kept."""
    for kernel, recurrent, bias in weights:
        units = recurrent.shape[0]
        h0 = c0 = np.zeros(units)
        z = x @ kernel + h0 @ recurrent + bias
        zi, zf, zc, zo = (z[g * units:(g + 1) * units] for g in range(4))
        c = sigmoid(zf) * c0 + sigmoid(zi) * np.maximum(zc, 0.0)
        x = sigmoid(zo) * np.maximum(c, 0.0)
    return x


def literal_mlp(weights, x, activation):
    for k, (kernel, bias) in enumerate(weights):
        x = x @ kernel + bias
        if k < len(weights) - 1 or activation == "relu":
            x = np.maximum(x, 0.0)
        elif activation == "tanh":
            x = np.tanh(x)
        elif activation == "sigmoid":
            x = sigmoid(x)
    return x


def literal_paper(ctl, errors):
    """Algorithm 1 as README section 1 writes it."""
    net = ((lambda x: literal_mlp(ctl.weights, x, ctl.output_activation)) if ctl.network == "mlp"
           else (lambda x: literal_lstm(ctl.weights, x)))
    u_prev = e_prev = integral = 0.0
    rho = np.array(ctl.rho0)
    out = []
    for e in errors:
        d_eps = e - u_prev
        rho = net(np.array([e, u_prev, d_eps, *rho]))
        kp, ki, kd = np.array([ctl.kp, ctl.ki, ctl.kd]) + rho * d_eps / ctl.dt
        integral += e * ctl.dt
        u = kp * e + (ki / ctl.tau) * integral + ctl.tau * kd * (e - e_prev) / ctl.dt
        u_prev, e_prev = u, e
        out.append(u)
    return np.array(out)


def run(ctl, errors):
    return np.array([ctl.update(e, 0.0) for e in errors])


@pytest.mark.parametrize("case", sorted(CASES))
def test_reference_mode_reproduces_golden_data(case):
    u = run(golden_controller(case), GOLDEN[f"{case}/errors"].astype(float))
    expected = GOLDEN[f"{case}/u"]
    # Measured worst relative error 1.2e-7 (pantilt; float32 in the authors' run). Bound 1e-6.
    assert np.all(np.abs(u - expected) <= 1e-6 * np.abs(expected))


def test_reference_mode_is_memoryless():
    ctl = golden_controller("pantilt")
    errors = GOLDEN["pantilt/errors"].astype(float)
    forward = run(ctl, errors)
    assert np.array_equal(run(ctl, errors[::-1])[::-1], forward)


def test_reference_mode_matches_literal_lstm_with_random_weights():
    ctl = ECPIDUNN(1.3, 0.4, 0.2, dt=0.05, rho0=(0.2, -0.1, 0.3), tau=0.7, mode="reference", seed=5)
    for e in np.linspace(-3.0, 3.0, 25):
        u = ctl.update(e, 0.0)
        h = literal_lstm(ctl.weights, np.array([e, 0.0, 0.0, *ctl.rho0]))
        kp, ki, kd = np.array([1.3, 0.4, 0.2]) + h * e
        expected = kp * e + ki * e * 0.05 / 0.7 + kd * 0.7 * e / 0.05
        assert u == pytest.approx(expected, rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(ctl.signals, [kp * e, ki * e * 0.05 / 0.7, kd * 0.7 * e / 0.05,
                                                 kp, ki, kd, *h], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("network, activation", [
    ("mlp", "relu"), ("mlp", "linear"), ("mlp", "tanh"), ("mlp", "sigmoid"), ("lstm", "relu")])
def test_paper_mode_matches_literal_algorithm(network, activation):
    ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, network=network, output_activation=activation,
                   hidden=(8, 5, 3), seed=3)
    # Small errors: Algorithm 1 is unstable on its own for larger ones (u_prev / dt feeds
    # back through the gains); at 1e-3 all seeds tried stay bounded.
    errors = 1e-3 * np.sin(np.arange(150) * 0.05)
    u = run(ctl, errors)
    assert np.all(np.isfinite(u))
    # Only the rounding differs (folded constants): measured at most 2e-15 relative.
    np.testing.assert_allclose(u, literal_paper(ctl, errors), rtol=1e-10, atol=1e-14)


def test_paper_mode_signals_are_consistent():
    ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, network="lstm", seed=1)
    errors = 1e-3 * np.cos(np.arange(20))
    u = run(ctl, errors)
    p, i, d, kp, ki, kd, *rho = ctl.signals
    assert u[-1] == pytest.approx(p + i + d, rel=1e-15)
    d_eps = errors[-1] - u[-2]
    np.testing.assert_allclose([kp, ki, kd], np.array([2.9, 1.5, 3.5]) + np.array(rho) * d_eps / 0.01,
                               rtol=1e-14)
    assert any(rho)  # the network does modulate the gains


@pytest.mark.parametrize("kwargs", [dict(), dict(network="lstm"), dict(mode="reference")])
def test_same_seed_same_numbers_different_seed_different(kwargs):
    errors = 1e-3 * np.sin(np.arange(100) * 0.1)
    a, b, c = (ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, seed=s, **kwargs) for s in (4, 4, 5))
    ua, ub, uc = run(a, errors), run(b, errors), run(c, errors)
    assert np.all(np.isfinite(ua)) and np.all(np.isfinite(uc))
    assert np.array_equal(ua, ub)  # bit for bit
    assert not np.array_equal(ua, uc)
    for la, lb in zip(a.weights, b.weights):
        assert all(np.array_equal(x, y) for x, y in zip(la, lb))


def test_lstm_weights_follow_keras_initialisers():
    ctl = ECPIDUNN(1.0, 1.0, 1.0, dt=0.1, network="lstm", seed=0)
    n_in = 6
    for kernel, recurrent, bias in ctl.weights:
        units = recurrent.shape[0]
        assert np.abs(kernel).max() <= math.sqrt(6.0 / (n_in + 4 * units))
        np.testing.assert_allclose(recurrent @ recurrent.T, np.eye(units), atol=1e-12)
        assert np.array_equal(bias, np.r_[np.zeros(units), np.ones(units), np.zeros(2 * units)])
        n_in = units


def test_weights_are_untrained_and_read_only():
    ctl = ECPIDUNN(1.0, 1.0, 1.0, dt=0.1, seed=2)
    before = [tuple(a.copy() for a in layer) for layer in ctl.weights]
    run(ctl, 0.01 * np.ones(50))
    assert all(np.array_equal(x, y) for lb, la in zip(before, ctl.weights) for x, y in zip(lb, la))
    with pytest.raises(ValueError):
        ctl.weights[0][0][0, 0] = 1.0


@pytest.mark.parametrize("network, init", [("mlp", init_dense), ("lstm", init_lstm)])
def test_weights_are_drawn_once_per_seed_and_network(network, init):
    # A study's worker builds the same seeds' controllers trial after trial: their
    # weights are drawn once, and are what a fresh draw from the seed gives.
    first = ECPIDUNN(1.0, 1.0, 1.0, dt=0.1, network=network, seed=7)
    ECPIDUNN(1.0, 1.0, 1.0, dt=0.1, network=network, seed=8)
    again = ECPIDUNN(2.0, 0.5, 0.1, dt=0.01, network=network, seed=7, tau=0.5)
    assert np.shares_memory(again.weights[0][0], first.weights[0][0])
    with pytest.raises(ValueError):  # no controller can change what the next one is given
        first.weights[0][0].flags.writeable = True
    other = ECPIDUNN(1.0, 1.0, 1.0, dt=0.1, network=network, seed=7, hidden=(8, 3))
    assert other.weights[0][0].shape != first.weights[0][0].shape
    fresh = init(np.random.default_rng(7), 6, first.hidden)
    assert all(np.array_equal(x, y) for lf, lc in zip(fresh, again.weights) for x, y in zip(lf, lc))


def test_given_weights_are_copied():
    drawn = ECPIDUNN(1.0, 1.0, 1.0, dt=0.1, seed=3).weights
    given = [tuple(a.copy() for a in layer) for layer in drawn]
    ctl = ECPIDUNN(1.0, 1.0, 1.0, dt=0.1, weights=given)
    given[0][0][0, 0] += 1.0
    assert ctl.weights[0][0][0, 0] == drawn[0][0][0, 0]
    assert not ctl.weights[0][0].flags.writeable


@pytest.mark.parametrize("kwargs", [dict(), dict(network="lstm"), dict(mode="reference"),
                                    dict(output_limits=(-0.2, 0.2), gain_limits=(0.0, 5.0))])
def test_reset_reproduces_outputs(kwargs):
    ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, seed=1, **kwargs)
    t = np.arange(200) * 0.01
    steps = list(zip(2e-3 * np.sin(3 * t), 1e-3 * np.cos(5 * t)))
    first = [ctl.update(s, m) for s, m in steps]
    assert np.all(np.isfinite(first))
    signals = ctl.signals.copy()
    ctl.reset()
    assert not ctl.signals.any()
    again = [ctl.update(s, m) for s, m in steps]
    assert np.array_equal(first, again)
    assert np.array_equal(ctl.signals, signals)


def test_overflow_returns_non_finite_then_nan_until_reset():
    ctl = ECPIDUNN(1.0, 1.0, 1.0, dt=0.01, output_activation="linear", seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = ctl.update(1e200, 0.0)
        assert not math.isfinite(u)
        assert math.isnan(ctl.update(0.0, 0.0))
        assert np.all(np.isnan(ctl.signals))
    ctl.reset()
    assert math.isfinite(ctl.update(0.01, 0.0))


finite = st.floats(-1e300, 1e300)


@settings(max_examples=40, deadline=None)
@given(errors=st.lists(finite, min_size=1, max_size=30), seed=st.integers(0, 3),
       network=st.sampled_from(["mlp", "lstm"]))
def test_paper_mode_finite_inputs_give_finite_or_absorbing_nan(errors, seed, network):
    """Documented behaviour: finite or, once u or rho is non-finite, nan until reset; no
    exception and no numpy warning."""
    ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, network=network, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = run(ctl, errors)
    bad = np.flatnonzero(~np.isfinite(u))
    if bad.size:
        assert np.all(np.isnan(u[bad[0] + 1:]))


@settings(max_examples=40, deadline=None)
@given(errors=st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=20), seed=st.integers(0, 3))
def test_reference_mode_finite_inputs_give_finite_outputs(errors, seed):
    ctl = ECPIDUNN(700.0, 100.0, 20.0, dt=0.1, mode="reference", seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = run(ctl, errors)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(ctl.signals))


def test_output_limits_clip_and_stop_the_integrator():
    def saturated(e, steps):
        ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, output_limits=(-np.inf, np.inf), seed=0)
        ctl.set_actuator_limits(-0.05, 0.05)
        u = run(ctl, np.full(steps, e))
        assert np.all(np.abs(u) <= 0.05) and u[-1] == 0.05
        return ctl

    # P alone (2.9 * 0.02) exceeds the limit: the integrator never moves.
    assert saturated(0.02, 300).signals[1] == 0.0
    # P = 0.029 does not: the integral term rises to fill the gap exactly, then holds
    # (unlimited it would reach (Ki/tau) * 2000 * 0.01 * 0.01 = 0.3).
    p, i, d = saturated(0.01, 2000).signals[:3]
    assert p + i + d == pytest.approx(0.05, rel=1e-12) and i == pytest.approx(0.021, rel=1e-12)


def test_gain_limits_clamp_effective_gains():
    ctl = ECPIDUNN(2.9, 1.5, 3.5, dt=0.01, gain_limits=[[2.0, 3.0], [1.0, 2.0], [3.0, 4.0]],
                   network="lstm", seed=1)
    for e in 0.1 * np.sin(np.arange(100)):
        ctl.update(e, 0.0)
        kp, ki, kd = ctl.signals[3:6]
        assert 2.0 <= kp <= 3.0 and 1.0 <= ki <= 2.0 and 3.0 <= kd <= 4.0


@pytest.mark.parametrize("kwargs, name", [
    (dict(dt=0.0), "dt"),
    (dict(dt=math.inf), "dt"),
    (dict(kp=math.nan), "kp"),
    (dict(tau=0.0), "tau"),
    (dict(tau=-1.0), "tau"),
    (dict(rho0=(0.1, 0.2)), "rho0"),
    (dict(rho0=(0.1, 0.2, math.nan)), "rho0"),
    (dict(rho0=0.1), "rho0"),
    (dict(mode="trained"), "mode"),
    (dict(network="gru"), "network"),
    (dict(mode="reference", network="mlp"), "network"),
    (dict(network="lstm", output_activation="tanh"), "output_activation"),
    (dict(output_activation="softmax"), "output_activation"),
    (dict(hidden=(20, 16, 4)), "hidden"),
    (dict(hidden=()), "hidden"),
    (dict(hidden=(20, 0, 3)), "hidden"),
    (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"),
    (dict(weights=[(np.zeros((6, 20)), np.zeros(20))]), "weights"),
    (dict(weights=[(np.zeros((6, 20)), np.zeros(20)), (np.zeros((20, 16)), np.zeros(16)),
                   (np.zeros((16, 3)), np.zeros(4))]), "weights"),
    (dict(weights=[(np.full((6, 20), np.nan), np.zeros(20)), (np.zeros((20, 16)), np.zeros(16)),
                   (np.zeros((16, 3)), np.zeros(3))]), "weights"),
    (dict(output_limits=(1.0, 1.0)), "output_limits"),
    (dict(gain_limits=(1.0, 0.0)), "gain_limits"),
    (dict(gain_limits=[(0.0, 1.0), (0.0, 1.0)]), "gain_limits"),
])
def test_invalid_arguments_name_the_argument(kwargs, name):
    args = dict(kp=1.0, ki=1.0, kd=0.1, dt=0.01) | kwargs
    with pytest.raises(ValueError, match=name):
        ECPIDUNN(args.pop("kp"), args.pop("ki"), args.pop("kd"), **args)


def test_mlp_weights_can_be_given():
    rng = np.random.default_rng(0)
    weights = [(rng.normal(size=(6, 4)), rng.normal(size=4)), (rng.normal(size=(4, 3)), np.zeros(3))]
    ctl = ECPIDUNN(1.0, 0.5, 0.1, dt=0.01, hidden=[4, 3], weights=weights, output_activation="tanh")
    errors = 0.01 * np.ones(30)
    np.testing.assert_allclose(run(ctl, errors), literal_paper(ctl, errors), rtol=1e-10)
