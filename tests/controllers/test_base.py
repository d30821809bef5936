"""ecpid.controllers.base: the contracts' defaults and checks, and ``Each``, the bank of a
user's controllers called one by one."""

import math

import numpy as np
import pytest

from ecpid.controllers.base import Bank, Controller, Each, MultiLoopController


class Gain(Controller):
    signal_names = ("e", "u")

    def __init__(self, k=2.0, *, dt=0.01, fail_at=None):
        super().__init__(dt=dt)
        self.k, self.fail_at, self.calls, self.resets = k, fail_at, 0, 0

    def update(self, setpoint, measurement):
        self.calls += 1
        if self.calls == self.fail_at:
            raise ValueError("boom")
        e = setpoint - measurement
        self.signals[:] = (e, self.k * e)
        return self.k * e

    def reset(self):
        self.resets += 1


class Quiet(Gain):
    signal_names = ()

    def update(self, setpoint, measurement):
        return self.k * (setpoint - measurement)


class Pair(MultiLoopController):
    signal_names = ("sum",)

    def __init__(self, *, dt, drives, observe=(), width=None):
        super().__init__(dt=dt, drives=drives, observe=observe)
        self.width = width

    def update(self, setpoints, measurements, observed):
        e = setpoints - measurements
        self.signals[0] = e.sum() + observed.sum()
        return e[: self.width] * 10.0

    def reset(self):
        pass


def test_a_controller_starts_with_its_period_zero_signals_and_unbounded_actuators():
    c = Gain(dt=1)
    assert c.dt == 1.0 and isinstance(c.dt, float)
    np.testing.assert_array_equal(c.signals, [0.0, 0.0])
    assert c.actuator_limits == (-math.inf, math.inf)
    c.set_actuator_limits(-1, 2)
    assert c.actuator_limits == (-1.0, 2.0) and all(isinstance(v, float) for v in c.actuator_limits)
    for low, high in ((1.0, 1.0), (2.0, 1.0)):
        with pytest.raises(ValueError, match=rf"actuator limits: low \({low}\) must be below high \({high}\)"):
            c.set_actuator_limits(low, high)


def test_a_multi_loop_controller_keeps_its_loops_and_one_range_each():
    c = Pair(dt=0.02, drives=["pan", "tilt"], observe=["pan_rate"])
    assert (c.dt, c.drives, c.observe) == (0.02, ("pan", "tilt"), ("pan_rate",))
    np.testing.assert_array_equal(c.actuator_limits, [[-math.inf, math.inf]] * 2)
    np.testing.assert_array_equal(c.signals, [0.0])
    c.set_actuator_limits([(-1, 1), (0, 3)])
    np.testing.assert_array_equal(c.actuator_limits, [[-1.0, 1.0], [0.0, 3.0]])
    assert c.actuator_limits.dtype == float
    with pytest.raises(ValueError, match=r"each low must be below its high, got \[\[-1.0, 1.0\], \[3.0, 3.0\]\]"):
        c.set_actuator_limits([(-1, 1), (3, 3)])


def test_a_bank_has_one_row_of_signals_per_lane():
    class Two(Bank):
        signal_names = ("a", "b", "c")

        def update(self, setpoints, measurements, observed=None):
            return setpoints

        def reset(self):
            pass

    bank = Two(4.0)
    assert bank.n == 4 and isinstance(bank.n, int) and bank.signals.shape == (4, 3) and not bank.signals.any()


def test_each_calls_its_live_controllers_and_a_failure_is_its_lanes_alone():
    controllers = [Gain(1.0), Gain(2.0, fail_at=2), Gain(3.0)]
    bank = Each(controllers)
    assert bank.n == 3 and bank.signal_names == ("e", "u")
    sp, y = np.array([1.0, 1.0, 1.0]), np.array([0.5, 0.0, 0.25])
    np.testing.assert_array_equal(bank.update(sp, y), [0.5, 2.0, 2.25])
    np.testing.assert_array_equal(bank.signals, [[0.5, 0.5], [1.0, 2.0], [0.75, 2.25]])
    assert bank.errors == {}
    # Lane 1 raises on its second call: its command and signals are nan, the others go on.
    out = bank.update(sp, y + 0.25, live=np.array([True, True, False]))
    np.testing.assert_array_equal(out[:1], [0.25])
    assert math.isnan(out[1]) and np.isnan(bank.signals[1]).all()
    assert bank.errors == {1: "controller update raised ValueError: boom"}
    assert out[2] == 2.25 and controllers[2].calls == 1  # not live: not called, its last command kept
    # The errors are those of the last call only.
    bank.update(sp, y, live=np.array([True, False, True]))
    assert bank.errors == {} and controllers[1].calls == 2 and controllers[2].calls == 2
    bank.reset()
    assert [c.resets for c in controllers] == [1, 1, 1] and not bank.signals.any()


def test_each_copies_no_signals_of_controllers_without_any():
    bank = Each([Quiet(), Quiet()])
    assert bank.signals.shape == (2, 0)
    np.testing.assert_array_equal(bank.update(np.array([1.0, 2.0]), np.zeros(2)), [2.0, 4.0])


def test_each_multi_loop_passes_each_lanes_rows_and_checks_the_commands_it_gets():
    bank = Each([Pair(dt=0.01, drives=("a", "b")), Pair(dt=0.01, drives=("a", "b"), width=1)], multi=True)
    assert bank.commands.shape == (2, 2)
    sp, y, obs = np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[0.0, 1.0], [1.0, 1.0]]), np.array([[0.5], [0.25]])
    out = bank.update(sp, y, obs)
    np.testing.assert_array_equal(out[0], [10.0, 10.0])
    np.testing.assert_array_equal(bank.signals[0], [2.5])
    assert np.isnan(out[1]).all() and np.isnan(bank.signals[1]).all()
    assert bank.errors == {1: "controller update raised ValueError: returned an array of shape (1,) for the 2 "
                              "loops it drives (a, b); it returns one command per loop, shape (2,)"}


def test_each_refuses_signals_of_another_length_than_their_names():
    """A user's one value for two signal_names was broadcast into both columns unsaid."""

    class Short:
        signal_names = ("p", "i")

        def __init__(self, width):
            self.signals = np.arange(1.0, width + 1.0)

        def update(self, setpoint, measurement):
            return 1.0

        def reset(self):
            pass

    bank = Each([Short(2), Short(1), Short(3)])
    out = bank.update(np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(bank.signals[0], [1.0, 2.0])
    assert out[0] == 1.0 and np.isnan(out[1:]).all() and np.isnan(bank.signals[1:]).all()
    said = "controller update raised ValueError: its signals hold {} values for its 2 signal_names (p, i)"
    assert bank.errors == {1: said.format(1), 2: said.format(3)}
