"""ecpid.sim.profiles: each time signal's values on a grid, where it steps, its unit."""

import math

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from ecpid.sim.profiles import SIGNAL_TYPES, Constant, Gaussian, Impulse, Piecewise, Signal, Sinusoid, Steps

T = np.arange(10) * 0.1  # a 1 s grid at 10 Hz
SIGNAL = TypeAdapter(Signal)


def test_a_constant_is_its_value_everywhere_and_a_degree_is_pi_over_180_rad():
    np.testing.assert_array_equal(Constant(type="constant", value=2.5).sample(T), np.full(10, 2.5))
    degrees = Constant(type="constant", value=90.0, unit="deg").sample(T)
    np.testing.assert_allclose(degrees, math.pi / 2, rtol=1e-15)
    assert SIGNAL.validate_python({"type": "constant", "value": 1.0}) == Constant(type="constant", value=1.0)


def test_steps_take_each_value_from_its_time_on():
    steps = Steps(type="steps", initial=-1.0, times=[0.3, 0.5], values=[2.0, 4.0])
    # At 0.3 s exactly the first step has happened.
    np.testing.assert_array_equal(steps.sample(T), [-1, -1, -1, 2, 2, 4, 4, 4, 4, 4])
    # A step at or after the end of the run is none of its changes.
    assert Steps(type="steps", times=[0.3, 1.0, 2.0], values=[1, 2, 3]).change_times(1.0) == [0.3]
    for times, values in (([0.1, 0.2], [1.0]), ([0.2, 0.2], [1.0, 2.0]), ([0.3, 0.1], [1.0, 2.0])):
        with pytest.raises(ValidationError):
            Steps(type="steps", times=times, values=values)


def test_equal_piecewise_segments_split_the_grids_duration():
    # Four segments of 1 s / 4 = 0.25 s each (the duration: the last sample plus one period).
    segments = Piecewise(type="piecewise", values=[1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(segments.sample(T), [1, 1, 1, 2, 2, 3, 3, 3, 4, 4])
    assert segments.change_times(1.0) == [0.25, 0.5, 0.75]
    two = Piecewise(type="piecewise", values=[1.0, 2.0])
    np.testing.assert_array_equal(two.sample([0.0, 0.25]), [1.0, 2.0])  # a 0.5 s grid of two samples
    np.testing.assert_array_equal(two.sample([0.0, 0.25, 0.5, 0.75]), [1, 1, 2, 2])
    # On a grid that starts later the duration is still its last sample plus one period.
    np.testing.assert_array_equal(segments.sample([0.5, 1.0, 1.5]), [2.0, 3.0, 4.0])
    # One sample has no period: the duration is taken as 1 s.
    np.testing.assert_array_equal(two.sample([0.6]), [2.0])
    np.testing.assert_array_equal(two.sample([0.4]), [1.0])


def test_piecewise_segments_with_starts_begin_at_their_start():
    segments = Piecewise(type="piecewise", values=[1.0, 2.0, 3.0], starts=[0.0, 0.3, 0.8])
    np.testing.assert_array_equal(segments.sample(T), [1, 1, 1, 2, 2, 2, 2, 2, 3, 3])
    np.testing.assert_array_equal(segments.sample([-0.5]), [1.0])  # before 0: the first value holds
    assert segments.change_times(1.0) == [0.3, 0.8]
    assert segments.change_times(0.8) == [0.3]  # a segment that starts at the end is no change
    for starts in ([0.0, 0.5], [0.1, 0.5, 0.9], [0.0, 0.5, 0.5]):
        with pytest.raises(ValidationError):
            Piecewise(type="piecewise", values=[1.0, 2.0, 3.0], starts=starts)


def test_a_sinusoid_is_offset_plus_amplitude_times_sin_of_omega_t_plus_phase():
    wave = Sinusoid(type="sinusoid", amplitude=0.5, omega=2.0, phase=0.3, offset=-1.0)
    np.testing.assert_allclose(wave.sample(T), -1.0 + 0.5 * np.sin(2.0 * T + 0.3), rtol=0, atol=1e-15)


def test_an_impulse_holds_its_magnitude_from_its_start_until_start_plus_width():
    # [0.25, 0.45) on a 20 Hz grid: 0.25, 0.30, ..., 0.40 (5 samples).
    t = np.arange(20) * 0.05
    pulse = Impulse(type="impulse", magnitude=3.0, start=0.25, width=0.2).sample(t)
    assert list(np.nonzero(pulse)[0]) == [5, 6, 7, 8] and set(pulse[pulse != 0]) == {3.0}
    exact = Impulse(type="impulse", magnitude=-2.0, start=0.5, width=0.25).sample([0.25, 0.5, 0.6, 0.75])
    np.testing.assert_array_equal(exact, [0.0, -2.0, -2.0, 0.0])  # start in, end out


def test_gaussian_noise_has_its_mean_and_standard_deviation_and_needs_a_generator():
    noise = Gaussian(type="gaussian", std=0.2, mean=1.5)
    values = noise.sample(np.arange(20000) * 0.01, np.random.default_rng(0))
    # 20,000 draws: the sample mean within 4 standard errors (0.2 / sqrt(n) = 0.0014) and the
    # sample std within 4 of its standard errors (0.2 / sqrt(2 n) = 0.001).
    assert abs(values.mean() - 1.5) < 4 * 0.2 / math.sqrt(20000)
    assert abs(values.std() - 0.2) < 4 * 0.2 / math.sqrt(2 * 20000)
    np.testing.assert_array_equal(values, 1.5 + 0.2 * np.random.default_rng(0).standard_normal(20000))
    with pytest.raises(ValueError, match="^a gaussian signal needs a random generator$"):
        noise.sample(T)


# One signal of each type; a new type must be added here (the test below checks the list).
EXAMPLES = {
    "constant": {"value": 1.0},
    "steps": {"times": [0.2], "values": [1.0]},
    "piecewise": {"values": [0.0, 1.0]},
    "sinusoid": {"amplitude": 1.0, "omega": 2.0},
    "impulse": {"magnitude": 1.0, "start": 0.1, "width": 0.2},
    "gaussian": {"std": 0.5},
}


def test_a_signal_is_random_exactly_when_its_values_depend_on_the_generator():
    """``random`` is what lets a run without random parts share one run over its seeds
    (``experiment.runner.random_parts``): a signal that draws and is not marked would give
    every seed the first seed's numbers."""
    assert sorted(EXAMPLES) == sorted(SIGNAL_TYPES)
    for kind, fields in EXAMPLES.items():
        signal = SIGNAL.validate_python({"type": kind, **fields})
        first, second = (signal.sample(T, np.random.default_rng(seed)) for seed in (0, 1))
        assert signal.random == (not np.array_equal(first, second)), kind
