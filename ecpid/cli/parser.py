"""The top-level parser and the one place errors become exit codes.

``run_commands(commands, argv)`` builds ``ecpid``'s parser from the command modules
(each has ``add_parser(subparsers)``, which sets ``handler``), runs the chosen
handler and turns errors into one line on stderr: ConfigError exits 2, Ctrl-C 130; a
reader of its output that went away (``ecpid ... | head``) ends it quietly, 141.
SIGTERM and SIGHUP stop it the way Ctrl-C does (results saved, children ended).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Sequence
from types import ModuleType

from ecpid.errors import ConfigError, from_ctrl_c
from ecpid.resources import __version__


class Parser(argparse.ArgumentParser):
    """argparse's parser whose usage errors are one line, as every other error is (argparse
    puts the whole usage before it); the line says where the usage is."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (usage: {self.prog} --help)\n")


def build_parser(commands: Sequence[ModuleType]) -> argparse.ArgumentParser:
    parser = Parser(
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
    try:
        try:
            return _run(commands, argv)
        finally:  # into a pipe stdout is buffered: a reader that is gone shows up here, not at exit
            sys.stdout.flush()
    except BrokenPipeError:  # `ecpid ... | head`: stop quietly, as Unix tools do
        return broken_pipe()


def _run(commands: Sequence[ModuleType], argv: list[str] | None) -> int:
    previous = {}
    try:
        parser = build_parser(commands)
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 0
        main_thread = threading.current_thread() is threading.main_thread()  # where signals can be caught
        previous = {s: signal.signal(s, _interrupt) for s in _STOP_SIGNALS} if main_thread else {}
        return args.handler(args)
    except ConfigError as error:
        if error.argument is not None and not error.argument.startswith("-"):
            error.argument = flag(error.argument)
        print(f"ecpid: error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ImportError) as error:  # an extension's import a Ctrl-C stopped
        if not from_ctrl_c(error):
            raise
        print("ecpid: interrupted", file=sys.stderr)
        return 130
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


#: Exit status after the reader of ecpid's output went away: that of a Unix tool
#: ended by SIGPIPE (128 + 13), which shells do not report.
BROKEN_PIPE_STATUS = 141


def broken_pipe() -> int:
    """Point stdout and stderr at /dev/null, so that Python's own flush at exit finds no
    broken pipe to complain about, and return :data:`BROKEN_PIPE_STATUS`."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    for stream in (sys.stdout, sys.stderr):
        try:
            os.dup2(devnull, stream.fileno())
        except (AttributeError, OSError, ValueError):  # not a real file (captured in tests)
            pass
    os.close(devnull)
    return BROKEN_PIPE_STATUS


#: Signals that stop ecpid like Ctrl-C does: results saved, child processes ended.
_STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


def _interrupt(number, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(number).name)
