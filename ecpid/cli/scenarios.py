"""``ecpid list``: the shipped scenarios and what each does."""

from __future__ import annotations

import argparse


def cmd_list(args) -> int:
    from ecpid.sim.loading import shipped_scenarios
    from ecpid.sim.scenario import load_scenario

    names = shipped_scenarios()
    width = max(map(len, names), default=0)
    for name in names:
        print(f"{name.ljust(width)}  {load_scenario(name).description}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("list", help="list the shipped scenarios")
    p.set_defaults(handler=cmd_list)
    return p
