"""Errors that the CLI turns into one clear line and exit status 2."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class ConfigError(Exception):
    """Bad user input: a scenario file, a ``--set`` override or a CLI argument.

    ``str(error)`` is the single line shown to the user:
    ``<source>: <key.path>: <message>``.
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.message = message
        self.source = source
        self.key = key
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = [p for p in (self.source, self.key) if p]
        return ": ".join([*parts, self.message])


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
