"""Rerun recordings of scenario runs (``recording.rrd``), optionally streamed live.

Entity paths are those of ``recording.paths``; each controller's series go out in bulk
(``send_columns``) when its run ends, never one log call per scalar. Plots show finite,
sane samples only (``recording.series``); what they leave out, and every divergence, is
an event line.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.recording.recorder``).
"""

from __future__ import annotations

import dataclasses
import sys
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ecpid.errors import ConfigError
from ecpid.files import WriteError
from ecpid.interrupts import InterruptShield
from ecpid.recording import camera as _camera
from ecpid.recording import scene as _scene
from ecpid.recording import series as _series
from ecpid.recording import summary as _summary
from ecpid.recording.blueprint import GAIN_SIGNALS, PlotLook, default_blueprint
from ecpid.recording.options import FRAME_RATE, SPAWN, check_view
from ecpid.recording.paths import (EVENTS, RESERVED_NAMES, RESULTS, TIMELINE, camera_entity, internal_entity,
                                   loop_entity, setpoint_entity)
from ecpid.resources import __version__, mujoco_version

LOOP_SERIES = ("setpoint", "measured", "error", "command", "applied")

CAMERA_RATE = 10.0  # Hz, at least: rendered camera images
# What an interrupted run's scene may still cost, so that the program ends within 2 s of
# one Ctrl-C whatever the camera and the run's length (benchmarks/bench_interrupt.py):
# camera images for this many wall seconds, an event saying from when the rest are
# missing, and about this many 3D frames (a frame is about 5 us to replay and send).
INTERRUPTED_RENDER_BUDGET = 0.25   # s
INTERRUPTED_SCENE_FRAMES = 50_000
JPEG_QUALITY = 80   # a 640x480 frame of the pan-tilt scene is about 10 kB at 80
FLUSH_BYTES = 8 * 2**20  # series sent to a file between waits for it to be written
_SETPOINT_STYLE = rr.SeriesLines(names="setpoint", colors=(0, 0, 0), widths=2.5)
_FOLLOW_EYE = (np.array([-22.0, -16.0, 12.0]), np.zeros(3))  # m, eye and target in the car's frame


class Recorder:
    """Streams one scenario run, all its controllers, into one ``.rrd`` file and/or a viewer.

    Built by the runner with the run's ``plant`` and the MuJoCo ``scene_plant`` whose
    bodies draw it (the plant itself, or the MJCF model of an ideal twin); ``controllers``
    are the ones that will run and ``internals[loop][controller]`` their internal signal
    names. ``path`` is the file (None: none); ``view`` streams live as each controller
    finishes, to a viewer spawned here (``"spawn"``) or at a gRPC URL. With ``scene`` the
    3D scene is recorded from each run's frames, captured at ``frame_rate`` Hz or faster
    (None without ``scene``); an ideal twin's states are posed through
    ``plant.scene_qpos``, one frame per control step. ``follow`` names the controller
    whose car the 3D view follows (default the first). ``cameras`` (default:
    ``camera.DEFAULT_CAMERAS`` for the model) are rendered offscreen at ``camera_rate``
    Hz or faster as JPEG of ``jpeg_quality``; where rendering is not available the rest
    is recorded and one line on stderr says so. An interrupted run's images are rendered
    for at most ``interrupted_render_budget`` wall seconds, and a Ctrl-C while a run's
    images render stops that rendering (then :meth:`log_run` raises KeyboardInterrupt,
    its run logged); either way an event says from when that run's images are missing.
    """

    def __init__(
        self,
        path: str | Path | None,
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
        follow: str | None = None,
        view: str | None = None,
        interrupted_render_budget: float = INTERRUPTED_RENDER_BUDGET,
    ):
        if not frame_rate > 0:
            raise ValueError(f"frame_rate must be > 0 Hz, got {frame_rate}")
        if not camera_rate > 0:
            raise ValueError(f"camera_rate must be > 0 Hz, got {camera_rate}")
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in [1, 100], got {jpeg_quality}")
        if not interrupted_render_budget >= 0:
            raise ValueError(f"interrupted_render_budget must be >= 0 s, got {interrupted_render_budget}")
        self.interrupted_render_budget = interrupted_render_budget
        self.scene_cuts: dict[str, _scene.SceneCut] = {}  # what each controller's scene left out
        self.controllers = list(controllers)
        if follow is not None and follow not in self.controllers:
            raise ConfigError(f"unknown controller '{follow}'; allowed: "
                              f"{', '.join(map(repr, self.controllers))}", argument="follow")
        reserved = [c for c in self.controllers if c in RESERVED_NAMES]
        if reserved:
            raise ConfigError(f"controller name '{reserved[0]}' is reserved in recordings "
                              f"({', '.join(RESERVED_NAMES)})", source=scenario.source, key="controllers")
        self.view = check_view(view)
        if path is None and view is None:
            raise ValueError("a Recorder needs a path, a view, or both")
        self.path = Path(path) if path is not None else None
        self.scenario = scenario
        self.follow = follow if follow is not None else self.controllers[0]
        self.internals = internals
        self.units = {name: (scene_plant.units.get(loop.measure, ""), scene_plant.units.get(loop.actuator, ""))
                      for name, loop in scenario.loops.items()}
        self.colors = _scene.controller_colors(self.controllers)
        self.frame_rate = frame_rate if scene else None
        self.scene = None
        self._plant = plant  # maps captured frames to the scene plant's MJCF poses
        self._scene_plant = scene_plant
        self._plots: dict[tuple[str, str], _series.PlotData] = defaultdict(_series.PlotData)
        self._notes: dict[str, str] = {}
        self._runs: dict[str, object] = {}
        self._setpoint_until = {loop: 0 for loop in scenario.loops}  # control steps logged
        self._unflushed = 0  # bytes of series sent since the file was last flushed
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
        try:
            if self.view is None:
                # The layout (about 250 kB in a file) is written once, when the recording
                # closes and the plot ranges are known.
                self.stream.save(self.path)
            else:
                sinks = [rr.FileSink(str(self.path))] if self.path is not None else []
                if self.view == SPAWN:
                    self.stream.spawn(connect=False)  # rerun's default port, 9876
                sinks.append(rr.GrpcSink() if self.view == SPAWN else rr.GrpcSink(self.view))
                self.stream.set_sinks(*sinks, default_blueprint=self._blueprint())
        except RuntimeError as error:  # Rerun's words for a file it cannot open
            if not str(error).startswith("Failed to create file"):
                raise
            reason = str(error).removeprefix("Failed to create file: ").split(", path:")[0]
            raise WriteError(f"cannot write {self.path}: {reason}") from None
        self.stream.send_recording_name(scenario.name)
        self.stream.send_property("scenario", rr.AnyValues(
            name=scenario.name, description=scenario.description, source=scenario.source,
            text=scenario.text, overrides=list(scenario.overrides) or None,
            overlays=list(scenario.overlays) or None, plant=scenario.plant,
            seed=scenario.seed, ecpid_version=__version__,
            mujoco_version=mujoco_version(), rerun_version=rr.__version__,
        ))
        for loop in scenario.loops:
            self.stream.log(setpoint_entity(loop), _SETPOINT_STYLE, static=True)
        if self.scene is not None:
            self.scene.log_root(self.stream)

    def _blueprint(self) -> rrb.Blueprint:
        s = self.scenario
        cameras, eye, follow = {}, None, False
        if self.scene is not None:
            model = self.scene.model
            cameras = {c: camera_entity(model, c, cam) for cam in self.scene.cameras[:1] for c in self.controllers}
            follow = self.scene.free_body is not None
            eye = (rrb.EyeControls3D(position=_FOLLOW_EYE[0], look_target=_FOLLOW_EYE[1]) if follow
                   else self._eye())
        plots = {key: PlotLook(data.axis_range(), data.legend_corner()) for key, data in self._plots.items()}
        return default_blueprint(list(s.loops), self.controllers, internals=self.internals, units=self.units,
                                 camera_entities=cameras, eye=eye, follow=follow, plots=plots,
                                 notes=self._notes)

    def _eye(self) -> rrb.EyeControls3D:
        """Look from behind-left and above at the model, a third of the way towards what
        the scenario moves (the target)."""
        scene = self.scene
        data = mujoco.MjData(scene.model)
        mujoco.mj_kinematics(scene.model, data)
        own = data.xpos[[*scene.fixed, *scene.moving.tolist()]] if scene.fixed or len(scene.moving) else np.zeros((1, 3))
        centre = 0.5 * (own.min(axis=0) + own.max(axis=0))
        ahead = data.xpos[scene.shared].mean(axis=0) - centre if len(scene.shared) else np.zeros(3)
        reach = max(5.0, float(np.linalg.norm(ahead)))
        return rrb.EyeControls3D(position=centre + reach * np.array([-0.45, -0.35, 0.25]),
                                 look_target=centre + 0.35 * ahead)

    def _log_styles(self, run, note: str) -> None:
        """Names and colours of the run's series (static), so plots overlay clearly."""
        color = self.colors.get(run.name, _scene.PALETTE[0])
        name = run.name
        for loop, trace in run.loops.items():
            styles = {
                "setpoint": rr.SeriesLines(names=f"setpoint ({name})", colors=(0, 0, 0), widths=1.0),
                "measured": rr.SeriesLines(names=f"{name}{note}", colors=color, widths=2.0),
                "error": rr.SeriesLines(names=f"{name}{note}", colors=color, widths=1.5),
                "command": rr.SeriesLines(names=f"{name}{note}", colors=color, widths=1.5),
                "applied": rr.SeriesPoints(names=f"{name} applied, where not the command", colors=color,
                                           markers="circle", marker_sizes=1.5),
            }
            for series, style in styles.items():
                self.stream.log(loop_entity(loop, name, series), style, static=True)
            for signal in trace.internal_names:
                self.stream.log(internal_entity(loop, name, signal),
                                rr.SeriesLines(names=f"{name} {signal}{note}", colors=color, widths=1.5),
                                static=True)

    def _send(self, entity: str, time: np.ndarray, values: np.ndarray) -> None:
        if len(values):
            self.stream.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=time)],
                                     columns=rr.Scalars.columns(scalars=np.ascontiguousarray(values)))
            self._unflushed += time.nbytes + values.nbytes
            if self._unflushed >= FLUSH_BYTES and self.view is None:
                self._flush()

    def _flush(self) -> None:
        """Wait until what was sent is in the file. Rerun queues what is sent faster than
        its file writer takes it: an hour of seven controllers queued 250 MiB a controller."""
        self.stream.flush()
        self._unflushed = 0

    def _log_series(self, run, note: str) -> list[tuple[str, float]]:
        """Send the run's plotted series; return ``(series, time)`` of those cut short."""
        n, name, diverged = run.steps_done, run.name, run.diverged
        cuts = []
        for loop in run.loops:
            trace = run.trimmed(loop)
            time = run.time[:n]
            bound = _series.absurd_bound(trace.limits)
            kept = {}
            for series in LOOP_SERIES:
                values = getattr(trace, series)
                k = _series.plotted_length(values, bound)
                if k < n:
                    cuts.append((f"{loop} {series}", float(time[k])))
                kept[series] = k
                if series != "applied":
                    self._send(loop_entity(loop, name, series), time[:k], values[:k])
            # Applied only where it is not the command: saturation, delay, actuator disturbances.
            k = min(kept["applied"], kept["command"])
            where = np.flatnonzero(_series.differs(trace.applied[:k], trace.command[:k], trace.limits))
            self._send(loop_entity(loop, name, "applied"), time[where], trace.applied[where])
            plots = self._plots
            plots[(loop, "tracking")].add(time[:kept["measured"]], trace.measured[:kept["measured"]],
                                          diverged=diverged)
            plots[(loop, "error")].add(time[:kept["error"]], trace.error[:kept["error"]], diverged=diverged)
            plots[(loop, "control")].add(time[:kept["command"]], trace.command[:kept["command"]],
                                         diverged=diverged)
            if len(where):
                plots[(loop, "control")].add(time[where], trace.applied[where], diverged=diverged)
            self._log_setpoint(loop, time[:kept["setpoint"]], trace.setpoint[:kept["setpoint"]])
            if diverged and kept["measured"]:
                k = kept["measured"] - 1
                entity = loop_entity(loop, name, "diverged")
                # The measured line's name: one legend entry for both.
                self.stream.log(entity, rr.SeriesPoints(names=f"{name}{note}", colors=self._color(name),
                                                        markers="cross", marker_sizes=8.0), static=True)
                self._send(entity, time[k:k + 1], trace.measured[k:k + 1])
            for j, signal in enumerate(trace.internal_names):
                values = np.ascontiguousarray(trace.internals[:, j])
                k = _series.plotted_length(values, bound)
                if k < n:
                    cuts.append((f"{loop} {signal}", float(time[k])))
                self._send(internal_entity(loop, name, signal), time[:k], values[:k])
                if signal in GAIN_SIGNALS:
                    plots[(loop, signal)].add(time[:k], values[:k], diverged=diverged)
        return cuts

    def _log_setpoint(self, loop: str, time: np.ndarray, values: np.ndarray) -> None:
        """The shared setpoint: only the control steps no earlier run logged."""
        done = self._setpoint_until[loop]
        if len(values) > done:
            self._send(setpoint_entity(loop), time[done:], values[done:])
            self._setpoint_until[loop] = len(values)
            self._plots[(loop, "tracking")].add(time[done:], values[done:], diverged=False,
                                                entry=done == 0)

    def _color(self, name: str) -> tuple[int, int, int]:
        return self.colors.get(name, _scene.PALETTE[0])

    def _event(self, at: float, text: str, level: str) -> None:
        self.stream.set_time(TIMELINE, duration=at)
        self.stream.log(EVENTS, rr.TextLog(text, level=level))
        self.stream.reset_time()

    def log_run(self, run, *, short: bool | None = None) -> None:
        """Send one controller's traces, its events, the results table so far and, if it has
        frames, its 3D scene, in bulk; live, the layout follows. ``short`` (default: the
        run was interrupted) keeps its images within ``interrupted_render_budget``. A
        Ctrl-C while the series, events and results are sent waits until they are, then
        acts as one while the images render: the scene goes without them and
        KeyboardInterrupt follows."""
        n = run.steps_done
        if n == 0:
            return
        note = f" (diverged at {_summary.time_text(run.diverged_at)})" if run.diverged else ""
        if note:
            self._notes[run.name] = note
        held_ctrl_c = False
        try:
            # A Ctrl-C waits until the series, events and results are sent: none half-sent.
            with InterruptShield():
                self._log_styles(run, note)
                self._log_events(run, self._log_series(run, note))
        except KeyboardInterrupt:  # then acts as one while the run's images render
            held_ctrl_c = True
        cut = None
        if self.scene is not None and run.frames is not None and run.frames.count:
            qpos = self._plant.scene_qpos(run.frames.qpos, self._scene_plant)
            if qpos is not run.frames.qpos:
                run = dataclasses.replace(run, frames=dataclasses.replace(run.frames, qpos=qpos))
            short = (run.interrupted if short is None else short) or held_ctrl_c
            budget = 0.0 if held_ctrl_c else self.interrupted_render_budget
            cut = self.scene.log_run(self.stream, run, self._color(run.name), follow=run.name == self.follow,
                                     render_budget=budget if short else None,
                                     max_frames=INTERRUPTED_SCENE_FRAMES if short else None)
        if cut is not None and short and not run.interrupted:  # short because of an earlier Ctrl-C
            cut = dataclasses.replace(cut, cause="ctrl-c")
        if cut is not None:
            self.scene_cuts[run.name] = cut
            at = cut.images_from if cut.images_from is not None else float(run.time[0])
            self._event(at, _summary.scene_cut_event(run.name, cut), rr.TextLogLevel.WARN)
        if self.view is not None:  # ranges and legends as they stand now
            self.stream.send_blueprint(self._blueprint(), make_active=True, make_default=True)
        else:  # the scene too is written before the next controller's series
            self._flush()
        if held_ctrl_c or (cut is not None and cut.cause == "ctrl-c" and not short):
            raise KeyboardInterrupt  # the Ctrl-C that stopped the rendering, for the runner

    def _log_events(self, run, cuts: list[tuple[str, float]]) -> None:
        """The run's events (diverged or interrupted, series ``cuts``) and the results
        table with it."""
        n = run.steps_done
        if run.diverged:
            self._event(run.diverged_at, _summary.divergence_event(run), rr.TextLogLevel.ERROR)
        elif run.interrupted:
            self._event(float(run.time[n - 1]), f"{run.name} interrupted at "
                        f"{_summary.time_text(float(run.time[n - 1]))}", rr.TextLogLevel.WARN)
        if cuts:
            self._event(min(t for _, t in cuts), _summary.cut_event(run.name, cuts, _series.ABSURD_FACTOR),
                        rr.TextLogLevel.WARN)
        self._runs[run.name] = run
        self.stream.log(RESULTS, rr.TextDocument(_summary.results_markdown(self.scenario, self._runs, self.units),
                                                 media_type=rr.MediaType.MARKDOWN), static=True)

    def camera_report(self) -> str | None:
        """One line on what the camera images cost (frames, seconds, the OpenGL renderer)
        and from when a run's images are missing, or None when none were rendered."""
        renderers = self.scene.renderers if self.scene is not None else []
        frames = sum(r.frames for r in renderers)
        missing = "".join(f"; {name}: {_summary.images_cut_text(cut)}" for name, cut in self.scene_cuts.items()
                          if cut.images_from is not None)
        if not frames and not missing:
            return None
        seconds = sum(r.seconds for r in renderers)
        software = any(r.software for r in renderers)
        kind = "software OpenGL" if software else "OpenGL"
        return (f"camera: {frames} frames rendered in {seconds:.1f} s on {kind} "
                f"({renderers[0].gl_renderer}, MUJOCO_GL={renderers[0].backend})" + missing
                + ("; --camera off skips them, --camera RATE sets their rate (Hz)" if software else ""))

    def close(self) -> None:
        """Send the final layout (ranges and legends from all runs), flush and finalise (safe
        to call twice)."""
        if self.stream is not None:
            if self.view is None:  # live, the layout went out after each controller
                self.stream.send_blueprint(self._blueprint(), make_active=True, make_default=True)
            self.stream.flush()
            self.stream.disconnect()
            self.stream = None
        if self.scene is not None:
            self.scene.close()
