"""The car's handling against CommonRoad's vehicle models: the validation table of docs/validation.md
and figure.

Usage: ``python benchmarks/validate_car.py [--out docs/validation]`` (needs the test
extra: ``pip install -e ".[test]"``; about a minute). Runs every manoeuvre of
``ecpid.studies.validation.manoeuvres`` on each car of ``CARS``, prints the table
(markdown) and writes it with ``car_validation.png`` under ``--out``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ecpid.files import write_atomic  # noqa: E402
from ecpid.studies.validation import manoeuvres as M  # noqa: E402
from ecpid.text import format_number  # noqa: E402

MB = "CommonRoad MB"


def rows(results: dict) -> list[tuple[str, list[str]]]:
    """(quantity, one cell per car) for the table."""
    cars = list(results)
    deg = math.degrees
    out = []
    mb_circle = results[MB]["circle"]

    def worst(car, key, speed):
        pairs = [(p, q) for p, q in zip(results[car]["circle"], mb_circle) if p["speed"] == speed]
        if key == "yaw_rate":
            return format_number(100.0 * max(abs(p[key] / q[key] - 1.0) for p, q in pairs)) + " %"
        return format_number(max(abs(deg(p[key] - q[key])) for p, q in pairs)) + " deg"

    for v in M.CIRCLE_SPEEDS:
        out.append((f"circle {v:g} m/s, 1-8 m/s^2: worst yaw-rate gap to MB", [worst(c, "yaw_rate", v) for c in cars]))
        out.append((f"circle {v:g} m/s: worst sideslip gap to MB", [worst(c, "sideslip", v) for c in cars]))
        out.append((f"circle {v:g} m/s: understeer gradient (deg/g)",
                    [format_number(deg(results[c]["understeer"][v])) for c in cars]))
    point = [i for i, p in enumerate(mb_circle) if p["speed"] == 15.0 and p["aim"] == 4.0][0]
    out.append(("circle 15 m/s, 4 m/s^2: yaw rate (rad/s)", [format_number(results[c]["circle"][point]["yaw_rate"]) for c in cars]))
    out.append(("circle 15 m/s, 4 m/s^2: sideslip (deg)", [format_number(deg(results[c]["circle"][point]["sideslip"])) for c in cars]))
    out.append(("step steer 2 deg, 15 m/s: yaw-rate rise 10-90 % (s)", [format_number(results[c]["step"]["rise_time"]) for c in cars]))
    out.append(("step steer: overshoot (%)", [format_number(results[c]["step"]["overshoot_pct"]) for c in cars]))
    for i, f in enumerate(M.SINE_FREQUENCIES):
        out.append((f"sine steer {f:g} Hz, 15 m/s: yaw-rate gain (1/s) / phase (deg)",
                    [f"{format_number(results[c]['sine'][i]['gain'])} / {format_number(deg(results[c]['sine'][i]['phase']))}"
                     for c in cars]))
    ramp = {c: results[c]["ramp"] for c in cars}
    out.append(("ramp 15 m/s: largest lateral acceleration (m/s^2)", [format_number(ramp[c]["max_lateral"]) for c in cars]))
    out.append(("ramp: lateral acceleration at the yaw gain's 3 % drop (m/s^2)",
                [format_number(ramp[c]["gain_drop_at"], missing="none") if not math.isnan(ramp[c]["gain_drop_at"])
                 else "none" for c in cars]))
    out.append(("ramp: roll at 8 m/s^2 (deg)", [format_number(deg(ramp[c]["roll_at"])) for c in cars]))
    return out


def markdown(results: dict) -> str:
    cars = list(results)
    lines = ["| quantity | " + " | ".join(cars) + " |", "|---" * (len(cars) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(cells) + " |" for name, cells in rows(results)]
    return "\n".join(lines) + "\n"


def figure(results: dict, path: Path) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    styles = {"MuJoCo contact": ("tab:red", "-"), "MuJoCo Magic Formula": ("tab:blue", "-"),
              "MuJoCo Magic Formula, parallel steer": ("tab:cyan", ":"), MB: ("black", "--"),
              "CommonRoad ST": ("tab:green", "-."), "CommonRoad KS": ("tab:gray", ":")}
    for car, res in results.items():
        color, ls = styles[car]
        tr = res["step"]["trace"]
        axes[0, 0].plot(tr.t, tr.yaw_rate, color=color, ls=ls, label=car)
        f = [r["frequency"] for r in res["sine"]]
        axes[0, 1].semilogx(f, [math.degrees(r["phase"]) for r in res["sine"]], color=color, ls=ls, marker="o")
        ramp = res["ramp"]["trace"]
        ay = ramp.lateral_acceleration
        rising = slice(0, int(np.argmax(ay)) + 1)
        axes[1, 0].plot(ay[rising], ramp.yaw_rate[rising] / np.maximum(ramp.steer[rising], 1e-9), color=color, ls=ls)
        axes[1, 1].plot(ay[rising], np.degrees(ramp.roll[rising]), color=color, ls=ls)
    axes[0, 0].set(title="step steer 2 deg at 15 m/s", xlabel="t (s)", ylabel="yaw rate (rad/s)")
    axes[0, 1].set(title="sine steer at 15 m/s", xlabel="frequency (Hz)", ylabel="yaw-rate phase (deg)")
    axes[1, 0].set(title="ramp to the limit at 15 m/s", xlabel="lateral acceleration (m/s^2)",
                   ylabel="yaw gain (1/s)", ylim=(0.0, 7.0), xlim=(0.5, 10.5))
    axes[1, 1].set(title="roll on the ramp", xlabel="lateral acceleration (m/s^2)", ylabel="roll (deg)",
                   xlim=(0.0, 10.5))
    axes[0, 0].legend(fontsize=8)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/validation"))
    args = parser.parse_args()
    results = {}
    for car in M.CARS:
        start = time.perf_counter()
        results[car] = M.evaluate(car)
        print(f"{car}: {time.perf_counter() - start:.1f} s")
    table = markdown(results)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    write_atomic(args.out / "table.md", table)
    figure(results, args.out / "car_validation.png")
    print(f"wrote {args.out / 'table.md'} and {args.out / 'car_validation.png'}")


if __name__ == "__main__":
    main()
