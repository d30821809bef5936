"""ecpid.sim.loading: shipped names, paths, ``key.path=value`` overrides and their TOML values."""

import math
import textwrap

import pytest

from ecpid.errors import ConfigError
from ecpid.resources import scenarios_dir
from ecpid.sim.loading import (apply_override, kept_by_merge, override_texts, parse_override, read_scenario,
                               resolve_path, shipped_scenarios, toml_value)
from ecpid.sim.scenario import load_scenario


def test_shipped_scenarios_are_the_files_not_starting_with_an_underscore():
    shipped = shipped_scenarios()
    assert shipped and all(path.parent == scenarios_dir() for path in shipped.values())
    assert all(not name.startswith("_") and path.stem == name for name, path in shipped.items())
    assert "_controllers" not in shipped


def test_resolve_path_takes_names_and_paths(tmp_path):
    assert resolve_path("pan_tilt_step") == shipped_scenarios()["pan_tilt_step"]
    path = tmp_path / "mine.toml"
    path.write_text("")
    assert resolve_path(str(path)) == path
    with pytest.raises(ConfigError, match="no such scenario file"):
        resolve_path(str(tmp_path / "missing.toml"))
    with pytest.raises(ConfigError, match="did you mean 'pan_tilt_step'.*shipped scenarios are"):
        resolve_path("pan_tilt_stp")
    with pytest.raises(ConfigError, match="a folder, not a scenario file"):  # it exists: not "no such"
        resolve_path(str(tmp_path))
    with pytest.raises(ConfigError, match="a folder, not an overlay file"):
        load_scenario("pan_tilt_step", overlays=[tmp_path])


@pytest.mark.parametrize("text, path, value", [
    ("duration=2", ["duration"], 2),
    ("physics.control_period=0.01", ["physics", "control_period"], 0.01),
    ("controllers.ecpidunn.rho0=[0.1, 0.3, 0.4]", ["controllers", "ecpidunn", "rho0"], [0.1, 0.3, 0.4]),
    ('controllers.pid.preset="fair"', ["controllers", "pid", "preset"], "fair"),
    ("controllers.pid.preset=fair", ["controllers", "pid", "preset"], "fair"),  # not TOML: plain text
    ("loops.pan.angle=true", ["loops", "pan", "angle"], True),
    ("a.b={ x = 1 }", ["a", "b"], {"x": 1}),
    ("note=a=b", ["note"], "a=b"),  # only the first '=' splits
])
def test_parse_override(text, path, value):
    assert parse_override(text) == (path, value)


@pytest.mark.parametrize("bad", ["duration", "=1", "a..b=1", "a.=1"])
def test_parse_override_refuses_what_is_no_key_path(bad):
    with pytest.raises(ConfigError, match="key.path=value"):
        parse_override(bad)


@pytest.mark.parametrize("value", [0, -3, 2.5, 1e-300, 0.1 + 0.2, True, False, "fair", 'say "hi"\n',
                                   [0.1, 0.3, 0.4], [[0, 10], [0, 10]], {"kp": 1.5, "name": "x"}, []])
def test_toml_value_reads_back_as_the_same_value(value):
    path, parsed = parse_override(f"key={toml_value(value)}")
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize("value", [math.nan, math.inf, [1.0, -math.inf], None, object()])
def test_toml_value_refuses_what_toml_cannot_hold(value):
    with pytest.raises(ValueError):
        toml_value(value)


def test_override_texts():
    assert override_texts(None) == []
    assert override_texts(["duration=2", "seed=1"]) == ["duration=2", "seed=1"]
    assert override_texts({"duration": 2.0, "controllers.pid.preset": "fair", "x.rho0": [1, 2]}) == [
        "duration=2.0", 'controllers.pid.preset="fair"', "x.rho0=[1, 2]"]
    with pytest.raises(ConfigError, match="mapping"):
        override_texts("duration=2")


def test_apply_override_creates_tables_and_sets_list_items():
    data = {"loops": {"pan": {"gains": {"kp": 1.0}}}, "disturbances": [{"std": 0.1}]}
    apply_override(data, ["loops", "pan", "gains", "kp"], 2.0)
    apply_override(data, ["physics", "timestep"], 0.001)
    apply_override(data, ["disturbances", "0", "std"], 0.2)
    assert data == {"loops": {"pan": {"gains": {"kp": 2.0}}}, "physics": {"timestep": 0.001},
                    "disturbances": [{"std": 0.2}]}
    with pytest.raises(ConfigError, match="no such list item"):
        apply_override(data, ["disturbances", "3"], {})
    with pytest.raises(ConfigError, match="not a table"):
        apply_override(data, ["physics", "timestep", "x"], 1)


def test_read_scenario_merges_bases_overlays_then_overrides(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text('name = "base"\nduration = 1.0\n[physics]\ncontrol_period = 0.01\ntimestep = 0.001\n')
    child = tmp_path / "child.toml"
    child.write_text('extends = "base.toml"\nname = "child"\n[physics]\ncontrol_period = 0.02\n')
    overlay = tmp_path / "overlay.toml"
    overlay.write_text("duration = 2.0\n")
    read = read_scenario(str(child), ["duration=3.0"], overlays=[overlay])
    assert read.data == {"name": "child", "duration": 3.0,
                         "physics": {"control_period": 0.02, "timestep": 0.001}}
    assert read.source == str(child) and read.overrides == ("duration=3.0",)
    assert read.overlays == (str(overlay),)
    assert "extends base.toml" in read.text and "overlay overlay.toml" in read.text
    base.write_text('extends = "child.toml"\n')
    with pytest.raises(ConfigError, match="cycle"):
        read_scenario(str(child))
    overlay.write_text('extends = "child.toml"\n')
    with pytest.raises(ConfigError, match="cannot extend"):
        read_scenario("pan_tilt_step", overlays=[overlay])


@pytest.mark.parametrize("override, message", [
    ("loops.yaw.gains.kp=1", "loops.yaw.gains.kp: no loop 'yaw' in this scenario; its loops are 'pan' or 'tilt'"),
    ("controllers.pdi.tau=1", "controllers.pdi.tau: no controller 'pdi' in this scenario (did you mean 'pid'?)"),
])
def test_override_inside_a_missing_loop_or_controller_names_the_ones_there(override, message):
    with pytest.raises(ConfigError) as error:
        read_scenario("pan_tilt_step", [override])
    assert message in str(error.value) and "missing required key" not in str(error.value)
    # A new entry given as one whole table is still an override like any other.
    read = read_scenario("pan_tilt_step", ['loops.extra={ measure = "pan", actuator = "pan_torque" }'])
    assert read.data["loops"]["extra"]["measure"] == "pan"


def test_a_copied_scenario_finds_the_shipped_base_it_extends(tmp_path):
    copy = tmp_path / "elsewhere" / "pan_tilt_paper.toml"
    copy.parent.mkdir()
    copy.write_text((scenarios_dir() / "pan_tilt_paper.toml").read_text())
    assert read_scenario(str(copy)).data == read_scenario("pan_tilt_paper").data
    # A file beside the scenario wins over the shipped base of the same name.
    (copy.parent / "_controllers.toml").write_text('[controllers.only]\nkind = "pid"\n')
    assert set(read_scenario(str(copy)).data["controllers"]) >= {"only"}
    assert "pid_aw" not in read_scenario(str(copy)).data["controllers"]
    copy.write_text(copy.read_text().replace('extends = "_controllers.toml"', 'extends = "_controlers.toml"'))
    with pytest.raises(ConfigError) as error:
        read_scenario(str(copy))
    text = str(error.value)
    assert text.startswith(f"{copy}: extends: no scenario file '_controlers.toml': not at "
                           f"{copy.parent / '_controlers.toml'}")
    assert "_controllers.toml" in text and str(scenarios_dir()) in text


def test_a_file_that_starts_with_a_byte_order_mark_reads_as_without(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + b'extends = "pan_tilt_step"\nduration = 2.0\n')  # as Notepad saves it
    assert load_scenario(path).duration == 2.0


def test_what_a_merge_keeps():
    base = {"kind": "pid", "preset": "fair", "loops": {"pan": {"kp": 1.0, "ki": 2.0}, "tilt": {"kp": 3.0}}}
    assert kept_by_merge(base, base) == []
    assert kept_by_merge(base, {"kind": "pid", "loops": {"pan": {"kp": 5.0}}}) == [
        "preset", "loops.pan.ki", "loops.tilt"]
    assert kept_by_merge(base, {"kind": "pid", "preset": "x", "loops": 0}) == []  # a leaf replaces a table


def test_a_file_gives_a_bound_or_a_setpoint_of_another_type_whole(tmp_path):
    """They were merged with the base's: a constant setpoint got the steps' 'initial', and
    a bound kept the base's min or its nan = true."""
    (tmp_path / "mine.toml").write_text(textwrap.dedent('''
        extends = "pan_tilt_step"
        name = "mine"
        [loops.pan]
        setpoint = { type = "constant", value = 0.3 }
        [loops.tilt.setpoint]
        values = [0.2]
        [expect.pid_aw.pan]
        overshoot_pct = { max = 40 }
        '''))
    data = read_scenario(tmp_path / "mine.toml").data
    base = read_scenario("pan_tilt_step").data
    assert data["loops"]["pan"]["setpoint"] == {"type": "constant", "value": 0.3}
    assert data["loops"]["tilt"]["setpoint"] == {**base["loops"]["tilt"]["setpoint"], "values": [0.2]}  # merged
    assert data["expect"]["pid_aw"]["pan"]["overshoot_pct"] == {"max": 40}
    assert data["expect"]["pid_aw"]["pan"]["rms_error"] == base["expect"]["pid_aw"]["pan"]["rms_error"]
    assert kept_by_merge(base["loops"]["pan"], {"setpoint": {"type": "constant", "value": 0.3}}) == [
        "measure", "actuator", "gains"]


def test_a_misspelt_entry_header_is_said_to_name_no_entry(tmp_path):
    """It was 'controllers.pid_tunned.kind: missing required key'."""
    (tmp_path / "typo.toml").write_text('extends = "pan_tilt_step"\nname = "typo"\n'
                                        '[controllers.pid_tunned.loops.pan]\nkp = 3.0\n'
                                        '[loops.tlt.gains]\nkp = 1.0\n')
    with pytest.raises(ConfigError) as error:
        read_scenario(tmp_path / "typo.toml")
    assert (error.value.key, error.value.message) == (
        "loops.tlt", "no loop 'tlt' in this scenario (did you mean 'tilt'?); a new one needs its measure")
