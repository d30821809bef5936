"""``ecpid view``: the hint without a display, a missing recording, and ``--web`` on localhost."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

from ecpid.__main__ import main
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A short recording (no camera images): the run folder and its ``recording.rrd``."""
    out = tmp_path_factory.mktemp("view")
    run_scenario(load_scenario("pan_tilt_paper", ["duration=0.2"]), ["pid"], out=out, recording=True,
                 recording_options={"cameras": ()})
    return out / "pan_tilt_paper" / "recording.rrd"


def test_view_without_display_says_how(recording, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    folder = os.path.dirname(recording)
    assert main(["view", folder]) == 1
    said = capsys.readouterr()
    assert "ecpid view --web" in said.err and "http://127.0.0.1:9090" in said.err and not said.out  # not output
    assert main(["view", os.path.join(folder, "missing.rrd")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.rrd: no recording here" in err[0]


@pytest.mark.parametrize("name, content", [("README.md", b"# ecpid\n"), ("empty.rrd", b"")])
def test_view_of_a_file_that_is_no_recording_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, name, content):
    monkeypatch.setenv("DISPLAY", ":0")  # the check comes before any viewer would start
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("started the viewer"))
    path = tmp_path / name
    path.write_bytes(content)
    for extra in ([], ["--web"]):
        assert main(["view", *extra, str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"ecpid: error: {path}: not a Rerun recording (.rrd files start with 'RRF'); "
                       "give a recording.rrd or a run folder holding one"]


@pytest.mark.parametrize("ports, said", [
    (["--port", "-1"], "--port: must be a port number in 1..65535 (got -1)"),
    (["--grpc-port", "70000"], "--grpc-port: must be a port number in 1..65535 (got 70000)"),
    (["--port", "9557", "--grpc-port", "9557"], "--grpc-port: the web viewer and its data stream need two ports"),
])
def test_bad_ports_are_one_line_before_any_viewer_starts(recording, monkeypatch, capsys, ports, said):
    monkeypatch.setattr(subprocess, "Popen", lambda *a, **k: pytest.fail("started the viewer"))
    assert main(["view", "--web", str(recording), *ports]) == 2  # Rerun's refusal was its usage block
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"ecpid: error: {said}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_view_web_serves_the_recording_on_localhost(recording):
    port, grpc_port = _free_port(), _free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "ecpid", "view", "--web", str(recording),
         "--port", str(port), "--grpc-port", str(grpc_port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline, status = time.monotonic() + 30.0, None
        while time.monotonic() < deadline and status is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as response:
                    status = response.status
            except OSError:
                assert process.poll() is None, "ecpid view --web exited early"
                time.sleep(0.25)
        assert status == 200
    finally:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=10)
