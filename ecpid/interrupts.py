"""Holding a Ctrl-C back while something must not be cut in the middle, then raising it."""

from __future__ import annotations

import signal
import threading


class InterruptShield:
    """Holds a Ctrl-C back inside ``with`` blocks, then raises it as KeyboardInterrupt
    when the outermost block ends (unless it ends by an exception); ``pending`` says
    whether one came. Only the main thread can hold signals; elsewhere the shield does
    nothing.

    Users: a study's database writes (a KeyboardInterrupt inside a SQLite transaction
    can leave the connection locked, and the clean-up would then wait on it) and a
    recording's series (one cut in the middle would be left half-sent, unsaid).
    """

    def __init__(self):
        self.depth = 0
        self.pending = False

    def __enter__(self):
        if self.depth == 0 and threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._hold)
        self.depth += 1
        return self

    def _hold(self, signum, frame):
        self.pending = True

    def __exit__(self, *exc):
        self.depth -= 1
        if self.depth == 0 and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, self._previous)
            if self.pending and exc[0] is None:
                self.pending = False
                raise KeyboardInterrupt
        return False
