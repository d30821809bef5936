"""Entity paths of a recording: one tree, read top down (loops, internals, scene, text).

::

    /loops/<loop>                                   the setpoint, drawn over every controller
    /loops/<loop>/<controller>/{setpoint,measured,error,command,applied,diverged}
    /internals/<loop>/<controller>/<signal>
    /scene/world/...                                ground and target, shared by all controllers
    /scene/follow                                   the followed car's position (3D view origin)
    /scene/<controller>/{bodies,cameras,...}
    /events                                         TextLog: divergences, values left out
    /results                                        TextDocument: the results table (markdown)
"""

from __future__ import annotations

import mujoco
import rerun as rr

SCENE_ROOT = "/scene"
TIMELINE = "sim_time"  # simulated time, s: the recording's one timeline
WORLD = f"{SCENE_ROOT}/world"    # what every controller's scene shares: ground, target
FOLLOW = f"{SCENE_ROOT}/follow"  # translation-only frame on the followed car
EVENTS = "/events"
RESULTS = "/results"
#: Controller names that would collide with the shared scene entities.
RESERVED_NAMES = ("world", "follow")


def setpoint_entity(loop: str) -> str:
    """Entity path of the setpoint shown in a loop's tracking plot."""
    return f"/loops/{loop}"


def loop_entity(loop: str, controller: str, series: str) -> str:
    """Entity path of one loop series of one controller."""
    return f"/loops/{loop}/{controller}/{series}"


def internal_entity(loop: str, controller: str, signal: str) -> str:
    """Entity path of one internal controller signal."""
    return f"/internals/{loop}/{controller}/{signal}"


def entity_part(name: str, fallback: str) -> str:
    """``name`` as one escaped entity-path part, or ``fallback`` for an unnamed element."""
    return rr.escape_entity_path_part(name) if name else fallback


def scene_entity(controller: str, *parts: str) -> str:
    """Entity path under one controller's scene, e.g. ``scene_entity("pid", "bodies", "chassis")``."""
    return "/".join([SCENE_ROOT, rr.escape_entity_path_part(controller), *parts])


def body_entity(model: mujoco.MjModel, controller: str, body: int) -> str:
    """Entity of body ``body`` (id) in ``controller``'s scene."""
    return scene_entity(controller, "bodies", entity_part(model.body(body).name, f"body{body}"))


def camera_entity(model: mujoco.MjModel, controller: str, camera: int) -> str:
    """Entity (``Pinhole``) of camera ``camera`` (id); its image is ``<entity>/image``."""
    return scene_entity(controller, "cameras", entity_part(model.camera(camera).name, f"camera{camera}"))
