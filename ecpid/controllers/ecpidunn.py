"""EC-PIDUNN: PID gains modulated by an untrained neural network (paper Sec. 3, Algorithm 1).

Design notes and definitions: ``docs/design.md`` (section ``ecpid.controllers.ecpidunn``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ecpid.checks import check_finite, check_limits, check_positive
from ecpid.controllers.base import Controller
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

        self._reference = mode == "reference"
        # Per-step constants, read in one go.
        self._constants = (self.kp, self.ki, self.kd, self.dt, 1.0 / self.dt, 1.0 / self.tau,
                           self.tau / self.dt, self.dt / self.tau)
        self._build_network()
        self._update_limits()
        self.reset()

    def _build_network(self) -> None:
        if self.mode == "reference":
            # The input [e, 0, 0, rho0] is affine in e: fold rho0 into the first bias.
            kernel, recurrent, bias = self.weights[0]
            folded = (kernel[:1], recurrent, bias + np.asarray(self.rho0) @ kernel[3:6])
            self._x = np.array([0.0, 1.0])  # [e, 1]
            self._net = ZeroStateLSTMStack([folded, *self.weights[1:]], inputs=self._x)
        else:
            self._x = np.zeros(7)  # [e, u_prev, d_eps, rho_p, rho_i, rho_d, 1]
            self._x[6] = 1.0
            if self.network == "mlp":
                self._net = DenseStack(self.weights, activation=self.output_activation,
                                       inputs=self._x)
            else:
                self._net = ZeroStateLSTMStack(self.weights, inputs=self._x)
        self._forward = self._net.forward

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
        self._low, self._high = low, high

    def reset(self) -> None:
        self._u_prev = 0.0
        self._e_prev = 0.0
        self._integral = 0.0
        self._diverged = False
        self._large = False
        if self.mode == "paper":
            self._x[:3] = 0.0
            self._x[3:6] = self.rho0
        self.signals[:] = 0.0

    def update(self, setpoint: float, measurement: float) -> float:
        """Advance one control period and return the control signal u."""
        e = float(setpoint - measurement)
        x = self._x
        kp0, ki0, kd0, dt, inv_dt, inv_tau, tau_over_dt, dt_over_tau = self._constants
        if self._reference:
            x[0] = e
            if -_LARGE < e < _LARGE:
                rho_p, rho_i, rho_d = self._forward()
            else:
                rho_p, rho_i, rho_d = self._quiet_forward()
            kp = kp0 + rho_p * e
            ki = ki0 + rho_i * e
            kd = kd0 + rho_d * e
            if self._clamp_gains:
                kp, ki, kd = self._clamp(kp, ki, kd)
            p = kp * e
            i = ki * e * dt_over_tau
            d = kd * tau_over_dt * e
            u = p + i + d
            if u > self._high or u < self._low:
                u = min(max(u, self._low), self._high)
        else:
            u_prev = self._u_prev
            d_eps = e - u_prev
            x[0] = e
            x[1] = u_prev
            x[2] = d_eps
            if -_LARGE < e < _LARGE and not self._large:
                rho_p, rho_i, rho_d = self._forward()
            elif self._diverged:
                self.signals.fill(_NAN)
                return _NAN
            else:
                rho_p, rho_i, rho_d = self._quiet_forward()
            x[3] = rho_p  # fed back as the next step's input
            x[4] = rho_i
            x[5] = rho_d

            rate = d_eps * inv_dt
            kp = kp0 + rho_p * rate
            ki = ki0 + rho_i * rate
            kd = kd0 + rho_d * rate
            if self._clamp_gains:
                kp, ki, kd = self._clamp(kp, ki, kd)
            ki_tau = ki * inv_tau
            integral = self._integral + e * dt
            p = kp * e
            i = ki_tau * integral
            d = kd * tau_over_dt * (e - self._e_prev)
            u = p + i + d
            high, low = self._high, self._low
            if u > high or u < low:
                # Anti-windup: if this step's integration pushes u beyond a limit, take only
                # the fraction of it that brings u to the limit (none if u was beyond already).
                held = p + ki_tau * self._integral + d
                if (u > high and u > held) or (u < low and u < held):
                    limit = high if u > high else low
                    integral = self._integral + max(0.0, (limit - held) / (u - held)) * e * dt
                    i = ki_tau * integral
                u = min(max(p + i + d, low), high)
            self._integral = integral
            self._u_prev = u
            self._e_prev = e
            if not (-_LARGE < u < _LARGE and -_LARGE < rho_p < _LARGE
                    and -_LARGE < rho_i < _LARGE and -_LARGE < rho_d < _LARGE):
                self._large = True
                self._diverged = not all(map(math.isfinite, (u, rho_p, rho_i, rho_d)))

        signals = self.signals
        signals[0] = p
        signals[1] = i
        signals[2] = d
        signals[3] = kp
        signals[4] = ki
        signals[5] = kd
        signals[6] = rho_p
        signals[7] = rho_i
        signals[8] = rho_d
        return u

    def _quiet_forward(self) -> tuple[float, float, float]:
        with np.errstate(over="ignore", invalid="ignore"):
            return self._forward()

    def _clamp(self, kp: float, ki: float, kd: float) -> tuple[float, float, float]:
        lo_p, hi_p, lo_i, hi_i, lo_d, hi_d = self._gain_bounds
        return (min(max(kp, lo_p), hi_p), min(max(ki, lo_i), hi_i), min(max(kd, lo_d), hi_d))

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
