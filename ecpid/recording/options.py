"""What a run checks and sizes before it records, without importing Rerun (about 0.5 s):
the scene's capture rate and where a live stream may go."""

from __future__ import annotations

import re
import socket
from urllib.parse import urlsplit

from ecpid.errors import ConfigError

FRAME_RATE = 30.0   # Hz, at least: 3D scene frames
SPAWN = "spawn"     # ``view``: start a Rerun viewer on this machine and stream to it
_GRPC_URL = re.compile(r"^rerun(\+https?)?://[^/\s]+/proxy$")
#: Seconds a live view's viewer has to accept a connection before the run is refused.
CONNECT_TIMEOUT_S = 2.0


def check_view(view: str | None, *, argument: str = "view") -> str | None:
    """``view`` if it is None, ``"spawn"`` or a Rerun gRPC URL; else a ConfigError naming ``argument``."""
    if view is None or view == SPAWN or (isinstance(view, str) and _GRPC_URL.match(view)):
        return view
    raise ConfigError(f"must be {'' if argument == 'connect' else repr(SPAWN) + ' or '}a Rerun gRPC URL "
                      f"such as rerun+http://127.0.0.1:9876/proxy (got {view!r})", argument=argument)


def check_live_view(view: str | None, *, argument: str = "view") -> str | None:
    """:func:`check_view`, and for a URL a ConfigError naming ``argument`` unless something
    accepts a connection at its host and port within ``CONNECT_TIMEOUT_S``: Rerun's stream
    would otherwise wait for a viewer that is not there, and its final flush for ever.
    Called once where a run starts (the recorder checks only the form)."""
    view = check_view(view, argument=argument)
    if view is None or view == SPAWN:
        return view
    parts = urlsplit(view.removeprefix("rerun+"))
    try:
        port = parts.port or (443 if parts.scheme == "https" else 80)
        with socket.create_connection((parts.hostname, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except (OSError, ValueError) as error:
        reason = getattr(error, "strerror", None) or str(error) or type(error).__name__
        raise ConfigError(f"no Rerun viewer answers at {view} ({reason}); start one there (`rerun`, which "
                          "listens on port 9876) or leave the live view out", argument=argument) from None
    return view
