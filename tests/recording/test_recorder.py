"""Recordings read back from disk: scene, poses, camera, styles, blueprint, properties.

Two short runs are recorded once per module (pan-tilt 1.5 s with two controllers,
car 2 s with one) and read back with ``rerun.chunk.RrdReader``. Expected values come
from the MJCF files and from the traces the runner measured through sensors, not
from the code that writes the recording.
"""

from __future__ import annotations

import io
import math
from collections import defaultdict

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from ecpid.controllers.registry import CONTROLLER_KINDS
from ecpid.plants.registry import build_model, make_plant, scene_plant
from ecpid.recording import camera
from ecpid.recording import recorder as recorder_module
from ecpid.recording.paths import internal_entity, loop_entity
from ecpid.recording.recorder import Recorder
from ecpid.recording.scene import PALETTE
from ecpid.experiment.runner import resolved_model_params, run_scenario
from ecpid.sim.scenario import load_scenario

PAN_TILT_CONTROLLERS = ["pid", "ecpidunn_ref"]


class Recording:
    """Chunks of one ``.rrd`` by entity, with static and temporal look-ups."""

    def __init__(self, path):
        self.path = path
        self.chunks = defaultdict(list)
        for chunk in rr.chunk.RrdReader(path).store().stream().to_chunks():
            self.chunks[chunk.entity_path].append(chunk)

    def static(self, entity: str, column: str):
        """The last static value of ``column`` on ``entity`` (a batch, as a Python list)."""
        for chunk in reversed(self.chunks[entity]):
            batch = chunk.to_record_batch()
            if chunk.is_static and column in batch.schema.names:
                return batch.column(column).to_pylist()[-1]
        raise KeyError(f"{entity}: no static {column}")

    def temporal(self, entity: str, column: str) -> tuple[np.ndarray, list]:
        """``(sim_time in s, values)`` of ``column`` on ``entity``, sorted by time."""
        times, values = [], []
        for chunk in self.chunks[entity]:
            batch = chunk.to_record_batch()
            if chunk.is_static or column not in batch.schema.names:
                continue
            times.append(batch.column("sim_time").cast(pa.int64()).to_numpy() / 1e9)
            values += batch.column(column).to_pylist()
        if not times:
            raise KeyError(f"{entity}: no temporal {column}")
        t = np.concatenate(times)
        order = np.argsort(t, kind="stable")
        return t[order], [values[i] for i in order]


def _record(tmp_path_factory, scenario: str, overrides: list[str], controllers: list[str]):
    out = tmp_path_factory.mktemp(scenario)
    result = run_scenario(load_scenario(scenario, overrides), controllers, out=out, recording=True)
    return result, Recording(out / scenario / "recording.rrd")


def _recorder(path, scenario, controllers, **options) -> Recorder:
    """A Recorder built as the runner builds it, for ``scenario``'s plant."""
    plant = make_plant(scenario.model, resolved_model_params(scenario), timestep=scenario.timestep,
                       backend=scenario.plant, integrator=scenario.physics.integrator)
    internals = {loop: {c: CONTROLLER_KINDS[scenario.controllers[c].kind].signal_names for c in controllers}
                 for loop in scenario.loops}
    return Recorder(path, scenario, plant, scene_plant(plant), controllers=controllers, internals=internals,
                    **options)


@pytest.fixture(scope="module")
def pan_tilt(tmp_path_factory):
    return _record(tmp_path_factory, "pan_tilt_paper", ["duration=1.5"], PAN_TILT_CONTROLLERS)


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    return _record(tmp_path_factory, "ackermann_paper", ["duration=2.0"], ["pid"])


def _rotation(xyzw) -> np.ndarray:
    x, y, z, w = xyzw
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.array([w, x, y, z], dtype=float))
    return mat.reshape(3, 3)


def _at(times: np.ndarray, t: float) -> int:
    j = int(np.argmin(np.abs(times - t)))
    assert abs(times[j] - t) < 1e-6, f"no row at t={t}"  # times are stored in whole ns
    return j


# --------------------------------------------------------------------------- scene


def test_scene_is_z_up_and_every_visible_geom_has_its_shape(car, pan_tilt):
    result, rec = car
    assert rec.static("/scene", "ViewCoordinates:xyz") == \
        rr.components.ViewCoordinatesBatch(rr.ViewCoordinates.RIGHT_HAND_Z_UP).as_arrow_array().to_pylist()
    # Sizes as the compiled model has them (MuJoCo half-sizes; the parameters set the body's width).
    model = build_model("ackermann_car", result.model_params)
    shell = "/scene/pid/bodies/chassis/body_shell"
    np.testing.assert_allclose(rec.static(shell, "Boxes3D:half_sizes"), [model.geom("body_shell").size], rtol=1e-6)
    np.testing.assert_allclose(rec.static(shell, "Transform3D:translation"), [model.geom("body_shell").pos],
                               rtol=1e-6)
    # rgba 0.7 0.1 0.1 1 in ackermann_car.xml, moved three quarters of the way to pid's colour.
    r, g, b = (round(255 * (0.25 * c + 0.75 * p / 255)) for c, p in zip((0.7, 0.1, 0.1), PALETTE[0]))
    assert rec.static(shell, "Boxes3D:colors") == [(r << 24) | (g << 16) | (b << 8) | 0xFF]
    rim = "/scene/pid/bodies/wheel_front_left/rim_front_left"
    radius, half_width = model.geom("rim_front_left").size[:2]
    np.testing.assert_allclose(rec.static(rim, "Cylinders3D:lengths"), [2 * half_width], rtol=1e-6)
    np.testing.assert_allclose(rec.static(rim, "Cylinders3D:radii"), [radius], rtol=1e-6)
    # zaxis="0 1 0": the rim's z axis is the wheel's y axis.
    np.testing.assert_allclose(_rotation(rec.static(rim, "Transform3D:quaternion")[0]) @ [0, 0, 1],
                               [0, 1, 0], atol=1e-6)
    # One ground, shared by every controller.
    assert "Mesh3D:vertex_positions" in rec.chunks["/scene/world/ground"][0].to_record_batch().schema.names
    assert not any(p.endswith("/ground") and p != "/scene/world/ground" for p in rec.chunks)
    # Collision-only tyres (group 3) are hidden, as in MuJoCo's viewer.
    assert not any("tyre" in p for p in rec.chunks)

    _, rec = pan_tilt
    # The target moves the same in every run: one, shared.
    np.testing.assert_allclose(rec.static("/scene/world/bodies/target/target_ball", "Ellipsoids3D:half_sizes"),
                               [[0.15] * 3], rtol=1e-6)
    for controller in PAN_TILT_CONTROLLERS:
        base = f"/scene/{controller}/bodies"
        assert f"{base}/target/target_ball" not in rec.chunks
        np.testing.assert_allclose(rec.static(f"{base}/base/pedestal", "Cylinders3D:lengths"), [0.8], rtol=1e-6)
        np.testing.assert_allclose(rec.static(f"{base}/tilt_link/housing", "Boxes3D:half_sizes"),
                                   [[0.08, 0.06, 0.06]], rtol=1e-6)
        # The pedestal's body never moves: its pose is static, not a time series.
        assert all(c.is_static for c in rec.chunks[f"{base}/base"])


def test_pan_tilt_link_poses_match_the_measured_joint_angles(pan_tilt):
    result, rec = pan_tilt
    for controller in PAN_TILT_CONTROLLERS:
        run = result.runs[controller]
        times, quats = rec.temporal(f"/scene/{controller}/bodies/tilt_link", "Transform3D:quaternion")
        _, positions = rec.temporal(f"/scene/{controller}/bodies/tilt_link", "Transform3D:translation")
        assert times[-1] == pytest.approx(1.5) and np.max(np.diff(times)) <= 1 / 30 + 1e-12
        for k in range(0, run.steps_done, 10):
            j = _at(times, run.time[k])
            pan, tilt = run.loops["pan"].measured[k], run.loops["tilt"].measured[k]
            # pan about +z, then tilt about -y (models/pan_tilt.xml).
            expected = np.zeros(4)
            q_pan, q_tilt = np.zeros(4), np.zeros(4)
            mujoco.mju_axisAngle2Quat(q_pan, np.array([0, 0, 1.0]), pan)
            mujoco.mju_axisAngle2Quat(q_tilt, np.array([0, -1.0, 0]), tilt)
            mujoco.mju_mulQuat(expected, q_pan, q_tilt)
            # Rerun stores float32: 1e-6 is ten float32 ulps of a unit quaternion.
            np.testing.assert_allclose(_rotation(quats[j][0]), _rotation(expected[[1, 2, 3, 0]]), atol=1e-6)
            np.testing.assert_allclose(positions[j][0], [0, 0, 1], atol=1e-7)


def test_car_pose_path_heading_arrow_and_steering_wheels(car):
    result, rec = car
    run = result.runs["pid"]
    chassis = "/scene/pid/bodies/chassis"
    times, quats = rec.temporal(chassis, "Transform3D:quaternion")
    _, positions = rec.temporal(chassis, "Transform3D:translation")
    assert np.max(np.diff(times)) <= 1 / 30 + 1e-12
    for k in range(0, run.steps_done, 2):
        j = _at(times, run.time[k])
        forward = _rotation(quats[j][0]) @ [1, 0, 0]
        heading = math.atan2(forward[1], forward[0])
        # The measured heading came from the chassis_quat sensor during the run. Measured
        # difference 1.9e-8 rad (float32 storage); bound 1e-6, about 16 float32 ulps.
        assert heading == pytest.approx(run.loops["yaw"].measured[k], abs=1e-6)

    path = np.array(rec.static("/scene/pid/paths/chassis", "LineStrips3D:strips")[0])
    np.testing.assert_allclose(path[[0, -1]], np.array(positions)[[0, -1], 0], atol=1e-5)
    assert np.linalg.norm(path[-1] - path[0]) > 1.0  # the car went somewhere

    arrow_times, vectors = rec.temporal("/scene/pid/heading_setpoint", "Arrows3D:vectors")
    setpoints = set()
    for k in range(0, run.steps_done, 2):
        v = np.array(vectors[_at(arrow_times, run.time[k])][0])
        assert np.linalg.norm(v) == pytest.approx(4.0, rel=1e-6) and v[2] == 0.0
        assert math.atan2(v[1], v[0]) == pytest.approx(run.loops["yaw"].setpoint[k], abs=1e-6)
        setpoints.add(round(float(run.loops["yaw"].setpoint[k]), 6))
    assert len(setpoints) >= 3  # the arrow follows the piecewise heading commands

    # Steer angle of a wheel: its axle (body y) seen from the chassis.
    def steer(wheel: str) -> np.ndarray:
        _, wheel_quats = rec.temporal(f"/scene/pid/bodies/{wheel}", "Transform3D:quaternion")
        axles = [_rotation(c[0]).T @ _rotation(w[0]) @ [0, 1, 0] for c, w in zip(quats, wheel_quats)]
        return np.array([math.atan2(-a[0], a[1]) for a in axles])

    left, right = steer("wheel_front_left"), steer("wheel_front_right")
    frames = run.frames
    model = build_model("ackermann_car", result.model_params)
    knuckle = frames.qpos[:frames.count, model.jnt_qposadr[model.joint("steer_left").id]]
    np.testing.assert_allclose(left, knuckle, atol=1e-6)  # measured 4.5e-8 rad (float32 quaternions)
    assert np.max(np.abs(left)) > 0.3  # visibly steering: measured 0.62 rad
    turning_left = left > 0.2
    assert np.all(left[turning_left] > right[turning_left])  # Ackermann: the inner wheel turns more
    np.testing.assert_allclose(steer("wheel_rear_left"), 0.0, atol=1e-6)  # measured 3.2e-8 rad


def test_frames_of_a_blown_up_state_are_left_out(tmp_path):
    scenario = load_scenario("pan_tilt_paper", ["duration=0.1"])
    run = run_scenario(scenario, controllers=["pid"], frame_rate=30.0).runs["pid"]
    frames = run.frames
    frames.qpos[frames.count - 1] = np.nan  # as if the last step had exploded
    recorder = _recorder(tmp_path / "x.rrd", scenario, ["pid"], cameras=())
    recorder.log_run(run)
    recorder.close()
    times, _ = Recording(tmp_path / "x.rrd").temporal("/scene/pid/bodies/tilt_link", "Transform3D:quaternion")
    np.testing.assert_allclose(times, frames.time[:frames.count - 1], atol=1e-9)


# --------------------------------------------------------------------------- camera


def _pinhole(rec, entity) -> tuple[np.ndarray, list[float]]:
    matrix = np.array(rec.static(entity, "Pinhole:image_from_camera")[0]).reshape(3, 3).T  # column-major
    return matrix, rec.static(entity, "Pinhole:resolution")[0]


def _project(matrix, camera_xyzw, camera_pos, point) -> np.ndarray:
    """Pixel (u right, v down) of a world point, for a RUB camera pose."""
    right, up, back = _rotation(camera_xyzw).T @ (np.asarray(point) - np.asarray(camera_pos))
    return np.array([matrix[0, 2] + matrix[0, 0] * right / -back, matrix[1, 2] - matrix[1, 1] * up / -back])


def test_head_camera_has_a_pinhole_pose_and_jpeg_images(pan_tilt):
    _, rec = pan_tilt
    for controller in PAN_TILT_CONTROLLERS:
        entity = f"/scene/{controller}/cameras/head_cam"
        matrix, resolution = _pinhole(rec, entity)
        assert resolution == [640.0, 480.0]  # resolution="640 480"
        focal = 240.0 / math.tan(math.radians(22.5))  # fovy 45 deg
        np.testing.assert_allclose(matrix, [[focal, 0, 320], [0, focal, 240], [0, 0, 1]], rtol=1e-6)
        assert rec.static(entity, "Pinhole:camera_xyz") == \
            rr.components.ViewCoordinatesBatch(rr.ViewCoordinates.RUB).as_arrow_array().to_pylist()
        pose_times, _ = rec.temporal(entity, "Transform3D:quaternion")
        assert np.max(np.diff(pose_times)) <= 1 / 30 + 1e-12
        if camera_problem() is None:
            image_times, blobs = rec.temporal(f"{entity}/image", "EncodedImage:blob")
            _, media = rec.temporal(f"{entity}/image", "EncodedImage:media_type")
            assert np.max(np.diff(image_times)) <= 0.1 + 1e-9 and image_times[-1] >= 1.4
            assert set(m[0] for m in media) == {"image/jpeg"}
            assert bytes(blobs[0][0][:2]) == b"\xff\xd8"  # JPEG start-of-image


def camera_problem() -> str | None:
    try:
        camera.gl_context()
    except camera.RenderingUnavailable as error:
        return str(error)
    return None


@pytest.mark.slow
def test_rendered_target_sits_where_the_pinhole_projects_it_near_the_centre(pan_tilt):
    problem = camera_problem()
    if problem is not None:
        pytest.skip(f"offscreen rendering unavailable here: {problem}")
    from PIL import Image  # rerun-sdk's own dependency, used for its JPEG encoding

    _, rec = pan_tilt
    entity = "/scene/pid/cameras/head_cam"
    matrix, _ = _pinhole(rec, entity)
    pose_times, quats = rec.temporal(entity, "Transform3D:quaternion")
    _, positions = rec.temporal(entity, "Transform3D:translation")
    target_times, targets = rec.temporal("/scene/world/bodies/target", "Transform3D:translation")
    image_times, blobs = rec.temporal(f"{entity}/image", "EncodedImage:blob")
    centre = matrix[:2, 2]
    worst_fit = worst_offset = 0.0
    for t, blob in zip(image_times[8:], blobs[8:]):  # from 0.8 s: the target is well away from x=0
        image = np.asarray(Image.open(io.BytesIO(bytes(blob[0]))).convert("RGB")).astype(int)
        red = (image[..., 0] > 150) & (image[..., 1] < 80) & (image[..., 2] < 80)  # target_ball rgba 1 0 0
        assert red.sum() > 100  # a 0.15 m ball at 10 m covers about 200 pixels
        v, u = np.nonzero(red)
        blob_centre = np.array([u.mean(), v.mean()]) + 0.5  # pixel i spans [i, i + 1)
        j, k = _at(pose_times, t), _at(target_times, t)
        target = targets[k][0]
        projected = _project(matrix, quats[j][0], positions[j][0], target)
        worst_fit = max(worst_fit, float(np.linalg.norm(blob_centre - projected)))
        worst_offset = max(worst_offset, float(np.linalg.norm(blob_centre - centre)))
        # Where the target would be had the head not moved since t = 0.
        still = _project(matrix, quats[0][0], positions[0][0], target)
        assert np.linalg.norm(still - centre) > 80.0  # 83 px at 0.8 s
    # Measured: 0.76 px (shading darkens the ball's lower rim below the red threshold); margin 1.24 px.
    assert worst_fit < 2.0
    # Measured: 8.1 px for pid (its tracking error, <= 0.017 rad, x 579 px/rad); margin 6.9 px.
    # Untracked the target would be 85-128 px away.
    assert worst_offset < 15.0


def test_aim_point_lies_on_the_target_plane_near_the_target(pan_tilt):
    _, rec = pan_tilt
    times, points = rec.temporal("/scene/pid/aim_point", "Points3D:positions")
    target_times, targets = rec.temporal("/scene/world/bodies/target", "Transform3D:translation")
    for t, point in zip(times, points):
        target = np.array(targets[_at(target_times, t)][0])
        assert point[0][0] == pytest.approx(target[0], abs=1e-4)  # plane x = 10 m
        # Measured: 0.17 m (pid's 0.017 rad worst tracking error at 10 m); margin 0.13 m.
        assert np.linalg.norm(np.array(point[0]) - target) < 0.3


def test_recording_without_rendering_keeps_everything_else(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MUJOCO_GL", "disable")
    monkeypatch.setattr(camera, "_context", None)
    monkeypatch.setattr(camera, "_failure", None)
    scenario = load_scenario("pan_tilt_paper", ["duration=0.2"])
    run_scenario(scenario, ["pid"], out=tmp_path, recording=True)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ecpid: recording without camera images")
    rec = Recording(tmp_path / "pan_tilt_paper" / "recording.rrd")
    assert "/scene/pid/cameras/head_cam/image" not in rec.chunks
    _pinhole(rec, "/scene/pid/cameras/head_cam")
    rec.temporal("/scene/pid/bodies/tilt_link", "Transform3D:quaternion")
    rec.temporal(loop_entity("pan", "pid", "measured"), "Scalars:scalars")


# --------------------------------------------------------------------------- plots, blueprint, properties


def test_series_are_named_and_coloured_per_controller(pan_tilt):
    _, rec = pan_tilt
    colors = {}
    for i, controller in enumerate(PAN_TILT_CONTROLLERS):
        entity = loop_entity("pan", controller, "measured")
        assert rec.static(entity, "SeriesLines:names") == [controller]
        colors[controller] = rec.static(entity, "SeriesLines:colors")
        r, g, b = PALETTE[i]
        assert colors[controller] == [(r << 24) | (g << 16) | (b << 8) | 0xFF]
    assert len({c[0] for c in colors.values()}) == len(PAN_TILT_CONTROLLERS)
    gain = internal_entity("tilt", "ecpidunn_ref", "kp")
    assert rec.static(gain, "SeriesLines:names") == ["ecpidunn_ref kp"]
    rec.temporal(gain, "Scalars:scalars")


def blueprint_views(path) -> dict[str, dict]:
    """The views of a recording's final layout (the blueprint sent last: the one with the
    plot ranges), by display name, each ``{component: last value}``."""
    reader = rr.chunk.RrdReader(path)
    stores = []
    for store in reader.blueprints():
        entities = defaultdict(dict)
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            path_ = str(chunk.entity_path)
            for name in batch.schema.names:
                if ":" in name:
                    entities[path_][name] = batch.column(name).to_pylist()[-1]
        stores.append(entities)
    final = [e for e in stores if any("ScalarAxis:range" in c for c in e.values())]
    assert len(final) == 1, "one layout with plot ranges, sent when the run ended"
    entities = final[0]
    views = {}
    for path_, components in entities.items():
        if "ViewBlueprint:display_name" in components:
            view = {k: v[0] if isinstance(v, list) and len(v) == 1 else v for k, v in components.items()}
            for sub, more in entities.items():  # the view's properties live below it
                if sub.startswith(path_ + "/"):
                    view.update({k: v[0] if isinstance(v, list) and len(v) == 1 else v for k, v in more.items()})
            views[view["ViewBlueprint:display_name"]] = view
    return views


def test_blueprint_lays_out_scene_camera_loops_and_gains(pan_tilt):
    _, rec = pan_tilt
    views = blueprint_views(rec.path)
    kind = {name: (v["ViewBlueprint:class_identifier"], v["ViewBlueprint:space_origin"]) for name, v in views.items()}
    assert kind["3D scene"] == ("3D", "/scene")
    for controller in PAN_TILT_CONTROLLERS:  # one small camera view per controller
        assert kind[controller] == ("2D", f"/scene/{controller}/cameras/head_cam")
    assert kind["results"] == ("TextDocument", "/results") and kind["events"] == ("TextLog", "/events")
    for loop in ("pan", "tilt"):  # units in the titles (pan_tilt.xml: hinges in rad, motors in N m)
        for name in (f"{loop}: tracking (rad)", f"{loop}: error (rad)", f"{loop}: control (N m)", "kp (N m/rad)",
                     "ki (N m/(rad s))", "kd (N m s/rad)", "rho_p", "rho_i", "rho_d"):
            assert kind[name][0] == "TimeSeries"
    assert views["pan: tracking (rad)"]["PlotLegend:visible"] is True
    assert views["kp (N m/rad)"]["PlotLegend:visible"] is False  # small multiples: no legend


def test_car_view_follows_the_first_controllers_car(car):
    result, rec = car
    views = blueprint_views(rec.path)
    scene = views["3D scene (following the car)"]
    assert scene["ViewBlueprint:space_origin"] == "/scene/follow"
    times, follow = rec.temporal("/scene/follow", "Transform3D:translation")
    chassis_times, chassis = rec.temporal("/scene/pid/bodies/chassis", "Transform3D:translation")
    np.testing.assert_allclose(times, chassis_times)
    np.testing.assert_allclose(np.array(follow)[:, 0, :2], np.array(chassis)[:, 0, :2], atol=1e-5)
    assert np.all(np.array(follow)[:, 0, 2] == 0.0)  # translation only, on the ground
    assert np.ptp(np.array(follow)[:, 0, 0]) > 5.0  # it moves with the car: measured 9.8 m in 2 s from rest


def test_properties_explain_the_recording(pan_tilt):
    result, rec = pan_tilt
    assert rec.static("/__properties/scenario", "text")[0] == result.scenario.text
    assert rec.static("/__properties/scenario", "seed")[0] == result.seed
    assert rec.static("/__properties/scenario", "rerun_version")[0] == rr.__version__


def test_recorder_rejects_bad_rates(tmp_path):
    scenario = load_scenario("pan_tilt_paper")
    for argument, value in (("frame_rate", 0.0), ("camera_rate", -1.0), ("jpeg_quality", 0)):
        with pytest.raises(ValueError, match=argument):
            _recorder(tmp_path / "x.rrd", scenario, ["pid"], **{argument: value})
    assert not (tmp_path / "x.rrd").exists()  # refused before the file is opened


def test_a_file_is_written_after_each_controller_and_every_flush_bytes_of_series(tmp_path, monkeypatch):
    """Rerun queues what is sent faster than its file writer takes it: the recorder waits
    for the file after each controller, and whenever ``FLUSH_BYTES`` of series went out."""
    flushes, sends = [0], [0]
    flush, send = rr.RecordingStream.flush, Recorder._send

    def counted_flush(self, **options):
        flushes[0] += 1
        flush(self, **options)

    def counted_send(self, entity, time, values):
        sends[0] += len(values) > 0  # an empty series sends nothing
        send(self, entity, time, values)

    monkeypatch.setattr(rr.RecordingStream, "flush", counted_flush)
    monkeypatch.setattr(Recorder, "_send", counted_send)
    scenario = load_scenario("pan_tilt_paper", ["duration=0.2"])
    run_scenario(scenario, PAN_TILT_CONTROLLERS, out=tmp_path / "a", recording=True,
                 recording_options={"cameras": []})
    assert flushes[0] == len(PAN_TILT_CONTROLLERS) + 1  # and the one that closes the file
    flushes[0] = sends[0] = 0
    monkeypatch.setattr(recorder_module, "FLUSH_BYTES", 1)  # after every series
    run_scenario(scenario, ["pid"], out=tmp_path / "b", recording=True, recording_options={"cameras": []})
    assert sends[0] > 10 and flushes[0] == sends[0] + 2, (flushes[0], sends[0])
