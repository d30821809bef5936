"""The untrained networks of EC-PIDUNN: Keras-style initial weights, allocation-free forward passes.

Weights use the Keras layout: a dense layer is ``(kernel (n_in, units), bias (units,))``, an
LSTM layer ``(kernel (n_in, 4 units), recurrent_kernel (units, 4 units), bias (4 units,))``
with gates in the order i, f, c, o.

A network reads a preallocated float64 input buffer whose last entry is 1 (it carries the
bias through the matrix product) and writes its 3 outputs into a preallocated array. The
constructor folds constants into the weight matrices once; ``forward`` is then one
compiled kernel call for every lane (no array is allocated).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ecpid.compiled import kernel_with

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


#: Output activations as the kernel numbers them.
ACTIVATION_CODES = {name: code for code, name in enumerate(ACTIVATIONS)}


# One kernel evaluates a whole stack for every lane: each layer's products summed in row
# order, from the first (the bias row last, times the constant 1), one rounding per
# product and per sum, so the numbers are the same however the lanes are batched,
# interpreted or compiled, and on every CPU (BLAS's products, which this replaces, are
# dispatched per CPU and sum in their kernels' orders). Activations are the scalar
# functions the networks were first written with: ``math.tanh`` (the C library's; numpy's
# own differs from it in the last bit for about one input in five) and ReLU as
# ``0 if x <= 0 else x`` (nan propagates, -0.0 becomes 0.0).

def _libm_tanh(values: np.ndarray) -> np.ndarray:
    """``math.tanh`` of every entry of ``values``, as an array of its shape."""
    return np.fromiter(map(math.tanh, values.ravel().tolist()), np.float64, values.size).reshape(values.shape)


def _forward_arrays(inputs, weights, layers, lstm, code, a, z, t, out):
    """:func:`stack_forward` as whole-array numpy over the lanes (its interpreted twin):
    the same operations element by element, in the same order (``add.accumulate`` sums
    the products row after row)."""
    lanes, _, n = inputs.shape
    a[:, :n] = inputs[:, 0, :]
    count = len(layers)
    for layer in range(count):
        rows, cols, offset = (int(v) for v in layers[layer])
        products = t[:, :rows * cols].reshape(lanes, rows, cols)
        np.multiply(a[:, :rows, None], weights[:, offset:offset + rows * cols].reshape(lanes, rows, cols), products)
        np.add.accumulate(products, axis=1, out=products)
        zl = z[:, :cols]
        zl[...] = products[:, -1, :]
        last = layer == count - 1
        if lstm:
            width = cols // 3
            gates, cell = zl[:, :2 * width], zl[:, 2 * width:]
            gates[...] = _libm_tanh(gates)
            np.add(gates, 1.0, gates)
            np.multiply(gates[:, :width], gates[:, width:], gates[:, :width])
            np.copyto(cell, 0.0, where=cell <= 0.0)
            np.multiply(gates[:, :width], cell, out if last else a[:, :width])
        else:
            width = cols
            target = out if last else a[:, :cols]
            if last and code == 2:  # tanh
                target[...] = _libm_tanh(zl)
            elif last and code == 3:  # sigmoid, through tanh
                target[...] = 0.5 + 0.5 * _libm_tanh(0.5 * zl)
            else:
                target[...] = zl
                if not last or code == 0:  # relu
                    np.copyto(target, 0.0, where=target <= 0.0)
        if not last:
            a[:, width] = 1.0


@kernel_with(_forward_arrays)
def stack_forward(inputs, weights, layers, lstm, code, a, z, t, out):
    """Every lane's network on ``inputs`` ((lanes, 1, n), last entry 1) into ``out``
    (lanes, 3). Lane j's layer k is the matrix ``weights[j, o:o + r c]`` (r rows, kernel
    over bias, c columns; ``layers[k] = (r, c, o)``); ``a`` and ``z`` are (lanes, widest
    layer + 1) buffers, ``t`` one of (lanes, largest r c) for the twin. Dense (``lstm``
    false): ReLU hidden layers, the output activation ``ACTIVATIONS[code]``. LSTM: the
    columns are z_i/2, z_o/2, z_c, ``h = (1 + tanh(z_i/2)) (1 + tanh(z_o/2)) relu(z_c)``.

    Two shortcuts give the same numbers as doing it all (the weights are finite): a row
    whose input is exactly 0 adds products 0 w = +-0.0, which change a sum only in its
    zero's sign, so it is skipped where the activation does not see that sign (ReLU,
    sigmoid and LSTM layers: ReLU makes -0.0 +0.0, tanh(+-0) + 1 = 1); and an LSTM cell
    with ``z_c <= 0`` and gates not nan has ``h = 0.0`` without its two tanh."""
    lanes, _, n = inputs.shape
    count = layers.shape[0]
    for j in range(lanes):
        aj, zj, wj = a[j], z[j], weights[j]
        for i in range(n):
            aj[i] = inputs[j, 0, i]
        for layer in range(count):
            rows, cols, offset = layers[layer, 0], layers[layer, 1], layers[layer, 2]
            last = layer == count - 1
            signed = last and not lstm and (code == 1 or code == 2)  # linear, tanh: a zero's sign shows
            # Each row through a slice indexed by the loop's own counter: compiled, the loop
            # over the columns (independent sums, each in row order) then vectorises, where
            # wj[offset + k] kept it scalar (measured: a 10-lane forward 10.7 -> 7.2 us).
            x = aj[0]
            w = wj[offset:offset + cols]
            for k in range(cols):
                zj[k] = x * w[k]
            for i in range(1, rows):
                x = aj[i]
                if x == 0.0 and not signed:
                    continue
                base = offset + i * cols
                w = wj[base:base + cols]
                for k in range(cols):
                    zj[k] = zj[k] + x * w[k]
            if lstm:
                width = cols // 3
                for k in range(width):
                    c = zj[2 * width + k]
                    gate_i, gate_o = zj[k], zj[width + k]
                    if c <= 0.0 and gate_i == gate_i and gate_o == gate_o:  # relu(z_c) = 0, gates not nan
                        h = 0.0
                    else:  # z_c > 0 or nan, or a gate nan: then h is that nan (times any c)
                        h = (math.tanh(gate_i) + 1.0) * (math.tanh(gate_o) + 1.0) * c
                    if last:
                        out[j, k] = h
                    else:
                        aj[k] = h
            else:
                width = cols
                for k in range(cols):
                    v = zj[k]
                    if not last or code == 0:  # relu
                        v = 0.0 if v <= 0.0 else v
                    elif code == 2:  # tanh
                        v = math.tanh(v)
                    elif code == 3:  # sigmoid, through tanh
                        v = 0.5 + 0.5 * math.tanh(0.5 * v)
                    if last:
                        out[j, k] = v
                    else:
                        aj[k] = v
            if not last:
                aj[width] = 1.0


class _Network:
    """Layers as per-lane matrices in one buffer, ``lanes`` networks of one shape, each
    with its own weights, evaluated by :func:`stack_forward`."""

    _lstm = False
    _code = 0

    def __init__(self, inputs: np.ndarray):
        if inputs.dtype != np.float64 or inputs.ndim != 3 or inputs.shape[1] != 1 \
                or not np.all(inputs[:, 0, -1] == 1.0):
            raise ValueError("inputs must be a (lanes, 1, n + 1) float64 buffer ending with the constant 1")
        self.inputs = inputs
        self.lanes = inputs.shape[0]

    def _pack(self, layers: list[list[np.ndarray]], units: int) -> None:
        """Keep ``layers[k][j]`` (lane j's layer-k matrix) in one buffer; the last layer gives
        ``units`` outputs, which must be 3."""
        if units != 3:
            raise ValueError(f"the last layer must have 3 units, got {units}")
        shapes = [matrices[0].shape for matrices in layers]
        offsets = np.cumsum([0] + [r * c for r, c in shapes])
        self._weights = np.ascontiguousarray(np.hstack([np.stack([m.ravel() for m in matrices])
                                                         for matrices in layers]))
        if not np.all(np.isfinite(self._weights)):
            raise ValueError("weights must be finite")  # the kernel's shortcuts rely on it
        self._layers = np.array([(r, c, o) for (r, c), o in zip(shapes, offsets)], dtype=np.int64)
        width = max(max(r, c) for r, c in shapes) + 1
        self._a, self._z = np.zeros((self.lanes, width)), np.zeros((self.lanes, width))
        self._t = np.zeros((self.lanes, max(r * c for r, c in shapes)))
        self.outputs = np.zeros((self.lanes, 3))

    def forward(self) -> np.ndarray:
        """Evaluate every lane's network on ``inputs``; return ``outputs``."""
        stack_forward(self.inputs, self._weights, self._layers, self._lstm, self._code,
                      self._a, self._z, self._t, self.outputs)
        return self.outputs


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
        layers = [[np.vstack(lane[k]) for lane in weights] for k in range(len(weights[0]))]
        self._pack(layers, layers[-1][0].shape[1])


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

    _lstm = True

    def __init__(self, weights: Sequence, *, inputs: np.ndarray):
        super().__init__(inputs)
        layers = []
        carry = 1.0  # factor the previous layer's output is left scaled by
        count = len(weights[0])
        for k in range(count):
            last = k == count - 1
            matrices = []
            for lane in weights:
                kernel_, _recurrent, bias = lane[k]
                units = kernel_.shape[1] // 4
                gate_i, gate_c, gate_o = (slice(g * units, (g + 1) * units) for g in (0, 2, 3))
                rows = np.vstack([kernel_ / carry, bias])
                # Columns z_i/2, z_o/2, z_c: a hidden layer then yields 4 h (undone by the
                # next layer's kernel / 4); the last one scales z_c by 1/4 (relu is
                # positively homogeneous) and so yields h itself.
                matrices.append(np.hstack([0.5 * rows[:, gate_i], 0.5 * rows[:, gate_o],
                                           (0.25 if last else 1.0) * rows[:, gate_c]]))
            layers.append(matrices)
            carry = 4.0
        self._pack(layers, layers[-1][0].shape[1] // 3)
