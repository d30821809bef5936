"""Seeded randomness: one independent, stable stream per named component of a run."""

from __future__ import annotations

import zlib

import numpy as np


def derive_seed(seed: int, *names: str) -> int:
    """A stable 32-bit seed for one named component of a run (noise, a network...).

    Independent components get independent streams, and adding one component does
    not change the streams of the others.
    """
    words = [seed & 0xFFFFFFFF, seed >> 32, *(zlib.crc32(n.encode()) for n in names)]
    return int(np.random.SeedSequence(words).generate_state(1)[0])
