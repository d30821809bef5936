"""``ecpid audit``: judge the claims of a claims file over seeds on every plant."""

from __future__ import annotations

import argparse
import sys

from ecpid.cli import common
# Constants only (no simulation code): the choices and defaults shown in --help.
from ecpid.studies.audit.defaults import DEFAULT_OUT
from ecpid.studies.backends import BACKENDS




def cmd_audit(args) -> int:
    """Validate everything, run what is not stored, print each verdict and where the report is."""
    common.start_workers_early(args.jobs, args.backend)
    from ecpid.studies.audit.plan import audit

    try:
        result = audit(args.claims, seeds=args.seeds, jobs=args.jobs, backend=args.backend, out=args.out,
                       force=args.force, progress=not args.quiet)
    except KeyboardInterrupt as stop:
        return common.interrupted("audit", stop, "finished runs are stored")
    print(f"{result.claims.name}: {len(result.verdicts)} verdicts over {result.claims.seeds} seeds "
          f"({result.computed} runs computed, {result.cached} stored before"
          + (f", {result.failed} failed" if result.failed else "") + f") in {result.wall_time_s:.0f} s")
    common.print_verdicts(result.verdicts)
    if result.failed:
        print(f"ecpid: {result.failed} runs failed and are left out of the verdicts; running the audit "
              "again retries them", file=sys.stderr)
    if result.claims.file.studies:
        print(f"note: its [studies] tables ({', '.join(result.claims.file.studies)}) are run by "
              "`ecpid reproduce`, not by the audit")
    print(f"report: {result.files['report']}\nverdicts: {result.files['verdicts']}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``audit`` subcommand to the ``ecpid`` parser."""
    p = subparsers.add_parser(
        "audit", help="judge a claims file's claims over seeds on every plant; write verdicts and a report",
        description="Run every scenario a claims file uses over seeds 0..N-1 on each of its plants "
                    "(stored: running it again reuses the runs), judge each claim by its rule, and "
                    "write DIR/<name>/verdicts.json, values.json and report.md with figures.")
    p.add_argument("claims", metavar="FILE", help="claims file (.toml), or the name of a shipped one")
    p.add_argument("--seeds", type=int, metavar="N", help="seeds 0..N-1 (default: the file's, else 20)")
    p.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default: all cores)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool (default) or ray")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default: {DEFAULT_OUT})")
    p.add_argument("--force", action="store_true",
                   help="audit into a folder holding another claims file's audit (its stored runs are "
                        "kept and reused; default: refuse)")
    common.add_quiet_option(p)
    p.set_defaults(handler=cmd_audit)
    return p
