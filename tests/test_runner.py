"""The closed loop: determinism, disturbances, divergence, heading wrap, recording."""

import math

import numpy as np
import pytest

from ecpid.job import execute
from ecpid.recording import loop_entity
from ecpid.results import results_dict
from ecpid.runner import run_scenario


def test_same_scenario_and_seed_give_identical_results(short_scenario):
    s = short_scenario(extra="""
        [[disturbances]]
        type = "sensor_noise"
        loop = "pan"
        std = 0.01
    """)
    first, second = results_dict(run_scenario(s)), results_dict(run_scenario(s))
    for doc in (first, second):
        for run in doc["controllers"].values():
            run.pop("wall_time_s")
    assert first == second


def test_a_different_seed_changes_noise_and_networks(short_scenario):
    extra = '[[disturbances]]\ntype = "sensor_noise"\nloop = "pan"\nstd = 0.01\n'
    a = run_scenario(short_scenario(extra=extra), controllers=["pid", "ecpidunn_ref"])
    b = run_scenario(short_scenario(extra=extra, overrides=["seed=4"]), controllers=["pid", "ecpidunn_ref"])
    assert not np.array_equal(a.runs["pid"].loops["pan"].measured, b.runs["pid"].loops["pan"].measured)


def test_every_controller_sees_the_same_noise(short_scenario):
    # The noise is a property of the scenario and seed, not of the controller: a second
    # controller identical to pid must see the very same noisy measurements.
    noise = '[[disturbances]]\ntype = "sensor_noise"\nloop = "pan"\nstd = 0.05\n'
    twin = '[controllers.pid_copy]\nkind = "pid"\npreset = "textbook"\n'
    result = run_scenario(short_scenario(extra=noise + twin), controllers=["pid", "pid_copy"])
    a, b = result.runs["pid"].loops["pan"], result.runs["pid_copy"].loops["pan"]
    assert np.array_equal(a.command, b.command) and np.array_equal(a.measured, b.measured)
    quiet = run_scenario(short_scenario(), controllers=["pid"]).runs["pid"].loops["pan"]
    assert not np.array_equal(a.command, quiet.command)  # and the noise did reach it


def test_sensor_delay_delays_what_the_controller_sees(short_scenario):
    plain = run_scenario(short_scenario(), controllers=["pid"]).runs["pid"].loops["pan"]
    delayed = run_scenario(short_scenario(extra="""
        [[disturbances]]
        type = "sensor_delay"
        loop = "pan"
        steps = 5
    """), controllers=["pid"]).runs["pid"].loops["pan"]
    # Until the step at 0.1 s reaches the controller the two runs are identical; the
    # delayed controller keeps integrating the old error and its first reaction is late.
    assert np.array_equal(plain.command[:10], delayed.command[:10])
    assert not np.array_equal(plain.command[:40], delayed.command[:40])


def test_actuator_delay_holds_zero_then_replays_commands(short_scenario):
    run = run_scenario(short_scenario(extra="""
        [[disturbances]]
        type = "actuator_delay"
        loop = "tilt"
        steps = 3
    """), controllers=["pid"]).runs["pid"].loops["tilt"]
    assert np.all(run.applied[:3] == 0.0)
    low, high = run.limits
    assert np.allclose(run.applied[3:20], np.clip(run.command[:17], low, high))


def test_controls_saturate_at_the_actuator_range(short_scenario):
    run = run_scenario(short_scenario(overrides=["loops.pan.gains.kp=1e6"]),
                       controllers=["pid"]).runs["pid"]
    trace = run.loops["pan"]
    low, high = trace.limits
    assert np.nanmax(np.abs(trace.command)) > high
    assert np.nanmax(trace.applied) <= high and np.nanmin(trace.applied) >= low


def test_a_diverging_controller_is_marked_and_the_others_still_run(short_scenario):
    # Enormous textbook-PID gains with a derivative kick make the output non-finite.
    s = short_scenario(extra="""
        [controllers.pid.loops.pan]
        kd = 1e308
    """)
    result = run_scenario(s)
    assert result.runs["pid"].diverged and result.runs["pid"].diverged_at is not None
    assert "not finite" in result.runs["pid"].reason
    assert result.runs["pid"].metrics["pan"]["rms_error"] is None
    assert not result.runs["pid_aw"].diverged
    assert result.runs["pid_aw"].steps_done == s.n_control_steps


def test_heading_errors_are_wrapped():
    from ecpid.scenario import load_scenario

    s = load_scenario("ackermann_step", ["duration=2", "initial.heading=3.0",
                                          "loops.yaw.setpoint.initial=-171.9", "loops.yaw.setpoint.values=[-171.9]"])
    trace = run_scenario(s, controllers=["pid"]).runs["pid"].loops["yaw"]
    # -171.9 deg = -3.0003 rad sits 0.283 rad beyond +pi from 3.0 rad: the short way round.
    expected = math.pi - ((math.pi - (math.radians(-171.9) - 3.0)) % (2 * math.pi))
    assert trace.error[0] == pytest.approx(expected, abs=1e-9)
    assert abs(trace.error[0]) < 0.3


def test_recording_holds_the_loops_and_matches_results(short_scenario, tmp_path):
    from rerun.chunk import RrdReader

    s = short_scenario(duration=0.5)
    result = execute(s, tmp_path, controllers=["pid", "ecpidunn"])
    path = tmp_path / s.name / "recording.rrd"
    chunks = RrdReader(path).store().stream().to_chunks()
    series = {}
    for chunk in chunks:
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n.endswith("scalars")]
        if names:
            values = np.concatenate([np.asarray(v) for v in batch.column(names[0]).to_pylist()])
            series.setdefault(chunk.entity_path, []).append(values)
    for controller in ("pid", "ecpidunn"):
        for loop in ("pan", "tilt"):
            path_m = loop_entity(loop, controller, "measured")
            assert path_m in series
            np.testing.assert_array_equal(np.concatenate(series[path_m]),
                                          result.runs[controller].trimmed(loop).measured)
    assert "/internals/pan/ecpidunn/kp" in series
    assert (tmp_path / s.name / "results.json").is_file()
