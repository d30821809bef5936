"""Rerun recordings of scenario runs (``recording.rrd``).

Entity paths are those of ``recording.paths``; each controller's series go out in bulk
(``send_columns``) when its run ends, never one log call per scalar.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.recording.recorder``).
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ecpid.recording import camera as _camera
from ecpid.recording import scene as _scene
from ecpid.recording.blueprint import default_blueprint
from ecpid.recording.paths import TIMELINE, body_entity, camera_entity, internal_entity, loop_entity
from ecpid.resources import __version__, mujoco_version
LOOP_SERIES = ("setpoint", "measured", "error", "command", "applied")

FRAME_RATE = 30.0   # Hz, at least: 3D scene frames
CAMERA_RATE = 10.0  # Hz, at least: rendered camera images
JPEG_QUALITY = 80   # a 640x480 frame of the pan-tilt scene is about 10 kB at 80


class Recorder:
    """Streams one scenario run, all its controllers, into one ``.rrd`` file.

    Built by the runner with the run's ``plant`` and the MuJoCo ``scene_plant`` whose
    bodies draw it (the plant itself, or the MJCF model of an ideal twin); ``controllers``
    are the ones that will run and ``internals[loop][controller]`` their internal signal
    names. With ``scene`` the 3D scene is recorded from each run's frames, captured at
    ``frame_rate`` Hz or faster (None without ``scene``); an ideal twin's states are
    posed through ``plant.scene_qpos``, one frame per control step. ``cameras``
    (default: ``camera.DEFAULT_CAMERAS`` for the model) are rendered offscreen at
    ``camera_rate`` Hz or faster as JPEG of ``jpeg_quality``; where rendering is not
    available the rest is recorded and one line on stderr says so.
    """

    def __init__(
        self,
        path: str | Path,
        scenario,
        plant,
        scene_plant,
        *,
        controllers: Sequence[str],
        internals: Mapping[str, Mapping[str, Sequence[str]]],
        scene: bool = True,
        frame_rate: float = FRAME_RATE,
        cameras: Sequence[str] | None = None,
        camera_rate: float = CAMERA_RATE,
        jpeg_quality: int = JPEG_QUALITY,
    ):
        if not frame_rate > 0:
            raise ValueError(f"frame_rate must be > 0 Hz, got {frame_rate}")
        if not camera_rate > 0:
            raise ValueError(f"camera_rate must be > 0 Hz, got {camera_rate}")
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in [1, 100], got {jpeg_quality}")
        self.path = Path(path)
        self.scenario = scenario
        self.controllers = list(controllers)
        self.internals = internals
        self.colors = _scene.controller_colors(self.controllers)
        self.frame_rate = frame_rate if scene else None
        self.scene = None
        self._plant = plant  # maps captured frames to the scene plant's MJCF poses
        self._scene_plant = scene_plant
        if scene:
            if cameras is None:
                cameras = _camera.DEFAULT_CAMERAS.get(scenario.model, ())
            # Frames are counted in the scenario's timesteps (ideal: control periods).
            self.scene = _scene.SceneRecorder(scene_plant.model, scenario, timestep=scenario.timestep,
                                              cameras=cameras, camera_rate=camera_rate,
                                              jpeg_quality=jpeg_quality)
            if self.scene.render_problem:
                print(f"ecpid: recording without camera images: {self.scene.render_problem}",
                      file=sys.stderr)

        self.stream = rr.RecordingStream("ecpid", recording_id=f"{scenario.name}-seed{scenario.seed}",
                                         send_properties=True)
        self.stream.save(self.path, default_blueprint=self._blueprint())
        self.stream.send_recording_name(scenario.name)
        self.stream.send_property("scenario", rr.AnyValues(
            name=scenario.name, description=scenario.description, source=scenario.source,
            text=scenario.text, overrides=list(scenario.overrides) or None,
            overlays=list(scenario.overlays) or None, plant=scenario.plant,
            seed=scenario.seed, ecpid_version=__version__,
            mujoco_version=mujoco_version(), rerun_version=rr.__version__,
        ))
        if self.scene is not None:
            self.scene.log_root(self.stream)

    def _blueprint(self) -> rrb.Blueprint:
        s = self.scenario
        internals = self.internals
        cameras, eye = {}, None
        if self.scene is not None:
            model = self.scene.model
            cameras = {f"{model.camera(cam).name} ({c})": camera_entity(model, c, cam)
                       for cam in self.scene.cameras for c in self.controllers}
            eye = self._eye()
        return default_blueprint(list(s.loops), self.controllers, internals=internals,
                                 camera_entities=cameras, eye=eye)

    def _eye(self) -> rrb.EyeControls3D:
        """Look at the model from behind-left and above; follow a free-flying body."""
        model = self.scene.model
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        points = data.xpos[1:] if model.nbody > 1 else np.zeros((1, 3))
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        span = max(5.0, float(np.max(points.max(axis=0) - points.min(axis=0))))
        tracked = self.scene.free_body
        return rrb.EyeControls3D(
            position=centre + span * np.array([-0.9, -0.9, 0.6]), look_target=centre,
            tracking_entity=(body_entity(model, self.controllers[0], tracked)
                             if tracked is not None else None))

    def _log_styles(self, run) -> None:
        """Names and colours of the run's series (static), so plots overlay clearly."""
        color = self.colors.get(run.name, _scene.PALETTE[0])
        first = run.name == self.controllers[0]
        light = tuple(int(c + 0.5 * (255 - c)) for c in color)
        for loop, trace in run.loops.items():
            styles = {
                "setpoint": rr.SeriesLines(names="setpoint" if first else f"setpoint ({run.name})",
                                           colors=(200, 200, 200), widths=1.5),
                "measured": rr.SeriesLines(names=run.name, colors=color, widths=2.0),
                "error": rr.SeriesLines(names=run.name, colors=color, widths=1.5),
                "command": rr.SeriesLines(names=f"{run.name} command", colors=light, widths=1.0),
                "applied": rr.SeriesLines(names=f"{run.name} applied", colors=color, widths=2.0),
            }
            for series, style in styles.items():
                self.stream.log(loop_entity(loop, run.name, series), style, static=True)
            for signal in trace.internal_names:
                self.stream.log(internal_entity(loop, run.name, signal),
                                rr.SeriesLines(names=f"{run.name} {signal}", colors=color, widths=1.5),
                                static=True)

    def log_run(self, run) -> None:
        """Send one controller's traces and, if it has frames, its 3D scene, in bulk."""
        n = run.steps_done
        if n == 0:
            return
        self._log_styles(run)
        time = [rr.TimeColumn(TIMELINE, duration=run.time[:n])]
        for loop in run.loops:
            trace = run.trimmed(loop)
            for series in LOOP_SERIES:
                self.stream.send_columns(loop_entity(loop, run.name, series), indexes=time,
                                         columns=rr.Scalars.columns(scalars=getattr(trace, series)))
            for j, signal in enumerate(trace.internal_names):
                self.stream.send_columns(internal_entity(loop, run.name, signal), indexes=time,
                                         columns=rr.Scalars.columns(
                                             scalars=np.ascontiguousarray(trace.internals[:, j])))
        if self.scene is not None and run.frames is not None and run.frames.count:
            qpos = self._plant.scene_qpos(run.frames.qpos, self._scene_plant)
            if qpos is not run.frames.qpos:
                run = dataclasses.replace(run, frames=dataclasses.replace(run.frames, qpos=qpos))
            self.scene.log_run(self.stream, run, self.colors.get(run.name, _scene.PALETTE[0]))

    def camera_report(self) -> str | None:
        """One line on what the camera images cost (frames, seconds, the OpenGL renderer),
        or None when none were rendered."""
        renderers = self.scene.renderers if self.scene is not None else []
        frames = sum(r.frames for r in renderers)
        if not frames:
            return None
        seconds = sum(r.seconds for r in renderers)
        software = any(r.software for r in renderers)
        kind = "software OpenGL" if software else "OpenGL"
        return (f"camera: {frames} frames rendered in {seconds:.1f} s on {kind} "
                f"({renderers[0].gl_renderer}, MUJOCO_GL={renderers[0].backend})"
                + ("; --camera off skips them, --camera RATE sets their rate (Hz)" if software else ""))

    def close(self) -> None:
        """Flush and finalise the file (safe to call twice)."""
        if self.stream is not None:
            self.stream.flush()
            self.stream.disconnect()
            self.stream = None
        if self.scene is not None:
            self.scene.close()
