"""The default Rerun layout of a recording.

Left: the 3D scene (following the car where the model has one) above the head-camera
images (one small view per controller, a crosshair at the centre) and a tab with the
results table and the event log. Right: one panel per loop with tabs for tracking
(the setpoint in black over each controller's measurement), error, control (command
lines, applied points where it differs) and, where a controller adapts them, gains.
Titles carry units; a controller has one colour everywhere (``scene.controller_colors``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import rerun.blueprint as rrb

from ecpid.recording.paths import (EVENTS, FOLLOW, RESULTS, SCENE_ROOT, TIMELINE, internal_entity, loop_entity,
                                   setpoint_entity)

#: Internal signals shown in the gains panel, in this order, where a controller has them.
GAIN_SIGNALS = ("kp", "ki", "kd", "rho_p", "rho_i", "rho_d")


class PlotLook(NamedTuple):
    """How one plot is shown: its y range (None: autoscale) and legend corner."""

    y_range: tuple[float, float] | None
    corner: str


def _paren(unit: str) -> str:
    return f"({unit})" if " " in unit or "/" in unit else unit


def gain_unit(signal: str, y: str, u: str) -> str:
    """Unit of gain ``signal`` (kp, ki, kd) on a loop measuring in ``y`` controlling in ``u``;
    "" for the others or where a unit is unknown."""
    if not (y and u) or signal not in ("kp", "ki", "kd"):
        return ""
    if y.endswith("/s"):  # a rate: one second cancels
        base = _paren(y[:-2])
        return {"kp": f"{u} s/{base}", "ki": f"{u}/{base}", "kd": f"{u} s^2/{base}"}[signal]
    return {"kp": f"{u}/{_paren(y)}", "ki": f"{u}/({y} s)", "kd": f"{u} s/{_paren(y)}"}[signal]


def _titled(name: str, unit: str) -> str:
    return f"{name} ({unit})" if unit else name


def _series_view(name: str, paths: list[str], look: PlotLook | None, *, legend: bool = True) -> rrb.TimeSeriesView:
    axis = rrb.ScalarAxis(range=look.y_range) if look is not None and look.y_range is not None else None
    corner = look.corner if look is not None else "RightBottom"
    return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ {p}" for p in paths], axis_y=axis,
                              plot_legend=rrb.PlotLegend(corner=corner, visible=legend))


def loop_panel(loop: str, controllers: Sequence[str], *, units: tuple[str, str],
               internals: Mapping[str, Sequence[str]], plots: Mapping[tuple[str, str], PlotLook]) -> rrb.Tabs:
    """Tracking, error, control and gains of one loop, every controller overlaid."""
    y, u = units
    tabs = [
        _series_view(_titled(f"{loop}: tracking", y),
                     [setpoint_entity(loop)] + [loop_entity(loop, c, s) for c in controllers
                                                for s in ("measured", "diverged")],
                     plots.get((loop, "tracking"))),
        _series_view(_titled(f"{loop}: error", y), [loop_entity(loop, c, "error") for c in controllers],
                     plots.get((loop, "error"))),
        _series_view(_titled(f"{loop}: control", u),
                     [loop_entity(loop, c, s) for c in controllers for s in ("command", "applied")],
                     plots.get((loop, "control"))),
    ]
    gains = []
    for signal in GAIN_SIGNALS:
        paths = [internal_entity(loop, c, signal) for c in controllers if signal in internals.get(c, ())]
        if paths:  # small multiples: no legend (hover names the series), short titles
            gains.append(_series_view(_titled(signal, gain_unit(signal, y, u)), paths,
                                      plots.get((loop, signal)), legend=False))
    if gains:
        tabs.append(rrb.Grid(*gains, grid_columns=3, name=f"{loop}: gains"))
    return rrb.Tabs(*tabs, name=loop)


def default_blueprint(
    loops: Sequence[str],
    controllers: Sequence[str],
    *,
    internals: Mapping[str, Mapping[str, Sequence[str]]],
    units: Mapping[str, tuple[str, str]],
    camera_entities: Mapping[str, str] | None = None,
    eye: rrb.EyeControls3D | None = None,
    follow: bool = False,
    plots: Mapping[tuple[str, str], PlotLook] | None = None,
    notes: Mapping[str, str] | None = None,
) -> rrb.Blueprint:
    """The layout for ``loops`` and ``controllers``.

    ``internals[loop][controller]`` lists a controller's internal signals, ``units[loop]``
    is ``(signal unit, control unit)``; ``camera_entities`` maps a controller to its
    camera's Pinhole entity; ``eye`` sets the 3D eye, in the frame of the followed car
    with ``follow``; ``plots[(loop, plot)]`` (plot: tracking, error, control or a gain)
    fixes a plot's range and legend corner; ``notes[controller]`` is added to its titles.
    """
    if not controllers:
        raise ValueError("controllers must name at least one controller")
    plots, notes = plots or {}, notes or {}
    scene = rrb.Spatial3DView(name="3D scene" + (" (following the car)" if follow else ""),
                              origin=FOLLOW if follow else SCENE_ROOT, contents=f"{SCENE_ROOT}/**",
                              eye_controls=eye)
    left: list = [scene]
    if camera_entities:
        left.append(rrb.Grid(*[rrb.Spatial2DView(name=f"{c}{notes.get(c, '')}", origin=entity)
                               for c, entity in camera_entities.items()],
                             grid_columns=min(3, len(camera_entities)), name="head camera"))
    left.append(rrb.Tabs(rrb.TextDocumentView(name="results", origin=RESULTS),
                         rrb.TextLogView(name="events", origin=EVENTS), name="results and events"))
    right = [loop_panel(loop, controllers, units=units.get(loop, ("", "")),
                        internals={c: internals.get(loop, {}).get(c, ()) for c in controllers}, plots=plots)
             for loop in loops]
    shares = [5, 4, 3] if camera_entities else [3, 2]
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*left, row_shares=shares), rrb.Vertical(*right), column_shares=[2, 3]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )
