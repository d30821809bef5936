"""``ecpid sweep``: a scenario over a grid of values and seeds, in parallel, into one table.

Grid values are TOML, split only on commas outside brackets and quotes, so
``--grid 'controllers.ecpidunn.rho0=[0.1,0.3,0.4],[0.2,0.2,0.2]'`` sweeps two vectors.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ecpid.checks import check_seeds
from ecpid.cli import common
from ecpid.errors import ConfigError, checked
from ecpid.sim.loading import parse_override


def split_top_level(text: str) -> list[str]:
    """Split ``text`` on the commas that are outside brackets, braces and quotes."""
    items: list[str] = []
    stack: list[str] = []
    quote, start = None, 0
    opening = {"]": "[", "}": "{"}
    for i, char in enumerate(text):
        if quote:
            if char == quote:
                quote = None
        elif char in "\"'":
            quote = char
        elif char in "[{":
            stack.append(char)
        elif char in "]}":
            if not stack or stack.pop() != opening[char]:
                raise ValueError(f"unbalanced '{char}' at position {i}")
        elif char == "," and not stack:
            items.append(text[start:i])
            start = i + 1
    if quote or stack:
        raise ValueError("unclosed quote or bracket")
    items.append(text[start:])
    return [item.strip() for item in items]


def parse_grid(items: Sequence[str]) -> dict[str, list]:
    """``["key.path=v1,v2", ...]`` -> ``{"key.path": [v1, v2]}``, each value read as TOML
    (a plain string where it is not TOML), like ``--set``."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not all(key.split(".")):
            raise ConfigError(f"expects key.path=v1,v2,..., got '{item}'", argument="grid")
        if key in grid:
            raise ConfigError(f"key '{key}' is swept twice", argument="grid")
        try:
            texts = split_top_level(values)
        except ValueError as error:
            raise ConfigError(f"{key}: {error}", argument="grid") from None
        if not all(texts):
            raise ConfigError(f"{key}: empty value in '{values}'", argument="grid")
        grid[key] = [parse_override(f"{key}={text}")[1] for text in texts]
    return grid


def parse_seed_list(text: str) -> list[int]:
    """``"0,3,7"`` -> ``[0, 3, 7]``."""
    try:
        seeds = [int(s) for s in split_top_level(text)]
    except ValueError:
        raise ConfigError(f"expects comma-separated integers, got '{text}'", argument="seed_list") from None
    return checked("seed_list", check_seeds, seeds)  # here: the sweep would name its seeds


def cmd_sweep(args) -> int:
    """Run, print where the table is and the summary."""
    common.start_workers_early(args.jobs, args.backend)
    from ecpid.studies.sweep import sweep

    seeds = None
    given = [f for f, v in (("--seed", args.seed), ("--seeds", args.seeds), ("--seed-list", args.seed_list))
             if v is not None]
    if len(given) > 1:
        raise ConfigError(f"use one of {', '.join(given)}", argument=given[0])
    if args.seeds is not None:
        if args.seeds < 1:
            raise ConfigError(f"must be at least 1 (got {args.seeds})", argument="seeds")
        seeds = list(range(args.seeds))
    elif args.seed_list is not None:
        seeds = parse_seed_list(args.seed_list)
    grid = parse_grid(args.grid or [])
    if "seed" in grid and given:
        raise ConfigError(f"'seed' is swept by --grid and set by {given[0]}; use one", argument="grid")
    try:
        result = sweep(args.scenario, grid=grid, seeds=seeds, controllers=common.controller_names(args),
                       overrides=common.overrides(args), overlays=args.overlay, jobs=args.jobs,
                       backend=args.backend, out=args.out, name=args.name, record=args.record,
                       progress=not args.quiet, force=args.force)
    except KeyboardInterrupt as stop:
        return common.interrupted("sweep", stop, "finished runs are stored")
    runs = len({row["hash"] for row in result.rows})
    print(f"{len(result.rows)} rows ({runs} runs): {result.computed} computed, {result.cached} stored before"
          + (f", {result.failed} failed" if result.failed else "")
          + (f", {result.lost} lost" if result.lost else ""))
    if result.failed or result.lost:
        print(f"ecpid: {result.failed + result.lost} runs have no result (see the table's error "
              "column); running the sweep again retries them", file=sys.stderr)
    print(f"table: {result.table}\n")
    print(result.format_summary())
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sweep", help="run a scenario over a grid of values and seeds, in parallel, into one table",
        description="Run the cartesian product of --grid values and seeds; each finished run is "
                    "stored at once, so running the same sweep again only computes what is missing.")
    p.add_argument("scenario", metavar="SCENARIO", help="shipped name or path to a .toml")
    common.add_run_options(p, out_default="runs")
    p.add_argument("--seeds", type=int, metavar="N", help="seeds 0..N-1 (default: the scenario's seed)")
    p.add_argument("--seed-list", metavar="S1,S2", help="these seeds")
    p.add_argument("--grid", action="append", metavar="KEY.PATH=V1,V2",
                   help="sweep a scenario value over TOML values (commas inside [...] do not split); "
                        "repeatable, the sweep is the product")
    p.add_argument("--jobs", type=int, metavar="N", help="parallel runs (default: all cores)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local process pool (default) or ray (RAY_ADDRESS, else a local instance)")
    p.add_argument("--name", help="sweep folder name (default: <scenario>-sweep)")
    p.add_argument("--record", action="store_true", help="keep a recording.rrd of every run")
    p.add_argument("--force", action="store_true",
                   help="replace the table of a sweep of another grid in the same folder (its stored runs "
                        "are kept and reused; default: refuse)")
    p.set_defaults(handler=cmd_sweep)
    return p
