"""The ``ecpid`` program (``ecpid ...`` or ``python -m ecpid ...``): its commands, in help order.

The command modules are imported by :func:`main`, inside its handling of Ctrl-C, so that
a Ctrl-C at any moment of the start is a clean ``ecpid: interrupted`` (exit 130), never
a traceback.
"""

import sys


def commands() -> tuple:
    """The command modules, in help order."""
    from ecpid.cli import analyze, audit, check, reproduce, run, scenarios, sweep, tune, view

    return (scenarios, run, check, sweep, view, audit, reproduce, tune, analyze)


def main(argv: list[str] | None = None) -> int:
    try:
        from ecpid.cli.parser import run_commands

        found = commands()
    except (KeyboardInterrupt, ImportError) as error:
        from ecpid.errors import from_ctrl_c  # loaded with the package, before any command

        if not from_ctrl_c(error):
            raise
        print("ecpid: interrupted", file=sys.stderr)
        return 130
    return run_commands(found, argv)


if __name__ == "__main__":
    raise SystemExit(main())
