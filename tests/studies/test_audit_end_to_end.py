"""``ecpid audit`` end to end on a tiny claims file: short runs, 3 seeds, both plants."""

from __future__ import annotations

import json
import re
import textwrap

import pytest

import ecpid
from ecpid.__main__ import main
from ecpid.resources import scenarios_dir
from ecpid.studies.audit.loading import load_claims
from ecpid.studies.audit.plan import target_samples
from ecpid.studies.audit.rules import combine, judge_plant
from ecpid.studies.audit.samples import Sample
from ecpid.studies.audit.statistics import DIVERGED, FAILED, NEVER, OK

pytestmark = pytest.mark.slow  # end to end: a few seconds for the module

PNG = b"\x89PNG\r\n\x1a\n"
SEEDS = 3
CLAIMS = """
name = "tiny"
description = "a tiny audit for the tests"
seeds = 3
alpha = 0.25                       # 2 pairs can reach it: 3 seeds are enough

[plants]
ideal = { plant = "ideal" }
mujoco = { plant = "mujoco" }

[[claims]]
id = "damped"
statement = "small overshoot"
source = "Sec. 1"
scenario = "pan_only.toml"
controllers = ["ecpidunn_ref", "pid"]
rule = { metric = "overshoot_pct", max = 30.0, segment = 0 }

[[claims]]
id = "faster"
statement = "settles faster than the PID"
scenario = "pan_only.toml"
controller = "ecpidunn"
rule = { metric = "settling_time", better_than = "pid" }

[[claims]]
id = "lower-rms"
statement = "lower pointing error than the PID"
scenario = "pan_only.toml"
controller = "ecpidunn_ref"
loops = ["pan"]
combine = "rms"
rule = { metric = "rms_error", better_than = "pid" }

[[claims]]
id = "stable"
statement = "never diverges"
scenario = "pan_only.toml"
controllers = ["ecpidunn", "ecpidunn_ref"]
plants = ["ideal"]
rule = { diverged_fraction = { max = 0.0 } }

[[claims]]
id = "reported"
statement = "the PID's pan RMS as reported"
scenario = "pan_only.toml"
controller = "pid"
loops = ["pan"]
rule = { metric = "rms_error", near = 0.2, rel = 0.5 }
"""
LOOP_KEYS = {"outcome", "n", "diverged", "statistic", "value", "baseline_value", "p_value", "difference", "ci95"}


@pytest.fixture(scope="module")
def audited(tmp_path_factory, pan_only):
    folder = tmp_path_factory.mktemp("audit")
    # Beside the claims file, found by path; the shipped controllers.
    (folder / "pan_only.toml").write_text(pan_only(head=f'extends = "{scenarios_dir() / "_controllers.toml"}"\n'))
    path = folder / "claims.toml"
    path.write_text(textwrap.dedent(CLAIMS))
    result = ecpid.audit(path, out=folder / "out", jobs=1)
    return path, result


def test_verdicts_json_has_the_documented_schema(audited):
    _, result = audited
    doc = json.loads(result.files["verdicts"].read_text())
    assert (doc["name"], doc["seeds"], doc["alpha"]) == ("tiny", SEEDS, 0.25)
    assert [(c["id"], c["controller"]) for c in doc["claims"]] == [
        ("damped", "ecpidunn_ref"), ("damped", "pid"), ("faster", "ecpidunn"), ("lower-rms", "ecpidunn_ref"),
        ("stable", "ecpidunn"), ("stable", "ecpidunn_ref"), ("reported", "pid")]
    for claim in doc["claims"]:
        assert set(claim) == {"id", "statement", "source", "controller", "scenario", "rule", "verdict", "plants",
                              "why"}
        for plant, entry in claim["plants"].items():
            assert set(entry) == {"outcome", "loops"}
            for loop in entry["loops"].values():
                assert set(loop) == LOOP_KEYS and loop["n"] == SEEDS
        assert set(claim["why"]) == set(claim["plants"])
    by = {(c["id"], c["controller"]): c for c in doc["claims"]}
    assert set(by["damped", "pid"]["plants"]["ideal"]["loops"]) == {"pan"}
    assert set(by["lower-rms", "ecpidunn_ref"]["plants"]["mujoco"]["loops"]) == {"pan"}
    assert set(by["stable", "ecpidunn"]["plants"]) == {"ideal"}
    assert by["faster", "ecpidunn"]["source"] is None and by["damped", "pid"]["source"] == "Sec. 1"
    assert by["faster", "ecpidunn"]["rule"] == {"metric": "settling_time", "better_than": "pid"}


def test_the_verdicts_are_what_the_numbers_say(audited):
    _, result = audited
    v = {(x.id, x.target.controller): x for x in result.verdicts}
    # Algorithm 1 diverges on every seed: slower than the PID (diverged ranks last), unstable
    assert v["faster", "ecpidunn"].verdict == "does not hold"
    assert v["stable", "ecpidunn"].verdict == "does not hold" and v["stable", "ecpidunn_ref"].verdict == "holds"
    # the reference law beats the PID only on the twin, as the seed-0 report found
    assert v["lower-rms", "ecpidunn_ref"].verdict == "holds only on the ideal twin"
    rms = v["lower-rms", "ecpidunn_ref"].plants["ideal"].loops["pan"]
    assert rms.p_value == pytest.approx(2.0 ** -SEEDS) and rms.difference < 0 and rms.ci95[0] <= rms.difference
    for verdict in result.verdicts:
        assert verdict.verdict == combine({p: r.outcome for p, r in verdict.plants.items()})
    # the statement of the analysis: the reference law's pan loop is unstable only under MuJoCo
    why = v["lower-rms", "ecpidunn_ref"].why
    assert "(stable)" in why["ideal"].split(". `pid`")[0] and "(unstable)" in why["mujoco"].split(". `pid`")[0]
    assert "not LTI" in v["faster", "ecpidunn"].why["ideal"]


def test_values_json_rejudged_gives_the_verdicts(audited):
    _, result = audited
    values = json.loads(result.files["values"].read_text())
    assert values["seeds"] == list(range(SEEDS))
    status = {"ok": OK, "never": NEVER, "diverged": DIVERGED, "failed": FAILED}

    def sample(entry):
        if entry is None:
            return None
        import numpy as np
        return Sample(tuple(values["seeds"]), np.array([np.nan if x is None else x for x in entry["values"]]),
                      np.array([status[s] for s in entry["status"]], np.int8))

    for entry, verdict in zip(values["claims"], result.verdicts):
        assert (entry["id"], entry["controller"]) == (verdict.id, verdict.target.controller)
        plants = {}
        for plant, loops in entry["plants"].items():
            samples = {k: (sample(x["controller"]), sample(x["baseline"])) for k, x in loops.items()}
            plants[plant] = judge_plant(verdict.target.claim.rule, 0.25, samples)
            assert {k: o.document() for k, o in plants[plant].loops.items()} == {
                k: o.document() for k, o in verdict.plants[plant].loops.items()}
        assert combine({p: r.outcome for p, r in plants.items()}) == verdict.verdict


def test_report_has_the_verdict_table_first_then_evidence_figures_and_why(audited):
    from PIL import Image

    _, result = audited
    text = result.files["report"].read_text()
    headings = re.findall(r"^## .*", text, re.M)
    assert headings[0] == "## Verdicts" and "## Claims" in headings
    table = text.split("## Verdicts")[1].split("##")[0]
    for v in result.verdicts:
        assert f"| {v.id} | {v.target.claim.statement} | `{v.target.controller}` | **{v.verdict}** |" in table
    rms = next(v for v in result.verdicts if v.id == "lower-rms").plants["ideal"].loops["pan"]
    assert f"median rms_error {rms.value:.3g} rad against `pid`'s {rms.baseline_value:.3g} rad" in text
    names = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(names) == len({v.id for v in result.verdicts})
    for name in names:
        file = result.folder / name
        assert file.read_bytes()[:8] == PNG
        with Image.open(file) as image:
            assert image.size[0] >= 250 and image.size[1] >= 150
    assert "Why (linear analysis" in text and re.search(r"\b(nan|NaN)\b", text) is None


def test_each_scenario_runs_once_for_every_claim_and_a_rerun_computes_nothing(audited, capsys):
    path, result = audited
    # one scenario on two plants: one sweep each, every claim's controllers over the seeds
    assert {s.folder.name for s in result.sweeps.values()} == {"pan_only-ideal", "pan_only-mujoco"}
    # ecpidunn and ecpidunn_ref at each seed; pid (no random parts) once for all of them
    runs = 2 * (2 * SEEDS + 1)
    assert result.computed == runs and result.cached == 0
    for sweep in result.sweeps.values():
        pid = [r for r in sweep.runs if r.controller == "pid"]
        assert len(pid) == SEEDS and len({r.hash for r in pid}) == 1
        assert sorted(r.seed for r in pid) == sorted({r.seed for r in sweep.runs})
    before = result.files["verdicts"].read_text()
    assert main(["audit", str(path), "--out", str(result.folder.parent), "--quiet", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert f"(0 runs computed, {runs} stored before)" in out
    assert "lower-rms (ecpidunn_ref)  holds only on the ideal twin" in out
    assert result.files["verdicts"].read_text() == before


def test_another_claims_file_is_refused_in_the_same_folder_unless_forced(audited, tmp_path):
    path, result = audited
    other = tmp_path / "claims.toml"
    other.write_text(path.read_text())
    (tmp_path / "pan_only.toml").write_text((path.parent / "pan_only.toml").read_text())
    claims = load_claims(other)
    from ecpid.errors import ConfigError
    from ecpid.studies.audit.plan import prepare_folder

    with pytest.raises(ConfigError, match="another claims file"):
        prepare_folder(claims, result.folder.parent)
    prepare_folder(claims, result.folder.parent, force=True)
    prepare_folder(load_claims(path), result.folder.parent, force=True)  # back to the first


def test_samples_follow_the_sweep_rows(audited):
    _, result = audited
    verdict = next(v for v in result.verdicts if v.id == "faster")
    samples = target_samples(verdict.target, result.sweeps[verdict.target.scenario, "ideal"])
    mine, base = samples["pan"]
    assert mine.seeds == base.seeds == tuple(range(SEEDS))
    assert mine.count(DIVERGED) == SEEDS and base.count(NEVER) == SEEDS  # 2 s: the PID has not settled
