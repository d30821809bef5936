"""Cost of one ``mujoco.mj_step`` per model, and of the plant adapter's per-step calls.

Usage: ``python benchmarks/bench_physics.py [--steps N] [--repeats R]``. Prints, per
model, the median over ``R`` repeats of the wall time per physics step (microseconds)
in a representative motion, the steps one control period takes, and the cost of one
control step of readers + ``insane``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import mujoco

from ecpid.plants import registry as models

# Representative motions: the car cornering at 20 m/s on all four tyres, the head
# tracking with both torques on. Control periods are the scenarios' (s).
CASES = {
    "ackermann_car": dict(initial={"speed": 20.0}, ctrl={"steer": 0.05, "drive": 300.0}, period=0.1),
    "pan_tilt": dict(initial={"tilt": 0.1}, ctrl={"pan_torque": 0.1, "tilt_torque": 0.05}, period=0.01),
}


def time_steps(plant, case, steps: int) -> float:
    """Wall seconds per mj_step over ``steps`` steps from the case's initial state."""
    plant.reset(**case["initial"])
    for name, value in case["ctrl"].items():
        plant.data.ctrl[plant.actuator_index(name)] = value
    start = time.perf_counter()
    mujoco.mj_step(plant.model, plant.data, nstep=steps)
    return (time.perf_counter() - start) / steps


def time_adapter(plant, calls: int) -> float:
    """Wall seconds for reading every signal once and calling ``insane``."""
    readers = [plant.reader(s) for s in plant.signals]
    start = time.perf_counter()
    for _ in range(calls):
        for read in readers:
            read()
        plant.insane()
    return (time.perf_counter() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="physics steps per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"mujoco {mujoco.__version__}; median of {args.repeats} repeats of {args.steps} steps")
    print(f"{'model':<15}{'timestep s':>11}{'integrator':>13}{'us/mj_step':>12}{'steps/ctrl':>11}"
          f"{'us/ctrl':>9}{'us adapter':>11}")
    for name in models.MODEL_NAMES:
        plant = models.make_plant(name)
        case = CASES[name]
        time_steps(plant, case, 1000)  # warm caches
        per_step = statistics.median(time_steps(plant, case, args.steps) for _ in range(args.repeats))
        adapter = statistics.median(time_adapter(plant, 20000) for _ in range(args.repeats))
        dt = plant.model.opt.timestep
        substeps = round(case["period"] / dt)
        integrator = mujoco.mjtIntegrator(plant.model.opt.integrator).name.removeprefix("mjINT_")
        assert plant.insane() is None and math.isclose(substeps * dt, case["period"])
        print(f"{name:<15}{dt:>11g}{integrator:>13}{1e6 * per_step:>12.2f}{substeps:>11d}"
              f"{1e6 * per_step * substeps:>9.0f}{1e6 * adapter:>11.2f}")


if __name__ == "__main__":
    main()
