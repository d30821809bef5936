"""A tuning study's wall time against another checkout's, alternating, and its trials compared.

Usage: ``python benchmarks/bench_tune.py --against DIR [--controller ecpidunn_ref]
[--scenario pan_tilt_step] [--trials 100] [--repeats 3]``. ``DIR`` is another checkout
of ecpid (``git worktree add /tmp/old d20c57c``); both run as ``python -m ecpid tune``
from nothing stored, this checkout first, then ``DIR``'s, ``--repeats`` times, in the
same Python environment, after one untimed 2-trial study each (numba's cache beside each
checkout's source is then current). For each study it prints the wall time and the CPU seconds
the whole machine spent meanwhile (``/proc/stat``, where there is one: the study's main
process, its workers and anything else running). At the end: both sides' times, the
ratio ``DIR / this`` of each pair and of their sums (the issue's target: at least 3),
and whether every trial of the last two studies is the same, cell by cell
(``trials.csv`` without its times) and in ``summary.json``'s best, default and tuned.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent


def machine_cpu_s() -> float | None:
    """CPU seconds the machine has spent (user, nice, system, irq, softirq), or None."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    return sum(int(fields[i]) for i in (0, 1, 2, 5, 6)) / os.sysconf("SC_CLK_TCK")


def study(checkout: Path, args, out: Path, trials: int) -> tuple[float, float | None]:
    """Run one study of ``checkout`` into ``out``: (wall s, machine CPU s or None)."""
    command = [sys.executable, "-m", "ecpid", "tune", args.scenario, "--controller", args.controller,
               "--trials", str(trials), "--out", str(out), "--quiet"]
    # First on the path: the checkout's ecpid, not an installed one.
    path = [str(checkout), *filter(None, [os.environ.get("PYTHONPATH")])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    cpu, started = machine_cpu_s(), time.perf_counter()
    done = subprocess.run(command, cwd=checkout, env=env, capture_output=True, text=True, timeout=3600)
    wall, cpu_after = time.perf_counter() - started, machine_cpu_s()
    if done.returncode != 0:
        sys.exit(f"bench_tune: {checkout}: exit {done.returncode}\n{done.stderr[-2000:]}")
    return wall, (cpu_after - cpu if cpu is not None and cpu_after is not None else None)


def trials(out: Path) -> tuple[list[dict], dict]:
    """The study's trials without their times, and its summary's best, default and tuned."""
    folder = next(out.iterdir())
    with (folder / "trials.csv").open() as file:
        rows = [{k: v for k, v in row.items() if k != "duration_s"} for row in csv.DictReader(file)]
    summary = json.loads((folder / "summary.json").read_text())
    return rows, {key: summary[key] for key in ("best", "default", "tuned")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", required=True, type=Path, help="another checkout of ecpid")
    parser.add_argument("--scenario", default="pan_tilt_step")
    parser.add_argument("--controller", default="ecpidunn_ref")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if args.repeats < 1 or args.trials < 1:
        parser.error("--repeats and --trials must be at least 1")
    other = args.against.resolve()
    if not (other / "ecpid" / "__init__.py").is_file():
        parser.error(f"--against: {other} holds no ecpid package (a checkout of ecpid's repository)")
    sides = {"this": HERE, "other": other}
    times: dict[str, list[float]] = {"this": [], "other": []}
    with tempfile.TemporaryDirectory() as scratch:
        outs = {side: Path(scratch) / side for side in sides}
        for side, checkout in sides.items():  # untimed: each side's numba cache current
            study(checkout, args, outs[side], trials=2)
        for _ in range(args.repeats):
            for side, checkout in sides.items():
                shutil.rmtree(outs[side], ignore_errors=True)
                wall, cpu = study(checkout, args, outs[side], args.trials)
                times[side].append(wall)
                print(f"{time.strftime('%H:%M:%S')} {side:5} {wall:6.1f} s wall"
                      + (f", machine {cpu:6.1f} CPU s" if cpu is not None else ""), flush=True)
        same = trials(outs["this"]) == trials(outs["other"])
    ratios = ", ".join(f"{o / t:.2f}" for t, o in zip(times["this"], times["other"]))
    print(f"{args.scenario} --controller {args.controller}, {args.trials} trials: this "
          f"{', '.join(f'{t:.1f}' for t in times['this'])} s; {other} "
          f"{', '.join(f'{t:.1f}' for t in times['other'])} s; other / this {ratios} "
          f"({sum(times['other']) / sum(times['this']):.2f} in sum; target >= 3); "
          f"every trial the same: {same}")


if __name__ == "__main__":
    main()
