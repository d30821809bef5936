"""Errors that the CLI turns into one clear line and exit status 2."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class ConfigError(Exception):
    """Bad user input: a scenario file, an override or an argument of a library call.

    ``str(error)`` is the single line shown to the user:
    ``<source>: <key.path>: <message>``. ``key`` names a scenario key; ``argument``
    instead names the keyword argument of the library call at fault (``jobs``,
    ``seeds``), which the CLI shows as its flag (``--jobs``).
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None,
                 argument: str | None = None):
        self.message = message
        self.source = source
        self.key = key
        self.argument = argument
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = [p for p in (self.source, self.key or self.argument) if p]
        return ": ".join([*parts, self.message])


class Interrupted(KeyboardInterrupt):
    """A Ctrl-C that stopped a study (a sweep, a tuning) or a finished run's recording,
    saying what it had stored: ``saved``, one line such as ``12 of 20 runs are stored in
    runs/x-sweep/runs``. Still a KeyboardInterrupt, for callers that only stop."""

    def __init__(self, saved: str):
        super().__init__(saved)
        self.saved = saved


def suggest(name: str, choices: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for a close spelling, else ``""``."""
    by_lower = {str(c).lower(): str(c) for c in choices}  # "Kp" still finds "kp"
    close = difflib.get_close_matches(str(name).lower(), list(by_lower), n=1, cutoff=0.6)
    return f" (did you mean '{by_lower[close[0]]}'?)" if close else ""


def one_of(choices: Iterable[str]) -> str:
    """Human-readable list of allowed values: ``'a', 'b' or 'c'``."""
    items = [f"'{c}'" for c in sorted(choices)]
    if not items:
        return "none"
    if len(items) == 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " or " + items[-1]


def argument_error(name: str, error: ValueError) -> ConfigError:
    """A check's ``ValueError`` ("jobs must be ...") as a ConfigError on argument ``name``."""
    return ConfigError(str(error).removeprefix(f"{name} "), argument=name)


def checked(name: str, check, *args, argument: str | None = None):
    """``check(name, *args)`` (one of ``ecpid.checks``), its ValueError as a ConfigError on
    ``argument`` (default ``name``)."""
    try:
        return check(name, *args)
    except ValueError as error:
        raise argument_error(argument or name, error) from None


def from_ctrl_c(error: BaseException) -> bool:
    """Whether ``error`` is a Ctrl-C or was raised by one: an extension module whose
    initialisation a Ctrl-C interrupts (MuJoCo's, through pybind11) raises ImportError
    from the KeyboardInterrupt."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return True
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return False
