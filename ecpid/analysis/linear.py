"""Discrete linear loops: controllers as state space, closed loops, poles and margins.

Pure maths on matrices (numpy; scipy's splines and root finder for the margins); the plant's matrices
come from ``analysis.linearize``. Sign convention: a controller maps the error
``e = r - y`` to ``u``; about an operating point with the setpoint held, ``e = -dy``.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.analysis.linear``).
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import splev, splprep
from scipy.optimize import brentq

#: Two eigenvalues closer than this (in z) are the same pole: a plant mode that a
#: loop does not move stays in the closed loop to rounding and finite-difference noise
#: (MuJoCo's car at 42 m/s: its cluster of heading and drift modes near 1 moves by up to
#: 2.4e-6 when the speed loop closes; the slowest loop pole analysed, pid_tuned's
#: integrator, sits 1.1e-4 from 1).
SAME_POLE = 1e-5
#: Frequency grid of the margins: points per decade, from this fraction of Nyquist.
MARGIN_POINTS_PER_DECADE = 400
MARGIN_LOWEST = 1e-5


@dataclass(frozen=True)
class System:
    """``x+ = A x + B e``, ``u = C x + D e``: one controller, error in, control out."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def order(self) -> int:
        return self.A.shape[0]


def pid_system(kp: float, ki: float, kd: float, dt: float, derivative_filter: float = 0.0) -> System:
    """A PID's discretisation as ``ecpid.controllers.pid`` computes it (limits and
    anti-windup left out: the unsaturated loop): ``i_k = i_{k-1} + ki dt e_k``,
    ``d_k = a d_{k-1} + g (e_k - e_{k-1})`` with ``a = Tf/(Tf+dt)``, ``g = kd/(Tf+dt)``,
    ``u_k = kp e_k + i_k + d_k``; state ``(i, d, e_prev)``, ``d`` dropped when Tf = 0."""
    tf = float(derivative_filter)
    a = tf / (tf + dt) if tf > 0.0 else 0.0
    g = kd / (tf + dt)
    if a == 0.0:  # no filter: d_k = g (e_k - e_prev); state (i, e_prev)
        return System(np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[ki * dt], [1.0]]),
                      np.array([[1.0, -g]]), np.array([[kp + ki * dt + g]]))
    return System(np.array([[1.0, 0.0, 0.0], [0.0, a, -g], [0.0, 0.0, 0.0]]),
                  np.array([[ki * dt], [g], [1.0]]),
                  np.array([[1.0, a, -g]]), np.array([[kp + ki * dt + g]]))


def static_gain(k: float) -> System:
    """A memoryless controller ``u = k e``."""
    return System(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(k)]]))


@dataclass(frozen=True)
class Block:
    """A controller in a loop: ``system`` (its errors in, controls out) reading the plant
    outputs ``inputs`` (rows of C, the error of each being ``-dy``) and driving the
    actuators ``outputs`` (columns of B). A single-loop controller of loop i is
    ``Block(system, (i,), (i,))``; a multi-loop one reads its loops' measurements and its
    observed signals and drives its loops."""

    system: System
    inputs: tuple[int, ...]
    outputs: tuple[int, ...]


def _blocks(controllers: Sequence) -> list[Block]:
    """Blocks from a list of blocks, or of single-loop systems by loop (None: open)."""
    out = []
    for i, c in enumerate(controllers):
        if isinstance(c, Block):
            out.append(c)
        elif c is not None:
            out.append(Block(c, (i,), (i,)))
    return out


def _stack(blocks: Sequence[Block], m: int, p: int):
    """The controllers as one block-diagonal system from the p plant outputs' errors to
    the m actuators."""
    n = sum(b.system.order for b in blocks)
    Ac, Bc, Cc, Dc = np.zeros((n, n)), np.zeros((n, p)), np.zeros((m, n)), np.zeros((m, p))
    k = 0
    for block in blocks:
        c, rows, cols = block.system, list(block.inputs), list(block.outputs)
        r = slice(k, k + c.order)
        Ac[r, r] = c.A
        Bc[r, rows] = c.B
        Cc[cols, r] = c.C
        Dc[np.ix_(cols, rows)] = c.D
        k += c.order
    return Ac, Bc, Cc, Dc


def closed_loop(A: np.ndarray, B: np.ndarray, C: np.ndarray, controllers: Sequence,
                broken: int | None = None, active: Sequence[int] | None = None):
    """The plant ``(A, B, C)`` with its controllers: a list of :class:`Block`, or of one
    single-loop ``System`` per loop (loop i: input i, output i; None leaves it open).

    Without ``broken``: the closed-loop matrix (plant states, then controller states).
    With ``broken = i``: loop i opened at its actuator, as ``(A, B, C)`` of the loop
    transfer ``L_i(z)`` from the actuator's input to minus the controller's output, the
    other loops closed; the closed loop is ``1 + L_i = 0``. ``active`` names the
    actuators the controllers drive (default all): a multi-loop controller on loop i
    alone is that block with ``active = [i]``.
    """
    m, p = B.shape[1], C.shape[0]
    Ac, Bc, Cc, Dc = _stack(_blocks(controllers), m, p)
    closed = np.ones(m) if active is None else np.isin(np.arange(m), list(active)).astype(float)
    if broken is not None:
        closed[broken] = 0.0
    S = np.diag(closed)  # loops whose actuators the controllers drive
    top = np.hstack([A - B @ S @ Dc @ C, B @ S @ Cc])
    bottom = np.hstack([-Bc @ C, Ac])
    Acl = np.vstack([top, bottom])
    if broken is None:
        return Acl
    B_L = np.concatenate([B[:, broken], np.zeros(Ac.shape[0])])[:, None]
    C_L = np.concatenate([Dc[broken] @ C, -Cc[broken]])[None, :]
    return Acl, B_L, C_L


def moved_poles(closed: np.ndarray, reference: np.ndarray, tol: float = SAME_POLE):
    """Split closed-loop poles into those the feedback moved and those it left where
    ``reference`` (open-loop plant and controller poles) has them: ``(moved, unmoved)``."""
    free = list(reference)
    moved, unmoved = [], []
    for z in sorted(closed, key=lambda p: (-abs(p), p.imag)):
        best = min(range(len(free)), key=lambda j: abs(free[j] - z), default=None)
        if best is not None and abs(free[best] - z) <= tol:
            unmoved.append(z)
            free.pop(best)
        else:
            moved.append(z)
    return np.array(moved, dtype=complex), np.array(unmoved, dtype=complex)


def spectral_radius(poles) -> float:
    """Largest pole magnitude; 0 for no poles."""
    return float(max((abs(p) for p in poles), default=0.0))


def dominant(poles, dt: float) -> tuple[float | None, float | None]:
    """Natural frequency (rad/s) and damping ratio of the largest pole (its pair when
    complex), through ``s = ln(z) / dt``; ``(None, None)`` without a non-zero pole."""
    candidates = [p for p in poles if abs(p) > 1e-12]
    if not candidates:
        return None, None
    z = max(candidates, key=lambda p: (abs(p), p.imag))
    s = cmath.log(complex(z)) / dt
    wn = abs(s)
    return float(wn), float(-s.real / wn) if wn > 0.0 else None


def margins(A: np.ndarray, B: np.ndarray, C: np.ndarray, dt: float) -> dict[str, float | None]:
    """Gain margin (dB) and phase margin (deg) of the loop transfer ``C (zI - A)^-1 B``
    with their frequencies (rad/s), from its frequency response up to Nyquist by
    python-control's method for frequency data (:func:`_frd_margins`); None where the
    margin is infinite (no crossing)."""
    nyquist = math.pi / dt
    decades = -math.log10(MARGIN_LOWEST)
    omega = nyquist * np.logspace(-decades, 0.0, int(decades * MARGIN_POINTS_PER_DECADE) + 1)
    omega[-1] = nyquist * (1.0 - 1e-9)
    gm, pm, wpc, wgc = _frd_margins(frequency_response(A, B, C, omega, dt), omega)
    return {"gain_margin_db": _finite(20.0 * math.log10(gm)) if gm and math.isfinite(gm) and gm > 0 else None,
            "phase_margin_deg": _finite(pm),
            "phase_crossover_rad_s": _finite(wpc),
            "gain_crossover_rad_s": _finite(wgc)}


def _frd_margins(response: np.ndarray, omega: np.ndarray) -> tuple[float, float, float, float]:
    """Gain margin (ratio), phase margin (deg), phase and gain crossover frequencies of the
    SISO ``response`` at increasing ``omega``, as python-control 0.10's
    ``stability_margins`` computes them for an ``frd``: a cubic spline through the
    response (scipy's ``splprep``, its weights), each sign change of the phase about
    -180 deg (where the real part is <= 0) and of the gain about 1 on the grid refined by
    ``brentq``, the crossing nearest 0 dB and the phase margin smallest in size (inf and
    nan without one). Written out so the spline is evaluated at every frequency at once
    (python-control evaluates one frequency at a time: about 0.1 s a call, which was a
    quarter of ``ecpid reproduce``); the tests hold it to python-control bit for bit."""
    tck, _ = splprep(u=omega, x=[response.real, response.imag], w=1.0 / (np.abs(response) + 0.001),
                     s=0.0, k=3 if omega.size > 3 else omega.size - 1)

    def at(w):
        if np.ndim(w) and not np.size(w):  # no crossing (splev refuses no points)
            return np.zeros(0, dtype=complex)
        re, im = splev(w, tck, der=0)
        return re + 1.0j * im

    def gain(w):  # |L| - 1
        return np.abs(at(w)) - 1

    def phase(w):  # the angle from -180 deg
        return np.angle(-at(w))

    crossings = np.where(np.diff(np.sign(phase(omega))))[0]
    crossings = crossings[np.real(at(omega[crossings])) <= 0]
    w_180 = np.array([brentq(phase, omega[i], omega[i + 1]) for i in crossings])
    with np.errstate(all="ignore"):  # |L| = 0 gives an infinite margin
        gms = 1.0 / np.abs(at(w_180))
    crossings = np.where(np.diff(np.sign(gain(omega))))[0]
    wc = np.array([brentq(gain, omega[i], omega[i + 1]) for i in crossings])
    pms = np.remainder(np.angle(at(wc), deg=True), 360.0) - 180.0
    gm, wpc = math.inf, math.nan
    if gms.shape[0] and not np.isinf(gms).all():
        with np.errstate(all="ignore"):
            nearest = np.where(np.abs(np.log(gms)) == np.min(np.abs(np.log(gms))))
        gm, wpc = gms[nearest][0], w_180[nearest][0]
    pm, wgc = math.inf, math.nan
    if pms.shape[0]:
        smallest = np.where(np.abs(pms) == np.amin(np.abs(pms)))[0]
        pm, wgc = pms[smallest][0], wc[smallest][0]
    return gm, pm, wpc, wgc


def frequency_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """``C (zI - A)^-1 B`` at ``z = exp(j omega dt)`` (one input, one output), all at once."""
    z = np.exp(1j * omega * dt)
    n = A.shape[0]
    if n == 0:
        return np.zeros(len(omega), dtype=complex)
    lhs = z[:, None, None] * np.eye(n) - A[None]
    x = np.linalg.solve(lhs, np.broadcast_to(B.astype(complex), (len(z), n, 1)))
    return (C @ x)[:, 0, 0]


def _finite(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def summarize(poles, dt: float, unmoved=()) -> dict:
    """Spectral radius and stable (radius < 1) of ``poles``, the poles as ``[re, im]``
    pairs (largest first), the dominant pole's wn and zeta, and the radius of the
    ``unmoved`` poles (plant modes the loop leaves where they are), if any."""
    poles = sorted(poles, key=lambda p: (-abs(p), -p.imag))
    radius = spectral_radius(poles)
    wn, zeta = dominant(poles, dt)
    out = {"spectral_radius": radius, "stable": bool(radius < 1.0),
           "poles": [[float(p.real), float(p.imag)] for p in poles], "wn": wn, "zeta": zeta}
    if len(unmoved):
        out["unmoved_radius"] = spectral_radius(unmoved)
    return out
