"""A study's files, written into ``<out>/<study>/``.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.studies.tune.outputs``).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ecpid.files import write_atomic
from ecpid.sim.loading import toml_value

#: Metrics of the default-versus-tuned comparison, per loop.
COMPARISON_METRICS = ("itae", "settling_time", "overshoot_pct", "rise_time", "rms_error")


def overlay_text(name: str, entry: dict, header: Sequence[str] = ()) -> str:
    """The overlay defining ``[controllers.<name>]`` as ``entry``, ``header`` lines as
    comments on top (floats written to round-trip exactly)."""
    lines = [f"# {line}" if line else "#" for line in header]
    lines += ["", f"[controllers.{name}]"]
    lines += [f"{k} = {toml_value(v)}" for k, v in entry.items() if k != "loops"]
    for loop, table in entry.get("loops", {}).items():
        lines += ["", f"[controllers.{name}.loops.{loop}]"]
        lines += [f"{k} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def history_rows(study, space, seeds: Sequence[int]) -> list[dict]:
    """The trial table (``trials.csv``) of an Optuna ``study`` over ``space`` (a
    ``space.SearchSpace``), one dict per trial in number order; ``duration_s`` in s."""
    rows = []
    for t in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        attrs = t.user_attrs
        row: dict[str, Any] = {"number": t.number, "state": t.state.name, "value": t.value,
                               "start": bool(attrs.get("start", False))}
        values = space.values(t.params) if set(t.params) >= set(space.start) else {}
        row.update((p.name, values.get(p.name)) for p in space.parameters)
        scores = dict(zip(attrs.get("seeds", []), attrs.get("scores", [])))
        row.update((f"seed_{s}", scores.get(s)) for s in seeds)
        diverged = attrs.get("diverged")
        row["diverged"] = sum(diverged) if diverged is not None else None
        row["error"] = next((e for e in attrs.get("errors", []) if e), None)
        done = t.datetime_complete
        row["duration_s"] = (done - t.datetime_start).total_seconds() if done and t.datetime_start else None
        rows.append(row)
    return rows


def write_history(rows: list[dict], path: Path) -> None:
    """Write ``rows`` (:func:`history_rows`) as CSV to ``path``, atomically; nothing for none."""
    if not rows:
        return
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in rows)
    write_atomic(path, buffer.getvalue())


def evaluation_summary(evaluation, loops: Sequence[str]) -> dict:
    """An ``evaluation.Evaluation`` as ``summary.json`` has it: value, scores, diverged
    seeds, errors and the median of each comparison metric per loop."""
    return {"value": evaluation.value, "scores": evaluation.scores,
            "diverged": sum(evaluation.diverged), "errors": [e for e in evaluation.errors if e],
            "loops": {loop: {m: evaluation.median(loop, m) for m in COMPARISON_METRICS} for loop in loops}}
