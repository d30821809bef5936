"""``results.json``, the printed results table, and expectation checks.

``results.json`` (stable; NaN and missing values are ``null``)::

    {
      "scenario": str, "plant": "mujoco" | "ideal", "source": file, "overrides": [--set ...],
      "overlays": [files], "seed": int, "ecpid_version": str, "mujoco_version": str,
      "interrupted": bool, "model_params": {name: value},
      "controllers": {
        name: {
          "diverged": bool, "diverged_at": float | null, "reason": str | null,
          "interrupted": bool, "wall_time_s": float, "steps": int,
          "loops": {loop: {metric: value}},
          "segments": {loop: [{"start", "end", "y0", "target", <step metrics>}]}
        }
      }
    }

Loop metrics are those of :mod:`ecpid.metrics` (SI units: s, %, signal units);
step metrics summarise the worst setpoint segment (see ``runner.compute_metrics``).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco

from ecpid import __version__
from ecpid.runner import ScenarioResult
from ecpid.scenario import expectation_bounds

TABLE_METRICS = ("rise_time", "settling_time", "overshoot_pct", "rms_error", "control_rms")


def json_safe(value):
    """``value`` with NaN and infinities as ``None`` (JSON null), through dicts and lists."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old file or the whole new one,
    never half a file (a temporary file per process, then a rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def results_dict(result: ScenarioResult) -> dict:
    """The ``results.json`` document of a scenario run."""
    controllers = {}
    for name, run in result.runs.items():
        controllers[name] = {
            "diverged": run.diverged,
            "diverged_at": run.diverged_at,
            "reason": run.reason,
            "interrupted": run.interrupted,
            "wall_time_s": round(run.wall_time_s, 4),
            "steps": run.steps_done,
            "loops": run.metrics,
            "segments": run.segments,
        }
    return json_safe({
        "scenario": result.scenario.name,
        "plant": result.scenario.plant,
        "source": result.scenario.source,
        "overrides": list(result.scenario.overrides),
        "overlays": list(result.scenario.overlays),
        "seed": result.seed,
        "ecpid_version": __version__,
        "mujoco_version": mujoco.__version__,
        "interrupted": result.interrupted,
        "model_params": result.model_params,
        "controllers": controllers,
    })


def write_results(result: ScenarioResult, path: str | Path) -> None:
    """Write ``results.json`` atomically (a crash never leaves half a file)."""
    write_atomic(path, json.dumps(results_dict(result), indent=2) + "\n")


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float) and math.isnan(value):
        return "NaN"
    return f"{value:.4g}"


def format_table(result: ScenarioResult) -> str:
    """Plain-text table: controller x loop, with the main metrics."""
    header = ["controller", "loop", *TABLE_METRICS, "diverged"]
    rows = []
    for name, run in result.runs.items():
        for loop, metrics in run.metrics.items():
            status = f"at {run.diverged_at:.3g} s" if run.diverged else (
                "interrupted" if run.interrupted else "no")
            rows.append([name, loop, *(_fmt(metrics.get(m)) for m in TABLE_METRICS), status])
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(row, widths)) for row in [header, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    notes = [f"{n}: {r.reason}" for n, r in result.runs.items() if r.diverged]
    return "\n".join(lines + [f"diverged {n}" for n in notes])


@dataclass(frozen=True)
class Failure:
    """One unmet expectation."""

    controller: str
    loop: str
    metric: str
    value: float | bool | None
    expected: str


def check_expectations(result: ScenarioResult) -> list[Failure]:
    """Every expectation of the scenario that this result does not meet."""
    failures = []
    scenario = result.scenario
    for name, run in result.runs.items():
        expectation = scenario.expect.get(name)
        expected_divergence = expectation.diverged if expectation else False
        if run.diverged != expected_divergence:
            failures.append(Failure(name, "-", "diverged", run.diverged, str(expected_divergence)))
            continue
        for loop, bounds in expectation_bounds(scenario, name).items():
            for metric, bound in bounds.items():
                value = run.metrics[loop].get(metric)
                if not bound.check(value):
                    failures.append(Failure(name, loop, metric, value, bound.describe()))
    return failures


def format_failures(failures: list[Failure]) -> str:
    """Table of unmet expectations."""
    header = ["controller", "loop", "metric", "value", "expected"]
    rows = [[f.controller, f.loop, f.metric, _fmt(f.value) if not isinstance(f.value, bool)
             else str(f.value), f.expected] for f in failures]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in [header, *rows])
