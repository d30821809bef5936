"""``tune``: resumable studies, worker processes, the tuned overlay, failing trials, the
arguments it refuses, and ``ecpid tune`` on the command line."""

import signal
import sqlite3
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import optuna
import pytest

import ecpid.cli.tune
from ecpid.cli.parser import run_commands
from ecpid.errors import ConfigError
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario
from ecpid.studies.tune import study as tuning
from ecpid.studies.tune.evaluation import Workers
from ecpid.studies.tune.journal import HEARTBEAT_ATTR
from ecpid.studies.tune.objectives import DIVERGED_SCORE, ERROR_SCORE, score
from ecpid.studies.tune import optimize as optimize_module
from ecpid.studies.tune import storage as storage_module
from ecpid.studies.tune.optimize import open_study
from ecpid.studies.tune.storage import GRACE_PERIOD_S, default_storage, open_storage

# pan_tilt_step cut to 3 s: one trial at one seed is a single run of about 0.05 s.
SHORT = ["duration=3"]
STUDY = dict(objective="step", seeds=1, overrides=SHORT, workers=1)


def _study(out, name):
    return optuna.load_study(study_name=name, storage=open_storage(default_storage(Path(out) / name)))


def _trials(out, name):
    return sorted(_study(out, name).get_trials(), key=lambda t: t.number)


def test_short_study_improves_on_the_start(tmp_path):
    result = tuning.tune("pan_tilt_step", "pid_aw", name="pid_tuned", trials=10, out=tmp_path, **STUDY)
    trials = _trials(tmp_path, result.study_name)
    assert len(trials) == 10 and all(t.state.name == "COMPLETE" for t in trials)
    start = trials[0]
    assert start.user_attrs["start"] and start.value == result.default.value
    # Measured: 8.78 at the start, 3.79 for the best of 10 (ratio 0.43); bound 0.6.
    assert result.best_value < 0.6 * start.value
    assert result.tuned.value == result.best_value and not result.all_diverged
    assert not (tmp_path / result.study_name / "tuned.toml").read_text().startswith("# WARNING")
    table = result.table()
    assert "step objective" in table and "pid_tuned (tuned)" in table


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
    with pytest.raises(ConfigError, match="other settings \\(seeds\\)") as error:
        tuning.tune("pan_tilt_step", "pid_aw", trials=8, out=tmp_path / "split",
                    **{**STUDY, "seeds": 2})
    assert error.value.argument == "study"


@pytest.mark.parametrize("backend", ["journal", "sqlite"])
def test_a_trial_left_running_by_a_killed_process_is_failed_and_its_slot_tried_again(tmp_path, backend):
    """Heartbeats in either storage. The SQLite study sits where ecpid stored studies
    before the journal became the default, and resumes there with no storage named."""
    name = "pan_tilt_step-pid_aw_tuned-step"
    database = tmp_path / name / "study.db"
    storage = None if backend == "journal" else f"sqlite:///{database}"
    first = tuning.tune("pan_tilt_step", "pid_aw", trials=2, out=tmp_path, storage=storage, **STUDY)
    opened = open_storage(first.storage)
    study = optuna.load_study(study_name=name, storage=opened)
    orphan = study.ask()  # what a killed process leaves: RUNNING, its heartbeat stopped
    opened.record_heartbeat(orphan._trial_id)
    assert opened._get_stale_trial_ids(study._study_id) == []  # a fresh heartbeat: alive
    if backend == "journal":
        assert abs(opened.get_trial(orphan._trial_id).system_attrs[HEARTBEAT_ATTR] - time.time()) < 5
        opened.set_trial_system_attr(orphan._trial_id, HEARTBEAT_ATTR, time.time() - GRACE_PERIOD_S - 1)
    else:
        with sqlite3.connect(database) as db:
            assert db.execute("SELECT COUNT(*) FROM trial_heartbeats WHERE trial_id = ?",
                              (orphan._trial_id,)).fetchone() == (1,)
            db.execute("UPDATE trial_heartbeats SET heartbeat = datetime('now', ?) WHERE trial_id = ?",
                       (f"-{GRACE_PERIOD_S + 1} seconds", orphan._trial_id))
    assert opened._get_stale_trial_ids(study._study_id) == [orphan._trial_id]

    again = tuning.tune("pan_tilt_step", "pid_aw", trials=3, out=tmp_path, **STUDY)  # storage by default
    assert again.storage == first.storage and again.trials_finished == 3
    trials = _trials(tmp_path, name)
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE", "FAIL", "COMPLETE"]
    assert (tmp_path / name / "study.journal").exists() == (backend == "journal")


def test_a_trial_failed_meanwhile_by_another_process_is_not_counted_and_its_slot_tried_again(tmp_path, monkeypatch):
    # What a process suspended past the grace period meets when it resumes: another one
    # has failed its trial in flight. Its result is dropped, and the study goes on.
    name = "pan_tilt_step-pid_aw_tuned-step"
    original = Workers.map
    failed = []

    def map_then_fail(self, entries):
        evaluations = original(self, entries)
        if not failed:
            study = _study(tmp_path, name)
            (trial,) = study.get_trials(states=(optuna.trial.TrialState.RUNNING,))
            study._storage.set_trial_state_values(trial._trial_id, optuna.trial.TrialState.FAIL)
            failed.append(trial.number)
        return evaluations

    monkeypatch.setattr(Workers, "map", map_then_fail)
    result = tuning.tune("pan_tilt_step", "pid_aw", trials=3, out=tmp_path, **STUDY)
    assert result.trials_finished == 3 and failed == [0]
    trials = _trials(tmp_path, name)
    assert [t.state.name for t in trials] == ["FAIL", "COMPLETE", "COMPLETE", "COMPLETE"]
    assert "scores" not in trials[0].user_attrs and trials[1].user_attrs["start"]  # the start trial again


@pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed to be used with Study.optimize")
def test_the_heartbeat_keeps_beating_and_a_trial_that_never_beat_goes_stale(tmp_path, monkeypatch):
    monkeypatch.setattr(storage_module, "HEARTBEAT_INTERVAL_S", 0.05)
    opened = open_storage(str(tmp_path / "study.journal"))
    study = optuna.create_study(storage=opened, study_name="s")
    beating, silent = study.ask(), study.ask()
    heartbeat = storage_module.Heartbeat(opened)
    heartbeat.add(beating._trial_id)
    first = opened.get_trial(beating._trial_id).system_attrs[HEARTBEAT_ATTR]
    time.sleep(0.3)
    heartbeat.close()
    assert opened.get_trial(beating._trial_id).system_attrs[HEARTBEAT_ATTR] > first  # beat again
    # A trial whose process died before its first beat counts from its start.
    assert opened._get_stale_trial_ids(study._study_id) == []
    monkeypatch.setattr(opened, "grace_period", 0.2)
    assert opened._get_stale_trial_ids(study._study_id) == [silent._trial_id]


@pytest.mark.slow  # worker processes
def test_a_call_of_one_run_makes_it_in_the_calling_process(monkeypatch):
    base = load_scenario("pan_tilt_step", SHORT)
    runner = tuning.TrialRunner(base, "pid_tuned", "step")
    here = []  # the pairs of each call run in this process (the workers import their own class)
    original = tuning.TrialRunner.__call__
    monkeypatch.setattr(tuning.TrialRunner, "__call__",
                        lambda self, pairs: here.append(len(pairs)) or original(self, pairs))
    pid = base.controllers["pid_tuned"].model_dump(mode="json")
    ecpidunn = base.controllers["ecpidunn_tuned"].model_dump(mode="json")
    with Workers(2, runner, [0, 1, 2]) as pool:
        (alike,) = pool.map([pid])  # no random parts: one run for the three seeds
        assert here == [1]
        (differ,) = pool.map([ecpidunn])  # three seeds' networks: three runs, in the workers
        twice = pool.map([pid, pid])  # two runs: in the workers
        assert here == [1]
    assert [e.scores for e in twice] == [alike.scores] * 2  # made here or there: the same numbers
    assert differ.seeds == [0, 1, 2] and len(set(differ.scores)) == 3


@pytest.mark.slow  # worker processes
def test_an_evaluation_shared_out_among_workers_has_the_numbers_made_here():
    """``evaluate`` with the study's workers (as ``tune`` evaluates the default and the
    tuned controller): three seeds' runs made there, the same scores, divergence and
    metrics as made in this process."""
    base = load_scenario("pan_tilt_step", SHORT)
    runner = tuning.TrialRunner(base, "ecpidunn_tuned", "step")
    here = tuning.evaluate(base, "ecpidunn_ref", [0, 1, 2], "step")
    with Workers(2, runner, [0, 1, 2]) as pool:
        there = tuning.evaluate(base, "ecpidunn_ref", [0, 1, 2], "step", workers=pool)
    # repr: exact for floats, and a nan made in a worker is not the object made here
    assert repr((there.scores, there.diverged, there.metrics)) == repr((here.scores, here.diverged, here.metrics))
    assert len(set(here.scores)) == 3  # three runs, not one for all


@pytest.mark.slow  # worker processes
def test_worker_processes_share_one_study(tmp_path):
    """Two trials at a time, their runs in one process or shared out among two: the same
    study, bit for bit (workers change only how fast)."""
    kwargs = dict(trials=6, jobs=2, **{**STUDY, "seeds": 3})
    first = tuning.tune("pan_tilt_step", "pid_aw", out=tmp_path / "a", **{**kwargs, "workers": 2})
    second = tuning.tune("pan_tilt_step", "pid_aw", out=tmp_path / "b", **{**kwargs, "workers": 1})
    a, b = _trials(tmp_path / "a", first.study_name), _trials(tmp_path / "b", second.study_name)
    assert [t.number for t in a] == list(range(6)) and all(t.state.name == "COMPLETE" for t in a)
    assert [(t.params, t.value, t.user_attrs["scores"]) for t in a] == \
        [(t.params, t.value, t.user_attrs["scores"]) for t in b]
    # The closing evaluations, on the two workers or here: the same scores and metrics.
    for one, other in [(first.default, second.default), (first.tuned, second.tuned)]:
        assert repr((one.scores, one.diverged, one.metrics)) == repr((other.scores, other.diverged, other.metrics))


def test_overlay_round_trips_through_run(tmp_path):
    result = tuning.tune("pan_tilt_step", "ecpidunn_ref", trials=3, out=tmp_path,
                         **{**STUDY, "seeds": 2})
    best = _study(tmp_path, result.study_name).best_trial
    overlay = tomllib.loads(result.overlay_path.read_text())
    assert overlay == {"controllers": {"ecpidunn_ref_tuned": result.entry}}
    for seed, stored in zip(best.user_attrs["seeds"], best.user_attrs["scores"]):
        s = load_scenario("pan_tilt_step", [*SHORT, f"seed={seed}"], overlays=[result.overlay_path])
        run = run_scenario(s, ["ecpidunn_ref_tuned"]).runs["ecpidunn_ref_tuned"]
        assert score(s, run, "step") == stored  # bit for bit
    history = result.history_path.read_text().splitlines()
    assert history[0].startswith("number,state,value,start,pan.kp,") and "seed_1" in history[0]
    assert len(history) == 4


def test_a_candidate_without_random_parts_runs_once_for_all_its_seeds(tmp_path, monkeypatch):
    """The PID is the same run at every seed of this noiseless step: each trial (and the
    default-versus-tuned check) runs it once, and every seed has its score, bit for bit;
    EC-PIDUNN's networks differ by seed, so it runs at each."""
    real_run, sizes = tuning.run_batch, []

    def counted(runs, **kwargs):
        sizes.append(len(runs))
        return real_run(runs, **kwargs)

    monkeypatch.setattr(tuning, "run_batch", counted)
    result = tuning.tune("pan_tilt_step", "pid_aw", trials=3, out=tmp_path / "pid", **{**STUDY, "seeds": 3})
    assert sizes == [1] * 5  # three trials, the default and the tuned
    for trial in _trials(tmp_path / "pid", result.study_name):
        assert trial.user_attrs["scores"] == [trial.value] * 3
    s = load_scenario("pan_tilt_step", [*SHORT, "seed=2"], overlays=[result.overlay_path])
    assert score(s, run_scenario(s, ["pid_aw_tuned"]).runs["pid_aw_tuned"], "step") == result.tuned.scores[2]
    sizes.clear()
    tuning.tune("pan_tilt_step", "ecpidunn_ref", trials=2, out=tmp_path / "net", **{**STUDY, "seeds": 3})
    assert sizes == [3] * 4


def test_diverging_and_failing_trials_do_not_stop_the_study(tmp_path, monkeypatch):
    real_run, calls = tuning.run_batch, []

    def flaky_run(runs, **kwargs):  # the second batch of runs (the second trial) fails
        calls.append(1)
        if len(calls) == 2:
            return [RuntimeError("simulated failure")] * len(runs)
        return real_run(runs, **kwargs)

    monkeypatch.setattr(tuning, "run_batch", flaky_run)
    # Paper-mode EC-PIDUNN diverges on this step whatever its parameters (each trial ends
    # within a second of the step).
    result = tuning.tune("pan_tilt_step", "ecpidunn", trials=3, out=tmp_path, **STUDY)
    trials = _trials(tmp_path, result.study_name)
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3
    assert trials[1].value == ERROR_SCORE
    assert trials[1].user_attrs["errors"] == ["RuntimeError: simulated failure"]
    for t in (trials[0], trials[2]):
        assert t.user_attrs["diverged"] == [True]
        assert DIVERGED_SCORE < t.value < ERROR_SCORE


def test_a_study_whose_every_trial_diverged_says_so(tmp_path, capsys):
    import json

    argv = ["tune", "pan_tilt_step", "--controller", "ecpidunn", "--objective", "step", "--trials", "3",
            "--seeds", "1", "--set", "duration=3", "--out", str(tmp_path), "--quiet"]
    assert run_commands([ecpid.cli.tune], argv) == 0
    err = capsys.readouterr().err
    folder = tmp_path / "pan_tilt_step-ecpidunn_tuned-step"
    assert (f"warning: every one of the 3 finished trials diverged at every seed; {folder / 'tuned.toml'} "
            "holds the trial that diverged latest, not a working tuning") in err
    header = (folder / "tuned.toml").read_text().splitlines()[0]
    assert header.startswith("# WARNING: every one of the 3 finished trials diverged at every seed")
    assert json.loads((folder / "summary.json").read_text())["all_trials_diverged"] is True


@pytest.mark.parametrize("kwargs, argument, message", [
    (dict(trials=0), "trials", "must be a positive integer"),
    (dict(seeds=True), "seeds", "must be a positive integer"),
    (dict(jobs=1.5), "jobs", "must be a positive integer"),
    (dict(sampler_seed=-1), "sampler_seed", "must be an integer >= 0"),
    (dict(objective="stpe"), "objective", "did you mean 'step'"),
    (dict(controller="pidaw"), "controller", "unknown controller 'pidaw'"),
    (dict(name="pid_aw"), "name", "needs a name other than 'pid_aw'"),
    (dict(name="ecpidunn_ref"), "name", "'ecpidunn_ref' is the scenario's ecpidunn controller; the tuned pid"),
    # An entry of the same kind is replaced only if the tuned table sets all it sets.
    (dict(name="pid_tuned", params=["pan.kp"]), "name",
     r"^name: the scenario's 'pid_tuned' sets loops\.pan\.ki, loops\.pan\.kd, loops\.tilt, which the tuned table"),
    (dict(name="a b"), "name", "must be letters, digits"),
    (dict(study="a/b"), "study", "must be a plain folder name"),
    (dict(storage="nosuchdb://x"), "storage", "cannot open storage"),
    # SQLAlchemy's own line of links is left out: the error is one line.
    (dict(storage="sqlite:////nonexistent-folder/x.db"), "storage", "unable to open database file$"),
])
def test_bad_arguments_are_refused_by_name(tmp_path, kwargs, argument, message):
    kwargs = {"controller": "pid_aw", "out": tmp_path, **STUDY, **kwargs}
    with pytest.raises(ConfigError, match=message) as error:
        tuning.tune("pan_tilt_step", **kwargs)
    assert error.value.argument == argument and error.value.key is None
    assert not list(tmp_path.glob("*/study.*"))  # refused before a study was made


def test_a_file_that_is_no_journal_is_refused_and_left_as_it_was(tmp_path):
    database = tmp_path / "old.db"
    with sqlite3.connect(database) as db:
        db.execute("CREATE TABLE t (x)")
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    for path, why in [(database, f"it is an SQLite database: name it sqlite:///{database}"),
                      (notes, "it is not an Optuna journal")]:
        before = path.read_bytes()
        with pytest.raises(ConfigError, match=why) as error:
            tuning.tune("pan_tilt_step", "pid_aw", out=tmp_path / "out", storage=str(path), **STUDY)
        assert error.value.argument == "storage" and path.read_bytes() == before


def test_cli_names_the_flag_at_fault(capsys):
    argv = ["tune", "pan_tilt_step", "--controller", "pidaw"]
    assert run_commands([ecpid.cli.tune], argv) == 2
    assert "ecpid: error: --controller: unknown controller 'pidaw'" in capsys.readouterr().err
    assert run_commands([ecpid.cli.tune], ["tune", "pan_tilt_step", "--controller", "pid_aw",
                                           "--sampler-seed", "-1"]) == 2
    assert "ecpid: error: --sampler-seed: must be an integer >= 0" in capsys.readouterr().err


def test_the_settings_of_a_study_another_process_is_making_are_waited_for(tmp_path, monkeypatch):
    monkeypatch.setattr(optimize_module, "SETTINGS_WAIT_S", 0.5)
    storage = open_storage(str(tmp_path / "study.journal"))
    settings = {"objective": "step", "seeds": [0, 1]}
    made = optuna.create_study(storage=storage, study_name="a")
    made.set_user_attr("objective", "step")  # the other process has written one of the two
    rest = threading.Timer(0.3, made.set_user_attr, ("seeds", [0, 1]))
    rest.start()
    study = open_study(storage, "a", settings, sampler_seed=0)
    rest.join()
    assert study.user_attrs == settings
    # A setting that never comes (a study made with fewer): refused after the wait.
    optuna.create_study(storage=storage, study_name="b").set_user_attr("objective", "step")
    with pytest.raises(ConfigError, match=r"other settings \(seeds\)"):
        open_study(storage, "b", settings, sampler_seed=0)
    # Made, with none written yet: waited for too, not taken over.
    made = optuna.create_study(storage=storage, study_name="c")
    written = threading.Timer(0.2, lambda: [made.set_user_attr(k, v) for k, v in {**settings, "seeds": [5]}.items()])
    written.start()
    with pytest.raises(ConfigError, match=r"other settings \(seeds\)"):
        open_study(storage, "c", settings, sampler_seed=0)
    written.join()
    # Made by a process that stopped before writing any: these settings are taken.
    optuna.create_study(storage=storage, study_name="d")
    assert open_study(storage, "d", settings, sampler_seed=0).user_attrs == settings


@pytest.mark.slow  # two processes, about 5 s
def test_two_processes_share_one_study_through_its_journal(tmp_path):
    args = [sys.executable, "-m", "ecpid", "tune", "pan_tilt_step", "--controller", "pid_aw", "--objective",
            "step", "--seeds", "1", "--set", "duration=3", "--trials", "12", "--workers", "1", "--quiet",
            "--out", str(tmp_path)]
    procs = [subprocess.Popen([*args, "--sampler-seed", str(seed)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for seed in (0, 1)]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    trials = _trials(tmp_path, "pan_tilt_step-pid_aw_tuned-step")
    seen = [(t.number, t.state.name, t.user_attrs.get("start"), sorted(t.params.items())) for t in trials]
    # Each counted the other's trials: 12, not 24, none lost or left running. Two races
    # of processes that share a study are allowed, nothing else: both may take the last
    # slot at once (13 trials), and both may queue the start trial at once (one repeat).
    assert 12 <= len(trials) <= 13 and [t.number for t in trials] == list(range(len(trials))), seen
    assert all(t.state.name == "COMPLETE" for t in trials), seen
    searched = [tuple(sorted(t.params.items())) for t in trials if not t.user_attrs.get("start")]
    assert len(set(searched)) == len(searched) and 1 <= len(trials) - len(searched) <= 2, seen


@pytest.mark.slow  # subprocesses, about 5 s
def test_cli_interrupt_then_resume(tmp_path):
    # Two trials at a time: their two runs go to the worker processes, which a Ctrl-C ends.
    args = [sys.executable, "-m", "ecpid", "tune", "pan_tilt_step", "--controller", "pid_aw",
            "--objective", "step", "--seeds", "1", "--jobs", "2", "--set", "duration=3", "--out", str(tmp_path)]
    table = tmp_path / "pan_tilt_step-pid_aw_tuned-step" / "trials.csv"
    # A shell that starts pytest in the background ignores SIGINT, and children inherit
    # that; give the command the default handling a terminal's Ctrl-C meets.
    proc = subprocess.Popen([*args, "--trials", "200"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while (time.monotonic() < deadline and proc.poll() is None
           and not (table.exists() and len(table.read_text().splitlines()) > 3)):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    done = sum(t.state.name == "COMPLETE" for t in _trials(tmp_path, "pan_tilt_step-pid_aw_tuned-step"))
    assert 3 <= done < 200
    folder = tmp_path / "pan_tilt_step-pid_aw_tuned-step"
    assert (f"tune interrupted; {done} of 200 trials are stored in {folder / 'study.journal'}, and listed in "
            f"{folder / 'trials.csv'}; run the same command again to continue") in err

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
