"""The ``ecpid`` program (``ecpid ...`` or ``python -m ecpid ...``): its commands, in help order."""

from ecpid.cli import analyze, audit, check, reproduce, run, scenarios, sweep, tune, view
from ecpid.cli.parser import run_commands

COMMANDS = (scenarios, run, check, sweep, view, audit, reproduce, tune, analyze)


def main(argv: list[str] | None = None) -> int:
    return run_commands(COMMANDS, argv)


if __name__ == "__main__":
    raise SystemExit(main())
