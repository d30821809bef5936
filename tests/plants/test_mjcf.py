"""A user's MJCF model as a plant: names in the model's own terms, checked against physics."""

import math
import textwrap
from pathlib import Path

import mujoco
import numpy as np
import pytest

import ecpid
from ecpid.errors import ConfigError
from ecpid.plants import registry

PENDULUM = """
<mujoco model="pendulum">
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="bob_arm" pos="0 0 1">
      <joint name="swing" type="hinge" axis="0 1 0" damping="0"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.01" mass="0"/>
      <body name="bob" pos="0 0 -0.5">
        <geom name="bob" type="sphere" size="0.03" mass="1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="swing" ctrlrange="-5 5" ctrllimited="true"/>
  </actuator>
  <sensor>
    <jointpos name="angle" joint="swing"/>
    <jointvel name="rate" joint="swing"/>
  </sensor>
</mujoco>
"""


@pytest.fixture
def pendulum_xml(tmp_path):
    path = tmp_path / "pendulum.xml"
    path.write_text(PENDULUM)
    return path


def test_names_come_from_the_model(pendulum_xml):
    plant = registry.make_plant(str(pendulum_xml))
    assert set(plant.signals) == {"joint:swing", "joint_rate:swing", "sensor:angle", "sensor:rate"}
    assert plant.actuators == ("torque",)
    assert plant.actuator_range("torque") == (-5.0, 5.0)
    assert registry.default_timestep(str(pendulum_xml)) == 0.001
    assert registry.model_parameters(str(pendulum_xml))["body_mass:bob"] == pytest.approx(1.0)


def test_small_swing_has_the_pendulum_period(pendulum_xml):
    # A point mass on a massless 0.5 m rod: T = 2 pi sqrt(l / g) for small angles.
    plant = registry.make_plant(str(pendulum_xml))
    plant.reset(swing=0.02)
    angle = plant.reader("joint:swing")
    times, values = [], []
    for _ in range(3000):
        plant.step(1)
        times.append(plant.time)
        values.append(angle())
    values = np.array(values)
    crossings = [times[k] for k in range(1, len(values)) if values[k - 1] > 0 >= values[k]]
    period = np.diff(crossings).mean()
    expected = 2 * math.pi * math.sqrt(0.5 / 9.81)
    # The bob's own inertia (sphere r = 3 cm) lengthens it by ~0.07 %; 0.5 % margin.
    assert period == pytest.approx(expected, rel=5e-3)


def test_sensor_reader_describes_the_state_now(pendulum_xml):
    plant = registry.make_plant(str(pendulum_xml))
    plant.reset(swing=0.3)
    sensor, joint = plant.reader("sensor:angle"), plant.reader("joint:swing")
    plant.step(10)
    assert sensor() == joint()  # mj_forward after the step: not one substep old


def test_body_mass_parameter_scales_the_inertia_with_it(pendulum_xml):
    base = registry.build_model(str(pendulum_xml))
    heavy = registry.build_model(str(pendulum_xml), {"body_mass:bob": 2.0})
    bob = base.body("bob").id
    assert heavy.body_mass[bob] == 2.0
    np.testing.assert_allclose(heavy.body_inertia[bob], 2.0 * base.body_inertia[bob])


def test_initial_state_by_joint_name_and_rate(pendulum_xml):
    plant = registry.make_plant(str(pendulum_xml))
    plant.reset(**{"swing": 0.1, "joint_rate:swing": -0.5})
    assert plant.reader("joint:swing")() == 0.1 and plant.reader("joint_rate:swing")() == -0.5
    with pytest.raises(ValueError, match="unknown pendulum initial state 'swig'"):
        plant.reset(swig=0.1)


def scenario_text(model, measure="joint:swing", actuator="torque", extra=""):
    return textwrap.dedent(f"""
        name = "pendulum_hold"
        description = "hold a pendulum at 0.5 rad"
        model = "{model}"
        duration = 6.0
        [physics]
        control_period = 0.01
        [loops.swing]
        measure = "{measure}"
        actuator = "{actuator}"
        setpoint = {{ type = "steps", initial = 0.0, times = [0.1], values = [0.5] }}
        gains = {{ kp = 20.0, ki = 10.0, kd = 2.0 }}
        [controllers.pid]
        kind = "pid"
        preset = "fair"
        """) + textwrap.dedent(extra)


@pytest.mark.parametrize("field, value, message", [
    ("measure", "joint:swnig", "loops.swing.measure: unknown signal 'joint:swnig' (did you mean 'joint:swing'?)"),
    ("measure", "sensor:angel", "(did you mean 'sensor:angle'?)"),
    ("actuator", "torq", "loops.swing.actuator: unknown actuator 'torq' (did you mean 'torque'?)"),
])
def test_unknown_names_are_one_line_errors_listing_what_the_model_has(pendulum_xml, field, value, message):
    kwargs = {field: value}
    path = pendulum_xml.parent / "s.toml"
    path.write_text(scenario_text("pendulum.xml", **kwargs))
    with pytest.raises(ConfigError) as caught:
        ecpid.load_scenario(path)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_missing_model_file_and_ideal_twin_are_refused(pendulum_xml):
    path = pendulum_xml.parent / "s.toml"
    path.write_text(scenario_text("nothere.xml"))
    with pytest.raises(ConfigError, match="model: no such MJCF file"):
        ecpid.load_scenario(path)
    path.write_text(scenario_text("pendulum.xml"))
    with pytest.raises(ConfigError, match="plant: the ideal twin exists for"):
        ecpid.load_scenario(path, overrides={"plant": "ideal"})


@pytest.mark.parametrize("xml, said", [
    ('<mujoco model="x"><worldbody><body></worldbody>', "Error=XML_ERROR_MISMATCHED_ELEMENT ErrorID=14 (0xe) "
                                                       "Line number=1: XMLElement name=body"),
    ('<mujoco model="x"><worldbody><body><geom type="sphere" size="a"/></body></worldbody></mujoco>',
     "bad format in attribute 'size'; Element 'geom', line 1"),
], ids=["mismatched-element", "bad-attribute"])
def test_a_model_mujoco_cannot_load_is_refused_in_one_line_with_mujocos_whole_reason(pendulum_xml, xml, said):
    (pendulum_xml.parent / "broken.xml").write_text(xml)
    path = pendulum_xml.parent / "s.toml"
    path.write_text(scenario_text("broken.xml"))
    with pytest.raises(ConfigError) as raised:
        ecpid.load_scenario(path)
    assert "\n" not in str(raised.value) and "model: MuJoCo cannot load " in str(raised.value)
    assert str(raised.value).endswith(said)  # MuJoCo says the element and line on its later lines


def test_disturbances_and_randomisation_act_on_a_user_model(pendulum_xml, tmp_path):
    path = pendulum_xml.parent / "s.toml"
    path.write_text(scenario_text("pendulum.xml", extra="""
        [[disturbances]]
        type = "joint_torque"
        joint = "swing"
        signal = { type = "impulse", magnitude = 2.0, start = 5.0, width = 0.1 }
        [[disturbances]]
        type = "force"
        body = "bob"
        axis = [1.0, 0.0, 0.0]
        signal = { type = "constant", value = 0.0 }
        [[disturbances]]
        type = "randomize"
        param = "body_mass:bob"
        low = 0.5
        high = 1.5
        """))
    scenario = ecpid.load_scenario(path)
    result = ecpid.run(scenario, out=tmp_path / "out", recording=True)
    run = result.runs["pid"]
    assert not run.diverged
    mass = result.model_params["body_mass:bob"]
    assert 0.5 <= mass <= 1.5
    # Held still near 0.5 rad, the motor carries the gravity torque m g l sin(angle).
    trace = run.loops["swing"]
    k = int(4.9 / 0.01)
    assert abs(trace.measured[k] - trace.measured[k - 10]) < 1e-3  # at rest
    assert trace.applied[k] == pytest.approx(mass * 9.81 * 0.5 * math.sin(trace.measured[k]), rel=0.02)
    # The 2 N m x 0.1 s push at 5 s: 0.2 N m s on m l^2 = 0.25 mass kg m^2 gives
    # 0.8 / mass rad/s; the PID resists, so the swing is smaller than 0.8/mass * 0.15 s.
    swing = trace.measured[int(5.15 / 0.01)] - trace.measured[k]
    assert 0.8 / mass * 0.15 > swing > 0.02
    assert (tmp_path / "out" / "pendulum_hold" / "recording.rrd").stat().st_size > 0


def test_units_come_from_the_model_where_it_says_them():
    arm = Path(__file__).parents[2] / "examples" / "two_link_arm" / "arm.xml"
    assert registry.units(str(arm)) == {
        "joint:shoulder": "rad", "joint_rate:shoulder": "rad/s", "joint:elbow": "rad", "joint_rate:elbow": "rad/s",
        "sensor:elbow_angle": "rad",  # a <jointpos> sensor on a hinge
        "shoulder_motor": "N m", "elbow_motor": "N m"}  # motors on hinges
    assert registry.units("ackermann_car")["speed"] == "m/s" and registry.units("pan_tilt")["pan_torque"] == "N m"


def test_an_unlimited_actuator_takes_its_loops_limits_and_needs_them(tmp_path, own_modules):
    """Its range read as [0, 0]: no controller could be set up, with a message naming
    neither the model nor the fix."""
    example = Path(__file__).resolve().parents[2] / "examples" / "two_link_arm"
    xml = (example / "arm.xml").read_text()
    assert '<motor ctrllimited="true" ctrlrange="-30 30"/>' in xml
    (tmp_path / "arm.xml").write_text(xml.replace('<motor ctrllimited="true" ctrlrange="-30 30"/>',
                                                  '<motor ctrllimited="false"/>'))
    own_modules("my_controllers")  # the copy here is loaded, then dropped
    for name in ("arm_step.toml", "my_controllers.py"):
        (tmp_path / name).write_text((example / name).read_text())
    with pytest.raises(ConfigError) as error:
        ecpid.load_scenario(tmp_path / "arm_step.toml")
    assert error.value.key == "loops.shoulder.limits"
    assert error.value.message == ("actuator 'shoulder_motor' has no control range in the model (ctrllimited "
                                   "false): give it a ctrlrange, or give this loop limits = [low, high]")
    limited = ecpid.load_scenario(tmp_path / "arm_step.toml",
                                  {"duration": 0.5, "loops.shoulder.limits": [-30.0, 30.0],
                                   "loops.elbow.limits": [-1.0, 1.0]})
    applied = ecpid.run(limited, ["pid"]).runs["pid"].loops
    assert applied["shoulder"].limits == (-30.0, 30.0) and applied["elbow"].limits == (-1.0, 1.0)
    assert np.nanmax(np.abs(applied["elbow"].applied)) == 1.0  # saturated at the loop's limit (2.96 without)
