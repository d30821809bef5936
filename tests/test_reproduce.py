"""``ecpid reproduce``: the quick report end to end, the verdict rules, resuming."""

from __future__ import annotations

import math
import re
import tomllib

import numpy as np
import pytest

from ecpid.scenario import toml_value

from ecpid import cli
from ecpid import reproduce as rp
from ecpid.report import MAIN_FIGURE

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SECTIONS = ("## Summary", "## 1. Table 2", "### 1b.", "## 2. Pan-tilt RMS", "## 3. Seed robustness",
            "## 4. Sensitivity", "## 5. Sensor noise", "## 6. Verdicts", "## Regenerate")
VERDICTS = {"holds", "holds only on the ideal twin", "holds only under MuJoCo", "does not hold"}
# A table cell is a number (with unit, or a median [p5, p95] (n=k) spread, or two numbers
# "a / b"), or says why there is none.
_NUMBER = r"-?\d+(\.\d+)?(e[-+]?\d+)?( %| s| rad)?"
_SPREAD = rf"{_NUMBER} \[{_NUMBER}, {_NUMBER}\] \(n=\d+\)"
_MARKER = r"diverged|not settled|not reached|n/a|none|not run|failed|\d+/\d+"
_VALUE = rf"({_SPREAD}|{_NUMBER}|{_MARKER})"
CELL = re.compile(rf"^({_VALUE}( / {_VALUE})?)?$")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    settings = rp.make_settings(out=out, quick=True, jobs=2)
    rep = rp.reproduce(settings)
    from ecpid.report import write_report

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


def test_quick_report_has_every_section(quick):
    rep, path, text = quick
    for heading in SECTIONS:
        assert heading in text, heading
    assert "ecpid reproduce" in text and "--quick" in text  # how it was made, how to redo it
    assert rep.plants == {"ideal": None, "mujoco": None}  # both plants ran


def test_quick_report_numbers_are_finite_or_marked(quick):
    _, _, text = quick
    for line in text.splitlines():
        # Non-finite values appear only inside divergence reasons ("not finite (inf)").
        if re.search(r"\b(nan|inf)\b", line, re.IGNORECASE):
            assert "diverged" in line, line
    tables = _tables(text)
    assert len(tables) >= 8
    for table in tables:
        header, _, *rows = table
        data_columns = [i for i, name in enumerate(header)
                        if name not in ("source", "controller", "plant", "loop", "scenario", "tau",
                                        "claim", "verdict", "ideal twin", "MuJoCo", "figure")]
        for row in rows:
            for i in data_columns:
                assert CELL.match(row[i]), (header[i], row[i])


def test_quick_report_table2_has_paper_and_both_plants(quick):
    rep, _, text = quick
    table2 = next(t for t in _tables(text) if t[0][0] == "source" and "rise steering (s)" in t[0])
    sources = {row[0] for row in table2[2:]}
    assert sources == {"paper", "ideal twin", "MuJoCo"}
    controllers = {row[1] for row in table2[2:] if row[0] == "MuJoCo"}
    assert set(rp.UNTRAINED) | {"pid", "pid_aw"} <= controllers
    assert ["paper", "EC-PIDUNN", "9.65", "6.65", "1.9", "3.7", "0 %", "0 %"] in table2


def test_quick_report_figures_are_valid_pngs(quick):
    from PIL import Image

    rep, path, text = quick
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


def test_quick_verdicts_cover_every_claim(quick):
    rep, _, text = quick
    keys = {(v.claim, v.controller) for v in rep.verdicts}
    for claim in rp.CLAIMS:
        for controller in rp.UNTRAINED:
            assert (claim.key, controller) in keys
    for verdict in rep.verdicts:
        assert verdict.verdict in VERDICTS
        assert verdict.verdict == rp.combine(verdict.outcomes)
        assert f"**{verdict.verdict}**" in text


def test_quick_report_resumes_from_stored_runs(quick):
    rep, _, _ = quick
    sweep = rep.seeds[rp.PAN_TILT_STEP]
    again = rp.run_sweep_records(rep.settings, rp.PAN_TILT_STEP, sweep.name, rep.available,
                                 seeds=list(range(rep.settings.seeds)), controllers=list(rp.UNTRAINED))
    assert again.computed == 0 and again.cached == len({r.seed for r in sweep.records}) * 2 * 2
    for a, b in zip(again.records, sweep.records):
        assert (a.seed, a.controller, a.plant, a.diverged) == (b.seed, b.controller, b.plant, b.diverged)
        assert a.metrics.keys() == b.metrics.keys()
        for loop in a.metrics:  # bit for bit, NaN where the metric does not exist
            np.testing.assert_array_equal(list(a.metrics[loop].values()), list(b.metrics[loop].values()))


# ----------------------------------------------------------------- rules, no simulation


def test_combine_names_every_case():
    assert rp.combine({"ideal": True, "mujoco": True}) == "holds"
    assert rp.combine({"ideal": True, "mujoco": False}) == "holds only on the ideal twin"
    assert rp.combine({"ideal": False, "mujoco": True}) == "holds only under MuJoCo"
    assert rp.combine({"ideal": False, "mujoco": False}) == "does not hold"
    assert rp.combine({"ideal": None, "mujoco": True}) == "holds under MuJoCo (ideal twin not run)"


def _record(scenario, controller, diverged=False, **loops):
    return rp.Record(scenario, "mujoco", controller, 0, diverged, 1.0 if diverged else None,
                     "output not finite" if diverged else None, {} if diverged else loops)


def _fake(records):
    rep = rp.Reproduction(rp.make_settings(quick=True), {"ideal": "x", "mujoco": None}, [], {}, {}, {})
    rep.records = {(r.scenario, r.plant, r.controller): r for r in records}
    return rep


def test_zero_overshoot_needs_the_response_to_rise():
    never_rises = {"rise_time": math.nan, "settling_time": math.nan, "overshoot_pct": 0.0}
    clean = {"rise_time": 3.0, "settling_time": 5.0, "overshoot_pct": 0.4}
    rep = _fake([_record(rp.TABLE_SCENARIO, "a", speed=never_rises, yaw=clean),
                 _record(rp.TABLE_SCENARIO, "b", speed=clean, yaw=clean),
                 _record(rp.TABLE_SCENARIO, "c", speed=clean, yaw={**clean, "overshoot_pct": 0.6}),
                 _record(rp.TABLE_SCENARIO, "d", diverged=True)])
    assert rp.claim_zero_overshoot(rep, "a", "mujoco")[0] is False
    assert rp.claim_zero_overshoot(rep, "b", "mujoco")[0] is True
    assert rp.claim_zero_overshoot(rep, "c", "mujoco")[0] is False  # 0.6 % does not round to 0 %
    ok, text = rp.claim_zero_overshoot(rep, "d", "mujoco")
    assert ok is False and "diverged" in text


def test_faster_settling_against_a_pid_that_never_settles():
    settles = {"rise_time": 1.0, "settling_time": 4.0, "overshoot_pct": 0.0}
    never = {"rise_time": 1.0, "settling_time": math.nan, "overshoot_pct": 10.0}
    slow = {**settles, "settling_time": 9.0}
    rep = _fake([_record(rp.TABLE_SCENARIO, "pid", speed=never, yaw=slow),
                 _record(rp.TABLE_SCENARIO, "fast", speed=settles, yaw=settles),
                 _record(rp.TABLE_SCENARIO, "neither", speed=never, yaw=settles),
                 _record(rp.TABLE_SCENARIO, "slower", speed=settles, yaw={**settles, "settling_time": 9.5})])
    assert rp.claim_faster_settling(rep, "fast", "mujoco")[0] is True
    assert rp.claim_faster_settling(rep, "neither", "mujoco")[0] is False  # both never settle
    assert rp.claim_faster_settling(rep, "slower", "mujoco")[0] is False


def test_tuned_ecpidunn_is_compared_with_the_tuned_pid():
    step = {"rise_time": 1.0, "overshoot_pct": 0.0}
    rep = _fake([_record(rp.TABLE_SCENARIO, "pid", speed={**step, "settling_time": 9.0},
                         yaw={**step, "settling_time": 9.0}),
                 _record(rp.TABLE_SCENARIO, "pid_tuned", speed={**step, "settling_time": 2.0},
                         yaw={**step, "settling_time": 2.0}),
                 _record(rp.TABLE_SCENARIO, "ecpidunn_tuned", speed={**step, "settling_time": 3.0},
                         yaw={**step, "settling_time": 3.0})])
    ok, text = rp.claim_faster_settling(rep, "ecpidunn_tuned", "mujoco")
    assert ok is False and "pid_tuned" in text  # faster than pid, slower than pid_tuned
    del rep.records[rp.TABLE_SCENARIO, "mujoco", "pid_tuned"]  # no tuned PID: the paper's PID
    assert rp.claim_faster_settling(rep, "ecpidunn_tuned", "mujoco")[0] is True


def test_no_training_counts_seeds_that_work():
    settles = {"rise_time": 1.0, "settling_time": 4.0, "overshoot_pct": 0.0, "rms_error": 0.1}
    never = {**settles, "settling_time": math.nan}
    records = []
    for seed in range(20):
        for scenario in rp.STEP_SCENARIOS:
            loops = {"a": never if (seed == 0 and scenario == rp.PAN_TILT_STEP) else settles}
            records.append(rp.Record(scenario, "mujoco", "ecpidunn_ref", seed, False, None, None, loops))
    rep = _fake([])
    rep.seeds = {"x": rp.Sweep("x", "x", records, None, 0, 0, 0)}
    ok, text = rp.claim_no_training(rep, "ecpidunn_ref", "mujoco")
    assert ok is True and "19 of 20 seeds" in text  # 95 % is enough
    records[2].metrics = {"a": never}  # seed 1 fails too: 90 %
    assert rp.claim_no_training(rep, "ecpidunn_ref", "mujoco")[0] is False
    records[2].metrics, records[3].diverged = {"a": settles}, True  # one divergence is too many
    assert rp.claim_no_training(rep, "ecpidunn_ref", "mujoco")[0] is False


def test_combined_rms_is_the_rms_of_the_pointing_error_vector():
    pan, tilt = np.array([0.1, -0.2, 0.3]), np.array([0.05, 0.0, -0.1])
    rms = lambda x: float(np.sqrt(np.mean(x * x)))  # noqa: E731
    norm = np.sqrt(pan * pan + tilt * tilt)  # the error vector's length at each sample
    assert rp.combined_rms(rms(pan), rms(tilt)) == pytest.approx(rms(norm))
    assert rp.combined_rms(None, 0.1) is None


def test_robustness_levels_scale_the_authors_disturbances():
    settings = rp.make_settings(quick=True)  # levels 0 and 3
    levels = rp.robustness_levels(settings, rp.PAN_TILT_SCENARIO)
    by = {(kind, level): tomllib.loads(f"v = {text}")["v"] for kind, level, text in levels}
    assert by["noise", 0.0] == [] and by["disturbance", 0.0] == []
    assert [d["std"] for d in by["noise", 3.0]] == pytest.approx([3e-3, 3e-3])
    # pan_tilt_disturbed: 0.1 sin 2t on pan, 0.05 cos 3t on tilt
    assert [d["signal"]["amplitude"] for d in by["disturbance", 3.0]] == pytest.approx([0.3, 0.15])
    assert [d["signal"]["omega"] for d in by["disturbance", 3.0]] == [2.0, 3.0]


def test_toml_value_round_trips():
    value = {"a": [1, 2.5e-7, "x\"y"], "b": {"c": True}}
    assert tomllib.loads(f"v = {toml_value(value)}")["v"] == value
    with pytest.raises(ValueError, match="finite"):
        toml_value(math.inf)


@pytest.mark.parametrize("argv, key", [(["--seeds", "0"], "--seeds"), (["--jobs", "0"], "--jobs")])
def test_cli_rejects_bad_counts_before_running(tmp_path, capsys, argv, key):
    assert cli.main(["reproduce", "--out", str(tmp_path), *argv]) == 2
    assert key in capsys.readouterr().err
    assert not (tmp_path / "report.md").exists()
