"""``ecpid view``: open a recording in the Rerun viewer shipped with rerun-sdk.

``ecpid view PATH`` starts the native viewer where there is a display, and otherwise
prints how to look at the recording; ``ecpid view --web PATH`` serves it to a
browser on this machine (http://127.0.0.1:PORT) until Ctrl-C.
"""

from __future__ import annotations

import argparse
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


def cmd_view(args) -> int:
    recording = resolve_recording(args.path)
    if args.web:
        print(f"serving {recording} at {web_url(args.port, args.grpc_port)} (Ctrl-C to stop)", flush=True)
        return subprocess.call(web_command(recording, port=args.port, grpc_port=args.grpc_port))
    if not has_display():
        print(f"ecpid: no display to open the viewer on. To look at {recording}:\n"
              f"  in a browser:   ecpid view --web {args.path}   (then open {web_url(args.port, args.grpc_port)};\n"
              f"                  over ssh forward both ports: ssh -L {args.port}:127.0.0.1:{args.port} "
              f"-L {args.grpc_port}:127.0.0.1:{args.grpc_port} HOST)\n"
              f"  elsewhere:      copy the file to a machine with a display and run "
              f"`rerun {recording.name}` (pip install 'rerun-sdk==0.41.*')")
        return 1
    return subprocess.call(rerun_command(str(recording)))


def add_view_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``ecpid view`` on the CLI's subparsers."""
    p = subparsers.add_parser("view", help="open a recording in the Rerun viewer (or serve it with --web)")
    p.add_argument("path", metavar="PATH", help="recording.rrd, or a run folder such as runs/pan_tilt_paper")
    p.add_argument("--web", action="store_true", help="serve the recording to a browser on localhost")
    p.add_argument("--port", type=int, default=WEB_PORT, help=f"web viewer HTTP port (default {WEB_PORT})")
    p.add_argument("--grpc-port", type=int, default=GRPC_PORT,
                   help=f"port the web viewer streams data from (default {GRPC_PORT})")
    p.set_defaults(handler=cmd_view)
    return p
