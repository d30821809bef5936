"""ecpid.sim.loop: many runs in lockstep give each run the numbers it has alone, bit for bit;
what a controller sees and what the actuators get, on a scripted plant."""

import math
import os
import signal
import warnings

import numpy as np
import pytest

import ecpid
from ecpid.experiment.runner import run_batch

USER = '''
import numpy as np


class Gain:
    signal_names = ("e",)

    def __init__(self, *, dt, k=2.0):
        self.k, self.signals = k, np.zeros(1)

    def update(self, setpoint, measurement):
        self.signals[0] = setpoint - measurement
        return self.k * self.signals[0]

    def reset(self):
        self.signals[:] = 0.0
'''


@pytest.fixture
def mixed(tmp_path, write_scenario):
    """Scenarios of one control grid that differ in seed, noise, delay, a randomised
    parameter and controllers (built-in banks, a user's class, the LQR)."""
    (tmp_path / "user_gain.py").write_text(USER)
    path = write_scenario(duration=2.0, extra='''
        [controllers.user]
        kind = "user_gain:Gain"
        [controllers.lqr]
        kind = "lqr"
        drives = ["pan", "tilt"]
        observe = ["pan_rate", "tilt_rate"]
        q = [100.0, 100.0, 1.0, 1.0]
        r = [0.01, 0.01]
        ''')
    quiet = ecpid.load_scenario(str(path))
    noisy = ecpid.load_scenario(str(path), ["seed=7", "disturbances=[{type='sensor_noise', loop='pan', std=0.01}, "
                                            "{type='sensor_delay', loop='tilt', steps=2}, "
                                            "{type='randomize', param='tilt_mass', low=1.5, high=2.5}, "
                                            "{type='actuator_offset', loop='pan', signal={type='constant', value=0.3}}]"])
    return [(s, c) for s in (quiet, noisy) for c in s.controllers]


def _bits(run):
    return {loop: [np.ascontiguousarray(getattr(t, f)[: run.steps_done]).tobytes()
                   for f in ("setpoint", "measured", "error", "command", "applied", "internals")]
            for loop, t in run.loops.items()}


def test_a_batch_of_many_gives_each_run_its_numbers_alone_bit_for_bit(mixed):
    together = run_batch(mixed)
    assert any(r.runs["ecpidunn"].diverged for r in together if "ecpidunn" in r.runs)  # one stops early
    for pair, result in zip(mixed, together):
        alone = run_batch([pair])[0]
        (name, run), (_, single) = next(iter(result.runs.items())), next(iter(alone.runs.items()))
        assert (run.steps_done, run.diverged, run.reason) == (single.steps_done, single.diverged, single.reason)
        assert _bits(run) == _bits(single), name
        assert run.metrics == single.metrics


def test_the_runner_is_a_batch_of_the_scenarios_controllers(mixed):
    scenario = mixed[-1][0]
    result = ecpid.run(scenario)
    for name, run in result.runs.items():
        alone = run_batch([(scenario, name)])[0].runs[name]
        assert _bits(run) == _bits(alone), name


# -- the loop's quantities, on a scripted plant ------------------------------------------
# A plant whose signals follow a script and that keeps the controls of every step: what a
# controller saw and what the actuators got can be compared with the script exactly.

N = 20  # control steps of the scripted runs (0.2 s at 100 Hz)


class Scripted:
    """The pan-tilt plant's protocol, scripted: ``pan``/``tilt`` read ``script[signal][k]``
    at step k; ``controls[k]`` are the controls held over step k; ``unstable_at``: the
    step after which it reports itself unstable."""

    RANGES = {"pan_torque": (-2.0, 2.0), "tilt_torque": (-1.0, 3.0)}

    def __init__(self, unstable_at=None, steps=N, interrupt_at=None, sigint_at=None, sigints=1):
        k = np.arange(steps + 1)
        self.interrupt_at = interrupt_at
        self.sigint_at, self.sigints = sigint_at, sigints
        self.script = {"pan": 1.0 + 0.01 * k + 0.001 * k * k, "tilt": -0.5 + 0.02 * k}
        self.unstable_at = unstable_at
        self.ctrl = np.zeros(2)
        self.xfrc_applied, self.qfrc_applied, self.wind = np.zeros((5, 6)), np.zeros(2), np.zeros(3)
        self.qpos, self.mocap_pos = np.zeros(2), np.array([[1.0, 2.0, 3.0]])
        self.k, self.controls, self.resets, self.loads, self.targets = 0, [], [], [], []

    def reset(self, **initial):
        self.k, self.controls = 0, []
        self.resets.append(initial)

    def actuator_range(self, name):
        return self.RANGES[name]

    def actuator_index(self, name):
        return list(self.RANGES).index(name)

    def reader(self, signal):
        return lambda: float(self.script[signal][self.k])

    def step(self, nsub):
        if self.k == self.interrupt_at:
            raise KeyboardInterrupt
        if self.k == self.sigint_at:  # a Ctrl-C arrives while this plant steps
            for _ in range(self.sigints):
                os.kill(os.getpid(), signal.SIGINT)
        self.controls.append(self.ctrl.copy())
        self.loads.append((self.xfrc_applied.copy(), self.qfrc_applied.copy(), self.wind.copy()))
        self.k += 1

    def unstable(self):
        return "scripted instability" if self.k == self.unstable_at else None

    def insane(self):
        return None

    def check(self):
        return self.unstable() or self.insane()

    @property
    def time(self):
        return 0.01 * self.k

    def clear_loads(self):
        self.xfrc_applied[:] = 0.0

    BODIES = ("world", "base", "pan_link", "tilt_link", "target")
    #: Every body's frame: turned 90 degrees about z (its x axis is the world's y).
    ROTATION = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    target_depth = 10.0

    def body_rotation(self, index):
        return self.ROTATION

    def body_index(self, name):
        return self.BODIES.index(name)

    def joint_dof(self, name):
        return ("pan", "tilt").index(name)

    def set_target(self, lateral, vertical):
        self.targets.append((lateral, vertical))


class Recorder:
    """A user's controller that keeps what it was given and answers ``commands[k]``."""

    signal_names = ("seen",)

    def __init__(self, commands=None):
        self.commands = np.zeros(N) if commands is None else np.asarray(commands, dtype=float)
        self.seen, self.setpoints, self.signals = [], [], np.zeros(1)

    def set_actuator_limits(self, low, high):
        self.limits = (low, high)

    def update(self, setpoint, measurement):
        self.seen.append(measurement)
        self.setpoints.append(setpoint)
        self.signals[0] = measurement
        return float(self.commands[len(self.seen) - 1])

    def reset(self):
        self.seen, self.setpoints = [], []


def _scripted(short_scenario, disturbances="[]", overrides=(), commands=(None, None), unstable_at=None):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    s = short_scenario(duration=N * 0.01, overrides=[f"disturbances={disturbances}", *overrides])
    plant = Scripted(unstable_at)
    controllers = [Recorder(c) for c in commands]
    loop = ClosedLoop([RunSetup("scripted", s, plant, Plan(s, plant), controllers)])
    loop.run()
    return loop, plant, controllers


def test_a_sensor_delay_of_five_steps_shows_the_controller_the_measurement_of_five_steps_ago(short_scenario):
    loop, plant, (pan, tilt) = _scripted(short_scenario, "[{type='sensor_delay', loop='pan', steps=5}]")
    script = plant.script
    # Step k: the first measurement until k = 5, then the one of step k - 5; tilt undelayed.
    assert pan.seen == [script["pan"][max(k - 5, 0)] for k in range(N)]
    assert tilt.seen == [script["tilt"][k] for k in range(N)]
    trace = loop.runs[0].loops["pan"]
    np.testing.assert_array_equal(trace.measured, script["pan"][:N])  # the trace keeps the plant's
    np.testing.assert_array_equal(trace.error, trace.setpoint - script["pan"][:N])
    np.testing.assert_array_equal(trace.internals[:, 0], pan.seen)
    # Two delays of one loop add up.
    _, _, (pan, _) = _scripted(short_scenario, "[{type='sensor_delay', loop='pan', steps=2}, "
                                               "{type='sensor_delay', loop='pan', steps=1}]")
    assert pan.seen == [script["pan"][max(k - 3, 0)] for k in range(N)]


def test_an_actuator_delay_holds_zero_then_applies_the_command_of_steps_ago(short_scenario):
    commands = 0.1 * np.arange(1, N + 1)
    _, plant, _ = _scripted(short_scenario, "[{type='actuator_delay', loop='pan', steps=1}]", commands=(commands, commands))
    np.testing.assert_array_equal(np.array(plant.controls)[:, 0], np.clip([0.0, *commands[:-1]], -2.0, 2.0))
    loop, plant, _ = _scripted(short_scenario, "[{type='actuator_delay', loop='tilt', steps=3}]",
                               commands=(-commands, commands))
    applied = np.array(plant.controls)
    np.testing.assert_array_equal(applied[:, 0], np.clip(-commands, -2.0, 2.0))  # pan: at once
    np.testing.assert_array_equal(applied[:, 1], np.clip([0.0] * 3 + list(commands[:-3]), -1.0, 3.0))
    tilt = loop.runs[0].loops["tilt"]
    np.testing.assert_array_equal(tilt.command, commands)
    np.testing.assert_array_equal(tilt.applied, applied[:, 1])


def test_offsets_and_noise_are_added_before_saturation_at_the_loops_limits(short_scenario):
    commands = np.linspace(-3.0, 3.0, N)
    loop, plant, (pan, tilt) = _scripted(
        short_scenario, "[{type='actuator_offset', loop='pan', signal={type='constant', value=0.5}}, "
                        "{type='actuator_noise', loop='tilt', std=0.2}, {type='sensor_noise', loop='tilt', std=0.1}]",
        overrides=["loops.pan.limits=[-1.5, 4.0]"], commands=(commands, commands))
    plan = loop.setups[0].plan
    applied = np.array(plant.controls)
    # pan's range: the actuator's (-2, 2) narrowed by the loop's limits (-1.5, 4).
    assert loop.runs[0].loops["pan"].limits == (-1.5, 2.0) and pan.limits == (-1.5, 2.0)
    np.testing.assert_array_equal(applied[:, 0], np.clip(commands + 0.5, -1.5, 2.0))
    np.testing.assert_array_equal(applied[:, 1], np.clip(commands + plan.actuator_add[1], -1.0, 3.0))
    assert np.any(applied[:, 0] == -1.5) and np.any(applied[:, 0] == 2.0)  # both limits reached
    assert np.all(plan.actuator_add[1] != 0.0) and np.all(plan.sensor_add[1] != 0.0)
    # The sensor noise is what the controller sees, not what the trace measured.
    np.testing.assert_array_equal(tilt.seen, plant.script["tilt"][:N] + plan.sensor_add[1])
    np.testing.assert_array_equal(loop.runs[0].loops["tilt"].measured, plant.script["tilt"][:N])
    np.testing.assert_array_equal(loop.runs[0].loops["tilt"].applied, applied[:, 1])


def test_an_angle_loop_pursues_the_setpoints_branch_nearest_the_measurement(short_scenario):
    # pan reads 1.0 .. 1.76 rad; its setpoint 1 + 2 pi (then 0.4 - 4 pi from 0.1 s) is, on
    # the nearest branch, 1 rad (0.4 rad): the error is wrapped to (-pi, pi].
    setpoint = "loops.pan.setpoint={type='steps', initial=7.283185307179586, times=[0.1], values=[-12.166370614359172]}"
    loop, plant, (pan, _) = _scripted(short_scenario, overrides=["loops.pan.angle=true", setpoint])
    y = plant.script["pan"][:N]
    planned = np.where(np.arange(N) < 10, 1.0, 0.4)
    trace = loop.runs[0].loops["pan"]
    np.testing.assert_allclose(trace.error, planned - y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(trace.setpoint, planned, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pan.setpoints, planned, rtol=0, atol=1e-12)
    # Beyond pi the short way round is the other way: 1 + 2 pi - 3.5 is pi - 2.5 from 1 + 2pi.
    far = "loops.pan.setpoint={type='constant', value=-2.5}"
    loop, plant, (pan, _) = _scripted(short_scenario, overrides=["loops.pan.angle=true", far])
    error = loop.runs[0].loops["pan"].error
    np.testing.assert_allclose(error, -2.5 + 2 * math.pi - y, rtol=0, atol=1e-12)
    assert np.all((error > -math.pi) & (error <= math.pi))


def test_a_run_whose_controller_gives_nan_stops_there_and_its_batch_goes_on(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    s = short_scenario(duration=N * 0.01)
    bad = np.zeros(N)
    bad[7] = np.nan
    plants = [Scripted(), Scripted()]
    pans = [Recorder(bad), Recorder()]
    setups = [RunSetup(f"r{b}", s, plants[b], Plan(s, plants[b]), [pans[b], Recorder()]) for b in range(2)]
    loop = ClosedLoop(setups)
    loop.run()
    broken, fine = loop.runs
    assert broken.diverged and broken.diverged_at == pytest.approx(0.07) and broken.steps_done == 8
    assert "loop 'pan': controller output is not finite (nan)" in broken.reason
    assert len(plants[0].controls) == 7 and len(pans[0].seen) == 8  # step 7 is decided, never applied
    assert np.isnan(broken.loops["pan"].applied[7]) and np.isnan(broken.loops["tilt"].measured[7])
    assert np.all(np.isnan(broken.loops["pan"].measured[8:]))
    assert not fine.diverged and fine.steps_done == N and len(plants[1].controls) == N
    # Only the stopped run's lanes lose their internals, and only of the loops after pan.
    internals = {(b, l): broken_or_fine.loops[l].internals[:, 0] for b, broken_or_fine in enumerate(loop.runs)
                 for l in ("pan", "tilt")}
    assert internals[0, "pan"][7] == pans[0].seen[7] and np.isnan(internals[0, "tilt"][7])
    assert not np.isnan(internals[1, "pan"][7]) and not np.isnan(internals[1, "tilt"][7])
    assert np.all(np.isnan(internals[0, "pan"][8:])) and not np.isnan(internals[1, "pan"]).any()


def test_a_plant_found_unstable_stops_its_run_at_the_instant_after_its_step(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    # Run 0's plant is unstable after step 11, at t_12: the rows through that instant are the
    # run's (as a controller's failure at step 7 keeps rows 0-7), row 12 and later are empty
    # although the batch goes on; run 1 runs to the end.
    s = short_scenario(duration=N * 0.01)
    plants = [Scripted(unstable_at=12), Scripted()]
    loop = ClosedLoop([RunSetup(f"r{b}", s, plants[b], Plan(s, plants[b]), [Recorder(), Recorder()])
                       for b in range(2)])
    loop.run()
    run, other = loop.runs
    assert run.diverged and run.reason == "scripted instability" and run.steps_done == 13
    assert run.diverged_at == pytest.approx(0.12) and len(plants[0].controls) == 12
    for name in ("pan", "tilt"):
        trace = run.loops[name]
        assert not np.isnan(trace.applied[11]) and not np.isnan(trace.internals[11]).any()
        for series in (trace.setpoint, trace.measured, trace.error, trace.command, trace.applied):
            assert np.all(np.isnan(series[12:]))
        assert np.all(np.isnan(trace.internals[12:]))
    assert not other.diverged and other.steps_done == N and len(plants[1].controls) == N


def test_a_run_of_one_or_two_steps_says_when_it_diverged(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    for steps, bad_step in ((1, 0), (2, 1)):
        commands = np.zeros(N)
        commands[bad_step] = np.inf
        s = short_scenario(duration=steps * 0.01)
        plant = Scripted()
        loop = ClosedLoop([RunSetup("r", s, plant, Plan(s, plant), [Recorder(commands), Recorder()])])
        loop.run()
        run = loop.runs[0]
        assert run.diverged and run.diverged_at == pytest.approx(0.01 * bad_step) and run.steps_done == steps


def test_runs_of_one_batch_share_their_loops_and_control_grid(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    base = short_scenario(duration=N * 0.01)
    others = {
        "loops": short_scenario(duration=N * 0.01, overrides=["loops={pan=" + (
            "{measure='pan', actuator='pan_torque', setpoint={type='constant', value=0.0}, "
            "gains={kp=1.0, ki=0.0, kd=0.0}}}")]),
        "duration": short_scenario(duration=(N + 1) * 0.01),
        "timestep": short_scenario(duration=N * 0.01, overrides=["physics.timestep=0.0025"]),
        "period": short_scenario(duration=N * 0.02, overrides=["physics.control_period=0.02"]),
    }
    assert others["timestep"].control_substeps != base.control_substeps
    for why, other in others.items():
        setups = [RunSetup(f"r{b}", s, Scripted(), Plan(s, Scripted()), [Recorder()] * len(s.loops))
                  for b, s in enumerate((base, other))]
        with pytest.raises(ValueError, match="has another control grid or other loops: runs of one batch share both"):
            ClosedLoop(setups)


def test_progress_counts_every_step_of_every_run_once_and_the_wall_time_is_shared(short_scenario):
    import time

    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    s = short_scenario(duration=N * 0.01)
    bad = np.zeros(N)
    bad[4] = np.nan
    reports = []
    setups = [RunSetup(f"r{b}", s, Scripted(), Plan(s, Scripted()), [Recorder(c), Recorder()])
              for b, c in enumerate((bad, None, None))]
    loop = ClosedLoop(setups, progress=reports.append)
    assert loop.wall_time_s == 0.0
    start = time.perf_counter()
    loop.run()
    elapsed = time.perf_counter() - start
    # One report a step (20 steps: every step) of the runs still live, then the rest of the
    # batch's share: 3 runs x 20 steps in all, though one stopped at step 4.
    assert reports[:4] == [3, 3, 3, 3] and reports[4] == 2 and sum(reports) == 3 * N
    assert 0.0 < loop.wall_time_s <= elapsed
    assert all(run.wall_time_s == pytest.approx(loop.wall_time_s / 3) for run in loop.runs)
    loop.finish()  # a second finish reports nothing more
    assert sum(reports) == 3 * N and reports[-1] == 0
    # A loop finished before its first step took no time.
    idle = ClosedLoop([RunSetup("r", s, Scripted(), Plan(s, Scripted()), [Recorder(), Recorder()])])
    idle.finish()
    assert idle.wall_time_s == 0.0 and idle.runs[0].wall_time_s == 0.0


def test_frames_capture_the_state_at_every_control_step_and_the_state_the_run_ended_in(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan
    from ecpid.sim.results import Frames

    s = short_scenario(duration=N * 0.01)
    nsub = s.control_substeps
    for capacity, every in ((N + 1, 1), (N, 1), (N // 2 + 1, 2)):
        plant = Scripted()
        frames = Frames(time=np.full(capacity, np.nan), qpos=np.zeros((capacity, 2)), mocap_pos=np.zeros((capacity, 1, 3)),
                        substeps=nsub, every=every)
        loop = ClosedLoop([RunSetup("r", s, plant, Plan(s, plant), [Recorder(), Recorder()], frames)])
        loop.run()
        captured = N // every
        np.testing.assert_allclose(frames.time[:captured], 0.01 * every * np.arange(captured))
        assert frames.count == min(captured + 1, capacity)
        np.testing.assert_array_equal(frames.mocap_pos[:frames.count], [[[1.0, 2.0, 3.0]]] * frames.count)
        if capacity > captured:  # room for the state the run ended in
            assert frames.time[captured] == pytest.approx(0.01 * N)
        assert len(plant.controls) == N


def test_an_interrupted_batch_keeps_the_steps_each_run_completed(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    # Ctrl-C in run 1's plant step 5: run 0 has completed step 5, run 1 only steps 0-4.
    s = short_scenario(duration=N * 0.01)
    plants = [Scripted(), Scripted(interrupt_at=5)]
    loop = ClosedLoop([RunSetup(f"r{b}", s, plants[b], Plan(s, plants[b]), [Recorder(), Recorder()])
                       for b in range(2)])
    with pytest.raises(KeyboardInterrupt):
        loop.run()
    done, cut = loop.runs
    assert (done.steps_done, cut.steps_done) == (6, 5) and not cut.diverged
    assert not np.isnan(done.loops["pan"].measured[5]) and np.isnan(done.loops["pan"].measured[6])
    trace = cut.loops["pan"]
    assert not np.isnan(trace.measured[:5]).any() and not np.isnan(trace.applied[:5]).any()
    assert np.all(np.isnan(trace.measured[5:])) and np.all(np.isnan(trace.applied[5:]))
    assert np.all(np.isnan(trace.internals[5:]))


def test_a_ctrl_c_stops_a_batch_at_the_end_of_its_step_and_a_second_at_once(short_scenario, sigint_handler):
    sigint_handler(signal.default_int_handler)  # as a terminal's Ctrl-C finds it
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    # SIGINT in run 0's plant step 5: run 1 still completes step 5, then the loop stops.
    s = short_scenario(duration=N * 0.01)
    plants = [Scripted(sigint_at=5), Scripted()]
    loop = ClosedLoop([RunSetup(f"r{b}", s, plants[b], Plan(s, plants[b]), [Recorder(), Recorder()])
                       for b in range(2)])
    with pytest.raises(KeyboardInterrupt):
        loop.run()
    assert [run.steps_done for run in loop.runs] == [6, 6] and [len(p.controls) for p in plants] == [6, 6]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    # Two in the same step: the second raises there, inside run 0's step 5.
    plants = [Scripted(sigint_at=5, sigints=2), Scripted()]
    loop = ClosedLoop([RunSetup(f"r{b}", s, plants[b], Plan(s, plants[b]), [Recorder(), Recorder()])
                       for b in range(2)])
    with pytest.raises(KeyboardInterrupt):
        loop.run()
    assert [run.steps_done for run in loop.runs] == [5, 5] and [len(p.controls) for p in plants] == [5, 5]


def test_loops_the_caller_drives_take_its_commands_in_the_order_of_external(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    # The caller (an agent) drives tilt in run 0 and pan in run 1; a controller the other.
    s = short_scenario(duration=N * 0.01)
    plants = [Scripted(), Scripted()]
    mine = [Recorder(np.full(N, 0.5)), Recorder(np.full(N, -0.5))]
    loop = ClosedLoop([RunSetup("r0", s, plants[0], Plan(s, plants[0]), [mine[0], None]),
                       RunSetup("r1", s, plants[1], Plan(s, plants[1]), [None, mine[1]])])
    assert list(loop.external) == [2, 1]  # flat (loop, run): tilt of run 0, pan of run 1
    _drive(loop)
    run0, run1 = (np.array(p.controls) for p in plants)
    np.testing.assert_array_equal(run0[:, 0], np.full(N, 0.5))
    np.testing.assert_allclose(run0[:, 1], np.clip(0.1 * np.arange(N), -1.0, 3.0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(run1[:, 0], np.clip(-0.1 * np.arange(N), -2.0, 2.0), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(run1[:, 1], np.full(N, -0.5))
    assert loop.runs[0].loops["tilt"].internals.shape == (N, 0) and len(mine[1].seen) == N
    assert loop.runs[0].loops["tilt"].internals.dtype == np.float64
    # The caller drives every loop (no bank: decide() takes a path of its own), as an env does.
    plant = Scripted()
    loop = ClosedLoop([RunSetup("r", s, plant, Plan(s, plant), [None, None])])
    _drive(loop)
    controls = np.array(plant.controls)
    assert not loop.runs[0].diverged and len(controls) == N
    np.testing.assert_array_equal(controls[:, 0], np.clip(0.1 * np.arange(N), -2.0, 2.0))
    np.testing.assert_array_equal(controls[:, 1], np.clip(-0.1 * np.arange(N), -1.0, 3.0))


def _drive(loop):
    """Step ``loop`` to its end as an environment does, the caller's commands at step k
    ``[0.1 k, -0.1 k]`` (in the order of ``loop.external``)."""
    while not loop.done:
        loop.observe()
        loop.decide(np.array([0.1 * loop.k, -0.1 * loop.k]))
        loop.act()
        loop.advance()
    loop.finish()


@pytest.mark.parametrize("steps, every", [(300, 1), (400, 2)])
def test_progress_is_reported_at_most_200_times_a_run_in_whole_steps(short_scenario, steps, every):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    s = short_scenario(duration=steps * 0.01)
    reports = []
    plant = Scripted(steps=steps)
    loop = ClosedLoop([RunSetup("r", s, plant, Plan(s, plant), [Recorder(np.zeros(steps)), Recorder(np.zeros(steps))])],
                      progress=reports.append)
    loop.run()
    assert reports[:-1] == [every] * (steps // every) and reports[-1] == 0
    assert all(isinstance(r, int) for r in reports)


def test_loads_wind_and_the_target_reach_the_plant_during_their_step(short_scenario):
    # On tilt_link: 2 N along world y, 0.5 N along its own x (world y, turned), and 0.3 N m
    # about its own z; 0.25 N m on the pan joint from 0.1 s; wind 3 m/s along x; a target.
    loop, plant, _ = _scripted(short_scenario, "[{type='force', body='tilt_link', axis=[0.0, 1.0, 0.0], signal={type='constant', value=2.0}}, "
                                               "{type='force', body='tilt_link', axis=[1.0, 0.0, 0.0], frame='body', signal={type='constant', value=0.5}}, "
                                               "{type='torque', body='tilt_link', axis=[0.0, 0.0, 1.0], frame='body', signal={type='constant', value=0.3}}, "
                                               "{type='joint_torque', joint='pan', signal={type='steps', times=[0.1], values=[0.25]}}, "
                                               "{type='wind', direction=[1.0, 0.0, 0.0], signal={type='constant', value=3.0}}]",
                               overrides=["target={lateral={type='sinusoid', amplitude=1.0, omega=3.0, offset=1.0}, "
                                          "vertical={type='sinusoid', amplitude=2.0, omega=1.0}}"])
    plan = loop.setups[0].plan
    for k, (xfrc, qfrc, wind) in enumerate(plant.loads):
        np.testing.assert_allclose(xfrc[3], [0.0, 2.5, 0.0, 0.0, 0.0, 0.3], rtol=0, atol=1e-15)
        assert not xfrc[[0, 1, 2, 4]].any()
        np.testing.assert_array_equal(qfrc, [0.25 if k >= 10 else 0.0, 0.0])
        np.testing.assert_array_equal(wind, [3.0, 0.0, 0.0])
    assert plant.targets == [(plan.target[k, 0], plan.target[k, 1]) for k in range(N)]
    assert plan.target[5, 0] != plan.target[0, 0]
    # Wind alone is a load too.
    _, plant, _ = _scripted(short_scenario, "[{type='wind', direction=[0.0, 1.0, 0.0], signal={type='constant', value=-2.0}}]")
    assert all(np.array_equal(wind, [0.0, -2.0, 0.0]) for *_, wind in plant.loads)
    assert plant.targets == []


class Doubled:
    """A user's controller with a bank of its own (``bank``), grouped by ``bank_group``."""

    signal_names = ()
    banks = []
    gain = 2.0  # each lane's command: gain * (setpoint - measurement)

    def __init__(self, group):
        self.bank_group = group

    def set_actuator_limits(self, low, high):
        pass

    def update(self, setpoint, measurement):
        raise AssertionError("the loop advances these through their bank")

    def reset(self):
        pass

    @classmethod
    def bank(cls, controllers):
        from ecpid.controllers.base import Bank

        assert len({c.bank_group for c in controllers}) == 1, "one bank_group a bank"

        gain = cls.gain

        class Lanes(Bank):
            def update(self, setpoints, measurements, observed=None):
                return gain * (setpoints - measurements)

            def reset(self):
                pass

        bank = Lanes(len(controllers))
        cls.banks.append((bank, [c.bank_group for c in controllers]))
        return bank


def test_a_class_with_its_own_bank_is_advanced_by_it_one_bank_per_group(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    Doubled.banks.clear()
    s = short_scenario(duration=N * 0.01)
    plants = [Scripted(), Scripted()]
    loop = ClosedLoop([RunSetup(f"r{b}", s, plants[b], Plan(s, plants[b]), [Doubled("a"), Doubled("b" if b else "a")])
                       for b in range(2)])
    loop.run()
    assert sorted(groups for _, groups in Doubled.banks) == [["a", "a", "a"], ["b"]]
    for plant in plants:
        applied = np.array(plant.controls)
        expected = 2.0 * (np.array([loop.runs[0].loops[name].setpoint for name in ("pan", "tilt")]).T
                          - np.stack([plant.script["pan"][:N], plant.script["tilt"][:N]], axis=1))
        np.testing.assert_allclose(applied, np.clip(expected, [-2.0, -1.0], [2.0, 3.0]), rtol=0, atol=1e-15)


class DoubledPair(Doubled):
    """A multi-loop controller of pan and tilt with a bank of its own."""

    drives, observe = ("pan", "tilt"), ()
    banks = []
    gain = -1.0

    def set_actuator_limits(self, limits):
        pass


def test_a_multi_loop_class_with_its_own_bank_is_advanced_by_it_one_bank_per_group(short_scenario):
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    DoubledPair.banks.clear()
    s = short_scenario(duration=N * 0.01)
    plants = [Scripted() for _ in range(3)]
    pairs = [DoubledPair(g) for g in ("a", "b", "a")]
    loop = ClosedLoop([RunSetup(f"r{b}", s, plants[b], Plan(s, plants[b]), [pairs[b], pairs[b]]) for b in range(3)])
    loop.run()
    assert sorted(groups for _, groups in DoubledPair.banks) == [["a", "a"], ["b"]]
    assert not any(run.diverged for run in loop.runs)
    sp = np.array([loop.runs[0].loops[name].setpoint for name in ("pan", "tilt")]).T
    y = np.stack([plants[0].script["pan"][:N], plants[0].script["tilt"][:N]], axis=1)
    for plant in plants:
        np.testing.assert_allclose(np.array(plant.controls), np.clip(y - sp, [-2.0, -1.0], [2.0, 3.0]),
                                   rtol=0, atol=1e-15)



def _numpy_sense(k, y, live, planned, add, delay, angle, measured):
    """The numpy formulation ClosedLoop.observe had before its kernel (the reference)."""
    y = np.where(live[None, :], y, 0.0)
    measured[:, :, k] = y
    L, B = y.shape
    rows = np.arange(L * B).reshape(L, B) * measured.shape[2]
    seen = np.take(measured, rows + np.maximum(k - delay, 0)) + add
    error = planned - y
    sp, trace = planned.copy(), planned.copy()
    for l in np.flatnonzero(angle):
        error[l] = math.pi - np.remainder(math.pi - error[l], 2.0 * math.pi)
        trace[l] = y[l] + error[l]
        sp[l] = seen[l] + (math.pi - np.remainder(math.pi - (planned[l] - seen[l]), 2.0 * math.pi))
    return y, seen, sp, error, trace


def _numpy_actuate(k, commands, delay, add, low, high, command_trace):
    L, B = commands.shape
    rows = np.arange(L * B).reshape(L, B) * command_trace.shape[2]
    past = np.take(command_trace, rows + np.maximum(k - delay, 0))
    a = np.where(delay == 0, commands, np.where(k >= delay, past, 0.0)) + add
    return np.minimum(np.maximum(a, low), high)


def _same_bits(a, b) -> bool:
    """Bit for bit where not nan (a nan's sign and payload say nothing), nan where nan."""
    nan = np.isnan(a)
    return np.array_equal(nan, np.isnan(b)) and np.array_equal(a[~nan].view(np.int64), b[~nan].view(np.int64))


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "interpreted"])
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_the_step_kernels_compute_what_numpy_did_bit_for_bit(compiled):
    from ecpid.sim import loop as closed_loop

    from ecpid.compiled import kernel_named

    sense, actuate = (kernel_named(closed_loop.__name__, name) for name in ("_sense", "_actuate"))
    sense, actuate = (sense.compiled(), actuate.compiled()) if compiled else (sense.py_func, actuate.py_func)
    rng = np.random.default_rng(1)
    specials = np.array([math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 0.0, -0.0, 1e300, np.nan, np.inf, -np.inf])
    for trial in range(200):
        L, B, n = int(rng.integers(1, 4)), int(rng.integers(1, 6)), 12
        k = int(rng.integers(0, n))
        y = rng.normal(0.0, 4.0, (L, B))
        planned = rng.normal(0.0, 4.0, (L, B))
        y.flat[rng.integers(0, y.size)] = rng.choice(specials)
        planned.flat[rng.integers(0, y.size)] = rng.choice(specials)
        live = rng.random(B) > 0.2
        delay = rng.integers(0, 4, (L, B)) * (rng.random((L, B)) > 0.5)
        angle = rng.random(L) > 0.4
        add = rng.normal(0.0, 0.1, (L, B))
        measured = rng.normal(size=(L, B, n))
        expect = _numpy_sense(k, y, live, planned, add, delay, angle, measured.copy())
        got = [y.copy(), np.zeros((L, B)), np.zeros((L, B)), np.zeros((L, B))]
        traces = [measured.copy(), np.zeros((L, B, n)), np.zeros((L, B, n))]
        sense(k, got[0], live, got[1], got[2], got[3], planned, add, delay, angle, *traces)
        for value, reference in zip([*got, traces[1][:, :, k]], expect):
            assert _same_bits(value, reference)
        assert _same_bits(traces[0][:, :, k], expect[0]) and _same_bits(traces[2][:, :, k], expect[3])
        commands = rng.normal(0.0, 3.0, (L, B))
        commands.flat[rng.integers(0, commands.size)] = rng.choice(specials)
        low, high = -rng.uniform(0.5, 2.0, (L, B)), rng.uniform(0.5, 2.0, (L, B))
        command_trace = rng.normal(0.0, 3.0, (L, B, n))
        applied, applied_trace = np.zeros((L, B)), np.zeros((L, B, n))
        actuate(k, commands, delay, add, low, high, command_trace, applied, applied_trace)
        reference = _numpy_actuate(k, commands, delay, add, low, high, command_trace)
        assert _same_bits(applied, reference) and _same_bits(applied_trace[:, :, k], reference)


def test_a_built_in_bank_that_overflows_stops_its_run_without_a_numpy_warning(short_scenario):
    from ecpid.controllers.pid import PID
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    # pan: 1e300 N m/rad times an error of about 1e10 rad is beyond float64: inf.
    s = short_scenario(duration=N * 0.01, overrides=["loops.pan.setpoint={type='constant', value=1e10}"])
    plant = Scripted()
    loop = ClosedLoop([RunSetup("r", s, plant, Plan(s, plant), [PID(1e300, 0.0, 0.0, dt=0.01), Recorder()])])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loop.run()
    run = loop.runs[0]
    assert run.diverged and run.reason == "loop 'pan': controller output is not finite (inf)"
    assert run.steps_done == 1 and len(plant.controls) == 0
    # Stepped by its caller, as an environment does: decide() ignores them too.
    plant = Scripted()
    loop = ClosedLoop([RunSetup("r", s, plant, Plan(s, plant), [PID(1e300, 0.0, 0.0, dt=0.01), Recorder()])])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loop.observe()
        loop.decide()
    loop.finish()
    assert loop.runs[0].reason == "loop 'pan': controller output is not finite (inf)"


MULTI = """
import numpy as np


class Pair:
    def __init__(self, *, dt, drives, observe=()):
        self.drives, self.observe, self.signals = tuple(drives), tuple(observe), np.zeros(0)

    def set_actuator_limits(self, limits):
        pass

    def update(self, setpoints, measurements, observed):
        return 0.5 * (setpoints - measurements)

    def reset(self):
        pass
"""
THREE = """<mujoco><worldbody><body><joint name="a" axis="0 1 0"/><geom size="0.1" mass="1"/>
<body pos="0 0 -0.3"><joint name="b" axis="0 1 0"/><geom size="0.1" mass="1"/>
<body pos="0 0 -0.3"><joint name="c" axis="0 1 0"/><geom size="0.1" mass="1"/></body></body></body></worldbody>
<actuator><motor name="ma" joint="a" ctrlrange="-5 5"/><motor name="mb" joint="b" ctrlrange="-5 5"/>
<motor name="mc" joint="c" ctrlrange="-5 5"/></actuator></mujoco>"""


def test_a_multi_loop_controller_of_the_first_loops_leaves_the_next_one_to_its_own(tmp_path):
    (tmp_path / "three.xml").write_text(THREE)
    (tmp_path / "pair_ctrl.py").write_text(MULTI)
    loops = "".join(f"""
[loops.{j}]
measure = "joint:{j}"
actuator = "m{j}"
setpoint = {{ type = "constant", value = 0.1 }}
gains = {{ kp = 4.0, ki = 0.0, kd = 0.0 }}
""" for j in "abc")
    (tmp_path / "three.toml").write_text(f"""
name = "three"
description = "a pair of loops and one more"
model = "three.xml"
duration = 0.05
[physics]
control_period = 0.01
{loops}
[controllers.pair]
kind = "pair_ctrl:Pair"
drives = ["a", "b"]
rest = "pid"
[controllers.pid]
kind = "pid"
""")
    run = ecpid.run(ecpid.load_scenario(str(tmp_path / "three.toml")), controllers=["pair"]).runs["pair"]
    assert not run.diverged
    c = run.loops["c"]  # the third loop is its rest PID's: 4 N m/rad on 0.1 rad at the start
    assert c.command[0] == pytest.approx(4.0 * 0.1) and c.internal_names == ("p", "i", "d")
    for name in "ab":
        np.testing.assert_allclose(run.loops[name].command, 0.5 * run.loops[name].error, rtol=1e-15)


def test_a_bank_whose_runs_have_all_stopped_computes_nothing(monkeypatch):
    """Paper-mode EC-PIDUNN diverges within a second of pan_tilt_step's step: from then on
    its bank (both seeds' lanes) is not updated while the PID's run goes on, and each
    run still has its numbers alone, bit for bit."""
    from ecpid.controllers.ecpidunn import ECPIDUNNBank

    calls = []
    update = ECPIDUNNBank.update

    def counted(self, *args):
        calls.append(1)
        return update(self, *args)

    scenarios = [ecpid.load_scenario("pan_tilt_step", {"duration": 3.0, "seed": seed}) for seed in (0, 1)]
    monkeypatch.setattr(ECPIDUNNBank, "update", counted)
    results = run_batch([(scenarios[0], "pid"), (scenarios[0], "ecpidunn"), (scenarios[1], "ecpidunn")])
    pid, *networks = (r.runs[name] for r, name in zip(results, ["pid", "ecpidunn", "ecpidunn"]))
    assert all(run.diverged for run in networks) and not pid.diverged and pid.steps_done == 300
    assert len(calls) == max(run.steps_done for run in networks) < 100
    for scenario, run in zip(scenarios, networks):
        alone = run_batch([(scenario, "ecpidunn")])[0].runs["ecpidunn"]
        for loop in scenario.loops:
            for series in ("measured", "command", "applied", "internals"):
                a, b = getattr(run.loops[loop], series), getattr(alone.loops[loop], series)
                assert a.tobytes() == b.tobytes(), (loop, series)
