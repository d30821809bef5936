"""Cost of an environment step against the plant's physics.

Usage: ``python benchmarks/bench_env.py [SCENARIO] [--repeats R]`` (default
``pan_tilt_step``). One episode of ``ecpid.make_env(SCENARIO)``, the agent driving every loop, is stepped with
precomputed actions (uniform in the action space, seeded: no agent cost), then its
applied controls are replayed open loop through bare ``mj_step(nstep)`` calls from the
same initial state (the physics alone, as ``bench_runner.py``; for the head, whose
plant is ``mj_step`` alone). Prints, per control
step, the env step, the shared closed loop alone (``ClosedLoop`` driven directly with
the same commands: what the env adds is the difference), the bare physics, and the
ratio env step / physics (target <= 1.5), each the best of R episodes (the machine is
shared: the best is the one least disturbed; timeit's convention). The kernels are
compiled first: the steady state of a training run, whose process compiles them once it
has spent ``ecpid.compiled.INTERPRETED_SECONDS`` in them (about ten pan-tilt episodes);
``--interpreted`` times the episodes before that instead.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

import ecpid
from ecpid.compiled import KERNELS
from ecpid.plants import registry as models
from ecpid.experiment.runner import resolved_model_params
from ecpid.sim.loop import ClosedLoop, RunSetup
from ecpid.sim.plan import Plan


def env_episode(env, actions) -> float:
    """Wall seconds of the env steps of one episode (reset excluded)."""
    env.reset(seed=0)
    step = env.step
    start = time.perf_counter()
    for action in actions:
        step(action)
    return time.perf_counter() - start


def loop_episode(scenario, env, actions) -> float:
    """Wall seconds of the closed loop alone, with the env's loops external, same commands."""
    plant = env.unwrapped._episode.plant
    loop = ClosedLoop([RunSetup("bare", scenario, plant, Plan(scenario, plant), [None] * len(scenario.loops))])
    start = time.perf_counter()
    for action in actions:
        loop.observe()
        loop.decide(action)
        loop.act()
        loop.advance()
    return time.perf_counter() - start


def bare_replay(scenario, run) -> float:
    """Wall seconds of the physics alone, replaying ``run``'s applied controls."""
    plant = models.make_plant(scenario.model_ref, resolved_model_params(scenario), timestep=scenario.physics.timestep)
    plant.reset(**scenario.initial)
    indices = [plant.actuator_index(scenario.loops[name].actuator) for name in scenario.loops]
    applied = [run.loops[name].applied for name in scenario.loops]
    model, data, nsub = plant.model, plant.data, scenario.control_substeps
    start = time.perf_counter()
    for k in range(run.steps_done):
        for index, column in zip(indices, applied):
            data.ctrl[index] = column[k]
        mujoco.mj_step(model, data, nstep=nsub)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="pan_tilt_step")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--interpreted", action="store_true",
                        help="time the episodes a process runs before its kernels compile")
    args = parser.parse_args()
    scenario = ecpid.load_scenario(args.scenario)
    env = ecpid.make_env(scenario, controllers={})  # every loop in the action (none held)
    if not args.interpreted:  # every kernel defined by now (the env's modules imported)
        for compiled_kernel in KERNELS:
            compiled_kernel.compiled()
    rng = np.random.default_rng(0)
    actions = [rng.uniform(env.action_space.low, env.action_space.high) for _ in range(scenario.n_control_steps)]
    envs, loops, bares = [], [], []
    for _ in range(args.repeats):
        envs.append(env_episode(env, actions))
        if env.run.steps_done != scenario.n_control_steps:
            raise SystemExit(f"the episode ended early: {env.run.reason}")
        loops.append(loop_episode(scenario, env, actions))
        bares.append(bare_replay(scenario, env.run))
    n = scenario.n_control_steps
    e, c, b = (min(x) / n * 1e6 for x in (envs, loops, bares))
    print(f"{scenario.name}: {n} control steps x {scenario.control_substeps} physics steps, "
          f"best of {args.repeats} episodes, kernels {'interpreted' if args.interpreted else 'compiled'}, "
          "us per control step")
    print(f"env step {e:.1f}  closed loop alone {c:.1f}  bare physics {b:.1f}")
    print(f"env step / physics: {e / b:.2f} (target <= 1.5); closed loop / physics: {c / b:.2f}; "
          f"the env's own share: {e - c:.1f} us per step")


if __name__ == "__main__":
    main()
