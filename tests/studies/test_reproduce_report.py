"""The ``ecpid reproduce`` report: its cells, and the quick report end to end."""

from __future__ import annotations

import re

import pytest

from ecpid.studies.reproduce import claims
from ecpid.studies.reproduce.evidence import Record
from ecpid.studies.reproduce.figures import MAIN_FIGURE
from ecpid.studies.reproduce.plan import reproduce
from ecpid.studies.reproduce.report import metric_cell, spread_cell, table, write_report
from ecpid.studies.reproduce.settings import UNTRAINED, make_settings

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SECTIONS = ("## Summary", "## 1. Table 2", "### 1b.", "## 2. Pan-tilt RMS", "## 3. Seed robustness",
            "## 4. Sensitivity", "## 5. Sensor noise", "## 6. Verdicts", "## 7. Why",
            "## 8. Control-period study", "## Regenerate")
VERDICTS = {"holds", "holds only on the ideal twin", "holds only under MuJoCo", "does not hold"}
# A table cell is a number (with unit, or a median [p5, p95] (n=k) spread, or two numbers
# "a / b"), or says why there is none.
_NUMBER = r"-?\d+(\.\d+)?(e[-+]?\d+)?( %| s| rad)?"
_SPREAD = rf"{_NUMBER} \[{_NUMBER}, {_NUMBER}\] \(n=\d+\)"
_MARKER = r"diverged|not settled|not reached|n/a|none|not run|failed|not LTI|\d+/\d+"
_VALUE = rf"({_SPREAD}|{_NUMBER}|{_MARKER})"
CELL = re.compile(rf"^({_VALUE}( / {_VALUE})?)?$")


# ------------------------------------------------------------------- cells, no simulation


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


def test_spread_cells_and_tables():
    assert spread_cell({"n": 0, "median": None, "p5": None, "p95": None}, "") == "none"
    assert spread_cell({"n": 3, "median": 0.5, "p5": 0.25, "p95": 2.0}, "s") == "0.5 s [0.25, 2] (n=3)"
    assert table(["a", "b"], [["1", "x|y"]]) == "| a | b |\n|---|---|\n| 1 | x/y |"


# -------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    rep = reproduce(make_settings(out=out, quick=True, jobs=2), progress=False)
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


@pytest.mark.slow
def test_quick_report_has_every_section(quick):
    rep, path, text = quick
    for heading in SECTIONS:
        assert heading in text, heading
    assert "ecpid reproduce" in text and "--quick" in text  # how it was made, how to redo it
    assert rep.plants == {"ideal": None, "mujoco": None}  # both plants ran


@pytest.mark.slow
def test_quick_report_numbers_are_finite_or_marked(quick):
    _, _, text = quick
    for line in text.splitlines():
        # Non-finite values appear only inside divergence reasons ("not finite (inf)").
        if re.search(r"\b(nan|inf)\b", line, re.IGNORECASE):
            assert "diverged" in line, line
    tables = _tables(text)
    assert len(tables) >= 8
    for table_rows in tables:
        header, _, *rows = table_rows
        data_columns = [i for i, name in enumerate(header)
                        if name not in ("source", "controller", "plant", "loop", "scenario", "tau",
                                        "claim", "verdict", "ideal twin", "MuJoCo", "figure",
                                        "mechanism", "depends on the car's tyre model", "verdict (Magic Formula)",
                                        "depends on the tyre model", "MuJoCo, contact tyres")]
        for row in rows:
            for i in data_columns:
                assert CELL.match(row[i]), (header[i], row[i])


@pytest.mark.slow
def test_quick_report_table2_has_paper_and_both_plants(quick):
    _, _, text = quick
    table2 = next(t for t in _tables(text) if t[0][0] == "source" and "rise yaw (s)" in t[0])
    sources = {row[0] for row in table2[2:]}
    assert sources == {"paper", "ideal twin", "MuJoCo", "MuJoCo, contact tyres"}
    controllers = {row[1] for row in table2[2:] if row[0] == "MuJoCo"}
    assert set(UNTRAINED) | {"pid", "pid_aw"} <= controllers
    assert ["paper", "EC-PIDUNN", "9.65", "6.65", "1.9", "3.7", "0 %", "0 %"] in table2


def test_the_car_loops_are_named_as_in_the_scenarios(quick):
    from ecpid.sim.scenario import load_scenario
    from ecpid.studies.reproduce.report import TABLE2_HEADER

    loops = set(load_scenario("ackermann_paper").loops)
    assert loops == {"speed", "yaw"} and {h.split()[1] for h in TABLE2_HEADER[2:]} == loops
    _, _, text = quick
    # "steering" and "heading" only where the report says what the paper calls the loop.
    assert [line for line in text.splitlines() if re.search(r"steering|heading", line, re.I)] == [
        line for line in text.splitlines() if "the paper's \"steering\" columns are the heading loop" in line]


@pytest.mark.slow
def test_quick_report_figures_are_valid_pngs(quick):
    from PIL import Image  # only this test reads the PNGs back

    _, path, text = quick
    names = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert MAIN_FIGURE in names and "car_path.png" in names
    assert len(names) >= 12
    for name in names:
        file = path.parent / name
        assert file.read_bytes()[:8] == PNG_SIGNATURE, name
        with Image.open(file) as image:
            image.verify()
        with Image.open(file) as image:
            assert image.size[0] >= 400 and image.size[1] >= 300, name


@pytest.mark.slow
def test_quick_verdicts_cover_every_claim(quick):
    rep, _, text = quick
    keys = {(v.claim, v.controller) for v in rep.verdicts}
    for claim in claims.CLAIMS:
        for controller in UNTRAINED:
            assert (claim.key, controller) in keys
    for verdict in rep.verdicts:
        assert verdict.verdict in VERDICTS
        assert verdict.verdict == claims.combine(verdict.outcomes)
        assert f"**{verdict.verdict}**" in text


@pytest.mark.slow
def test_quick_report_reuses_the_stored_sweeps(quick):
    rep, _, _ = quick
    again = reproduce(rep.settings, progress=False)
    sweeps = [*again.seeds.values(), *again.sensitivity.values(), *again.robustness.values(),
              *again.periods.values()]
    assert sum(s.computed for s in sweeps) == 0 and sum(s.cached for s in sweeps) > 0
    assert [(v.claim, v.controller, v.verdict, v.evidence) for v in again.verdicts] == [
        (v.claim, v.controller, v.verdict, v.evidence) for v in rep.verdicts]


@pytest.mark.slow
def test_quick_report_says_whether_each_car_verdict_depends_on_the_tyre_model(quick):
    rep, _, text = quick
    car = [v for v in rep.verdicts if v.claim in ("zero_overshoot", "faster_settling", "no_training")]
    assert car and all(v.tyre_variant is not None for v in car)
    assert all(v.tyre_variant is None for v in rep.verdicts if v not in car)
    assert "### Does a car verdict depend on the tyre model?" in text
    for v in car:
        assert v.tyre_dependence in ("no", f"yes: with contact tyres it {v.tyre_variant}")
        assert f"| {v.claim} | {v.controller} | **{v.verdict}** | {v.tyre_dependence} |" in text


@pytest.mark.slow
def test_quick_report_explains_the_verdicts_with_the_analysis(quick):
    rep, _, text = quick
    # The pan-tilt table shows the authors' error sampling on the twin, and says it is a definition.
    assert "after-step error (the authors' sampling)" in text and "is a definition" in text
    after = rep.after_step["pan_tilt_disturbed", "pid"]
    assert after.get("pan", "rms_error") != rep.record("pan_tilt_disturbed", "ideal", "pid").get("pan", "rms_error")
    # The Why section quotes the analysis: the reference law's pan radii on the three plants.
    ref = {v: rep.analysis["pan_tilt_paper", v]["ecpidunn_ref"]["loops"]["pan"]["spectral_radius"]
           for v in ("ideal", "mujoco", "ideal_euler")}
    assert ref["ideal"] < 1.0 < ref["mujoco"] < ref["ideal_euler"]
    why = text.split("## 7. Why")[1].split("## 8.")[0]
    for value in ref.values():
        assert f"{value:.4g}" in why
    assert all(v.claim in why for v in rep.verdicts)
    # The control-period study has a radius for every LTI controller, period and plant variant.
    for scenario, periods in rep.settings.periods.items():
        for variant in ("ideal", "ideal_euler", "mujoco"):
            for period in periods:
                assert rep.period_radius[scenario, variant, period, "pid"] is not None
    assert "periods.png" in text
