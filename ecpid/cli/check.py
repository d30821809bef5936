"""``ecpid check``: run scenarios and check their ``[expect]`` bounds (exit 1 on failure)."""

from __future__ import annotations

import argparse

from ecpid.cli import common
from ecpid.cli.run import add_output_options, run_all


def cmd_check(args) -> int:
    from ecpid.sim.expectations import check_expectations, checks_made, format_failures
    from ecpid.sim.loading import shipped_scenarios

    if not args.scenarios:
        args.scenarios = list(shipped_scenarios())
    failed = 0
    for result in run_all(args, record=False):
        failures = check_expectations(result)
        divergence, bounds = checks_made(result)
        checked = (f"{divergence} divergence check{'s' * (divergence != 1)} and "
                   f"{bounds} metric bound{'s' * (bounds != 1)} checked")
        if failures:
            failed += 1
            print(f"\nFAILED {len(failures)} expectation{'s' * (len(failures) != 1)} of "
                  f"{result.scenario.name} ({checked}):")
            print(format_failures(failures))
        else:
            print(f"\n{result.scenario.name}: all expectations met ({checked})")
    return 1 if failed else 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "check", help="run scenarios and check their expectations (exit 1 on failure)",
        description="Run scenarios (no recording) and check each result against the scenario's "
                    "[expect] bounds; exit 1 if any fails. Every controller that runs must not "
                    "diverge unless its [expect.<controller>] says diverged = true (then it must "
                    "diverge); a controller whose divergence is not as expected fails and its "
                    "metric bounds are not checked. Impossible bounds (min > max) are bad input.")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="default: all shipped scenarios")
    common.add_run_options(p, out_default=None)
    add_output_options(p)
    p.set_defaults(handler=cmd_check)
    return p
