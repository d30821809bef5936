"""``ecpid reproduce``: the audit of the paper's claims file plus its studies, as one report."""

from __future__ import annotations

import argparse

from ecpid.cli import common
# Constants only (no simulation code): the choices and defaults shown in --help.
from ecpid.studies.backends import BACKENDS
from ecpid.studies.reproduce.settings import DEFAULT_CLAIMS, DEFAULT_OUT


def cmd_reproduce(args) -> int:
    """Check the settings, claims and output folder, run everything, write and print the verdicts."""
    common.start_workers_early(args.jobs, args.backend)
    from ecpid.studies.reproduce.plan import reproduce
    from ecpid.studies.reproduce.report import write_report
    from ecpid.studies.reproduce.settings import make_settings, prepare_output

    settings = make_settings(out=args.out, seeds=args.seeds, jobs=args.jobs, backend=args.backend,
                             quick=args.quick, claims=args.claims)
    prepare_output(settings)  # before any computing
    try:
        rep = reproduce(settings, progress=not args.quiet)
    except KeyboardInterrupt as stop:
        return common.interrupted("reproduce", stop, "finished sweep runs are stored")
    try:
        path = write_report(rep)
    except KeyboardInterrupt as stop:  # the figures take seconds: the runs are all stored by now
        return common.interrupted("reproduce", stop, f"every run is stored, and the report in {settings.out} "
                                  "was cut short")
    print(f"report: {path} ({rep.wall_time_s:.0f} s)")
    common.print_verdicts(rep.verdicts)
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``reproduce`` subcommand to the ``ecpid`` parser."""
    p = subparsers.add_parser(
        "reproduce", help="audit the paper's claims file and run its studies; write one report",
        description="Judge the paper's claims (scenarios/claims/ecpidunn_paper.toml) over seeds on every "
                    "plant, as `ecpid audit` does, and run the file's studies (Table 2, RMS, seeds, "
                    "tau/rho0, noise and disturbances, linear analysis, control periods); write "
                    "DIR/report.md with figures, verdicts.json and values.json. Runs are stored: "
                    "running it again resumes.")
    p.add_argument("--claims", default=DEFAULT_CLAIMS, metavar="FILE",
                   help=f"claims file with [studies] (default: the shipped {DEFAULT_CLAIMS})")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--seeds", type=int, metavar="N",
                   help="seeds 0..N-1 of every claim and study (default: the file's; --quick: its quick seeds)")
    p.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default: all cores)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local process pool (default) or ray")
    p.add_argument("--quick", action="store_true",
                   help="reduced version: the file's [studies.quick] seeds, grids and levels")
    common.add_quiet_option(p)
    p.set_defaults(handler=cmd_reproduce)
    return p
