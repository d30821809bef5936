"""Cost of one physics step per model (``Plant.step``: ``mj_step``; the car's
``mj_step1``, its drag and, with the Magic Formula, tyre forces, ``mj_step2``), and of
the plant adapter's per-step calls.

Usage: ``python benchmarks/bench_physics.py [--steps N] [--repeats R]``. Prints, per
model variant, the median over ``R`` repeats of the wall time per physics step
(microseconds) in a representative motion, the steps one control period takes, the cost
of one control step, and of readers + ``insane``. The variants run interleaved, so a
busy machine slows them alike; the car's ratio of the two tyre models is printed last.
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
CAR = dict(initial={"speed": 20.0}, ctrl={"steer": 0.05, "drive": 300.0}, period=0.1)
CASES = {
    "car, Magic Formula": dict(model="ackermann_car", params={}, **CAR),
    "car, contact": dict(model="ackermann_car", params={"tyre_model": "contact"}, **CAR),
    "pan_tilt": dict(model="pan_tilt", params={}, initial={"tilt": 0.1},
                     ctrl={"pan_torque": 0.1, "tilt_torque": 0.05}, period=0.01),
}


def time_steps(plant, case, steps: int) -> float:
    """Wall seconds per physics step over ``steps`` steps from the case's initial state."""
    plant.reset(**case["initial"])
    for name, value in case["ctrl"].items():
        plant.data.ctrl[plant.actuator_index(name)] = value
    start = time.perf_counter()
    plant.step(steps)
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
    print(f"{'model':<20}{'timestep s':>11}{'integrator':>13}{'us/step':>9}{'steps/ctrl':>11}"
          f"{'us/ctrl':>9}{'us adapter':>11}")
    plants = {name: models.make_plant(case["model"], case["params"]) for name, case in CASES.items()}
    for name, plant in plants.items():
        time_steps(plant, CASES[name], 1000)  # warm caches
    per_step = {name: [] for name in CASES}
    for _ in range(args.repeats):  # interleaved: load on the machine hits every variant
        for name, plant in plants.items():
            per_step[name].append(time_steps(plant, CASES[name], args.steps))
    per_ctrl = {}
    for name, plant in plants.items():
        case = CASES[name]
        adapter = statistics.median(time_adapter(plant, 20000) for _ in range(args.repeats))
        step = statistics.median(per_step[name])
        dt = plant.model.opt.timestep
        substeps = round(case["period"] / dt)
        integrator = mujoco.mjtIntegrator(plant.model.opt.integrator).name.removeprefix("mjINT_")
        assert plant.insane() is None and math.isclose(substeps * dt, case["period"])
        per_ctrl[name] = step * substeps
        print(f"{name:<20}{dt:>11g}{integrator:>13}{1e6 * step:>9.2f}{substeps:>11d}"
              f"{1e6 * per_ctrl[name]:>9.0f}{1e6 * adapter:>11.2f}")
    print(f"car control step, Magic Formula / contact: {per_ctrl['car, Magic Formula'] / per_ctrl['car, contact']:.2f}")


if __name__ == "__main__":
    main()
