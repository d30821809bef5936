"""``ecpid reproduce`` end to end on a tiny claims file with every study section (one
loop, short runs, the quick seeds): the report's sections, cells, figures and reuse."""

from __future__ import annotations

import json
import re
import textwrap

import pytest

from ecpid.studies.reproduce.plan import reproduce
from ecpid.studies.reproduce.report import metric_cell, spread_cell, write_report
from ecpid.studies.reproduce.evidence import Record
from ecpid.studies.audit.evidence import table
from ecpid.studies.reproduce.settings import make_settings

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Three controllers keep the linear analysis (margins) cheap.
CONTROLLERS = """
[controllers.pid]
kind = "pid"
preset = "textbook"
[controllers.ecpidunn]
kind = "ecpidunn"
mode = "paper"
rho0 = [0.1, 0.3, 0.4]
tau = 1.0
[controllers.ecpidunn_ref]
kind = "ecpidunn"
mode = "reference"
rho0 = [0.1, 0.3, 0.4]
tau = 1.0
"""
DISTURBED = """
extends = "pan_only.toml"
name = "pan_disturbed"
description = "the pan step with a disturbance torque"
[[disturbances]]
type = "joint_torque"
joint = "pan"
signal = { type = "sinusoid", amplitude = 0.1, omega = 2.0 }
"""
CLAIMS = """
name = "mini"
description = "A tiny paper"
seeds = 50
alpha = 0.25

[[claims]]
id = "damped"
statement = "small overshoot"
source = "Sec. 1"
scenario = "pan_only.toml"
controllers = ["ecpidunn", "ecpidunn_ref"]
rule = { metric = "overshoot_pct", segment = 0, max = 5.0 }

[[claims]]
id = "lower-rms"
statement = "lower tracking error than the PID with disturbance"
scenario = "pan_disturbed.toml"
controller = "ecpidunn_ref"
rule = { metric = "rms_error", better_than = "pid" }

[studies]
plants = ["ideal", "mujoco"]
[studies.table2]
scenario = "pan_only.toml"
segment = 0
loops = ["pan"]
reported."Classical PID" = { pan = { rise_time = 1.5, settling_time = 3.0, overshoot_pct = 20.0 } }
reported."EC-PIDUNN" = { pan = { rise_time = 1.4, settling_time = 1.9, overshoot_pct = 0.0 } }
[studies.rms]
scenarios = ["pan_only.toml", "pan_disturbed.toml"]
loops = ["pan"]
reported = { "Classical PID" = 0.02, "EC-PIDUNN" = 0.002 }
[studies.seeds]
scenarios = ["pan_only.toml"]
controllers = ["ecpidunn", "ecpidunn_ref"]
[studies.sensitivity]
scenario = "pan_only.toml"
controllers = ["ecpidunn_ref"]
tau = [0.5, 1.0, 2.0]
rho0_scales = [0.3, 1.0, 3.0]
[studies.robustness]
levels = [0.0, 1.0, 3.0]
scenarios."pan_only.toml" = { noise = { pan = 1e-3 }, disturbances = "pan_disturbed.toml" }
[studies.analysis]
scenarios = ["pan_only.toml"]
baseline = "pid"
variants.ideal = { label = "ideal twin (semi-implicit)", plant = "ideal" }
variants.ideal_euler = { label = "ideal twin (explicit Euler)", plant = "ideal", physics = { integrator = "euler" } }
variants.mujoco = { label = "MuJoCo", plant = "mujoco" }
[studies.periods]
"pan_only.toml" = [0.005, 0.01, 0.02]
[studies.figures]
pan_step = { scenario = "pan_only.toml", title = "Pan steps" }
pan_error = { scenario = "pan_disturbed.toml", title = "Pan error with disturbance", error = true }
[studies.quick]
seeds = 3
tau = [0.5, 2.0]
rho0_scales = [1.0]
levels = [0.0, 3.0]
periods = { "pan_only.toml" = [0.005, 0.02] }
"""
SECTIONS = ("## Verdicts", "## 1. Table 2", "## 2. RMS tracking error", "## 3. Seed robustness",
            "## 4. Sensitivity", "## 5. Sensor noise", "## 6. Claims", "## 7. Why", "## 8. Control-period study",
            "## Regenerate")
# A table cell is a number (with unit, or a median [p5, p95] (n=k) spread, or numbers
# "a / b"), or says why there is none.
_NUMBER = r"-?\d+(\.\d+)?(e[-+]?\d+)?( %| s| rad)?"
_SPREAD = rf"{_NUMBER} \[{_NUMBER}, {_NUMBER}\] \(n=\d+\)"
_MARKER = r"diverged|not settled|not reached|n/a|none|not run|failed|not LTI|\d+/\d+"
_VALUE = rf"({_SPREAD}|{_NUMBER}|{_MARKER})"
CELL = re.compile(rf"^({_VALUE}( / {_VALUE})*)?$")
TEXT_COLUMNS = {"source", "controller", "plant", "loop", "scenario", "tau", "claim", "statement", "verdict"}


@pytest.fixture(scope="module")
def quick(tmp_path_factory, pan_only):
    folder = tmp_path_factory.mktemp("paper")
    (folder / "pan_only.toml").write_text(pan_only(tail=CONTROLLERS))
    (folder / "pan_disturbed.toml").write_text(textwrap.dedent(DISTURBED))
    (folder / "mini.toml").write_text(textwrap.dedent(CLAIMS))
    settings = make_settings(out=folder / "out", quick=True, jobs=1, claims=folder / "mini.toml")
    rep = reproduce(settings, progress=False)
    path = write_report(rep)
    return rep, path, path.read_text(encoding="utf-8")


def _tables(text: str) -> list[list[list[str]]]:
    tables, current = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            current.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif current:
            tables.append(current)
            current = []
    return tables + ([current] if current else [])


def test_metric_cells_say_why_there_is_no_number():
    ok = Record("s", "mujoco", "c", 0, False, None, None,
                {"yaw": {"rise_time": 0.4231, "settling_time": float("nan"), "overshoot_pct": 12.34}})
    assert metric_cell(ok, "yaw", "rise_time") == "0.423"  # seconds: the header says so
    assert metric_cell(ok, "yaw", "overshoot_pct") == "12.3 %"
    assert metric_cell(ok, "yaw", "settling_time") == "not settled"
    assert metric_cell(ok, "speed", "rise_time") == "not reached"
    assert metric_cell(None, "yaw", "rise_time") == "not run"
    assert metric_cell(Record("s", "mujoco", "c", 0, True, 1.0, "r", {}), "yaw", "rise_time") == "diverged"
    assert metric_cell(Record.failed("s", "mujoco", "c", seed=0, error="x"), "yaw", "rise_time") == "failed"
    assert spread_cell({"n": 0, "median": None, "p5": None, "p95": None}, "") == "none"
    assert spread_cell({"n": 3, "median": 0.5, "p5": 0.25, "p95": 2.0}, "s") == "0.5 s [0.25, 2] (n=3)"
    assert table(["a", "b"], [["1", "x|y"]]) == "| a | b |\n|---|---|\n| 1 | x/y |"


@pytest.mark.slow
def test_the_report_has_every_section_the_file_asks_for_verdicts_first(quick):
    rep, _, text = quick
    headings = re.findall(r"^## .*", text, re.M)
    assert headings[0] == "## Verdicts"
    for heading in SECTIONS:
        assert any(h.startswith(heading) for h in headings), heading
    assert "--quick" in text and "--claims" in text  # how it was made, how to redo it
    assert rep.paper.claims.seeds == 3  # the quick seeds, not the file's 50
    for v in rep.verdicts:
        assert f"| {v.id} | {v.target.claim.statement} | `{v.target.controller}` | **{v.verdict}** |" in text


@pytest.mark.slow
def test_numbers_are_finite_or_marked(quick):
    _, _, text = quick
    for line in text.splitlines():
        if re.search(r"\b(nan|inf)\b", line, re.IGNORECASE):  # only inside divergence reasons
            assert "diverged" in line or "not finite" in line, line
    tables = _tables(text)
    assert len(tables) >= 8
    for rows in tables:
        header, _, *body = rows
        if "statement" in header:  # the verdict table: outcomes, not numbers
            continue
        data = [i for i, name in enumerate(header) if name not in TEXT_COLUMNS]
        for row in body:
            for i in data:
                assert CELL.match(row[i]), (header[i], row[i])


@pytest.mark.slow
def test_table2_has_the_reported_rows_and_every_plant(quick):
    rep, _, text = quick
    table2 = next(t for t in _tables(text) if t[0][:3] == ["source", "controller", "rise pan (s)"])
    assert ["paper", "EC-PIDUNN", "1.4", "1.9", "0 %"] in table2
    assert {row[0] for row in table2[2:]} == {"paper", "ideal twin", "MuJoCo"}
    rms = next(t for t in _tables(text) if "pan (pan_disturbed.toml)" in t[0])
    assert any("after-step error" in row[0] for row in rms[2:]) and rms[2][-1] == "0.02"
    after = rep.after_step["pan_disturbed.toml", "ideal", "pid"].get("pan", "rms_error")
    assert after != rep.record("pan_disturbed.toml", "ideal", "pid").get("pan", "rms_error")


@pytest.mark.slow
def test_figures_are_valid_pngs(quick):
    from PIL import Image  # only this test reads the PNGs back

    _, path, text = quick
    names = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert {"pan_step.png", "pan_error.png", "robustness.png", "periods.png", "claim-damped.png"} <= set(names)
    for name in names:
        file = path.parent / name
        assert file.read_bytes()[:8] == PNG_SIGNATURE, name
        with Image.open(file) as image:
            image.verify()


@pytest.mark.slow
def test_the_why_section_quotes_the_analysis(quick):
    rep, _, text = quick
    why = text.split("## 7. Why")[1].split("## 8.")[0]
    radii = {v: rep.analysis["pan_only.toml", v]["ecpidunn_ref"]["loops"]["pan"]["spectral_radius"]
             for v in ("ideal", "ideal_euler", "mujoco")}
    assert radii["ideal"] < 1.0 < radii["mujoco"] < radii["ideal_euler"]  # as on the shipped pan-tilt
    for value in radii.values():
        assert f"{value:.4g}" in why
    assert "is stable on the ideal twin (semi-implicit)" in why and "`pid` on the same scenarios" in why
    for period in rep.paper.periods["pan_only.toml"]:
        for variant in rep.paper.variants:
            assert rep.period_radius["pan_only.toml", variant, period, "pid"] is not None


@pytest.mark.slow
def test_verdicts_json_is_the_audits_and_a_rerun_reuses_every_run(quick):
    rep, path, _ = quick
    doc = json.loads((path.parent / "verdicts.json").read_text())
    assert [(c["id"], c["controller"], c["verdict"]) for c in doc["claims"]] == [
        (v.id, v.target.controller, v.verdict) for v in rep.verdicts]
    assert (doc["name"], doc["seeds"]) == ("mini", 3)
    again = reproduce(rep.settings, progress=False)
    sweeps = [*again.sensitivity.values(), *again.robustness.values(), *again.periods.values()]
    assert again.audit.computed == 0 and sum(s.computed for s in sweeps) == 0
    assert again.audit.cached > 0 and sum(s.cached for s in sweeps) > 0
    assert [(v.id, v.target.controller, v.verdict, v.why) for v in again.verdicts] == [
        (v.id, v.target.controller, v.verdict, v.why) for v in rep.verdicts]
