"""The search loop: TPE asks for a batch of trials, workers evaluate them, the study is told.

TPE runs in the calling process, which asks for ``jobs`` trials at a time (the constant
liar keeps them apart), waits for all of them and tells them in trial order, so a study
is reproducible bit for bit for a given ``jobs`` and sampler seed, and resuming an
interrupted study gives the trials an uninterrupted one would have: before each ask the
sampler is seeded from the sampler seed and the number of live (complete or running)
trials. ``trials`` means "until that many are finished in total"; a trial in flight when
the loop is interrupted is marked FAIL (not counted, not used by TPE) and its slot is
tried again. Processes sharing one storage count the trials running elsewhere towards
``trials``; each should have its own sampler seed so that their random start-up trials
differ. A study records its settings and refuses to continue with other ones.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable
from pathlib import Path

from ecpid.errors import ConfigError
from ecpid.interrupts import InterruptShield
from ecpid.sim.seeds import derive_seed
from ecpid.studies.tune.evaluation import Evaluation
from ecpid.studies.tune.outputs import history_rows, write_history
from ecpid.studies.tune.storage import Heartbeat
from ecpid.text import progress_bar

#: TPE's random start-up trials (Optuna's default).
N_STARTUP_TRIALS = 10
#: Seconds between rewrites of ``trials.csv`` while a study runs: it reads every trial
#: from the storage, about as long as a short trial's runs.
HISTORY_INTERVAL_S = 1.0
#: Seconds between looks at the storage while the study's last trials run in other processes.
WAIT_INTERVAL_S = 1.0
#: Seconds a process waits for the settings of a study another process has just made.
SETTINGS_WAIT_S = 2.0


def sampler(seed: int, slot: int):
    """The TPE sampler that asks for the trial in ``slot`` (live trials before it) of a
    study with sampler seed ``seed``."""
    import optuna  # slow to import: only a study loads it

    return optuna.samplers.TPESampler(seed=derive_seed(seed, "tune", str(slot)),
                                      n_startup_trials=N_STARTUP_TRIALS, multivariate=True,
                                      constant_liar=True)


def open_study(storage, name: str, settings: dict, sampler_seed: int):
    """Create or load the Optuna study ``name`` in ``storage``; ConfigError on argument
    ``study`` if it was made with other ``settings``."""
    import optuna  # slow to import: only a study loads it

    try:
        study = optuna.create_study(storage=storage, study_name=name, direction="minimize",
                                    sampler=sampler(sampler_seed, 0))
        stored = {}  # made here: only its maker writes the settings
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler(sampler_seed, 0))
        # Settings are written one by one: a process that made the study a moment ago may
        # still be writing them. Missing ones are waited for a while; then a study without
        # any (its maker stopped first) takes these, and one without some (made by an
        # earlier ecpid) is refused.
        stored = study.user_attrs
        deadline = time.monotonic() + SETTINGS_WAIT_S
        while any(k not in stored for k in settings) and time.monotonic() < deadline:
            time.sleep(0.05)
            stored = study.user_attrs
    if not stored:
        for key, value in settings.items():
            study.set_user_attr(key, value)
        return study
    differs = [k for k in settings if json.dumps(stored.get(k)) != json.dumps(settings[k])]
    if differs:
        raise ConfigError(f"study '{name}' was made with other settings ({', '.join(differs)}); "
                          "use another study name or output folder", argument="study")
    return study


def optimize(study, storage, space, evaluate: Callable[[list[dict]], list[Evaluation]], *,
             trials: int, jobs: int, sampler_seed: int, seeds: list[int], history_path: Path,
             progress: bool = False) -> None:
    """Ask, evaluate and tell batches of ``jobs`` trials until ``trials`` are complete.

    ``study`` is the Optuna study in ``storage`` (``open_study``), ``space`` its
    ``space.SearchSpace``; ``evaluate`` maps candidate tables (``space.entry``) to their
    evaluations, in order; ``seeds`` are the ones they run at.
    ``trials.csv`` is rewritten at ``history_path`` after a batch at most every
    ``HISTORY_INTERVAL_S``, and at the end (interrupted or not). A Ctrl-C fails the
    trials in flight and propagates.
    """
    from optuna.exceptions import UpdateFinishedTrialError  # slow to import: only a study loads it
    from optuna.storages import fail_stale_trials
    from optuna.trial import TrialState

    bar = progress_bar(trials, study.study_name, unit="trial", enabled=progress)
    distributions = space.distributions
    heartbeat = Heartbeat(storage)
    in_flight: list = []
    shield = InterruptShield()
    written = -HISTORY_INTERVAL_S
    complete = 0
    try:
        while True:
            with shield:  # a Ctrl-C here waits for the database write to finish
                fail_stale_trials(study)
                existing = study.get_trials(deepcopy=False)
                complete = sum(t.state == TrialState.COMPLETE for t in existing)
                running = sum(t.state == TrialState.RUNNING for t in existing)
                bar.update(min(complete, trials) - bar.n)  # update, not refresh: keeps the bar's delay
                if complete >= trials:
                    write_history(history_rows(study, space, seeds), history_path)  # its error is the study's
                    break
                room = trials - complete - running
                if room <= 0:  # the rest are running elsewhere; wait for them (or their heartbeat to stop)
                    time.sleep(WAIT_INTERVAL_S)
                    continue
                if not any(t.user_attrs.get("start") and t.state != TrialState.FAIL for t in existing):
                    study.enqueue_trial(space.start, user_attrs={"start": True})
                for i in range(min(jobs, room)):
                    # Seeded by the live trials before it: a resumed study asks what an
                    # uninterrupted one would have asked.
                    study.sampler = sampler(sampler_seed, complete + running + i)
                    trial = study.ask(distributions)
                    heartbeat.add(trial._trial_id)
                    in_flight.append(trial)
            evaluations = evaluate([space.entry(t.params) for t in in_flight])
            with shield:
                for trial, evaluation in zip(in_flight, evaluations):
                    heartbeat.discard(trial._trial_id)
                    try:
                        trial.set_user_attr("seeds", evaluation.seeds)
                        trial.set_user_attr("scores", evaluation.scores)
                        trial.set_user_attr("diverged", evaluation.diverged)
                        if any(evaluation.errors):
                            trial.set_user_attr("errors", evaluation.errors)
                    except UpdateFinishedTrialError:
                        # Failed meanwhile by another process, which saw its heartbeat stop (this
                        # one was suspended past the grace period): not counted, the slot is tried again.
                        continue
                    study.tell(trial, evaluation.value, skip_if_finished=True)
                in_flight = []
                if time.monotonic() - written >= HISTORY_INTERVAL_S:
                    write_history(history_rows(study, space, seeds), history_path)
                    written = time.monotonic()
    finally:
        with shield:  # a second Ctrl-C waits until what is stored is listed (trials.csv)
            for trial in in_flight:  # interrupted: these are not results
                with contextlib.suppress(Exception):
                    study.tell(trial, state=TrialState.FAIL)
            heartbeat.close()
            bar.close()
            if in_flight or complete < trials:  # interrupted or failed: what is stored so far
                with contextlib.suppress(Exception):
                    write_history(history_rows(study, space, seeds), history_path)
