"""What recording costs: wall time with a recording over without, and file size.

    python benchmarks/bench_recording.py [--repeats R] [--scenarios A B ...] [--set KEY=VALUE]

For each scenario (all its controllers) the same simulation runs four ways: without
recording; with the plots only (``scene=False``); with plots and the 3D scene but no
camera (``cameras=()``); and as ``ecpid run`` records by default (plots, scene and,
where the model has one, the camera rendered offscreen at 10 Hz as JPEG). Times are
the best of R runs in one warm process (imports and first compilations excluded).
Size is per minute of simulated time, summed over the controllers that ran.
Targets: <= 2.5x the unrecorded time and <= 20 MB per simulated minute, camera on.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ecpid.recording import camera
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario

TARGET_RATIO = 2.5
TARGET_MB_PER_MINUTE = 20.0
VARIANTS = {
    "plots only": {"scene": False},
    "plots + scene": {"cameras": ()},
    "default (with camera)": {},
}


def run_once(scenario, folder: Path | None, options: dict | None):
    """One run, recorded into ``folder/recording.rrd`` with Recorder ``options`` unless None."""
    if options is None:
        return run_scenario(scenario), None
    path = folder / "recording.rrd"
    return run_scenario(scenario, recording=path, recording_options=options), path


def best_time(scenario, options, repeats: int) -> tuple[float, object, int]:
    """Best wall time (s), the last result, and the recording's size (bytes)."""
    best, result, size = float("inf"), None, 0
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as folder:
            started = time.perf_counter()
            result, path = run_once(scenario, Path(folder), options)
            best = min(best, time.perf_counter() - started)
            size = path.stat().st_size if path is not None else 0
    return best, result, size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenarios", nargs="+", default=["pan_tilt_paper", "ackermann_paper"])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="scenario override, e.g. duration=10")
    args = parser.parse_args()

    try:
        _, backend, renderer = camera.gl_context()
        print(f"offscreen rendering: {backend}, {renderer}")
    except camera.RenderingUnavailable as error:
        print(f"offscreen rendering unavailable ({error}): the camera is not measured")

    print(f"{'scenario':<16} {'variant':<22} {'wall s':>8} {'ratio':>6} {'MB':>7} {'MB/sim min':>10}")
    for name in args.scenarios:
        scenario = load_scenario(name, args.set)
        run_once(scenario, None, None)  # warm caches
        plain, result, _ = best_time(scenario, None, args.repeats)
        simulated = sum(run.steps_done for run in result.runs.values()) * scenario.physics.control_period
        diverged = [run.name for run in result.runs.values() if run.diverged]
        print(f"{name:<16} {'not recorded':<22} {plain:8.3f} {1.0:6.2f} {'':>7} {'':>10}   "
              f"{simulated:.1f} s simulated" + (f", diverged: {', '.join(diverged)}" if diverged else ""))
        for variant, options in VARIANTS.items():
            wall, _, size = best_time(scenario, options, args.repeats)
            mb = size / 1e6
            per_minute = mb / (simulated / 60.0)
            ratio = wall / plain
            flags = "" if ratio <= TARGET_RATIO else "  > time target"
            flags += "" if per_minute <= TARGET_MB_PER_MINUTE else "  > size target"
            print(f"{'':<16} {variant:<22} {wall:8.3f} {ratio:6.2f} {mb:7.2f} {per_minute:10.2f}{flags}")
    print(f"targets: ratio <= {TARGET_RATIO}, <= {TARGET_MB_PER_MINUTE} MB per simulated minute (camera on)")


if __name__ == "__main__":
    main()
