"""Runs whose physics one ``mujoco.batch.Batch`` steps (``ecpid.sim.physics``) have the
numbers they have stepping their own ``MjData``, bit for bit, and which runs share one."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest

import ecpid
from ecpid.experiment import runner
from ecpid.plants.registry import make_plant
from ecpid.sim import loop as sim_loop
from ecpid.sim.physics import PhysicsBatch, batchable, layout
from ecpid.sim.plan import Plan


def _bits(run):
    return {loop: [np.ascontiguousarray(getattr(t, f)).tobytes()
                   for f in ("setpoint", "measured", "error", "command", "applied", "internals")]
            for loop, t in run.loops.items()}


def _plant_state(plant):
    """Everything of the plant's ``MjData`` a later reader could see."""
    m, d = plant.model, plant.data
    state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return [state.tobytes(), d.warning.number.tobytes(), d.xpos.tobytes(), d.sensordata.tobytes(),
            d.xfrc_applied.tobytes(), d.qfrc_applied.tobytes()]


def _run(monkeypatch, pairs, batch_physics):
    """``run_batch(pairs)`` with the physics batch on or off; the results and the loop."""
    loops = []

    def closed_loop(setups, **kwargs):
        loops.append(sim_loop.ClosedLoop(setups, batch_physics=batch_physics, **kwargs))
        return loops[-1]

    monkeypatch.setattr(runner, "ClosedLoop", closed_loop)
    return runner.run_batch(pairs), loops[0]


def _pairs(name, seeds, overrides=()):
    pairs = []
    for seed in seeds:
        s = ecpid.load_scenario(name, [f"seed={seed}", *overrides])
        pairs += [(s, c) for c in s.controllers]
    return pairs


def _same_runs(monkeypatch, pairs):
    """Assert that the runs of ``pairs`` have the same numbers, states and reasons with
    the physics batched as alone; return the batched loop and results."""
    together, loop = _run(monkeypatch, pairs, True)
    alone, own = _run(monkeypatch, pairs, False)
    assert loop.physics and not own.physics
    assert sum(len(p.runs) for p in loop.physics) == len(pairs)
    for a, b, setup_a, setup_b in zip(together, alone, loop.setups, own.setups):
        (run,), (single,) = a.runs.values(), b.runs.values()
        assert (run.steps_done, run.diverged, run.diverged_at, run.reason) == \
               (single.steps_done, single.diverged, single.diverged_at, single.reason), run.name
        assert _bits(run) == _bits(single), run.name
        assert a.metrics == b.metrics
        assert _plant_state(setup_a.plant) == _plant_state(setup_b.plant), run.name
    return loop, together


@pytest.mark.parametrize("name, overrides", [
    ("pan_tilt_step", ["duration=3.0"]),       # every controller, steps on both axes
    ("pan_tilt_paper", []),                    # a moving target (mocap), EC-PIDUNN's paper mode diverging
    ("pan_tilt_disturbed", ["duration=3.0"]),  # joint torques (loads into the batch's state)
])
def test_runs_stepped_by_one_mujoco_batch_have_the_numbers_they_have_alone(monkeypatch, name, overrides):
    loop, results = _same_runs(monkeypatch, _pairs(name, (0, 1), overrides))
    if name == "pan_tilt_paper":
        assert any(next(iter(r.runs.values())).diverged for r in results)


def test_a_world_force_noise_delays_and_a_randomised_model_keep_each_runs_numbers(monkeypatch):
    disturbances = ("disturbances=[{type='force', body='tilt_link', axis=[0.0, 1.0, 0.0], "
                    "signal={type='steps', times=[0.2], values=[3.0]}}, "
                    "{type='sensor_noise', loop='pan', std=0.01}, {type='actuator_delay', loop='tilt', steps=2}, "
                    "{type='randomize', param='tilt_mass', low=1.5, high=2.5}]")
    pairs = _pairs("pan_tilt_step", (3, 4), ["duration=1.5", disturbances])
    masses = {runner.resolved_model_params(s)["tilt_mass"] for s, _ in pairs}
    assert len(masses) == 2  # each seed its own model
    loop, _ = _same_runs(monkeypatch, pairs)
    (physics,) = loop.physics
    assert len({id(m) for m in physics._batch.models}) == 2  # the equal models of a seed's runs: one


@pytest.mark.parametrize("initial, reason", [
    ("pan_rate=1e12", "MuJoCo reported an unstable simulation (mjWARN_BADQVEL"),
    ("pan_rate=150.0", "pan spinning absurdly"),
    ("tilt_rate=-140.0", "tilt spinning absurdly"),
])
def test_a_batched_run_that_fails_its_plant_checks_stops_as_it_does_alone(monkeypatch, initial, reason):
    bad = ecpid.load_scenario("pan_tilt_step", ["duration=0.5", f"initial.{initial}"])
    good = ecpid.load_scenario("pan_tilt_step", ["duration=0.5"])
    pairs = [(good, "pid"), (bad, "pid"), (good, "lqr"), (bad, "ecpidunn")]
    loop, results = _same_runs(monkeypatch, pairs)
    runs = [next(iter(r.runs.values())) for r in results]
    assert [r.diverged for r in runs] == [False, True, False, True]
    assert all(r.reason.startswith(reason) for r in runs[1::2]), runs[1].reason
    assert runs[1].diverged_at == pytest.approx(0.01) and runs[1].steps_done == 2  # after the first step


def test_which_runs_share_a_physics_batch(short_scenario, tmp_path):
    s = short_scenario(duration=0.05)
    head = make_plant("pan_tilt")
    assert batchable(head, ["pan", "tilt_rate"], Plan(s, head))
    windy = short_scenario(duration=0.05, overrides=[
        "disturbances=[{type='wind', direction=[1.0, 0.0, 0.0], signal={type='constant', value=3.0}}]"])
    assert not batchable(head, ["pan"], Plan(windy, head))  # wind is a model field
    turned = short_scenario(duration=0.05, overrides=[
        "disturbances=[{type='torque', body='tilt_link', axis=[0.0, 0.0, 1.0], frame='body', "
        "signal={type='constant', value=0.3}}]"])
    assert not batchable(head, ["pan"], Plan(turned, head))  # a body-frame load reads the body's pose
    assert not make_plant("ackermann_car").batchable  # the Magic Formula between mj_step1 and mj_step2
    assert not make_plant("pan_tilt", backend="ideal").batchable
    assert make_plant("ackermann_car").state_address("speed") is None  # computed from the state

    arm = "examples/two_link_arm/arm.xml"
    user = make_plant(arm)
    assert user.batchable and user.state_address("joint:elbow") == ("qpos", 1)
    user.reader("sensor:elbow_angle")  # a sensor is one substep old after mj_step: mj_forward after it
    assert not user.batchable and user.state_address("sensor:elbow_angle") is None

    # One run alone steps its own plant; a run that captures frames too.
    pairs = [(s, c) for c in list(s.controllers)[:2]]
    alone = sim_loop.ClosedLoop([sim_loop.RunSetup("pid", s, make_plant("pan_tilt"), Plan(s, head),
                                                 runner.build_controllers(s, "pid"))])
    assert alone.physics == []
    setups = [sim_loop.RunSetup(c, s, make_plant("pan_tilt"), Plan(s, head), runner.build_controllers(s, c))
              for _, c in pairs]
    assert [p.runs for p in sim_loop.ClosedLoop(setups).physics] == [[0, 1]]
    bounded = make_plant("pan_tilt")
    bounded._max_rate = 50.0  # a check of its own: a batch of its own
    assert layout(bounded) != layout(head) and layout(make_plant("pan_tilt")) == layout(head)
    setups[1].frames = runner._new_frames(s, setups[1].plant, 50.0)
    with_frames = sim_loop.ClosedLoop(setups)
    assert with_frames.physics == []  # one run left: not worth a batch


def test_a_batchs_flat_fields_hold_each_runs_state_where_address_says():
    """``flat_field`` is a live view of every simulation's ``qpos``/``qvel``: after steps
    from different states, run b's signal read there at ``address(b, signal)`` is the
    batch's ``field(...)[row, index]`` and its plant's own value once synced."""
    plants = [make_plant("pan_tilt") for _ in range(3)]
    for j, plant in enumerate(plants):
        plant.reset(pan=0.1 * j, tilt=-0.05 * j)
    batch = PhysicsBatch([4, 7, 9], plants, nsub=5)
    for j, b in enumerate(batch.runs):
        batch.row(b, "ctrl")[:] = [0.2 * (j + 1), -0.1 * j]
    for _ in range(3):
        batch.step()
    batch.sync()
    for b, plant in zip(batch.runs, plants):
        for signal in ("pan", "tilt", "pan_rate", "tilt_rate"):
            field, position = batch.address(b, signal)
            _, index = plant.state_address(signal)
            value = batch.flat_field(field)[position]
            assert value == batch.field(field)[batch.row_of(b), index] == plant.reader(signal)()
            assert value != 0.0


def test_a_batchs_flat_controls_write_each_runs_row_where_position_says():
    """``flat_field("ctrl")`` is a writable live view: a value written at ``position(b,
    "ctrl", i)`` is run b's control i in the batch, and nowhere else; ``qpos`` is read-only."""
    plants = [make_plant("pan_tilt") for _ in range(3)]
    batch = PhysicsBatch([4, 7, 9], plants, nsub=5)
    flat = batch.flat_field("ctrl")
    for j, b in enumerate(batch.runs):
        for i in range(2):
            flat[batch.position(b, "ctrl", i)] = 10.0 * j + i + 1.0
    assert batch.field("ctrl").tolist() == [[1.0, 2.0], [11.0, 12.0], [21.0, 22.0]]
    with pytest.raises(ValueError, match="read-only"):
        batch.flat_field("qpos")[0] = 1.0


def test_the_loops_move_kernel_its_twin_and_numpy_agree():
    """``sim.loop._move`` (target[to] = source[at]) compiled, as Python and as its numpy
    twin: the same target, repeated sources and untouched entries included."""
    from ecpid.compiled import kernel_named

    move = kernel_named("ecpid.sim.loop", "_move")
    rng = np.random.default_rng(3)
    source = rng.standard_normal(40)
    at = rng.integers(0, 40, 25)
    to = rng.permutation(30)[:25]
    expected = np.full(30, -1.0)
    expected[to] = source[at]
    for run in (move.compiled(), move.py_func, move.interpreted):
        target = np.full(30, -1.0)
        run(source, at, target, to)
        assert target.tobytes() == expected.tobytes()


def test_a_batch_whose_runs_all_stop_leaves_the_other_runs_as_they_are_alone(monkeypatch):
    """Both runs of a batch fail their plant checks at the first step; a run in the wind
    (a model field: its own plant) goes on to the end with the numbers it has alone, and
    the batch, with no live run left, writes no controls."""
    bad = [ecpid.load_scenario("pan_tilt_step", ["duration=0.3", f"initial.{initial}"])
           for initial in ("pan_rate=150.0", "tilt_rate=-140.0")]
    twin = ecpid.load_scenario("pan_tilt_step", ["duration=0.3", (
        "disturbances=[{type='wind', direction=[1.0, 0.0, 0.0], signal={type='constant', value=3.0}}]")])
    pairs = [(bad[0], "pid"), (bad[1], "pid"), (twin, "pid")]
    results, loop = _run(monkeypatch, pairs, True)
    assert [p.runs for p in loop.physics] == [[0, 1]] and loop.physics[0].live == []
    runs = [next(iter(r.runs.values())) for r in results]
    assert [r.diverged for r in runs] == [True, True, False] and runs[2].steps_done == twin.n_control_steps
    (alone,) = runner.run_batch([(twin, "pid")])
    assert _bits(runs[2]) == _bits(next(iter(alone.runs.values())))


def test_a_run_whose_multi_loop_controller_observes_a_sensor_steps_its_own_plant(monkeypatch):
    """Every signal a batched run reads must be a state coordinate, its multi-loop
    controllers' observed ones too: two seeds of the arm whose LQR sees a sensor step
    their own plants, with the numbers they have alone."""
    lqr = ("controllers.lqr={kind='lqr', drives=['shoulder', 'elbow'], observe=['sensor:elbow_angle'], "
           "q=[1.0, 1.0, 1.0], r=[0.01, 0.01]}")
    pairs = [(ecpid.load_scenario("examples/two_link_arm/arm_step.toml",
                                  [f"seed={seed}", "duration=0.3", "loops.elbow.measure='joint:elbow'", lqr]), "lqr")
             for seed in (0, 1)]
    together, loop = _run(monkeypatch, pairs, True)
    assert loop.physics == []
    alone, _ = _run(monkeypatch, pairs, False)
    for a, b in zip(together, alone):
        assert _bits(next(iter(a.runs.values()))) == _bits(next(iter(b.runs.values())))


def test_an_interrupted_batch_keeps_the_steps_its_runs_made():
    """A KeyboardInterrupt after 7 control steps (from the progress callback): both
    batched runs report 7 steps done, their traces hold those 7 steps as the runs alone
    have them and NaN after."""
    s = ecpid.load_scenario("pan_tilt_step", ["duration=0.5"])
    told = []

    def progress(n):
        told.append(n)
        if sum(told) >= 14:
            raise KeyboardInterrupt

    setups = []
    for name in ("pid", "lqr"):
        plant = runner.make_run_plant(s, runner.resolved_model_params(s))
        setups.append(sim_loop.RunSetup(name, s, plant, Plan(s, plant), runner.build_controllers(s, name)))
    loop = sim_loop.ClosedLoop(setups, progress=progress)
    assert [p.runs for p in loop.physics] == [[0, 1]]
    with pytest.raises(KeyboardInterrupt):
        loop.run()
    assert [run.steps_done for run in loop.runs] == [7, 7]
    for run, name in zip(loop.runs, ("pid", "lqr")):
        (alone,) = runner.run_batch([(s, name)])
        full = next(iter(alone.runs.values()))
        for loop_name, trace in run.loops.items():
            assert trace.measured[:7].tobytes() == full.loops[loop_name].measured[:7].tobytes()
            assert np.isnan(trace.measured[7:]).all() and np.isnan(trace.command[7:]).all()


def test_three_lqr_runs_in_one_bank_each_have_the_numbers_they_have_alone():
    """A multi-loop bank of more lanes than loops (three seeds of the head's LQR, which
    observes the rates): each run's numbers are its own, bit for bit."""
    pairs = [(ecpid.load_scenario("pan_tilt_step", [f"seed={seed}", "duration=0.5"]), "lqr") for seed in (0, 1, 2)]
    together = runner.run_batch(pairs)
    for pair, result in zip(pairs, together):
        (alone,) = runner.run_batch([pair])
        assert _bits(next(iter(result.runs.values()))) == _bits(next(iter(alone.runs.values())))
