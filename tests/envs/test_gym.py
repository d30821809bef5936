"""ecpid.envs.gym: Gymnasium's own checker on every shipped scenario and the example arm,
the registered ids, rendering, and bad input (one line, naming the argument or loop)."""

import re
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ecpid
from ecpid.errors import ConfigError
from ecpid.recording.camera import RenderingUnavailable
from ecpid.sim.loading import shipped_scenarios

ARM = str(Path(__file__).resolve().parents[2] / "examples" / "two_link_arm" / "arm_step.toml")
#: What check_env warns about by design: observations are unbounded (angles, rates,
#: setpoints) and actions are in the actuators' units (N m, N, rad), not [-1, 1].
DESIGNED = ("Box observation space minimum value is -infinity", "Box observation space maximum value is infinity",
            "recommend using a symmetric and normalized space")


def checked(env, **options):
    """``check_env`` with every warning an error but the designed ones."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for text in DESIGNED:
            warnings.filterwarnings("ignore", message=f".*{re.escape(text)}")
        check_env(env, **options)


@pytest.mark.parametrize("scenario", [*sorted(shipped_scenarios()), ARM])
def test_check_env_passes(scenario):
    env = ecpid.make_env(scenario, {"duration": 0.3})
    checked(env, skip_render_check=True)
    assert env.observation_space.shape == (len(env.observation_names),)
    assert env.action_space.shape == (len(env.layout.loops),)


def test_the_shipped_scenarios_are_registered_and_pass_check_env_with_rendering():
    ids = {f"ecpid/{name}-v0" for name in shipped_scenarios()}
    assert ids <= set(gymnasium.registry)
    env = gymnasium.make("ecpid/pan_tilt_step-v0", overrides={"duration": 0.2})
    assert env.unwrapped.scenario.name == "pan_tilt_step" and env.unwrapped.scenario.duration == 0.2
    try:
        checked(env.unwrapped)  # its spec remakes it with render_mode="rgb_array" and renders
    except RenderingUnavailable as error:
        pytest.skip(f"no headless OpenGL here: {error}")


@pytest.mark.parametrize("first", ["ecpid", "gymnasium"])
def test_the_ids_are_registered_whichever_is_imported_first_and_import_ecpid_stays_light(first):
    other = "gymnasium" if first == "ecpid" else "ecpid"
    code = (f"import sys\nimport {first}\n"
            "light = 'gymnasium' not in sys.modules and 'mujoco' not in sys.modules\n"
            f"import {other}\nimport gymnasium\n"
            "print(light, sorted(k for k in gymnasium.registry if k.startswith('ecpid/')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    light, ids = out.split(" ", 1)
    assert eval(ids) == sorted(f"ecpid/{name}-v0" for name in shipped_scenarios())
    assert light == ("True" if first == "ecpid" else "False")


@pytest.mark.parametrize("scenario, camera", [("pan_tilt_step", "head_cam"), ("ackermann_step", "chase"),
                                              (ARM, None)])
def test_render_shows_the_view_of_each_model(scenario, camera):
    env = ecpid.make_env(scenario, {"duration": 0.5}, render_mode="rgb_array")
    env.reset(seed=0)
    try:
        first = env.render()
    except RenderingUnavailable as error:
        pytest.skip(f"no headless OpenGL here: {error}")
    assert env._view.camera == camera and first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for _ in range(min(20, env.scenario.n_control_steps - 1)):
        env.step(env.action_space.high)
    assert not np.array_equal(env.render(), first)  # the state moved, and the image with it
    env.close()
    env.close()


def test_an_action_of_the_wrong_shape_or_not_finite_is_a_value_error_naming_it():
    env = ecpid.make_env("pan_tilt_step", {"duration": 0.1})
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"^action has shape \(3,\), expected \(2,\): one command per loop "
                                         r"\(pan, tilt\)$"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match=r"^action for loop 'tilt' is not finite \(nan\)$"):
        env.step(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="action must be 2 numbers"):
        env.step("left")
    with pytest.raises(ValueError, match="action must be 2 numbers"):  # its imaginary parts were dropped
        env.step(np.array([1.0 + 1.0j, 0.0]))
    env.step(np.zeros(2))  # the episode goes on after a refused action


@pytest.mark.parametrize("arguments, expected", [
    ({"observe": ["pan_rat"]}, r"^observe\.0: unknown signal 'pan_rat' \(did you mean 'pan_rate'\?\); the plant's "
                               r"signals: 'pan', 'pan_rate', 'tilt' or 'tilt_rate'$"),
    ({"observe": "pan_rate"}, r"^observe: must be a list of signal names"),
    ({"controllers": {"tilt": "pid_aww"}}, r"^controllers\.tilt: unknown controller 'pid_aww' \(did you mean"),
    ({"controllers": {"tlt": "pid_aw"}}, r"^controllers\.tlt: unknown loop \(did you mean 'tilt'\?\)"),
    ({"controllers": {"pan": "lqr"}}, r"^controllers\.pan: 'lqr' drives 'pan', 'tilt' together"),
    ({"controllers": {"pan": "pid", "tilt": "pid"}}, r"^controllers: every loop is left to a controller"),
    ({"reward": {"efort": 1.0}}, r"^reward\.efort: unknown key 'efort' \(did you mean 'effort'\?\)"),
    ({"reward": {"error": -1.0}}, r"^reward\.error: Input should be greater than or equal to 0"),
    ({"render_mode": "human"}, r"^render_mode: unknown render mode 'human'; allowed: 'rgb_array' or None$"),
])
def test_bad_arguments_are_one_line_naming_the_argument(arguments, expected):
    with pytest.raises(ConfigError) as info:
        ecpid.make_env("pan_tilt_step", **arguments)
    assert "\n" not in str(info.value) and re.search(expected, str(info.value)), str(info.value)


def test_a_loaded_scenario_takes_no_overrides():
    scenario = ecpid.load_scenario("pan_tilt_step")
    assert ecpid.make_env(scenario).scenario is scenario
    with pytest.raises(ConfigError, match="^overrides: apply when a scenario is loaded"):
        ecpid.make_env(scenario, {"duration": 1.0})
