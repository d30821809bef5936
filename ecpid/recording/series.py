"""What the plots show of a run: finite, sane samples only, the axis range they need and
the legend corner that hides the least of them.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.recording.recorder``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: A sample beyond this many actuator-limit magnitudes is absurd and not plotted.
ABSURD_FACTOR = 1e6
#: Legend corners in the order preferred on a tie (Rerun's default first).
CORNERS = ("RightBottom", "RightTop", "LeftTop", "LeftBottom")
_PAD = 0.05            # of the span, added above and below the data
_LEGEND_WIDTH = 0.3    # of the plot, about what a legend of controller names takes
_LEGEND_ROW = 0.07     # of the plot height per legend entry
_KEEP = 400            # samples per series kept to place legends


def absurd_bound(limits: tuple[float, float]) -> float:
    """Largest plotted magnitude for a loop with actuator ``limits`` (inf without finite limits)."""
    finite = [abs(v) for v in limits if math.isfinite(v)]
    scale = max(finite, default=0.0)
    return ABSURD_FACTOR * scale if scale > 0 else math.inf


def plotted_length(values: np.ndarray, bound: float) -> int:
    """How many leading samples are plotted: up to the first non-finite one or one beyond
    ``bound`` in magnitude (nothing after it, so a line never bridges a hole)."""
    bad = np.flatnonzero(~(np.isfinite(values) & (np.abs(values) <= bound)))
    return int(bad[0]) if len(bad) else len(values)


class PlotData:
    """The samples one plot shows, gathered as runs arrive: their range over the controllers
    that did not diverge (or over all, if every one did) and a thinned copy for legends."""

    def __init__(self):
        self._ranges: dict[bool, list[float]] = {}  # diverged -> [low, high]
        self._samples: list[tuple[np.ndarray, np.ndarray]] = []
        self.entries = 0  # legend entries

    def add(self, time: np.ndarray, values: np.ndarray, *, diverged: bool, entry: bool = True) -> None:
        """Add one series (``time`` s, ``values`` all plotted, so finite)."""
        self.entries += entry
        if len(values) == 0:
            return
        low, high = float(values.min()), float(values.max())
        known = self._ranges.setdefault(diverged, [low, high])
        known[0], known[1] = min(known[0], low), max(known[1], high)
        step = max(1, len(values) // _KEEP)
        # Copies: a view would keep the whole series alive (an hour of a run's internal
        # signals, copied out of its trace to be sent, is 3 MB a series).
        self._samples.append((time[::step].copy(), values[::step].copy()))

    def axis_range(self) -> tuple[float, float] | None:
        """The y range to show (padded), or None for the viewer's own autoscale."""
        span = self._ranges.get(False) or self._ranges.get(True)
        if span is None:
            return None
        low, high = span
        pad = _PAD * (high - low) if high > low else max(abs(high), 1.0) * _PAD
        return low - pad, high + pad

    def legend_corner(self) -> str:
        """The corner whose legend-sized box holds the fewest samples inside the axis range."""
        y_range = self.axis_range()
        if y_range is None or not self._samples:
            return CORNERS[0]
        t_end = max(float(t[-1]) for t, _ in self._samples if len(t)) or 1.0
        t = np.concatenate([s[0] for s in self._samples]) / t_end
        y = (np.concatenate([s[1] for s in self._samples]) - y_range[0]) / (y_range[1] - y_range[0])
        width, height = _LEGEND_WIDTH, min(0.6, _LEGEND_ROW * max(self.entries, 1))
        right, top = t > 1.0 - width, y > 1.0 - height
        left, bottom = t < width, y < height
        covered = {"RightBottom": right & bottom, "RightTop": right & top,
                   "LeftTop": left & top, "LeftBottom": left & bottom}
        return min(CORNERS, key=lambda c: int(covered[c].sum()))


def differs(applied: np.ndarray, command: np.ndarray, limits: Sequence[float]) -> np.ndarray:
    """Where the applied control is not the command (saturation, delay, actuator
    disturbances): beyond a billionth of the actuator range, or of 1 without finite limits."""
    low, high = limits
    span = high - low if math.isfinite(high - low) and high > low else 1.0
    return np.abs(applied - command) > 1e-9 * span
