"""Offscreen rendering of a model camera, and its Rerun ``Pinhole``.

Images are rendered after a controller's run, from replayed frames, never inside
the control loop. The OpenGL context is headless: the backend named by
``MUJOCO_GL`` if it names one (``egl``, ``osmesa``), otherwise EGL, then OSMesa.
Where none works, :class:`RenderingUnavailable` says why and recordings go on
without images. One context serves the whole process; each model gets its own
``MjrContext``.

Pixel convention (as Rerun's): row 0 is the top of the image, ``u`` right, ``v`` down.
MuJoCo's camera frame is x right, y up, z back (the camera looks along -z), Rerun's
``ViewCoordinates.RUB``.
"""

from __future__ import annotations

import math
import os
import time

import mujoco
import numpy as np
import rerun as rr

#: Cameras recorded by default, per model kind.
DEFAULT_CAMERAS: dict[str, tuple[str, ...]] = {"pan_tilt": ("head_cam",)}

_BACKENDS = ("egl", "osmesa")
_SOFTWARE_GL = ("llvmpipe", "softpipe", "swrast", "software")

# (GLContext, backend, renderer string) once made, or the reason it cannot be.
_context: tuple[object, str, str] | None = None
_failure: str | None = None


class RenderingUnavailable(RuntimeError):
    """No headless OpenGL context could be created; ``str()`` says why in one line."""


def _backends() -> tuple[str, ...]:
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen in ("disable", "disabled", "off", "false", "0"):
        return ()
    return (chosen,) if chosen in _BACKENDS else _BACKENDS


def gl_context() -> tuple[object, str, str]:
    """The process's headless OpenGL context: ``(context, backend, GL_RENDERER)``.

    Raises :class:`RenderingUnavailable` (the same reason every time) where none works.
    """
    global _context, _failure
    if _context is not None:
        return _context
    if _failure is not None:
        raise RenderingUnavailable(_failure)
    reasons = []
    for backend in _backends():
        try:
            if backend == "egl":
                from mujoco.egl import GLContext
            else:
                from mujoco.osmesa import GLContext
            context = GLContext(64, 64)
            context.make_current()
            from OpenGL import GL

            renderer = GL.glGetString(GL.GL_RENDERER)
            _context = (context, backend, renderer.decode() if renderer else "unknown")
            return _context
        except Exception as error:  # noqa: BLE001 - any failure means "not here"
            reasons.append(f"{backend}: {str(error).splitlines()[0] if str(error) else type(error).__name__}")
    _failure = "; ".join(reasons) if reasons else "MUJOCO_GL disables rendering"
    raise RenderingUnavailable(_failure)


def camera_resolution(model: mujoco.MjModel, camera: int) -> tuple[int, int]:
    """``(width, height)`` in pixels: the camera's ``resolution``, else the offscreen size."""
    width, height = (int(v) for v in model.cam_resolution[camera])
    if width <= 1 or height <= 1:  # MuJoCo's default "1 1" means unset
        width, height = model.vis.global_.offwidth, model.vis.global_.offheight
    return width, height


def intrinsics(model: mujoco.MjModel, camera: int) -> np.ndarray:
    """3x3 pinhole matrix (pixels) of a ``fovy`` camera at :func:`camera_resolution`.

    MuJoCo keeps pixels square, so ``fx = fy = (height / 2) / tan(fovy / 2)``, and the
    principal point is the image centre.
    """
    if np.any(model.cam_sensorsize[camera] > 0):
        raise ValueError(f"camera '{model.camera(camera).name}' is defined by sensorsize/focal; "
                         "only fovy cameras are supported")
    width, height = camera_resolution(model, camera)
    focal = 0.5 * height / math.tan(0.5 * math.radians(float(model.cam_fovy[camera])))
    return np.array([[focal, 0.0, 0.5 * width], [0.0, focal, 0.5 * height], [0.0, 0.0, 1.0]])


def pinhole(model: mujoco.MjModel, camera: int, *, color=None, plane_distance: float = 1.0) -> rr.Pinhole:
    """The camera's ``rr.Pinhole`` (log it on an entity posed like the camera)."""
    return rr.Pinhole(image_from_camera=intrinsics(model, camera),
                      resolution=list(camera_resolution(model, camera)),
                      camera_xyz=rr.ViewCoordinates.RUB, image_plane_distance=plane_distance,
                      color=color)


class CameraRenderer:
    """Renders one camera of ``model`` to RGB images of :func:`camera_resolution`
    (``camera=None``: MuJoCo's default free camera, framing the whole model, at the
    offscreen size).

    ``data`` passed to :meth:`render` must have its kinematics and camera poses up to
    date (``mj_kinematics`` + ``mj_camlight``). On a software OpenGL (llvmpipe) shadows
    and multisampling are off: at 640x480 they take a frame from 12 ms to 98 ms there.
    The model's offscreen buffer settings are changed to fit (``vis.global_``,
    ``vis.quality.offsamples``), so pass a model of your own.
    """

    def __init__(self, model: mujoco.MjModel, camera: str | None):
        context, self.backend, self.gl_renderer = gl_context()
        self._gl = context
        self.camera_id = model.camera(camera).id if camera is not None else -1
        self.width, self.height = (camera_resolution(model, self.camera_id) if camera is not None
                                   else (model.vis.global_.offwidth, model.vis.global_.offheight))
        glob = model.vis.global_
        glob.offwidth, glob.offheight = max(glob.offwidth, self.width), max(glob.offheight, self.height)
        software = any(word in self.gl_renderer.lower() for word in _SOFTWARE_GL)
        self.software = software
        self.frames = 0  # rendered so far, and the wall seconds they took: what the camera costs
        self.seconds = 0.0
        if software:
            model.vis.quality.offsamples = 0
        self._gl.make_current()
        self._model = model
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom))
        self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        if software:
            self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._camera = mujoco.MjvCamera()
        if camera is None:
            mujoco.mjv_defaultFreeCamera(model, self._camera)
        else:
            self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self._camera.fixedcamid = self.camera_id
        self._viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        self._pixels = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The camera's view of ``data``: a new ``(height, width, 3)`` uint8 array, top row first."""
        started = time.perf_counter()
        self._gl.make_current()
        mujoco.mjv_updateScene(self._model, data, self._option, self._perturb, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._mjr)
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._mjr)
        image = np.flipud(self._pixels).copy()  # OpenGL rows run bottom-up
        self.frames += 1
        self.seconds += time.perf_counter() - started
        return image

    def close(self) -> None:
        """Free the GPU-side resources of this model (the shared context stays)."""
        if self._mjr is not None:
            self._gl.make_current()
            self._mjr.free()
            self._mjr = None


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of an RGB uint8 image (Rerun's encoder, Pillow underneath)."""
    encoded = rr.Image(image).compress(jpeg_quality=quality)
    return encoded.blob.as_arrow_array()[0].values.to_numpy(zero_copy_only=False).tobytes()
