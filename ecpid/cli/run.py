"""``ecpid run``: run scenarios headless, print their table, write results and recordings."""

from __future__ import annotations

import argparse
import sys

from ecpid.cli import common
from ecpid.errors import ConfigError, Interrupted


def live_view(args) -> str | None:
    """Where ``--view`` / ``--connect`` stream the recording: ``"spawn"``, a URL, or None."""
    from ecpid.recording.options import check_live_view
    from ecpid.recording.viewer import has_display

    if getattr(args, "connect", None) is not None:
        return check_live_view(args.connect, argument="connect")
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
    from ecpid.files import output_folder
    from ecpid.experiment.runner import run_scenario, select_controllers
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
    options = camera_options(getattr(args, "camera", None))
    if follow is not None:
        options["follow"] = follow
    results = []
    for s, names in zip(scenarios, selections):
        bar = progress_bar(len(names) * s.n_control_steps, s.name, unit="step", enabled=not args.quiet)
        try:
            result = run_scenario(s, names, out=args.out, overwrite=args.force,
                                  traces=not args.no_traces, recording=record and args.out is not None or None,
                                  recording_options=options, progress=bar.update, view=view,
                                  notify=lambda message, bar=bar: (bar.clear(), _say(message)))
        except Interrupted as stop:  # in its recording, after the run had finished and was saved
            bar.close()
            print(f"ecpid: {s.name} interrupted: {stop.saved}", file=sys.stderr)
            raise SystemExit(130) from None
        except KeyboardInterrupt:
            bar.close()
            done = f"; the {len(results)} scenarios before it are saved" if results else ""
            print(f"ecpid: interrupted while setting up {s.name}: nothing of it was run{done}", file=sys.stderr)
            raise SystemExit(130) from None
        finally:
            bar.close()
        print(f"\n{s.name} (seed {s.seed})")
        print(result.table())
        if result.folder is not None:
            print(f"results: {result.folder / 'results.json'}"
                  + ("" if args.no_traces else f"\ntraces: {result.folder / 'traces.parquet'}")
                  + (f"\nrecording: {result.folder / 'recording.rrd'}" if record else ""))
        results.append(result)
        if result.interrupted:
            print("ecpid: interrupted; results so far are saved", file=sys.stderr)
            raise SystemExit(130)
    return results


def add_output_options(p: argparse.ArgumentParser) -> None:
    """How a run's files are written: ``--no-traces`` and ``--force``."""
    p.add_argument("--no-traces", action="store_true", help="do not write traces.parquet")
    p.add_argument("--force", action="store_true",
                   help="write into OUT/<scenario> even if it holds an earlier run (default: a new "
                        "folder OUT/<scenario>-2, -3, ...)")


def _say(message: str) -> None:
    print(f"ecpid: {message}", file=sys.stderr, flush=True)


def camera_options(camera: str | None) -> dict:
    """Recorder options of ``--camera off|RATE`` (RATE in Hz)."""
    if camera is None:
        return {}
    if camera == "off":
        return {"cameras": ()}
    try:
        rate = float(camera)
    except ValueError:
        rate = float("nan")
    if not rate > 0 or rate == float("inf"):
        raise ConfigError(f"expects 'off' or a rate in Hz > 0, got '{camera}'", argument="camera")
    return {"camera_rate": rate}


def cmd_run(args) -> int:
    run_all(args, record=not args.no_record)
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "run", help="run scenarios headless; write results.json and recording.rrd",
        description="Run each scenario's controllers headless, print a table of their metrics and "
                    "write OUT/<scenario>/results.json, traces.parquet and recording.rrd (a new "
                    "folder OUT/<scenario>-2, -3, ... when OUT/<scenario> holds a run, unless --force).")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="shipped name or path to a .toml")
    common.add_run_options(p, out_default="runs")
    p.add_argument("--no-record", action="store_true", help="do not write recording.rrd")
    p.add_argument("--camera", metavar="off|RATE",
                   help="camera images in the recording: off, or at RATE Hz (default 10); on software "
                        "OpenGL they are most of a recording's cost (MUJOCO_GL picks egl or osmesa)")
    live = p.add_mutually_exclusive_group()
    live.add_argument("--view", action="store_true",
                      help="spawn a Rerun viewer and stream the recording to it as the run goes")
    live.add_argument("--connect", metavar="URL",
                      help="stream the recording as the run goes to a Rerun viewer at URL "
                           "(rerun+http://HOST:PORT/proxy)")
    p.add_argument("--follow", metavar="CONTROLLER",
                   help="the controller whose car the 3D view follows (default: the first)")
    add_output_options(p)
    p.set_defaults(handler=cmd_run)
    return p
