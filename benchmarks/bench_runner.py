"""Closed-loop overhead of the scenario runner against bare physics.

Usage: ``python benchmarks/bench_runner.py [SCENARIO] [--repeats R]`` (default
``ackermann_paper``). For each controller the scenario is run closed loop (no
recording), then its applied controls are replayed open loop through bare
``mj_step(nstep)`` calls from the same initial state: the same physics steps on the
same trajectory, without sensors, controllers or bookkeeping. (Not so for the car: its
plant computes the drag and, on the Magic Formula, the tyre forces every physics step,
which a bare replay leaves out, so the car's replay leaves its trajectory;
``bench_floor.py`` replays them as they were computed.) Prints the ratio
closed-loop / bare (target <= 1.3), and the same with recording to a temporary
``.rrd`` (target <= 2.0) together with the recording size per simulated minute.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import mujoco

from ecpid.plants import registry as models
from ecpid.experiment.runner import resolved_model_params, run_scenario
from ecpid.sim.scenario import load_scenario


def bare_replay(scenario, run) -> float:
    """Wall seconds of the physics alone, replaying ``run``'s applied controls."""
    plant = models.make_plant(scenario.model_ref, resolved_model_params(scenario),
                              timestep=scenario.physics.timestep)
    plant.reset(**scenario.initial)
    indices = [plant.actuator_index(scenario.loops[name].actuator) for name in scenario.loops]
    applied = [run.loops[name].applied for name in scenario.loops]
    model, data, nsub = plant.model, plant.data, scenario.control_substeps
    # A diverged run's last row holds the non-finite control that ended it: not replayed.
    steps = run.steps_done - 1 if run.diverged else run.steps_done
    start = time.perf_counter()
    for k in range(steps):
        for index, column in zip(indices, applied):
            data.ctrl[index] = column[k]
        mujoco.mj_step(model, data, nstep=nsub)
    return time.perf_counter() - start


def main() -> None:
    """Print, per controller, closed-loop and bare-physics seconds, their ratio, and the
    loop's own cost per control step (closed minus bare, us): what a controller adds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="ackermann_paper")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)

    print(f"{scenario.name}: {scenario.n_control_steps} control steps x "
          f"{scenario.control_substeps} physics steps, median of {args.repeats}")
    print(f"{'controller':<14}{'closed s':>10}{'bare s':>10}{'ratio':>8}{'us/step':>10}")
    for name in scenario.controllers:
        closed, bare = [], []
        for _ in range(args.repeats):
            result = run_scenario(scenario, controllers=[name])
            run = result.runs[name]
            closed.append(run.wall_time_s)
            bare.append(bare_replay(scenario, run))
        c, b = statistics.median(closed), statistics.median(bare)
        note = f"  (diverged at {run.diverged_at:.3g} s)" if run.diverged else ""
        overhead_us = (c - b) / max(run.steps_done, 1) * 1e6  # loop + controller per control step
        print(f"{name:<14}{c:>10.3f}{b:>10.3f}{c / b:>8.3f}{overhead_us:>10.1f}{note}")

    # With recording: the whole job (all controllers) against the bare physics of all.
    with tempfile.TemporaryDirectory() as tmp:
        walls = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            result = run_scenario(scenario, out=tmp, recording=True)
            walls.append(time.perf_counter() - start)
        bare_total = sum(bare_replay(scenario, run) for run in result.runs.values())
        size = (Path(tmp) / scenario.name / "recording.rrd").stat().st_size
        minutes = sum(run.steps_done for run in result.runs.values()) * \
            scenario.physics.control_period / 60.0
        wall = statistics.median(walls)
        print(f"with recording: job {wall:.3f} s, bare physics {bare_total:.3f} s, "
              f"ratio {wall / bare_total:.3f}; recording {size / 1e6:.2f} MB, "
              f"{size / 1e6 / minutes:.2f} MB per simulated minute (all controllers)")


if __name__ == "__main__":
    main()
