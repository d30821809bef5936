"""The numbers of every shipped scenario, to check that a refactor keeps them.

Usage: ``python benchmarks/same_numbers.py snapshot FILE`` runs every shipped scenario with
all its controllers on both plants (and the car scenarios with contact tyres), and
writes every metric of ``results.json`` and a SHA-256 of every trace array to ``FILE``
(JSON); ``python benchmarks/same_numbers.py compare OLD NEW`` prints what differs: traces
that are not bit-identical, and each metric with its relative change (exit 1 if any).
Uses only the public API, so a snapshot of an older checkout compares with a newer one.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys

import numpy as np

import ecpid
from ecpid.sim.loading import shipped_scenarios

PLANTS = {"mujoco": {"plant": "mujoco"}, "ideal": {"plant": "ideal"},
          "contact": {"plant": "mujoco", "model_params.tyre_model": "contact"}}


def snapshot(path: str) -> None:
    out = {}
    for name in shipped_scenarios():
        for plant, overrides in PLANTS.items():
            scenario = ecpid.load_scenario(name)
            if plant == "contact" and scenario.model != "ackermann_car":
                continue
            result = ecpid.run(ecpid.load_scenario(name, overrides))
            doc = result.to_dict()
            for run_name, run in result.runs.items():
                key = f"{name}/{plant}/{run_name}"
                entry = {"metrics": doc["controllers"][run_name]["loops"],
                         "diverged": run.diverged, "diverged_at": run.diverged_at, "traces": {}}
                for loop, trace in run.loops.items():
                    for field in ("setpoint", "measured", "error", "command", "applied", "internals"):
                        array = np.ascontiguousarray(getattr(trace, field)[: run.steps_done])
                        entry["traces"][f"{loop}.{field}"] = hashlib.sha256(array.tobytes()).hexdigest()[:16]
                out[key] = entry
            print(name, plant, file=sys.stderr)
    with open(path, "w") as f:
        json.dump(out, f, indent=1, sort_keys=True)


def _walk(a, b, where, rows):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            _walk(a.get(k), b.get(k), f"{where}.{k}", rows)
    elif isinstance(a, float) and isinstance(b, float):
        if a != b and not (math.isnan(a) and math.isnan(b)):
            rows.append((where, a, b, abs(a - b) / max(abs(a), abs(b), 1e-300)))
    elif a != b:
        rows.append((where, a, b, math.inf))


def compare(old: str, new: str) -> int:
    a, b = (json.load(open(p)) for p in (old, new))
    traces, metrics = [], []
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b:
            print(f"{key}: only in {'new' if key in b else 'old'}")
            continue
        for field in sorted(set(a[key]["traces"]) | set(b[key]["traces"])):
            if a[key]["traces"].get(field) != b[key]["traces"].get(field):
                traces.append(f"{key} {field}")
        _walk(a[key]["metrics"], b[key]["metrics"], key, metrics)
        _walk({"diverged": a[key]["diverged"], "at": a[key]["diverged_at"]},
              {"diverged": b[key]["diverged"], "at": b[key]["diverged_at"]}, key, metrics)
    print(f"{len(a)} runs; traces not bit-identical: {len(traces)}; metrics that differ: {len(metrics)}")
    for line in traces:
        print("  trace", line)
    for where, x, y, rel in sorted(metrics, key=lambda r: -r[3]):
        print(f"  metric {where}: {x} -> {y} (relative {rel:.3g})")
    return 1 if traces or metrics else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("snapshot").add_argument("file")
    c = sub.add_parser("compare")
    c.add_argument("old")
    c.add_argument("new")
    args = parser.parse_args()
    if args.command == "snapshot":
        snapshot(args.file)
    else:
        sys.exit(compare(args.old, args.new))


if __name__ == "__main__":
    main()
