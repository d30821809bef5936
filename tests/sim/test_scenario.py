"""Scenario files: every shipped one loads, and bad input gives one clear line."""

import re
import textwrap

import pytest

from ecpid.errors import ConfigError
from ecpid.sim.loading import shipped_scenarios
from ecpid.sim.scenario import load_scenario, validate

SHIPPED = sorted(shipped_scenarios())


def test_the_shipped_scenarios_are_the_six_of_the_issue():
    assert SHIPPED == ["ackermann_paper", "ackermann_paper_disturbed", "ackermann_step",
                       "pan_tilt_disturbed", "pan_tilt_paper", "pan_tilt_step"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_loads_with_the_four_controllers(name):
    s = load_scenario(name)
    assert s.name == name
    assert list(s.controllers)[:4] == ["pid", "pid_aw", "ecpidunn", "ecpidunn_ref"]
    # Then the tuned baselines and, in the step scenarios, the LQR (a multi-loop controller).
    assert all(name.endswith("_tuned") or name == "lqr" for name in list(s.controllers)[4:])
    assert s.controller_spec("ecpidunn", next(iter(s.loops)))["rho0"] == [0.1, 0.3, 0.4]


def test_extends_merges_tables_and_the_child_wins():
    base, child = load_scenario("ackermann_paper"), load_scenario("ackermann_paper_disturbed")
    assert child.loops == base.loops and child.duration == base.duration
    assert len(child.disturbances) == 2 and not base.disturbances


def _write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


MINIMAL = """
    name = "mini"
    description = "minimal"
    model = "pan_tilt"
    duration = 0.5
    [physics]
    control_period = 0.01
    [loops.pan]
    measure = "pan"
    actuator = "pan_torque"
    setpoint = { type = "constant", value = 0.1 }
    gains = { kp = 2.9, ki = 1.5, kd = 3.5 }
    [controllers.pid]
    kind = "pid"
"""


def _error(tmp_path, text, overrides=None) -> str:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scenario(str(path), overrides)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path)) or message.startswith("unknown scenario") or "--set" in message
    return message


def test_minimal_scenario_is_valid(tmp_path):
    s = load_scenario(str(_write(tmp_path, MINIMAL)))
    assert s.n_control_steps == 50 and s.control_substeps == 10  # 0.01 s over 0.001 s


def test_unknown_key_names_path_and_suggests(tmp_path):
    message = _error(tmp_path, "durration = 3\n" + MINIMAL)
    assert "durration" in message and "did you mean 'duration'" in message


def test_unknown_nested_key_gives_full_path(tmp_path):
    message = _error(tmp_path, MINIMAL.replace('measure = "pan"', 'measure = "pan"\n    mesure = 1'))
    assert "loops.pan.mesure" in message and "did you mean 'measure'" in message


def test_wrong_type(tmp_path):
    message = _error(tmp_path, MINIMAL.replace("duration = 0.5", 'duration = "long"'))
    assert ": duration:" in message


def test_value_out_of_range(tmp_path):
    message = _error(tmp_path, MINIMAL.replace("duration = 0.5", "duration = -1"))
    assert ": duration:" in message and "greater than 0" in message


def test_unknown_signal_type_lists_allowed(tmp_path):
    message = _error(tmp_path, MINIMAL.replace('type = "constant"', 'type = "constnt"'))
    assert "loops.pan.setpoint.type" in message and "'constant'" in message


def test_control_period_must_be_multiple_of_timestep(tmp_path):
    message = _error(tmp_path, MINIMAL.replace("control_period = 0.01",
                                               "control_period = 0.01\ntimestep = 0.003"))
    assert "physics.control_period" in message and "integer multiple" in message


def test_unknown_actuator_and_signal_list_the_models_names(tmp_path):
    message = _error(tmp_path, MINIMAL.replace('actuator = "pan_torque"', 'actuator = "pan_torq"'))
    assert "loops.pan.actuator" in message and "pan_torque" in message
    message = _error(tmp_path, MINIMAL.replace('measure = "pan"', 'measure = "pann"'))
    assert "loops.pan.measure" in message


def test_unknown_controller_option(tmp_path):
    message = _error(tmp_path, MINIMAL + 'presett = "fair"\n')
    assert "controllers.pid.presett" in message and "did you mean 'preset'" in message


def test_bad_controller_value_is_caught_before_running(tmp_path):
    message = _error(tmp_path, MINIMAL + 'preset = "fancy"\n')
    assert "controllers.pid" in message and "preset" in message


def test_unknown_model_parameter_lists_valid_ones(tmp_path):
    message = _error(tmp_path, MINIMAL + "[model_params]\npan_inertiaa = 1.0\n")
    assert "model_params.pan_inertiaa" in message


def test_malformed_toml(tmp_path):
    message = _error(tmp_path, MINIMAL + "[[[\n")
    assert "malformed TOML" in message


def test_unknown_scenario_name_lists_shipped():
    with pytest.raises(ConfigError) as info:
        load_scenario("pan_tilt_papr")
    assert "did you mean 'pan_tilt_paper'" in str(info.value) and "ackermann_step" in str(info.value)


def test_overrides_are_validated_like_the_file(tmp_path):
    path = str(_write(tmp_path, MINIMAL))
    assert load_scenario(path, ["duration=0.2"]).duration == 0.2
    assert load_scenario(path, ["loops.pan.gains.kp=7"]).loops["pan"].gains.kp == 7.0
    with pytest.raises(ConfigError, match="duration"):
        load_scenario(path, ["duration=-3"])
    with pytest.raises(ConfigError, match="unknown key 'bogus'"):
        load_scenario(path, ["physics.bogus=1"])


def test_expectations_are_validated(tmp_path):
    message = _error(tmp_path, MINIMAL + "[expect.pid.pan]\novershot_pct = { max = 5 }\n")
    assert "expect.pid.pan.overshot_pct" in message and "overshoot_pct" in message
    message = _error(tmp_path, MINIMAL + "[expect.pdi]\ndiverged = false\n")
    assert "expect.pdi" in message


def test_overlay_merges_on_top_and_overrides_win(tmp_path):
    path = str(_write(tmp_path, MINIMAL))
    overlay = tmp_path / "tuned.toml"
    overlay.write_text("[loops.pan.gains]\nkp = 9.0\n[controllers.pid]\npreset = \"fair\"\n")
    s = load_scenario(path, overlays=[overlay])
    assert s.loops["pan"].gains.kp == 9.0 and s.controllers["pid"].options["preset"] == "fair"
    assert s.loops["pan"].gains.ki == 1.5
    assert load_scenario(path, ["loops.pan.gains.kp=2"], overlays=[overlay]).loops["pan"].gains.kp == 2.0
    overlay.write_text("[loops.pan.gains]\nkpp = 9.0\n")
    with pytest.raises(ConfigError, match="kpp"):
        load_scenario(path, overlays=[overlay])


def test_provenance_is_kept_and_cannot_be_written_in_the_file(tmp_path):
    path = str(_write(tmp_path, MINIMAL))
    s = load_scenario(path, ["duration=0.2"])
    assert s.source == path and s.overrides == ("duration=0.2",) and "minimal" in s.text
    assert "overrides" not in s.model_dump()  # not part of what a sweep hashes twice
    message = _error(tmp_path, 'source = "elsewhere"\n' + MINIMAL)
    assert "unknown key 'source'" in message


def test_overrides_may_be_a_mapping_of_python_values(tmp_path):
    path = str(_write(tmp_path, MINIMAL))
    s = load_scenario(path, {"duration": 0.2, "loops.pan.gains.kp": 7, "controllers.pid.preset": "fair"})
    assert s.duration == 0.2 and s.loops["pan"].gains.kp == 7.0
    assert s.controllers["pid"].options["preset"] == "fair"
    assert s.overrides == ("duration=0.2", "loops.pan.gains.kp=7", 'controllers.pid.preset="fair"')
    assert s == load_scenario(path, ["duration=0.2", "loops.pan.gains.kp=7", 'controllers.pid.preset="fair"'])
    with pytest.raises(ConfigError, match="duration"):
        load_scenario(path, {"duration": -3.0})
    with pytest.raises(ConfigError, match="string"):  # one text is not a list of texts
        load_scenario(path, "duration=0.2")


def test_validate_takes_a_plain_dict(tmp_path):
    import tomllib

    data = tomllib.loads(textwrap.dedent(MINIMAL))
    s = validate(data)
    assert s.source == "<memory>" and s.n_control_steps == 50 and s.control_substeps == 10
    assert s.model_dump() == load_scenario(str(_write(tmp_path, MINIMAL))).model_dump()  # provenance aside
    with pytest.raises(ConfigError, match="^here: duration: "):
        validate({**data, "duration": -1.0}, source="here")
    for key in ("source", "text", "overrides", "overlays", "model_timestep"):
        with pytest.raises(ConfigError, match=f"unknown key '{key}'"):
            validate({**data, key: "x"})


def test_metrics_error_sampling_is_validated_and_left_out_of_dumps_at_its_default(tmp_path):
    path = str(_write(tmp_path, MINIMAL))
    default = load_scenario(path)
    assert default.metrics.error_sampling == "control"
    assert "metrics" not in default.model_dump(mode="json")  # sweep hashes of older runs stay
    after = load_scenario(path, ['metrics.error_sampling="after_step"'])
    assert after.model_dump(mode="json")["metrics"] == {"error_sampling": "after_step"}
    with pytest.raises(ConfigError, match=r"metrics\.error_sampling.*'control' or 'after_step'"):
        load_scenario(path, ['metrics.error_sampling="later"'])
    with pytest.raises(ConfigError, match="unknown key 'sampling'"):
        load_scenario(path, ["metrics.sampling=1"])


def test_env_table_is_validated_and_left_out_of_dumps(tmp_path):
    path = str(_write(tmp_path, MINIMAL))
    default = load_scenario(path)
    assert default.env.observe == [] and default.env.controllers == {} and default.env.reward.error == 1.0
    table = load_scenario(path, ['env.observe=["pan_rate"]', "env.reward.effort=0.5"])
    assert table.env.observe == ["pan_rate"] and table.env.reward.effort == 0.5
    # It shapes environments only: the dump a run's hash is taken of is the same.
    assert table.model_dump(mode="json") == default.model_dump(mode="json")
    assert load_scenario("pan_tilt_step").env.observe == ["pan_rate", "tilt_rate"]
    assert load_scenario("ackermann_paper_disturbed").env.controllers == {"speed": "pid_aw"}


@pytest.mark.parametrize("override, expected", [
    ('env.observe=["pan_rat"]', r"env\.observe\.0: unknown signal 'pan_rat' \(did you mean 'pan_rate'\?\); "
                                r"the plant's signals: 'pan', 'pan_rate', 'tilt' or 'tilt_rate'"),
    ('env.controllers={ pann = "pid" }', r"env\.controllers\.pann: unknown loop \(did you mean 'pan'\?\)"),
    ('env.controllers={ pan = "pdi" }', r"env\.controllers\.pan: unknown controller 'pdi' \(did you mean 'pid'\?\)"),
    ('env.controllers={ pan = "pid" }', r"env\.controllers: every loop is left to a controller"),
    ("env.reward.effort=-1", r"env\.reward\.effort: Input should be greater than or equal to 0"),
    ("env.reward.speed=1", r"env\.reward\.speed: unknown key 'speed'; allowed keys: effort, error"),
    ("env.observed=[]", r"env\.observed: unknown key 'observed' \(did you mean 'observe'\?\)"),
])
def test_env_table_bad_input_is_one_line(tmp_path, override, expected):
    assert re.search(expected, _error(tmp_path, MINIMAL, [override]))


@pytest.mark.parametrize("override, expected", [
    # A setpoint's kinds are a union of unions (signals, target): its keys are listed still.
    ("loops.pan.setpoint.slope=1", "loops.pan.setpoint.slope: unknown key 'slope'; allowed keys: "
                                   "initial, times, type, unit, values"),
    ('disturbances=[{loop="pan", std=0.1}]', "disturbances.0.type: missing required key; allowed: "
                                             "'actuator_delay', 'actuator_noise', 'actuator_offset', 'force', "
                                             "'joint_torque', 'randomize', 'sensor_delay', 'sensor_noise', "
                                             "'torque' or 'wind'"),
    ("loops.pan.setpoint={initial=0.0}", "loops.pan.setpoint.type: missing required key; allowed: 'constant', "
                                         "'gaussian', 'impulse', 'piecewise', 'sinusoid', 'steps' or 'target'"),
])
def test_a_table_of_a_union_says_its_allowed_keys_and_types(override, expected):
    with pytest.raises(ConfigError) as raised:
        load_scenario("pan_tilt_step", overrides=[override])
    assert str(raised.value).endswith(expected)


@pytest.mark.parametrize("override, key", [
    ("seed=true", "seed"), ('seed="3"', "seed"), ('duration="1.0"', "duration"),
    ('loops.pan.angle="yes"', "loops.pan.angle"), ('loops.pan.gains.kp="2.9"', "loops.pan.gains.kp"),
    ("controllers.pid_aw.loops.pan.kp=true", "controllers.pid_aw"), ('controllers.ecpidunn.tau="1"', "controllers.ecpidunn"),
])
def test_a_value_of_the_wrong_type_is_refused_not_converted(override, key):
    """``true`` would run as 1 and ``"3"`` as 3: strict, a file says what it means."""
    with pytest.raises(ConfigError) as raised:
        load_scenario("pan_tilt_step", overrides=[override])
    assert raised.value.key == key and ("valid" in raised.value.message or "must be" in raised.value.message)
    load_scenario("pan_tilt_step", overrides=["seed=3", "duration=2", "loops.pan.gains.kp=3"])  # integers are numbers


def test_an_error_is_said_of_the_overlay_or_override_that_made_it(tmp_path):
    """The first layer after which the scenario no longer validates is named, not the file."""
    path = _write(tmp_path, MINIMAL)
    overlay = tmp_path / "tuned.toml"
    overlay.write_text("bogus = 1\n")
    with pytest.raises(ConfigError) as raised:
        load_scenario(path, overlays=[overlay])
    assert str(raised.value).startswith(f"{overlay}: bogus: unknown key 'bogus'")
    with pytest.raises(ConfigError) as raised:
        load_scenario(path, ["seed=1", "physics.control_period=0"])
    assert str(raised.value).startswith(f"{path}, override physics.control_period=0: physics.control_period: ")
    broken = _write(tmp_path, "bogus = 2\n" + textwrap.dedent(MINIMAL), "broken.toml")  # the file's own: as before
    with pytest.raises(ConfigError) as raised:
        load_scenario(broken, ["seed=1"])
    assert str(raised.value).startswith(f"{broken}: bogus: unknown key 'bogus'")


def test_env_controllers_leave_a_multi_loop_entry_all_its_loops(tmp_path):
    two = MINIMAL + """
    [loops.tilt]
    measure = "tilt"
    actuator = "tilt_torque"
    setpoint = { type = "constant", value = 0.1 }
    gains = { kp = 2.9, ki = 1.5, kd = 3.5 }
    [controllers.lqr]
    kind = "lqr"
    drives = ["pan", "tilt"]
    q = [1.0, 1.0]
    r = [1.0, 1.0]
    """
    assert re.search(r"env\.controllers\.pan: 'lqr' drives 'pan', 'tilt' together: leave 'tilt' to it",
                     _error(tmp_path, two, ['env.controllers={ pan = "lqr" }']))


def test_a_name_that_is_no_plain_folder_name_is_refused_as_the_files_name():
    """It was accepted, then refused at output time as the command's '--name'."""
    for bad in ("a/b", ".."):
        with pytest.raises(ConfigError) as error:
            load_scenario("pan_tilt_step", [f"name={bad}"])
        assert error.value.key == "name"
        assert error.value.message == ("must be a plain folder name, as it names the run's output folder "
                                       f"(got '{bad}')")
