"""Parallel efficiency of ``ecpid sweep`` on the local backend.

Runs the same sweep (default: ``ackermann_step``, seeds 0..5, every controller; a
controller without random parts is one run for all the seeds, so the runs counted are
the ones the sweep computes) from scratch on 1 job (in-process, the serial baseline) and on N jobs (all
cores by default), and prints

    efficiency = T(1 job) / (N * T(N jobs))

and the runs per minute. Each timing is the best of ``--repeats`` runs, from
validation to the written table, with nothing stored beforehand; the 1-job and
N-job sweeps alternate. Target: efficiency >= 0.8 on a sweep of at least 20 runs.

On a shared machine other processes take cores too; the script therefore also
measures the same efficiency for equal pure CPU loops on the same kind of pool
(the machine's ceiling at that moment) after the sweep timings.

    python benchmarks/bench_sweep.py [--jobs N] [--seeds 6] [--scenario ackermann_step]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from ecpid.studies.backends import ProcessPool
from ecpid.studies.sweep import default_jobs, sweep


def time_sweep(scenario: str, seeds: int, jobs: int, overrides: list[str]) -> tuple[float, int]:
    """Seconds for one sweep from scratch, and the number of runs it computed."""
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        result = sweep(scenario, seeds=list(range(seeds)), overrides=overrides, jobs=jobs, out=out)
        elapsed = time.perf_counter() - started
    assert not any(r["error"] for r in result.rows)
    return elapsed, result.computed


def _spin(n: int) -> int:
    """A fixed amount of pure CPU work (no memory, no I/O)."""
    return sum(i * i & 7 for i in range(n))


def ceiling(jobs: int, n: int = 3_000_000, repeats: int = 3) -> float:
    """The same efficiency for ``2 * jobs`` equal CPU loops (best of ``repeats``,
    alternating): what the machine gives now."""
    pool = ProcessPool(jobs)
    serial, parallel = [], []
    try:
        list(pool.map(_spin, [1] * jobs))  # start the workers outside the timing
        for _ in range(repeats):
            started = time.perf_counter()
            for _ in range(2 * jobs):
                _spin(n)
            serial.append(time.perf_counter() - started)
            started = time.perf_counter()
            list(pool.map(_spin, [n] * (2 * jobs)))
            parallel.append(time.perf_counter() - started)
    finally:
        pool.close(clean=True)
    return min(serial) / (jobs * min(parallel))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="ackermann_step")
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--jobs", type=int, default=default_jobs())
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE")
    args = parser.parse_args()

    job_counts = (1, args.jobs)
    samples: dict[int, list[float]] = {jobs: [] for jobs in job_counts}
    for _ in range(args.repeats):  # alternating, so both see the same load of the machine
        for jobs in job_counts:
            seconds, runs = time_sweep(args.scenario, args.seeds, jobs, args.set)
            samples[jobs].append(seconds)
    timings = {jobs: min(samples[jobs]) for jobs in job_counts}
    for jobs in job_counts:
        print(f"{jobs:>2} job(s): {runs} runs in {timings[jobs]:.2f} s "
              f"(samples {', '.join(f'{s:.2f}' for s in samples[jobs])}), "
              f"{60.0 * runs / timings[jobs]:.0f} runs/min")
    efficiency = timings[1] / (args.jobs * timings[args.jobs])
    print(f"parallel efficiency on {args.jobs} jobs: {efficiency:.3f} (target >= 0.8)")
    if args.jobs > 1:
        print(f"machine ceiling now (pure CPU loops, {args.jobs} workers): {ceiling(args.jobs):.3f}")


if __name__ == "__main__":  # the worker processes import this file: run only as a script
    main()
