"""The MuJoCo model of a run as Rerun 3D data: geometry, body poses, paths, camera.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.recording.scene``).
"""

from __future__ import annotations

import math
from time import perf_counter
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import rerun as rr

from ecpid.recording import camera as _camera
from ecpid.recording.paths import (FOLLOW, SCENE_ROOT, TIMELINE, WORLD, body_entity, camera_entity, entity_part,
                                   scene_entity)


#: Controller colours (RGB), in scenario order; shared by plots and the 3D scene.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (127, 127, 127))

_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
_HEADING_ARROW = 4.0    # m, length of the commanded-heading arrow
_HEADING_LIFT = 1.5     # m, above the car's reference point, clear of the cabin
_PLANE_MARGIN = 5.0     # m, at least, around what the run visited
_FRUSTUM_DEPTH = 0.3    # m, where the 3D view draws a camera's image plane
_TINT = 0.75            # share of the controller colour in a copy's geom colours
_SHARED_COLOR = (60, 60, 60)  # the shared target's path
_CROSSHAIR = (255, 255, 0)    # the camera's centre mark
_LABEL_LIFT = 2.0       # m, a diverged copy's label above its last position
_DARK = 40              # grey level of a diverged copy's camera frame


def controller_colors(controllers: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """Colour of each controller, by position (the palette repeats past ten)."""
    return {name: PALETTE[i % len(PALETTE)] for i, name in enumerate(controllers)}


def tint(rgba: np.ndarray, color: Sequence[int]) -> np.ndarray:
    """``rgba`` (0-1) moved ``_TINT`` of the way to ``color`` (RGB 0-255); alpha kept."""
    out = np.array(rgba, dtype=np.float32)
    out[:3] = (1.0 - _TINT) * out[:3] + _TINT * np.asarray(color[:3], dtype=np.float32) / 255.0
    return out


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return wxyz[..., [1, 2, 3, 0]]


_VISIBLE_GROUPS = np.array(mujoco.MjvOption().geomgroup)


def geom_visible(model: mujoco.MjModel, geom: int, rgba: np.ndarray) -> bool:
    """Whether MuJoCo's viewer shows ``geom`` (drawn in ``rgba``) by default."""
    group = int(model.geom_group[geom])
    return 0 <= group < len(_VISIBLE_GROUPS) and bool(_VISIBLE_GROUPS[group]) and rgba[3] > 0.0


def geom_rgba(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """RGBA (0-1) MuJoCo draws ``geom`` with: its own, else its material's times the
    mean colour of the material's texture."""
    rgba = np.array(model.geom_rgba[geom], dtype=np.float32)
    material = int(model.geom_matid[geom])
    if material < 0 or not np.array_equal(rgba, _DEFAULT_GEOM_RGBA):
        return rgba
    rgba = np.array(model.mat_rgba[material], dtype=np.float32)
    texture = int(model.mat_texid[material, int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
    if texture >= 0:
        adr, channels = int(model.tex_adr[texture]), int(model.tex_nchannel[texture])
        size = int(model.tex_width[texture]) * int(model.tex_height[texture]) * channels
        pixels = model.tex_data[adr:adr + size].reshape(-1, channels)
        rgba[:min(3, channels)] *= pixels[:, :3].mean(axis=0) / 255.0
    return rgba


def geom_shape(model: mujoco.MjModel, geom: int, *, rgba: np.ndarray, plane_half_size: float):
    """The Rerun archetype drawing ``geom`` in its own frame with ``rgba`` (0-1), or
    None if not drawn. ``plane_half_size`` (m) sizes an infinite plane."""
    kind = int(model.geom_type[geom])
    size = model.geom_size[geom]
    color = np.round(rgba * 255).astype(np.uint8)
    solid = rr.components.FillMode.Solid
    G = mujoco.mjtGeom
    if kind == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode=solid)
    if kind in (G.mjGEOM_SPHERE, G.mjGEOM_ELLIPSOID):
        half = [size[0]] * 3 if kind == G.mjGEOM_SPHERE else size
        return rr.Ellipsoids3D(half_sizes=[half], colors=[color], fill_mode=solid)
    if kind == G.mjGEOM_CYLINDER:  # MuJoCo: radius, half-length, centred on z
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode=solid)
    if kind == G.mjGEOM_CAPSULE:  # Rerun's capsule starts at the origin, MuJoCo's is centred
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]],
                             colors=[color], fill_mode=solid)
    if kind == G.mjGEOM_PLANE:
        hx = size[0] if size[0] > 0 else plane_half_size
        hy = size[1] if size[1] > 0 else plane_half_size
        corners = [[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]]
        return rr.Mesh3D(vertex_positions=corners, triangle_indices=[[0, 1, 2], [0, 2, 3]],
                         vertex_normals=[[0, 0, 1]] * 4, albedo_factor=color)
    if kind == G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[geom])
        v0, nv = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        f0, nf = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
        vertices = np.array(model.mesh_vert[v0:v0 + nv])
        faces = np.array(model.mesh_face[f0:f0 + nf])
        return rr.Mesh3D(vertex_positions=vertices, triangle_indices=faces,
                         vertex_normals=_vertex_normals(vertices, faces), albedo_factor=color)
    return None


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    face_normals = np.cross(b - a, c - a)  # area-weighted
    normals = np.zeros_like(vertices)
    for i in range(3):
        np.add.at(normals, faces[:, i], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.where(length > 0, length, 1.0)


def quat_rows(matrices: np.ndarray) -> np.ndarray:
    """xyzw unit quaternions of (n, 9) row-major rotation matrices, all rows at once
    (Shepperd's method: each row from the largest of w, x, y, z, so no division by a
    small number; the same rotations as ``mju_mat2Quat``, up to the sign)."""
    m = np.asarray(matrices, dtype=float).reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    # 4 w^2, 4 x^2, 4 y^2, 4 z^2
    squares = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=1)
    largest = squares.argmax(axis=1)
    four = 2.0 * np.sqrt(np.maximum(squares[np.arange(len(m)), largest], 1e-300))  # 4 |largest component|
    wx, wy, wz = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]  # 4 w x, 4 w y, 4 w z
    xy, xz, yz = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]  # 4 x y, ...
    big = 0.25 * four * four  # 4 c^2 of the largest component c: big / four = c
    rows = {0: (big, wx, wy, wz), 1: (wx, big, xy, xz), 2: (wy, xy, big, yz), 3: (wz, xz, yz, big)}
    wxyz = np.zeros((len(m), 4))
    for k, parts in rows.items():
        chosen = largest == k
        wxyz[chosen] = np.stack([p[chosen] for p in parts], axis=1) / four[chosen, None]
    wxyz /= np.linalg.norm(wxyz, axis=1, keepdims=True)
    return _xyzw(wxyz)


@dataclass(frozen=True)
class SceneCut:
    """What a run's scene left out so as to end promptly: the camera images from
    ``images_from`` (s of simulated time; None: none left out) on, ``images_left`` of
    them, because the run was interrupted and its render budget ran out (``cause``
    ``"interrupted"``) or a Ctrl-C stopped their rendering (``"ctrl-c"``); and of the
    3D frames without an image only every ``every``-th one (1: all)."""

    images_from: float | None = None
    images_left: int = 0
    cause: str = "interrupted"
    every: int = 1

    @property
    def why(self) -> str:
        return "the run was interrupted" if self.cause == "interrupted" else "Ctrl-C stopped their rendering"


class SceneRecorder:
    """Turns each controller's ``run.frames`` into its 3D scene in one recording.

    ``model`` must be the model the run simulated (same parameters); ``cameras`` are
    camera names to render at ``camera_rate`` (Hz) or faster. ``render_problem`` is
    None, or why images cannot be rendered here (the Pinholes are logged anyway).
    The world body (ground) and mocap bodies (the target) are shared by all controllers
    and logged once, under ``paths.WORLD``; each controller's copy is tinted its colour.
    """

    def __init__(self, model: mujoco.MjModel, scenario, *, timestep: float, cameras: Sequence[str] = (),
                 camera_rate: float = 10.0, jpeg_quality: int = 80):
        self.model = model
        self.timestep = timestep  # s, of the run's frames (substeps), not necessarily the model's
        self.data = mujoco.MjData(model)
        self.camera_rate = camera_rate
        self.jpeg_quality = jpeg_quality
        m = model
        self.rgba = [geom_rgba(m, g) for g in range(m.ngeom)]
        visible = [g for g in range(m.ngeom) if geom_visible(m, g, self.rgba[g])]
        self.geoms = {b: [g for g in visible if m.geom_bodyid[g] == b] for b in range(m.nbody)}
        drawn = [b for b in range(1, m.nbody) if self.geoms[b]]
        fixed = (m.body_weldid == 0) & (m.body_mocapid < 0)
        shared = m.body_mocapid[m.body_rootid] >= 0  # moved by the scenario, not the controller
        self.moving = np.array([b for b in drawn if not fixed[b] and not shared[b]], dtype=int)
        self.shared = np.array([b for b in drawn if shared[b]], dtype=int)
        self.fixed = [b for b in drawn if fixed[b]]
        free_roots = [int(m.jnt_bodyid[j]) for j in range(m.njnt)
                      if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE and m.body_parentid[m.jnt_bodyid[j]] == 0]
        self.path_bodies = np.array(free_roots, dtype=int)
        self.shared_paths = np.array([b for b in range(m.nbody) if m.body_mocapid[b] >= 0], dtype=int)
        self._plane_half = 0.0     # m, of the ground logged so far
        self._shared_until = -1.0  # s, last shared frame logged so far
        self._shared_path = np.zeros((0, len(self.shared_paths), 3))
        loops = list(scenario.loops)
        self.heading_loops = [loops.index(n) for n, loop in scenario.loops.items() if loop.measure == "heading"]
        self.free_body = free_roots[0] if free_roots else None
        self.control_period = scenario.physics.control_period
        self.target_mocap = None
        if scenario.target is not None and "target" in [m.body(b).name for b in range(m.nbody)]:
            mocap = int(m.body("target").mocapid[0])
            self.target_mocap = mocap if mocap >= 0 else None
        self.cameras = [m.camera(name).id for name in cameras]
        self.renderers: list[_camera.CameraRenderer] = []
        self.render_problem = None
        if self.cameras:
            try:
                self.renderers = [_camera.CameraRenderer(m, name) for name in cameras]
            except _camera.RenderingUnavailable as error:
                self.render_problem = f"no headless OpenGL ({error})"

    # ------------------------------------------------------------------ replay

    def _replay(self, frames, rows: np.ndarray, render: np.ndarray, deadline: float | None):
        """World poses of the moving bodies and cameras at frames ``rows``, and the JPEGs
        of the rows where ``render`` is true, in time order, until ``deadline``
        (``perf_counter()``; None: no limit) or a Ctrl-C stops the rendering: then
        ``render`` is cleared from there on, in place, and the poses go on. The last
        value returned is ``(first time not rendered, images left, cause)`` or None."""
        m, d = self.model, self.data
        n = len(rows)
        mujoco.mj_resetData(m, d)
        # Whole arrays copied per frame, selected after the loop: a fancy index per frame
        # and array costs more than the kinematics (22 against 3.5 us a frame, pan-tilt).
        xpos, xquat = np.empty((n, m.nbody, 3)), np.empty((n, m.nbody, 4))
        cam_pos, cam_mat = np.empty((n, m.ncam, 3)), np.empty((n, m.ncam, 9))
        qpos, mocap_pos = d.qpos, d.mocap_pos  # views into d, valid as long as d
        d_xpos, d_xquat, d_cam_xpos, d_cam_xmat = d.xpos, d.xquat, d.cam_xpos, d.cam_xmat
        kinematics, camlight = mujoco.mj_kinematics, mujoco.mj_camlight
        images: list[list[bytes]] = [[] for _ in self.renderers]
        missing = None
        rendering = bool(self.renderers)
        for i, j in enumerate(rows.tolist()):
            qpos[:] = frames.qpos[j]
            mocap_pos[:] = frames.mocap_pos[j]
            kinematics(m, d)
            camlight(m, d)
            xpos[i], xquat[i], cam_pos[i], cam_mat[i] = d_xpos, d_xquat, d_cam_xpos, d_cam_xmat
            if rendering and render[i]:
                stop = "interrupted" if deadline is not None and perf_counter() > deadline else None
                if stop is None:
                    try:
                        rendered = [_camera.encode_jpeg(r.render(d), self.jpeg_quality) for r in self.renderers]
                    except KeyboardInterrupt:
                        stop = "ctrl-c"
                if stop is not None:
                    missing = (float(frames.time[j]), int(render[i:].sum()), stop)
                    render[i:] = False
                    rendering = False
                else:
                    for out, image in zip(images, rendered):
                        out.append(image)
        shared = (xpos[:, self.shared], xquat[:, self.shared], xpos[:, self.shared_paths])
        return (xpos[:, self.moving], xquat[:, self.moving], xpos[:, self.path_bodies], cam_pos[:, self.cameras],
                cam_mat[:, self.cameras], images, shared, missing)

    def _render_mask(self, frames, rows: np.ndarray) -> np.ndarray:
        """Which of ``rows`` to render: every k-th frame, k the most that keeps ``camera_rate``."""
        if not self.renderers:
            return np.zeros(len(rows), dtype=bool)
        frame_rate = 1.0 / (frames.substeps * frames.every * self.timestep)
        stride = max(1, int(math.floor(frame_rate / self.camera_rate + 1e-9)))
        return rows % stride == 0

    # ------------------------------------------------------------------ logging

    def log_root(self, stream: rr.RecordingStream) -> None:
        """The scene's axes convention, once per recording."""
        stream.log(SCENE_ROOT, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def log_run(self, stream: rr.RecordingStream, run, color: Sequence[int], *, follow: bool = False,
                render_budget: float | None = None, max_frames: int | None = None) -> SceneCut | None:
        """Send ``run``'s scene (``run.frames`` must hold at least one frame); with ``follow``
        its car's position also moves ``paths.FOLLOW``, the origin of the following 3D view.

        A diverged run's copy and camera image end at its divergence time (cleared there),
        where a label says so. For an interrupted run, camera images are rendered for at
        most ``render_budget`` wall seconds (None: all of them) and the 3D scene keeps
        about ``max_frames`` frames (None: all); a Ctrl-C while images render stops that
        rendering. The rest of the scene is sent all the same, the camera shows a dark
        frame and a label from the first image missing, and what was left out is
        returned (None when nothing was)."""
        frames, m = run.frames, self.model
        n = frames.count
        # A run that blew up may end on a non-finite state: nothing to draw there.
        finite = (np.isfinite(frames.qpos[:n]).all(axis=1) & np.isfinite(frames.mocap_pos[:n]).all(axis=(1, 2)))
        if run.diverged:
            finite &= frames.time[:n] < run.diverged_at - 1e-9
        rows = np.flatnonzero(finite)
        name = run.name
        if len(rows) == 0:
            if run.diverged:
                self._log_divergence(stream, run, color, None)
            return None
        render = self._render_mask(frames, rows)
        every = 1
        if max_frames is not None and len(rows) > max_frames:  # every k-th frame, and those with images
            every = -(-len(rows) // max_frames)
            kept = (np.arange(len(rows)) % every == 0) | render
            rows, render = rows[kept], render[kept]
        deadline = None if render_budget is None else perf_counter() + render_budget
        body_pos, body_quat, path_pos, cam_pos, cam_mat, images, shared, missing = self._replay(
            frames, rows, render, deadline)
        cut = SceneCut(*missing, every=every) if missing is not None else SceneCut(every=every) if every > 1 else None
        time = frames.time[rows]
        index = [rr.TimeColumn(TIMELINE, duration=time)]

        reach = max([float(np.max(np.abs(a[..., :2]))) for a in (body_pos, path_pos, shared[0]) if a.size]
                    or [0.0])
        self._log_world(stream, reach + max(_PLANE_MARGIN, 0.2 * reach))
        self._log_shared(stream, time, shared)
        if run.diverged:  # shapes from the first frame on, so that a clear can end them
            stream.set_time(TIMELINE, duration=float(time[0]))
        for body in [*self.fixed, *self.moving.tolist()]:
            for g in self.geoms[body]:
                shape = geom_shape(m, g, rgba=tint(self.rgba[g], color), plane_half_size=0.0)
                if shape is not None:
                    stream.log(f"{body_entity(m, name, body)}/{entity_part(m.geom(g).name, f'geom{g}')}",
                               rr.Transform3D(translation=m.geom_pos[g], quaternion=_xyzw(m.geom_quat[g])),
                               shape, static=not run.diverged)
        stream.reset_time()
        mujoco.mj_resetData(m, self.data)
        mujoco.mj_kinematics(m, self.data)
        for body in self.fixed:
            stream.log(body_entity(m, name, body),
                       rr.Transform3D(translation=self.data.xpos[body],
                                      quaternion=_xyzw(self.data.xquat[body])), static=True)
        for i, body in enumerate(self.moving):
            stream.send_columns(body_entity(m, name, int(body)), indexes=index,
                                columns=rr.Transform3D.columns(translation=body_pos[:, i],
                                                               quaternion=_xyzw(body_quat[:, i])))

        for i, body in enumerate(self.path_bodies):
            stream.log(scene_entity(name, "paths", entity_part(m.body(body).name, f"body{body}")),
                       rr.LineStrips3D([path_pos[:, i]], colors=[color],
                                       radii=rr.components.Radius.ui_points(1.5)), static=True)
        if follow and self.free_body is not None:
            car = path_pos[:, list(self.path_bodies).index(self.free_body)] * [1.0, 1.0, 0.0]
            stream.send_columns(FOLLOW, indexes=index, columns=rr.Transform3D.columns(translation=car))
        self._log_heading(stream, run, color, index, time, path_pos)
        self._log_cameras(stream, run, color, index, time, cam_pos, cam_mat, render, images,
                          frames.mocap_pos[rows])
        if cut is not None and cut.images_from is not None:
            self._log_missing_images(stream, run, color, cut)
        if run.diverged:
            last = path_pos[-1, 0] if path_pos.size else body_pos[-1].max(axis=0) if body_pos.size else np.zeros(3)
            self._log_divergence(stream, run, color, last)
        return cut

    def _log_world(self, stream, plane_half: float) -> None:
        """The world body's geoms (the ground), shared; again only where a run reached further."""
        if plane_half <= self._plane_half:
            return
        self._plane_half = plane_half
        m = self.model
        for g in self.geoms[0]:
            shape = geom_shape(m, g, rgba=self.rgba[g], plane_half_size=plane_half)
            if shape is not None:
                stream.log(f"{WORLD}/{entity_part(m.geom(g).name, f'geom{g}')}",
                           rr.Transform3D(translation=m.geom_pos[g], quaternion=_xyzw(m.geom_quat[g])),
                           shape, static=True)

    def _log_shared(self, stream, time, shared) -> None:
        """The mocap bodies (the target) and their paths, shared; only frames later than
        those a previous run logged (they move the same in every run)."""
        if not len(self.shared) and not len(self.shared_paths):
            return
        positions, quats, path = shared
        new = time > self._shared_until + 1e-9
        m = self.model
        first = self._shared_until < 0
        if first:
            for body in self.shared:
                for g in self.geoms[body]:
                    shape = geom_shape(m, g, rgba=self.rgba[g], plane_half_size=0.0)
                    if shape is not None:
                        stream.log(f"{self._shared_entity(body)}/{entity_part(m.geom(g).name, f'geom{g}')}",
                                   rr.Transform3D(translation=m.geom_pos[g], quaternion=_xyzw(m.geom_quat[g])),
                                   shape, static=True)
        if not new.any():
            return
        index = [rr.TimeColumn(TIMELINE, duration=time[new])]
        for i, body in enumerate(self.shared):
            stream.send_columns(self._shared_entity(body), indexes=index,
                                columns=rr.Transform3D.columns(translation=positions[new, i],
                                                               quaternion=_xyzw(quats[new, i])))
        self._shared_path = np.concatenate([self._shared_path, path[new]])
        for i, body in enumerate(self.shared_paths):
            stream.log(f"{WORLD}/paths/{entity_part(m.body(body).name, f'body{body}')}",
                       rr.LineStrips3D([self._shared_path[:, i]], colors=[_SHARED_COLOR],
                                       radii=rr.components.Radius.ui_points(1.5)), static=True)
        self._shared_until = float(time[new][-1])

    def _shared_entity(self, body: int) -> str:
        return f"{WORLD}/bodies/{entity_part(self.model.body(body).name, f'body{body}')}"

    def _log_divergence(self, stream, run, color, position) -> None:
        """End a diverged copy and its camera image at the divergence time (empty shapes, a
        dark frame: a Rerun ``Clear`` does not end images in the 0.41 viewer); label the place."""
        m, name = self.model, run.name
        stream.set_time(TIMELINE, duration=float(run.diverged_at))
        for body in [*self.fixed, *self.moving.tolist()]:
            for g in self.geoms[body]:
                shape = geom_shape(m, g, rgba=self.rgba[g], plane_half_size=0.0)
                if shape is not None:
                    stream.log(f"{body_entity(m, name, body)}/{entity_part(m.geom(g).name, f'geom{g}')}",
                               type(shape).cleared())
        stream.log(scene_entity(name, "heading_setpoint"), rr.Arrows3D.from_fields(vectors=[], origins=[]))
        stream.log(scene_entity(name, "aim_ray"), rr.Arrows3D.from_fields(vectors=[], origins=[]))
        stream.log(scene_entity(name, "aim_point"), rr.Points3D.from_fields(positions=[]))
        self._log_dark_frames(stream, name, color, "diverged", f"{name}: diverged")
        if position is None:
            mujoco.mj_resetData(m, self.data)
            mujoco.mj_kinematics(m, self.data)
            position = self.data.xpos[1:].max(axis=0) if m.nbody > 1 else np.zeros(3)
        stream.log(scene_entity(name, "diverged"),
                   rr.Points3D([np.asarray(position) + [0.0, 0.0, _LABEL_LIFT]], colors=[color], radii=[0.1],
                               labels=[f"{name}: diverged at {run.diverged_at:.4g} s"], show_labels=True))
        stream.reset_time()

    def _log_dark_frames(self, stream, name: str, color, part: str, label: str) -> None:
        """At the stream's current time: each camera of controller ``name`` shows a dark
        frame (where images are rendered at all) with ``label`` on ``<camera>/<part>``."""
        m = self.model
        for cam in self.cameras:
            entity = camera_entity(m, name, cam)
            width, height = _camera.camera_resolution(m, cam)
            if self.renderers:
                dark = np.full((height, width, 3), _DARK, dtype=np.uint8)
                stream.log(f"{entity}/image", rr.EncodedImage(contents=_camera.encode_jpeg(dark, self.jpeg_quality),
                                                              media_type="image/jpeg"))
            stream.log(f"{entity}/{part}", rr.Points2D([[0.5 * width, 0.35 * height]], colors=[color],
                                                       radii=[1.0], labels=[label], show_labels=True))

    def _log_missing_images(self, stream, run, color, cut: SceneCut) -> None:
        """From the first missing image on, a dark camera frame says that images stop there."""
        stream.set_time(TIMELINE, duration=cut.images_from)
        self._log_dark_frames(stream, run.name, color, "images_missing",
                              f"{run.name}: no images from {cut.images_from:.4g} s ({cut.why})")
        stream.reset_time()

    def _log_heading(self, stream, run, color, index, time, path_pos) -> None:
        if not self.heading_loops or self.free_body is None:
            return
        trace = run.loops[list(run.loops)[self.heading_loops[0]]]
        # The setpoint held over the control step each frame falls in.
        steps = np.clip(np.floor(time / self.control_period + 1e-9).astype(int), 0, max(run.steps_done - 1, 0))
        heading = trace.setpoint[steps]
        origins = path_pos[:, list(self.path_bodies).index(self.free_body)] + [0.0, 0.0, _HEADING_LIFT]
        vectors = _HEADING_ARROW * np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], axis=1)
        entity = scene_entity(run.name, "heading_setpoint")
        stream.log(entity, rr.Arrows3D.from_fields(colors=[color], radii=[0.08]), static=True)
        stream.send_columns(entity, indexes=index,
                            columns=rr.Arrows3D.columns(origins=origins, vectors=vectors))

    def _log_cameras(self, stream, run, color, index, time, cam_pos, cam_mat, render, images, mocap_pos) -> None:
        m, name = self.model, run.name
        for c, cam in enumerate(self.cameras):
            entity = camera_entity(m, name, cam)
            stream.log(entity, _camera.pinhole(m, cam, color=color, plane_distance=_FRUSTUM_DEPTH), static=True)
            width, height = _camera.camera_resolution(m, cam)
            arm = 0.06 * min(width, height)
            cx, cy = 0.5 * width, 0.5 * height
            stream.log(f"{entity}/crosshair", rr.LineStrips2D([[[cx - arm, cy], [cx + arm, cy]],
                                                               [[cx, cy - arm], [cx, cy + arm]]],
                                                              colors=[_CROSSHAIR], radii=[1.0]), static=True)
            stream.send_columns(entity, indexes=index,
                                columns=rr.Transform3D.columns(translation=cam_pos[:, c],
                                                               quaternion=quat_rows(cam_mat[:, c])))
            if c < len(images) and images[c]:
                stream.send_columns(
                    f"{entity}/image", indexes=[rr.TimeColumn(TIMELINE, duration=time[render])],
                    columns=rr.EncodedImage.columns(blob=images[c], media_type=["image/jpeg"] * len(images[c])))
            if self.target_mocap is not None and c == 0:
                self._log_aim_point(stream, run, color, time, cam_pos[:, c], cam_mat[:, c],
                                    mocap_pos[:, self.target_mocap])

    def _log_aim_point(self, stream, run, color, time, position, matrix, target) -> None:
        # The target moves in the plane x = const (the head's forward is world +x).
        forward = -matrix[:, [2, 5, 8]]  # camera looks along its -z axis
        plane_x = target[:, 0]
        ahead = forward[:, 0] > 1e-9
        distance = np.where(ahead, (plane_x - position[:, 0]) / np.where(ahead, forward[:, 0], 1.0), np.nan)
        ok = ahead & (distance > 0)
        points = position[ok] + distance[ok, None] * forward[ok]
        entity = scene_entity(run.name, "aim_point")
        index = [rr.TimeColumn(TIMELINE, duration=time[ok])]
        stream.log(entity, rr.Points3D.from_fields(colors=[color], radii=[0.05]), static=True)
        stream.send_columns(entity, indexes=index, columns=rr.Points3D.columns(positions=points))
        ray = scene_entity(run.name, "aim_ray")  # the optical axis, camera to aim point
        stream.log(ray, rr.Arrows3D.from_fields(colors=[color], radii=[0.01]), static=True)
        stream.send_columns(ray, indexes=index,
                            columns=rr.Arrows3D.columns(origins=position[ok], vectors=points - position[ok]))

    def close(self) -> None:
        """Free the renderers."""
        for renderer in self.renderers:
            renderer.close()
        self.renderers = []
