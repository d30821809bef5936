"""Holding a Ctrl-C back while something must not be cut in the middle, then raising it."""

from __future__ import annotations

import signal
import threading


class InterruptShield:
    """Holds a Ctrl-C back inside ``with`` blocks, then raises it as KeyboardInterrupt
    when the outermost block ends (unless it ends by an exception, which then goes on
    alone); ``pending`` says whether one came. It holds only where a Ctrl-C would raise KeyboardInterrupt: in the
    main thread (the only one that can hold signals) with Python's default handler. A
    SIGINT that is ignored, or has a handler of someone else's, is left to it.

    Users: a study's database writes (a KeyboardInterrupt inside a SQLite transaction
    can leave the connection locked, and the clean-up would then wait on it) and a
    recording's series (one cut in the middle would be left half-sent, unsaid).
    """

    def __init__(self):
        self.depth = 0
        self.pending = False
        self._holding = False

    def __enter__(self):
        if self.depth == 0:
            self._holding = (threading.current_thread() is threading.main_thread()
                             and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
            if self._holding:
                signal.signal(signal.SIGINT, self._hold)
        self.depth += 1
        return self

    def _hold(self, signum, frame):
        self.pending = True

    def __exit__(self, *exc):
        self.depth -= 1
        if self.depth == 0 and self._holding:
            signal.signal(signal.SIGINT, signal.default_int_handler)
            pending, self.pending = self.pending, False  # an exception's exit drops it
            if pending and exc[0] is None:
                raise KeyboardInterrupt
        return False
