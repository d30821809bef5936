"""One scenario run with its outputs on disk: the path shared by ``run``, ``check``,
sweeps and tests.

Writes ``<out>/<scenario>/results.json`` and, unless told not to,
``<out>/<scenario>/recording.rrd``. Each controller is recorded as soon as it
finishes, and ``results.json`` is written even when the run is interrupted.
"""

from __future__ import annotations

from pathlib import Path

from ecpid.errors import ConfigError
from ecpid.runner import ScenarioResult, run_scenario
from ecpid.results import write_results
from ecpid.scenario import Scenario


def prepare_output(out_dir: str | Path, scenario: Scenario) -> Path:
    """Create ``out_dir/<scenario>`` and check it is writable, before any simulation."""
    folder = Path(out_dir) / scenario.name
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise ConfigError(f"output folder is not writable: {error.strerror}",
                          source=str(folder)) from None
    return folder


def execute(
    scenario: Scenario,
    out_dir: str | Path | None,
    *,
    record: bool = True,
    controllers: list[str] | None = None,
    progress=None,
) -> ScenarioResult:
    """Run ``scenario`` and write its results (and recording) under ``out_dir``.

    ``out_dir=None`` keeps everything in memory (no files).
    """
    folder = prepare_output(out_dir, scenario) if out_dir is not None else None
    recorder = None
    if folder is not None and record:
        from ecpid.recording import Recorder  # rerun is only imported when recording

        recorder = Recorder(folder / "recording.rrd", scenario, controllers=controllers)
    try:
        result = run_scenario(
            scenario, controllers=controllers, progress=progress,
            on_run_done=(lambda run, _: recorder.log_run(run)) if recorder else None,
            frame_rate=recorder.frame_rate if recorder else None,
        )
        if folder is not None:
            write_results(result, folder / "results.json")
    finally:
        if recorder is not None:
            recorder.close()
    return result
