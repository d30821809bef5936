"""Every command of ``ecpid`` that takes a scenario, on the README's own example (a user's
MJCF arm and a user's controller class), as a new user runs them: a user's model is
never second class. Short durations and tiny budgets; the numbers are checked elsewhere
(tests/examples/test_two_link_arm.py, the example's own bounds through the plugin)."""

import json
import subprocess
from pathlib import Path

import dm_env
import numpy as np
import pyarrow.parquet as pq
import pytest
from gymnasium.utils.env_checker import check_env

import ecpid as ecpid_api
from ecpid.__main__ import commands, main

EXAMPLE = str(Path(__file__).resolve().parents[2] / "examples" / "two_link_arm" / "arm_step.toml")

#: The commands that take no scenario of the user's: ``ecpid list`` lists the shipped
#: ones, ``ecpid reproduce`` runs the paper's experiments.
NOT_ON_A_USER_SCENARIO = {"scenarios", "reproduce"}
#: Each command here (its ``ecpid.cli`` module) and the test that runs it on the arm.
TESTED = {"run": "test_run_then_view_checks_the_recording", "view": "test_run_then_view_checks_the_recording",
          "check": "test_check", "sweep": "test_sweep", "tune": "test_tune", "analyze": "test_analyze",
          "audit": "test_audit"}
#: The environment interfaces of the API (``ecpid.make_*``) and the test that builds them on the arm.
INTERFACES = {"make_env": "test_environments", "make_dm_env": "test_environments"}


def ecpid(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_every_command_that_takes_a_scenario_is_run_on_the_example():
    names = {module.__name__.rsplit(".", 1)[1] for module in commands()} - NOT_ON_A_USER_SCENARIO
    missing = sorted(names - set(TESTED))
    assert not missing, (f"ecpid {', '.join(missing)}: not run on the example arm; add a test to "
                         f"{Path(__file__).name} (and to TESTED)")
    assert all(name in globals() for name in TESTED.values())
    interfaces = {name for name in ecpid_api.__all__ if name.startswith("make_")}
    assert interfaces == set(INTERFACES), f"ecpid.{', '.join(sorted(interfaces - set(INTERFACES)))}: not on the arm"
    assert all(name in globals() for name in INTERFACES.values())


def test_run_then_view_checks_the_recording(tmp_path, capsys, monkeypatch):
    code, out, _ = ecpid(capsys, "run", EXAMPLE, "--out", tmp_path, "--duration", "1")
    folder = tmp_path / "arm_step"
    assert code == 0 and "leadlag" in out and str(folder) in out
    assert {p.name for p in folder.iterdir()} >= {"results.json", "traces.parquet", "recording.rrd"}
    # view: the recording is found and checked before any viewer starts (none here: the hint).
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("started a viewer"))
    code, _, err = ecpid(capsys, "view", folder)
    assert code == 1 and f"To look at {folder / 'recording.rrd'}" in err
    code, _, err = ecpid(capsys, "view", folder / "results.json")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "not a Rerun recording" in err


def test_check(capsys):
    code, out, _ = ecpid(capsys, "check", EXAMPLE)
    assert code == 0
    assert "arm_step: all expectations met (2 divergence checks and 16 metric bounds checked)" in out
    code, out, _ = ecpid(capsys, "check", EXAMPLE, "--duration", "1")  # the bounds are of 6 s
    assert code == 1 and "FAILED" in out


def test_sweep(tmp_path, capsys):
    code, out, _ = ecpid(capsys, "sweep", EXAMPLE, "--seeds", "2", "--controllers", "leadlag", "--duration", "0.5",
                         "--jobs", "1", "--out", tmp_path, "--quiet")
    assert code == 0 and "leadlag" in out
    table = pq.read_table(tmp_path / "arm_step-sweep" / "results.parquet")
    assert table.column("seed").to_pylist() == [0, 1] and not any(table.column("diverged").to_pylist())
    # The forearm's mass is drawn per seed: the two rows differ.
    rms = table.column("elbow.rms_error").to_pylist()
    assert rms[0] != rms[1]


def test_tune(tmp_path, capsys):
    code, out, _ = ecpid(capsys, "tune", EXAMPLE, "--controller", "leadlag", "--param", "k", "--trials", "2",
                         "--seeds", "1", "--duration", "0.5", "--out", tmp_path, "--quiet")
    assert code == 0
    overlays = list(tmp_path.rglob("*.toml"))
    assert len(overlays) == 1 and 'kind = "my_controllers:LeadLag"' in overlays[0].read_text()
    # The tuned overlay runs the user's class with the tuned option.
    code, out, _ = ecpid(capsys, "run", EXAMPLE, "--overlay", overlays[0], "--controllers", "leadlag_tuned",
                         "--duration", "0.5", "--out", tmp_path / "runs", "--no-record")
    assert code == 0 and "leadlag_tuned" in out


def test_analyze(tmp_path, capsys):
    # 1 s: the initial point and the shoulder's step (the margins cost most of it).
    code, out, _ = ecpid(capsys, "analyze", EXAMPLE, "--duration", "1", "--out", tmp_path)
    assert code == 0
    assert ("plant ideal left out: no ideal twin: it exists for 'ackermann_car' or 'pan_tilt' only, "
            "not for arm.xml") in out
    doc = json.loads((tmp_path / "arm_step" / "analysis.json").read_text())
    assert set(doc["plants"]) == {"mujoco"} and set(doc["left_out"]) == {"ideal"}
    pid = doc["controllers"]["pid"]["plants"]["mujoco"]
    assert pid["lti"] and pid["all_loops"]["stable"] and len(pid["segments"]) == 1
    assert pid["loops"]["shoulder"]["gain_margin_db"] > 0
    leadlag = doc["controllers"]["leadlag"]["plants"]["mujoco"]
    assert leadlag["lti"] is False and "no linear model of my_controllers:LeadLag" in leadlag["note"]
    row = next(line for line in out.splitlines() if line.startswith("leadlag"))
    assert "no model" in row and "not LTI" not in row
    code, out, _ = ecpid(capsys, "analyze", EXAMPLE, "--plant", "mujoco", "--controllers", "leadlag",
                         "--out", tmp_path)
    assert code == 0 and "left out" not in out and "no model" in out
    code, _, err = ecpid(capsys, "analyze", EXAMPLE, "--plant", "ideal", "--out", tmp_path)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "ideal twin exists" in err


def test_audit(tmp_path, capsys):
    """A claim about the user's controller on the user's model, judged over 3 seeds of a
    2 s run (the elbow steps at 1.5 s; each seed draws the forearm's mass)."""
    claims = tmp_path / "claims.toml"
    claims.write_text(f"""
name = "arm_quick"
seeds = 3
alpha = 0.2
[plants]
mujoco = {{ plant = "mujoco", duration = 2.0 }}
[[claims]]
id = "elbow-rises"
statement = "the lead-lag's elbow rises faster than the fair PID's"
scenario = "{EXAMPLE}"
controller = "leadlag"
loops = ["elbow"]
rule = {{ metric = "rise_time", better_than = "pid" }}
""")
    code, out, _ = ecpid(capsys, "audit", claims, "--out", tmp_path / "audit", "--quiet")
    assert code == 0, out
    doc = json.loads((tmp_path / "audit" / "arm_quick" / "verdicts.json").read_text())
    (claim,) = doc["claims"]
    elbow = claim["plants"]["mujoco"]["loops"]["elbow"]
    # Faster on all 3 seeds (measured 0.057 s against 0.115 s at seed 0): one-sided p = 2^-3.
    assert claim["verdict"] == "holds" and elbow["n"] == 3 and elbow["p_value"] == pytest.approx(0.125)
    assert (tmp_path / "audit" / "arm_quick" / "report.md").is_file()


def test_environments():
    # Gymnasium: the arm's two joints are the action, Gymnasium's own checker passes
    # (the warnings it gives by design: unbounded observations, actions in N m).
    env = ecpid_api.make_env(EXAMPLE, {"duration": 0.3})
    assert env.layout.loops == ("shoulder", "elbow") and env.action_space.high.tolist() == [30.0, 30.0]
    with pytest.warns(UserWarning):
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert obs.shape == (6,) and info["seed"] == 1
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, _ = env.step(np.array([5.0, -5.0]))
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    assert truncated and steps == 30 and total < 0.0
    assert env.run.loops["shoulder"].applied[0] == 5.0  # the command reached the motor
    # dm_env: the same episode (scenario seed 1: the same forearm mass), TimeSteps to the end.
    dm = ecpid_api.make_dm_env(EXAMPLE, {"duration": 0.3}, seed=1)
    step = dm.reset()
    assert step.first() and dm.seed == 1
    while not step.last():
        step = dm.step(np.array([5.0, -5.0]))
    assert step.step_type is dm_env.StepType.LAST and step.discount == 1.0
    assert np.array_equal(dm.run.loops["elbow"].measured, env.run.loops["elbow"].measured)
