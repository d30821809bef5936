"""``ecpid run --view / --connect / --follow``: bad values refused up front, and a live
stream that carries what the file carries."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import warnings

import pytest
import rerun as rr

import ecpid


@pytest.mark.parametrize("args, flag", [
    (["--follow", "nobody"], "--follow"),
    (["--connect", "http://127.0.0.1:9876"], "--connect"),
])
def test_bad_live_options_stop_with_one_line(ecpid, args, flag, tmp_path):
    done = ecpid("run", "pan_tilt_paper", "--duration", "0.1", "--out", str(tmp_path), *args)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and flag in lines[0], done.stderr
    assert not (tmp_path / "pan_tilt_paper" / "results.json").exists()  # refused before running


def test_connect_to_where_no_viewer_listens_stops_with_one_line(ecpid, tmp_path):
    """Rerun's stream would wait for the viewer for ever (its final flush never returns)."""
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"  # closed again: nothing listens there
    done = ecpid("run", "pan_tilt_paper", "--duration", "0.1", "--out", str(tmp_path), "--connect", url)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert "--connect" in lines[0] and url in lines[0] and "no Rerun viewer answers" in lines[0]
    assert not (tmp_path / "pan_tilt_paper" / "results.json").exists()  # refused before running


def test_a_run_streamed_to_where_no_viewer_listens_is_refused_before_it_starts(tmp_path):
    """The library's own check (the command line makes it first, naming --connect)."""
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    with pytest.raises(ecpid.ConfigError) as raised:
        ecpid.run(ecpid.load_scenario("pan_tilt_paper", {"duration": 0.1}), ["pid"], out=tmp_path, view=url)
    assert raised.value.argument == "view" and "no Rerun viewer answers" in raised.value.message
    assert not list(tmp_path.iterdir())  # refused before its folder was made


def test_view_without_a_display_says_what_to_do(ecpid, monkeypatch, tmp_path):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    done = ecpid("run", "pan_tilt_paper", "--duration", "0.1", "--out", str(tmp_path), "--view")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "--view" in lines[0] and "--connect" in lines[0]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_connect_streams_the_recording_to_a_viewer_as_the_run_goes(tmp_path):
    port = _free_port()
    received = tmp_path / "received.rrd"
    # A Rerun server that saves what it receives, as a viewer would show it.
    server = subprocess.Popen([sys.executable, "-m", "rerun_cli", "--port", str(port), "--save", str(received)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        for _ in range(100):
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        done = subprocess.run([sys.executable, "-m", "ecpid", "run", "pan_tilt_paper", "--duration", "0.3",
                               "--controllers", "pid,ecpidunn", "--out", str(tmp_path), "--no-record",
                               "--connect", f"rerun+http://127.0.0.1:{port}/proxy"],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        time.sleep(1.0)
    finally:
        os.killpg(server.pid, signal.SIGINT)  # the server writes its file out on Ctrl-C
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
    assert not (tmp_path / "pan_tilt_paper" / "recording.rrd").exists()  # live only
    results = json.loads((tmp_path / "pan_tilt_paper" / "results.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a streamed file has no footer
        chunks = list(rr.chunk.RrdReader(received).stream().to_chunks())
    measured = [v for c in chunks if str(c.entity_path) == "/loops/pan/pid/measured" and not c.is_static
                for row in c.to_record_batch().column("Scalars:scalars").to_pylist() for v in row]
    assert len(measured) == results["controllers"]["pid"]["steps"] == 30
    events = [t for c in chunks if str(c.entity_path) == "/events"
              for row in c.to_record_batch().column("TextLog:text").to_pylist() for t in row]
    assert any(e.startswith("ecpidunn diverged at") for e in events)
    assert any(str(c.entity_path) == "/results" for c in chunks)
    assert any(str(c.entity_path).startswith("/scene/pid/bodies") for c in chunks)
