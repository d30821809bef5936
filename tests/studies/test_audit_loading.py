"""Bad claims files: one line naming the file, the claim id and the key, before any run."""

from __future__ import annotations

import textwrap

import pytest

from ecpid.__main__ import main
from ecpid.errors import ConfigError
from ecpid.studies.audit import plan
from ecpid.studies.audit.loading import load_claims, plant_overrides
from ecpid.studies.audit.schema import min_seeds

HEAD = """
name = "bad"
seeds = 5
"""
CLAIM = """
[[claims]]
id = "c1"
statement = "lower RMS"
scenario = "pan_tilt_step"
controller = "ecpidunn_ref"
rule = {{ {rule} }}
"""


def _write(tmp_path, text):
    path = tmp_path / "claims.toml"
    path.write_text(textwrap.dedent(text))
    return path


def _claims(tmp_path, rule='metric = "rms_error", better_than = "pid"', head=HEAD, extra=""):
    return _write(tmp_path, head + CLAIM.format(rule=rule) + extra)


@pytest.mark.parametrize("rule, key, words", [
    ('metric = "rms_eror", max = 1.0', "claims.c1.rule.metric", "unknown metric 'rms_eror' (did you mean"),
    ('metric = "rms_error", better_than = "pdi"', "claims.c1.rule.better_than", "unknown controller 'pdi'"),
    ('metric = "rms_error", under = 1.0', "claims.c1.rule.under", "unknown key 'under'"),
    ('metric = "rms_error", max = 1.0, better_than = "pid"', "claims.c1.rule",
     "two rule forms in one claim: threshold and comparison"),
    ('metric = "rms_error"', "claims.c1.rule", "no rule form"),
    ('metric = "rms_error", near = 0.1', "claims.c1.rule", "needs near and rel"),
    ('metric = "rms_error", better_than = "ecpidunn_ref"', "claims.c1.rule.better_than", "compared with itself"),
    ('metric = "settling_time", max = 1.0, segment = 3', "claims.c1.rule.segment", "no step 3"),
])
def test_bad_rules_name_the_claim_and_key(tmp_path, rule, key, words):
    path = _claims(tmp_path, rule)
    with pytest.raises(ConfigError) as caught:
        load_claims(path)
    error = caught.value
    assert error.source == str(path) and error.key == key and words in error.message, str(error)
    assert str(error).startswith(f"{path}: {key}: ") and "\n" not in str(error)


@pytest.mark.parametrize("change, key, words", [
    (('controller = "ecpidunn_ref"', 'controller = "ecpidun_ref"'), "claims.c1.controller",
     "unknown controller 'ecpidun_ref' (did you mean 'ecpidunn_ref'?)"),
    (('scenario = "pan_tilt_step"', 'scenario = "pan_tilt_stp"'), "claims.c1.scenario", "unknown scenario"),
    (('scenario = "pan_tilt_step"', 'scenario = "pan_tilt_step"\nloops = ["yaw"]'), "claims.c1.loops",
     "unknown loop 'yaw'"),
    (('scenario = "pan_tilt_step"', 'scenario = "pan_tilt_step"\nplants = ["twin"]'), "claims.c1.plants",
     "unknown plant 'twin'"),
    (('id = "c1"', 'id = "c 1"'), "claims.0.id", "should match pattern"),
    (('statement = "lower RMS"', 'statment = "lower RMS"'), "claims.c1.statment", "unknown key 'statment'"),
])
def test_bad_names_in_a_claim(tmp_path, change, key, words):
    text = (HEAD + CLAIM.format(rule='metric = "rms_error", better_than = "pid"')).replace(*change)
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as caught:
        load_claims(path)
    assert caught.value.key == key and words in caught.value.message, str(caught.value)


def test_duplicate_ids_alpha_and_plants(tmp_path):
    twice = HEAD + CLAIM.format(rule='metric = "rms_error", max = 1.0') * 2
    with pytest.raises(ConfigError, match="duplicate claim id 'c1'") as caught:
        load_claims(_write(tmp_path, twice))
    assert caught.value.key == "claims.c1.id"
    for alpha in ("0.0", "1.0", "1.5"):
        with pytest.raises(ConfigError) as caught:
            load_claims(_claims(tmp_path, head=HEAD + f"alpha = {alpha}\n"))
        assert caught.value.key == "alpha"
    bad_plant = HEAD + '[plants]\nmujoco = { plant = "mujoco", "model_params.tyre_model" = "contact" }\n'
    with pytest.raises(ConfigError) as caught:
        load_claims(_claims(tmp_path, 'metric = "rms_error", max = 1.0', head=bad_plant))
    assert caught.value.key == "claims.c1.scenario" and "plant 'mujoco'" in caught.value.message
    with pytest.raises(ConfigError, match="unknown key 'plantz'"):
        load_claims(_claims(tmp_path, head=HEAD + "[plantz]\n"))


def test_too_few_seeds_for_a_comparison_says_why(tmp_path):
    assert [min_seeds(a) for a in (0.5, 0.25, 0.1, 0.05, 0.01)] == [1, 2, 4, 5, 7]
    path = _claims(tmp_path, head='name = "bad"\nseeds = 4\n')
    with pytest.raises(ConfigError) as caught:
        load_claims(path)
    message = caught.value.message
    assert caught.value.key == "claims.c1.rule.better_than"
    assert "needs at least 5 seeds" in message and "smallest one-sided p is 2^-n" in message and "0.0625" in message
    load_claims(path, seeds=5)  # enough with --seeds 5
    with pytest.raises(ConfigError) as caught:
        load_claims(_claims(tmp_path), seeds=3)
    assert "needs at least 5 seeds" in caught.value.message
    with pytest.raises(ConfigError) as caught:
        load_claims(path, seeds=0)
    assert caught.value.argument == "seeds"


def test_plant_overrides_are_flat_key_paths():
    assert plant_overrides({"plant": "mujoco", "model_params": {"tyre_model": "contact"}}) == {
        "plant": "mujoco", "model_params.tyre_model": "contact"}


def test_the_cli_exits_2_with_one_line_before_any_run(tmp_path, capsys, monkeypatch):
    def must_not_run(*args, **kwargs):
        raise AssertionError("ran before checking the claims")

    monkeypatch.setattr(plan, "sweep", must_not_run)
    path = _claims(tmp_path, 'metric = "rms", max = 1.0')
    out = tmp_path / "out"
    assert main(["audit", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"ecpid: error: {path}: claims.c1.rule.metric: " + err.split("claims.c1.rule.metric: ")[1]
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    assert main(["audit", str(tmp_path / "none.toml")]) == 2
    assert "no such claims file" in capsys.readouterr().err
    assert main(["audit", str(_claims(tmp_path)), "--jobs", "0", "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith("ecpid: error: --jobs: ")
