"""ecpid.sim.loop: many runs in lockstep give each run the numbers it has alone, bit for bit."""

import numpy as np
import pytest

import ecpid
from ecpid.experiment.runner import run_batch

USER = '''
import numpy as np


class Gain:
    signal_names = ("e",)

    def __init__(self, *, dt, k=2.0):
        self.k, self.signals = k, np.zeros(1)

    def update(self, setpoint, measurement):
        self.signals[0] = setpoint - measurement
        return self.k * self.signals[0]

    def reset(self):
        self.signals[:] = 0.0
'''


@pytest.fixture
def mixed(tmp_path, write_scenario):
    """Scenarios of one control grid that differ in seed, noise, delay, a randomised
    parameter and controllers (built-in banks, a user's class, the LQR)."""
    (tmp_path / "user_gain.py").write_text(USER)
    path = write_scenario(duration=2.0, extra='''
        [controllers.user]
        kind = "user_gain:Gain"
        [controllers.lqr]
        kind = "lqr"
        drives = ["pan", "tilt"]
        observe = ["pan_rate", "tilt_rate"]
        q = [100.0, 100.0, 1.0, 1.0]
        r = [0.01, 0.01]
        ''')
    quiet = ecpid.load_scenario(str(path))
    noisy = ecpid.load_scenario(str(path), ["seed=7", "disturbances=[{type='sensor_noise', loop='pan', std=0.01}, "
                                            "{type='sensor_delay', loop='tilt', steps=2}, "
                                            "{type='randomize', param='tilt_mass', low=1.5, high=2.5}, "
                                            "{type='actuator_offset', loop='pan', signal={type='constant', value=0.3}}]"])
    return [(s, c) for s in (quiet, noisy) for c in s.controllers]


def _bits(run):
    return {loop: [np.ascontiguousarray(getattr(t, f)[: run.steps_done]).tobytes()
                   for f in ("setpoint", "measured", "error", "command", "applied", "internals")]
            for loop, t in run.loops.items()}


def test_a_batch_of_many_gives_each_run_its_numbers_alone_bit_for_bit(mixed):
    together = run_batch(mixed)
    assert any(r.runs["ecpidunn"].diverged for r in together if "ecpidunn" in r.runs)  # one stops early
    for pair, result in zip(mixed, together):
        alone = run_batch([pair])[0]
        (name, run), (_, single) = next(iter(result.runs.items())), next(iter(alone.runs.items()))
        assert (run.steps_done, run.diverged, run.reason) == (single.steps_done, single.diverged, single.reason)
        assert _bits(run) == _bits(single), name
        assert run.metrics == single.metrics


def test_the_runner_is_a_batch_of_the_scenarios_controllers(mixed):
    scenario = mixed[-1][0]
    result = ecpid.run(scenario)
    for name, run in result.runs.items():
        alone = run_batch([(scenario, name)])[0].runs[name]
        assert _bits(run) == _bits(alone), name
