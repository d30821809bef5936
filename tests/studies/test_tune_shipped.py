"""The tuned controllers shipped in ``scenarios/tuned/``: present, copied into their
scenarios unchanged, and replaying the objective their overlay records."""

import re
import tomllib

import pytest

from ecpid.resources import scenarios_dir
from ecpid.sim.scenario import load_scenario
from ecpid.studies.tune.study import evaluate


def _shipped_overlays():
    return sorted((scenarios_dir() / "tuned").glob("*.toml"))


def test_tuned_overlays_are_shipped():
    names = {p.stem for p in _shipped_overlays()}
    for scenario in ("pan_tilt_step", "ackermann_step"):
        assert {f"{scenario}-pid_tuned", f"{scenario}-ecpidunn_tuned"} <= names


@pytest.mark.parametrize("overlay", _shipped_overlays(), ids=lambda p: p.stem)
def test_shipped_scenario_carries_its_overlay_values(overlay):
    """The tuned entries copied into a scenario file equal the overlay ``ecpid tune`` wrote."""
    scenario_name, controller = overlay.stem.split("-", 1)
    text = overlay.read_text()
    assert "#   ecpid tune " + scenario_name in text  # the command line is recorded
    table = tomllib.loads(text)["controllers"][controller]
    entry = load_scenario(scenario_name).controllers[controller]
    assert {"kind": entry.kind, **entry.options, "loops": entry.loops} == table


@pytest.mark.parametrize("overlay", [p for p in _shipped_overlays() if p.stem.startswith("pan_tilt")],
                         ids=lambda p: p.stem)
def test_shipped_overlay_replays_its_recorded_objective(overlay):
    """The objective in the overlay's header is what the shipped entry gives at seeds 0..4."""
    scenario_name, controller = overlay.stem.split("-", 1)
    text = overlay.read_text()
    objective, recorded = re.search(r"objective '(\w+)' = ([0-9.e+-]+),", text).groups()
    evaluation = evaluate(load_scenario(scenario_name), controller, range(5), objective)
    # Measured: equal bit for bit with the MuJoCo the header names; 1e-6 for other builds.
    assert evaluation.value == pytest.approx(float(recorded), rel=1e-6)
    assert not any(evaluation.diverged)
