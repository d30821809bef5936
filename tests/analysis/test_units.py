"""ecpid.analysis.units: the unit of each metric."""

from ecpid.analysis.metrics import METRICS
from ecpid.analysis.units import METRIC_UNITS, metric_unit


def test_every_metric_has_a_unit_from_the_signal_and_the_control():
    assert set(METRIC_UNITS) == set(METRICS)
    assert metric_unit("rise_time", "rad", "N m") == "s"
    assert metric_unit("rms_error", "m/s", "N") == "m/s"
    assert metric_unit("ise", "rad", "N m") == "rad^2 s"
    assert metric_unit("itae", "rad", "N m") == "rad s^2"
    assert metric_unit("control_rms", "rad", "N m") == "N m"
    assert metric_unit("overshoot_pct", "", "") == "%"
    assert metric_unit("rms_error", "", "N") == ""  # unknown stays unknown, never a bare "{y}"
    assert metric_unit("saturated_fraction", "rad", "N m") == ""
