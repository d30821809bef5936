"""What the run-like commands share: their options, reading them, the progress bar, and
the early start of their workers."""

from __future__ import annotations

import argparse
import sys

from ecpid.studies.backends import default_jobs, start_worker_server


def add_run_options(p: argparse.ArgumentParser, *, out_default: str | None) -> None:
    """The options every run-like command shares (``run``, ``check``, ``sweep``)."""
    p.add_argument("--out", default=out_default, metavar="DIR",
                   help=f"output folder (default: {out_default})" if out_default else
                   "output folder (default: none, nothing is written)")
    p.add_argument("--controllers", metavar="A,B", help="run only these controllers")
    add_scenario_options(p)
    add_quiet_option(p)


def add_quiet_option(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bars (they are shown only on a terminal anyway)."""
    p.add_argument("--quiet", action="store_true",
                   help="no progress bars on stderr (they are shown only where stderr is a terminal)")


def add_scenario_options(p: argparse.ArgumentParser, *, seed: bool = True) -> None:
    """``--seed``, ``--duration``, ``--set`` and ``--overlay``: how a scenario is changed."""
    if seed:
        p.add_argument("--seed", type=int, help="override the scenario seed")
    p.add_argument("--duration", type=float, metavar="S", help="override the duration (s)")
    p.add_argument("--set", action="append", metavar="KEY.PATH=VALUE",
                   help="override any scenario value (validated like the file); repeatable")
    p.add_argument("--overlay", action="append", metavar="FILE",
                   help="TOML file merged on top of the scenario (e.g. tuned gains); repeatable")


def overrides(args) -> list[str]:
    """``--set`` values, then ``--seed`` and ``--duration`` as overrides of the same kind."""
    texts = list(args.set or [])
    if getattr(args, "seed", None) is not None:
        texts.append(f"seed={args.seed}")
    if args.duration is not None:
        texts.append(f"duration={args.duration}")
    return texts


def controller_names(args) -> list[str] | None:
    """``--controllers A,B`` as names (None: all); ``--controllers ""`` is an empty list,
    which the library refuses."""
    if args.controllers is None:
        return None
    return [c.strip() for c in args.controllers.split(",") if c.strip()]


def print_verdicts(verdicts) -> None:
    """One line per verdict of an audit: ``  claim (controller)  verdict``, aligned."""
    width = max((len(f"{v.id} ({v.target.controller})") for v in verdicts), default=0)
    for v in verdicts:
        print(f"  {f'{v.id} ({v.target.controller})':<{width}}  {v.verdict}")


def interrupted(command: str, stop: KeyboardInterrupt, stored: str) -> int:
    """Say that ``command`` was interrupted and what it had stored (the study's own words
    where it says, :class:`ecpid.errors.Interrupted`, else ``stored``); exit status 130."""
    print(f"ecpid: {command} interrupted; {getattr(stop, 'saved', None) or stored}; run the same command "
          "again to continue", file=sys.stderr)
    return 130


def start_workers_early(jobs: int | None, backend: str = "local") -> None:
    """Where this command will open a local pool of several workers (``jobs`` of them, None
    for every core), start the server they fork from now, ignoring Ctrl-C (the command's
    to handle): its imports (1-2 s) then run beside this process's own, not after the
    first runs are sent."""
    if backend == "local" and (jobs or default_jobs()) > 1:
        start_worker_server(ignoring_ctrl_c=True)
