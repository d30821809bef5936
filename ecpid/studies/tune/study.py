"""``tune``: one resumable tuning study, from the scenario to the tuned overlay and its check.

``tune(scenario, controller)`` searches the controller's parameters (``space``) for the
smallest objective (``objectives``) in a stored Optuna study (``storage``, ``optimize``)
and writes the files of ``outputs`` into ``<out>/<study>/``. A trial runs a candidate at
each seed (:func:`evaluate`, :class:`TrialRunner`; the median of ``evaluation``), with
``jobs`` > 1 in worker processes (own interpreters, so MuJoCo runs in parallel; Optuna's
thread-based ``n_jobs`` would not). At the end the source controller as shipped and the
tuned one loaded through the overlay run at the same seeds: :meth:`TuneResult.table`
compares them.
"""

from __future__ import annotations

import functools
import hashlib
import json
import re
import shlex
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ecpid.checks import check_positive_int
from ecpid.errors import ConfigError, Interrupted, checked
from ecpid.files import output_folder, write_atomic, write_json
from ecpid.resources import __version__, mujoco_version
from ecpid.sim.loading import check_list, kept_by_merge, override_texts, scenario_name
from ecpid.experiment.runner import random_parts, run_batch, with_seed
from ecpid.studies.backends import default_jobs
from ecpid.sim.scenario import load_scenario
from ecpid.sim.schema import ControllerEntry, Scenario
from ecpid.studies.tune.defaults import DEFAULT_OBJECTIVE, DEFAULT_OUT, DEFAULT_SEEDS, DEFAULT_TRIALS
from ecpid.studies.tune.evaluation import Evaluation, Scored, Workers, collect, run_seeds
from ecpid.studies.tune.objectives import ERROR_SCORE, check_objective, score
from ecpid.studies.tune.optimize import open_study, optimize
from ecpid.studies.tune.outputs import COMPARISON_METRICS, evaluation_summary, overlay_text
from ecpid.studies.tune.space import SearchSpace
from ecpid.studies.tune.storage import default_storage, open_storage, quiet_optuna
from ecpid.text import format_number, layout_table


@dataclass
class TuneResult:
    """What a ``tune`` call produced; its files are in ``folder``."""

    study_name: str
    storage: str
    folder: Path
    scenario: str
    controller: str
    name: str
    objective: str
    seeds: list[int]
    loops: list[str]
    trials_finished: int
    best_number: int
    best_value: float
    best_params: dict[str, float]
    entry: dict
    overlay_path: Path
    history_path: Path
    summary_path: Path
    default: Evaluation
    tuned: Evaluation
    all_diverged: bool = False  # every finished trial diverged at every seed: nothing was tuned

    def table(self) -> str:
        """Default-versus-tuned table: objective, diverged seeds and median metrics per loop."""
        k = len(self.seeds)
        header = ["loop", "metric", f"{self.controller} (default)", f"{self.name} (tuned)"]
        rows = [["-", f"{self.objective} objective", format_number(self.default.value),
                 format_number(self.tuned.value)],
                ["-", "diverged seeds", f"{sum(self.default.diverged)}/{k}", f"{sum(self.tuned.diverged)}/{k}"]]
        for loop in self.loops:
            for metric in COMPARISON_METRICS:
                rows.append([loop, metric, format_number(self.default.median(loop, metric)),
                             format_number(self.tuned.median(loop, metric))])
        return layout_table(header, rows)


def evaluate(scenario: Scenario, controller: str, seeds: Sequence[int], objective: str, *,
             workers: Workers | None = None) -> Evaluation:
    """Run ``controller`` of ``scenario`` at each seed (in memory, in lockstep; shared out
    among ``workers`` if given) and score the runs. A run that raises scores
    ``ERROR_SCORE`` with its error kept; a Ctrl-C raises KeyboardInterrupt (a partial run
    is not a result)."""
    started = time.perf_counter()
    run = run_seeds(list(seeds), alike=not random_parts(scenario, controller))
    runs = [(scenario, controller, int(seed)) for seed in run]
    score = functools.partial(score_runs, objective=objective)
    scored = score(runs) if workers is None or len(runs) == 1 else workers.share(score, runs)
    return collect(list(seeds), scored, time.perf_counter() - started)


def score_runs(runs: Sequence[tuple[Scenario, str, int]], objective: str) -> list[Scored]:
    """``(scenario, controller, seed)`` runs in lockstep (``experiment.runner.run_batch``),
    each scored; a run that raised scores ``ERROR_SCORE`` with its error."""
    results = run_batch([(with_seed(scenario, seed), controller) for scenario, controller, seed in runs])
    scored = []
    for (scenario, controller, _), result in zip(runs, results):
        if isinstance(result, Exception):  # a bad trial must not end the study
            scored.append(Scored(ERROR_SCORE, False, f"{type(result).__name__}: {result}", {}))
            continue
        run = result.runs[controller]
        try:
            value, error_text = score(result.scenario, run, objective), None
        except Exception as error:
            value, error_text = ERROR_SCORE, f"{type(error).__name__}: {error}"
        scored.append(Scored(value, run.diverged, error_text, run.metrics))
    return scored


@dataclass(frozen=True)
class TrialRunner:
    """Runs candidate tables (``[controllers.<name>]`` as dicts) as controller ``name`` of
    ``scenario``, each at a seed, and scores them; picklable, for worker processes."""

    scenario: Scenario
    name: str
    objective: str

    def __call__(self, pairs: list[tuple[dict, int]]) -> list[Scored]:
        """The pairs' scores, in order; a bad value fails its runs, not the call."""
        return score_runs([(self._candidate(entry), self.name, seed) for entry, seed in pairs], self.objective)

    def alike(self, entry: dict) -> bool:
        """Whether the candidate's runs are the same at every seed (it has no random parts:
        ``experiment.runner.random_parts``); False for a table that does not validate,
        whose runs then fail one by one."""
        try:
            return not random_parts(self._candidate(entry), self.name)
        except (ValueError, ConfigError):
            return False

    def _candidate(self, entry: dict) -> Scenario:
        """The scenario with ``entry`` as controller ``name``."""
        candidate = ControllerEntry.model_validate(entry)  # values are checked when the run builds it
        return self.scenario.model_copy(update={"controllers": {**self.scenario.controllers, self.name: candidate}})


def tune(
    scenario: str | Path,
    controller: str,
    *,
    name: str | None = None,
    objective: str = DEFAULT_OBJECTIVE,
    trials: int = DEFAULT_TRIALS,
    seeds: int = DEFAULT_SEEDS,
    storage: str | None = None,
    study: str | None = None,
    jobs: int = 1,
    workers: int | None = None,
    out: str | Path = DEFAULT_OUT,
    sampler_seed: int = 0,
    overrides: Mapping[str, Any] | Sequence[str] = (),
    overlays: Sequence[str | Path] = (),
    params: Sequence[str] | None = None,
    command: str | None = None,
    progress: bool = False,
) -> TuneResult:
    """Tune ``controller`` of ``scenario`` until ``trials`` trials are finished in the study,
    then write ``tuned.toml``, ``trials.csv`` and ``summary.json`` and compare default and tuned.

    The scenario is loaded like ``ecpid run`` loads it, with ``overrides`` (``key.path=value``
    texts or a mapping) and ``overlays``. Each trial is the median of the ``objective`` over
    seeds ``0..seeds-1``; ``jobs`` trials are asked of TPE at a time (it sets what the study
    finds), their runs shared out among ``workers`` processes (default: every core; it
    changes only how fast); ``sampler_seed`` seeds TPE.
    The study is ``study`` (default ``<scenario>-<name>-<objective>``) in ``storage`` (a
    journal file path or an SQLAlchemy URL, default ``<out>/<study>/study.journal``:
    ``storage.default_storage``); the tuned controller is
    ``name`` (default ``<controller>_tuned``). The overlay's header records ``command``, by
    default the ``ecpid tune`` command line of these arguments (:func:`tune_command`).
    ``params`` names the values searched (``<loop>.kp``, ``tau``, a user class's option;
    default: every loop gain the class takes, EC-PIDUNN's ``tau`` and ``rho0``, and every
    float option of a user's class). ``progress`` shows a bar on stderr. Bad arguments are ConfigErrors naming them;
    Ctrl-C fails the trials in flight, writes ``trials.csv`` and raises KeyboardInterrupt.
    """
    import optuna  # slow to import: only a study loads it

    for argument, value in (("trials", trials), ("seeds", seeds), ("jobs", jobs),
                            *((("workers", workers),) if workers is not None else ())):
        checked(argument, check_positive_int, value)
    if isinstance(sampler_seed, bool) or not isinstance(sampler_seed, int) or sampler_seed < 0:
        raise ConfigError(f"must be an integer >= 0 (got {sampler_seed!r})", argument="sampler_seed")
    texts = override_texts(overrides)
    scenario = scenario_name(scenario)
    if params is not None:
        check_list("params", params, "tunable names")
    base = load_scenario(scenario, texts, overlays=list(overlays))
    check_objective(base, objective)
    space = SearchSpace(base, controller, params)
    name = name or f"{controller}_tuned"
    if name == controller:
        raise ConfigError(f"the tuned controller needs a name other than '{controller}'", argument="name")
    _check_name_free(base, controller, name, space)
    if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
        raise ConfigError(f"must be letters, digits, '_' or '-', got '{name}'", argument="name")
    seed_list = list(range(seeds))
    study_name = study or f"{base.name}-{name}-{objective}"
    folder = _study_folder(out, study_name)
    storage = storage or default_storage(folder)
    quiet_optuna()
    opened = open_storage(storage)

    settings = {"scenario": base.name, "scenario_fingerprint": _fingerprint(base, controller),
                "controller": controller, "name": name, "objective": objective, "seeds": seed_list,
                "space": space.describe()}
    optuna_study = open_study(opened, study_name, settings, sampler_seed)
    runner = TrialRunner(base, name, objective)
    history_path = folder / "trials.csv"
    with Workers(workers or default_jobs(), runner, seed_list) as pool:
        try:
            optimize(optuna_study, opened, space, pool.map, trials=trials, jobs=jobs, sampler_seed=sampler_seed,
                     seeds=seed_list, history_path=history_path, progress=progress)
        except KeyboardInterrupt:
            stored = len(optuna_study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
            raise Interrupted(f"{stored} of {trials} trials are stored in {storage}, and listed in "
                              f"{history_path}") from None
        # The default and the tuned controller are evaluated on the study's workers too.
        best = optuna_study.best_trial
        entry = space.entry(best.params)
        complete = optuna_study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        finished = len(complete)
        all_diverged = all(all(t.user_attrs.get("diverged") or [False]) for t in complete)
        overlay_path = folder / "tuned.toml"
        warning = [f"WARNING: every one of the {finished} finished trials diverged at every seed: these",
                   "values are the trial that diverged latest, not a working tuning."] if all_diverged else []
        header = [*warning,
            f"Tuned by ecpid tune (ecpid {__version__}, optuna {optuna.__version__}, MuJoCo {mujoco_version()}):",
            f"controller '{name}' is '{controller}' of {base.name} with the best of {finished} finished",
            f"trials (#{best.number}): objective '{objective}' = {best.value!r},",
            f"the median over seeds {seed_list[0]}..{seed_list[-1]}. Command:",
            "  " + (command or tune_command(scenario, controller, name=name, objective=objective, trials=trials,
                                            seeds=seeds, jobs=jobs, sampler_seed=sampler_seed,
                                            overrides=texts, overlays=overlays, params=params)),
            f"Run it: ecpid run {scenario} --overlay THIS_FILE --controllers {name}"
            + (" (with the same --set/--overlay options)" if texts or overlays else ""),
        ]
        write_atomic(overlay_path, overlay_text(name, entry, header))

        default = evaluate(base, controller, seed_list, objective, workers=pool)
        replay = load_scenario(scenario, texts, overlays=[*overlays, overlay_path])
        tuned = evaluate(replay, name, seed_list, objective, workers=pool)
        result = TuneResult(
            study_name=study_name, storage=storage, folder=folder, scenario=base.name,
            controller=controller, name=name, objective=objective, seeds=seed_list, loops=list(base.loops),
            trials_finished=finished, best_number=best.number, best_value=float(best.value),
            best_params=space.values(best.params), entry=entry, overlay_path=overlay_path,
            history_path=history_path, summary_path=folder / "summary.json", default=default, tuned=tuned,
            all_diverged=all_diverged)
        summary = {
            "study": study_name, "storage": storage, **settings, "trials_finished": finished,
            "sampler_seed": sampler_seed, "all_trials_diverged": all_diverged,
            "best": {"number": best.number, "value": best.value, "params": result.best_params},
            "default": evaluation_summary(default, result.loops),
            "tuned": evaluation_summary(tuned, result.loops),
        }
        write_json(result.summary_path, summary)
    return result


def tune_command(scenario: str | Path, controller: str, *, name: str, objective: str, trials: int, seeds: int,
                 jobs: int = 1, sampler_seed: int = 0, overrides: Sequence[str] = (),
                 overlays: Sequence[str | Path] = (), params: Sequence[str] | None = None) -> str:
    """The ``ecpid tune`` command line that reproduces a study (where it is stored aside)."""
    parts = ["ecpid", "tune", str(scenario), "--controller", controller, "--name", name,
             "--objective", objective, "--trials", str(trials), "--seeds", str(seeds)]
    if jobs != 1:
        parts += ["--jobs", str(jobs)]
    if sampler_seed != 0:
        parts += ["--sampler-seed", str(sampler_seed)]
    for o in overrides:
        parts += ["--set", o]
    for o in overlays:
        parts += ["--overlay", str(o)]
    for p in params or ():
        parts += ["--param", p]
    return shlex.join(parts)


def _check_name_free(scenario: Scenario, controller: str, name: str, space: SearchSpace) -> None:
    """ConfigError on argument ``name`` unless the overlay's ``[controllers.<name>]`` will
    be the tuned table exactly: an entry of that name in ``scenario`` is merged with it, so
    one of another kind, or one setting what the table leaves out, would not be replaced."""
    taken = scenario.controllers.get(name)
    if taken is None:
        return
    kind = scenario.controllers[controller].kind
    if taken.kind != kind:
        raise ConfigError(f"'{name}' is the scenario's {taken.kind} controller; the tuned {kind} controller "
                          f"needs a name of its own (or of a {kind} entry, which it then replaces)",
                          argument="name")
    kept = kept_by_merge(taken.model_dump(mode="json"), space.entry(space.start))
    if kept:
        raise ConfigError(f"the scenario's '{name}' sets {', '.join(kept)}, which the tuned table leaves out "
                          "and its overlay would keep; tune them too (--param) or give another name",
                          argument="name")


def _study_folder(out: str | Path, study: str) -> Path:
    """``out/study``, created and proven writable; ConfigError on argument ``study`` for a
    name that is no plain folder name."""
    try:
        return output_folder(out, study)
    except ConfigError as error:
        if error.argument == "name":  # output_folder's own argument: here the study's name
            raise ConfigError(error.message, argument="study") from None
        raise


def _fingerprint(scenario: Scenario, controller: str) -> str:
    """A hash of everything in ``scenario`` that a trial's runs depend on (16 hex digits)."""
    dump = scenario.model_dump(mode="json", exclude={"controllers", "expect"})
    dump["source_controller"] = scenario.controllers[controller].model_dump(mode="json")
    return hashlib.sha256(json.dumps(dump, sort_keys=True).encode()).hexdigest()[:16]
