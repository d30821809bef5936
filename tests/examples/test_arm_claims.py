"""The example's claims file: the user's lead-lag judged against the fair PID over seeds."""

import json
from pathlib import Path

import pytest

import ecpid

CLAIMS = Path(__file__).resolve().parents[2] / "examples" / "two_link_arm" / "claims.toml"


@pytest.mark.slow  # 12 runs of the arm, about 2 s
def test_the_lead_lag_is_judged_against_the_fair_pid(tmp_path):
    result = ecpid.audit(CLAIMS, seeds=6, out=tmp_path, jobs=1)  # 6 seeds: p can reach 2^-6 < 0.05
    assert result.computed == 12 and result.failed == 0
    outcomes = {v.id: {loop: o.outcome for loop, o in v.plants["mujoco"].loops.items()} for v in result.verdicts}
    # Measured (the forearm's mass drawn per seed): the lead-lag never settles the shoulder within
    # the run, and overshoots both joints, but settles and tracks the elbow better, on every seed.
    assert outcomes == {"settles-faster": {"shoulder": "does not hold", "elbow": "holds"},
                        "less-overshoot": {"shoulder": "does not hold", "elbow": "does not hold"},
                        "lower-rms": {"shoulder": "does not hold", "elbow": "holds"}}
    assert all(v.verdict == "does not hold" for v in result.verdicts)
    doc = json.loads((tmp_path / "arm_claims" / "verdicts.json").read_text())
    elbow = doc["claims"][0]["plants"]["mujoco"]["loops"]["elbow"]
    assert elbow["p_value"] == 2.0 ** -6 and elbow["difference"] < 0 < elbow["baseline_value"]
    assert "## Verdicts" in (tmp_path / "arm_claims" / "report.md").read_text()
