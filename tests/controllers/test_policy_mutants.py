"""ecpid.controllers.policy, pinned where mutation testing found it unwatched: the exact
one-line message for each way a policy file or an MLP's arguments can be wrong (the entry
it names and what is allowed), the float64 network a file holds, the file a policy option
is read from (relative to the scenario's folder, or a module's file), and the sources a
cache is keyed by."""

import sys
import textwrap
import types
import uuid
from pathlib import Path

import numpy as np
import pytest

from ecpid.controllers.policy import FORMAT, MLP, Policy, load_policy, policy_file

LOOPS, OBSERVE = ("pan", "tilt"), ("pan_rate", "tilt_rate")
N = 3 * len(LOOPS) + len(OBSERVE)  # the observation's size: 3 entries per loop, then the signals
ALLOWED = ("format, loops, observe, weights_<i>, biases_<i> (i = 0, 1, ... without gaps), activation, "
           "output_activation, obs_mean, obs_std, action_scale, action_offset")


def entries(**changes) -> dict:
    """A valid one-layer policy file's entries for LOOPS and OBSERVE, with ``changes``
    (an entry set to None is left out)."""
    base = {"format": np.array(FORMAT), "loops": np.array(LOOPS), "observe": np.array(OBSERVE),
            "weights_0": np.zeros((len(LOOPS), N)), "biases_0": np.zeros(len(LOOPS))}
    base.update(changes)
    return {key: value for key, value in base.items() if value is not None}


def write(path: Path, content: dict) -> Path:
    with path.open("wb") as file:  # an open file: savez appends no ".npz"
        np.savez(file, **content)
    return path


def load_message(tmp_path, **changes) -> tuple[Path, str]:
    """The file written with these changes and the message MLP.load refuses it with."""
    path = write(tmp_path / "p.npz", entries(**changes))
    with pytest.raises(ValueError) as info:
        MLP.load(path)
    return path, str(info.value)


def fresh_module(tmp_path, source: str) -> str:
    """A module never imported before, written in ``tmp_path``: only a lookup that
    searches that folder finds it."""
    name = f"policy_mod_{uuid.uuid4().hex}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))
    return name


@pytest.fixture
def fileless(monkeypatch):
    """A module with no ``__file__`` (as a built-in one, or one made at run time),
    importable by name, holding an ``act`` policy."""
    name = f"fileless_{uuid.uuid4().hex}"
    module = types.ModuleType(name)
    exec("def act(observation):\n    return -observation[:1]\n", module.__dict__)
    monkeypatch.setitem(sys.modules, name, module)
    return name


# --- the network: float64, whatever numbers it was given -------------------------------------------


def test_integer_arrays_become_a_float64_network_in_memory_and_in_the_file(tmp_path):
    """Integer weights, biases and scalings are held, and saved, as float64 (the layout's
    numbers), not as the integers given."""
    w = np.zeros((2, N), dtype=np.int64)
    w[0, 2], w[1, 5] = 40, 15
    mlp = MLP([w], [np.array([1, -1])], loops=LOOPS, observe=OBSERVE, obs_mean=np.arange(N),
              obs_std=np.full(N, 2), action_scale=np.array([2, 3]), action_offset=np.array([0, 1]))
    held = [*mlp.weights, *mlp.biases, mlp.obs_mean, mlp.obs_std, mlp.action_scale, mlp.action_offset]
    assert [a.dtype for a in held] == [np.dtype(np.float64)] * len(held)
    numbers = ("weights_0", "biases_0", "obs_mean", "obs_std", "action_scale", "action_offset")
    with np.load(mlp.save(tmp_path / "p.npz")) as saved:
        assert [saved[key].dtype for key in numbers] == [np.dtype(np.float64)] * len(numbers)


@pytest.mark.skipif(np.finfo(np.longdouble).eps >= np.finfo(np.float64).eps,
                    reason="long double is float64 here")
def test_extended_precision_weights_are_rounded_to_float64_before_they_act():
    """A long-double weight acts as its float64 rounding: 1 + 2**-60 rounds to 1.0, so
    the output (w0 - w1) for an observation [1, 1, 0] is exactly 0, not the 2**-60 that
    long-double arithmetic would keep."""
    w = np.array([[np.longdouble(1) + np.longdouble(2) ** -60, -1, 0]], dtype=np.longdouble)
    assert w[0, 0] != 1  # representable in long double, not in float64
    mlp = MLP([w], [np.zeros(1)], loops=["a"])
    assert mlp(np.array([1.0, 1.0, 0.0])).tolist() == [0.0]


@pytest.mark.skipif(np.finfo(np.longdouble).eps >= np.finfo(np.float64).eps,
                    reason="long double is float64 here")
def test_an_extended_precision_observation_is_rounded_to_float64_when_scaled():
    """The scaled observation (obs - mean) / std is float64: an observation entry of
    1 + 2**-60 (long double) acts as 1.0, so the output (x0 - x1) is exactly 0."""
    obs = np.array([np.longdouble(1) + np.longdouble(2) ** -60, 1, 0], dtype=np.longdouble)
    assert obs[0] != obs[1]  # they differ in long double, not in float64
    mlp = MLP([np.array([[1.0, -1.0, 0.0]])], [np.zeros(1)], loops=["a"])
    assert mlp(obs).tolist() == mlp(obs.astype(np.float64)).tolist() == [0.0]


# --- the constructor's messages ----------------------------------------------------------------------


def test_no_loops_or_no_layers_are_refused_with_their_messages():
    """At least one loop, and as many weights as biases entries, at least one of each."""
    w, b = np.zeros((2, N)), np.zeros(2)
    with pytest.raises(ValueError) as info:
        MLP([np.zeros((0, 0))], [np.zeros(0)], loops=[])
    assert str(info.value) == "loops: a policy drives at least one loop"
    layers = "a layer has one of each, and there is at least one layer"
    with pytest.raises(ValueError) as info:
        MLP([], [], loops=LOOPS, observe=OBSERVE)
    assert str(info.value) == f"weights_*, biases_*: 0 weight and 0 bias entries; {layers}"
    with pytest.raises(ValueError) as info:
        MLP([w, np.zeros((2, 2))], [b], loops=LOOPS, observe=OBSERVE)
    assert str(info.value) == f"weights_*, biases_*: 2 weight and 1 bias entries; {layers}"


def test_a_hidden_layer_of_the_wrong_size_names_the_layer_before_it():
    """Layer 1 takes layer 0's outputs: the message names layer 0 and its size, without
    the observation's breakdown that only layer 0's message has."""
    with pytest.raises(ValueError) as info:
        MLP([np.zeros((5, N)), np.zeros((2, 4))], [np.zeros(5), np.zeros(2)], loops=LOOPS, observe=OBSERVE)
    assert str(info.value) == "weights_1: shape (2, 4) takes 4 inputs, but layer 0's size is 5"
    with pytest.raises(ValueError) as info:  # layer 2 after layers of 5 and 3 outputs
        MLP([np.zeros((5, N)), np.zeros((3, 5)), np.zeros((2, 4))], [np.zeros(5), np.zeros(3), np.zeros(2)],
            loops=LOOPS, observe=OBSERVE)
    assert str(info.value) == "weights_2: shape (2, 4) takes 4 inputs, but layer 1's size is 3"


# Each bad entry of a file, and the one line (after the file's name) that says what is wrong.
BAD_FILES = {
    "biases not numbers": (dict(biases_0=np.array(["a", "b"])),
                           "biases_0: must be a 1-d array of numbers, got <U1 of shape (2,)"),
    "hidden activation": (dict(activation=np.array("sigmoid")),
                          "activation: 'sigmoid' is none of 'tanh', 'relu', 'linear'"),
    "output activation": (dict(output_activation=np.array("relu")),
                          "output_activation: 'relu' is none of 'linear', 'tanh'"),
    "obs_mean of another size": (dict(obs_mean=np.zeros(3)), f"obs_mean: shape (3,), expected ({N},)"),
    "obs_mean not numbers": (dict(obs_mean=np.array(["x"] * N)),
                             f"obs_mean: must be a 1-d array of numbers, got <U1 of shape ({N},)"),
    "obs_std not positive": (dict(obs_std=np.r_[np.ones(N - 1), 0.0]), "obs_std: every entry must be > 0"),
    "action_scale of another size": (dict(action_scale=np.ones(3)), "action_scale: shape (3,), expected (2,)"),
    "action_scale not numbers": (dict(action_scale=np.array(["x", "y"])),
                                 "action_scale: must be a 1-d array of numbers, got <U1 of shape (2,)"),
    "action_offset of another size": (dict(action_offset=np.ones(1)),
                                      "action_offset: shape (1,), expected (2,)"),
    "action_offset not numbers": (dict(action_offset=np.array(["x", "y"])),
                                  "action_offset: must be a 1-d array of numbers, got <U1 of shape (2,)"),
    # The file's own layout.
    "format a number": (dict(format=np.array(1)), "format: must be a string"),
    "format a list": (dict(format=np.array([FORMAT])), "format: must be a string"),
    "activation a number": (dict(activation=np.array(1)), "activation: must be a string"),
    "output_activation a list": (dict(output_activation=np.array(["tanh"])), "output_activation: must be a string"),
    "loops a table": (dict(loops=np.array([LOOPS])), "loops: must be a 1-d array of names"),
    "loops one name": (dict(loops=np.array("pan")), "loops: must be a 1-d array of names"),
    "observe a table": (dict(observe=np.array([OBSERVE])), "observe: must be a 1-d array of names"),
    "observe numbers": (dict(observe=np.array([1.0, 2.0])), "observe: must be a 1-d array of names"),
    "unknown entry": (dict(weights=np.zeros(2)), f"weights: unknown entry; allowed: {ALLOWED}"),
    # Layers are numbered from 0 without gaps: without layer 0, a layer 1 is no known entry.
    "no layer 0": (dict(weights_0=None, biases_0=None, weights_1=np.zeros((2, N)), biases_1=np.zeros(2)),
                   f"weights_1: unknown entry; allowed: {ALLOWED}"),
    "a layer of biases only": (dict(biases_1=np.zeros(2)), "weights_1: missing (layer 1 has only its biases)"),
    "a layer of weights only": (dict(weights_1=np.zeros((2, 2))),
                                "biases_1: missing (layer 1 has only its weights)"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_a_bad_policy_file_is_refused_with_exactly_its_message(tmp_path, case):
    """The whole message: the file, then the entry and what it must be."""
    changes, expected = BAD_FILES[case]
    path, message = load_message(tmp_path, **changes)
    assert message == f"{path}: {expected}"


def test_a_policy_file_stores_its_names_as_strings_even_when_it_observes_nothing(tmp_path):
    """loops and observe are string arrays in the file (the layout), the empty observe
    list too, and the file loads back with no observed signals."""
    mlp = MLP([np.zeros((1, 3))], [np.zeros(1)], loops=["pan"], observe=[])
    path = mlp.save(tmp_path / "p.npz")
    with np.load(path) as saved:
        assert (saved["loops"].dtype.kind, saved["loops"].tolist()) == ("U", ["pan"])
        assert (saved["observe"].dtype.kind, saved["observe"].shape) == ("U", (0,))
    assert MLP.load(path).observe == ()


# --- load_policy: where the file is, what a module offers --------------------------------------------


def test_a_policy_option_that_is_no_string_is_refused():
    with pytest.raises(ValueError) as info:
        load_policy(3, None, ["pan"], [])
    assert str(info.value) == "policy: must be a .npz file or 'module:callable', got 3"


def test_a_policy_for_other_loops_says_both_layouts(tmp_path):
    """The whole message: the file's loops and signals, then the controller's."""
    path = write(tmp_path / "p.npz", entries())
    with pytest.raises(ValueError) as info:
        load_policy("p.npz", tmp_path, ["pan"], [])
    assert str(info.value) == (f"policy: {path} acts on loops ['pan', 'tilt'] observing ['pan_rate', 'tilt_rate']; "
                               "this controller drives ['pan'] observing [] (the observation's layout must be "
                               "the one it was saved for)")


def test_a_relative_policy_file_without_a_scenario_folder_is_read_from_the_working_directory(tmp_path,
                                                                                             monkeypatch):
    """No search path: the name is used as it is (relative to the working directory)."""
    write(tmp_path / "p.npz", entries())
    monkeypatch.chdir(tmp_path)
    mlp, path = load_policy("p.npz", None, LOOPS, OBSERVE)
    assert path == Path("p.npz") and mlp.loops == LOOPS
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    assert load_policy(str(tmp_path / "p.npz"), elsewhere, LOOPS, OBSERVE)[1] == tmp_path / "p.npz"


def test_a_missing_callable_lists_the_public_callables_of_the_module(tmp_path):
    """Only callables, only public ones, sorted and comma-separated; 'none' if there are none."""
    name = fresh_module(tmp_path, """
        gain = 2.0
        def _helper(x):
            return x
        def pd(observation):
            return observation[:1]
        class Act:
            def __call__(self, observation):
                return observation[:1]
    """)
    with pytest.raises(ValueError) as info:
        load_policy(f"{name}:act", tmp_path, ["pan"], [])
    assert str(info.value) == f"policy: module '{name}' has no callable 'act'; its callables: Act, pd"
    empty = fresh_module(tmp_path, "gain = 2.0\n")
    with pytest.raises(ValueError) as info:
        load_policy(f"{empty}:act", tmp_path, ["pan"], [])
    assert str(info.value) == f"policy: module '{empty}' has no callable 'act'; its callables: none"


def test_a_callable_from_a_module_without_a_file_has_no_source(fileless):
    """A module with no file: the callable is used, its source is None."""
    act, source = load_policy(f"{fileless}:act", None, ["pan"], [])
    assert source is None and act(np.array([2.0, 0.0, 2.0])).tolist() == [-2.0]


# --- policy_file and Policy.sources: the file a cache is keyed by -----------------------------------


def test_policy_file_is_the_npz_file_relative_to_the_search_path(tmp_path):
    assert policy_file("p.npz", tmp_path) == tmp_path / "p.npz"
    assert policy_file("p.npz", None) == Path("p.npz")  # no folder: the name as it is
    assert policy_file(str(tmp_path / "p.npz"), tmp_path / "other") == tmp_path / "p.npz"


def test_policy_file_is_the_module_file_of_a_callable(tmp_path):
    """module:callable -> the module's file, imported from the search path (the module
    was never imported before: only the search path finds it)."""
    name = fresh_module(tmp_path, "def act(observation):\n    return observation[:1]\n")
    assert policy_file(f"{name}:act", tmp_path) == tmp_path / f"{name}.py"


def test_policy_file_is_none_where_no_file_is_named(tmp_path, fileless):
    """Not a string, neither a .npz name nor module:callable (even if the name is a
    module), a module that cannot be imported, a module without a file: None."""
    assert policy_file(None, tmp_path) is None
    assert policy_file(3, tmp_path) is None
    assert policy_file("os", None) is None  # a module's name, but no ':callable'
    assert policy_file("nowhere_at_all:act", tmp_path) is None
    assert policy_file(f"{fileless}:act", None) is None


def test_a_policy_keeps_its_option_and_checks_its_period(tmp_path):
    write(tmp_path / "p.npz", entries())
    policy = Policy(dt=0.01, drives=LOOPS, observe=OBSERVE, policy="p.npz", search_path=str(tmp_path))
    assert policy.policy == "p.npz" and policy.source == tmp_path / "p.npz"
    with pytest.raises(ValueError) as info:
        Policy(dt=0.0, drives=LOOPS, observe=OBSERVE, policy="p.npz", search_path=str(tmp_path))
    assert str(info.value) == "dt must be > 0, got 0.0"


def test_policy_sources_are_only_files_that_exist(tmp_path, fileless):
    """The policy's file by the name "policy" if it is a file; nothing for a missing
    file, no policy, or a module without a file."""
    write(tmp_path / "p.npz", entries())
    assert Policy.sources({"policy": "p.npz"}, tmp_path) == {"policy": tmp_path / "p.npz"}
    assert Policy.sources({"policy": "missing.npz"}, tmp_path) == {}
    assert Policy.sources({}, tmp_path) == {}
    assert Policy.sources({"policy": f"{fileless}:act"}, tmp_path) == {}
