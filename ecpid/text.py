"""Plain-text output: the one number format, the one table layout, the one progress bar."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence


def format_number(value, unit: str = "", missing: str = "-") -> str:
    """Four significant digits (``missing`` for None, ``NaN`` for NaN), with ``unit``."""
    if value is None:
        return missing
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    if isinstance(value, str):
        return value
    return f"{value:.4g}" + (f" {unit}" if unit else "")


def layout_table(header: Sequence[str], rows: Sequence[Sequence[str]], *, rule: bool = True) -> str:
    """Columns left-aligned to their widest cell, two spaces apart; a dashed rule under
    the header unless ``rule=False``."""
    table = [[str(c) for c in header], *([str(c) for c in row] for row in rows)]
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in table]
    if rule:
        lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def progress_bar(total: int, desc: str, *, unit: str, delay: float = 2.0, leave: bool = False,
                 initial: int = 0, enabled: bool = True):
    """A tqdm bar on stderr; ``delay``: only work longer than that shows one."""
    from tqdm import tqdm  # only work that shows progress pays for its import

    return tqdm(total=total, initial=initial, desc=desc, unit=unit, delay=delay, leave=leave,
                disable=not enabled, file=sys.stderr, dynamic_ncols=True)
