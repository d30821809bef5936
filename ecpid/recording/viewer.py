"""Opening a recording: find the ``.rrd``, and the ``rerun`` command lines of the
viewer shipped with rerun-sdk (native, or served to a browser on localhost)."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
from pathlib import Path

from ecpid.errors import ConfigError

WEB_PORT = 9090   # the web viewer's HTTP port (Rerun's default)
GRPC_PORT = 9876  # the gRPC port the web viewer streams the recording from
RRD_MAGIC = b"RRF"  # how every .rrd file begins (then a format version: RRF2 for rerun-sdk 0.41)


def resolve_recording(path: str | Path) -> Path:
    """The ``.rrd`` file ``path`` names: a file, or a run folder holding ``recording.rrd``."""
    path = Path(path)
    if path.is_dir():
        path = path / "recording.rrd"
    if not path.is_file():
        raise ConfigError("no recording here (expected an .rrd file or a run folder holding "
                          "recording.rrd)", source=str(path))
    try:
        with path.open("rb") as file:
            magic = file.read(len(RRD_MAGIC))
    except OSError as error:
        raise ConfigError(f"cannot read: {error.strerror}", source=str(path)) from None
    if magic != RRD_MAGIC:
        raise ConfigError("not a Rerun recording (.rrd files start with 'RRF'); give a recording.rrd "
                          "or a run folder holding one", source=str(path))
    return path


def start(command: list[str]) -> subprocess.Popen:
    """Start ``command`` as a child that ends when this process ends, however it ends: on
    Linux the kernel signals it when its parent dies (``PR_SET_PDEATHSIG``)."""
    return subprocess.Popen(command, preexec_fn=_die_with_parent if sys.platform == "linux" else None)


def wait(child: subprocess.Popen) -> int:
    """Wait for ``child``; if this wait is interrupted (Ctrl-C, SIGTERM, SIGHUP), stop
    the child first (terminate, then kill after 5 s) and pass the interruption on."""
    try:
        return child.wait()
    except BaseException:
        child.terminate()
        try:
            child.wait(timeout=5)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        raise


def _die_with_parent() -> None:  # runs in the child between fork and exec
    import ctypes  # only there, and only on Linux

    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG


def has_display() -> bool:
    """Whether a native window can open: always on macOS and Windows, X11 or Wayland on Linux."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_command(*args: str) -> list[str]:
    """Command line running the ``rerun`` program of the installed rerun-sdk: its binary
    itself where it can be found, so that the process ecpid starts is the viewer (a
    wrapper would leave the viewer running when it is stopped)."""
    spec = importlib.util.find_spec("rerun_cli")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        binary = Path(folder) / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if binary.is_file() and os.access(binary, os.X_OK):
            return [str(binary), *args]
    return [sys.executable, "-m", "rerun_cli", *args]


def web_command(recording: Path, *, port: int = WEB_PORT, grpc_port: int = GRPC_PORT) -> list[str]:
    """``rerun`` serving ``recording`` to a browser on localhost only."""
    return rerun_command(str(recording), "--web-viewer", "--bind", "127.0.0.1",
                         "--web-viewer-port", str(port), "--port", str(grpc_port))


def web_url(port: int = WEB_PORT, grpc_port: int = GRPC_PORT) -> str:
    """Address of the web viewer, told where to stream the recording from."""
    return f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy"
