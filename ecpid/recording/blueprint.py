"""The default Rerun layout of a recording.

Left: the 3D scene (every controller's, overlaid; the blueprint panel toggles them)
above the camera images (one tab per controller). Right: one panel per loop, with
tabs for tracking (setpoint and each controller's measurement), error and control
(command and applied), then EC-PIDUNN's gains and rho per loop. A controller has one
colour everywhere (``scene.controller_colors``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import rerun.blueprint as rrb

from ecpid.recording.paths import SCENE_ROOT, internal_entity, loop_entity

#: Internal signals shown in the gains panel, in this order, where a controller has them.
GAIN_SIGNALS = ("kp", "ki", "kd", "rho_p", "rho_i", "rho_d")


def _series_view(name: str, paths: list[str]) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ {p}" for p in paths])


def loop_panel(loop: str, controllers: Sequence[str]) -> rrb.Tabs:
    """Tracking, error and control of one loop, every controller overlaid."""
    return rrb.Tabs(
        _series_view(f"{loop}: tracking", [loop_entity(loop, controllers[0], "setpoint")]
                     + [loop_entity(loop, c, "measured") for c in controllers]),
        _series_view(f"{loop}: error", [loop_entity(loop, c, "error") for c in controllers]),
        _series_view(f"{loop}: control", [loop_entity(loop, c, s) for c in controllers
                                          for s in ("command", "applied")]),
        name=loop,
    )


def gains_panel(internals: Mapping[str, Mapping[str, Sequence[str]]]) -> rrb.Tabs | None:
    """One tab per loop, one plot per gain or rho; None when no controller adapts gains."""
    tabs = []
    for loop, by_controller in internals.items():
        views = []
        for signal in GAIN_SIGNALS:
            paths = [internal_entity(loop, c, signal) for c, names in by_controller.items() if signal in names]
            if paths:
                views.append(_series_view(f"{loop}: {signal}", paths))
        if views:
            tabs.append(rrb.Grid(*views, grid_columns=3, name=f"{loop} gains"))
    return rrb.Tabs(*tabs, name="EC-PIDUNN gains and rho") if tabs else None


def default_blueprint(
    loops: Sequence[str],
    controllers: Sequence[str],
    *,
    internals: Mapping[str, Mapping[str, Sequence[str]]],
    camera_entities: Mapping[str, str] | None = None,
    eye: rrb.EyeControls3D | None = None,
) -> rrb.Blueprint:
    """The layout for ``loops`` and ``controllers``.

    ``internals[loop][controller]`` lists that controller's internal signal names;
    ``camera_entities`` maps a tab title to a camera's Pinhole entity; ``eye`` sets
    the 3D view's initial eye.
    """
    if not controllers:
        raise ValueError("controllers must name at least one controller")
    scene = rrb.Spatial3DView(name="3D scene", origin=SCENE_ROOT, eye_controls=eye)
    left = [scene]
    if camera_entities:
        left.append(rrb.Tabs(*[rrb.Spatial2DView(name=title, origin=entity)
                               for title, entity in camera_entities.items()], name="camera"))
    right: list = [loop_panel(loop, controllers) for loop in loops]
    gains = gains_panel(internals)
    if gains is not None:
        right.append(gains)
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*left, row_shares=[3, 2][:len(left)]), rrb.Vertical(*right),
                       column_shares=[3, 2]),
        rrb.SelectionPanel(expanded=False),
        rrb.TimePanel(expanded=True),
    )
