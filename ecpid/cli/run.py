"""``ecpid run``: run scenarios headless, print their table, write results and recordings."""

from __future__ import annotations

import argparse
import sys

from ecpid.cli import common


def live_view(args) -> str | None:
    """Where ``--view`` / ``--connect`` stream the recording: ``"spawn"``, a URL, or None."""
    from ecpid.errors import ConfigError
    from ecpid.recording.recorder import check_view
    from ecpid.recording.viewer import has_display

    if getattr(args, "connect", None) is not None:
        return check_view(args.connect, argument="connect")
    if not getattr(args, "view", False):
        return None
    if not has_display():
        raise ConfigError("no display to open a viewer on: stream to a viewer elsewhere with "
                          "--connect rerun+http://HOST:PORT/proxy, or look at the recording afterwards "
                          "with `ecpid view --web`", argument="view")
    return "spawn"


def run_all(args, *, record: bool):
    """Load every scenario named on the command line (all checked, and every output
    folder proven writable, before anything runs), run each and print its table."""
    from ecpid.errors import ConfigError
    from ecpid.files import output_folder
    from ecpid.sim.runner import run_scenario, select_controllers
    from ecpid.sim.scenario import load_scenario
    from ecpid.text import progress_bar

    scenarios = [load_scenario(name, common.overrides(args), overlays=args.overlay)
                 for name in args.scenarios]
    wanted = common.controller_names(args)
    selections = [select_controllers(s, wanted) for s in scenarios]
    view = live_view(args)
    follow = getattr(args, "follow", None)
    for names in selections if follow is not None else ():
        if follow not in names:
            raise ConfigError(f"'{follow}' is not among the controllers that run: "
                              f"{', '.join(map(repr, names))}", argument="follow")
    if args.out is not None:
        for s in scenarios:
            output_folder(args.out, s.name)
    results = []
    for s, names in zip(scenarios, selections):
        bar = progress_bar(len(names) * s.n_control_steps, s.name, unit="step")
        try:
            result = run_scenario(s, names, out=args.out, recording=record and args.out is not None or None,
                                  progress=bar.update, view=view,
                                  recording_options={"follow": follow} if follow is not None else None)
        finally:
            bar.close()
        print(f"\n{s.name} (seed {s.seed})")
        print(result.table())
        if args.out is not None:
            print(f"results: {args.out}/{s.name}/results.json"
                  + (f"\nrecording: {args.out}/{s.name}/recording.rrd" if record else ""))
        results.append(result)
        if result.interrupted:
            print("ecpid: interrupted; results so far are saved", file=sys.stderr)
            raise SystemExit(130)
    return results


def cmd_run(args) -> int:
    run_all(args, record=not args.no_record)
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("run", help="run scenarios headless; write results.json and recording.rrd")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="shipped name or path to a .toml")
    common.add_run_options(p, out_default="runs")
    p.add_argument("--no-record", action="store_true", help="do not write recording.rrd")
    live = p.add_mutually_exclusive_group()
    live.add_argument("--view", action="store_true",
                      help="spawn a Rerun viewer and stream the recording to it as the run goes")
    live.add_argument("--connect", metavar="URL",
                      help="stream the recording as the run goes to a Rerun viewer at URL "
                           "(rerun+http://HOST:PORT/proxy)")
    p.add_argument("--follow", metavar="CONTROLLER",
                   help="the controller whose car the 3D view follows (default: the first)")
    p.set_defaults(handler=cmd_run)
    return p
