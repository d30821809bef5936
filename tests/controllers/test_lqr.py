"""LQR: the design against the discrete Riccati equation solved by scipy, the estimator,
banks of many equal to banks of one, and the shipped regulators rising and settling on
both plants."""

import importlib.util

import numpy as np
import pytest
import scipy.linalg

import ecpid
from ecpid.controllers.lqr import LQR, LQRBank
from ecpid.experiment import runner


@pytest.fixture(scope="module")
def built():
    """The shipped LQRs, designed on each plant's own linearisation."""
    out = {}
    for name in ("pan_tilt_step", "ackermann_step"):
        for plant in ("mujoco", "ideal"):
            scenario = ecpid.load_scenario(name, {"plant": plant})
            out[name, plant] = scenario, runner.build_controllers(scenario, "lqr")[0]
    return out


@pytest.mark.parametrize("key", [("pan_tilt_step", "mujoco"), ("pan_tilt_step", "ideal"),
                                 ("ackermann_step", "mujoco"), ("ackermann_step", "ideal")])
def test_gains_solve_the_discrete_riccati_equation_and_stabilise_the_model(built, key):
    _, lqr = built[key]
    d = lqr.design
    lin = lqr.linear_model
    A, B, C = lin.A, lin.B, lin.C
    Q = C.T @ np.diag(lqr.q) @ C + 1e-12 * np.eye(A.shape[0])
    R = np.diag(lqr.r)
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(d.Kx, K, rtol=1e-6, atol=1e-9 * np.abs(K).max())
    assert np.abs(np.linalg.eigvals(A - B @ d.Kx)).max() < 1.0


def test_the_head_is_seen_whole_and_the_car_through_a_kalman_filter(built):
    _, head = built["pan_tilt_step", "mujoco"]
    assert head.design.static  # angles and rates are the whole state
    C = head.linear_model.C
    x = np.random.default_rng(0).normal(size=C.shape[1])
    np.testing.assert_allclose(head.design.estimate @ (C @ x), x, rtol=1e-9)
    _, car = built["ackermann_step", "mujoco"]
    assert not car.design.static and car.linear_model.A.shape[0] > 10
    d = car.design
    # The filter's error dynamics, (I - M C) A on the prediction error, are stable.
    M = d.filter_gain
    assert np.abs(np.linalg.eigvals((np.eye(len(d.A)) - M @ d.C) @ d.A)).max() < 1.0


@pytest.mark.parametrize("integral", [False, True])
@pytest.mark.parametrize("key", [("pan_tilt_step", "mujoco"), ("pan_tilt_step", "ideal"),
                                 ("ackermann_step", "mujoco"), ("ackermann_step", "ideal")])
def test_the_design_is_python_controls_dlqr_and_dlqe_bit_for_bit(built, key, integral):
    """The design solves its Riccati equations with scipy directly (python-control is slow
    to import); its gains are exactly those python-control's dlqr and dlqe give without
    Slycot, with the integrals appended to the state as the module docstring says (the
    shipped regulators have none: one with integrals is designed on the same model)."""
    control = pytest.importorskip("control")
    if importlib.util.find_spec("slycot") is not None:
        pytest.skip("python-control uses Slycot's solver here, not scipy's")
    _, lqr = built[key]
    if integral:
        lqr = LQR(dt=lqr.dt, drives=lqr.drives, observe=lqr.observe, q=lqr.q, r=lqr.r,
                  integral=[300.0] * len(lqr.drives), linear_model=lqr.linear_model)
    d, lin = lqr.design, lqr.linear_model
    A, B, C = lin.A, lin.B, lin.C
    n, m = A.shape[0], B.shape[1]
    Q = C.T @ np.diag(lqr.q) @ C
    if integral:
        Aa = np.block([[A, np.zeros((n, m))], [-lin.dt * C[:m], np.eye(m)]])
        Ba = np.vstack([B, np.zeros((m, m))])
        Qa = np.block([[Q, np.zeros((n, m))], [np.zeros((m, n)), np.diag(lqr.integral)]])
        K, _, _ = control.dlqr(Aa, Ba, Qa + 1e-12 * np.eye(n + m), np.diag(lqr.r))
    else:
        K, _, _ = control.dlqr(A, B, Q + 1e-12 * np.eye(n), np.diag(lqr.r))
    assert d.Kz.shape == (m, m if integral else 0)
    assert np.array_equal(np.hstack([d.Kx, d.Kz]), K)
    assert (d.filter_gain is not None) == (key == ("ackermann_step", "mujoco"))  # the car seen in part
    if d.filter_gain is not None:
        noise = lqr.measurement_noise * np.eye(C.shape[0])
        _, P, _ = control.dlqe(A, np.eye(n), C, np.eye(n), noise)
        assert np.array_equal(d.filter_gain, P @ C.T @ np.linalg.inv(C @ P @ C.T + noise))


def test_a_bank_of_many_gives_each_lane_its_own_numbers_bit_for_bit(built):
    scenario, lqr = built["pan_tilt_step", "mujoco"]
    _, twin = built["pan_tilt_step", "ideal"]
    lanes = [lqr, twin, lqr]
    for c in lanes:
        c.set_actuator_limits([(-20.0, 20.0), (-20.0, 20.0)])
    bank = LQRBank(lanes)
    rng = np.random.default_rng(1)
    singles = [LQRBank([c]) for c in lanes]
    for _ in range(200):
        sp, y, obs = rng.normal(size=(3, 2)), rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
        together = bank.update(sp, y, obs).copy()
        alone = np.vstack([b.update(sp[j:j + 1], y[j:j + 1], obs[j:j + 1]) for j, b in enumerate(singles)])
        assert np.array_equal(together, alone)


# Measured with seed 0 (MuJoCo 4.1.0): the twin's regulators; the MuJoCo ones are the
# scenarios' own [expect.lqr] bounds (the shipped scenarios' checks). Bounds: +-10 %,
# floors 0.2 s on settling and 1 point on overshoot, as the scenario files state.
TWIN = {("pan_tilt_step", "pan"): (0.4159, 0.0), ("pan_tilt_step", "tilt"): (0.4173, 0.04014),
        ("ackermann_step", "speed"): (2.667, 0.0), ("ackermann_step", "yaw"): (0.2948, 0.0)}


@pytest.mark.parametrize("name", ["pan_tilt_step", "ackermann_step"])
def test_the_shipped_regulator_rises_and_settles_on_the_twin(name):
    result = ecpid.run(ecpid.load_scenario(name, {"plant": "ideal"}), controllers=["lqr"])
    run = result.runs["lqr"]
    assert not run.diverged
    for loop, metrics in run.metrics.items():
        settling, overshoot = TWIN[name, loop]
        assert metrics["rise_time"] is not None and metrics["settling_time"] is not None
        assert abs(metrics["settling_time"] - settling) <= max(0.1 * settling, 0.2)
        assert abs(metrics["overshoot_pct"] - overshoot) <= 1.0


@pytest.mark.parametrize("key", [("pan_tilt_step", "mujoco"), ("ackermann_step", "mujoco")])
def test_state_space_is_the_law_below_the_limits(built, key):
    """``state_space()`` (what ``ecpid analyze`` closes the loop with) gives the commands
    the controller computes, from the errors of its outputs with the setpoints held."""
    _, lqr = built[key]
    lqr.set_actuator_limits([(-1e9, 1e9)] * len(lqr.drives))
    lqr.reset()
    lqr = type(lqr)(dt=lqr.dt, drives=lqr.drives, observe=lqr.observe, q=lqr.q, r=lqr.r,
                    integral=[0.5] * len(lqr.drives), linear_model=lqr.linear_model)
    lqr.set_actuator_limits([(-1e9, 1e9)] * len(lqr.drives))
    A, B, C, D = lqr.state_space()
    d, m = lqr.design, len(lqr.drives)
    rng = np.random.default_rng(2)
    x = np.zeros(A.shape[0])
    for _ in range(60):
        dy = 1e-3 * rng.normal(size=d.C.shape[0])
        u = lqr.update(d.y0[:m], d.y0[:m] + dy[:m], d.y0[m:] + dy[m:]) - d.u0
        e = -dy
        expected = C @ x + D @ e
        x = A @ x + B @ e
        np.testing.assert_allclose(u, expected, rtol=1e-7, atol=1e-9 * max(1.0, np.abs(expected).max()))
