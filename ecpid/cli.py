"""The ``ecpid`` command line."""

from __future__ import annotations

import argparse
import sys

from ecpid import __version__
from ecpid.errors import ConfigError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ecpid",
        description="Physics validation testbed for the EC-PIDUNN controller (MuJoCo + Rerun).",
    )
    parser.add_argument("--version", action="version", version=f"ecpid {__version__}")
    parser.add_subparsers(dest="command", metavar="COMMAND")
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
