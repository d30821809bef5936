"""The ``ecpid`` command line: ``list``, ``run``, ``check``."""

from __future__ import annotations

import argparse
import sys

from ecpid import __version__
from ecpid.errors import ConfigError, one_of, suggest


def _scenario_overrides(args) -> list[str]:
    overrides = list(args.set or [])
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.duration is not None:
        overrides.append(f"duration={args.duration}")
    return overrides


def load_scenarios(args):
    """The scenarios and controller selection that run-like commands were given
    (``run``, ``check``, ``sweep``): one way to read them, validated."""
    from ecpid.scenario import load_scenario

    scenarios = [load_scenario(name, _scenario_overrides(args), overlays=args.overlay)
                 for name in args.scenarios]
    wanted = None
    if args.controllers:
        wanted = [c.strip() for c in args.controllers.split(",") if c.strip()]
        for s in scenarios:
            for c in wanted:
                if c not in s.controllers:
                    raise ConfigError(f"unknown controller '{c}'{suggest(c, s.controllers)}; "
                                      f"allowed: {one_of(s.controllers)}", source=s.source,
                                      key="--controllers")
    return scenarios, wanted


def _progress_bar(scenario, controllers):
    from tqdm import tqdm

    n = len(controllers or scenario.controllers) * scenario.n_control_steps
    # delay: only runs longer than a few seconds show a bar.
    return tqdm(total=n, desc=scenario.name, unit="step", delay=2.0, leave=False,
                file=sys.stderr, dynamic_ncols=True)


def cmd_list(args) -> int:
    from ecpid.scenario import load_scenario, shipped_scenarios

    names = shipped_scenarios()
    width = max(map(len, names), default=0)
    for name in names:
        print(f"{name.ljust(width)}  {load_scenario(name).description}")
    return 0


def _run_all(args, *, record: bool):
    from ecpid.job import execute, prepare_output
    from ecpid.results import format_table

    scenarios, wanted = load_scenarios(args)
    if args.out is not None:
        for s in scenarios:  # every output folder is checked before anything runs
            prepare_output(args.out, s)
    results = []
    for s in scenarios:
        bar = _progress_bar(s, wanted)
        try:
            result = execute(s, args.out, record=record, controllers=wanted, progress=bar.update)
        finally:
            bar.close()
        print(f"\n{s.name} (seed {s.seed})")
        print(format_table(result))
        if args.out is not None:
            print(f"results: {args.out}/{s.name}/results.json"
                  + (f"\nrecording: {args.out}/{s.name}/recording.rrd" if record else ""))
        results.append(result)
        if result.interrupted:
            print("ecpid: interrupted; results so far are saved", file=sys.stderr)
            raise SystemExit(130)
    return results


def cmd_run(args) -> int:
    _run_all(args, record=not args.no_record)
    return 0


def cmd_check(args) -> int:
    from ecpid.results import check_expectations, format_failures
    from ecpid.scenario import shipped_scenarios

    if not args.scenarios:
        args.scenarios = list(shipped_scenarios())
    failed = 0
    for result in _run_all(args, record=False):
        failures = check_expectations(result)
        if failures:
            failed += 1
            print(f"\nFAILED expectations of {result.scenario.name}:")
            print(format_failures(failures))
        else:
            print(f"\n{result.scenario.name}: all expectations met")
    return 1 if failed else 0


def add_run_options(p: argparse.ArgumentParser, *, out_default: str | None) -> None:
    """The options every run-like command shares (``run``, ``check``, ``sweep``)."""
    p.add_argument("--out", default=out_default, metavar="DIR",
                   help=f"output folder (default: {out_default})" if out_default else
                   "output folder (default: none, nothing is written)")
    p.add_argument("--controllers", metavar="A,B", help="run only these controllers")
    p.add_argument("--seed", type=int, help="override the scenario seed")
    p.add_argument("--duration", type=float, metavar="S", help="override the duration (s)")
    p.add_argument("--set", action="append", metavar="KEY.PATH=VALUE",
                   help="override any scenario value (validated like the file); repeatable")
    p.add_argument("--overlay", action="append", metavar="FILE",
                   help="TOML file merged on top of the scenario (e.g. tuned gains); repeatable")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ecpid",
        description="Physics validation testbed for the EC-PIDUNN controller (MuJoCo + Rerun).",
    )
    parser.add_argument("--version", action="version", version=f"ecpid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("list", help="list the shipped scenarios")
    p.set_defaults(handler=cmd_list)

    p = sub.add_parser("run", help="run scenarios headless; write results.json and recording.rrd")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="shipped name or path to a .toml")
    add_run_options(p, out_default="runs")
    p.add_argument("--no-record", action="store_true", help="do not write recording.rrd")
    p.set_defaults(handler=cmd_run)

    p = sub.add_parser("check", help="run scenarios and check their expectations (exit 1 on failure)")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="default: all shipped scenarios")
    add_run_options(p, out_default=None)
    p.set_defaults(handler=cmd_check)
    from ecpid import sweep
    sweep.add_parser(sub)
    from ecpid.viewer import add_view_parser
    add_view_parser(sub)
    from ecpid import reproduce
    reproduce.add_parser(sub)
    from ecpid import tune
    tune.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.handler(args)
    except ConfigError as error:
        print(f"ecpid: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ecpid: interrupted", file=sys.stderr)
        return 130
