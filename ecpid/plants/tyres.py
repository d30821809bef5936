"""Pacejka Magic Formula tyre forces (pure and combined slip), ISO axes.

Design notes, parameter set and sources: ``docs/design.md`` (section ``ecpid.plants.tyres``).
This module imports nothing of ecpid but its kernel helpers (``ecpid.compiled``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from ecpid.compiled import inline, kernel

#: The tyre of CommonRoad's vehicle 2 (BMW 320i; "tire parameters from ADAMS handbook",
#: Althoff and Wuersching, "CommonRoad: Vehicle Models", 2020, Tab. 7), dimensionless,
#: angles in rad. ISO axes (x forward, y left, z up). Changed from the published set:
#: ``ASYMMETRIC`` are zero, so the tyre is its own mirror image (docs/design.md).
COMMONROAD_TYRE: dict[str, float] = {
    # longitudinal
    "p_cx1": 1.6411, "p_dx1": 1.1739, "p_dx3": 0.0, "p_ex1": 0.46403, "p_kx1": 22.303,
    "p_hx1": 0.0, "p_vx1": 0.0,
    "r_bx1": 13.276, "r_bx2": -13.778, "r_cx1": 1.2568, "r_ex1": 0.65225, "r_hx1": 0.0,
    # lateral
    "p_cy1": 1.3507, "p_dy1": 1.0489, "p_dy3": -2.8821, "p_ey1": -0.0074722, "p_ky1": -21.92,
    "p_hy1": 0.0, "p_hy3": 0.031415, "p_vy1": 0.0, "p_vy3": -0.32931,
    "r_by1": 7.1433, "r_by2": 9.1916, "r_by3": 0.0, "r_cy1": 1.0719, "r_ey1": -0.27572,
    "r_hy1": 5.7448e-06, "r_vy1": 0.0, "r_vy3": -0.27568, "r_vy4": 12.12, "r_vy5": 1.9,
    "r_vy6": -10.704,
}

#: The published set's terms that give a force at zero slip and camber (conicity, ply
#: steer: p_hx1 0.0012297, p_vx1 -8.8098e-06, p_hy1 0.0026747, p_vy1 0.037318, r_vy1
#: -0.027825) or skew the combined-slip weights to one side (r_hx1 0.0050722, r_by3
#: -0.027856). CommonRoad multiplies p_hy1 and p_vy1 by sign(camber): a jump at zero.
ASYMMETRIC = ("p_hx1", "p_vx1", "p_hy1", "p_vy1", "r_vy1", "r_hx1", "r_by3")

#: Coefficients odd in the lateral direction: a model whose y axis points right (SAE,
#: CommonRoad's) needs them negated to describe the same tyre.
LATERAL_ODD = ("p_hy1", "p_hy3", "p_vy1", "p_vy3", "r_hx1", "r_by3", "r_vy1", "r_vy3")


#: The coefficients a kernel reads, in this order (:func:`coefficients`).
COEFFICIENT_KEYS = (
    "p_cx1", "p_dx1", "p_dx3", "p_ex1", "p_kx1", "p_hx1", "p_vx1", "r_bx1", "r_bx2", "r_cx1", "r_ex1", "r_hx1",
    "p_cy1", "p_dy1", "p_dy3", "p_ey1", "p_ky1", "p_hy1", "p_hy3", "p_vy1", "p_vy3",
    "r_by1", "r_by2", "r_by3", "r_cy1", "r_ey1", "r_hy1", "r_vy1", "r_vy3", "r_vy4", "r_vy5", "r_vy6",
)
#: Values per wheel in the car's tyre sensor block (``ackermann.TYRE_SENSOR_BLOCK``): patch
#: x axis (3), y axis (3), patch velocity (3), wheel spin, load.
SENSOR_BLOCK = 11


def coefficients(p: Mapping[str, float] = COMMONROAD_TYRE) -> np.ndarray:
    """Tyre set ``p`` as the array the kernels read: :data:`COEFFICIENT_KEYS` in order,
    then the exponent 2.0 of the combined-slip squares. Read at run time so that no
    compiler turns ``pow(x, 2)`` into ``x * x``: the C library's pow, as Python's
    ``x ** 2``, differs from ``x * x`` in the last bit for about one input in a thousand."""
    return np.array([*(float(p[k]) for k in COEFFICIENT_KEYS), 2.0])


@inline
def combined_slip(kappa: float, alpha: float, gamma: float, fz: float, c: np.ndarray,
                  friction: float) -> tuple[float, float, float]:
    """The Magic Formula of tyre ``c`` (:func:`coefficients`) on a road of ``friction``
    times the set's grip: ``(fx, fy, dfx_dkappa)`` (N, ISO axes), see :func:`magic_formula`."""
    cx, dx1, dx3, ex, kx1, hx, vx = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    rbx1, rbx2, rcx, rex, rhx = c[7], c[8], c[9], c[10], c[11]
    cy, dy1, dy3, ey, ky1 = c[12], c[13], c[14], c[15], c[16]
    hy1, hy3, vy1, vy3 = c[17], c[18], c[19], c[20]
    rby1, rby2, rby3, rcy, rey, rhy = c[21], c[22], c[23], c[24], c[25], c[26]
    rvy1, rvy3, rvy4, rvy5, rvy6, two = c[27], c[28], c[29], c[30], c[31], c[32]
    atan, sin, cos, sqrt, power = math.atan, math.sin, math.cos, math.sqrt, math.pow
    # Pure longitudinal slip; stiffness p_kx1*fz and peak mu_x*fz, so B is load-free.
    mu_x = dx1 * friction * (1.0 - dx3 * gamma * gamma)
    bx = kx1 / (cx * mu_x)
    dx = mu_x * fz
    k = kappa + hx
    bk = bx * k
    phi = bk - ex * (bk - atan(bk))
    fx0 = dx * sin(cx * atan(phi)) + vx * fz
    dfx0 = dx * cos(cx * atan(phi)) * cx * bx * (1.0 - ex + ex / (1.0 + bk * bk)) / (1.0 + phi * phi)
    # Pure lateral slip, camber shifts.
    mu_y = dy1 * friction * (1.0 - dy3 * gamma * gamma)
    by = ky1 / (cy * mu_y)
    a = alpha + hy1 + hy3 * gamma
    ba = by * a
    fy0 = mu_y * fz * sin(cy * atan(ba - ey * (ba - atan(ba)))) + fz * (vy1 + vy3 * gamma)
    # Combined slip weights (CommonRoad's form: its slip s is -kappa); squares as the C
    # library's pow (see :func:`coefficients`).
    bxa = rbx1 / sqrt(1.0 + power(rbx2 * kappa, two))
    t, t0 = bxa * (alpha + rhx), bxa * rhx
    gx = cos(rcx * atan(t - rex * (t - atan(t)))) / cos(rcx * atan(t0 - rex * (t0 - atan(t0))))
    byk = rby1 / sqrt(1.0 + power(rby2 * (alpha - rby3), two))
    t, t0 = byk * (rhy - kappa), byk * rhy
    gy = cos(rcy * atan(t - rey * (t - atan(t)))) / cos(rcy * atan(t0 - rey * (t0 - atan(t0))))
    svy = mu_y * fz * (rvy1 + rvy3 * gamma) / sqrt(1.0 + power(rvy4 * alpha, two)) * sin(rvy5 * atan(-rvy6 * kappa))
    return fx0 * gx, fy0 * gy + svy, dfx0 * gx


def magic_formula(p: Mapping[str, float] = COMMONROAD_TYRE, friction: float = 1.0
                  ) -> Callable[[float, float, float, float], tuple[float, float, float]]:
    """The force law of tyre ``p`` on a road of ``friction`` times the set's grip (Pacejka's
    scaling factor lambda_mu: peaks scale, slip stiffnesses stay):
    ``forces(kappa, alpha, gamma, fz) -> (fx, fy, dfx_dkappa)``, the law the car's
    kernel (:func:`tyre_step`) evaluates.

    ``kappa``: longitudinal slip ratio (positive driving), ``alpha``: slip angle (rad,
    positive when the contact patch moves to the left of the wheel's heading), ``gamma``:
    camber (rad, rotation about the wheel's x axis), ``fz``: normal load (N, >= 0).
    Returns the longitudinal and lateral force (N, ISO axes) and ``d fx / d kappa`` (N)
    with the combined-slip weight held fixed.
    """
    c = coefficients(p)

    def forces(kappa: float, alpha: float, gamma: float, fz: float) -> tuple[float, float, float]:
        return combined_slip(float(kappa), float(alpha), float(gamma), float(fz), c, float(friction))

    return forces


@kernel
def tyre_step(values: np.ndarray, c: np.ndarray, settings: np.ndarray, out: np.ndarray,
              damping: np.ndarray, previous: np.ndarray) -> None:
    """The car's tyres over one physics step, for ``previous.shape[0]`` wheels: from each
    wheel's sensor block in ``values`` (:data:`SENSOR_BLOCK` values: the patch's road-plane
    axes, velocity, spin and load), the patch forces and spin torque into ``out`` (3 per
    wheel: actuator controls), the spin damping slope into ``damping`` and each patch's
    forward speed into ``previous`` (read back at the next step). ``settings`` is
    ``(friction, slip radius r (m), slip speed floor (m/s))``; ``c`` the tyre set
    (:func:`coefficients`). Design notes: docs/design.md (ecpid.plants.tyres)."""
    friction, r, floor = settings[0], settings[1], settings[2]
    for w in range(previous.shape[0]):
        o = SENSOR_BLOCK * w
        hx, hy, yz = values[o], values[o + 1], values[o + 5]
        vx, vy, spin, load = values[o + 6], values[o + 7], values[o + 9], values[o + 10]
        # Road-plane heading of the wheel; patch velocity along and across it.
        n = math.sqrt(hx * hx + hy * hy)
        ex, ey = hx / n, hy / n
        along = vx * ex + vy * ey
        across = vy * ex - vx * ey
        speed = abs(along)
        if speed < floor:
            speed = floor
        fl, ft, dfl = combined_slip((spin * r - along) / speed, math.atan(across / speed), math.asin(yz),
                                    load, c, friction)
        # Spin torque of the patch force on the wheel, and its slope in the spin rate:
        # MuJoCo integrates that damping implicitly (the stiff wheel mode). The slip also
        # moves with the patch speed, by -slope/r per m/s: its change over the last step
        # stands in for this one's.
        slope = -r * r * n * dfl / speed
        if slope > 0.0:  # past the peak: left explicit
            slope = 0.0
        k = 3 * w
        out[k] = fl * ex - ft * ey
        out[k + 1] = fl * ey + ft * ex
        out[k + 2] = -r * n * fl - slope * (spin + (along - previous[w]) / r)
        damping[w] = slope
        previous[w] = along
