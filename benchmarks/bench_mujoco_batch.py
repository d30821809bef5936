"""MuJoCo 4.1's ``mujoco.batch.Batch`` against the per-run loop, on the pan-tilt head.

Usage: ``python benchmarks/bench_mujoco_batch.py [--runs 70] [--steps 300] [--repeats 3]``.
Steps ``--runs`` heads of ``pan_tilt_step`` for ``--steps`` control steps with random
controls, three ways, and prints the time per run and control step (us): the bare
``mj_step`` loop over one ``MjData`` per run; that loop with a control write, a sensor
read and a finite check per run (what the closed loop does around the physics); and a
persistent ``Batch`` on one and on two threads with the same writes, reads and check on
its bound arrays. Also whether the batch's sensor data equal the loop's bit for bit.
The closed loop steps such runs in a ``Batch`` (``ecpid.sim.physics``; docs/design.md, section
``ecpid.sim.loop``).
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
from mujoco.batch import Batch

import ecpid
from ecpid.experiment.runner import make_run_plant, resolved_model_params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=70)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    s = ecpid.load_scenario("pan_tilt_step")
    B, K, nsub = args.runs, args.steps, s.control_substeps
    plants = [make_run_plant(s, resolved_model_params(s)) for _ in range(B)]
    m = plants[0].model
    controls = np.random.default_rng(0).uniform(-0.05, 0.05, (K, B, m.nu))

    def bare() -> float:
        for p in plants:
            p.reset(**s.initial)
        start = time.perf_counter()
        for k in range(K):
            for b, p in enumerate(plants):
                p.data.ctrl[:] = controls[k, b]
                mujoco.mj_step(p.model, p.data, nstep=nsub)
        return time.perf_counter() - start

    def per_run() -> tuple[float, np.ndarray]:
        for p in plants:
            p.reset(**s.initial)
        sensors = np.empty((K, B, m.nsensordata))
        start = time.perf_counter()
        for k in range(K):
            for b, p in enumerate(plants):
                p.data.ctrl[:] = controls[k, b]
                mujoco.mj_step(p.model, p.data, nstep=nsub)
                sensors[k, b] = p.data.sensordata
                bool(np.isfinite(p.data.qpos).all())
        return time.perf_counter() - start, sensors

    def batched(threads: int) -> tuple[float, np.ndarray]:
        for p in plants:
            p.reset(**s.initial)
        batch = Batch(m, B, nthread=threads, persistent=True)
        for b, p in enumerate(plants):
            mujoco.mj_getState(p.model, p.data, batch.state[b], mujoco.mjtState.mjSTATE_INTEGRATION)
        ctrl, sensordata, qpos = batch.bind("ctrl"), batch.bind("sensordata"), batch.bind("qpos")
        batch.forward()
        sensors = np.empty((K, B, m.nsensordata))
        start = time.perf_counter()
        for k in range(K):
            ctrl[:] = controls[k]
            batch.step(nstep=nsub)
            sensors[k] = sensordata
            bool(np.isfinite(qpos).all())
        return time.perf_counter() - start, sensors

    per = 1e6 / (K * B)
    print(f"mujoco {mujoco.__version__}; {B} runs x {K} control steps of {nsub} physics steps")
    for _ in range(args.repeats):
        t_bare = bare()
        t_loop, loop_sensors = per_run()
        t_one, batch_sensors = batched(1)
        t_two, _ = batched(2)
        print(f"bare mj_step loop {t_bare * per:.1f} us, with writes/reads/check {t_loop * per:.1f} us, "
              f"Batch 1 thread {t_one * per:.1f} us, 2 threads {t_two * per:.1f} us (per run and control "
              f"step); sensor data bit-identical: {np.array_equal(loop_sensors, batch_sensors)}")


if __name__ == "__main__":
    main()
