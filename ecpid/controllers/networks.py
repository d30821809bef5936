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

from ecpid.compiled import kernel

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


def _augmented(lanes: int, n: int) -> np.ndarray:
    """A zero ``(lanes, 1, n + 1)`` buffer whose last entry is the constant 1 that
    multiplies the bias row."""
    x = np.zeros((lanes, 1, n + 1))
    x[:, :, n] = 1.0
    return x


#: Output activations as the kernels number them.
ACTIVATION_CODES = {name: code for code, name in enumerate(ACTIVATIONS)}


# The output layers' activations are the scalar functions the networks were first written
# with: ``math.tanh`` (the C library's; numpy's own tanh differs from it in the last bit
# for about one input in five) and ReLU as ``0 if x <= 0 else x`` (nan propagates, -0.0
# becomes 0.0). Compiled kernels (``ecpid.compiled``): one call per layer, not per lane.

@kernel
def dense_output(z: np.ndarray, code: int, out: np.ndarray) -> None:
    """The last dense layer's activation ``ACTIVATIONS[code]`` of ``z`` (lanes, 1, 3) into
    ``out`` (lanes, 3)."""
    for j in range(z.shape[0]):
        for k in range(3):
            a = z[j, 0, k]
            if code == 0:  # relu
                a = 0.0 if a <= 0.0 else a
            elif code == 2:  # tanh
                a = math.tanh(a)
            elif code == 3:  # sigmoid, through tanh
                a = 0.5 + 0.5 * math.tanh(0.5 * a)
            out[j, k] = a


@kernel
def lstm_output(z: np.ndarray, out: np.ndarray) -> None:
    """The last zero-state LSTM layer's h from ``z`` (lanes, 1, 9: z_i/2, z_o/2, z_c/4)
    into ``out`` (lanes, 3): ``(1 + tanh(z_i/2)) (1 + tanh(z_o/2)) relu(z_c/4)``."""
    for j in range(z.shape[0]):
        for k in range(3):
            c = z[j, 0, 6 + k]
            c = 0.0 if c <= 0.0 else c
            out[j, k] = (math.tanh(z[j, 0, k]) + 1.0) * (math.tanh(z[j, 0, 3 + k]) + 1.0) * c


class _Network:
    """Hidden layers as stacked matrix products on preallocated buffers, one network per
    lane (``lanes`` networks of one shape, each with its own weights)."""

    def __init__(self, inputs: np.ndarray):
        if inputs.dtype != np.float64 or inputs.ndim != 3 or inputs.shape[1] != 1 \
                or not np.all(inputs[:, 0, -1] == 1.0):
            raise ValueError("inputs must be a (lanes, 1, n + 1) float64 buffer ending with the constant 1")
        self.inputs = inputs
        self.lanes = inputs.shape[0]

    def _output_layer(self, source: np.ndarray, matrix: np.ndarray, units: int) -> None:
        if units != 3:
            raise ValueError(f"the last layer must have 3 units, got {units}")
        self._last = (source, matrix, np.zeros((self.lanes, 1, matrix.shape[2])))
        self.outputs = np.zeros((self.lanes, 3))


def _stacked(rows: list[np.ndarray]) -> np.ndarray:
    """Per-lane matrices (each ``(n_in + 1, units)``: kernel over bias) as one array."""
    return np.ascontiguousarray(np.stack(rows))


# np.maximum in the hidden layers: it propagates nan, as the output layers' ReLU does.

class DenseStack(_Network):
    """Dense layers with ReLU hidden activations and a chosen output activation, one
    network per lane. ``weights[j]`` is lane j's, as from :func:`init_dense`; ``inputs``
    is ``(lanes, 1, n_in + 1)``, its last entry 1. ``forward()`` fills and returns
    ``outputs`` (``(lanes, 3)``)."""

    def __init__(self, weights: Sequence, *, activation: str, inputs: np.ndarray):
        super().__init__(inputs)
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        self.activation = activation
        self._code = ACTIVATION_CODES[activation]
        self._hidden = []
        source = inputs
        layers = len(weights[0])
        for k in range(layers - 1):
            matrix = _stacked([np.vstack(lane[k]) for lane in weights])
            buffer = _augmented(self.lanes, matrix.shape[2])
            hidden = buffer[:, :, :-1]
            self._hidden.append((source, matrix, hidden))
            source = buffer
        matrix = _stacked([np.vstack(lane[-1]) for lane in weights])
        self._output_layer(source, matrix, matrix.shape[2])

    def forward(self) -> np.ndarray:
        """Evaluate every lane's network on ``inputs``; return ``outputs``."""
        matmul, maximum = np.matmul, np.maximum
        for source, matrix, hidden in self._hidden:
            matmul(source, matrix, hidden)
            maximum(hidden, 0.0, out=hidden)
        source, matrix, z = self._last
        matmul(source, matrix, z)
        dense_output(z, self._code, self.outputs)
        return self.outputs


class ZeroStateLSTMStack(_Network):
    """Keras LSTM layers (activation ReLU, recurrent activation sigmoid) fed one time step
    from zero initial state, so each call is a fixed function of its input; one network
    per lane.

    With h0 = c0 = 0 the recurrent kernel and forget gate drop out and, as c >= 0,
    ``h = sigmoid(z_i) * sigmoid(z_o) * relu(z_c)``, z = x @ kernel + bias. Each sigmoid is
    computed as (1 + tanh(z/2)) / 2, so one tanh call serves both gates; the halvings and
    the factor 1/4 are folded into the weights (powers of two: exact). ``forward()``
    fills and returns ``outputs`` (``(lanes, 3)``, the last layer's h).
    """

    def __init__(self, weights: Sequence, *, inputs: np.ndarray):
        super().__init__(inputs)
        self._hidden = []
        source = inputs
        carry = 1.0  # factor the previous layer's output is left scaled by
        layers = len(weights[0])
        for k in range(layers):
            last = k == layers - 1
            matrices = []
            for lane in weights:
                kernel, _recurrent, bias = lane[k]
                units = kernel.shape[1] // 4
                gate_i, gate_c, gate_o = (slice(g * units, (g + 1) * units) for g in (0, 2, 3))
                rows = np.vstack([kernel / carry, bias])
                # Columns z_i/2, z_o/2, z_c: a hidden layer then yields 4 h (undone by the
                # next layer's kernel / 4); the last one scales z_c by 1/4 (relu is
                # positively homogeneous) and so yields h itself.
                matrices.append(np.hstack([0.5 * rows[:, gate_i], 0.5 * rows[:, gate_o],
                                           (0.25 if last else 1.0) * rows[:, gate_c]]))
            matrix = _stacked(matrices)
            units = matrix.shape[2] // 3
            carry = 4.0
            if last:
                self._output_layer(source, matrix, units)
                break
            z = np.zeros((self.lanes, 1, 3 * units))
            buffer = _augmented(self.lanes, units)
            self._hidden.append((source, matrix, z, z[:, :, :2 * units], z[:, :, :units],
                                 z[:, :, units:2 * units], z[:, :, 2 * units:], buffer[:, :, :-1]))
            source = buffer

    def forward(self) -> np.ndarray:
        """Evaluate every lane's network on ``inputs``; return ``outputs``."""
        matmul, multiply = np.matmul, np.multiply
        for source, matrix, z, gates, gate_in, gate_out, cell, hidden in self._hidden:
            matmul(source, matrix, z)
            np.tanh(gates, gates)
            np.add(gates, 1.0, gates)             # 2 sigmoid(z) for the i and o gates
            multiply(gate_in, gate_out, gate_in)
            np.maximum(cell, 0.0, out=cell)
            multiply(gate_in, cell, hidden)        # 4 h
        source, matrix, z = self._last
        matmul(source, matrix, z)
        lstm_output(z, self.outputs)
        return self.outputs
