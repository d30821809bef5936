"""ecpid.experiment.linear: the analysis of the shipped scenarios, and its prediction checked
against simulation at small amplitude (one test per shipped scenario)."""

import json
import math
from pathlib import Path

import pytest

from ecpid.experiment.linear import analysis_document, analyze, plants_to_analyze, small_amplitude
from ecpid.resources import scenarios_dir
from ecpid.sim.scenario import load_scenario

SHIPPED = sorted(p.stem for p in scenarios_dir().glob("*.toml") if not p.stem.startswith("_"))


def test_pan_tilt_paper_reference_law_radii_on_each_plant_and_integrator():
    doc = analysis_document({p: load_scenario("pan_tilt_paper", {"plant": p}) for p in ("mujoco", "ideal")},
                            ["ecpidunn_ref", "pid", "ecpidunn"])
    ref = doc["controllers"]["ecpidunn_ref"]["plants"]
    # Semi-implicit Euler with a static gain: |z|^2 = 1 - dt b/I whatever the gain.
    assert ref["ideal"]["loops"]["pan"]["spectral_radius"] == pytest.approx(math.sqrt(1 - 0.01), abs=1e-9)
    assert ref["ideal"]["all_loops"]["stable"]
    # MuJoCo (1 ms substeps, near ZOH): measured 1.0208 (pan), 1.0063 (tilt).
    assert ref["mujoco"]["loops"]["pan"]["spectral_radius"] == pytest.approx(1.0208, abs=5e-4)
    assert ref["mujoco"]["loops"]["tilt"]["spectral_radius"] == pytest.approx(1.0063, abs=5e-4)
    assert not ref["mujoco"]["all_loops"]["stable"]
    for key in ("spectral_radius", "stable", "poles", "wn", "zeta", "gain_margin_db", "phase_margin_deg"):
        assert key in ref["mujoco"]["loops"]["pan"]
    assert ref["mujoco"]["loops"]["pan"]["gain_margin_db"] < 0  # unstable: below 0 dB
    assert ref["mujoco"]["loops"]["pan"]["zeta"] < 0
    law = ref["mujoco"]["laws"]["pan"]
    assert law["slope"] == pytest.approx(352.915)
    assert law["quadratic_ratio"] < 0.01  # the quadratic term is small at the setpoint's amplitude
    paper = doc["controllers"]["ecpidunn"]["plants"]["mujoco"]
    assert paper["lti"] is False and paper["gains"]["diverged"]
    euler = analyze(load_scenario("pan_tilt_paper", {"plant": "ideal", "physics.integrator": "euler"}),
                    ["ecpidunn_ref"])["ecpidunn_ref"]
    assert euler["loops"]["pan"]["spectral_radius"] == pytest.approx(
        math.sqrt(1 - 0.01 * 0.3 / 0.3 + 0.01 ** 2 * 352.915 / 0.3), rel=1e-9)


#: The small-amplitude runs done so far in this module, by problem: a shipped scenario's
#: disturbed variant differs from it only in what ``small_amplitude`` removes (its
#: disturbances and expectations), so it poses the same problems; each is run once.
_SIMULATED: dict[tuple, dict] = {}


def _small_amplitude(scenario, controller, point, radius):
    problem = {k: v for k, v in scenario.model_dump(mode="json").items()
               if k not in ("name", "description", "disturbances", "expect")}
    key = (json.dumps(problem, sort_keys=True), str(scenario.folder), controller, repr(point), radius)
    if key not in _SIMULATED:
        _SIMULATED[key] = small_amplitude(scenario, controller, point, radius)
    return _SIMULATED[key]


#: Operating points where the linear prediction is marginal (radius 1 to this tolerance):
#: ackermann_paper starts at speed 0, where the steering moves nothing and the drive
#: sits on its lower limit; the simulation then shows windup, not a linear mode.
MARGINAL = 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_prediction_agrees_with_simulation_at_small_amplitude(name):
    checked = 0
    for plant in ("ideal", "mujoco"):
        scenario = load_scenario(name, {"plant": plant})
        for controller, entry in analyze(scenario, margins=False).items():
            if not entry["lti"]:
                continue
            for point in [entry, *entry["segments"][-1:]]:
                radius = point["all_loops"]["spectral_radius"]
                if abs(radius - 1.0) < MARGINAL:
                    continue
                sim = _small_amplitude(scenario, controller, point["operating_point"], radius)
                grew = sim["growth"] is not None and sim["growth"] > 1.0
                assert grew == (radius >= 1.0), (plant, controller, point["operating_point"]["label"], radius, sim)
                checked += 1
    assert checked >= 4


ARM = Path(__file__).resolve().parents[2] / "examples" / "two_link_arm" / "arm_step.toml"


def test_a_user_model_is_linearised_at_its_own_state_and_says_what_it_could_not_set():
    arm = load_scenario(ARM, {"duration": 2.0})
    assert plants_to_analyze(arm, ("mujoco", "ideal")) == (
        ["mujoco"], {"ideal": "no ideal twin: it exists for 'ackermann_car' or 'pan_tilt' only, not for arm.xml"})
    doc = analyze(arm, ["pid", "leadlag"], margins=False)
    pid = doc["pid"]
    assert pid["lti"] is True
    # The state is set through the model's signals (joint:NAME), not the alias "shoulder".
    assert set(pid["operating_point"]["state"]) == {"joint:shoulder", "joint:elbow", "joint_rate:shoulder",
                                                     "joint_rate:elbow"}
    shoulder_step, elbow_step = pid["segments"]
    assert shoulder_step["operating_point"]["state"]["joint:shoulder"] == 0.8
    assert shoulder_step["operating_point"]["targets_not_set"] == {}
    # The elbow measures a <sensor>, which is no state ecpid can set: said, not hidden.
    assert elbow_step["operating_point"]["targets_not_set"] == {"elbow": 0.6}
    assert "target 0.6 not set" in elbow_step["loops"]["elbow"]["note"]
    assert all(point["all_loops"]["stable"] for point in [pid, *pid["segments"]])
    leadlag = doc["leadlag"]
    assert leadlag["lti"] is False and leadlag["not_lti"] == "no linear model known"
    assert "no linear model of my_controllers:LeadLag" in leadlag["note"]
    assert not leadlag["gains"]["diverged"] and leadlag["gains"]["loops"] == {"shoulder": {}, "elbow": {}}
