"""The untrained networks of EC-PIDUNN: Keras-style initial weights, allocation-free forward passes.

Weights use the Keras layout: a dense layer is ``(kernel (n_in, units), bias (units,))``, an
LSTM layer ``(kernel (n_in, 4 units), recurrent_kernel (units, 4 units), bias (4 units,))``
with gates in the order i, f, c, o.

A network reads a preallocated float64 input vector whose last entry is 1 (it carries the
bias through the matrix product) and returns its 3 outputs as Python floats. The
constructor folds constants into the weight matrices once; ``forward`` then runs a fixed
sequence of numpy calls into preallocated buffers (no array is allocated) and finishes the
3-unit output layer in plain Python floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: Output activations a dense stack accepts (hidden layers are always ReLU).
ACTIVATIONS = ("relu", "linear", "tanh", "sigmoid")


def glorot_uniform(rng: np.random.Generator, fan_in: int, fan_out: int) -> np.ndarray:
    """Keras ``GlorotUniform``: U(-l, l), l = sqrt(6 / (fan_in + fan_out)); shape (fan_in, fan_out)."""
    limit = math.sqrt(6.0 / (fan_in + fan_out))
    return rng.uniform(-limit, limit, size=(fan_in, fan_out))


def orthogonal(rng: np.random.Generator, rows: int, cols: int) -> np.ndarray:
    """Keras ``Orthogonal`` (gain 1): QR of a normal matrix, sign-corrected; shape (rows, cols)."""
    a = rng.standard_normal((max(rows, cols), min(rows, cols)))
    q, r = np.linalg.qr(a)
    q *= np.sign(np.diag(r))
    return q.T if rows < cols else q


def init_dense(rng: np.random.Generator, n_in: int, sizes: Sequence[int]) -> list[tuple]:
    """Initial dense-stack weights: glorot-uniform kernels, zero biases, drawn layer by layer."""
    weights = []
    for units in sizes:
        weights.append((glorot_uniform(rng, n_in, units), np.zeros(units)))
        n_in = units
    return weights


def init_lstm(rng: np.random.Generator, n_in: int, sizes: Sequence[int]) -> list[tuple]:
    """Initial LSTM-stack weights as Keras draws them: glorot-uniform kernel (fan_out = 4 units),
    orthogonal recurrent kernel, zero bias except 1 on the forget-gate quarter."""
    weights = []
    for units in sizes:
        kernel = glorot_uniform(rng, n_in, 4 * units)
        recurrent = orthogonal(rng, units, 4 * units)
        bias = np.zeros(4 * units)
        bias[units:2 * units] = 1.0
        weights.append((kernel, recurrent, bias))
        n_in = units
    return weights


def check_weights(weights, network: str, n_in: int, sizes: Sequence[int]) -> list[tuple]:
    """Return ``weights`` as float64 copies after checking their layout, else raise ValueError."""
    names = ("kernel", "bias") if network == "mlp" else ("kernel", "recurrent_kernel", "bias")
    try:
        layers = list(weights)
    except TypeError:
        raise ValueError(f"weights must be a sequence of per-layer {names} tuples") from None
    if len(layers) != len(sizes):
        raise ValueError(f"weights has {len(layers)} layers, hidden asks for {len(sizes)}")
    checked = []
    for k, (layer, units) in enumerate(zip(layers, sizes)):
        try:
            arrays = [np.array(a, dtype=np.float64) for a in layer]
        except (TypeError, ValueError):
            raise ValueError(f"weights[{k}] must be a tuple of numeric arrays {names}") from None
        shapes = ([(n_in, units), (units,)] if network == "mlp" else
                  [(n_in, 4 * units), (units, 4 * units), (4 * units,)])
        if len(arrays) != len(names):
            raise ValueError(f"weights[{k}] must have {len(names)} arrays {names}, got {len(arrays)}")
        for name, array, shape in zip(names, arrays, shapes):
            if array.shape != shape:
                raise ValueError(f"weights[{k}] {name} must have shape {shape}, got {array.shape}")
            if not np.all(np.isfinite(array)):
                raise ValueError(f"weights[{k}] {name} must be finite")
        checked.append(tuple(arrays))
        n_in = units
    return checked


def _augmented(n: int) -> np.ndarray:
    """A zero vector of n entries followed by the constant 1 that multiplies the bias row."""
    x = np.zeros(n + 1)
    x[n] = 1.0
    return x


class _Network:
    """Hidden layers as numpy calls on preallocated buffers, then the 3-unit output layer
    in Python floats (cheaper than numpy calls on 3 values)."""

    def __init__(self, inputs: np.ndarray):
        if inputs.dtype != np.float64 or inputs.ndim != 1 or inputs[-1] != 1.0:
            raise ValueError("inputs must be a 1-D float64 buffer ending with the constant 1")
        self.inputs = inputs

    def _output_layer(self, source: np.ndarray, matrix: np.ndarray, units: int) -> None:
        if units != 3:
            raise ValueError(f"the last layer must have 3 units, got {units}")
        self._last = (source, matrix, np.zeros(matrix.shape[1]))


# Python-float ReLU written so that nan propagates (`x if x > 0 else 0` would give 0), as
# np.maximum does; np.maximum rather than np.fmax in the hidden layers for the same reason.

class DenseStack(_Network):
    """Dense layers with ReLU hidden activations and a chosen output activation.

    ``weights`` as from :func:`init_dense`; ``inputs`` has n_in + 1 entries, the last 1.
    ``forward()`` returns the 3 outputs as Python floats.
    """

    def __init__(self, weights, *, activation: str, inputs: np.ndarray):
        super().__init__(inputs)
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        self.activation = activation
        self._hidden = []
        source = inputs
        for kernel, bias in weights[:-1]:
            buffer = _augmented(kernel.shape[1])
            hidden = buffer[:-1]
            self._hidden.append((source, np.vstack([kernel, bias]), hidden, np.zeros_like(hidden)))
            source = buffer
        kernel, bias = weights[-1]
        self._output_layer(source, np.vstack([kernel, bias]), kernel.shape[1])

    def forward(self) -> tuple[float, float, float]:
        """Evaluate the network on ``inputs``; return its 3 outputs."""
        dot = np.dot
        maximum = np.maximum
        for source, matrix, hidden, zeros in self._hidden:
            dot(source, matrix, hidden)
            maximum(hidden, zeros, out=hidden)
        source, matrix, z = self._last
        dot(source, matrix, z)
        a, b, c = z.tolist()
        activation = self.activation
        if activation == "relu":
            return (0.0 if a <= 0.0 else a, 0.0 if b <= 0.0 else b, 0.0 if c <= 0.0 else c)
        if activation == "linear":
            return (a, b, c)
        if activation == "tanh":
            return (math.tanh(a), math.tanh(b), math.tanh(c))
        return (0.5 + 0.5 * math.tanh(0.5 * a), 0.5 + 0.5 * math.tanh(0.5 * b),
                0.5 + 0.5 * math.tanh(0.5 * c))


class ZeroStateLSTMStack(_Network):
    """Keras LSTM layers (activation ReLU, recurrent activation sigmoid) fed one time step
    from zero initial state, so each call is a fixed function of its input.

    With h0 = c0 = 0 the recurrent kernel and forget gate drop out and, as c >= 0,
    ``h = sigmoid(z_i) * sigmoid(z_o) * relu(z_c)``, z = x @ kernel + bias. Each sigmoid is
    computed as (1 + tanh(z/2)) / 2, so one tanh call serves both gates; the halvings and
    the factor 1/4 are folded into the weights (powers of two: exact). ``forward()``
    returns the last layer's 3 outputs as Python floats.
    """

    def __init__(self, weights, *, inputs: np.ndarray):
        super().__init__(inputs)
        self._hidden = []
        source = inputs
        carry = 1.0  # factor the previous layer's output is left scaled by
        for k, (kernel, _recurrent, bias) in enumerate(weights):
            units = kernel.shape[1] // 4
            last = k == len(weights) - 1
            gate_i, gate_c, gate_o = (slice(g * units, (g + 1) * units) for g in (0, 2, 3))
            rows = np.vstack([kernel / carry, bias])
            # Columns z_i/2, z_o/2, z_c: a hidden layer then yields 4 h (undone by the next
            # layer's kernel / 4); the last one scales z_c by 1/4 (relu is positively
            # homogeneous) and so yields h itself.
            matrix = np.hstack([0.5 * rows[:, gate_i], 0.5 * rows[:, gate_o],
                                (0.25 if last else 1.0) * rows[:, gate_c]])
            carry = 4.0
            if last:
                self._output_layer(source, matrix, units)
                break
            z = np.zeros(3 * units)
            buffer = _augmented(units)
            self._hidden.append((source, matrix, z, z[:2 * units], np.ones(2 * units),
                                 z[:units], z[units:2 * units], z[2 * units:], np.zeros(units),
                                 buffer[:-1]))
            source = buffer

    def forward(self) -> tuple[float, float, float]:
        """Evaluate the network on ``inputs``; return its 3 outputs."""
        dot = np.dot
        multiply = np.multiply
        for source, matrix, z, gates, ones, gate_in, gate_out, cell, zeros, hidden in self._hidden:
            dot(source, matrix, z)
            np.tanh(gates, gates)
            np.add(gates, ones, gates)             # 2 sigmoid(z) for the i and o gates
            multiply(gate_in, gate_out, gate_in)
            np.maximum(cell, zeros, out=cell)
            multiply(gate_in, cell, hidden)        # 4 h
        source, matrix, z = self._last
        dot(source, matrix, z)
        i_p, i_i, i_d, o_p, o_i, o_d, c_p, c_i, c_d = z.tolist()
        tanh = math.tanh
        return ((1.0 + tanh(i_p)) * (1.0 + tanh(o_p)) * (0.0 if c_p <= 0.0 else c_p),
                (1.0 + tanh(i_i)) * (1.0 + tanh(o_i)) * (0.0 if c_i <= 0.0 else c_i),
                (1.0 + tanh(i_d)) * (1.0 + tanh(o_d)) * (0.0 if c_d <= 0.0 else c_d))
