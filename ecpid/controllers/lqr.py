"""LQR: a discrete linear-quadratic regulator on the plant's own linearised one-period map.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.controllers.lqr``).

The run linearises its plant over one control period at the scenario's initial
operating point (``analysis.linearize``, what ``ecpid analyze`` computes), with the
driven loops' actuators as inputs and their measured signals, then the ``observe``d
ones, as outputs: ``dx+ = A dx + B du``, ``dy = C dx``. The regulator minimises
``sum dy' diag(q) dy + du' diag(r) du`` (+ ``z' diag(integral) z`` over the integrals
``z`` of the driven loops' errors, when ``integral`` is given): ``K = dlqr(...)``,
python-control's ``dlqr`` as it computes it without Slycot, from scipy's discrete
Riccati solver. The state it feeds back is estimated from what it sees: exactly,
``dx = C+ dy``, when the outputs determine the state; otherwise by a stationary Kalman
filter (``dlqe``, likewise; unit process noise, ``measurement_noise`` on every output)
in its current-estimate form. A setpoint r moves the target to the steady state ``(x_r,
u_r)`` with ``C_m x_r = r - y0``; the command is ``u = u0 + u_r - K_x (x - x_r) - K_z
z``, saturated to the actuators' limits (the integrals stop while their loop is
saturated, and the estimate is advanced with the saturated command).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ecpid.checks import check_finite, check_positive
from ecpid.compiled import kernel
from ecpid.controllers.base import Bank, MultiLoopController, maximum, minimum

#: Default variance of each output's measurement noise in the Kalman filter (the
#: outputs' units squared), relative to a unit process noise on every state: a filter
#: that trusts the sensors (they are exact unless a scenario adds noise).
MEASUREMENT_NOISE = 1e-6


def _weights(name: str, values, count: int, *, positive: bool) -> np.ndarray:
    try:
        items = [check_finite(f"{name}[{i}]", v) for i, v in enumerate(values)]
    except TypeError:
        raise ValueError(f"{name} must be a list of {count} numbers, got {values!r}") from None
    if len(items) != count:
        raise ValueError(f"{name} must have {count} entries, got {len(items)}")
    if positive and any(v <= 0.0 for v in items):
        raise ValueError(f"{name}: every entry must be > 0, got {items}")
    if any(v < 0.0 for v in items):
        raise ValueError(f"{name}: every entry must be >= 0, got {items}")
    return np.array(items)


class LQR(MultiLoopController):
    """Discrete LQR of several loops (module docstring).

    Args:
        dt: control period (s).
        drives: the loops it drives (their actuators are its inputs).
        observe: plant signals it sees besides the driven loops' measurements.
        q: output weights, one per driven loop's measured signal, then one per observed
            signal (per unit of the output squared).
        r: input weights, one per driven loop (per unit of the actuator squared, > 0).
        integral: weights of the integrals of the driven loops' errors (per (unit s)
            squared), one per driven loop; empty for no integral action.
        measurement_noise: the Kalman filter's output noise variance (used only when
            the outputs do not determine the state).
        linear_model: the plant's linearisation (``analysis.linearize.Linearization``),
            given by the runner; None builds the controller without a design (a check
            of its options).

    Signals: per driven loop ``<loop>.feedback`` (``-K_x (x - x_r)``) and
    ``<loop>.integral`` (``-K_z z``), in the actuator's units.
    """

    def __init__(self, *, dt: float, drives: Sequence[str], observe: Sequence[str] = (),
                 q: Sequence[float], r: Sequence[float], integral: Sequence[float] = (),
                 measurement_noise: float = MEASUREMENT_NOISE, linear_model=None):
        super().__init__(dt=check_positive("dt", dt), drives=drives, observe=observe)
        m, p = len(self.drives), len(self.drives) + len(self.observe)
        if not m:
            raise ValueError("drives: an LQR drives at least one loop")
        self.q = _weights("q", q, p, positive=False)
        self.r = _weights("r", r, m, positive=True)
        self.integral = _weights("integral", integral, m, positive=False) if len(integral) else np.zeros(0)
        self.measurement_noise = check_positive("measurement_noise", measurement_noise)
        self.signal_names = tuple(f"{loop}.{part}" for loop in self.drives for part in ("feedback", "integral"))
        self.signals = np.zeros(len(self.signal_names))
        self.linear_model = linear_model
        self.design = None if linear_model is None else _design(linear_model, self.q, self.r, self.integral,
                                                                 self.measurement_noise, m)
        self._inputs = [np.zeros((1, m)), np.zeros((1, m)), np.zeros((1, len(self.observe)))]
        self._bank = None

    @property
    def bank_group(self) -> tuple:
        """LQRs of one group form one bank: the same numbers of states, loops and outputs."""
        d = self.design
        return (len(self.drives), len(self.observe), None if d is None else (d.A.shape[0], d.static))

    @classmethod
    def bank(cls, controllers) -> "LQRBank":
        return LQRBank(controllers)

    def set_actuator_limits(self, limits) -> None:
        super().set_actuator_limits(limits)
        self._bank = None

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The regulator about its operating point with the setpoints held and no
        saturation, as ``(A, B, C, D)`` from the errors ``e = -dy`` of its outputs (the
        driven loops' measured signals, then the observed ones) to ``du``; states: the
        filter's prediction (when it has one), then the integrals."""
        d = self.design
        if d is None:
            raise ValueError("an LQR without its linear_model has no state space")
        m, p, n = len(self.drives), d.C.shape[0], d.A.shape[0]
        select = np.hstack([np.eye(m), np.zeros((m, p - m))])  # e -> the driven loops' errors
        kz, integrating = d.Kz, self.integral.size > 0
        if d.static:
            D = d.Kx @ d.estimate
            if not integrating:
                return np.zeros((0, 0)), np.zeros((0, p)), np.zeros((m, 0)), D
            return np.eye(m), self.dt * select, -kz, D
        closed = d.A - d.B @ d.Kx
        keep = np.eye(n) - d.filter_gain @ d.C
        A = closed @ keep
        B = -closed @ d.filter_gain
        C = -d.Kx @ keep
        D = d.Kx @ d.filter_gain
        if not integrating:
            return A, B, C, D
        A = np.block([[A, -d.B @ kz], [np.zeros((m, n)), np.eye(m)]])
        B = np.vstack([B, self.dt * select])
        C = np.hstack([C, -kz])
        return A, B, C, D

    def reset(self) -> None:
        if self._bank is not None:
            self._bank.reset()

    def update(self, setpoints, measurements, observed) -> np.ndarray:
        """One control step; one command per driven loop (a bank of one)."""
        if self._bank is None:
            self._bank = LQRBank([self])
            self.signals = self._bank.signals[0]
        sp, y, obs = self._inputs
        sp[0], y[0], obs[0] = setpoints, measurements, observed
        return self._bank.update(sp, y, obs)[0].copy()


class Design:
    """The matrices of one LQR: gains, estimator and reference map (module docstring)."""

    def __init__(self, A, B, C, Kx, Kz, estimate, filter_gain, Nx, Nu, u0, y0, dt):
        self.A, self.B, self.C = A, B, C
        self.Kx, self.Kz = Kx, Kz
        self.estimate = estimate        # static: x = estimate @ dy
        self.filter_gain = filter_gain  # Kalman: x = x_pred + filter_gain @ (dy - C x_pred)
        self.static = filter_gain is None
        self.Nx, self.Nu = Nx, Nu       # x_r = Nx (r - y0_m), u_r = Nu (r - y0_m)
        self.u0, self.y0, self.dt = u0, y0, dt


#: Designs made in this process, by linearisation (kept alive here, so its id stays its
#: own) and weights: the runs of a sweep share their plant's linearisation, and the
#: design (a Riccati equation or two) would be solved again for each.
_DESIGNS: dict[tuple, tuple[object, Design]] = {}


def _design(lin, q, r, integral, noise, m) -> Design:
    key = (id(lin), tuple(q), tuple(r), tuple(integral), noise, m)
    if key not in _DESIGNS:
        _DESIGNS[key] = (lin, design(lin, q, r, integral, noise, m))
    return _DESIGNS[key][1]


def design(lin, q: np.ndarray, r: np.ndarray, integral: np.ndarray, noise: float, m: int) -> Design:
    """The LQR of linearisation ``lin`` (``analysis.linearize.Linearization``) with these
    weights; ValueError where the design has no solution (say which)."""
    A, B, C = np.asarray(lin.A), np.asarray(lin.B), np.asarray(lin.C)
    n = A.shape[0]
    Cm = C[:m]
    Q = C.T @ np.diag(q) @ C
    R = np.diag(r)
    try:
        if integral.size:
            Aa = np.block([[A, np.zeros((n, m))], [-lin.dt * Cm, np.eye(m)]])
            Ba = np.vstack([B, np.zeros((m, m))])
            Qa = np.block([[Q, np.zeros((n, m))], [np.zeros((m, n)), np.diag(integral)]])
            K = _dlqr(Aa, Ba, Qa + 1e-12 * np.eye(n + m), R)
            Kx, Kz = K[:, :n], K[:, n:]
        else:
            K = _dlqr(A, B, Q + 1e-12 * np.eye(n), R)
            Kx, Kz = K, np.zeros((m, 0))
    except Exception as error:  # scipy's own message: not stabilisable, ...
        raise ValueError(f"LQR design failed on the plant's linearisation ({n} states): {error}") from None
    estimate, filter_gain = None, None
    if np.linalg.matrix_rank(C) == n:
        estimate = np.linalg.pinv(C)
    else:
        try:
            from scipy.linalg import solve_discrete_are

            P = solve_discrete_are(A.T, C.T, np.eye(n), noise * np.eye(C.shape[0]))
        except Exception as error:
            raise ValueError(f"LQR: no Kalman filter for the observed outputs ({error}); observe "
                             "more signals") from None
        filter_gain = P @ C.T @ np.linalg.inv(C @ P @ C.T + noise * np.eye(C.shape[0]))
    # The steady state that holds the measured signals at r: (A - I) x_r + B u_r = 0, C_m x_r = dr.
    M = np.block([[A - np.eye(n), B], [Cm, np.zeros((m, m))]])
    N = np.linalg.pinv(M) @ np.vstack([np.zeros((n, m)), np.eye(m)])
    return Design(A, B, C, Kx, Kz, estimate, filter_gain, N[:n], N[n:], np.asarray(lin.u0, dtype=float),
                  np.asarray(lin.y0, dtype=float), float(lin.dt))


def _dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The gain K of the discrete LQR (u = -K x), computed as python-control 0.10's
    ``dlqr(A, B, Q, R)`` computes it without Slycot (same operations, same bits). Written
    here because importing python-control (scipy.signal, matplotlib) costs about 1.3 s at
    the start of every run with an LQR, and because python-control would switch to Slycot's
    solver, and other last bits, wherever Slycot happens to be installed."""
    from scipy.linalg import solve, solve_discrete_are  # 0.3 s: only a run with an LQR loads it

    S = np.zeros((A.shape[0], B.shape[1]))
    X = solve_discrete_are(A, B, Q, R, s=S)
    return solve(B.T @ X @ B + R, B.T @ X @ A + S.T)


class LQRBank(Bank):
    """LQRs advanced together, each lane with its own design and state (``LQR.update``
    is a bank of one): numpy's stacked matrix products per step, into buffers made once,
    and between them one compiled kernel each."""

    def __init__(self, controllers):
        first = controllers[0]
        self.signal_names = first.signal_names
        super().__init__(len(controllers))
        if any(c.design is None for c in controllers):
            raise ValueError("an LQR without its linear_model cannot run (the runner gives it)")
        if any(c.bank_group != first.bank_group for c in controllers):
            raise ValueError("an LQR bank takes LQRs of one bank_group")
        d = [c.design for c in controllers]

        def stack(get):
            return np.ascontiguousarray(np.stack([np.asarray(get(x), dtype=float) for x in d]))

        self.m = m = len(first.drives)
        self._A, self._B, self._C = stack(lambda x: x.A), stack(lambda x: x.B), stack(lambda x: x.C)
        self._Kx, self._Kz = stack(lambda x: x.Kx), stack(lambda x: x.Kz)
        self._Nx, self._Nu = stack(lambda x: x.Nx), stack(lambda x: x.Nu)
        self._u0, self._y0 = stack(lambda x: x.u0), stack(lambda x: x.y0)
        self._dt = np.array([x.dt for x in d])[:, None]
        self._static = first.design.static
        self._gain = stack(lambda x: x.estimate if x.static else x.filter_gain)
        self._low = np.array([c.actuator_limits[:, 0] for c in controllers])
        self._high = np.array([c.actuator_limits[:, 1] for c in controllers])
        self._integrating = first.integral.size > 0
        n = self._A.shape[1]
        p = self._C.shape[1]
        lanes = self.n
        self._x = np.zeros((lanes, n))   # the state estimate before this step's outputs
        self._z = np.zeros((lanes, m))   # the integrals of the errors
        # Each step's values: C-contiguous (lanes, k) arrays, and their (lanes, k, 1) column
        # views, the operands numpy's products took when each expression made its own (so
        # the same products, bit for bit); the products' outputs (lanes, k, 1).
        self._dy, self._innovation = np.zeros((lanes, p)), np.zeros((lanes, p))
        self._estimate, self._dx = np.zeros((lanes, n)), np.zeros((lanes, n))
        self._dr, self._du = np.zeros((lanes, m)), np.zeros((lanes, m))
        self._u_sat = np.zeros((lanes, m))
        self._observed = p - m
        self._no_observed = np.zeros((lanes, p - m))  # an LQR that observes nothing besides its loops
        self._columns = tuple(a[:, :, None] for a in (self._x, self._z, self._dy, self._innovation,
                                                       self._estimate, self._dx, self._dr, self._du))
        self._product_p = np.zeros((lanes, p, 1))
        self._product_n = [np.zeros((lanes, n, 1)) for _ in range(4)]
        self._product_m = [np.zeros((lanes, m, 1)) for _ in range(3)]
        self.reset()

    def reset(self) -> None:
        self._x[:] = 0.0
        self._z[:] = 0.0
        self.signals[:] = 0.0

    def update(self, setpoints, measurements, observed=None):
        # The products are numpy's (its BLAS sums in its own order: a kernel's loop would
        # move last bits); what lies between them is one kernel each.
        matmul = np.matmul
        x, z, dy, innovation, estimate, dx, dr, du = self._columns
        pn, pm = self._product_n, self._product_m
        if observed is None:
            observed = self._no_observed
        elif observed.shape[1] != self._observed:  # the kernel indexes without bounds checks
            raise ValueError(f"observed has {observed.shape[1]} signals, the LQRs observe {self._observed}")
        _deviations(setpoints, measurements, observed, self._y0, self._dy, self._dr)
        matmul(self._Nx, dr, pn[1])
        matmul(self._Nu, dr, pm[0])
        if self._static:
            matmul(self._gain, dy, pn[0])
        else:
            matmul(self._C, x, self._product_p)
            _innovation(self._dy, self._product_p, self._innovation)
            matmul(self._gain, innovation, pn[0])
        _estimate(self._static, self._x, pn[0], pn[1], self._estimate, self._dx)
        # Negated by numpy, not in the kernel: compiled, ``c + (-p)`` may become ``c - p``,
        # which keeps a nan's sign where numpy's negation flips it.
        matmul(self._Kx, dx, pm[1])
        np.negative(pm[1], pm[1])
        if self._integrating:
            matmul(self._Kz, z, pm[2])
            np.negative(pm[2], pm[2])
        _command(self._integrating, self._static, setpoints, measurements, self._u0, pm[0], pm[1], pm[2],
                 self._low, self._high, self._dt, self._z, self._u_sat, self._du, self.signals)
        if not self._static:
            matmul(self._A, estimate, pn[2])
            matmul(self._B, du, pn[3])
            _advance(pn[2], pn[3], self._x)
        return self._u_sat


# -- the step between the products, lane by lane ----------------------------------------
# Compiled kernels (``ecpid.compiled``): the element-by-element operations of numpy's
# array form, in the same order, so the same numbers bit for bit (tests/controllers/test_lqr_mutants.py).


@kernel
def _deviations(setpoints, measurements, observed, y0, dy, dr):
    """The outputs' deviations ``dy`` from ``y0`` (the driven loops' measurements, then the
    ``observed`` signals) and the setpoints' ``dr``."""
    lanes, m = setpoints.shape
    for j in range(lanes):
        for i in range(m):
            dy[j, i] = measurements[j, i] - y0[j, i]
            dr[j, i] = setpoints[j, i] - y0[j, i]
        for i in range(observed.shape[1]):
            dy[j, m + i] = observed[j, i] - y0[j, m + i]


@kernel
def _innovation(dy, predicted, innovation):
    """The Kalman filter's innovation ``dy - C x`` (``predicted``: ``(lanes, p, 1)``)."""
    for j in range(dy.shape[0]):
        for i in range(dy.shape[1]):
            innovation[j, i] = dy[j, i] - predicted[j, i, 0]


@kernel
def _estimate(static, x, correction, target, estimate, dx):
    """The state estimate (``correction`` itself where ``static``, else ``x`` plus it)
    and its deviation ``dx`` from the setpoint's steady state ``target``."""
    for j in range(estimate.shape[0]):
        for i in range(estimate.shape[1]):
            value = correction[j, i, 0] if static else x[j, i] + correction[j, i, 0]
            estimate[j, i] = value
            dx[j, i] = value - target[j, i, 0]


@kernel
def _command(integrating, static, setpoints, measurements, u0, steady, feedback, integral, low, high, dt, z, u_sat,
             du, signals):
    """The command ``u = u0 + u_r - K_x dx - K_z z`` (``steady`` is u_r; ``feedback`` and
    ``integral`` hold ``-K_x dx`` and ``-K_z z``, 0.0 where nothing integrates), saturated to
    ``[low, high]``; the integrals advanced where the loop is not saturated; ``du = u_sat
    - u0`` for the filter (unless ``static``); the signals: per loop its feedback and
    integral terms."""
    for j in range(u_sat.shape[0]):
        for i in range(u_sat.shape[1]):
            f = feedback[j, i, 0]
            g = integral[j, i, 0]
            command = u0[j, i] + steady[j, i, 0]
            command = command + f
            command = command + g
            saturated = command > high[j, i] or command < low[j, i]
            limited = minimum(maximum(command, low[j, i]), high[j, i])
            u_sat[j, i] = limited
            if integrating:  # the integrals stop while their loop is saturated
                step = setpoints[j, i] - measurements[j, i]
                step = dt[j, 0] * step
                if saturated:
                    step = 0.0
                z[j, i] = z[j, i] + step
            if not static:
                du[j, i] = limited - u0[j, i]
            signals[j, 2 * i] = f
            signals[j, 2 * i + 1] = g


@kernel
def _advance(free, forced, x):
    """The next state estimate ``x = A estimate + B du`` from the two products."""
    for j in range(x.shape[0]):
        for i in range(x.shape[1]):
            x[j, i] = free[j, i, 0] + forced[j, i, 0]
