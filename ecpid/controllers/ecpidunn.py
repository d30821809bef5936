"""EC-PIDUNN: PID gains modulated by an untrained neural network (paper Sec. 3, Algorithm 1).

Design notes and definitions: ``docs/design.md`` (section ``ecpid.controllers.ecpidunn``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ecpid.checks import check_finite, check_limits, check_positive
from ecpid.controllers.base import Bank, Controller
from ecpid.controllers.networks import (ACTIVATIONS, DenseStack, ZeroStateLSTMStack, check_weights,
                                        init_dense, init_lstm)

MODES = ("paper", "reference")
NETWORKS = ("mlp", "lstm")
#: The network each mode uses when ``network=None``.
DEFAULT_NETWORK = {"paper": "mlp", "reference": "lstm"}

# Above this magnitude network inputs may overflow inside numpy; the forward pass then runs
# with overflow warnings off (the non-finite result is the documented outcome, not a bug).
_LARGE = 1e100
_NAN = math.nan
_INF = math.inf


class ECPIDUNN(Controller):
    """EC-PIDUNN controller, ``mode`` "paper" (Algorithm 1) or "reference" (authors' code).

    Args:
        kp, ki, kd: base gains K_p0 (u per unit error), K_i0 (u per error*s), K_d0 (u per
            error/s).
        dt: control period (s).
        rho0: initial parameter vector (rho_p, rho_i, rho_d).
        tau: stabilising factor (dimensionless, > 0): divides K_i, multiplies K_d.
        mode: "paper" or "reference".
        network: "mlp" or "lstm"; None picks the mode's own (paper: "mlp", reference:
            "lstm", the only one reference accepts).
        hidden: layer sizes; the last is 3 (rho, or h in reference mode).
        seed: seed of ``numpy.random.default_rng`` drawing the weights (ignored with weights).
        weights: per-layer Keras-layout arrays instead of random ones: (kernel, bias) for
            "mlp", (kernel, recurrent_kernel, bias) for "lstm"; the input width is 6.
        output_activation: activation of the mlp's last layer: "relu" (as the authors'),
            "linear", "tanh" or "sigmoid"; the LSTM's is always "relu".
        output_limits: extension, off by default: clip u to these limits intersected with
            the actuator limits (``(-inf, inf)`` means the actuator range); in paper mode the
            integrator then stops while saturated in the direction it pushes.
        gain_limits: extension, off by default: clamp each effective gain to (low, high),
            one pair for all three or three pairs (K_p, K_i, K_d).

    Signals: p, i, d (the three terms of u), kp, ki, kd (effective gains) and rho_p,
    rho_i, rho_d (rho; in reference mode h). Attributes mirror the arguments and are
    read-only after construction.
    """

    signal_names = ("p", "i", "d", "kp", "ki", "kd", "rho_p", "rho_i", "rho_d")

    def __init__(self, kp: float, ki: float, kd: float, *, dt: float,
                 rho0: Sequence[float] = (0.1, 0.3, 0.4), tau: float = 1.0, mode: str = "paper",
                 network: str | None = None, hidden: Sequence[int] = (20, 16, 3), seed: int = 0,
                 weights: Sequence[tuple] | None = None, output_activation: str = "relu",
                 output_limits: tuple[float, float] | None = None,
                 gain_limits: Sequence | None = None):
        super().__init__(dt=check_positive("dt", dt))
        self.kp, self.ki, self.kd = (check_finite(n, g) for n, g in
                                     (("kp", kp), ("ki", ki), ("kd", kd)))
        self.rho0 = _check_vector3("rho0", rho0)
        self.tau = check_positive("tau", tau)
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        if network is None:
            network = DEFAULT_NETWORK[mode]
        if network not in NETWORKS:
            raise ValueError(f"network must be one of {NETWORKS} or None, got {network!r}")
        if mode == "reference" and network != "lstm":
            raise ValueError("network: mode 'reference' is the authors' LSTM law, it takes "
                             f"network 'lstm' (or None), got {network!r}")
        self.network = network
        if output_activation not in ACTIVATIONS:
            raise ValueError(f"output_activation must be one of {ACTIVATIONS}, "
                             f"got {output_activation!r}")
        if network == "lstm" and output_activation != "relu":
            raise ValueError("output_activation: the LSTM's activation is 'relu'; other "
                             f"output activations apply to network 'mlp', got {output_activation!r}")
        self.output_activation = output_activation
        self.hidden = _check_hidden(hidden)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.seed = int(seed)
        self.output_limits = check_limits("output_limits", output_limits)
        self.gain_limits = _check_gain_limits(gain_limits)
        self._clamp_gains = self.gain_limits is not None
        if self._clamp_gains:
            self._gain_bounds = tuple(x for pair in self.gain_limits for x in pair)

        if weights is None:
            rng = np.random.default_rng(self.seed)
            init = init_dense if network == "mlp" else init_lstm
            weights = init(rng, 6, self.hidden)
        weights = check_weights(weights, network, 6, self.hidden)
        for layer in weights:
            for array in layer:
                array.flags.writeable = False
        #: The network's weights (Keras layout, read-only): untrained, they never change.
        self.weights = tuple(weights)

        self._setpoint, self._measurement = np.zeros(1), np.zeros(1)
        self._update_limits()

    @property
    def bank_group(self) -> tuple:
        """Controllers of one group form one bank: the same law and network shape."""
        return (self.mode, self.network, self.hidden, self.output_activation)

    @classmethod
    def bank(cls, controllers) -> "ECPIDUNNBank":
        """The controllers (one ``bank_group``) as one bank, lane j computing exactly
        what ``controllers[j]`` would."""
        return ECPIDUNNBank(controllers)

    def set_actuator_limits(self, low: float, high: float) -> None:
        super().set_actuator_limits(low, high)
        self._update_limits()

    def _update_limits(self) -> None:
        low, high = -_INF, _INF
        if self.output_limits is not None:
            low = max(self.output_limits[0], self.actuator_limits[0])
            high = min(self.output_limits[1], self.actuator_limits[1])
            if not low < high:
                raise ValueError(f"output_limits {self.output_limits} do not overlap the "
                                 f"actuator limits {self.actuator_limits}")
        #: Limits u is clipped to (actuator units; infinite without ``output_limits``).
        self.limits = (low, high)
        # This controller's own update is a bank of one (``controllers.base``).
        self._bank = ECPIDUNNBank([self])
        self.signals = self._bank.signals[0]

    def reset(self) -> None:
        self._bank.reset()

    def update(self, setpoint: float, measurement: float) -> float:
        """Advance one control period and return the control signal u."""
        self._setpoint[0] = setpoint
        self._measurement[0] = measurement
        return self._bank.update(self._setpoint, self._measurement).item(0)

    def __repr__(self) -> str:
        return (f"ECPIDUNN(kp={self.kp}, ki={self.ki}, kd={self.kd}, dt={self.dt}, "
                f"rho0={self.rho0}, tau={self.tau}, mode={self.mode!r}, "
                f"network={self.network!r}, hidden={self.hidden}, seed={self.seed})")


def _check_vector3(name: str, value) -> tuple[float, float, float]:
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of 3 numbers, got {value!r}") from None
    if len(items) != 3:
        raise ValueError(f"{name} must have 3 entries, got {len(items)}")
    return tuple(check_finite(f"{name}[{k}]", v) for k, v in enumerate(items))


def _check_hidden(hidden) -> tuple[int, ...]:
    try:
        sizes = list(hidden)
    except TypeError:
        raise ValueError(f"hidden must be a sequence of layer sizes, got {hidden!r}") from None
    if not sizes or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1
                        for s in sizes):
        raise ValueError(f"hidden must be positive integer layer sizes, got {hidden!r}")
    if sizes[-1] != 3:
        raise ValueError(f"hidden: the last layer gives rho and must have 3 units, got {sizes[-1]}")
    return tuple(int(s) for s in sizes)


def _check_gain_limits(gain_limits):
    """None, or three (low, high) pairs for K_p, K_i, K_d (one pair is used for all three)."""
    if gain_limits is None:
        return None
    try:
        items = list(gain_limits)
    except TypeError:
        raise ValueError(f"gain_limits must be a (low, high) pair or three pairs, "
                         f"got {gain_limits!r}") from None
    if len(items) == 2 and not any(isinstance(v, (Sequence, np.ndarray)) for v in items):
        items = [items] * 3
    if len(items) != 3:
        raise ValueError(f"gain_limits must be a (low, high) pair or three pairs, got {gain_limits!r}")
    return tuple(check_limits(f"gain_limits[{k}]", pair) for k, pair in enumerate(items))


class ECPIDUNNBank(Bank):
    """The EC-PIDUNN law for many controllers of one ``bank_group`` at once, each lane
    with its own gains, tau, rho0, weights and limits (``ECPIDUNN.update`` is a bank of
    one, so a lane's numbers are those of its controller alone); the networks' forward
    pass is one stacked matrix product per layer.

    Paper mode (Algorithm 1), per lane: ``d_eps = e - u_prev``; rho = network([e,
    u_prev, d_eps, rho_prev]); ``K = K0 + rho d_eps/dt``; ``u = Kp e + Ki/tau I + Kd
    tau/dt (e - e_prev)``, ``I += e dt`` with the optional limits' anti-windup; a lane
    whose rho or u left (-1e100, 1e100) non-finite stays diverged (nan). Reference mode:
    rho = LSTM([e, 0, 0, rho0]); ``K = K0 + rho e``; ``u = Kp e + Ki e dt/tau + Kd tau/dt e``.
    """

    signal_names = ECPIDUNN.signal_names

    def __init__(self, controllers):
        super().__init__(len(controllers))
        first = controllers[0]
        if any(c.bank_group != first.bank_group for c in controllers):
            raise ValueError("an ECPIDUNN bank takes controllers of one bank_group (mode, network, hidden)")
        n = self.n

        def column(get):
            return np.array([get(c) for c in controllers], dtype=float)

        self._kp0, self._ki0, self._kd0 = (column(lambda c, g=g: getattr(c, g)) for g in ("kp", "ki", "kd"))
        self._dt = column(lambda c: c.dt)
        self._inv_dt = column(lambda c: 1.0 / c.dt)
        self._inv_tau = column(lambda c: 1.0 / c.tau)
        self._tau_over_dt = column(lambda c: c.tau / c.dt)
        self._dt_over_tau = column(lambda c: c.dt / c.tau)
        self._low = column(lambda c: c.limits[0])
        self._high = column(lambda c: c.limits[1])
        self._clamped_gains = np.array([c.gain_limits is not None for c in controllers])
        self._any_gain_limits = bool(self._clamped_gains.any())
        bounds = [c.gain_limits or ((-_INF, _INF),) * 3 for c in controllers]
        self._gain_low = np.array([[pair[0] for pair in b] for b in bounds])
        self._gain_high = np.array([[pair[1] for pair in b] for b in bounds])
        self._rho0 = np.array([c.rho0 for c in controllers])
        self._reference = first.mode == "reference"
        if self._reference:
            # The input [e, 0, 0, rho0] is affine in e: fold rho0 into the first bias.
            folded = []
            for c in controllers:
                kernel, recurrent, bias = c.weights[0]
                folded.append([(kernel[:1], recurrent, bias + np.asarray(c.rho0) @ kernel[3:6]), *c.weights[1:]])
            self._x = np.zeros((n, 1, 2))  # [e, 1]
            self._x[:, 0, 1] = 1.0
            self._net = ZeroStateLSTMStack(folded, inputs=self._x)
        else:
            self._x = np.zeros((n, 1, 7))  # [e, u_prev, d_eps, rho_p, rho_i, rho_d, 1]
            self._x[:, 0, 6] = 1.0
            weights = [c.weights for c in controllers]
            if first.network == "mlp":
                self._net = DenseStack(weights, activation=first.output_activation, inputs=self._x)
            else:
                self._net = ZeroStateLSTMStack(weights, inputs=self._x)
        self._u_prev, self._e_prev, self._integral = np.zeros(n), np.zeros(n), np.zeros(n)
        self._large = np.zeros(n, dtype=bool)
        self._diverged = np.zeros(n, dtype=bool)
        self._u = np.zeros(n)
        self._gains = np.zeros((n, 3))
        self.reset()

    def reset(self) -> None:
        self._u_prev[:] = 0.0
        self._e_prev[:] = 0.0
        self._integral[:] = 0.0
        self._large[:] = False
        self._diverged[:] = False
        if not self._reference:
            self._x[:, 0, :3] = 0.0
            self._x[:, 0, 3:6] = self._rho0
        self.signals[:] = 0.0

    def update(self, setpoints, measurements, observed=None):
        e = setpoints - measurements
        x = self._x[:, 0, :]
        with np.errstate(over="ignore", invalid="ignore"):  # huge inputs: nan is the outcome
            if self._reference:
                return self._reference_law(e, x)
            return self._paper_law(e, x)

    def _gains_of(self, rho: np.ndarray, factor: np.ndarray) -> np.ndarray:
        """``K = K0 + rho * factor`` per lane, clamped to a lane's gain limits if it has any."""
        gains = self._gains
        np.multiply(rho, factor[:, None], gains)
        gains[:, 0] += self._kp0
        gains[:, 1] += self._ki0
        gains[:, 2] += self._kd0
        if self._any_gain_limits:
            clamped = np.minimum(np.maximum(gains, self._gain_low), self._gain_high)
            np.copyto(gains, clamped, where=self._clamped_gains[:, None])
        return gains

    def _reference_law(self, e: np.ndarray, x: np.ndarray) -> np.ndarray:
        x[:, 0] = e
        rho = self._net.forward()
        gains = self._gains_of(rho, e)
        kp, ki, kd = gains[:, 0], gains[:, 1], gains[:, 2]
        p = kp * e
        i = ki * e * self._dt_over_tau
        d = kd * self._tau_over_dt * e
        u = self._u
        np.add(p, i, u)
        u += d
        beyond = (u > self._high) | (u < self._low)
        if beyond.any():
            np.copyto(u, np.minimum(np.maximum(u, self._low), self._high), where=beyond)
        self._record(p, i, d, gains, rho)
        return u

    def _paper_law(self, e: np.ndarray, x: np.ndarray) -> np.ndarray:
        u_prev = self._u_prev
        d_eps = e - u_prev
        x[:, 0] = e
        x[:, 1] = u_prev
        x[:, 2] = d_eps
        rho = self._net.forward()
        live = ~self._diverged
        np.copyto(x[:, 3:6], rho, where=live[:, None])  # fed back as the next step's input
        gains = self._gains_of(rho, d_eps * self._inv_dt)
        kp, ki, kd = gains[:, 0], gains[:, 1], gains[:, 2]
        ki_tau = ki * self._inv_tau
        integral = self._integral + e * self._dt
        p = kp * e
        i = ki_tau * integral
        d = kd * self._tau_over_dt * (e - self._e_prev)
        u = self._u
        np.add(p, i, u)
        u += d
        high, low = self._high, self._low
        above, below = u > high, u < low
        beyond = above | below
        if beyond.any():
            # Anti-windup: if this step's integration pushes u beyond a limit, take only
            # the fraction of it that brings u to the limit (none if u was beyond already).
            held = p + ki_tau * self._integral + d
            pushed = beyond & ((above & (u > held)) | (below & (u < held)))
            if pushed.any():
                limit = np.where(above, high, low)
                fraction = (limit - held) / (u - held)
                fraction = np.where(fraction > 0.0, fraction, 0.0)  # max(0, f), nan -> 0
                np.copyto(integral, self._integral + fraction * e * self._dt, where=pushed)
                np.copyto(i, ki_tau * integral, where=pushed)
            np.copyto(u, np.minimum(np.maximum(p + i + d, low), high), where=beyond)
        np.copyto(self._integral, integral, where=live)
        np.copyto(self._u_prev, u, where=live)
        np.copyto(self._e_prev, e, where=live)
        large = ~((-_LARGE < u) & (u < _LARGE) & np.all((-_LARGE < rho) & (rho < _LARGE), axis=1))
        newly = live & large
        if newly.any():
            self._large |= newly
            self._diverged |= newly & ~(np.isfinite(u) & np.all(np.isfinite(rho), axis=1))
        self._record(p, i, d, gains, rho)
        if not live.all():  # a diverged lane gives nan and keeps its state
            dead = ~live
            u[dead] = _NAN
            self.signals[dead] = _NAN
        return u

    def _record(self, p, i, d, gains, rho) -> None:
        signals = self.signals
        signals[:, 0] = p
        signals[:, 1] = i
        signals[:, 2] = d
        signals[:, 3:6] = gains
        signals[:, 6:9] = rho
