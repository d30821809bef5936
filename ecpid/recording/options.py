"""What a run checks and sizes before it records, without importing Rerun (about 0.5 s):
the scene's capture rate and where a live stream may go."""

from __future__ import annotations

import re

from ecpid.errors import ConfigError

FRAME_RATE = 30.0   # Hz, at least: 3D scene frames
SPAWN = "spawn"     # ``view``: start a Rerun viewer on this machine and stream to it
_GRPC_URL = re.compile(r"^rerun(\+https?)?://[^/\s]+/proxy$")


def check_view(view: str | None, *, argument: str = "view") -> str | None:
    """``view`` if it is None, ``"spawn"`` or a Rerun gRPC URL; else a ConfigError naming ``argument``."""
    if view is None or view == SPAWN or (isinstance(view, str) and _GRPC_URL.match(view)):
        return view
    raise ConfigError(f"must be {'' if argument == 'connect' else repr(SPAWN) + ' or '}a Rerun gRPC URL "
                      f"such as rerun+http://127.0.0.1:9876/proxy (got {view!r})", argument=argument)
