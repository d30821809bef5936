"""``ecpid view``: open a recording in the Rerun viewer.

``ecpid view PATH`` starts the native viewer where there is a display, and otherwise
prints how to look at the recording; ``--web`` serves it to a browser on this machine
until Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys

from ecpid.errors import ConfigError
from ecpid.recording.viewer import (GRPC_PORT, WEB_PORT, has_display, rerun_command, resolve_recording, start,
                                    wait, web_command, web_url)


def cmd_view(args) -> int:
    recording = resolve_recording(args.path)  # a file that is no recording is refused here
    for argument, port in (("port", args.port), ("grpc_port", args.grpc_port)):
        if not 1 <= port <= 65535:  # checked here: Rerun's own refusal names its flags, in a usage block
            raise ConfigError(f"must be a port number in 1..65535 (got {port})", argument=argument)
    if args.web and args.port == args.grpc_port:
        raise ConfigError(f"the web viewer and its data stream need two ports (both {args.port})",
                          argument="grpc_port")
    if args.web:
        print(f"serving {recording} at {web_url(args.port, args.grpc_port)} (Ctrl-C to stop)", flush=True)
        return wait(start(web_command(recording, port=args.port, grpc_port=args.grpc_port)))
    if not has_display():
        print(f"ecpid: no display to open the viewer on. To look at {recording}:\n"
              f"  in a browser:   ecpid view --web {args.path}   (then open {web_url(args.port, args.grpc_port)};\n"
              f"                  over ssh forward both ports: ssh -L {args.port}:127.0.0.1:{args.port} "
              f"-L {args.grpc_port}:127.0.0.1:{args.grpc_port} HOST)\n"
              f"  elsewhere:      copy the file to a machine with a display and run "
              f"`rerun {recording.name}` (pip install 'rerun-sdk==0.41.*')", file=sys.stderr)
        return 1
    return wait(start(rerun_command(str(recording))))


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``ecpid view`` on the CLI's subparsers."""
    p = subparsers.add_parser("view", help="open a recording in the Rerun viewer (or serve it with --web)")
    p.add_argument("path", metavar="PATH", help="recording.rrd, or a run folder such as runs/pan_tilt_paper")
    p.add_argument("--web", action="store_true", help="serve the recording to a browser on localhost")
    p.add_argument("--port", type=int, default=WEB_PORT, help=f"web viewer HTTP port (default {WEB_PORT})")
    p.add_argument("--grpc-port", type=int, default=GRPC_PORT,
                   help=f"port the web viewer streams data from (default {GRPC_PORT})")
    p.set_defaults(handler=cmd_view)
    return p
