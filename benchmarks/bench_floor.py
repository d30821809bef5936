"""A sweep against its physics floor, and the car's ``Plant.step`` against the same floor.

Usage: ``python benchmarks/bench_floor.py [SCENARIO ...] [--seeds 10] [--repeats 3]``
(default ``pan_tilt_step ackermann_step``). For each scenario:

- ``sweep``: the wall time of ``ecpid.sweep`` from nothing stored (seeds 0..N-1, every
  controller, one job, validation to written table);
- ``floor``: MuJoCo's own stepping on the same trajectories: each run the sweep computes
  replayed through bare ``mj_step`` with the controls it applied (the car: every physics
  step's drag force and, on the Magic Formula, tyre controls and spin damping as the run
  computed them, so the drag and tyre laws' arithmetic is all the floor leaves out),
  summed over the runs. A controller
  without random parts is one run for all the seeds (``experiment.runner.random_parts``):
  the sweep computes it once, and so does the floor; ``every row`` is the floor of one
  run per row, what the sweep would step without that sharing;
- ``Plant.step``: the same runs stepped by the plant adapter (for the car, the compiled
  drag and tyre kernels between ``mj_step1`` and ``mj_step2``), from the recorded loop
  controls.

Prints ``sweep / floor`` (target <= 1.3) and ``Plant.step / floor`` (target <= 1.25 for
the Magic Formula car). Each timing is the best of ``--repeats``, interleaved.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import mujoco
import numpy as np

import ecpid
from ecpid.experiment.runner import make_run_plant, random_parts, resolved_model_params, run_batch


def trajectories(scenario_name: str, seeds: int):
    """Per run the sweep computes: (scenario, plant, loop controls per control step, the
    car's drag and tyre inputs per physics step or None, control steps replayed, rows it
    stands for)."""
    runs = []
    for seed in range(seeds):
        scenario = ecpid.load_scenario(scenario_name, {"seed": seed})
        shared = [name for name in scenario.controllers if not random_parts(scenario, name)]
        pairs = [(scenario, name) for name in scenario.controllers if seed == 0 or name not in shared]
        for (s, name), result in zip(pairs, run_batch(pairs)):
            run = result.runs[name]
            steps = run.steps_done - 1 if run.diverged else run.steps_done
            applied = np.stack([run.loops[loop].applied[:steps] for loop in s.loops], axis=1)
            plant = make_run_plant(s, resolved_model_params(s))
            runs.append([s, plant, applied, None, steps, seeds if name in shared else 1])
    for entry in runs:  # record every physics step's drag and tyre controls (the car)
        s, plant, applied, _, steps, _ = entry
        if not hasattr(plant, "_drag_force"):
            continue
        indices = [plant.actuator_index(s.loops[loop].actuator) for loop in s.loops]
        plant.reset(**s.initial)
        d, nsub, tyres = plant.data, s.control_substeps, plant._tyres
        inputs = np.empty((steps * nsub, 19 if tyres else 3))
        for k in range(steps):
            d.ctrl[indices] = applied[k]
            for j in range(nsub):
                plant.step(1)  # what it wrote between mj_step1 and mj_step2 stays in its buffers
                row = inputs[k * nsub + j]
                row[:3] = plant._drag_force
                if tyres:
                    row[3:15] = plant._tyre_ctrl
                    row[15:] = plant._spin_damping
        entry[3] = inputs
    return runs


def floor(runs, rows: bool = False) -> float:
    """Seconds of bare ``mj_step`` replaying every run (once per row it stands for if ``rows``)."""
    return sum(replay(run) * (run[5] if rows else 1) for run in runs)


def replay(run) -> float:
    """Seconds of bare ``mj_step`` replaying one run."""
    s, plant, applied, inputs, steps, _ = run
    indices = [plant.actuator_index(s.loops[loop].actuator) for loop in s.loops]
    plant.reset(**s.initial)
    m, d, nsub = plant.model, plant.data, s.control_substeps
    step = mujoco.mj_step
    if inputs is None:
        started = time.perf_counter()
        for k in range(steps):
            d.ctrl[indices] = applied[k]
            step(m, d, nstep=nsub)
        return time.perf_counter() - started
    drag, tyres = plant._drag_force, plant._tyres
    ctrl, damping = (plant._tyre_ctrl, plant._spin_damping) if tyres else (None, None)
    started = time.perf_counter()
    for k in range(steps):
        d.ctrl[indices] = applied[k]
        for j in range(nsub):
            row = inputs[k * nsub + j]
            drag[:] = row[:3]
            if tyres:
                ctrl[:] = row[3:15]
                damping[:] = row[15:]
            step(m, d)
    return time.perf_counter() - started


def plant_steps(runs) -> float:
    """Seconds of ``Plant.step`` over the same runs, from the recorded loop controls."""
    total = 0.0
    for s, plant, applied, _, steps, _ in runs:
        indices = [plant.actuator_index(s.loops[loop].actuator) for loop in s.loops]
        plant.reset(**s.initial)
        ctrl, nsub, step = plant.ctrl, s.control_substeps, plant.step
        started = time.perf_counter()
        for k in range(steps):
            ctrl[indices] = applied[k]
            step(nsub)
        total += time.perf_counter() - started
    return total


def sweep_time(scenario_name: str, seeds: int) -> float:
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        ecpid.sweep(scenario_name, seeds=list(range(seeds)), jobs=1, out=out)
        return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=["pan_tilt_step", "ackermann_step"])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"mujoco {mujoco.__version__}; best of {args.repeats}, interleaved; one job")
    for name in args.scenarios:
        runs = trajectories(name, args.seeds)
        plant_steps(runs[:2])  # compile and warm up
        sweeps, floors, plants, every = [], [], [], []
        for _ in range(args.repeats):
            sweeps.append(sweep_time(name, args.seeds))
            floors.append(floor(runs))
            plants.append(plant_steps(runs))
            every.append(floor(runs, rows=True))
        s, f, p, e = min(sweeps), min(floors), min(plants), min(every)
        print(f"{name}: {len(runs)} runs for {sum(run[5] for run in runs)} rows; sweep {s:.2f} s, floor {f:.2f} s, "
              f"Plant.step {p:.2f} s, every row {e:.2f} s; sweep / floor {s / f:.3f} (target <= 1.3), "
              f"Plant.step / floor {p / f:.3f}, sweep / every row {s / e:.3f}")


if __name__ == "__main__":
    main()
