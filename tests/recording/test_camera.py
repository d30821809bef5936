"""ecpid.recording.camera: a model camera, or MuJoCo's free camera where a model has none."""

import mujoco
import pytest

from ecpid.plants import registry
from ecpid.recording import camera


def _renderer(model, name):
    try:
        return camera.CameraRenderer(model, name)
    except camera.RenderingUnavailable as error:
        pytest.skip(f"no headless OpenGL here: {error}")


def test_the_free_camera_frames_a_model_without_cameras():
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><visual><global offwidth="96" offheight="64"/></visual><worldbody><light pos="0 0 3"/>'
        '<geom type="sphere" size="0.5" rgba="1 0 0 1"/></worldbody></mujoco>')
    renderer = _renderer(model, None)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    image = renderer.render(data)
    renderer.close()
    assert image.shape == (64, 96, 3)
    # The sphere fills the middle of the view, red; the corners are the background.
    middle, corner = image[32, 48].astype(int), image[0, 0].astype(int)
    assert middle[0] > 100 and middle[0] > 2 * middle[1] and abs(corner[0] - corner[1]) < 30


def test_a_named_camera_keeps_its_resolution():
    model = registry.build_model("pan_tilt")
    renderer = _renderer(model, "head_cam")
    assert (renderer.width, renderer.height) == (640, 480) and renderer.camera_id == model.camera("head_cam").id
    renderer.close()
