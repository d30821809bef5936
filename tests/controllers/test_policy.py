"""ecpid.controllers.policy: the observation, the policy file's layout (and every way a
file can break it: one line naming the entry), kind = "policy" in scenarios and runs."""

import re
import textwrap

import numpy as np
import pytest

import ecpid
from ecpid.__main__ import main
from ecpid.controllers.policy import FORMAT, MLP, Policy, observation, observation_names
from ecpid.controllers.registry import CONTROLLER_KINDS, make_controller
from ecpid.errors import ConfigError

LOOPS, OBSERVE = ["pan", "tilt"], ["pan_rate", "tilt_rate"]


def pd_policy(**options) -> MLP:
    """A linear policy: a PD law on each axis of the pan-tilt head."""
    w = np.zeros((2, 8))
    w[0, 2], w[1, 5], w[0, 6], w[1, 7] = 40.0, 15.0, -5.0, -4.0
    return MLP([w], [np.zeros(2)], loops=LOOPS, observe=OBSERVE, **options)


def test_the_observation_is_setpoint_measurement_error_per_loop_then_the_signals():
    out = observation(np.array([1.0, 2.0]), np.array([0.25, 3.0]), np.array([7.0]), np.zeros(7))
    assert out.tolist() == [1.0, 0.25, 0.75, 2.0, 3.0, -1.0, 7.0]
    assert observation_names(["a", "b"], ["r"]) == ("a.setpoint", "a.measurement", "a.error", "b.setpoint",
                                                    "b.measurement", "b.error", "r")


def test_an_mlp_is_its_layers_and_scalings(tmp_path):
    rng = np.random.default_rng(0)
    w0, b0, w1, b1 = rng.normal(size=(5, 8)), rng.normal(size=5), rng.normal(size=(2, 5)), rng.normal(size=2)
    mean, std, scale, offset = rng.normal(size=8), rng.uniform(1, 2, 8), np.array([2.0, 3.0]), np.array([0.5, -1])
    mlp = MLP([w0, w1], [b0, b1], loops=LOOPS, observe=OBSERVE, activation="relu", output_activation="tanh",
              obs_mean=mean, obs_std=std, action_scale=scale, action_offset=offset)
    obs = rng.normal(size=8)
    expected = offset + scale * np.tanh(w1 @ np.maximum(w0 @ ((obs - mean) / std) + b0, 0.0) + b1)
    np.testing.assert_allclose(mlp(obs), expected, rtol=1e-12)
    loaded = MLP.load(mlp.save(tmp_path / "p.npz"))
    assert loaded.loops == tuple(LOOPS) and loaded.observe == tuple(OBSERVE)
    assert np.array_equal(loaded(obs), mlp(obs))  # the file holds the network exactly


def _entries(mlp: MLP) -> dict:
    entries = {"format": np.array(FORMAT), "loops": np.array(mlp.loops), "observe": np.array(mlp.observe)}
    for i, (w, b) in enumerate(zip(mlp.weights, mlp.biases)):
        entries[f"weights_{i}"], entries[f"biases_{i}"] = w, b
    return entries


def _broken(change):
    entries = _entries(pd_policy())
    change(entries)
    return entries


BROKEN = {
    "no format": (lambda e: e.pop("format"), "format: missing, expected 'ecpid.mlp.v1'"),
    "other format": (lambda e: e.update(format=np.array("keras")), "format: 'keras', expected 'ecpid.mlp.v1'"),
    "unknown entry": (lambda e: e.update(weights=np.zeros(2)), "weights: unknown entry; allowed: format"),
    "a gap in the layers": (lambda e: e.update(weights_2=np.zeros((2, 2)), biases_2=np.zeros(2)),
                            "weights_2: unknown entry"),
    "a layer without biases": (lambda e: e.update(weights_1=np.zeros((2, 2))), r"biases_1: missing \(layer 1 has only its weights\)"),
    "wrong input size": (lambda e: e.update(weights_0=np.zeros((2, 7))),
                         r"weights_0: shape \(2, 7\) takes 7 inputs, but the observation's size is 8 "
                         r"\(3 x 2 loops \+ 2 signals\)"),
    "wrong output size": (lambda e: e.update(weights_0=np.zeros((3, 8)), biases_0=np.zeros(3)),
                          "weights_0: gives 3 outputs for the 2 loops it drives"),
    "biases of another size": (lambda e: e.update(biases_0=np.zeros(3)), r"biases_0: shape \(3,\), weights_0 has 2"),
    "not numbers": (lambda e: e.update(weights_0=np.array([["a"] * 8] * 2)), "weights_0: must be a 2-d array of numbers"),
    "non-finite": (lambda e: e["weights_0"].__setitem__((0, 0), np.nan), "weights_0: holds non-finite values"),
    "bad activation": (lambda e: e.update(activation=np.array("sigmoid")), "activation: 'sigmoid' is none of"),
    "zero std": (lambda e: e.update(obs_std=np.zeros(8)), "obs_std: every entry must be > 0"),
    "std of another size": (lambda e: e.update(obs_std=np.ones(3)), r"obs_std: shape \(3,\), expected \(8,\)"),
    "no loops": (lambda e: e.pop("loops"), "loops: missing"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_a_policy_file_of_the_wrong_layout_is_one_line_naming_the_entry(tmp_path, case):
    change, expected = BROKEN[case]
    path = tmp_path / "p.npz"
    with path.open("wb") as file:
        np.savez(file, **_broken(change))
    with pytest.raises(ValueError) as info:
        MLP.load(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    assert re.search(expected, message), message


def test_files_that_are_no_policy_archive(tmp_path):
    (tmp_path / "text.npz").write_text("weights")
    with pytest.raises(ValueError, match=r"text\.npz: not a policy file \(an \.npz archive"):
        MLP.load(tmp_path / "text.npz")
    with pytest.raises(ValueError, match=r"none\.npz: no such file"):
        MLP.load(tmp_path / "none.npz")
    np.savez(tmp_path / "objects.npz", format=np.array(FORMAT), loops=np.array([{"pan": 1}], dtype=object))
    with pytest.raises(ValueError, match=r"objects\.npz: not a policy file of plain arrays"):
        MLP.load(tmp_path / "objects.npz")  # never unpickled


def test_a_policy_drives_exactly_the_loops_and_signals_it_was_saved_for(tmp_path):
    pd_policy().save(tmp_path / "pd.npz")
    assert CONTROLLER_KINDS["policy"] is Policy
    spec = {"kind": "policy", "policy": "pd.npz", "drives": LOOPS, "observe": OBSERVE}
    policy = make_controller(spec, dt=0.01, search_path=tmp_path)  # relative to the scenario's folder
    u = policy.update(np.array([0.5, 0.3]), np.array([0.0, 0.0]), np.array([1.0, 0.0]))
    assert u.tolist() == [40.0 * 0.5 - 5.0, 15.0 * 0.3]
    with pytest.raises(ValueError, match=r"acts on loops \['pan', 'tilt'\] observing \['pan_rate', 'tilt_rate'\]; "
                                         r"this controller drives \['tilt', 'pan'\]"):
        make_controller({**spec, "drives": ["tilt", "pan"]}, dt=0.01, search_path=tmp_path)
    with pytest.raises(ValueError, match="policy: must be a .npz file or 'module:callable', got 'pd.pt'"):
        make_controller({**spec, "policy": "pd.pt"}, dt=0.01, search_path=tmp_path)


def test_a_callable_policy_is_imported_beside_the_scenario(tmp_path):
    (tmp_path / "my_policies.py").write_text(textwrap.dedent("""
        import numpy as np
        calls = []
        def act(observation):
            calls.append(observation.copy())
            return -observation[:2]
        act.reset = lambda: calls.clear()
    """))
    spec = {"kind": "policy", "policy": "my_policies:act", "drives": ["pan"], "observe": ["pan_rate"]}
    policy = make_controller(spec, dt=0.01, search_path=tmp_path)
    assert policy.update(np.array([1.0]), np.array([0.25]), np.array([2.0])).tolist() == [-1.0, -0.25]
    assert policy.source == tmp_path / "my_policies.py"
    policy.reset()
    assert policy.act.__globals__["calls"] == []
    with pytest.raises(ValueError, match="policy: module 'my_policies' has no callable 'act2'; its callables: act"):
        make_controller({**spec, "policy": "my_policies:act2"}, dt=0.01, search_path=tmp_path)
    with pytest.raises(ValueError, match="policy: cannot import module 'nowhere'"):
        make_controller({**spec, "policy": "nowhere:act"}, dt=0.01, search_path=tmp_path)


SCENARIO = """
extends = "pan_tilt_step"
name = "with_policy"
duration = 1.0
[controllers.pd]
kind = "policy"
policy = "pd.npz"
drives = ["pan", "tilt"]
observe = ["pan_rate", "tilt_rate"]
"""


def test_a_policy_runs_like_any_controller(tmp_path):
    pd_policy().save(tmp_path / "pd.npz")
    (tmp_path / "s.toml").write_text(SCENARIO)
    result = ecpid.run(ecpid.load_scenario(tmp_path / "s.toml"), controllers=["pd", "pid_tuned"])
    run = result.runs["pd"]
    assert not run.diverged and run.loops["pan"].command[0] == 0.0  # the step comes at 0.5 s
    assert abs(run.loops["pan"].measured[-1] - 0.5) < 0.1  # a PD law: it goes to the step


def test_a_broken_policy_file_stops_ecpid_run_with_one_line_and_exit_2(tmp_path, capsys):
    np.savez(tmp_path / "pd.npz", format=np.array(FORMAT), loops=np.array(LOOPS), observe=np.array(OBSERVE),
             weights_0=np.zeros((2, 6)), biases_0=np.zeros(2))
    (tmp_path / "s.toml").write_text(SCENARIO)
    with pytest.raises(ConfigError, match=r"controllers\.pd: policy: .*pd\.npz: weights_0: shape \(2, 6\)"):
        ecpid.load_scenario(tmp_path / "s.toml")
    code = main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "runs")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "weights_0: shape (2, 6) takes 6 inputs" in err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_a_stored_sweep_run_is_keyed_by_the_policy_files_content(tmp_path):
    from ecpid.studies.sweep import run_config, run_hash

    pd_policy().save(tmp_path / "pd.npz")
    (tmp_path / "s.toml").write_text(SCENARIO)
    scenario = ecpid.load_scenario(tmp_path / "s.toml")
    before = run_hash(run_config(scenario, "pd"))
    assert run_hash(run_config(scenario, "pd")) == before
    pd_policy(action_scale=np.array([2.0, 1.0])).save(tmp_path / "pd.npz")  # retrained, same name
    assert run_hash(run_config(scenario, "pd")) != before
    assert "files" not in run_config(scenario, "pid_tuned")  # the built-in kinds read no file
