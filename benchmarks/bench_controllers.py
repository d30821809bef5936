"""Median cost of one ``update`` call for each controller, in microseconds.

    python benchmarks/bench_controllers.py [--steps N] [--repeats R]

Each repeat resets the controller and drives it through the same N-step input sequence
(Python floats, small errors so that paper-mode EC-PIDUNN stays finite and the figure
is that of its real path, not of its nan short-circuit). The time per call includes the
Python loop and call overhead, shown separately for a function that does nothing.
Targets (2-core machine): PID <= 2 us, EC-PIDUNN <= 10 us.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from ecpid.controllers import ECPIDUNN, PID

CONTROLLERS = {
    "PID textbook": lambda dt: PID(2.9, 1.5, 3.5, dt=dt),
    "PID fair": lambda dt: PID(2.9, 1.5, 3.5, dt=dt, preset="fair"),
    "EC-PIDUNN paper mlp": lambda dt: ECPIDUNN(2.9, 1.5, 3.5, dt=dt),
    "EC-PIDUNN paper lstm": lambda dt: ECPIDUNN(2.9, 1.5, 3.5, dt=dt, network="lstm"),
    "EC-PIDUNN reference": lambda dt: ECPIDUNN(2.9, 1.5, 3.5, dt=dt, mode="reference"),
}
TARGET_US = {"PID": 2.0, "EC-PIDUNN": 10.0}


class _Noop:
    def update(self, setpoint, measurement):
        return 0.0

    def reset(self):
        pass


def median_update_us(controller, steps, repeats: int) -> tuple[float, bool]:
    """Median over repeats of the mean time per update (us), and whether all outputs were finite."""
    update = controller.update
    times = []
    for _ in range(repeats):
        controller.reset()
        start = time.perf_counter_ns()
        for setpoint, measurement in steps:
            update(setpoint, measurement)
        times.append((time.perf_counter_ns() - start) / len(steps) / 1e3)
    controller.reset()
    finite = all(math.isfinite(update(s, m)) for s, m in steps)
    return statistics.median(times), finite


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=31)
    args = parser.parse_args()
    dt = 0.01
    steps = [(1e-3 * math.sin(k * dt), 5e-4 * math.cos(2 * k * dt)) for k in range(args.steps)]
    overhead, _ = median_update_us(_Noop(), steps, args.repeats)
    print(f"{'controller':24s} {'median us/update':>17s} {'target':>7s}")
    for name, make in CONTROLLERS.items():
        controller = make(dt)
        controller.set_actuator_limits(-100.0, 100.0)
        us, finite = median_update_us(controller, steps, args.repeats)
        target = TARGET_US[name.split()[0]]
        verdict = "ok" if us <= target else "OVER"
        note = "" if finite else "  (outputs not all finite: figure invalid)"
        print(f"{name:24s} {us:17.2f} {target:7.1f} {verdict}{note}")
    print(f"{'(loop + call overhead)':24s} {overhead:17.2f}")


if __name__ == "__main__":
    main()
