"""Memory and time of a long run: one hour of pan-tilt, all seven controllers, recorded.

    python benchmarks/bench_long_run.py [--duration 3600] [--camera off|RATE] [--limit-gb 4]

Runs ``ecpid run pan_tilt_step --duration D`` in a child process whose address space is
capped at ``--limit-gb`` (``ulimit -v``: RLIMIT_AS) and prints its peak resident memory,
wall time, the sizes of what it wrote, and ecpid's own estimate of what grows with the
duration (``experiment.runner.estimate_memory``). Targets: under 1 GiB resident; the run survives
a 4 GiB address-space limit. 2026-12-18: 958-976 MiB resident, under the 4 GiB cap (before the
mimalloc setting of ``ecpid/__init__.py``, the recorder's flushes, the bounded trace batches
and the release of pyarrow's pool: 1119-1134 MiB, and under the cap the recording failed,
Rerun and pyarrow reserving 1 GiB of address space each). The camera
is off by default: on software OpenGL an hour of 10 Hz images for seven controllers is about
half an hour of rendering.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ecpid.plants.registry import make_plant
from ecpid.experiment.runner import build_controllers, estimate_memory
from ecpid.sim.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0)
    parser.add_argument("--camera", default="off")
    parser.add_argument("--limit-gb", type=float, default=4.0)
    args = parser.parse_args()

    scenario = load_scenario("pan_tilt_step", {"duration": args.duration})
    built = {name: build_controllers(scenario, name) for name in scenario.controllers}
    parts = estimate_memory(scenario, built, make_plant(scenario.model_ref), frame_rate=30.0)
    print(f"estimate: {sum(parts.values()) / 2**20:.0f} MiB ("
          + ", ".join(f"{k} {v / 2**20:.0f}" for k, v in parts.items()) + " MiB)")

    limit = int(args.limit_gb * 2**30)

    def cap() -> None:  # in the child, before exec
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "ecpid", "run", "pan_tilt_step", "--duration",
                               str(args.duration), "--camera", args.camera, "--out", out],
                              preexec_fn=cap, capture_output=True, text=True)
        wall = time.perf_counter() - started
        peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # kB on Linux
        folder = Path(out) / "pan_tilt_step"
        sizes = {p.name: p.stat().st_size / 2**20 for p in folder.iterdir()} if folder.is_dir() else {}
    print(f"exit {done.returncode} in {wall:.0f} s under a {args.limit_gb:g} GiB address-space limit; "
          f"peak resident {peak_mib:.0f} MiB (target < 1024)")
    print("files: " + ", ".join(f"{k} {v:.0f} MiB" for k, v in sizes.items()))
    if done.returncode:
        print(done.stderr[-2000:])


if __name__ == "__main__":
    main()
