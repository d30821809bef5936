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


#: Cells where a number cannot stand, the same in every table, each explained under it
#: (``legend``): a response that never got there, a diverged run, a metric that does
#: not apply.
NEVER = "never"
DIVERGED = "div"
NOT_APPLICABLE = "n/a"
SYMBOLS = {
    NEVER: "did not reach 90 % of the step (rise_time) or stay within 2 % of it (settling_time) "
           "before the run ended",
    DIVERGED: "the controller diverged, so the run has no metrics",
    NOT_APPLICABLE: "no setpoint step in this loop, so step metrics do not apply",
}


def metric_text(value, *, step: bool, unit: str = "") -> str:
    """A metric's value as a table shows it: four digits with ``unit``, or for no value
    (None or NaN) ``never`` if it is a step metric (``step``: it never rose or settled),
    ``-`` otherwise."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return NEVER if step else format_number(None)
    return format_number(value, unit)


def legend(rows: Sequence[Sequence[str]]) -> str:
    """One line explaining the symbols (``SYMBOLS``) that ``rows`` use, in the form
    ``never: ...; div: ...``; empty when they use none."""
    cells = {str(c).split(" ", 1)[0] for row in rows for c in row}
    return "; ".join(f"{symbol}: {meaning}" for symbol, meaning in SYMBOLS.items() if symbol in cells)


def with_unit(name: str, unit: str) -> str:
    """A column header with its unit: ``rms_error (rad)``; ``name`` alone without one."""
    return f"{name} ({unit})" if unit else name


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
    """A tqdm bar on stderr; ``delay``: only work longer than that shows one. Shown only
    where stderr is a terminal: a bar redraws itself with carriage returns, which a log
    file or a pipe would keep as noise."""
    from tqdm import tqdm  # only work that shows progress pays for its import

    shown = enabled and stream_is_terminal(sys.stderr)
    return tqdm(total=total, initial=initial, desc=desc, unit=unit, delay=delay, leave=leave,
                disable=not shown, file=sys.stderr, dynamic_ncols=True)


def stream_is_terminal(stream) -> bool:
    """Whether ``stream`` is an interactive terminal (False for files, pipes, captures)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False
