"""Rerun recordings of scenario runs (``recording.rrd``).

Entity tree (timeline ``sim_time``, seconds of simulated time)::

    /loops/<loop>/<controller>/{setpoint,measured,error,command,applied}
    /internals/<loop>/<controller>/<signal>     P/I/D terms; EC-PIDUNN gains and rho
    /__properties/scenario                      scenario text, seed, versions

Grouping by loop first lets one plot per loop overlay every controller. Each
series is sent in one ``send_columns`` call after a controller's run, never one
log call per scalar. The file is written as the data arrives, so an interrupted
run leaves a readable recording of what was simulated.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import rerun as rr

from ecpid import __version__
from ecpid.runner import ControllerRun
from ecpid.scenario import Scenario

TIMELINE = "sim_time"
LOOP_SERIES = ("setpoint", "measured", "error", "command", "applied")


def loop_entity(loop: str, controller: str, series: str) -> str:
    """Entity path of one loop series of one controller."""
    return f"/loops/{loop}/{controller}/{series}"


def internal_entity(loop: str, controller: str, signal: str) -> str:
    """Entity path of one internal controller signal."""
    return f"/internals/{loop}/{controller}/{signal}"


class Recorder:
    """Streams one scenario run, all its controllers, into one ``.rrd`` file."""

    def __init__(self, path: str | Path, scenario: Scenario):
        self.path = Path(path)
        self.scenario = scenario
        self.stream = rr.RecordingStream("ecpid", recording_id=f"{scenario.name}-seed{scenario.seed}",
                                         send_properties=True)
        self.stream.save(self.path)
        self.stream.send_recording_name(scenario.name)
        self.stream.send_property("scenario", rr.AnyValues(
            name=scenario.name, description=scenario.description, source=scenario.source,
            text=scenario.text, seed=scenario.seed, ecpid_version=__version__,
            mujoco_version=mujoco.__version__, rerun_version=rr.__version__,
        ))

    def log_run(self, run: ControllerRun) -> None:
        """Send one controller's traces, in bulk."""
        n = run.steps_done
        if n == 0:
            return
        time = [rr.TimeColumn(TIMELINE, duration=run.time[:n])]
        for loop in run.loops:
            trace = run.trimmed(loop)
            for series in LOOP_SERIES:
                self.stream.send_columns(loop_entity(loop, run.name, series), indexes=time,
                                         columns=rr.Scalars.columns(scalars=getattr(trace, series)))
            for j, signal in enumerate(trace.internal_names):
                self.stream.send_columns(internal_entity(loop, run.name, signal), indexes=time,
                                         columns=rr.Scalars.columns(
                                             scalars=np.ascontiguousarray(trace.internals[:, j])))

    def close(self) -> None:
        """Flush and finalise the file (safe to call twice)."""
        if self.stream is not None:
            self.stream.flush()
            self.stream.disconnect()
            self.stream = None
