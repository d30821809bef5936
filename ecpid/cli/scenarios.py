"""``ecpid list``: the shipped scenarios and what each does; ``--controllers``: the
controller kinds a scenario can name, and their options."""

from __future__ import annotations

import argparse


def cmd_list(args) -> int:
    if args.controllers:
        return _list_controllers()
    from ecpid.sim.loading import shipped_scenarios
    from ecpid.sim.scenario import load_scenario

    names = shipped_scenarios()
    width = max(map(len, names), default=0)
    for name in names:
        print(f"{name.ljust(width)}  {load_scenario(name).description}")
    return 0


def _list_controllers() -> int:
    from ecpid.controllers.registry import REQUIRED, available_kinds, controller_options

    for kind, where in available_kinds().items():
        try:
            options = controller_options(kind)
        except ValueError as error:  # a broken installed plugin: say so, list the rest
            print(f"{kind}  {where}\n    cannot load: {error}")
            continue
        shown = ", ".join(name if default is REQUIRED else f"{name}={default!r}"
                          for name, default in options.items())
        print(f"{kind}  {where}\n    options: {shown}")
    print("\nor kind = \"module:Class\" in a scenario: a class in a module beside the scenario file "
          "(see docs/scenarios.md, 'Your own controller')")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("list", help="list the shipped scenarios (or, with --controllers, "
                                           "the controller kinds)")
    p.add_argument("--controllers", action="store_true",
                   help="list the controller kinds (built in and installed) and their options")
    p.set_defaults(handler=cmd_list)
    return p
