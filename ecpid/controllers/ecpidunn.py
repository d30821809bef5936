"""EC-PIDUNN: PID gains modulated by an untrained neural network (paper Sec. 3, Algorithm 1).

Design notes and definitions: ``docs/design.md`` (section ``ecpid.controllers.ecpidunn``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from ecpid.checks import check_finite, check_limits, check_positive
from ecpid.compiled import inline, kernel
from ecpid.controllers.base import Bank, Controller, maximum, minimum
from ecpid.controllers.networks import (ACTIVATIONS, DenseStack, ZeroStateLSTMStack, check_weights,
                                        init_dense, init_lstm)

MODES = ("paper", "reference")
NETWORKS = ("mlp", "lstm")
#: The network each mode uses when ``network=None``.
DEFAULT_NETWORK = {"paper": "mlp", "reference": "lstm"}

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

        #: The network's weights (Keras layout, read-only): untrained, they never change.
        self.weights = (_views(_drawn_weights(network, self.hidden, self.seed)) if weights is None
                        else _read_only(check_weights(weights, network, 6, self.hidden)))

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
        self._bank = None  # this controller's own update: a bank of one, made on first use

    def reset(self) -> None:
        if self._bank is not None:
            self._bank.reset()

    def update(self, setpoint: float, measurement: float) -> float:
        """Advance one control period and return the control signal u."""
        if self._bank is None:  # the law of ``controllers.base``: a bank of one
            self._bank = ECPIDUNNBank([self])
            self.signals = self._bank.signals[0]
        self._setpoint[0] = setpoint
        self._measurement[0] = measurement
        with np.errstate(over="ignore", invalid="ignore"):  # huge inputs: nan is the outcome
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


def _draw_weights(network: str, hidden: tuple[int, ...], seed: int) -> tuple:
    """The initial weights of a ``network`` ("mlp" or "lstm") of layer sizes ``hidden`` on
    the 6 inputs, drawn from ``numpy.random.default_rng(seed)``, read-only."""
    init = init_dense if network == "mlp" else init_lstm
    return _read_only(check_weights(init(np.random.default_rng(seed), 6, hidden), network, 6, hidden))


#: :func:`_draw_weights` drawn once per process: a study's worker builds the same seeds'
#: controllers trial after trial, and a draw (an LSTM's QR decompositions) cost 3.7 ms of
#: a three-run chunk's 12 ms of set-up. Controllers get views (:func:`_views`).
_drawn_weights = functools.lru_cache(maxsize=64)(_draw_weights)


def _read_only(weights: list[tuple]) -> tuple:
    """``weights``' layers as a tuple, every array made read-only."""
    for layer in weights:
        for array in layer:
            array.flags.writeable = False
    return tuple(weights)


def _views(weights: tuple) -> tuple:
    """Views of ``weights``' read-only arrays: numpy refuses to make a view of a read-only
    array writeable, so no controller can change the weights the next one is given."""
    return tuple(tuple(array.view() for array in layer) for layer in weights)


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


# The law per lane, after the network, as compiled kernels (``ecpid.compiled``): the
# arithmetic of Algorithm 1 and of the authors' code in scalar form, operation for
# operation; ``maximum``/``minimum`` are np.maximum/np.minimum (nan propagates).
#: Columns of a bank's parameter matrix, per lane.
(_KP0, _KI0, _KD0, _DT, _INV_DT, _INV_TAU, _TAU_OVER_DT, _DT_OVER_TAU, _LOW, _HIGH, _CLAMPED,
 _GAIN_LOW, _GAIN_HIGH) = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 14)
#: Columns of a bank's state matrix (paper mode), per lane.
_U_PREV, _E_PREV, _INTEGRAL, _DIVERGED_FLAG = range(4)


@inline
def _gains(j: int, rho: np.ndarray, factor: float, P: np.ndarray, signals: np.ndarray) -> tuple[float, float, float]:
    """``K = K0 + rho * factor`` of lane j, clamped to its gain limits if it has them."""
    kp = rho[j, 0] * factor + P[j, _KP0]
    ki = rho[j, 1] * factor + P[j, _KI0]
    kd = rho[j, 2] * factor + P[j, _KD0]
    if P[j, _CLAMPED] != 0.0:
        kp = minimum(maximum(kp, P[j, _GAIN_LOW]), P[j, _GAIN_HIGH])
        ki = minimum(maximum(ki, P[j, _GAIN_LOW + 1]), P[j, _GAIN_HIGH + 1])
        kd = minimum(maximum(kd, P[j, _GAIN_LOW + 2]), P[j, _GAIN_HIGH + 2])
    signals[j, 3] = kp
    signals[j, 4] = ki
    signals[j, 5] = kd
    signals[j, 6] = rho[j, 0]
    signals[j, 7] = rho[j, 1]
    signals[j, 8] = rho[j, 2]
    return kp, ki, kd


@kernel
def network_inputs(setpoints: np.ndarray, measurements: np.ndarray, S: np.ndarray, paper: bool, e: np.ndarray,
                   x: np.ndarray) -> None:
    """Each lane's error ``e = setpoint - measurement`` and its network's inputs ``x``:
    ``e`` first; in paper mode then ``u_prev`` and ``d_eps = e - u_prev``."""
    for j in range(e.shape[0]):
        ej = setpoints[j] - measurements[j]
        e[j] = ej
        x[j, 0] = ej
        if paper:
            u_prev = S[j, _U_PREV]
            x[j, 1] = u_prev
            x[j, 2] = ej - u_prev


@kernel
def reference_law(e: np.ndarray, rho: np.ndarray, P: np.ndarray, u: np.ndarray, signals: np.ndarray) -> None:
    """The authors' law per lane: ``K = K0 + rho e``, ``u = Kp e + Ki e dt/tau + Kd tau/dt
    e``, saturated to the lane's limits."""
    for j in range(e.shape[0]):
        ej = e[j]
        kp, ki, kd = _gains(j, rho, ej, P, signals)
        p = kp * ej
        i = ki * ej * P[j, _DT_OVER_TAU]
        d = kd * P[j, _TAU_OVER_DT] * ej
        uj = p + i + d
        if uj > P[j, _HIGH] or uj < P[j, _LOW]:
            uj = minimum(maximum(uj, P[j, _LOW]), P[j, _HIGH])
        u[j] = uj
        signals[j, 0] = p
        signals[j, 1] = i
        signals[j, 2] = d


@kernel
def paper_law(e: np.ndarray, x: np.ndarray, rho: np.ndarray, P: np.ndarray, S: np.ndarray, u: np.ndarray,
              signals: np.ndarray) -> None:
    """Algorithm 1 per lane after its network (``x`` holds this step's inputs): the gains,
    the command with the optional limits' anti-windup, the state for the next step; a
    lane whose rho or u is non-finite stays diverged (nan, state kept)."""
    for j in range(e.shape[0]):
        live = S[j, _DIVERGED_FLAG] == 0.0
        if live:
            x[j, 3] = rho[j, 0]  # fed back as the next step's input
            x[j, 4] = rho[j, 1]
            x[j, 5] = rho[j, 2]
        ej = e[j]
        kp, ki, kd = _gains(j, rho, x[j, 2] * P[j, _INV_DT], P, signals)
        ki_tau = ki * P[j, _INV_TAU]
        held_integral = S[j, _INTEGRAL]
        integral = held_integral + ej * P[j, _DT]
        p = kp * ej
        i = ki_tau * integral
        d = kd * P[j, _TAU_OVER_DT] * (ej - S[j, _E_PREV])
        uj = p + i + d
        high, low = P[j, _HIGH], P[j, _LOW]
        above, below = uj > high, uj < low
        if above or below:
            # Anti-windup: if this step's integration pushes u beyond a limit, take only
            # the fraction of it that brings u to the limit (none if u was beyond already).
            held = p + ki_tau * held_integral + d
            if (above and uj > held) or (below and uj < held):
                limit = high if above else low
                fraction = (limit - held) / (uj - held)
                fraction = fraction if fraction > 0.0 else 0.0  # max(0, f), nan -> 0
                integral = held_integral + fraction * ej * P[j, _DT]
                i = ki_tau * integral
            uj = minimum(maximum(p + i + d, low), high)
        signals[j, 0] = p
        signals[j, 1] = i
        signals[j, 2] = d
        if not live:  # a diverged lane gives nan and keeps its state
            u[j] = math.nan
            for k in range(9):
                signals[j, k] = math.nan
            continue
        S[j, _INTEGRAL] = integral
        S[j, _U_PREV] = uj
        S[j, _E_PREV] = ej
        u[j] = uj
        if not (math.isfinite(uj) and math.isfinite(rho[j, 0]) and math.isfinite(rho[j, 1])
                and math.isfinite(rho[j, 2])):
            S[j, _DIVERGED_FLAG] = 1.0


class ECPIDUNNBank(Bank):
    """The EC-PIDUNN law for many controllers of one ``bank_group`` at once, each lane
    with its own gains, tau, rho0, weights and limits (``ECPIDUNN.update`` is a bank of
    one, so a lane's numbers are those of its controller alone): the networks' forward
    pass one compiled kernel call, the law another, per step.

    Paper mode (Algorithm 1), per lane: ``d_eps = e - u_prev``; rho = network([e,
    u_prev, d_eps, rho_prev]); ``K = K0 + rho d_eps/dt``; ``u = Kp e + Ki/tau I + Kd
    tau/dt (e - e_prev)``, ``I += e dt`` with the optional limits' anti-windup; a lane
    whose rho or u is non-finite stays diverged (nan). Reference mode:
    rho = LSTM([e, 0, 0, rho0]); ``K = K0 + rho e``; ``u = Kp e + Ki e dt/tau + Kd tau/dt e``.
    """

    signal_names = ECPIDUNN.signal_names

    def __init__(self, controllers):
        super().__init__(len(controllers))
        first = controllers[0]
        if any(c.bank_group != first.bank_group for c in controllers):
            raise ValueError("an ECPIDUNN bank takes controllers of one bank_group (mode, network, hidden)")
        n = self.n
        P = np.zeros((n, 17))
        for j, c in enumerate(controllers):
            P[j, :_CLAMPED] = (c.kp, c.ki, c.kd, c.dt, 1.0 / c.dt, 1.0 / c.tau, c.tau / c.dt, c.dt / c.tau,
                               c.limits[0], c.limits[1])
            if c.gain_limits is not None:
                P[j, _CLAMPED] = 1.0
                P[j, _GAIN_LOW:_GAIN_LOW + 3] = [pair[0] for pair in c.gain_limits]
                P[j, _GAIN_HIGH:_GAIN_HIGH + 3] = [pair[1] for pair in c.gain_limits]
        self._P = P
        self._rho0 = np.array([c.rho0 for c in controllers])
        self._reference = first.mode == "reference"
        if self._reference:
            # The input [e, 0, 0, rho0] is affine in e: fold rho0 into the first bias.
            folded = []
            for c in controllers:
                kernel_, recurrent, bias = c.weights[0]
                folded.append([(kernel_[:1], recurrent, bias + np.asarray(c.rho0) @ kernel_[3:6]), *c.weights[1:]])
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
        self._inputs = self._x[:, 0, :]  # (lanes, inputs): the one time step the networks see
        self._S = np.zeros((n, 4))  # u_prev, e_prev, integral, diverged (paper mode)
        self._e = np.zeros(n)
        self._u = np.zeros(n)
        self.reset()

    def reset(self) -> None:
        self._S[:] = 0.0
        if not self._reference:
            self._x[:, 0, :3] = 0.0
            self._x[:, 0, 3:6] = self._rho0
        self.signals[:] = 0.0

    def update(self, setpoints, measurements, observed=None):
        # Huge inputs make nan, the outcome; interpreted, the kernels' numpy then warns of the
        # overflow unless the caller ignores floating-point warnings, as the loop and
        # ECPIDUNN.update do (3.7 us a step each time, the most of a small batch's bank).
        e, x = self._e, self._inputs
        network_inputs(setpoints, measurements, self._S, not self._reference, e, x)
        if self._reference:
            reference_law(e, self._net.forward(), self._P, self._u, self.signals)
        else:
            paper_law(e, x, self._net.forward(), self._P, self._S, self._u, self.signals)
        return self._u
