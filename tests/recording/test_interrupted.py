"""One Ctrl-C ends the recording promptly: the images rendered so far, an event and a dark
frame saying from when the rest are missing, and the rest of the run recorded.

Behaviour only (the 2 s bound is measured by ``benchmarks/bench_interrupt.py``): the
interrupt is raised in-process, from the progress callback or from the renderer.
"""

from __future__ import annotations

import json
import signal

import mujoco
import numpy as np
import pyarrow.parquet as pq
import pytest

import ecpid.cli.run
import ecpid.experiment.runner as runner
from ecpid.cli.parser import run_commands
from ecpid.errors import Interrupted
from ecpid.experiment.runner import run_scenario
from ecpid.files import WriteError
from ecpid.recording import camera, recorder
from ecpid.recording.recorder import Recorder
from ecpid.recording.scene import quat_rows
from ecpid.recording.summary import ordinal
from ecpid.sim.scenario import load_scenario

from tests.recording.test_recorder import Recording, camera_problem

IMAGE = "/scene/{}/cameras/head_cam/image"

needs_rendering = pytest.mark.skipif(camera_problem() is not None, reason=f"no rendering: {camera_problem()}")


@pytest.fixture
def ctrl_c_in_pids_series(monkeypatch, sigint_handler):
    """The user presses Ctrl-C (Python's default handler) while pid's series go out: at the
    recorder's third send."""
    sigint_handler(signal.default_int_handler)
    real, sent = Recorder._send, [0]

    def send(self, entity, time, values):
        sent[0] += 1
        if sent[0] == 3:
            signal.raise_signal(signal.SIGINT)
        real(self, entity, time, values)

    monkeypatch.setattr(Recorder, "_send", send)


def _interrupt_after(steps: int):
    """A progress callback that raises Ctrl-C once ``steps`` control steps have run."""
    done = [0]

    def progress(n: int) -> None:
        done[0] += n
        if done[0] >= steps:
            raise KeyboardInterrupt

    return progress


def _events(rec: Recording) -> list[str]:
    return [text[0] for text in rec.temporal("/events", "TextLog:text")[1]]


@needs_rendering
def test_an_interrupted_run_keeps_its_scene_and_says_from_when_images_are_missing(tmp_path):
    scenario = load_scenario("pan_tilt_paper", ["duration=2.0"])
    said = []
    # A budget of 0 s: not one image of the interrupted run is rendered (as when a long
    # run is interrupted: its images would take minutes).
    result = run_scenario(scenario, ["pid", "pid_aw"], out=tmp_path, recording=True, notify=said.append,
                          recording_options={"interrupted_render_budget": 0.0},
                          progress=_interrupt_after(100))
    run = result.runs["pid"]
    # The controllers run in lockstep: both stopped at the same step.
    assert result.interrupted and run.interrupted and list(result.runs) == ["pid", "pid_aw"]
    assert result.runs["pid_aw"].interrupted and result.runs["pid_aw"].steps_done == run.steps_done
    assert json.loads((tmp_path / "pan_tilt_paper" / "results.json").read_text())["interrupted"] is True
    rec = Recording(tmp_path / "pan_tilt_paper" / "recording.rrd")
    # The 3D scene is all there, frame by frame, up to where the run stopped.
    pose_times, _ = rec.temporal("/scene/pid/bodies/tilt_link", "Transform3D:quaternion")
    assert pose_times[-1] == pytest.approx(run.frames.time[run.frames.count - 1])
    # The camera: one dark frame at 0 s, labelled, and no rendered image.
    image_times, _ = rec.temporal(IMAGE.format("pid"), "EncodedImage:blob")
    assert list(image_times) == [0.0]
    labels = rec.temporal("/scene/pid/cameras/head_cam/images_missing", "Points2D:labels")[1]
    assert labels == [["pid: no images from 0 s (the run was interrupted)"]]
    assert any(e.startswith("pid: ") and "camera images from 0 s on were not rendered (the run was interrupted)"
               in e for e in _events(rec))
    assert any("camera images from 0 s on were not rendered" in line for line in said)
    assert "saving the recording of what ran..." in said


@needs_rendering
def test_ctrl_c_while_a_finished_run_renders_stops_the_rendering_and_the_run(tmp_path, monkeypatch):
    scenario = load_scenario("pan_tilt_paper", ["duration=1.0"])
    real, calls = camera.CameraRenderer.render, [0]

    def render(self, data):
        calls[0] += 1
        if calls[0] == 4:  # the user presses Ctrl-C while the 4th image renders
            raise KeyboardInterrupt
        return real(self, data)

    monkeypatch.setattr(camera.CameraRenderer, "render", render)
    said = []
    with pytest.raises(KeyboardInterrupt):  # the program ends, as Ctrl-C asks
        run_scenario(scenario, ["pid", "pid_aw"], out=tmp_path, recording=True, notify=said.append)
    # Both had finished (lockstep): the results are whole and not interrupted.
    doc = json.loads((tmp_path / "pan_tilt_paper" / "results.json").read_text())
    assert doc["interrupted"] is False and [c["steps"] for c in doc["controllers"].values()] == [100, 100]
    rec = Recording(tmp_path / "pan_tilt_paper" / "recording.rrd")
    image_times, _ = rec.temporal(IMAGE.format("pid"), "EncodedImage:blob")
    # Three images (0, 0.1, 0.2 s), then the dark frame where the 4th would be.
    np.testing.assert_allclose(image_times, [0.0, 0.1, 0.2, 0.3], atol=1e-9)
    assert any("camera images from 0.3 s on were not rendered (Ctrl-C stopped their rendering)" in e
               for e in _events(rec))
    pose_times, _ = rec.temporal("/scene/pid/bodies/tilt_link", "Transform3D:quaternion")
    assert pose_times[-1] == pytest.approx(1.0)  # the poses go on to the end
    # pid_aw, recorded after the Ctrl-C, has its scene but no rendered image.
    image_times, _ = rec.temporal(IMAGE.format("pid_aw"), "EncodedImage:blob")
    assert list(image_times) == [0.0] and calls[0] == 4
    pose_times, _ = rec.temporal("/scene/pid_aw/bodies/tilt_link", "Transform3D:quaternion")
    assert pose_times[-1] == pytest.approx(1.0)
    assert "recording: Ctrl-C; the controllers not yet recorded are saved without their images" in said


def test_a_long_interrupted_run_keeps_a_thinned_3d_scene(tmp_path, monkeypatch):
    monkeypatch.setattr(recorder, "INTERRUPTED_SCENE_FRAMES", 10)
    scenario = load_scenario("pan_tilt_paper", ["duration=2.0"])
    result = run_scenario(scenario, ["pid"], out=tmp_path, recording=True, progress=_interrupt_after(100),
                          recording_options={"cameras": ()})
    frames = result.runs["pid"].frames
    rec = Recording(tmp_path / "pan_tilt_paper" / "recording.rrd")
    pose_times, _ = rec.temporal("/scene/pid/bodies/tilt_link", "Transform3D:quaternion")
    every = -(-frames.count // 10)
    np.testing.assert_allclose(pose_times, frames.time[:frames.count:every], atol=1e-9)
    assert f"pid: the 3D scene keeps every {ordinal(every)} frame besides those with an image (the run was " \
           "interrupted)" in _events(rec)
    assert [ordinal(n) for n in (1, 2, 3, 4, 11, 12, 13, 21, 22, 111)] == [
        "1st", "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd", "111th"]


def test_running_out_of_memory_while_recording_says_what_is_saved_in_one_error(tmp_path, monkeypatch):
    """An hour's run has its results by then: they are kept, and the error says so."""
    logged = []

    def log_run(self, run, short=None):
        if logged:
            raise MemoryError  # as numpy's replay of a long run's scene can
        logged.append(run.name)

    monkeypatch.setattr(recorder.Recorder, "log_run", log_run)
    s = load_scenario("pan_tilt_step", {"duration": 0.2})
    with pytest.raises(WriteError) as raised:
        run_scenario(s, ["pid", "pid_aw"], out=tmp_path, recording=True, recording_options={"cameras": ()})
    folder = tmp_path / "pan_tilt_step"
    results = folder / "results.json"
    assert str(raised.value) == (f"out of memory while recording 'pid_aw' into {folder / 'recording.rrd'}, "
                                 f"which holds the controllers before it; the results are saved: {results}; "
                                 "--no-record runs without a recording")
    assert set(json.loads(results.read_text())["controllers"]) == {"pid", "pid_aw"}


def test_quaternions_of_rotation_matrices_match_mujoco():
    rng = np.random.default_rng(0)
    quats = rng.normal(size=(2000, 4))
    quats[:4] = np.eye(4)  # the four branches' extremes: w, x, y, z alone
    quats[4:8] = -np.eye(4)
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    matrices = np.empty((len(quats), 9))
    for matrix, quat in zip(matrices, quats):
        mujoco.mju_quat2Mat(matrix, quat)
    ours = quat_rows(matrices)  # xyzw
    same = np.abs(np.sum(ours * quats[:, [1, 2, 3, 0]], axis=1))  # |cos| of the half angle between them
    np.testing.assert_allclose(same, 1.0, atol=1e-12)


def test_ctrl_c_while_the_series_are_sent_waits_for_them_then_stops_the_images(tmp_path, ctrl_c_in_pids_series):
    scenario = load_scenario("pan_tilt_paper", ["duration=1.0"])
    said = []
    with pytest.raises(Interrupted) as stop:  # a KeyboardInterrupt that says what is saved
        run_scenario(scenario, ["pid", "pid_aw"], out=tmp_path, recording=True, notify=said.append)
    results = tmp_path / "pan_tilt_paper" / "results.json"
    assert stop.value.saved == f"the run had finished and its results are saved to {results}; its recording " \
                               "was cut short"
    assert not json.loads(results.read_text())["interrupted"]
    rec = Recording(tmp_path / "pan_tilt_paper" / "recording.rrd")
    for name in ("pid", "pid_aw"):  # every series whole, the one cut by the Ctrl-C too
        for loop in ("pan", "tilt"):
            times, _ = rec.temporal(f"/loops/{loop}/{name}/measured", "Scalars:scalars")
            assert len(times) == 100 and times[-1] == pytest.approx(0.99)
        image_times, _ = rec.temporal(IMAGE.format(name), "EncodedImage:blob")
        assert list(image_times) == [0.0]  # the dark frame only: no image was rendered
    assert any("pid: " in e and "Ctrl-C stopped their rendering" in e for e in _events(rec))
    assert "recording: Ctrl-C; the controllers not yet recorded are saved without their images" in said


def test_the_command_says_a_finished_run_is_saved_when_its_recording_is_interrupted(tmp_path, capsys,
                                                                                    ctrl_c_in_pids_series):
    """It said "interrupted while setting up pan_tilt_paper: nothing of it was run"."""
    argv = ["run", "pan_tilt_paper", "--set", "duration=0.5", "--controllers", "pid,pid_aw", "--out", str(tmp_path),
            "--quiet"]
    with pytest.raises(SystemExit) as exit_:
        run_commands([ecpid.cli.run], argv)
    assert exit_.value.code == 130
    err = capsys.readouterr().err.splitlines()
    assert err[-1] == (f"ecpid: pan_tilt_paper interrupted: the run had finished and its results are saved to "
                       f"{tmp_path / 'pan_tilt_paper' / 'results.json'}; its recording was cut short")


def test_ctrl_c_while_the_files_are_written_waits_for_them_then_records_without_images(tmp_path, monkeypatch,
                                                                                      sigint_handler):
    """The traces and the recording were lost, and the command said nothing of it had run."""
    sigint_handler(signal.default_int_handler)
    real = runner.write_parquet

    def write_parquet(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)  # the user presses Ctrl-C as the traces are written
        real(*args, **kwargs)

    monkeypatch.setattr(runner, "write_parquet", write_parquet)
    scenario = load_scenario("pan_tilt_paper", ["duration=1.0"])
    said = []
    with pytest.raises(Interrupted) as stop:
        run_scenario(scenario, ["pid", "pid_aw"], out=tmp_path, recording=True, notify=said.append)
    folder = tmp_path / "pan_tilt_paper"
    assert stop.value.saved == (f"the run had finished and its results are saved to {folder / 'results.json'}; "
                                "its recording was cut short")
    assert pq.read_table(folder / "traces.parquet").num_rows == 2 * 2 * 100  # whole: controllers x loops x steps
    assert said[0] == "recording: Ctrl-C; the controllers are saved without their images"
    rec = Recording(folder / "recording.rrd")
    for name in ("pid", "pid_aw"):
        times, _ = rec.temporal(f"/loops/pan/{name}/measured", "Scalars:scalars")
        assert len(times) == 100
        image_times, _ = rec.temporal(IMAGE.format(name), "EncodedImage:blob")
        assert list(image_times) == [0.0]  # the dark frame only
