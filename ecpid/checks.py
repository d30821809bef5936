"""Argument checks shared by every layer: each returns the cleaned value or raises
``ValueError`` naming the argument (the scenario loader turns it into a ConfigError)."""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable


def check_finite(name: str, value: float) -> float:
    """``value`` as a finite float, or ``ValueError`` naming ``name``."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def check_positive(name: str, value: float) -> float:
    """``value`` as a finite float > 0, or ``ValueError`` naming ``name``."""
    value = check_finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return value


def check_positive_int(name: str, value) -> int:
    """``value`` as an int >= 1 (numpy's integers too; bools refused), or ``ValueError``
    naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be a positive integer (got {value!r})")
    return int(value)


def check_seed(name: str, value) -> int:
    """``value`` as a seed: an integer in [0, 2**63) (bools refused; the scenario's own
    bound), or ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= value < 2**63:
        raise ValueError(f"{name} must be an integer in [0, 2**63) (got {value!r})")
    return int(value)


def check_seeds(name: str, seeds) -> list[int]:
    """``seeds`` (an iterable) as a list of distinct seeds, each as :func:`check_seed`
    takes it, or ``ValueError`` naming ``name``."""
    out: dict[int, None] = {}  # in order, and a repeat found at once
    for value in seeds:
        try:
            seed = check_seed(name, value)
        except ValueError:
            raise ValueError(f"{name} must hold integers in [0, 2**63) (got {value!r})") from None
        if seed in out:
            raise ValueError(f"{name} repeats a seed ({seed})")
        out[seed] = None
    return list(out)


def check_folder_name(name: str, value: str) -> str:
    """``value`` as the name of one folder (not empty, ``.`` or ``..``; no ``/`` or
    ``\\``), or ``ValueError`` naming ``name``."""
    if not value or value in (".", "..") or any(c in value for c in "/\\"):
        raise ValueError(f"{name} must be a plain folder name (got '{value}')")
    return value


def check_limits(name: str, limits) -> tuple[float, float] | None:
    """An optional ``(low, high)`` pair with low < high; ``None`` passes through."""
    if limits is None:
        return None
    try:
        low, high = limits
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair, got {limits!r}") from None
    low, high = float(low), float(high)
    if math.isnan(low) or math.isnan(high) or not low < high:
        raise ValueError(f"{name} must satisfy low < high, got {limits!r}")
    return (low, high)


def check_choice(name: str, value, choices: Iterable[str]) -> str:
    """``value`` if it is one of ``choices``, else ``ValueError`` listing them."""
    choices = tuple(choices)
    if value not in choices:
        allowed = ", ".join(f"'{c}'" for c in choices)
        raise ValueError(f"unknown {name} {value!r}; allowed: {allowed}")
    return value

