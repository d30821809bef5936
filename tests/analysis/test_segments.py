"""ecpid.analysis.segments: step metrics per setpoint segment, a loop's worst, the error
after the plant step."""

import math

import numpy as np
import pytest

from ecpid.analysis.metrics import STEP_METRICS, step_info
from ecpid.analysis.segments import WORST_OF, after_step_error, step_segments, worst_segment_metrics

T = np.arange(12) * 0.1


def _segment(**values):
    """A segment record with every step metric (the given ones, the rest 1.0)."""
    return {**dict.fromkeys(STEP_METRICS, 1.0), **values}


def test_each_stepping_segment_is_measured_from_its_own_start_to_its_target():
    # Three segments: 0 -> 1 over samples 0-5 (it overshoots), 1 -> 0.5 over 6-11.
    y = np.array([0.0, 0.5, 1.1, 1.0, 1.0, 1.0, 1.0, 0.8, 0.45, 0.5, 0.5, 0.5])
    sp = np.array([1.0] * 6 + [0.5] * 6)
    first, second = step_segments(T, y, sp, [(0, 6), (6, 12)])
    assert (first["start"], first["end"], first["y0"], first["target"]) == (0.0, pytest.approx(0.5), 0.0, 1.0)
    assert (second["start"], second["end"], second["y0"], second["target"]) == (
        pytest.approx(0.6), pytest.approx(1.1), 1.0, 0.5)
    assert first["overshoot_pct"] == pytest.approx(10.0)
    assert second["overshoot_pct"] == pytest.approx(10.0)  # 0.45 is 10 % of the 0.5 step past 0.5
    expected = step_info(T[6:12], y[6:12], y0=1.0, yfinal=0.5)
    assert {k: second[k] for k in STEP_METRICS} == pytest.approx(expected, nan_ok=True)


def test_a_segment_of_one_sample_is_skipped_and_the_ones_after_it_are_measured():
    y = np.linspace(0.0, 1.0, 12)
    sp = np.ones(12)
    # (4, 5) holds one sample (no step_info: it needs two); (5, 7) holds two and is measured;
    # bounds past the end are cut to the arrays.
    segments = step_segments(T, y, sp, [(4, 5), (5, 7), (7, 30)])
    assert [(s["start"], s["end"]) for s in segments] == [(pytest.approx(0.5), pytest.approx(0.6)),
                                                         (pytest.approx(0.7), pytest.approx(1.1))]


def test_a_segment_whose_target_is_its_first_measurement_is_no_step():
    y = np.array([1.0, 0.9, 1.0, 1.0])
    t = T[:4]
    assert step_segments(t, y, np.ones(4), [(0, 4)]) == []  # y[0] is the target, y[1] is not
    # It steps if y[0] is not the target, even where y[1] is.
    assert len(step_segments(t, np.array([0.9, 1.0, 1.0, 1.0]), np.ones(4), [(0, 4)])) == 1
    # The tolerance: 1e-9 of the target's size (at least 1e-9), inclusive.
    size = np.array([0.0, 0.0])
    assert step_segments(t[:2], size + 1e-9, size, [(0, 2)]) == []        # |0 - 1e-9| <= 1e-9
    assert len(step_segments(t[:2], size + 1.5e-9, size, [(0, 2)])) == 1  # 1.5e-9 > 1e-9
    big = np.array([1000.0, 1000.0])
    assert step_segments(t[:2], big - 1e-7, big, [(0, 2)]) == []          # 1e-7 <= 1e-9 * 1000
    assert len(step_segments(t[:2], big - 1e-5, big, [(0, 2)])) == 1


def test_a_loops_metrics_are_its_worst_segments_and_its_last_segments_peak_and_error():
    # The worst segment comes first: a loop reporting its last segment would read 5 %, 0.2 s.
    worst = _segment(rise_time=0.9, settling_time=2.0, overshoot_pct=30.0, undershoot_pct=4.0,
                     peak=1.3, peak_time=0.5, steady_state_error=0.01)
    last = _segment(rise_time=0.2, settling_time=0.5, overshoot_pct=5.0, undershoot_pct=1.0,
                    peak=0.55, peak_time=0.1, steady_state_error=-0.002)
    values = worst_segment_metrics([worst, last])
    assert values == {"rise_time": 0.9, "settling_time": 2.0, "overshoot_pct": 30.0, "undershoot_pct": 4.0,
                      "peak": 0.55, "peak_time": 0.1, "steady_state_error": -0.002}
    # The worst whatever the order; a segment that never settled makes the loop's NaN.
    assert worst_segment_metrics([last, worst])["overshoot_pct"] == 30.0
    unsettled = worst_segment_metrics([last, _segment(settling_time=math.nan)])  # max() alone says 0.5
    assert math.isnan(unsettled["settling_time"]) and unsettled["rise_time"] == 1.0
    assert worst_segment_metrics([]) == dict.fromkeys(STEP_METRICS)
    assert set(WORST_OF) == {"rise_time", "settling_time", "overshoot_pct", "undershoot_pct"}


def test_the_error_after_the_step_pairs_each_setpoint_with_the_next_measurement_and_wraps_angles():
    setpoint = np.array([3.1, 3.1, 0.5, -3.0, 0.0])
    measured = np.array([9.0, -3.1, 3.0, 0.5, 0.0 + math.pi])
    plain = after_step_error(setpoint, measured, angle=False)
    np.testing.assert_allclose(plain, [3.1 + 3.1, 3.1 - 3.0, 0.5 - 0.5, -3.0 - math.pi], rtol=0, atol=1e-15)
    wrapped = after_step_error(setpoint, measured, angle=True)
    # 6.2 rad is -0.083 rad the short way round; -3 - pi wraps to pi - 3; (-pi, pi].
    np.testing.assert_allclose(wrapped, [6.2 - 2 * math.pi, 0.1, 0.0, math.pi - 3.0], rtol=0, atol=1e-14)
    edge = after_step_error(np.array([0.0, 0.0]), np.array([0.0, math.pi]), angle=True)
    assert edge[0] == pytest.approx(math.pi, abs=1e-15)  # -pi is reported as +pi
