"""ecpid.recording.viewer: finding the ``.rrd`` and the viewer's command lines."""

import sys

import pytest

from ecpid.errors import ConfigError
from ecpid.recording.viewer import (GRPC_PORT, WEB_PORT, has_display, rerun_command, resolve_recording,
                                    web_command, web_url)


def test_resolve_recording_takes_a_file_or_a_run_folder(tmp_path):
    rrd = tmp_path / "run" / "recording.rrd"
    rrd.parent.mkdir()
    rrd.write_bytes(b"RRF2 and the rest")
    assert resolve_recording(rrd) == rrd and resolve_recording(str(rrd.parent)) == rrd
    rrd.write_bytes(b"# a README")
    with pytest.raises(ConfigError, match="not a Rerun recording"):
        resolve_recording(rrd)
    for missing in (tmp_path, tmp_path / "other.rrd"):
        with pytest.raises(ConfigError, match="no recording here") as info:
            resolve_recording(missing)
        assert info.value.source is not None


def test_has_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for platform, expected in (("darwin", True), ("win32", True), ("linux", False)):
        monkeypatch.setattr(sys, "platform", platform)
        assert has_display() is expected
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert has_display()


def test_web_viewer_binds_to_localhost_and_is_told_where_the_data_is(tmp_path):
    command = web_command(tmp_path / "r.rrd", port=8001, grpc_port=8002)
    # The rerun binary itself (not the python wrapper, which would outlive a stop signal).
    assert command[0] == rerun_command()[0] and command[0].endswith("rerun_cli/rerun")
    assert command[1] == str(tmp_path / "r.rrd")
    assert "--web-viewer" in command and command[command.index("--bind") + 1] == "127.0.0.1"
    assert command[command.index("--web-viewer-port") + 1] == "8001"
    assert command[command.index("--port") + 1] == "8002"
    assert web_url(8001, 8002) == "http://127.0.0.1:8001/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A8002%2Fproxy"
    assert web_url() == web_url(WEB_PORT, GRPC_PORT)
