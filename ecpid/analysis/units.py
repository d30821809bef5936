"""Units of the metrics, from the unit of the measured signal and of the control.

This module imports nothing of ecpid, so every output (tables, recordings) can use it.
"""

from __future__ import annotations

#: Unit of each metric; ``{y}`` stands for the signal's unit, ``{u}`` for the control's.
METRIC_UNITS: dict[str, str] = {
    "rise_time": "s", "settling_time": "s", "overshoot_pct": "%", "undershoot_pct": "%",
    "peak": "{y}", "peak_time": "s", "steady_state_error": "{y}",
    "rms_error": "{y}", "iae": "{y} s", "ise": "{y}^2 s", "itae": "{y} s^2", "max_abs_error": "{y}",
    "control_rms": "{u}", "control_tv": "{u}", "saturated_fraction": "",
}


def metric_unit(metric: str, signal_unit: str, control_unit: str) -> str:
    """The unit of ``metric`` for a loop measuring in ``signal_unit`` and controlling in
    ``control_unit`` ("" where dimensionless or unknown)."""
    unit = METRIC_UNITS.get(metric, "")
    if ("{y}" in unit and not signal_unit) or ("{u}" in unit and not control_unit):
        return ""
    return unit.format(y=signal_unit, u=control_unit)
