"""Opening a recording: find the ``.rrd``, and the ``rerun`` command lines of the
viewer shipped with rerun-sdk (native, or served to a browser on localhost)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from ecpid.errors import ConfigError

WEB_PORT = 9090   # the web viewer's HTTP port (Rerun's default)
GRPC_PORT = 9876  # the gRPC port the web viewer streams the recording from


def resolve_recording(path: str | Path) -> Path:
    """The ``.rrd`` file ``path`` names: a file, or a run folder holding ``recording.rrd``."""
    path = Path(path)
    if path.is_dir():
        path = path / "recording.rrd"
    if not path.is_file():
        raise ConfigError("no recording here (expected an .rrd file or a run folder holding "
                          "recording.rrd)", source=str(path))
    return path


def has_display() -> bool:
    """Whether a native window can open: always on macOS and Windows, X11 or Wayland on Linux."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_command(*args: str) -> list[str]:
    """Command line running the ``rerun`` program of the installed rerun-sdk."""
    return [sys.executable, "-m", "rerun_cli", *args]


def web_command(recording: Path, *, port: int = WEB_PORT, grpc_port: int = GRPC_PORT) -> list[str]:
    """``rerun`` serving ``recording`` to a browser on localhost only."""
    return rerun_command(str(recording), "--web-viewer", "--bind", "127.0.0.1",
                         "--web-viewer-port", str(port), "--port", str(grpc_port))


def web_url(port: int = WEB_PORT, grpc_port: int = GRPC_PORT) -> str:
    """Address of the web viewer, told where to stream the recording from."""
    return f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy"
