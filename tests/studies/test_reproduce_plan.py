"""The runs of ``ecpid reproduce``: grids of Python values, stored sweeps that resume."""

from __future__ import annotations

import numpy as np
import pytest

from ecpid.errors import ConfigError
from ecpid.sim.scenario import load_scenario
from ecpid.studies.reproduce import plan
from ecpid.studies.reproduce.settings import (PAN_TILT_SCENARIO, PAN_TILT_STEP, PLANTS,
                                              SENSITIVITY_SCENARIO, UNTRAINED, make_settings)


def test_robustness_levels_scale_the_authors_disturbances():
    settings = make_settings(quick=True)  # levels 0 and 3
    by = {(kind, level): value for kind, level, value in plan.robustness_levels(settings, PAN_TILT_SCENARIO)}
    assert by["noise", 0.0] == [] and by["disturbance", 0.0] == []
    assert [d["std"] for d in by["noise", 3.0]] == pytest.approx([3e-3, 3e-3])
    # pan_tilt_disturbed: 0.1 sin 2t on pan, 0.05 cos 3t on tilt
    assert [d["signal"]["amplitude"] for d in by["disturbance", 3.0]] == pytest.approx([0.3, 0.15])
    assert [d["signal"]["omega"] for d in by["disturbance", 3.0]] == [2.0, 3.0]
    for value in by.values():  # each level is a valid scenario value
        load_scenario(PAN_TILT_SCENARIO, {"disturbances": value})


def test_sensitivity_grid_scales_the_scenarios_rho0():
    settings = make_settings(quick=True)
    grid = plan.sensitivity_grid(settings, "ecpidunn_ref")
    base = load_scenario(SENSITIVITY_SCENARIO).controllers["ecpidunn_ref"].options["rho0"]
    assert grid["controllers.ecpidunn_ref.tau"] == list(settings.tau_values)
    assert grid["controllers.ecpidunn_ref.rho0"] == [[s * r for r in base] for s in settings.rho0_scales]


def test_both_plants_run_every_direct_scenario():
    assert plan.plant_availability() == {plant: None for plant in PLANTS}


def test_reproduce_checks_its_output_folder_before_running(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="not writable"):
        plan.reproduce(make_settings(out=blocker / "out", quick=True), progress=False)


def test_a_repeated_sweep_reads_the_same_records_from_its_store(tmp_path):
    settings = make_settings(out=tmp_path, seeds=2, jobs=2)
    kwargs = dict(seeds=[0, 1], controllers=list(UNTRAINED), progress=False)
    first = plan.sweep_plants(settings, PAN_TILT_STEP, "resume", PLANTS, **kwargs)
    again = plan.sweep_plants(settings, PAN_TILT_STEP, "resume", PLANTS, **kwargs)
    runs = 2 * len(UNTRAINED) * len(PLANTS)
    assert (first.computed, first.cached) == (runs, 0)
    assert (again.computed, again.cached) == (0, runs)
    assert [(r.plant, r.seed, r.controller) for r in first.records] == [
        (p, s, c) for p in PLANTS for s in (0, 1) for c in UNTRAINED]
    for a, b in zip(again.records, first.records):
        assert (a.seed, a.controller, a.plant, a.diverged, a.error) == (b.seed, b.controller, b.plant,
                                                                        b.diverged, b.error)
        assert a.metrics.keys() == b.metrics.keys()
        for loop in a.metrics:  # bit for bit, NaN where the metric does not exist
            np.testing.assert_array_equal(list(a.metrics[loop].values()), list(b.metrics[loop].values()))
    assert (tmp_path / "sweeps" / "resume-mujoco" / "results.parquet").is_file()


def test_reproduce_takes_settings_or_their_options_not_both(tmp_path):
    with pytest.raises(ConfigError, match="not both") as caught:
        plan.reproduce(make_settings(quick=True), seeds=2)
    assert caught.value.argument == "settings"
    with pytest.raises(ConfigError) as caught:
        plan.reproduce(out=tmp_path, seeds=0)  # the options are checked like make_settings's
    assert caught.value.argument == "seeds" and not any(tmp_path.iterdir())
