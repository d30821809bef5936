"""ecpid.analysis.summary: per controller and loop, median and 5-95 % range, divergences."""

import numpy as np
import pytest

from ecpid.analysis.summary import SUMMARY_METRICS, SUMMARY_RANGE, format_summary, summarize


def _row(controller, rms, *, diverged=False, error=None, overshoot=1.0):
    return {"seed": 0, "controller": controller, "pan.overshoot_pct": overshoot, "pan.settling_time": 0.5,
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


def test_format_summary_prints_median_and_range_then_divergences():
    rows = [_row("pid", v) for v in (0.1, 0.2, 0.3)] + [_row("pid", None, diverged=True)]
    text = format_summary(summarize(rows))
    header, rule, pid, blank, status_header, _, status = text.splitlines()
    assert "rms_error median [5%, 95%]" in header and set(rule) <= {"-", " "} and blank == ""
    assert pid.split()[:2] == ["pid", "pan"] and "0.2 [0.11, 0.29] n=3" in pid  # 3 of 4 runs have it
    assert status_header.split() == ["controller", "runs", "diverged", "failed"]
    assert status.split() == ["pid", "4", "0.25", "(1)", "0"]
