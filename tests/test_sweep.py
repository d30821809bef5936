"""``ecpid sweep``: grid parsing, validation first, same table on every backend,
resuming, cache invalidation, failures in rows, and the summary."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from ecpid.errors import ConfigError
from ecpid.job import execute
from ecpid.results import results_dict
from ecpid.scenario import load_scenario
from ecpid.sweep import (SUMMARY_METRICS, format_summary, parse_grid, parse_seed_list, run_options,
                         run_sweep, split_top_level)

ECPID = [sys.executable, "-m", "ecpid"]

# Sensor noise makes every seed give other numbers, so the seeds really are swept.
NOISE = """
[[disturbances]]
type = "sensor_noise"
loop = "pan"
std = 0.01
"""
RHO = "controllers.ecpidunn_ref.rho0"
GRID = {RHO: ["[0.1,0.3,0.4]", "[0.2,0.2,0.2]"]}
CONTROLLERS = ["pid", "ecpidunn_ref"]


@pytest.fixture
def scenario_file(write_scenario):
    return write_scenario(duration=0.5, extra=NOISE)


def sweep(path, out, **options):
    """The small sweep of these tests: 2 rho0 x 3 seeds x 2 controllers = 12 rows."""
    for key, value in (("grid", GRID), ("seeds", [0, 1, 2]), ("controllers", CONTROLLERS), ("jobs", 1)):
        options.setdefault(key, value)
    return run_sweep(path, out=out, **options)


def read(result):
    return pq.read_table(result.table)


# ------------------------------------------------------------------------- parsing


def test_grid_values_split_on_top_level_commas_only():
    assert split_top_level("[0.1,0.3,0.4],[0.2,0.2,0.2]") == ["[0.1,0.3,0.4]", "[0.2,0.2,0.2]"]
    assert split_top_level('"a,b", \'c,d\',3') == ['"a,b"', "'c,d'", "3"]
    assert split_top_level("{ a = 1, b = [2, 3] },4") == ["{ a = 1, b = [2, 3] }", "4"]
    for bad in ("[1,2", "1]", "[1,2}", '"open'):
        with pytest.raises(ValueError):
            split_top_level(bad)
    assert parse_grid([f"{RHO}=[0.1,0.3,0.4],[0.2,0.2,0.2]", "controllers.pid.preset=\"textbook\",\"fair\""]) == {
        RHO: ["[0.1,0.3,0.4]", "[0.2,0.2,0.2]"], "controllers.pid.preset": ['"textbook"', '"fair"']}
    for bad in (["kp"], ["=1,2"], ["a..b=1"], ["a=1,,2"], ["a=[1,2"], ["a=1", "a=2"]):
        with pytest.raises(ConfigError):
            parse_grid(bad)
    assert parse_seed_list("0, 3,7") == [0, 3, 7]
    for bad in ("0,x", "1,1"):
        with pytest.raises(ConfigError):
            parse_seed_list(bad)


def test_every_point_is_validated_before_any_run(scenario_file, tmp_path):
    # The bad value is the last point: nothing may run, nothing may be written.
    grid = {"loops.pan.gains.kp": ["2.9", "3.1", "-x"]}
    with pytest.raises(ConfigError, match="sweep point loops.pan.gains.kp=-x"):
        sweep(scenario_file, tmp_path / "out", grid=grid)
    with pytest.raises(ConfigError, match="unknown key 'kq'"):
        sweep(scenario_file, tmp_path / "out", grid={"loops.pan.gains.kq": ["1", "2"]})
    with pytest.raises(ConfigError, match="unknown controller 'pdi'"):
        sweep(scenario_file, tmp_path / "out", controllers=["pdi"])
    with pytest.raises(ConfigError, match="seed"):
        sweep(scenario_file, tmp_path / "out", seeds=[-1])
    with pytest.raises(ConfigError, match="--jobs"):
        sweep(scenario_file, tmp_path / "out", jobs=0)
    with pytest.raises(ConfigError, match="one of --seed, --seeds"):
        sweep(scenario_file, tmp_path / "out", options=run_options(seed=3))
    with pytest.raises(ConfigError, match="no such overlay"):
        sweep(scenario_file, tmp_path / "out", overlays=[tmp_path / "missing.toml"])
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------ the table


def test_table_columns_and_rows(scenario_file, tmp_path):
    result = sweep(scenario_file, tmp_path)
    table = read(result)
    assert table.num_rows == 12
    names = table.column_names
    assert names[:3] == [RHO, "seed", "controller"] and names[-5:] == [
        "diverged", "diverged_at", "reason", "error", "hash"]
    assert {"pan.overshoot_pct", "pan.settling_time", "tilt.rms_error", "tilt.control_tv"} <= set(names)
    rows = table.to_pylist()
    assert rows[0][RHO] == [0.1, 0.3, 0.4] and rows[-1][RHO] == [0.2, 0.2, 0.2]
    assert [r["seed"] for r in rows[:6]] == [0, 0, 1, 1, 2, 2]
    assert [r["controller"] for r in rows[:4]] == CONTROLLERS * 2
    assert all(r["error"] is None and isinstance(r["diverged"], bool) for r in rows)
    # The PID's configuration does not contain rho0: both rho0 points share its run.
    pid = [r["hash"] for r in rows if r["controller"] == "pid"]
    ref = [r["hash"] for r in rows if r["controller"] == "ecpidunn_ref"]
    assert pid[:3] == pid[3:] and len(set(pid)) == 3 and len(set(ref)) == 6
    assert result.computed == 9 and len(list((result.folder / "runs").glob("*.json"))) == 9
    # Seeds change the numbers (sensor noise).
    assert len({r["pan.rms_error"] for r in rows if r["controller"] == "pid"}) == 3


def test_each_run_is_a_normal_scenario_run(scenario_file, tmp_path):
    rows = sweep(scenario_file, tmp_path).rows
    scenario = load_scenario(str(scenario_file), [f"{RHO}=[0.2,0.2,0.2]", "seed=2"])
    direct = results_dict(execute(scenario, None, record=False))["controllers"]  # all controllers at once
    for row in rows[-2:]:
        assert row["seed"] == 2 and row[RHO] == [0.2, 0.2, 0.2]
        for loop, metrics in direct[row["controller"]]["loops"].items():
            for metric, value in metrics.items():
                assert row[f"{loop}.{metric}"] == value, (row["controller"], loop, metric)


def test_same_table_on_every_backend(scenario_file, tmp_path):
    serial = read(sweep(scenario_file, tmp_path / "serial"))
    pooled = read(sweep(scenario_file, tmp_path / "pool", jobs=2))
    assert pooled.equals(serial)


def test_same_table_on_ray(scenario_file, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (extra 'ray' of ecpid)")
    serial = read(sweep(scenario_file, tmp_path / "serial"))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)  # kept small: start-up cost
    try:
        on_ray = read(sweep(scenario_file, tmp_path / "ray", backend="ray"))
    finally:
        ray.shutdown()
    assert on_ray.equals(serial)


def test_summary_matches_the_table(scenario_file, tmp_path):
    result = sweep(scenario_file, tmp_path, grid={"controllers.pid.loops.pan.kd": ["3.5", "1e308"]})
    table = read(result)
    controller = np.array(table.column("controller").to_pylist())
    diverged = np.array(table.column("diverged").to_pylist(), dtype=bool)
    # kd = 1e308 makes the textbook PID's derivative overflow: divergence rows.
    huge = np.array(table.column("controllers.pid.loops.pan.kd").to_pylist()) > 1e300
    pid = controller == "pid"
    assert diverged[pid & huge].all() and not diverged[pid & ~huge].any()
    for name, entry in result.summary.items():
        mine = controller == name
        assert entry["runs"] == mine.sum() and entry["diverged_fraction"] == diverged[mine].mean()
        for loop in ("pan", "tilt"):
            for metric in SUMMARY_METRICS:
                column = table.column(f"{loop}.{metric}").to_numpy(zero_copy_only=False)[mine]
                column = column.astype(float)  # null -> NaN
                stats = entry["loops"][loop][metric]
                assert stats["n"] == np.isfinite(column).sum()
                if stats["n"]:
                    p5, p50, p95 = np.nanpercentile(column, [5, 50, 95])
                    assert (stats["p5"], stats["median"], stats["p95"]) == pytest.approx((p5, p50, p95),
                                                                                        rel=1e-12)
    text = format_summary(result.summary)
    assert "rms_error median [5%, 95%]" in text and "0.5 (3)" in text  # pid: 3 of 6 diverged


# ------------------------------------------------------------------- resuming, cache


def test_resumed_sweep_gives_the_uninterrupted_table(scenario_file, tmp_path):
    whole = read(sweep(scenario_file, tmp_path / "whole"))
    first = sweep(scenario_file, tmp_path / "resumed", limit=4)  # stops after 4 of its 9 runs
    # Not run: seed 2 of the first rho0 (its PID row shared by the second) and the
    # second rho0's EC-PIDUNN rows.
    assert first.computed == 4 and sum(r["error"] == "not run" for r in first.rows) == 6
    resumed = sweep(scenario_file, tmp_path / "resumed", jobs=2)
    assert (resumed.computed, resumed.cached) == (5, 4)
    assert read(resumed).equals(whole)
    again = sweep(scenario_file, tmp_path / "resumed")
    assert again.computed == 0 and again.cached == 9 and read(again).equals(whole)


@pytest.mark.parametrize("sig, jobs", [(signal.SIGKILL, 1), (signal.SIGINT, 2)])
def test_killed_sweep_resumes_to_the_uninterrupted_table(write_scenario, tmp_path, sig, jobs):
    path = write_scenario(duration=20.0, extra=NOISE)  # ~70 ms a run: time to stop it midway
    options = {"seeds": list(range(5))}  # 2 x 5 x 2 = 20 rows, 15 runs
    argv = [*ECPID, "sweep", str(path), "--seeds", "5", "--grid", f"{RHO}={','.join(GRID[RHO])}",
            "--controllers", ",".join(CONTROLLERS), "--jobs", str(jobs), "--out", str(tmp_path / "cli")]
    # Restore default SIGINT in the child: a backgrounded parent shell would ignore it.
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    runs = tmp_path / "cli" / "pan_test-sweep" / "runs"
    deadline = time.monotonic() + 120
    while len(list(runs.glob("*.json"))) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert proc.poll() is None, "the sweep finished before it could be stopped"
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=30)
    stored = len(list(runs.glob("*.json")))
    assert 2 <= stored < 15
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "run the same command again" in stderr
    whole = read(sweep(path, tmp_path / "whole", **options))
    resumed = sweep(path, tmp_path / "cli", **options)
    assert resumed.computed == 15 - stored
    assert read(resumed).equals(whole)


def test_changed_configuration_never_reuses_a_stored_run(scenario_file, tmp_path):
    base = sweep(scenario_file, tmp_path, seeds=[0])
    assert base.computed == 3
    hashes = {r["hash"] for r in base.rows}
    changed = sweep(scenario_file, tmp_path, seeds=[0], overrides=["loops.tilt.gains.kp=3.0"])
    assert changed.computed == 3 and not hashes & {r["hash"] for r in changed.rows}
    # So is an overlay, and editing the scenario file.
    overlay = tmp_path / "tuned.toml"
    overlay.write_text("[controllers.pid.loops.pan]\nkp = 3.3\n")
    tuned = sweep(scenario_file, tmp_path, seeds=[0], overlays=[overlay])
    assert tuned.computed == 1 and tuned.cached == 2  # only the PID's configuration changed
    assert tuned.rows[0]["pan.rms_error"] != base.rows[0]["pan.rms_error"]
    scenario_file.write_text(scenario_file.read_text().replace("kp = 2.9", "kp = 2.8"))
    edited = sweep(scenario_file, tmp_path, seeds=[0])
    assert edited.computed == 3 and edited.rows[0]["pan.rms_error"] != base.rows[0]["pan.rms_error"]
    # A stored file whose configuration is not the run's (stale, or a hash collision),
    # or a torn one, is computed again.
    runs = edited.folder / "runs"
    first, second = (runs / f"{r['hash']}.json" for r in edited.rows[:2])
    document = json.loads(first.read_text())
    document["config"]["scenario"]["duration"] = 0.4
    first.write_text(json.dumps(document))
    second.write_text(second.read_text()[:100])
    again = sweep(scenario_file, tmp_path, seeds=[0])
    assert (again.computed, again.cached) == (2, 1)
    assert [r["pan.rms_error"] for r in again.rows] == [r["pan.rms_error"] for r in edited.rows]


# ------------------------------------------------------------------------ failures


def test_a_failed_run_is_a_row_and_the_sweep_goes_on(scenario_file, tmp_path, monkeypatch):
    import ecpid.job

    real = ecpid.job.execute

    def flaky(scenario, *args, **kwargs):
        if scenario.seed == 1:
            raise RuntimeError("boom")
        return real(scenario, *args, **kwargs)

    monkeypatch.setattr(ecpid.job, "execute", flaky)
    result = sweep(scenario_file, tmp_path)
    failed = [r for r in result.rows if r["error"] is not None]
    assert len(failed) == 4 and all(r["seed"] == 1 for r in failed)
    assert all(r["error"] == "RuntimeError: boom" and r["diverged"] is None
               and r["pan.rms_error"] is None for r in failed)
    assert result.failed == 3 and result.computed == 6
    assert result.summary["pid"]["failed"] == 2 and result.summary["pid"]["diverged_fraction"] == 0.0
    monkeypatch.setattr(ecpid.job, "execute", real)
    retried = sweep(scenario_file, tmp_path)  # failures are not stored: tried again
    assert (retried.computed, retried.failed) == (3, 0)
    assert all(r["error"] is None for r in retried.rows)


def test_divergence_is_recorded_with_its_reason(scenario_file, tmp_path):
    rows = sweep(scenario_file, tmp_path, grid={"controllers.pid.loops.pan.kd": ["1e308"]}, seeds=[0]).rows
    pid, ref = rows
    assert pid["diverged"] is True and pid["diverged_at"] == 0.0 and "not finite" in pid["reason"]
    assert pid["pan.rms_error"] is None and pid["error"] is None
    assert ref["error"] is None  # the other controller's run went on


def test_record_keeps_a_recording_per_run(scenario_file, tmp_path):
    result = sweep(scenario_file, tmp_path, grid={}, seeds=[0], record=True)
    for row in result.rows:
        assert (result.folder / "runs" / row["hash"] / "pan_test" / "recording.rrd").stat().st_size > 0
    assert sweep(scenario_file, tmp_path, grid={}, seeds=[0], record=True).cached == 2


# ----------------------------------------------------------------------------- CLI


def test_cli_sweep_prints_summary_and_exits_2_on_bad_input(scenario_file, tmp_path):
    out = tmp_path / "cli"
    bad = subprocess.run([*ECPID, "sweep", str(scenario_file), "--grid", "loops.pan.gains.kp=1,[2",
                          "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert "--grid" in bad.stderr and "Traceback" not in bad.stderr and not out.exists()
    good = subprocess.run([*ECPID, "sweep", str(scenario_file), "--seeds", "2", "--controllers", "pid",
                           "--grid", "loops.pan.gains.kp=2.9,3.1", "--jobs", "2", "--out", str(out),
                           "--name", "kp"], capture_output=True, text=True, timeout=120)
    assert good.returncode == 0, good.stderr
    assert "4 rows (4 runs): 4 computed, 0 stored before" in good.stdout
    assert f"table: {out / 'kp' / 'results.parquet'}" in good.stdout
    assert "overshoot_pct median [5%, 95%]" in good.stdout
    table = pq.read_table(out / "kp" / "results.parquet")
    assert table.column("loops.pan.gains.kp").to_pylist() == [2.9, 2.9, 3.1, 3.1]
