"""The top-level parser and the one place errors become exit codes.

``run_commands(commands, argv)`` builds ``ecpid``'s parser from the command modules
(each has ``add_parser(subparsers)``, which sets ``handler``), runs the chosen
handler and turns errors into one line on stderr: ConfigError exits 2, Ctrl-C 130.
"""

from __future__ import annotations

import argparse
import sys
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
