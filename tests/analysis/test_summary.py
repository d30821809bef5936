"""ecpid.analysis.summary: per grid point, controller and loop, median and 5-95 % range,
divergences; the printed summary with units and explained symbols."""

import numpy as np
import pytest

from ecpid.analysis.summary import SUMMARY_METRICS, SUMMARY_RANGE, format_summary, summarize, summarize_points


def _row(controller, rms, *, diverged=False, error=None, overshoot=1.0, kp=2.0, settling=0.5):
    return {"kp": kp, "seed": 0, "controller": controller, "pan.overshoot_pct": overshoot, "pan.settling_time": settling,
            "pan.rms_error": rms, "diverged": diverged, "diverged_at": None, "reason": None,
            "error": error, "hash": "0" * 16}


def test_summary_statistics_over_the_finite_values():
    values = [0.1, 0.4, 0.2, 0.3, 0.9]
    rows = [_row("pid", v) for v in values] + [
        _row("pid", None, diverged=True),                                   # diverged: no metrics
        _row("pid", None, error="RuntimeError: boom", overshoot=None),      # failed
        _row("ecpidunn", float("nan"))]
    summary = summarize(rows)
    assert list(summary) == ["pid", "ecpidunn"]
    pid = summary["pid"]
    assert (pid["runs"], pid["failed"], pid["diverged"]) == (7, 1, 1)
    assert pid["diverged_fraction"] == pytest.approx(1 / 6)  # of the runs without an error
    rms = pid["loops"]["pan"]["rms_error"]
    p5, median, p95 = np.percentile(values, [SUMMARY_RANGE[0], 50.0, SUMMARY_RANGE[1]])
    assert rms == {"n": 5, "median": median, "p5": p5, "p95": p95}
    assert pid["loops"]["pan"]["overshoot_pct"]["n"] == 6
    assert set(pid["loops"]["pan"]) == set(SUMMARY_METRICS)
    assert summary["ecpidunn"]["loops"]["pan"]["rms_error"] == {"n": 0, "median": None, "p5": None, "p95": None}
    assert summarize([]) == {}
    only_failed = summarize([_row("pid", None, error="x")])["pid"]
    assert only_failed["diverged_fraction"] is None and only_failed["failed"] == 1


def test_each_grid_point_is_summarised_on_its_own():
    # kp = 2 gives 34 % overshoot, kp = 5 gives 12.4 %: two medians, never one of both.
    rows = [_row("pid", 0.1, overshoot=34.0, kp=2.0), _row("pid", 0.2, overshoot=34.0, kp=2.0),
            _row("pid", 0.3, overshoot=12.4, kp=5.0), _row("pid", 0.4, overshoot=12.4, kp=5.0)]
    points = summarize_points(rows, ["kp"])
    assert [(p["point"], p["controller"], p["runs"]) for p in points] == [({"kp": 2.0}, "pid", 2),
                                                                          ({"kp": 5.0}, "pid", 2)]
    assert [p["loops"]["pan"]["overshoot_pct"]["median"] for p in points] == [34.0, 12.4]
    assert summarize_points(rows) == [{"point": {}, "controller": "pid", **summarize(rows)["pid"]}]


def test_format_summary_prints_median_and_range_with_units_and_explains_its_cells():
    gone = dict(diverged=True, overshoot=None, settling=None)  # a diverged run has no metrics
    rows = [_row("pid", v) for v in (0.1, 0.2, 0.3)] + [_row("pid", None, **gone)]
    rows[0]["pan.settling_time"] = None  # one of the three never settled
    rows += [_row("ecpidunn", None, **gone)]
    text = format_summary(summarize_points(rows, ["kp"]), units={"pan": "rad"})
    header, rule, pid, ecpidunn, *notes = text.splitlines()
    assert header.split()[:4] == ["kp", "controller", "loop", "diverged"]
    assert "overshoot_pct (%) median [5%, 95%]" in header and "rms_error (rad) median [5%, 95%]" in header
    assert "settling_time (s) median [5%, 95%]" in header and set(rule) <= {"-", " "}
    assert pid.split()[:6] == ["2.0", "pid", "pan", "1", "of", "4"]
    assert "0.2 [0.11, 0.29]" in pid and "0.5 [0.5, 0.5] (2 of 3)" in pid  # 3 did not diverge, 2 settled
    assert ecpidunn.split()[3:] == ["1", "of", "1", "div", "div", "div"]
    assert notes[0].startswith("diverged: runs that diverged of the runs that finished")
    assert notes[1].startswith("(k of n): only k of the n runs that did not diverge have the value")
    assert notes[2].startswith("div: the controller diverged")
    stepless = format_summary(summarize_points(rows[:3], ["kp"]), stepped=[]).splitlines()
    assert stepless[2].split()[6:] == ["n/a", "n/a", "0.2", "[0.11,", "0.29]"]
    assert stepless[-1] == "n/a: no setpoint step in this loop, so step metrics do not apply"
