"""Tuning's search space: what it searches around a controller's values, and what it refuses."""

import pytest

from ecpid.errors import ConfigError
from ecpid.sim.scenario import load_scenario
from ecpid.studies.tune.space import ZERO_GAIN_RANGE, SearchSpace


def test_search_space_brackets_the_controllers_values():
    s = load_scenario("pan_tilt_step")
    space = SearchSpace(s, "pid_aw")
    by_name = {p.name: p for p in space.parameters}
    assert list(by_name) == [f"{loop}.{g}" for loop in ("pan", "tilt") for g in ("kp", "ki", "kd")]
    kp = by_name["pan.kp"]
    assert (kp.low, kp.start, kp.high, kp.log) == (2.9 / 20, 2.9, 2.9 * 20, True)
    # The start params give back the controller as it is (kind, preset, gains).
    entry = space.entry(space.start)
    assert entry == {"kind": "pid", "preset": "fair",
                     "loops": {loop: {"kp": 2.9, "ki": 1.5, "kd": 3.5} for loop in ("pan", "tilt")}}

    space = SearchSpace(s, "ecpidunn_ref")
    names = [p.name for p in space.parameters]
    assert names[-4:] == ["tau", "rho0_p", "rho0_i", "rho0_d"]
    entry = space.entry(space.start)
    assert entry["mode"] == "reference" and entry["tau"] == 1.0 and entry["rho0"] == [0.1, 0.3, 0.4]


def test_zero_and_negative_gains_and_pinned_seeds(short_scenario):
    s = short_scenario(overrides=["loops.pan.gains.kd=0.0", "loops.tilt.gains.kp=-2.0"])
    space = SearchSpace(s, "pid")
    by_name = {p.name: p for p in space.parameters}
    assert (by_name["pan.kd"].low, by_name["pan.kd"].high) == ZERO_GAIN_RANGE
    assert space.values(space.start)["tilt.kp"] == -2.0
    assert space.entry(space.start)["loops"]["tilt"]["kp"] == -2.0
    pinned = short_scenario(overrides=["controllers.ecpidunn.seed=4"])
    with pytest.raises(ConfigError, match="pins its network seed") as error:
        SearchSpace(pinned, "ecpidunn")
    assert error.value.argument == "controller"
    with pytest.raises(ConfigError, match="^controller: unknown controller 'pidaw'"):
        SearchSpace(s, "pidaw")


def test_a_multi_loop_controller_is_tuned_with_the_loops_it_drives_and_observes():
    """Its table keeps ``drives`` and ``observe`` (its trials failed without them) and
    takes no per-loop tables; the tuned entry validates as a controller of the scenario."""
    s = load_scenario("pan_tilt_step")
    space = SearchSpace(s, "lqr")
    entry = space.entry(space.start)
    source = s.controllers["lqr"]
    assert entry["kind"] == "lqr" and "loops" not in entry
    assert (entry["drives"], entry["observe"]) == (list(source.drives), list(source.observe))
    assert {k: entry[k] for k in source.options} == source.options  # and the searched options at their start
    assert set(entry) - {"kind", "drives", "observe", *source.options} <= set(space.tuned_options)
    tuned = load_scenario("pan_tilt_step", overrides={"controllers.lqr_tuned": entry})
    assert tuned.controllers["lqr_tuned"].drives == source.drives
