"""``ecpid tune``: search space, objectives, resumable studies, the tuned overlay, and
the tuned controllers shipped in the scenarios."""

import math
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import optuna
import pytest

from ecpid import tune as tuning
from ecpid.errors import ConfigError
from ecpid.job import execute
from ecpid.resources import scenarios_dir
from ecpid.scenario import load_scenario

# pan_tilt_step cut to 3 s: one trial at one seed is a single run of about 0.05 s.
SHORT = ["duration=3"]
STUDY = dict(objective="step", seeds=1, overrides=SHORT)


def _study(out, name):
    return optuna.load_study(study_name=name, storage=tuning.default_storage(Path(out) / name))


def _trials(out, name):
    return sorted(_study(out, name).get_trials(), key=lambda t: t.number)


# ----------------------------------------------------------------------- search space


def test_search_space_brackets_the_controllers_values():
    s = load_scenario("pan_tilt_step")
    space = tuning.SearchSpace(s, "pid_aw")
    by_name = {p.name: p for p in space.parameters}
    assert list(by_name) == [f"{loop}.{g}" for loop in ("pan", "tilt") for g in ("kp", "ki", "kd")]
    kp = by_name["pan.kp"]
    assert (kp.low, kp.start, kp.high, kp.log) == (2.9 / 20, 2.9, 2.9 * 20, True)
    # The start params give back the controller as it is (kind, preset, gains).
    entry = space.entry(space.start)
    assert entry == {"kind": "pid", "preset": "fair",
                     "loops": {loop: {"kp": 2.9, "ki": 1.5, "kd": 3.5} for loop in ("pan", "tilt")}}

    space = tuning.SearchSpace(s, "ecpidunn_ref")
    names = [p.name for p in space.parameters]
    assert names[-4:] == ["tau", "rho0_p", "rho0_i", "rho0_d"]
    entry = space.entry(space.start)
    assert entry["mode"] == "reference" and entry["tau"] == 1.0 and entry["rho0"] == [0.1, 0.3, 0.4]


def test_zero_and_negative_gains_and_pinned_seeds(short_scenario):
    s = short_scenario(overrides=["loops.pan.gains.kd=0.0", "loops.tilt.gains.kp=-2.0"])
    space = tuning.SearchSpace(s, "pid")
    by_name = {p.name: p for p in space.parameters}
    assert (by_name["pan.kd"].low, by_name["pan.kd"].high) == tuning.ZERO_GAIN_RANGE
    assert space.values(space.start)["tilt.kp"] == -2.0
    assert space.entry(space.start)["loops"]["tilt"]["kp"] == -2.0
    pinned = short_scenario(overrides=["controllers.ecpidunn.seed=4"])
    with pytest.raises(ConfigError, match="pins its network seed"):
        tuning.SearchSpace(pinned, "ecpidunn")
    with pytest.raises(ConfigError, match="unknown controller 'pidaw'"):
        tuning.SearchSpace(s, "pidaw")


# ------------------------------------------------------------------------- objectives


def test_objectives_follow_their_definitions():
    s = load_scenario("pan_tilt_step", SHORT)
    run = execute(s, None, controllers=["pid_aw"]).runs["pid_aw"]
    # itae: each loop's ITAE over that of an error the size of the setpoint step
    # (0.5 rad pan, 0.3 rad tilt; both start at 0) held for the whole 3 s.
    expected = sum(run.metrics[loop]["itae"] / (step * 3.0 ** 2 / 2)
                   for loop, step in (("pan", 0.5), ("tilt", 0.3)))
    assert tuning.score(s, run, "itae") == pytest.approx(expected, rel=1e-12)
    # step: settling time (NaN -> the duration) + 0.1 s per % overshoot, summed.
    expected = sum((3.0 if math.isnan(m["settling_time"]) else m["settling_time"])
                   + 0.1 * m["overshoot_pct"] for m in run.metrics.values())
    assert tuning.score(s, run, "step") == pytest.approx(expected, rel=1e-12)

    diverged = execute(s, None, controllers=["ecpidunn"]).runs["ecpidunn"]
    assert diverged.diverged  # paper mode, as in the scenario's expectations
    value = tuning.score(s, diverged, "step")
    assert value == pytest.approx(tuning.DIVERGED_SCORE * (2 - diverged.diverged_at / 3.0))
    assert tuning.DIVERGED_SCORE < value <= 2 * tuning.DIVERGED_SCORE

    with pytest.raises(ConfigError, match="does not step its setpoint"):
        tuning.check_objective(load_scenario("pan_tilt_paper"), "step")


# ---------------------------------------------------------------------------- studies


def test_short_study_improves_on_the_start(tmp_path):
    result = tuning.tune("pan_tilt_step", "pid_aw", name="pid_tuned", trials=10, out=tmp_path, **STUDY)
    trials = _trials(tmp_path, result.study_name)
    assert len(trials) == 10 and all(t.state.name == "COMPLETE" for t in trials)
    start = trials[0]
    assert start.user_attrs["start"] and start.value == result.default.value
    # Measured: 8.78 at the start, 3.79 for the best of 10 (ratio 0.43); bound 0.6.
    assert result.best_value < 0.6 * start.value
    assert result.tuned.value == result.best_value


def test_resumed_study_continues_without_repeating(tmp_path):
    tuning.tune("pan_tilt_step", "pid_aw", trials=4, out=tmp_path / "split", **STUDY)
    result = tuning.tune("pan_tilt_step", "pid_aw", trials=8, out=tmp_path / "split", **STUDY)
    split = _trials(tmp_path / "split", result.study_name)
    assert result.trials_finished == 8
    assert [t.number for t in split] == list(range(8))
    assert len({tuple(sorted(t.params.items())) for t in split}) == 8
    # Resuming draws what an uninterrupted study draws, bit for bit.
    tuning.tune("pan_tilt_step", "pid_aw", trials=8, out=tmp_path / "whole", **STUDY)
    whole = _trials(tmp_path / "whole", result.study_name)
    assert [(t.params, t.value) for t in split] == [(t.params, t.value) for t in whole]
    # Asking for fewer trials than are finished only rewrites the outputs.
    again = tuning.tune("pan_tilt_step", "pid_aw", trials=5, out=tmp_path / "split", **STUDY)
    assert again.trials_finished == 8 and again.best_value == result.best_value
    with pytest.raises(ConfigError, match="other settings \\(seeds\\)"):
        tuning.tune("pan_tilt_step", "pid_aw", trials=8, out=tmp_path / "split",
                    **{**STUDY, "seeds": 2})


def test_worker_processes_share_one_study(tmp_path):
    kwargs = dict(trials=6, jobs=2, **STUDY)
    first = tuning.tune("pan_tilt_step", "pid_aw", out=tmp_path / "a", **kwargs)
    second = tuning.tune("pan_tilt_step", "pid_aw", out=tmp_path / "b", **kwargs)
    a, b = _trials(tmp_path / "a", first.study_name), _trials(tmp_path / "b", second.study_name)
    assert [t.number for t in a] == list(range(6)) and all(t.state.name == "COMPLETE" for t in a)
    assert [(t.params, t.value) for t in a] == [(t.params, t.value) for t in b]  # reproducible


def test_overlay_round_trips_through_run(tmp_path):
    result = tuning.tune("pan_tilt_step", "ecpidunn_ref", trials=3, out=tmp_path,
                         **{**STUDY, "seeds": 2})
    best = _study(tmp_path, result.study_name).best_trial
    overlay = tomllib.loads(result.overlay_path.read_text())
    assert overlay == {"controllers": {"ecpidunn_ref_tuned": result.entry}}
    for seed, stored in zip(best.user_attrs["seeds"], best.user_attrs["scores"]):
        s = load_scenario("pan_tilt_step", [*SHORT, f"seed={seed}"], overlays=[result.overlay_path])
        run = execute(s, None, controllers=["ecpidunn_ref_tuned"]).runs["ecpidunn_ref_tuned"]
        assert tuning.score(s, run, "step") == stored  # bit for bit
    history = result.history_path.read_text().splitlines()
    assert history[0].startswith("number,state,value,start,pan.kp,") and "seed_1" in history[0]
    assert len(history) == 4


def test_diverging_and_failing_trials_do_not_stop_the_study(tmp_path, monkeypatch):
    import ecpid.job

    real_execute, calls = ecpid.job.execute, []

    def flaky_execute(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("simulated failure")
        return real_execute(*args, **kwargs)

    monkeypatch.setattr(ecpid.job, "execute", flaky_execute)
    # Paper-mode EC-PIDUNN diverges on this step whatever its parameters (each trial ends
    # within a second of the step).
    result = tuning.tune("pan_tilt_step", "ecpidunn", trials=3, out=tmp_path, **STUDY)
    trials = _trials(tmp_path, result.study_name)
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3
    assert trials[1].value == tuning.ERROR_SCORE
    assert trials[1].user_attrs["errors"] == ["RuntimeError: simulated failure"]
    for t in (trials[0], trials[2]):
        assert t.user_attrs["diverged"] == [True]
        assert tuning.DIVERGED_SCORE < t.value < tuning.ERROR_SCORE


def test_cli_interrupt_then_resume(tmp_path):
    args = [sys.executable, "-m", "ecpid", "tune", "pan_tilt_step", "--controller", "pid_aw",
            "--objective", "step", "--seeds", "1", "--set", "duration=3", "--out", str(tmp_path)]
    table = tmp_path / "pan_tilt_step-pid_aw_tuned-step" / "trials.csv"
    # A shell that starts pytest in the background ignores SIGINT, and children inherit
    # that; give the command the default handling a terminal's Ctrl-C meets.
    proc = subprocess.Popen([*args, "--trials", "200"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (table.exists() and len(table.read_text().splitlines()) > 3):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "run the same command to continue" in err
    done = sum(t.state.name == "COMPLETE" for t in _trials(tmp_path, "pan_tilt_step-pid_aw_tuned-step"))
    assert 3 <= done < 200

    finished = subprocess.run([*args, "--trials", str(done + 2)], capture_output=True, text=True, timeout=120)
    assert finished.returncode == 0, finished.stderr
    assert "step objective" in finished.stdout
    trials = _trials(tmp_path, "pan_tilt_step-pid_aw_tuned-step")
    assert sum(t.state.name == "COMPLETE" for t in trials) == done + 2
    assert all(t.state.name in ("COMPLETE", "FAIL") for t in trials)  # nothing left running
    overlay = (tmp_path / "pan_tilt_step-pid_aw_tuned-step" / "tuned.toml").read_text()
    assert "#   ecpid tune pan_tilt_step --controller pid_aw --name pid_aw_tuned --objective step" in overlay

    run = subprocess.run([sys.executable, "-m", "ecpid", "run", "pan_tilt_step", "--set", "duration=3",
                          "--overlay", str(tmp_path / "pan_tilt_step-pid_aw_tuned-step" / "tuned.toml"),
                          "--controllers", "pid_aw_tuned", "--no-record", "--out", str(tmp_path / "runs")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "pid_aw_tuned" in run.stdout


# ---------------------------------------------------------------- shipped tuned entries


def _shipped_overlays():
    return sorted((scenarios_dir() / "tuned").glob("*.toml"))


def test_tuned_overlays_are_shipped():
    names = {p.stem for p in _shipped_overlays()}
    for scenario in ("pan_tilt_step", "ackermann_step"):
        assert {f"{scenario}-pid_tuned", f"{scenario}-ecpidunn_tuned"} <= names


@pytest.mark.parametrize("overlay", _shipped_overlays(), ids=lambda p: p.stem)
def test_shipped_scenario_carries_its_overlay_values(overlay):
    """The tuned entries copied into a scenario file equal the overlay ``ecpid tune`` wrote."""
    scenario_name, controller = overlay.stem.split("-", 1)
    text = overlay.read_text()
    assert "#   ecpid tune " + scenario_name in text  # the command line is recorded
    table = tomllib.loads(text)["controllers"][controller]
    entry = load_scenario(scenario_name).controllers[controller]
    assert {"kind": entry.kind, **entry.options, "loops": entry.loops} == table


@pytest.mark.parametrize("overlay", [p for p in _shipped_overlays() if p.stem.startswith("pan_tilt")],
                         ids=lambda p: p.stem)
def test_shipped_overlay_replays_its_recorded_objective(overlay):
    """The objective in the overlay's header is what the shipped entry gives at seeds 0..4."""
    scenario_name, controller = overlay.stem.split("-", 1)
    text = overlay.read_text()
    objective, recorded = re.search(r"objective '(\w+)' = ([0-9.e+-]+),", text).groups()
    evaluation = tuning.evaluate(load_scenario(scenario_name), controller, range(5), objective)
    # Measured: equal bit for bit with the MuJoCo the header names; 1e-6 for other builds.
    assert evaluation.value == pytest.approx(float(recorded), rel=1e-6)
    assert not any(evaluation.diverged)
