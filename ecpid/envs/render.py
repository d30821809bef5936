"""What an environment's ``render()`` shows: the plant's state now, offscreen, from one
camera: the head's own camera on the pan-tilt, the chase camera on the car, a model's
first camera, or MuJoCo's free camera on a model without one (``recording.camera``)."""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from ecpid.plants import registry as _plants
from ecpid.recording.camera import CameraRenderer

#: The camera each shipped model is seen through.
VIEWS = {"pan_tilt": "head_cam", "ackermann_car": "chase"}


def view_camera(model: mujoco.MjModel, plant_name: str) -> str | None:
    """The camera an environment renders of a plant: its shipped view, else the model's
    first camera, else None (the free camera)."""
    if plant_name in VIEWS:
        return VIEWS[plant_name]
    return model.camera(0).name if model.ncam else None


class View:
    """Renders ``plant`` (its MJCF model, or for an ideal twin the MJCF model of the same
    name) from :func:`view_camera`; raises ``recording.camera.RenderingUnavailable``
    where no headless OpenGL works."""

    def __init__(self, plant):
        self._scene = _plants.scene_plant(plant)
        self._model = copy.copy(self._scene.model)  # the renderer adjusts its model's offscreen buffer
        self._data = mujoco.MjData(self._model)
        self.camera = view_camera(self._model, plant.name)
        self._renderer = CameraRenderer(self._model, self.camera)

    def render(self, plant) -> np.ndarray:
        """A new ``(height, width, 3)`` uint8 image of ``plant``'s state now."""
        d = self._data
        d.qpos[:] = plant.scene_qpos(np.asarray(plant.qpos)[None], self._scene)[0]
        d.mocap_pos[:] = plant.mocap_pos
        mujoco.mj_kinematics(self._model, d)
        mujoco.mj_camlight(self._model, d)
        return self._renderer.render(d)

    def close(self) -> None:
        self._renderer.close()
