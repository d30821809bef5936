"""The Magic Formula with every term of the tyre set in play.

The shipped set zeroes the asymmetric terms (``ASYMMETRIC``) and CommonRoad's vehicle 2
has no camber dependence of the longitudinal peak, so a test on that set cannot see a
wrong sign or a swapped index in those terms: here every coefficient is non-zero and
each term is checked against CommonRoad's own tyre functions (mirrored into ISO axes),
against Pacejka's definition where CommonRoad writes it differently, and the car's
kernel against the physics it stands for (the spin torque of the patch force).
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("vehiclemodels")

from vehiclemodels.parameters_vehicle2 import parameters_vehicle2  # noqa: E402
from vehiclemodels.utils import tire_model  # noqa: E402

from ecpid.plants.tyres import COMMONROAD_TYRE, LATERAL_ODD, SENSOR_BLOCK, coefficients, magic_formula, tyre_step  # noqa: E402,E501

#: Published values for the terms the shipped set zeroes, and the one term the published
#: set itself leaves at zero (p_dx3) or nearly (r_hy1, 5.7e-6) made large enough to matter.
_PUBLISHED = parameters_vehicle2().tire  # built once: it costs ~0.1 s (omegaconf)
FULL = {**{key: getattr(_PUBLISHED, key) for key in COMMONROAD_TYRE},
        "p_dx3": 3.0, "r_hy1": 0.02, "r_hx1": 0.03, "r_by3": -0.05, "p_hx1": 0.004}


def _commonroad(p: dict, friction: float = 1.0) -> SimpleNamespace:
    """Tyre set ``p`` (ISO axes) as CommonRoad reads it: lateral-odd terms negated (its y
    axis points right), the peaks scaled by ``friction`` (Pacejka's lambda_mu)."""
    q = {key: -value if key in LATERAL_ODD else value for key, value in p.items()}
    q["p_dx1"] *= friction
    q["p_dy1"] *= friction
    return SimpleNamespace(**q)


def _samples(n=200, seed=0):
    rng = np.random.default_rng(seed)
    # Camber above zero only: CommonRoad multiplies p_hy1 and p_vy1 by sign(camber).
    return zip(rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.005, 0.1, n),
               rng.uniform(100.0, 9000.0, n))


def test_every_coefficient_is_non_zero():
    assert all(value != 0.0 for value in FULL.values())
    assert set(FULL) == set(COMMONROAD_TYRE)


@pytest.mark.parametrize("friction", [1.0, 0.6])
def test_every_term_is_commonroads(friction):
    """Our combined-slip forces equal CommonRoad's (fed slip s = -kappa, slip angle -alpha,
    the mirrored set, its lateral force mirrored back) with every coefficient non-zero
    except p_vx1 (below), and on a road of ``friction`` times the grip."""
    p = {**FULL, "p_vx1": 0.0}
    ours = magic_formula(p, friction)
    q = _commonroad(p, friction)
    for kappa, alpha, gamma, fz in _samples():
        fx, fy, _ = ours(kappa, alpha, gamma, fz)
        s, a = -kappa, -alpha
        fx0 = tire_model.formula_longitudinal(s, gamma, fz, q)
        fy0, mu_y = tire_model.formula_lateral(a, gamma, fz, q)
        assert fx == pytest.approx(tire_model.formula_longitudinal_comb(s, a, fx0, q), rel=1e-11, abs=1e-8)
        assert -fy == pytest.approx(tire_model.formula_lateral_comb(s, a, gamma, mu_y, fz, fy0, q),
                                    rel=1e-11, abs=1e-8)


def test_vertical_shift_of_the_longitudinal_force_is_pacejkas():
    """p_vx1 adds p_vx1 * fz to the pure-slip force outside the sine (Pacejka, Tyre and
    Vehicle Dynamics, eq. 4.E9; CommonRoad 2020 adds it to the sine's argument instead).
    At zero slip angle the combined weight is exactly 1, so the shift shows whole."""
    with_shift, without = magic_formula(FULL), magic_formula({**FULL, "p_vx1": 0.0})
    for kappa, _, gamma, fz in _samples(50, seed=1):
        difference = with_shift(kappa, 0.0, gamma, fz)[0] - without(kappa, 0.0, gamma, fz)[0]
        assert difference == pytest.approx(FULL["p_vx1"] * fz, rel=1e-6)


def test_slip_stiffness_holds_the_combined_weight():
    """``dfx_dkappa`` is the pure-slip slope (numerically, at zero slip angle, with the
    camber and horizontal shift in play) times the same combined-slip weight as the force."""
    forces = magic_formula(FULL)
    for kappa, alpha, gamma, fz in _samples(50, seed=2):
        h = 1e-6
        pure = forces(kappa, 0.0, gamma, fz)
        numeric = (forces(kappa + h, 0.0, gamma, fz)[0] - forces(kappa - h, 0.0, gamma, fz)[0]) / (2 * h)
        assert pure[2] == pytest.approx(numeric, rel=1e-5, abs=1e-3)
        combined = forces(kappa, alpha, gamma, fz)
        weight = combined[0] / pure[0]
        assert abs(weight - 1.0) > 1e-4 or abs(alpha) < 0.01  # the weight is in play
        assert combined[2] == pytest.approx(pure[2] * weight, rel=1e-9)


def _wheel(axis, velocity, spin, load):
    """One wheel's sensor block: patch x axis, y axis, velocity, spin (rad/s), load (N)."""
    values = np.zeros(SENSOR_BLOCK)
    values[0:3] = axis
    values[3:6] = (-axis[1], axis[0], 0.0)
    values[6:9] = velocity
    values[9], values[10] = spin, load
    return values


def _step(values, spin=None, previous=None, r=0.33):
    if spin is not None:
        values = values.copy()
        values[9] = spin
    out, damping = np.zeros(3), np.zeros(1)
    previous = np.array([values[6] * values[0] / math.hypot(values[0], values[1])
                         if previous is None else previous])
    tyre_step(values, coefficients(COMMONROAD_TYRE), np.array([1.0, r, 1.0]), out, damping, previous)
    return out, damping[0]


#: A wheel whose forward axis is tilted out of the road plane (its road-plane length 0.8).
TILTED = np.array([0.8, 0.0, 0.6])


def test_spin_torque_is_the_patch_force_along_the_wheel():
    """The spin torque is minus the radius times the patch force along the wheel's forward
    axis; the kernel leaves ``-damping * spin`` of it to MuJoCo's implicit damping, and
    the damping is that torque's slope in the spin rate (before the force's peak)."""
    r = 0.33
    values = _wheel(TILTED, (12.0, 0.0, 0.0), 12.0 / r * 1.02, 4000.0)
    out, damping = _step(values, r=r)
    torque = -r * (out[0] * TILTED[0] + out[1] * TILTED[1])
    assert damping < 0.0
    assert out[2] + damping * values[9] == pytest.approx(torque, rel=1e-12)
    h = 1e-4
    ahead, behind = _step(values, values[9] + h, r=r)[0], _step(values, values[9] - h, r=r)[0]
    slope = -r * ((ahead[0] - behind[0]) * TILTED[0] + (ahead[1] - behind[1]) * TILTED[1]) / (2 * h)
    assert damping == pytest.approx(slope, rel=1e-5)


def test_past_the_peak_the_spin_torque_is_left_explicit():
    """Past the force's peak its slope would be anti-damping: the kernel gives MuJoCo no
    damping and the whole torque explicitly, down to a slope far below 1 N m s/rad."""
    r = 0.33
    for load in (4000.0, 5.0):  # the light wheel's would-be slope is about 0.05 N m s
        values = _wheel(TILTED, (12.0, 0.0, 0.0), 12.0 / r * 1.6, load)
        out, damping = _step(values, r=r)
        forces = magic_formula(COMMONROAD_TYRE)
        kappa = (values[9] * r - 12.0) / 12.0  # the patch moves at 12 m/s along the heading
        would_be = -r * r * 0.8 * forces(kappa, 0.0, 0.0, load)[2] / 12.0
        assert 0.0 < would_be < (1.0 if load < 10.0 else math.inf)
        assert damping == 0.0
        assert out[2] == pytest.approx(-r * (out[0] * TILTED[0] + out[1] * TILTED[1]), rel=1e-12)


def test_patch_speed_change_stands_in_for_the_slip_rate():
    """The torque carries the slope times the patch's forward-speed change since the last
    step over r, the slip rate the implicit damping cannot see."""
    r = 0.33
    values = _wheel(TILTED, (12.0, 0.0, 0.0), 12.0 / r * 1.02, 4000.0)
    along = 12.0
    steady, damping = _step(values, previous=along, r=r)
    moved, _ = _step(values, previous=along - 0.5, r=r)
    assert moved[2] - steady[2] == pytest.approx(-damping * 0.5 / r, rel=1e-9)
