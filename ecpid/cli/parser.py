"""The top-level parser and the one place errors become exit codes.

``run_commands(commands, argv)`` builds ``ecpid``'s parser from the command modules
(each has ``add_parser(subparsers)``, which sets ``handler``), runs the chosen
handler and turns errors into one line on stderr: ConfigError exits 2, Ctrl-C 130.
SIGTERM and SIGHUP stop it the way Ctrl-C does (results saved, children ended).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from types import ModuleType

from ecpid.errors import ConfigError
from ecpid.resources import __version__


def build_parser(commands: Sequence[ModuleType]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ecpid",
        description="Physics validation testbed for the EC-PIDUNN controller (MuJoCo + Rerun).",
    )
    parser.add_argument("--version", action="version", version=f"ecpid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in commands:
        command.add_parser(sub)
    return parser


def flag(argument: str) -> str:
    """The command-line flag of a library keyword argument: ``seed_list`` -> ``--seed-list``."""
    return "--" + argument.replace("_", "-")


def run_commands(commands: Sequence[ModuleType], argv: list[str] | None = None) -> int:
    parser = build_parser(commands)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    main_thread = threading.current_thread() is threading.main_thread()  # where signals can be caught
    previous = {s: signal.signal(s, _interrupt) for s in _STOP_SIGNALS} if main_thread else {}
    try:
        return args.handler(args)
    except ConfigError as error:
        if error.argument is not None and not error.argument.startswith("-"):
            error.argument = flag(error.argument)
        print(f"ecpid: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ecpid: interrupted", file=sys.stderr)
        return 130
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


#: Signals that stop ecpid like Ctrl-C does: results saved, child processes ended.
_STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


def _interrupt(number, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(number).name)
