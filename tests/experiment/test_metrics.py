"""ecpid.experiment.metrics: a run's metrics per setpoint segment, summarised per loop."""

import pytest

from ecpid.analysis.metrics import STEP_METRICS, TRACKING_METRICS, step_info, tracking_metrics
from ecpid.experiment.metrics import compute_metrics, segment_bounds
from ecpid.experiment.runner import run_scenario


def test_segment_bounds_follow_the_setpoints_steps(short_scenario):
    s = short_scenario()  # pan: 0 then 0.4 from 0.1 s; tilt: constant; 1 s at 100 Hz
    assert segment_bounds(s, "pan") == [(0, 10), (10, 100)]
    assert segment_bounds(s, "tilt") == [(0, 100)]
    late = short_scenario(overrides=["loops.pan.setpoint.times=[0.5, 2.0]", "loops.pan.setpoint.values=[0.4, 0.1]"])
    assert segment_bounds(late, "pan") == [(0, 50), (50, 100)]  # a step after the end is not one
    sine = short_scenario(overrides=['loops.tilt.setpoint={ type = "sinusoid", amplitude = 0.1, omega = 1.0 }'])
    assert segment_bounds(sine, "tilt") is None


def test_loop_metrics_are_the_worst_segments_and_the_tracking_of_the_whole_run(short_scenario):
    s = short_scenario(duration=3.0)
    run = run_scenario(s, ["pid"]).runs["pid"]
    t = run.time[:run.steps_done]
    for loop in ("pan", "tilt"):
        trace = run.trimmed(loop)
        metrics = run.metrics[loop]
        assert set(metrics) == set(STEP_METRICS) | set(TRACKING_METRICS)
        tracking = tracking_metrics(t, trace.error, trace.applied, u_limits=trace.limits)
        for name in TRACKING_METRICS:
            assert metrics[name] == pytest.approx(tracking[name], rel=1e-15, nan_ok=True)
    # pan: the first segment (0 -> 0 at rest) does not step; the second is judged from
    # where the head was at 0.1 s to 0.4 rad.
    (segment,) = run.segments["pan"]
    y = run.loops["pan"].measured[10:300]
    assert (segment["start"], segment["target"]) == (pytest.approx(0.1), 0.4)
    info = step_info(t[10:300], y, y0=float(y[0]), yfinal=0.4)
    for name in STEP_METRICS:
        assert run.metrics["pan"][name] == pytest.approx(info[name], rel=1e-15, nan_ok=True)
        assert segment[name] == pytest.approx(info[name], rel=1e-15, nan_ok=True)
    # tilt starts at 0 with a constant setpoint 0.2: one segment, a step from 0.
    (segment,) = run.segments["tilt"]
    assert (segment["start"], segment["y0"], segment["target"]) == (0.0, 0.0, 0.2)


def test_a_diverged_run_has_no_metrics(short_scenario):
    s = short_scenario(extra="[controllers.pid.loops.pan]\nkd = 1e308\n")
    run = run_scenario(s, ["pid"]).runs["pid"]
    assert run.diverged
    for loop in s.loops:
        assert all(value is None for value in run.metrics[loop].values()) and run.segments[loop] == []
    run.metrics.clear()
    run.diverged = False
    run.steps_done = 1  # one sample: nothing to integrate
    compute_metrics(s, run)
    for loop in s.loops:
        assert all(value is None for value in run.metrics[loop].values()) and run.segments[loop] == []


def test_after_step_sampling_reads_the_measurement_one_step_later(short_scenario):
    s = short_scenario(duration=2.0, overrides=['metrics.error_sampling="after_step"'])
    run = run_scenario(s, ["pid"]).runs["pid"]
    default = run_scenario(short_scenario(duration=2.0), ["pid"]).runs["pid"]
    t = run.time[:run.steps_done]
    for loop in ("pan", "tilt"):
        trace = run.trimmed(loop)
        error = trace.setpoint[:-1] - trace.measured[1:]
        expected = tracking_metrics(t[:-1], error)
        for name in ("rms_error", "iae", "ise", "itae", "max_abs_error"):
            assert run.metrics[loop][name] == pytest.approx(expected[name], rel=1e-15)
        # The simulation, the step metrics and the control metrics are the same.
        assert (trace.measured == default.trimmed(loop).measured).all()
        for name in (*STEP_METRICS, "control_rms", "control_tv", "saturated_fraction"):
            assert run.metrics[loop][name] == pytest.approx(default.metrics[loop][name], nan_ok=True, rel=0)
    assert run.metrics["pan"]["rms_error"] != default.metrics["pan"]["rms_error"]


@pytest.mark.slow
def test_after_step_sampling_gives_the_authors_pan_tilt_figures():
    from ecpid.analysis.metrics import combined_rms
    from ecpid.sim.scenario import load_scenario

    s = load_scenario("pan_tilt_disturbed", ["plant=\"ideal\"", "metrics.error_sampling=\"after_step\""])
    m = run_scenario(s, ["pid", "ecpidunn_ref"]).metrics
    rms = {c: combined_rms(m[c]["pan"]["rms_error"], m[c]["tilt"]["rms_error"]) for c in m}
    # The authors report 0.0233 (PID) and 0.0022 (EC-PIDUNN), two significant digits;
    # measured 0.023186 and 0.0021725: within 1 % of 0.0233, and 0.00217 rounds to 0.0022.
    assert rms["pid"] == pytest.approx(0.0233, rel=0.01)
    assert round(rms["ecpidunn_ref"], 4) == 0.0022
    assert rms["ecpidunn_ref"] == pytest.approx(0.0022, rel=0.015)
