"""ecpid.envs.dm: dm_env's own test suite (``test_utils.EnvironmentTestMixin``) on the
pan-tilt, the car (a loop held by a controller) and the example arm; TimeSteps at the
end of an episode."""

import unittest
from pathlib import Path

import dm_env
import numpy as np
from dm_env import test_utils

import ecpid

ARM = str(Path(__file__).resolve().parents[2] / "examples" / "two_link_arm" / "arm_step.toml")


class _Mixin(test_utils.EnvironmentTestMixin):
    scenario = "pan_tilt_step"
    duration = 0.15  # 15 control steps: the 20 actions of a sequence reach the end of an episode

    def make_object_under_test(self):
        return ecpid.make_dm_env(self.scenario, {"duration": self.duration}, seed=0)

    def make_action_sequence(self):
        spec = self.environment.action_spec()
        rng = np.random.default_rng(0)
        for _ in range(40):
            yield rng.uniform(spec.minimum, spec.maximum)


class PanTiltTest(_Mixin, unittest.TestCase):
    pass


class CarTest(_Mixin, unittest.TestCase):
    scenario, duration = "ackermann_step", 1.5


class ArmTest(_Mixin, unittest.TestCase):
    scenario = ARM


def test_the_episode_ends_with_a_truncation_and_a_divergence_with_a_termination():
    env = ecpid.make_dm_env("pan_tilt_step", {"duration": 0.03}, seed=0)
    steps = [env.reset()] + [env.step(np.zeros(2)) for _ in range(4)]
    assert [s.step_type for s in steps] == [dm_env.StepType.FIRST, *[dm_env.StepType.MID] * 2,
                                            dm_env.StepType.LAST, dm_env.StepType.FIRST]
    assert steps[3].discount == 1.0 and steps[1].observation.dtype == np.float64
    env = ecpid.make_dm_env("pan_tilt_step", controllers={"tilt": "ecpidunn"}, seed=0)
    step = env.reset()
    while not step.last():
        step = env.step(np.zeros(1))
    assert step.discount == 0.0 and env.run.reason.startswith("loop 'tilt'")
