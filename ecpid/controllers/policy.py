"""Policies: a saved network, or any callable, acting on an environment's observation,
run as a multi-loop controller (``kind = "policy"``).

The observation is the one ``ecpid.envs`` gives an agent, built here for both: per
driven loop, in ``drives`` order, ``[setpoint, measurement, error]`` as a controller
sees them (after sensor noise and delay; an angle setpoint on the branch nearest the
measurement; ``error = setpoint - measurement``), then the ``observe``d signals, float64
(:func:`observation`, :func:`observation_names`).

A policy file is an ``.npz`` archive (``numpy.savez``, no Python objects) of this layout;
:meth:`MLP.save` writes it, :meth:`MLP.load` reads and checks it:

============================  ===========  =================================================
entry                         shape        meaning
============================  ===========  =================================================
``format``                    ()           ``"ecpid.mlp.v1"``
``loops``                     (m,)         the loops it drives, in order (strings)
``observe``                   (s,)         the signals it observes after them (strings)
``weights_0`` ... ``_L-1``    (n1, n0) ..  layer i maps n_i values to n_(i+1): n_0 = 3 m + s, n_L = m
``biases_0`` ... ``_L-1``     (n1,) ...    the layers' biases
``activation``                ()           hidden layers: ``"tanh"`` (default), ``"relu"``, ``"linear"``
``output_activation``         ()           last layer: ``"linear"`` (default) or ``"tanh"``
``obs_mean``, ``obs_std``     (n0,)        optional input scaling, ``x = (obs - mean) / std``
``action_scale``, ``_offset`` (m,)         optional output scaling, ``u = offset + scale * y``
============================  ===========  =================================================

The commands ``u`` are in the actuators' units; the loop saturates them to the loops'
limits like any controller's.
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ecpid.checks import check_positive
from ecpid.compiled import kernel
from ecpid.controllers.base import MultiLoopController
from ecpid.controllers.imports import import_module_from, is_import_path

#: The ``format`` entry of a policy file of this layout.
FORMAT = "ecpid.mlp.v1"
#: The parts of each loop in an observation, in order.
LOOP_PARTS = ("setpoint", "measurement", "error")
#: The activations a layer may have.
ACTIVATIONS = ("tanh", "relu", "linear")
_OPTIONAL = ("activation", "output_activation", "obs_mean", "obs_std", "action_scale", "action_offset")


def observation_names(loops: Sequence[str], observe: Sequence[str]) -> tuple[str, ...]:
    """The name of each entry of an observation: ``<loop>.setpoint``, ``<loop>.measurement``,
    ``<loop>.error`` per loop, then the observed signals."""
    return tuple(f"{loop}.{part}" for loop in loops for part in LOOP_PARTS) + tuple(observe)


@kernel
def observation(setpoints: np.ndarray, measurements: np.ndarray, observed: np.ndarray,
                out: np.ndarray) -> np.ndarray:
    """The observation of these loops' setpoints and measurements and the observed
    signals (float64 arrays), written into ``out`` (``3 m + s`` float64) and returned."""
    m = len(setpoints)
    for i in range(m):
        out[3 * i] = setpoints[i]
        out[3 * i + 1] = measurements[i]
        out[3 * i + 2] = setpoints[i] - measurements[i]
    for j in range(len(observed)):
        out[3 * m + j] = observed[j]
    return out


def _relu(x: np.ndarray, out: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0, out=out)


_FUNCTIONS = {"tanh": np.tanh, "relu": _relu, "linear": None}


class MLP:
    """A feed-forward network from an observation to commands (the module's file layout).

    ``weights[i]`` is ``(n_(i+1), n_i)``, ``biases[i]`` ``(n_(i+1),)``; every layer but the
    last applies ``activation``, the last ``output_activation``. ``ValueError`` names the
    entry at fault. Calling it returns a new array of ``m`` commands.
    """

    def __init__(self, weights: Sequence, biases: Sequence, *, loops: Sequence[str], observe: Sequence[str] = (),
                 activation: str = "tanh", output_activation: str = "linear", obs_mean=None, obs_std=None,
                 action_scale=None, action_offset=None):
        self.loops, self.observe = tuple(str(x) for x in loops), tuple(str(x) for x in observe)
        m, n = len(self.loops), 3 * len(self.loops) + len(self.observe)
        if not m:
            raise ValueError("loops: a policy drives at least one loop")
        if len(weights) != len(biases) or not len(weights):
            raise ValueError(f"weights_*, biases_*: {len(weights)} weight and {len(biases)} bias "
                             "entries; a layer has one of each, and there is at least one layer")
        self.weights, self.biases = [], []
        inputs = n
        for i, (w, b) in enumerate(zip(weights, biases)):
            w, b = _floats(f"weights_{i}", w, 2), _floats(f"biases_{i}", b, 1)
            if w.shape[1] != inputs:
                source = "the observation's" if i == 0 else f"layer {i - 1}'s"
                raise ValueError(f"weights_{i}: shape {w.shape} takes {w.shape[1]} inputs, but {source} "
                                 f"size is {inputs}" + (f" (3 x {m} loops + {len(self.observe)} signals)"
                                                        if i == 0 else ""))
            if b.shape != (w.shape[0],):
                raise ValueError(f"biases_{i}: shape {b.shape}, weights_{i} has {w.shape[0]} outputs")
            self.weights.append(w)
            self.biases.append(b)
            inputs = w.shape[0]
        if inputs != m:
            raise ValueError(f"weights_{len(weights) - 1}: gives {inputs} outputs for the {m} loops it drives")
        for name, value, allowed in (("activation", activation, ACTIVATIONS),
                                     ("output_activation", output_activation, ("linear", "tanh"))):
            if str(value) not in allowed:
                raise ValueError(f"{name}: {str(value)!r} is none of {', '.join(map(repr, allowed))}")
        self.activation, self.output_activation = str(activation), str(output_activation)
        self.obs_mean = _vector("obs_mean", obs_mean, n, 0.0)
        self.obs_std = _vector("obs_std", obs_std, n, 1.0)
        if not np.all(self.obs_std > 0.0):
            raise ValueError("obs_std: every entry must be > 0")
        self.action_scale = _vector("action_scale", action_scale, m, 1.0)
        self.action_offset = _vector("action_offset", action_offset, m, 0.0)
        self._hidden = _FUNCTIONS[self.activation]
        self._output = _FUNCTIONS[self.output_activation]
        self._x = np.zeros(n)
        self._h = [np.zeros(w.shape[0]) for w in self.weights]

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        x = np.subtract(observation, self.obs_mean, out=self._x)
        np.divide(x, self.obs_std, out=x)
        last = len(self.weights) - 1
        for i, (w, b, h) in enumerate(zip(self.weights, self.biases, self._h)):
            np.matmul(w, x, out=h)
            np.add(h, b, out=h)
            function = self._output if i == last else self._hidden
            if function is not None:
                function(h, out=h)
            x = h
        return self.action_offset + self.action_scale * x

    def save(self, path: str | Path) -> Path:
        """Write the policy file (the module's layout); returns its path."""
        path = Path(path)
        entries = {"format": np.array(FORMAT), "loops": np.array(self.loops, dtype=str),
                   "observe": np.array(self.observe, dtype=str), "activation": np.array(self.activation),
                   "output_activation": np.array(self.output_activation), "obs_mean": self.obs_mean,
                   "obs_std": self.obs_std, "action_scale": self.action_scale, "action_offset": self.action_offset}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            entries[f"weights_{i}"], entries[f"biases_{i}"] = w, b
        with path.open("wb") as file:  # savez on an open file: no ".npz" appended to the name
            np.savez(file, **entries)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "MLP":
        """Read a policy file; ``ValueError`` starting with the file and the entry at fault."""
        path = Path(path)
        if path.is_file() and not zipfile.is_zipfile(path):
            raise ValueError(f"{path}: not a policy file (an .npz archive, numpy.savez)")
        try:
            with np.load(path, allow_pickle=False) as archive:
                entries = {key: archive[key] for key in archive.files}
        except FileNotFoundError:
            raise ValueError(f"{path}: no such file") from None
        except (OSError, EOFError, zipfile.BadZipFile) as error:
            raise ValueError(f"{path}: not a policy file (.npz archive): {error}") from None
        except ValueError as error:  # object arrays, refused without pickle
            raise ValueError(f"{path}: not a policy file of plain arrays: {error}") from None
        try:
            return cls._from_entries(entries)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None

    @classmethod
    def _from_entries(cls, entries: dict) -> "MLP":
        found = entries.get("format")
        if found is None or _text(found) != FORMAT:
            raise ValueError(f"format: {'missing' if found is None else repr(_text(found))}, expected "
                             f"'{FORMAT}' (the layout in ecpid.controllers.policy)")
        layers = 0
        while f"weights_{layers}" in entries or f"biases_{layers}" in entries:
            layers += 1
        known = {"format", "loops", "observe", *_OPTIONAL,
                 *(f"{kind}_{i}" for kind in ("weights", "biases") for i in range(layers))}
        for key in entries:
            if key not in known:
                raise ValueError(f"{key}: unknown entry; allowed: format, loops, observe, weights_<i>, "
                                 f"biases_<i> (i = 0, 1, ... without gaps), {', '.join(_OPTIONAL)}")
        for key in ("loops", "observe", "weights_0", "biases_0"):
            if key not in entries:
                raise ValueError(f"{key}: missing")
        for i in range(layers):
            for kind in ("weights", "biases"):
                if f"{kind}_{i}" not in entries:
                    raise ValueError(f"{kind}_{i}: missing (layer {i} has only its "
                                     f"{'biases' if kind == 'weights' else 'weights'})")
        options = {key: entries[key] for key in _OPTIONAL if key in entries}
        for key in ("activation", "output_activation"):
            if key in options:
                options[key] = _text(options[key], key)
        return cls([entries[f"weights_{i}"] for i in range(layers)], [entries[f"biases_{i}"] for i in range(layers)],
                   loops=_names("loops", entries["loops"]), observe=_names("observe", entries["observe"]),
                   **options)


def _floats(name: str, value, ndim: int) -> np.ndarray:
    array = np.asarray(value)
    if array.dtype.kind not in "fiu" or array.ndim != ndim:
        raise ValueError(f"{name}: must be a {ndim}-d array of numbers, got {array.dtype} of shape {array.shape}")
    array = np.ascontiguousarray(array, dtype=float)
    if not np.isfinite(array).all():
        raise ValueError(f"{name}: holds non-finite values")
    return array


def _vector(name: str, value, size: int, default: float) -> np.ndarray:
    if value is None:
        return np.full(size, default)
    array = _floats(name, value, 1)
    if array.shape != (size,):
        raise ValueError(f"{name}: shape {array.shape}, expected ({size},)")
    return array


def _text(value, name: str = "format") -> str:
    array = np.asarray(value)
    if array.dtype.kind != "U" or array.ndim != 0:
        raise ValueError(f"{name}: must be a string")
    return str(array)


def _names(name: str, value) -> tuple[str, ...]:
    array = np.asarray(value)
    if array.ndim != 1 or (array.size and array.dtype.kind != "U"):
        raise ValueError(f"{name}: must be a 1-d array of names")
    return tuple(str(x) for x in array)


def load_policy(policy: str, search_path: str | Path | None, drives: Sequence[str],
                observe: Sequence[str]) -> tuple[Callable[[np.ndarray], np.ndarray], Path | None]:
    """The callable ``policy`` names and the file it comes from: a policy file
    (``.npz``, relative to ``search_path``) saved for exactly these loops and signals, or
    ``module:callable`` imported with ``search_path`` first. ``ValueError`` says why not."""
    if not isinstance(policy, str):
        raise ValueError(f"policy: must be a .npz file or 'module:callable', got {policy!r}")
    if policy.endswith(".npz"):
        path = Path(policy)
        if not path.is_absolute() and search_path is not None:
            path = Path(search_path) / path
        try:
            mlp = MLP.load(path)
        except ValueError as error:
            raise ValueError(f"policy: {error}") from None
        if mlp.loops != tuple(drives) or mlp.observe != tuple(observe):
            raise ValueError(f"policy: {path} acts on loops {list(mlp.loops)} observing {list(mlp.observe)}; "
                             f"this controller drives {list(drives)} observing {list(observe)} (the "
                             "observation's layout must be the one it was saved for)")
        return mlp, path
    if not is_import_path(policy):
        raise ValueError(f"policy: must be a .npz file or 'module:callable', got {policy!r}")
    module_name, _, name = policy.partition(":")
    try:
        module = import_module_from(module_name, search_path)
    except ValueError as error:
        raise ValueError(f"policy: {error}") from None
    act = getattr(module, name, None)
    if not callable(act):
        callables = sorted(n for n, v in vars(module).items() if callable(v) and not n.startswith("_"))
        raise ValueError(f"policy: module '{module_name}' has no callable '{name}'; its callables: "
                         f"{', '.join(callables) or 'none'}")
    file = getattr(module, "__file__", None)
    return act, Path(file) if file else None


def policy_file(policy: str, search_path: str | Path | None) -> Path | None:
    """The file whose content a ``policy`` option is: the ``.npz`` file (relative to
    ``search_path``), or the module of ``module:callable`` (imported); None if neither."""
    if isinstance(policy, str) and policy.endswith(".npz"):
        path = Path(policy)
        return Path(search_path) / path if not path.is_absolute() and search_path is not None else path
    if isinstance(policy, str) and is_import_path(policy):
        try:
            file = getattr(import_module_from(policy.partition(":")[0], search_path), "__file__", None)
        except ValueError:
            return None
        return Path(file) if file else None
    return None


class Policy(MultiLoopController):
    """A saved policy driving several loops from the observation (module docstring).

    Args:
        dt: control period (s).
        drives: the loops it drives, in the order of its observation and commands.
        observe: the plant signals it observes after the loops' own entries.
        policy: a policy file (``.npz``, relative to the scenario's folder) saved for these
            loops and signals, or ``module:callable``, a function of the observation
            (float64, a buffer valid during the call) returning one command per loop,
            imported with the scenario's folder first; its ``reset()``, if it has one, is
            called before each run.
        search_path: the scenario's folder (given by the registry).
    """

    def __init__(self, *, dt: float, drives: Sequence[str], observe: Sequence[str] = (), policy: str,
                 search_path: str | None = None):
        super().__init__(dt=check_positive("dt", dt), drives=drives, observe=observe)
        self.policy = policy
        self.act, self.source = load_policy(policy, search_path, self.drives, self.observe)
        self._observation = np.zeros(3 * len(self.drives) + len(self.observe))
        self._reset = getattr(self.act, "reset", None)

    @staticmethod
    def draws_unseeded(options) -> bool:
        """Whether a policy of these scenario options may draw random numbers without the
        scenario's seed: a ``module:callable`` may (it is given none), a saved ``.npz``
        network does not. ``experiment.runner.random_parts`` then never shares its runs
        over seeds."""
        return not str(options.get("policy", "")).endswith(".npz")

    @staticmethod
    def sources(options, search_path=None) -> dict[str, Path]:
        """The files a policy of these scenario options reads (a cache of its results
        is keyed by their content): its ``.npz`` file or its module."""
        file = policy_file(options.get("policy"), search_path)
        return {"policy": file} if file is not None and file.is_file() else {}

    def update(self, setpoints, measurements, observed) -> np.ndarray:
        """One control step: the policy's commands for this observation."""
        return self.act(observation(setpoints, measurements, observed, self._observation))

    def reset(self) -> None:
        if callable(self._reset):
            self._reset()
