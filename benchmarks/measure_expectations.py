"""Print measured ``[expect]`` tables for controllers of a scenario, with the shipped files' margins.

Usage: ``python benchmarks/measure_expectations.py SCENARIO CONTROLLER [CONTROLLER ...]
[--set key=value ...]``. Runs the scenario at its seed and prints, per controller and
loop, each step and tracking metric bounded to +-10 % of its measured value, with the
floors the shipped scenarios state (overshoot 1 point, settling 0.2 s, rise 0.05 s, RMS
1e-4), 4 significant digits; ``nan = true`` for a metric that does not exist (never rose
or settled), ``diverged = true`` for a run that diverged. Paste the output into the
scenario file: a bound is a measured value plus its stated margin.
"""

from __future__ import annotations

import argparse
import math

import ecpid

#: Metric -> absolute floor of the margin (in the metric's unit).
MARGINS = {"overshoot_pct": 1.0, "settling_time": 0.2, "rise_time": 0.05, "rms_error": 1e-4}
RELATIVE = 0.10


def bound(metric: str, value: float | None) -> str:
    if value is None or math.isnan(value):
        return "{ nan = true }    # measured: never settled/rose (NaN)"
    margin = max(RELATIVE * abs(value), MARGINS[metric])
    low = max(0.0, value - margin) if metric != "rms_error" else value - margin
    return f"{{ min = {low:.4g}, max = {value + margin:.4g} }}    # measured {value:.4g}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("controllers", nargs="+")
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    args = parser.parse_args()
    scenario = ecpid.load_scenario(args.scenario, args.overrides)
    result = ecpid.run(scenario, controllers=args.controllers)
    for name, run in result.runs.items():
        if run.diverged:
            print(f"[expect.{name}]\ndiverged = true    # measured: {run.reason} at {run.diverged_at:.3g} s\n")
            continue
        for loop, metrics in run.metrics.items():
            print(f"[expect.{name}.{loop}]")
            for metric in MARGINS:
                if metric in ("rise_time", "settling_time", "overshoot_pct") and not run.segments.get(loop):
                    continue
                print(f"{metric} = {bound(metric, metrics.get(metric))}")
            print()


if __name__ == "__main__":
    main()
