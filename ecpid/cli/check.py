"""``ecpid check``: run scenarios and check their ``[expect]`` bounds (exit 1 on failure)."""

from __future__ import annotations

import argparse

from ecpid.cli import common
from ecpid.cli.run import add_output_options, run_all


def cmd_check(args) -> int:
    from ecpid.sim.expectations import check_expectations, format_failures
    from ecpid.sim.loading import shipped_scenarios

    if not args.scenarios:
        args.scenarios = list(shipped_scenarios())
    failed = 0
    for result in run_all(args, record=False):
        failures = check_expectations(result)
        if failures:
            failed += 1
            print(f"\nFAILED expectations of {result.scenario.name}:")
            print(format_failures(failures))
        else:
            print(f"\n{result.scenario.name}: all expectations met")
    return 1 if failed else 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("check", help="run scenarios and check their expectations (exit 1 on failure)")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="default: all shipped scenarios")
    common.add_run_options(p, out_default=None)
    add_output_options(p)
    p.set_defaults(handler=cmd_check)
    return p
