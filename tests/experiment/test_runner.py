"""ecpid.experiment.runner (and the loop it drives): determinism, disturbances, divergence, heading
wrap, outputs, controller selection, seeds and frames."""

import math

import numpy as np
import pytest

from ecpid.errors import ConfigError
from ecpid.recording.paths import loop_entity
from ecpid.experiment.runner import (controller_spec, random_parts, frame_every, frame_substeps, resolved_model_params, run_scenario,
                              select_controllers, with_seed)
from ecpid.sim.scenario import load_scenario


def test_same_scenario_and_seed_give_identical_results(short_scenario):
    s = short_scenario(extra="""
        [[disturbances]]
        type = "sensor_noise"
        loop = "pan"
        std = 0.01
    """)
    first, second = run_scenario(s).to_dict(), run_scenario(s).to_dict()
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
    result = run_scenario(s, ["pid", "ecpidunn"], out=tmp_path, recording=True)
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


# ------------------------------------------------------------------ determinism

TRACES = ("setpoint", "measured", "error", "command", "applied", "internals")


def _bits(array) -> tuple:
    """What bit-for-bit equality compares: dtype, shape and the raw bytes (NaN included)."""
    array = np.asarray(array)
    return array.dtype.str, array.shape, array.tobytes()


def assert_bit_identical(a, b):
    """Every trace, time and frame array of two results identical bit for bit."""
    assert list(a.runs) == list(b.runs)
    for name, ra in a.runs.items():
        rb = b.runs[name]
        assert (ra.steps_done, ra.diverged, ra.diverged_at, ra.reason) == \
            (rb.steps_done, rb.diverged, rb.diverged_at, rb.reason)
        assert _bits(ra.time) == _bits(rb.time)
        for loop in ra.loops:
            for field in TRACES:
                x, y = getattr(ra.loops[loop], field), getattr(rb.loops[loop], field)
                assert np.array_equal(x, y, equal_nan=True), (name, loop, field)
                assert _bits(x) == _bits(y), (name, loop, field)
        assert (ra.frames is None) == (rb.frames is None)
        if ra.frames is not None:
            assert ra.frames.count == rb.frames.count > 0
            for field in ("time", "qpos", "mocap_pos"):
                assert _bits(getattr(ra.frames, field)) == _bits(getattr(rb.frames, field)), (name, field)
    assert a.metrics == b.metrics


def _randomised(name: str, plant: str, duration: float):
    """A shipped scenario with every kind of randomness the runner draws: sensor and
    actuator noise, a randomised model parameter (and the controllers' seeded networks)."""
    base = load_scenario(name)
    loop = next(iter(base.loops))
    param = {"pan_tilt": "pan_damping", "ackermann_car": "drag_coefficient"}[base.model]
    disturbances = [d.model_dump(mode="json") for d in base.disturbances] + [
        {"type": "sensor_noise", "loop": loop, "std": 0.01},
        {"type": "actuator_noise", "loop": loop, "std": 0.01},
        {"type": "randomize", "param": param, "low": 0.2, "high": 0.4}]
    return load_scenario(name, {"plant": plant, "duration": duration, "disturbances": disturbances}), loop


@pytest.mark.parametrize("plant", ["mujoco", "ideal"])
@pytest.mark.parametrize("name, duration", [("pan_tilt_disturbed", 1.0), ("ackermann_paper_disturbed", 4.0)])
def test_same_scenario_and_seed_give_bit_identical_traces(name, duration, plant):
    scenario, loop = _randomised(name, plant, duration)
    first = run_scenario(scenario, seed=7, frame_rate=30.0)
    assert all(run.steps_done > 1 for run in first.runs.values())
    assert_bit_identical(first, run_scenario(scenario, seed=7, frame_rate=30.0))
    assert first.model_params == run_scenario(scenario, ["pid"], seed=7).model_params
    # A controller's run does not depend on the controllers that ran before it.
    alone = run_scenario(scenario, ["ecpidunn_ref"], seed=7, frame_rate=30.0)
    after = run_scenario(scenario, ["pid", "ecpidunn_ref"], seed=7, frame_rate=30.0)
    after.runs.pop("pid")
    assert_bit_identical(alone, after)
    # Another seed draws other noise and another parameter.
    other = run_scenario(scenario, ["pid"], seed=8)
    assert other.model_params != first.model_params
    assert not np.array_equal(other.runs["pid"].loops[loop].measured, first.runs["pid"].loops[loop].measured)


# ------------------------------------------------------------------ outputs and options


def test_out_writes_results_json_and_recording_where_asked(short_scenario, tmp_path):
    import json

    s = short_scenario(duration=0.3)
    result = run_scenario(s, ["pid"], out=tmp_path / "a")
    folder = tmp_path / "a" / s.name
    assert json.loads((folder / "results.json").read_text()) == json.loads(json.dumps(result.to_dict()))
    assert not (folder / "recording.rrd").exists()  # recording=None: none
    run_scenario(s, ["pid"], out=tmp_path / "b", recording=True)
    assert (tmp_path / "b" / s.name / "recording.rrd").stat().st_size > 0
    path = tmp_path / "elsewhere.rrd"
    run_scenario(s, ["pid"], recording=path)  # a path: no results.json anywhere
    assert path.stat().st_size > 0 and not (tmp_path / s.name).exists()
    with pytest.raises(ConfigError, match="^recording: ") as info:
        run_scenario(s, ["pid"], recording=True)  # into which folder?
    assert info.value.argument == "recording"


def test_an_unwritable_output_folder_is_found_before_simulating(short_scenario, tmp_path, monkeypatch):
    import ecpid.experiment.runner

    def must_not_run(*args, **kwargs):
        raise AssertionError("simulated before checking the output folder")

    monkeypatch.setattr(ecpid.experiment.runner, "ClosedLoop", must_not_run)
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="not writable"):
        run_scenario(short_scenario(), out=blocker)


def test_seed_replaces_the_scenarios_seed_and_is_recorded(short_scenario):
    noise = '[[disturbances]]\ntype = "sensor_noise"\nloop = "pan"\nstd = 0.01\n'
    s = short_scenario(extra=noise)
    by_keyword = run_scenario(s, ["pid"], seed=4)
    by_override = run_scenario(short_scenario(extra=noise, overrides=["seed=4"]), ["pid"])
    assert by_keyword.seed == by_keyword.scenario.seed == 4 and s.seed == 3
    assert by_keyword.scenario.overrides == ("seed=4",)
    assert np.array_equal(by_keyword.runs["pid"].loops["pan"].measured,
                          by_override.runs["pid"].loops["pan"].measured)
    assert with_seed(s, 0).seed == 0 and with_seed(s, 2**63 - 1).seed == 2**63 - 1
    for bad in (-1, 2**63, 1.5, True, "3"):
        with pytest.raises(ConfigError, match="^seed: ") as info:
            run_scenario(s, ["pid"], seed=bad)
        assert info.value.argument == "seed"


def test_select_controllers(short_scenario):
    s = short_scenario()
    assert select_controllers(s, None) == list(s.controllers)
    assert select_controllers(s, [" pid_aw", "pid", "pid_aw"]) == ["pid_aw", "pid"]  # order kept, once each
    assert list(run_scenario(s, ["pid_aw", "pid"]).runs) == ["pid_aw", "pid"]
    for names in ([], [""], ["pid", " "]):
        with pytest.raises(ConfigError, match="^.*: controllers: no controller named") as info:
            select_controllers(s, names)
        assert info.value.argument == "controllers"
    with pytest.raises(ConfigError, match=r"controllers: unknown controller 'pdi' \(did you mean 'pid'\?\)") as info:
        run_scenario(s, ["pid", "pdi"])
    assert info.value.argument == "controllers" and info.value.source == s.source


def test_controller_seeds_are_derived_per_scenario_seed_controller_and_loop(short_scenario):
    s = short_scenario()
    seeds = {(c, loop): controller_spec(s, c, loop)["seed"] for c in ("ecpidunn", "ecpidunn_ref")
             for loop in s.loops}
    assert len(set(seeds.values())) == 4  # one network per controller and loop
    assert controller_spec(s, "ecpidunn", "pan") == controller_spec(s, "ecpidunn", "pan")
    assert controller_spec(with_seed(s, 4), "ecpidunn", "pan")["seed"] != seeds["ecpidunn", "pan"]
    assert "seed" not in controller_spec(s, "pid", "pan")  # the PID has no network
    pinned = short_scenario(extra="[controllers.ecpidunn]\nkind = \"ecpidunn\"\nseed = 5\n")
    assert controller_spec(pinned, "ecpidunn", "pan")["seed"] == \
        controller_spec(with_seed(pinned, 9), "ecpidunn", "pan")["seed"]  # pinned: the scenario seed is out


def test_randomised_parameters_are_drawn_from_the_seed(short_scenario):
    s = short_scenario(extra='[[disturbances]]\ntype = "randomize"\nparam = "pan_damping"\nlow = 0.2\nhigh = 0.4\n')
    params = resolved_model_params(s)
    assert 0.2 <= params["pan_damping"] <= 0.4 and params == resolved_model_params(s)
    assert resolved_model_params(with_seed(s, 4)) != params
    assert run_scenario(s, ["pid"]).model_params == params


@pytest.mark.parametrize("period, timestep, rate, substeps, every", [
    (0.01, 0.001, 30.0, 10, 2),    # pan-tilt: control at 100 Hz, a frame every 2nd step
    (0.01, 0.001, 100.0, 10, 1),
    (0.01, 0.001, 1000.0, 1, 1),   # faster than control: every physics step
    (0.01, 0.001, 250.0, 2, 1),
    (0.1, 0.002, 30.0, 10, 1),     # car: 10 Hz control, every 10th of its 50 substeps (50 Hz)
    (0.1, 0.1, 30.0, 1, 1),        # one physics step per control step: as often as it can
])
def test_frame_spacing(short_scenario, period, timestep, rate, substeps, every):
    s = short_scenario(overrides=[f"physics.control_period={period}", f"physics.timestep={timestep}"])
    assert frame_substeps(s, rate) == substeps
    if substeps == s.control_substeps:
        assert frame_every(s, rate) == every
    frames = run_scenario(s, ["pid"], frame_rate=rate).runs["pid"].frames
    assert np.all(np.diff(frames.time[:frames.count]) <= max(1.0 / rate, s.timestep) + 1e-9)
    assert frames.count == len(frames.time)  # preallocated exactly


# ------------------------------------------------------------------ what draws on the seed

USER_CONTROLLERS = """
import numpy as np


class Dithered:
    \"\"\"A P controller with seeded dither: a controller with random parts takes a seed.\"\"\"

    def __init__(self, dt: float, kp: float = 1.0, seed: int = 0):
        self.kp, self.rng = kp, np.random.default_rng(seed)

    def update(self, setpoint, measured):
        return self.kp * (setpoint - measured) + 0.01 * self.rng.standard_normal()

    def reset(self):
        pass


_RNG = np.random.default_rng()


def jittery(observation):  # a policy callable drawing without the scenario's seed (given none)
    return -observation[1::3][:2] + 0.01 * _RNG.standard_normal(2)


class Proportional:
    def __init__(self, dt: float, kp: float = 1.0):
        self.kp = kp

    def update(self, setpoint, measured):
        return self.kp * (setpoint - measured)

    def reset(self):
        pass
"""


def test_random_parts_name_what_draws_on_the_seed(short_scenario, tmp_path):
    (tmp_path / "user_controllers.py").write_text(USER_CONTROLLERS)
    s = short_scenario(extra="[controllers.dithered]\nkind = \"user_controllers:Dithered\"\n"
                             "[controllers.pinned]\nkind = \"user_controllers:Dithered\"\nseed = 4\n"
                             "[controllers.proportional]\nkind = \"user_controllers:Proportional\"\n"
                             "[controllers.ecpidunn_pinned]\nkind = \"ecpidunn\"\nseed = 5\n"
                             "[controllers.jittery]\nkind = \"policy\"\npolicy = \"user_controllers:jittery\"\n"
                             "drives = [\"pan\", \"tilt\"]\n")
    assert random_parts(s, "pid") == random_parts(s, "pid_aw") == random_parts(s, "proportional") == []
    assert random_parts(s, "ecpidunn") == ["controllers.ecpidunn (loop pan)", "controllers.ecpidunn (loop tilt)"]
    assert random_parts(s, "dithered") == ["controllers.dithered (loop pan)", "controllers.dithered (loop tilt)"]
    assert random_parts(s, "pinned") == random_parts(s, "ecpidunn_pinned") == []  # the scenario seed is out
    assert random_parts(s, "jittery") == ["controllers.jittery"]  # a callable may draw on its own
    noisy = short_scenario(extra='[[disturbances]]\ntype = "randomize"\nparam = "pan_damping"\nlow = 0.2\nhigh = 0.4\n'
                                 '[[disturbances]]\ntype = "sensor_noise"\nloop = "tilt"\nstd = 0.01\n')
    assert random_parts(noisy, "pid") == ["disturbances[1] (sensor_noise)", "disturbances[0] (randomize)"]
    # What is named is what makes two seeds differ; with nothing named they are the same run.
    for scenario, name in [(s, "pid"), (s, "proportional"), (s, "pinned"), (s, "dithered"), (s, "ecpidunn"),
                           (s, "jittery"), (noisy, "pid")]:
        runs = [run_scenario(scenario, [name], seed=seed).runs[name] for seed in (0, 1)]
        same = all(_bits(runs[0].loops[loop].measured) == _bits(runs[1].loops[loop].measured)
                   for loop in scenario.loops)
        assert same == (not random_parts(scenario, name)), name


@pytest.mark.parametrize("name", ["pan_tilt_step", "pan_tilt_paper", "pan_tilt_disturbed", "ackermann_step",
                                  "ackermann_paper", "ackermann_paper_disturbed",
                                  "examples/trained_policy/pan_tilt_policy.toml"])  # a saved policy: the same
def test_the_shipped_runs_without_random_parts_are_the_same_at_every_seed(name):
    """The runs a sweep or a study shares over its seeds (``studies.sweep``, ``studies.tune``)
    are bit for bit the same run; the others differ."""
    scenario = load_scenario(name, {"duration": 2.0})
    runs = [run_scenario(scenario, seed=seed) for seed in (0, 1)]
    for controller in scenario.controllers:
        a, b = (r.runs[controller] for r in runs)
        same = all(_bits(getattr(a.loops[loop], series)) == _bits(getattr(b.loops[loop], series))
                   for loop in scenario.loops for series in ("measured", "command"))
        assert same == (not random_parts(scenario, controller)), controller
