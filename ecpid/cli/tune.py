"""``ecpid tune``: search a controller's parameters with Optuna, print the default-versus-tuned
comparison and where the overlay, the trials and the summary are."""

from __future__ import annotations

import argparse
import sys

from ecpid.cli import common
from ecpid.errors import ConfigError
from ecpid.studies.tune.defaults import (DEFAULT_OBJECTIVE, DEFAULT_OUT, DEFAULT_SEEDS, DEFAULT_TRIALS,
                                         OBJECTIVES, OVERSHOOT_WEIGHT)


def cmd_tune(args) -> int:
    """Run the study, print its best trial and the comparison; 130 on Ctrl-C."""
    common.start_workers_early(args.workers)
    from ecpid.studies.tune.study import tune

    try:
        result = tune(args.scenario, args.controller, name=args.name, objective=args.objective,
                      trials=args.trials, seeds=args.seeds, storage=args.storage, study=args.study,
                      jobs=args.jobs, workers=args.workers, out=args.out, sampler_seed=args.sampler_seed,
                      overrides=common.overrides(args), overlays=args.overlay or [], params=args.param,
                      progress=not args.quiet)
    except KeyboardInterrupt as stop:
        return common.interrupted("tune", stop, "the study is saved")
    except ConfigError as error:
        if error.argument == "params":  # the library's list, given one --param at a time
            error.argument = "--param"
        raise
    print(f"\n{result.scenario}: {result.trials_finished} trials finished in study '{result.study_name}'; "
          f"best #{result.best_number}, {result.objective} = {result.best_value:.6g}")
    print(f"median over seeds {result.seeds[0]}..{result.seeds[-1]}:")
    print(result.table())
    if result.all_diverged:
        print(f"warning: every one of the {result.trials_finished} finished trials diverged at every "
              f"seed; {result.overlay_path} holds the trial that diverged latest, not a working "
              f"tuning (its header says so)", file=sys.stderr)
    if result.tuned.value != result.best_value:
        print(f"warning: the overlay replays to {result.tuned.value!r}, not the best trial's "
              f"{result.best_value!r}", file=sys.stderr)
    print(f"overlay: {result.overlay_path}\ntrials: {result.history_path}\nsummary: {result.summary_path}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``tune`` command to the ``ecpid`` parser."""
    p = subparsers.add_parser(
        "tune", help="tune a controller's parameters with Optuna (resumable; writes a tuned overlay)",
        description="Minimise an objective over a controller's parameters with Optuna's seeded TPE "
                    "sampler; each trial is the median over seeds 0..K-1. The study is stored, so the "
                    "same command continues an interrupted one; --trials counts all finished trials.")
    p.add_argument("scenario", metavar="SCENARIO", help="shipped name or path to a .toml")
    p.add_argument("--controller", required=True, metavar="NAME", help="the scenario's controller to tune")
    p.add_argument("--name", metavar="NAME", help="name of the tuned controller (default: <controller>_tuned)")
    p.add_argument("--objective", choices=OBJECTIVES, default=DEFAULT_OBJECTIVE,
                   help="itae: normalised ITAE summed over loops; step: settling time + "
                        f"{OVERSHOOT_WEIGHT:g} s per %% overshoot (default: {DEFAULT_OBJECTIVE})")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS, metavar="N",
                   help=f"finished trials in total, including earlier runs (default: {DEFAULT_TRIALS})")
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="K",
                   help=f"each trial is the median over seeds 0..K-1 (default: {DEFAULT_SEEDS})")
    p.add_argument("--storage", metavar="FILE|URL",
                   help="Optuna storage: a journal file, or a database URL such as "
                        "sqlite:///study.db (default: DIR/<study>/study.journal)")
    p.add_argument("--study", metavar="NAME", help="study name (default: <scenario>-<name>-<objective>)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="trials asked of TPE at a time: part of what the study finds (default: 1)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="processes the trials' runs are shared out among: only how fast "
                        "(default: every core)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--sampler-seed", type=int, default=0, metavar="S", help="TPE sampler seed (default: 0)")
    common.add_scenario_options(p, seed=False)
    common.add_quiet_option(p)
    p.add_argument("--param", action="append", metavar="NAME",
                   help="search only these values (repeatable): <loop>.kp/ki/kd, tau, rho0_p/i/d, or an "
                        "option of a module:Class controller (default: all gains the class takes, "
                        "EC-PIDUNN's tau and rho0, a user class's float options)")
    p.set_defaults(handler=cmd_tune)
    return p
