"""Angles (rad): wrapping to one turn.

Two conventions, each kept where results were computed with it (they differ at +-pi and
in the last bit, and a spinning car amplifies a last-bit difference): ``wrap_angle`` for
errors, ``wrap_to_pi`` for the car's heading increments."""

from __future__ import annotations

import math

_TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """``angle`` (rad) mapped into (-pi, pi]."""
    return math.pi - ((math.pi - angle) % _TWO_PI)


def wrap_to_pi(angle: float) -> float:
    """``angle`` (rad) mapped into [-pi, pi)."""
    return (angle + math.pi) % _TWO_PI - math.pi
