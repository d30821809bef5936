"""Multi-loop controllers in scenarios and in the loop: ``drives``, ``observe``, ``rest``;
a user's class with the contract ``update(setpoints, measurements, observed)``; bad
input named by its key."""

import numpy as np
import pytest

import ecpid
from ecpid.errors import ConfigError

MIMO = '''
import numpy as np


class Coupled:
    """Drives its loops with one gain on a mix of both errors, and records what it saw."""

    signal_names = ("mix",)

    def __init__(self, *, dt, drives, observe=(), k=3.0, length=None, poison_after=None):
        self.k, self.drives, self.observe = k, tuple(drives), tuple(observe)
        self.length, self.poison_after = length, poison_after
        self.signals = np.zeros(1)
        self.seen = []

    def update(self, setpoints, measurements, observed):
        self.seen.append((setpoints.copy(), measurements.copy(), observed.copy()))
        e = setpoints - measurements
        self.signals[0] = e.sum()
        u = self.k * (e + 0.1 * e[::-1])
        if self.poison_after is not None and len(self.seen) > self.poison_after:
            u[-1] = np.nan
        return u if self.length is None else np.zeros(self.length)

    def reset(self):
        self.seen = []
'''


@pytest.fixture
def mimo(tmp_path, short_scenario):
    (tmp_path / "mimo_ctrl.py").write_text(MIMO)

    def load(options="", rest="", **kwargs):
        extra = f'''
        [controllers.coupled]
        kind = "mimo_ctrl:Coupled"
        drives = ["pan", "tilt"]
        observe = ["pan_rate"]
        {options}
        [controllers.half]
        kind = "mimo_ctrl:Coupled"
        drives = ["tilt"]
        rest = "{rest or 'pid_aw'}"
        '''
        return short_scenario(extra=extra, **kwargs)

    return load


def test_one_object_drives_its_loops_and_sees_them_as_single_loop_controllers_would(mimo):
    from ecpid.experiment import runner

    s = mimo(overrides=["disturbances=[{type='sensor_delay', loop='pan', steps=3}]"], duration=0.5)
    built = runner.build_controllers(s, "coupled")
    assert built[0] is built[1] and built[0].observe == ("pan_rate",)
    result = ecpid.run(s, controllers=["coupled"])
    run = result.runs["coupled"]
    pan, tilt = run.loops["pan"], run.loops["tilt"]
    # At step k it acted on pan's measurement of step k - 3 (the delay is per loop), tilt's now.
    for k in (3, 20, 41):
        e = np.array([pan.setpoint[k] - pan.measured[k - 3], tilt.setpoint[k] - tilt.measured[k]])
        assert pan.command[k] == pytest.approx(3.0 * (e[0] + 0.1 * e[1]), rel=1e-12)
        assert tilt.command[k] == pytest.approx(3.0 * (e[1] + 0.1 * e[0]), rel=1e-12)
        assert pan.internals[k, 0] == tilt.internals[k, 0] == pytest.approx(e.sum(), rel=1e-12)


def test_observed_signals_are_the_plants_at_the_same_instant(mimo):
    from ecpid.experiment import runner
    from ecpid.sim.loop import ClosedLoop, RunSetup
    from ecpid.sim.plan import Plan

    s = mimo(duration=0.3)
    controllers = runner.build_controllers(s, "coupled")
    plant = ecpid.plants.registry.make_plant("pan_tilt")
    loop = ClosedLoop([RunSetup("coupled", s, plant, Plan(s, plant), controllers)])
    rates = []
    while not loop.done:
        loop.observe()
        rates.append(plant.reader("pan_rate")())
        loop.decide()
        loop.act()
        loop.advance()
    seen = controllers[0].controller.seen if hasattr(controllers[0], "controller") else controllers[0].seen
    assert [float(obs[0]) for *_, obs in seen] == rates


def test_rest_drives_the_other_loops(mimo):
    s = mimo(rest="pid")
    result = ecpid.run(s, controllers=["half", "pid"])
    half, pid = result.runs["half"], result.runs["pid"]
    # The pan loop is the textbook PID's in both runs until tilt's difference couples in:
    # the first command, before any plant motion, is identical.
    assert half.loops["pan"].command[0] == pid.loops["pan"].command[0]
    assert half.loops["pan"].internal_names == ("p", "i", "d")
    assert half.loops["tilt"].internal_names == ("mix",)


@pytest.mark.parametrize("options, reason", [
    ("length = 3", "returned an array of shape (3,) for the 2 loops it drives (pan, tilt); it returns one "
                   "command per loop, shape (2,)"),
    ("poison_after = 5", "controller output is not finite (nan)"),
])
def test_a_bad_multi_loop_controller_diverges_alone_with_the_reason(mimo, options, reason):
    result = ecpid.run(mimo(options), controllers=["coupled", "pid"])
    bad = result.runs["coupled"]
    assert bad.diverged and reason in bad.reason
    assert not result.runs["pid"].diverged


@pytest.mark.parametrize("extra, key, message", [
    ('[controllers.m]\nkind = "lqr"\ndrives = ["pan", "yaw"]\nq = [1, 1]\nr = [1, 1]',
     "controllers.m.drives.1", "unknown loop 'yaw'"),
    ('[controllers.m]\nkind = "lqr"\ndrives = ["pan", "pan"]\nq = [1, 1]\nr = [1, 1]',
     "controllers.m.drives.1", "listed twice"),
    ('[controllers.m]\nkind = "lqr"\ndrives = ["pan"]\nq = [1]\nr = [1]',
     "controllers.m.rest", "'tilt' are not driven"),
    ('[controllers.m]\nkind = "lqr"\ndrives = ["pan"]\nq = [1]\nr = [1]\nrest = "pdi"',
     "controllers.m.rest", "unknown single-loop controller 'pdi'"),
    ('[controllers.m]\nkind = "lqr"\ndrives = ["pan", "tilt"]\nq = [1, 1]\nr = [1, 1]\nrest = "pid"',
     "controllers.m.rest", "every loop is driven"),
    ('[controllers.m]\nkind = "lqr"\ndrives = ["pan", "tilt"]\nobserve = ["pan_speed"]\nq = [1, 1, 1]\nr = [1, 1]',
     "controllers.m.observe.0", "the plant's signals: 'pan', 'pan_rate', 'tilt' or 'tilt_rate'"),
    ('[controllers.m]\nkind = "lqr"\nq = [1, 1]\nr = [1, 1]', "controllers.m", "drives several loops"),
    ('[controllers.m]\nkind = "pid"\ndrives = ["pan", "tilt"]', "controllers.m.drives", "single-loop controller"),
    ('[controllers.m]\nkind = "pid"\nobserve = ["pan_rate"]', "controllers.m.observe", "multi-loop"),
    ('[controllers.m]\nkind = "lqr"\ndrives = ["pan", "tilt"]\nq = [1]\nr = [1, 1]', "controllers.m",
     "q must have 2 entries"),
    ('[controllers.m]\nkind = "lqr"\ndrives = ["pan", "tilt"]\nq = [1, 1]\nr = [1, 1]\n'
     '[controllers.m.loops.pan]\nq = [2]', "controllers.m.loops", "per-loop options"),
])
def test_bad_multi_loop_entries_name_the_key(short_scenario, extra, key, message):
    with pytest.raises(ConfigError) as error:
        short_scenario(extra=extra)
    assert error.value.key == key and message in error.value.message


KP_AND_LINEAR = '''
import numpy as np


class Gains:
    """Options named like a loop's gains."""

    def __init__(self, *, dt, drives, observe=(), kp=20.0, kd=3.0):
        self.kp = kp

    def update(self, setpoints, measurements, observed):
        return self.kp * (setpoints - measurements)

    def reset(self):
        pass


class NeedsModel(Gains):
    """A linear model it cannot do without (no default)."""

    def __init__(self, dt, drives, observe, linear_model):
        super().__init__(dt=dt, drives=drives)
        self.states = np.asarray(linear_model.A).shape[0]
'''


def test_a_classs_own_kp_and_a_required_linear_model_are_taken(tmp_path, short_scenario):
    """kp was 'unknown option ... allowed: none', a required linear_model 'missing'."""
    (tmp_path / "kp_linear.py").write_text(KP_AND_LINEAR)
    s = short_scenario(extra='''
        [controllers.gains]
        kind = "kp_linear:Gains"
        drives = ["pan", "tilt"]
        kp = 30.0
        [controllers.model]
        kind = "kp_linear:NeedsModel"
        drives = ["pan", "tilt"]
        ''')
    result = ecpid.run(s, ["gains", "model"])
    gains, model = (result.runs[name].loops["pan"] for name in ("gains", "model"))
    k = int(np.flatnonzero(gains.error)[0])  # the first command on an error: kp times it
    assert gains.command[k] == pytest.approx(30.0 * gains.error[k])  # its kp, 30
    assert model.command[k] == pytest.approx(20.0 * model.error[k]) and model.error[k] != 0.0  # the default
