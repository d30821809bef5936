"""The text a recording carries: its results table (markdown) and its event lines.

The table holds the numbers of ``results.json`` in the one number format
(``text.format_number``, four significant digits) with their units, and says why a
number is missing in the words of the CLI's table (``sim.results.metric_cell``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ecpid.analysis.units import metric_unit
from ecpid.sim.results import metric_cell
from ecpid.text import format_number, legend

#: Metrics in the table, with their column titles.
TABLE_METRICS = (("rise_time", "rise"), ("settling_time", "settling"), ("overshoot_pct", "overshoot"),
                 ("rms_error", "RMS error"), ("max_abs_error", "max abs error"),
                 ("control_rms", "control RMS"), ("saturated_fraction", "saturated fraction"))


def time_text(seconds: float) -> str:
    """A time on the timeline as it is shown: ``0.16 s``."""
    return f"{format_number(seconds)} s"


def status(run) -> str:
    """How a run ended: ``no`` (not diverged), ``interrupted``, or ``at T s: reason``."""
    if run.diverged:
        return f"diverged at {time_text(run.diverged_at)}: {run.reason}"
    return "interrupted" if run.interrupted else "no"


def divergence_event(run) -> str:
    """The event line of a diverged run."""
    return f"{run.name} diverged at {time_text(run.diverged_at)}: {run.reason}"


def cut_event(name: str, cuts: Sequence[tuple[str, float]], factor: float) -> str:
    """The event line naming the series of controller ``name`` that stop early in the plots,
    each with the time (s) of its first sample left out."""
    where = ", ".join(f"{series} from {time_text(t)}" for series, t in cuts)
    return (f"{name}: not plotted after their first non-finite value or one beyond {factor:.0e} "
            f"x the actuator limit: {where}")


def ordinal(n: int) -> str:
    """``2nd``, ``3rd``, ``11th``, ``21st``."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def images_cut_text(cut) -> str:
    """The camera images a :class:`~ecpid.recording.scene.SceneCut` left out, in words."""
    return f"{cut.images_left} camera images from {time_text(cut.images_from)} on were not rendered ({cut.why})"


def scene_cut_text(cut) -> str:
    """What a :class:`~ecpid.recording.scene.SceneCut` left out, in words."""
    parts = [images_cut_text(cut)] if cut.images_from is not None else []
    if cut.every > 1:
        parts.append(f"the 3D scene keeps every {ordinal(cut.every)} frame besides those with an image "
                     "(the run was interrupted)")
    return "; ".join(parts)


def scene_cut_event(name: str, cut) -> str:
    """The event line of what controller ``name``'s scene left out."""
    return f"{name}: {scene_cut_text(cut)}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def results_markdown(scenario, runs: Mapping[str, object], units: Mapping[str, tuple[str, str]]) -> str:
    """The results table of ``runs`` (``ControllerRun``\\ s with metrics) as markdown, in the
    words of the CLI's table (``never``, ``div``, ``n/a``, explained under it);
    ``units[loop]`` is ``(signal unit, control unit)``."""
    header = ["controller", "loop", *(title for _, title in TABLE_METRICS), "diverged"]
    lines = [f"## {_cell(scenario.name)} (seed {scenario.seed}, plant {scenario.plant})", "",
             _cell(scenario.description), "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    rows = []
    for name, run in runs.items():
        for loop in run.metrics:
            signal_unit, control_unit = units.get(loop, ("", ""))
            cells = [metric_cell(run, loop, m, metric_unit(m, signal_unit, control_unit)) for m, _ in TABLE_METRICS]
            rows.append([name, loop, *cells, status(run)])
            lines.append("| " + " | ".join(_cell(c) for c in rows[-1]) + " |")
    explained = legend(rows)
    lines += ["", "The numbers of results.json, four significant digits; `-` no value"
              + (f"; {explained}" if explained else "") + "."]
    return "\n".join(lines)
