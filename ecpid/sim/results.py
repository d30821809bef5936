"""The one result type of a run, and its views: ``results.json`` and the printed table.

In ``results.json`` NaN and missing values are ``null``; ``from_dict`` gives them back
as None, and carries no traces (those live only in the in-memory result).

Design notes and definitions: ``docs/design.md`` (section ``ecpid.sim.results``).
"""


from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from ecpid.analysis.metrics import STEP_METRICS
from ecpid.files import json_safe, write_json
from ecpid.resources import __version__, mujoco_version
from ecpid.sim.schema import Scenario
from ecpid.analysis.units import metric_unit
from ecpid.text import DIVERGED, NOT_APPLICABLE, format_number, layout_table, legend, metric_text, with_unit

@dataclass
class LoopTrace:
    """Time series of one loop under one controller, one row per control step.

    ``setpoint`` is the setpoint as the loop pursues it (for angle loops: shifted by
    whole turns to the branch nearest the measurement), ``measured`` the true
    signal, ``error = setpoint - measured`` (wrapped for angle loops), ``command``
    the controller's output and ``applied`` what reached the actuator after delay,
    actuator disturbances and saturation. ``internals`` holds the controller's
    internal signals (columns named by ``internal_names``).
    """

    setpoint: np.ndarray
    measured: np.ndarray
    error: np.ndarray
    command: np.ndarray
    applied: np.ndarray
    internals: np.ndarray
    internal_names: tuple[str, ...]
    limits: tuple[float, float]


@dataclass
class Frames:
    """Plant state snapshots for replay (3D scene, camera), at ``frame_rate`` or faster.

    ``qpos[j]`` and ``mocap_pos[j]`` are the state at ``time[j]``; ``count`` rows are
    filled. Replaying them through ``mj_forward`` reproduces every body pose.
    """

    time: np.ndarray
    qpos: np.ndarray
    mocap_pos: np.ndarray
    substeps: int  # physics steps between frames within a control step
    every: int = 1  # control steps between frames, when control is faster than frames
    count: int = 0


@dataclass
class ControllerRun:
    """One controller's run of a scenario: traces, metrics and how it ended."""

    name: str
    time: np.ndarray
    loops: dict[str, LoopTrace]
    steps_done: int = 0
    diverged: bool = False
    diverged_at: float | None = None
    reason: str | None = None
    interrupted: bool = False
    wall_time_s: float = 0.0
    metrics: dict[str, dict[str, float | None]] = field(default_factory=dict)
    segments: dict[str, list[dict[str, float | None]]] = field(default_factory=dict)
    frames: Frames | None = None

    def trimmed(self, name: str) -> LoopTrace:
        """Loop trace cut to the steps actually simulated."""
        trace, n = self.loops[name], self.steps_done
        return LoopTrace(trace.setpoint[:n], trace.measured[:n], trace.error[:n],
                         trace.command[:n], trace.applied[:n], trace.internals[:n],
                         trace.internal_names, trace.limits)


@dataclass
class ScenarioResult:
    """Everything a scenario run produced: one :class:`ControllerRun` per controller.

    ``results.json`` is :meth:`to_dict`; :meth:`from_dict` reads it back (without traces).
    """

    scenario: Scenario
    seed: int
    model_params: dict[str, float | str]
    runs: dict[str, ControllerRun]
    interrupted: bool = False
    folder: Path | None = None  # where the run's files went (None: in memory only)

    @property
    def metrics(self) -> dict[str, dict[str, dict[str, float | None]]]:
        """``metrics[controller][loop][metric]``: the numbers of ``results.json``."""
        return {name: run.metrics for name, run in self.runs.items()}

    def to_dict(self) -> dict:
        """The ``results.json`` document (NaN as null)."""
        controllers = {}
        for name, run in self.runs.items():
            controllers[name] = {
                "diverged": run.diverged,
                "diverged_at": on_grid(run.diverged_at, self.scenario.physics.control_period),
                "reason": run.reason,
                "interrupted": run.interrupted,
                "wall_time_s": round(run.wall_time_s, 4),
                "steps": run.steps_done,
                "loops": run.metrics,
                "segments": run.segments,
            }
        return json_safe({
            "scenario": self.scenario.name,
            "plant": self.scenario.plant,
            "source": self.scenario.source,
            "overrides": list(self.scenario.overrides),
            "overlays": list(self.scenario.overlays),
            "seed": self.seed,
            "ecpid_version": __version__,
            "mujoco_version": mujoco_version(),
            "interrupted": self.interrupted,
            "model_params": self.model_params,
            "controllers": controllers,
        })

    @classmethod
    def from_dict(cls, document: dict, scenario: Scenario) -> "ScenarioResult":
        """The result a ``results.json`` document describes, for ``scenario`` (what it ran).

        Runs carry their metrics (null, that is NaN or no value, as None), segments and
        how they ended; no traces (``loops`` is empty, ``time`` has no samples).
        """
        runs = {}
        for name, entry in document["controllers"].items():
            runs[name] = ControllerRun(
                name=name, time=np.zeros(0), loops={}, steps_done=int(entry["steps"]),
                diverged=bool(entry["diverged"]), diverged_at=entry["diverged_at"],
                reason=entry["reason"], interrupted=bool(entry["interrupted"]),
                wall_time_s=float(entry["wall_time_s"]),
                metrics={loop: dict(values) for loop, values in entry["loops"].items()},
                segments={loop: [dict(seg) for seg in segs] for loop, segs in entry["segments"].items()})
        return cls(scenario, int(document["seed"]), dict(document["model_params"]), runs,
                   bool(document["interrupted"]))

    def traces(self) -> pa.Table:
        """Every trace as one long table (pyarrow; ``.to_pandas()`` with pandas): a row per
        control step per controller and loop, columns ``controller``, ``loop``, ``time``
        (s), ``setpoint``, ``measured``, ``error``, ``command``, ``applied`` (the loop's
        units, as :class:`LoopTrace`), then one column per internal signal of any
        controller (null where a controller has none; ``internal.<name>`` if the name is
        one of the fixed columns). Only the steps simulated; empty for a stored result."""
        return pa.Table.from_batches(list(self.trace_batches()), schema=self.trace_schema())

    def trace_schema(self) -> pa.Schema:
        """The columns of :meth:`traces`."""
        fields = [pa.field("controller", pa.string()), pa.field("loop", pa.string()),
                  pa.field("time", pa.float64())]
        fields += [pa.field(series, pa.float64()) for series in TRACE_SERIES]
        fields += [pa.field(column, pa.float64()) for column in self._internal_columns().values()]
        return pa.schema(fields)

    def trace_batches(self):
        """:meth:`traces` as record batches, each of one controller and loop and at most
        ``TRACE_BATCH_ROWS`` rows, so a writer can stream them (``files.write_parquet``)
        without holding the whole table nor a long run's loop whole."""
        columns = self._internal_columns()
        schema = self.trace_schema()
        for name, run in self.runs.items():
            n = run.steps_done
            for loop in run.loops:
                trace = run.trimmed(loop)
                own = {signal: j for j, signal in enumerate(trace.internal_names)}
                for start in range(0, n, TRACE_BATCH_ROWS):
                    rows = slice(start, min(start + TRACE_BATCH_ROWS, n))
                    m = rows.stop - rows.start
                    arrays = [pa.array([name] * m, pa.string()), pa.array([loop] * m, pa.string()),
                              pa.array(run.time[rows], pa.float64())]
                    arrays += [pa.array(getattr(trace, series)[rows], pa.float64()) for series in TRACE_SERIES]
                    arrays += [pa.array(np.ascontiguousarray(trace.internals[rows, own[signal]]), pa.float64())
                               if signal in own else pa.nulls(m, pa.float64()) for signal in columns]
                    yield pa.RecordBatch.from_arrays(arrays, schema=schema)

    def _internal_columns(self) -> dict[str, str]:
        """Internal signal name -> its column in :meth:`traces`, in order of appearance."""
        fixed = ("controller", "loop", "time", *TRACE_SERIES)
        names: dict[str, str] = {}
        for run in self.runs.values():
            for trace in run.loops.values():
                for signal in trace.internal_names:
                    names.setdefault(signal, f"internal.{signal}" if signal in fixed else signal)
        return names

    def write(self, path: str | Path) -> None:
        """Write ``results.json`` atomically (a crash never leaves half a file)."""
        write_json(path, self.to_dict())

    def table(self) -> str:
        """Plain-text table of the main metrics, controller x loop, units in the headers
        (one table per kind of loop: loops measured and driven in the same units share
        one), the reasons of divergence and the symbols used explained under it."""
        units = self.scenario.units
        kinds: dict[tuple[str, str], list[str]] = {}
        for loop_name, loop in self.scenario.loops.items():
            kinds.setdefault((units.get(loop.measure, ""), units.get(loop.actuator, "")), []).append(loop_name)
        dt = self.scenario.physics.control_period
        blocks, cells = [], []
        for (measured, actuated), loops in kinds.items():
            header = ["controller", "loop", *(with_unit(m, metric_unit(m, measured, actuated))
                                              for m in TABLE_METRICS), "diverged"]
            rows = []
            for name, run in self.runs.items():
                for loop in loops:
                    if loop not in run.metrics:
                        continue
                    status = f"at {format_number(on_grid(run.diverged_at, dt))} s" if run.diverged else (
                        "interrupted" if run.interrupted else "no")
                    rows.append([name, loop, *(metric_cell(run, loop, m) for m in TABLE_METRICS), status])
            blocks.append(layout_table(header, rows))
            cells += rows
        notes = [f"diverged {n}: {r.reason}" for n, r in self.runs.items() if r.diverged]
        explained = legend(cells)
        return "\n".join(["\n\n".join(blocks), *notes, *([explained] if explained else [])])


def metric_cell(run: ControllerRun, loop: str, metric: str, unit: str = "") -> str:
    """One metric of one loop as a table cell: its number (with ``unit``), or the symbol
    saying why there is none (``ecpid.text.SYMBOLS``); the CLI's and the recording's."""
    if run.diverged:
        return DIVERGED
    if metric in STEP_METRICS and not run.segments.get(loop):
        return NOT_APPLICABLE
    return metric_text(run.metrics.get(loop, {}).get(metric), step=metric in STEP_METRICS, unit=unit)


def on_grid(time: float | None, period: float) -> float | None:
    """``time`` (s) of a control step as the decimal number the control grid has:
    ``57 * 0.01`` is 0.5700000000000001 in floating point, on the grid 0.57."""
    if time is None:
        return None
    digits = next((n for n in range(16) if round(period, n) == period), 15)
    return round(round(time / period) * period, digits)


#: The per-step series of every loop, in the order of ``traces()``'s columns.
TRACE_SERIES = ("setpoint", "measured", "error", "command", "applied")
#: The most rows of one record batch of ``trace_batches`` (and row group of
#: ``traces.parquet``): 2 MiB a column (an hour at 100 Hz is two).
TRACE_BATCH_ROWS = 2**18

TABLE_METRICS = ("rise_time", "settling_time", "overshoot_pct", "rms_error", "control_rms")
