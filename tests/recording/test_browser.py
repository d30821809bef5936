"""A recording opened in a real browser: the Rerun web viewer in headless Chromium.

Slow (about a minute: WebGL in software), and skipped where Chromium or Playwright is
absent (``apt-get install chromium``; ``pip install 'ecpid[browser]'``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "screenshot_recordings.py"


def _script():
    spec = importlib.util.spec_from_file_location("screenshot_recordings", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_recording_loads_in_chromium_and_the_page_is_not_blank(tmp_path):
    shots = _script()
    problem = shots.missing()
    if problem:
        pytest.skip(f"no real-browser check here: {problem}")
    run_scenario(load_scenario("pan_tilt_paper", ["duration=1.0"]), ["pid", "ecpidunn"], out=tmp_path,
                 recording=True)
    png = tmp_path / "shot.png"
    figures = shots.screenshot(tmp_path / "pan_tilt_paper" / "recording.rrd", png, at=0.5, settle=8.0)
    assert png.stat().st_size > 10_000
    # The cursor sits where it was sent, paused (0.5 of the last time on the timeline).
    assert figures["cursor_s"] == pytest.approx(figures["target_s"], abs=1e-6)
    assert figures["target_s"] == pytest.approx(0.5, abs=0.01)
    # Measured: 26 % of the page differs from its median grey with plots, scene and camera
    # views drawn (an empty page: 0 %); bound 15 %, well above nothing, margin 11 points.
    assert figures["not_blank"] > 0.15
