"""ecpid.recording.series: what the plots leave out, their ranges and legend corners."""

import math
import weakref

import numpy as np
import pytest

from ecpid.recording.series import ABSURD_FACTOR, PlotData, absurd_bound, differs, plotted_length


def test_a_series_is_plotted_up_to_its_first_non_finite_or_absurd_sample():
    bound = absurd_bound((-20.0, 20.0))
    assert bound == ABSURD_FACTOR * 20.0
    assert absurd_bound((-math.inf, math.inf)) == math.inf
    assert plotted_length(np.array([0.0, 1.0, 2.0]), bound) == 3
    assert plotted_length(np.array([0.0, 3e7, 1.0]), bound) == 1  # nothing after it: no bridged hole
    assert plotted_length(np.array([0.0, 1.0, np.nan]), bound) == 2
    assert plotted_length(np.array([-np.inf]), math.inf) == 0


def test_range_comes_from_controllers_that_did_not_diverge():
    plot = PlotData()
    t = np.linspace(0.0, 1.0, 101)
    plot.add(t, np.sin(2 * np.pi * t), diverged=False)
    plot.add(t[:10], 1e7 * t[:10], diverged=True)
    low, high = plot.axis_range()
    assert (low, high) == pytest.approx((-1.1, 1.1), rel=1e-3)  # 5 % of the span each side
    only_diverged = PlotData()
    only_diverged.add(t, 3 * t, diverged=True)
    assert only_diverged.axis_range() == pytest.approx((-0.15, 3.15))
    assert PlotData().axis_range() is None


def test_legend_goes_to_the_emptiest_corner():
    t = np.linspace(0.0, 10.0, 1001)
    step = PlotData()  # a step up at 1 s: the top right is full, the bottom right empty
    step.add(t, (t > 1.0).astype(float), diverged=False)
    assert step.legend_corner() == "RightBottom"
    fall = PlotData()  # a step down at 1 s: only the top right is empty
    fall.add(t, (t < 1.0).astype(float), diverged=False)
    assert fall.legend_corner() == "RightTop"


def test_applied_differs_only_beyond_rounding():
    command = np.array([0.0, 5.0, 25.0, 1.0])
    applied = np.array([0.0, 5.0 + 1e-12, 20.0, 1.5])
    np.testing.assert_array_equal(differs(applied, command, (-20.0, 20.0)), [False, False, True, True])


def test_a_plot_keeps_its_thinned_samples_not_the_series():
    t = np.linspace(0.0, 100.0, 100_001)
    values = np.sin(t)  # its own buffer, as the copy of an internal signal the recorder sends
    kept = weakref.ref(values)
    plot = PlotData()
    plot.add(t[:50_000], values[:50_000], diverged=False)  # a view of it, as a series cut short is added
    del values
    assert kept() is None  # a view among the samples would keep 0.8 MB alive
    assert plot.legend_corner() in ("RightBottom", "RightTop", "LeftTop", "LeftBottom")
