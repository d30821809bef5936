"""Pacejka Magic Formula tyre forces (pure and combined slip), ISO axes.

Design notes, parameter set and sources: ``docs/design.md`` (section ``ecpid.plants.tyres``).
This module imports nothing of ecpid.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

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


def magic_formula(p: Mapping[str, float] = COMMONROAD_TYRE, friction: float = 1.0
                  ) -> Callable[[float, float, float, float], tuple[float, float, float]]:
    """The force law of tyre ``p`` on a road of ``friction`` times the set's grip (Pacejka's
    scaling factor lambda_mu: peaks scale, slip stiffnesses stay):
    ``forces(kappa, alpha, gamma, fz) -> (fx, fy, dfx_dkappa)``.

    ``kappa``: longitudinal slip ratio (positive driving), ``alpha``: slip angle (rad,
    positive when the contact patch moves to the left of the wheel's heading), ``gamma``:
    camber (rad, rotation about the wheel's x axis), ``fz``: normal load (N, >= 0).
    Returns the longitudinal and lateral force (N, ISO axes) and ``d fx / d kappa`` (N)
    with the combined-slip weight held fixed. Constants are bound once, so a call costs
    a few microseconds.
    """
    cx, dx1, dx3, ex, kx1, hx, vx = (p[k] for k in ("p_cx1", "p_dx1", "p_dx3", "p_ex1", "p_kx1", "p_hx1", "p_vx1"))
    rbx1, rbx2, rcx, rex, rhx = (p[k] for k in ("r_bx1", "r_bx2", "r_cx1", "r_ex1", "r_hx1"))
    cy, dy1, dy3, ey, ky1 = (p[k] for k in ("p_cy1", "p_dy1", "p_dy3", "p_ey1", "p_ky1"))
    hy1, hy3, vy1, vy3 = (p[k] for k in ("p_hy1", "p_hy3", "p_vy1", "p_vy3"))
    rby1, rby2, rby3, rcy, rey, rhy = (p[k] for k in ("r_by1", "r_by2", "r_by3", "r_cy1", "r_ey1", "r_hy1"))
    rvy1, rvy3, rvy4, rvy5, rvy6 = (p[k] for k in ("r_vy1", "r_vy3", "r_vy4", "r_vy5", "r_vy6"))
    atan, sin, cos, sqrt = math.atan, math.sin, math.cos, math.sqrt

    def forces(kappa: float, alpha: float, gamma: float, fz: float) -> tuple[float, float, float]:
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
        # Combined slip weights (CommonRoad's form: its slip s is -kappa).
        bxa = rbx1 / sqrt(1.0 + (rbx2 * kappa) ** 2)
        t, t0 = bxa * (alpha + rhx), bxa * rhx
        gx = cos(rcx * atan(t - rex * (t - atan(t)))) / cos(rcx * atan(t0 - rex * (t0 - atan(t0))))
        byk = rby1 / sqrt(1.0 + (rby2 * (alpha - rby3)) ** 2)
        t, t0 = byk * (rhy - kappa), byk * rhy
        gy = cos(rcy * atan(t - rey * (t - atan(t)))) / cos(rcy * atan(t0 - rey * (t0 - atan(t0))))
        svy = mu_y * fz * (rvy1 + rvy3 * gamma) / sqrt(1.0 + (rvy4 * alpha) ** 2) * sin(rvy5 * atan(-rvy6 * kappa))
        return fx0 * gx, fy0 * gy + svy, dfx0 * gx

    return forces
