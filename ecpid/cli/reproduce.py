"""``ecpid reproduce``: run the paper's experiments on both plants and write the report."""

from __future__ import annotations

import argparse
import sys

from ecpid.cli import common
# Constants only (no simulation code): the choices and defaults shown in --help.
from ecpid.studies.backends import BACKENDS
from ecpid.studies.reproduce.settings import DEFAULT_OUT, DEFAULT_SEEDS, QUICK_SEEDS


def cmd_reproduce(args) -> int:
    """Check the settings and the output folder, run everything, write and print the verdicts."""
    from ecpid.studies.reproduce.plan import reproduce
    from ecpid.studies.reproduce.report import write_report
    from ecpid.studies.reproduce.settings import make_settings, prepare_output

    settings = make_settings(out=args.out, seeds=args.seeds, jobs=args.jobs, backend=args.backend,
                             quick=args.quick)
    prepare_output(settings)  # before any computing
    try:
        rep = reproduce(settings, progress=not args.quiet)
    except KeyboardInterrupt:
        print("ecpid: reproduce interrupted; finished sweep runs are stored, run the same command "
              "again to complete it", file=sys.stderr)
        return 130
    path = write_report(rep)
    print(f"report: {path} ({rep.wall_time_s:.0f} s)")
    for verdict in rep.verdicts:
        print(f"  {verdict.controller}: {verdict.statement}: {verdict.verdict}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``reproduce`` subcommand to the ``ecpid`` parser."""
    p = subparsers.add_parser(
        "reproduce", help="run the paper's experiments on the ideal twin and MuJoCo; write a report",
        description="Run Table 2, the pan-tilt RMS, seed robustness, tau/rho0 sensitivity and "
                    "noise robustness on the ideal twin and under MuJoCo, and write DIR/report.md "
                    "with figures and verdicts. Sweeps are stored: running it again resumes.")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--seeds", type=int, metavar="N",
                   help=f"seeds of the robustness sweep (default: {DEFAULT_SEEDS}, --quick: {QUICK_SEEDS})")
    p.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default: all cores)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local process pool (default) or ray")
    p.add_argument("--quick", action="store_true",
                   help="reduced version: few seeds, 2 x 2 grid, 2 noise levels")
    common.add_quiet_option(p)
    p.set_defaults(handler=cmd_reproduce)
    return p
