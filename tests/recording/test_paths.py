"""ecpid.recording.paths: the entity tree of a recording."""

from ecpid.plants.registry import build_model
from ecpid.recording.paths import (SCENE_ROOT, body_entity, camera_entity, entity_part, internal_entity,
                                   loop_entity, scene_entity)


def test_series_are_grouped_by_loop_then_controller():
    assert loop_entity("pan", "pid", "measured") == "/loops/pan/pid/measured"
    assert internal_entity("tilt", "ecpidunn_ref", "kp") == "/internals/tilt/ecpidunn_ref/kp"


def test_scene_entities_live_under_one_root_per_controller():
    model = build_model("pan_tilt")
    assert scene_entity("pid") == f"{SCENE_ROOT}/pid" == "/scene/pid"
    assert scene_entity("pid", "bodies", "tilt_link") == "/scene/pid/bodies/tilt_link"
    assert body_entity(model, "pid", model.body("tilt_link").id) == "/scene/pid/bodies/tilt_link"
    assert camera_entity(model, "pid", model.camera("head_cam").id) == "/scene/pid/cameras/head_cam"


def test_names_are_escaped_and_unnamed_elements_get_a_fallback():
    assert entity_part("", "geom3") == "geom3"
    assert entity_part("plain_name", "x") == "plain_name"
    escaped = entity_part("a/b c", "x")
    assert escaped != "a/b c" and "/" not in escaped.replace("\\/", "")  # the slash escaped
    assert scene_entity("a/b c") == f"/scene/{escaped}"  # a controller name is one part too
