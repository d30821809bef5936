"""The runs of ``ecpid reproduce`` from the paper's claims file: its studies as data,
grids of Python values, bad input before any run."""

from __future__ import annotations

import textwrap

import pytest

import ecpid
from ecpid.errors import ConfigError
from ecpid.studies.audit.loading import load_claims
from ecpid.studies.backends import InProcess, ProcessPool, default_jobs, open_backend
from ecpid.studies.reproduce import plan
from ecpid.studies.reproduce.settings import make_settings
from ecpid.studies.reproduce.studies import studies_of


@pytest.fixture(scope="module")
def paper():
    """The shipped paper file with its quick studies (validated: claims and studies)."""
    return plan.load_paper(make_settings(quick=True))


def test_the_shipped_paper_file_validates_with_its_quick_set(paper):
    full = studies_of(paper.claims)
    assert paper.claims.seeds == paper.studies.quick.seeds < paper.claims.file.seeds == 50
    assert len(paper.tau) == len(paper.rho0_scales) == len(paper.levels) == 2
    assert 0.0 in paper.levels and 0.0 in full.levels  # level 0: the undisturbed scenario
    assert set(paper.periods) == set(full.periods) and all(len(p) == 3 for p in paper.periods.values())
    assert paper.variants == ["ideal", "ideal_euler", "mujoco"]


def test_robustness_levels_scale_the_disturbances_of_the_named_scenario(paper):
    by = {(kind, level): value for kind, level, value in plan.robustness_levels(paper, "pan_tilt_paper")}
    assert by["noise", 0.0] == [] and by["disturbance", 0.0] == []
    assert [d["std"] for d in by["noise", 3.0]] == pytest.approx([3e-3, 3e-3])
    # pan_tilt_disturbed: 0.1 sin 2t on pan, 0.05 cos 3t on tilt
    assert [d["signal"]["amplitude"] for d in by["disturbance", 3.0]] == pytest.approx([0.3, 0.15])
    assert [d["signal"]["omega"] for d in by["disturbance", 3.0]] == [2.0, 3.0]
    for value in by.values():  # each level is a valid scenario value
        paper.load("pan_tilt_paper", {"disturbances": value})


def test_sensitivity_grid_scales_the_scenarios_rho0(paper):
    grid = plan.sensitivity_grid(paper, "ecpidunn_ref")
    base = paper.load("pan_tilt_step").controllers["ecpidunn_ref"].options["rho0"]
    assert grid["controllers.ecpidunn_ref.tau"] == list(paper.tau)
    assert grid["controllers.ecpidunn_ref.rho0"] == [[s * r for r in base] for s in paper.rho0_scales]


def test_the_direct_runs_are_what_the_tables_and_figures_name(paper):
    direct = plan.direct_scenarios(paper)
    assert direct["ackermann_paper"] == ["ideal", "mujoco", "contact_tyres"]  # Table 2 with both tyre models
    assert direct["pan_tilt_disturbed"] == ["ideal", "mujoco"]
    assert set(direct) == {"ackermann_paper", "ackermann_step", "pan_tilt_paper", "pan_tilt_disturbed", "pan_tilt_step"}


STUDIES = """
name = "s"
seeds = 5
[[claims]]
id = "c"
statement = "x"
scenario = "pan_tilt_step"
controller = "ecpidunn_ref"
rule = {{ metric = "rms_error", max = 1.0 }}
[studies]
{studies}
"""


@pytest.mark.parametrize("studies, key, words", [
    ('[studies.seeds]\nscenarios = ["pan_tilt_paper"]\ncontrollers = ["ecpidunn_ref"]', "studies.seeds.scenarios",
     "in no claim"),
    ('[studies.sensitivity]\nscenario = "pan_tilt_step"\ncontrollers = ["pid"]\ntau = [1.0]\nrho0_scales = [1.0]',
     "studies.sensitivity.controllers", "with tau and rho0"),
    ('[studies.table2]\nscenario = "pan_tilt_step"\nloops = ["yaw"]', "studies.table2", "unknown loop 'yaw'"),
    ('[studies.rms]\nscenarios = ["pan_tilt_paper"]\nloops = ["pan"]\nreportd = {}', "studies.rms.reportd",
     "unknown key 'reportd'"),
    ('plants = ["twin"]', "studies.plants", "unknown plant 'twin'"),
    ('[studies.periods]\npan_tilt_step = [0.01]', "studies.periods", "needs [studies.analysis]"),
])
def test_bad_studies_name_the_key(tmp_path, studies, key, words):
    path = tmp_path / "c.toml"
    path.write_text(textwrap.dedent(STUDIES.format(studies=studies)))
    with pytest.raises(ConfigError) as caught:
        studies_of(load_claims(path))
    assert caught.value.key == key and words in caught.value.message, str(caught.value)


def test_quick_needs_its_table(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(textwrap.dedent(STUDIES.format(studies="")))
    with pytest.raises(ConfigError, match="--quick needs a") as caught:
        studies_of(load_claims(path), quick=True)
    assert caught.value.key == "studies.quick"


def test_reproduce_checks_its_output_folder_before_running(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="not writable"):
        plan.reproduce(make_settings(out=blocker / "out", quick=True), progress=False)


def test_reproduce_takes_settings_or_their_options_not_both(tmp_path):
    with pytest.raises(ConfigError, match="not both") as caught:
        plan.reproduce(make_settings(quick=True), seeds=2)
    assert caught.value.argument == "settings"
    with pytest.raises(ConfigError) as caught:
        plan.reproduce(out=tmp_path, seeds=0)  # the options are checked like make_settings's
    assert caught.value.argument == "seeds" and not any(tmp_path.iterdir())


def test_the_direct_runs_share_every_core_by_default():
    """``jobs`` None (``ecpid reproduce`` without --jobs) is every core: a pool of
    ``default_jobs()`` workers that computes the direct runs, each as it does alone."""
    with open_backend("local", None) as pool:
        assert isinstance(pool, InProcess) if default_jobs() == 1 else pool.jobs == default_jobs()
        assert isinstance(pool, (InProcess, ProcessPool))
    scenario = ecpid.load_scenario("pan_tilt_step", ["duration=0.3"])
    tasks = {("run", seed): ("run", scenario.model_copy(update={"seed": seed}), False) for seed in (0, 1, 2)}
    done = plan.compute_all(tasks, make_settings(quick=True))
    assert list(done) == list(tasks)
    for key, task in tasks.items():
        alone = plan.compute(task)
        assert {name: run.metrics for name, run in done[key].runs.items()} == \
               {name: run.metrics for name, run in alone.runs.items()}
