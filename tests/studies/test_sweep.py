"""ecpid.studies.sweep: validation first, same table on every backend, resuming, cache
invalidation, failures in rows, the runs and the summary. (``ecpid sweep`` itself, its
grid parsing and interruption: tests/cli/test_cli_sweep.py.)"""

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from ecpid.analysis.summary import SUMMARY_METRICS
from ecpid.errors import ConfigError, Interrupted
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario
from ecpid.studies.sweep import (SweepResult, SweepRun, counting_stored, load_point, plan_sweep, run_config,
                                 run_hash, table_rows)
from ecpid.studies.sweep import sweep as run_sweep

# Sensor noise makes every seed give other numbers, so the seeds really are swept.
NOISE = """
[[disturbances]]
type = "sensor_noise"
loop = "pan"
std = 0.01
"""
RHO = "controllers.ecpidunn_ref.rho0"
GRID = {RHO: [[0.1, 0.3, 0.4], [0.2, 0.2, 0.2]]}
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


# ---------------------------------------------------------------------- validation


def test_every_point_is_validated_before_any_run(scenario_file, tmp_path):
    # The bad value is the last point: nothing may run, nothing may be written.
    grid = {"loops.pan.gains.kp": [2.9, 3.1, "-x"]}
    with pytest.raises(ConfigError, match='sweep point loops.pan.gains.kp="-x"'):
        sweep(scenario_file, tmp_path / "out", grid=grid)
    with pytest.raises(ConfigError, match="unknown key 'kq'"):
        sweep(scenario_file, tmp_path / "out", grid={"loops.pan.gains.kq": [1, 2]})
    with pytest.raises(ConfigError, match="unknown controller 'pdi'") as info:
        sweep(scenario_file, tmp_path / "out", controllers=["pdi"])
    assert info.value.argument == "controllers"
    with pytest.raises(ConfigError, match="seed"):
        sweep(scenario_file, tmp_path / "out", seeds=[-1])
    with pytest.raises(ConfigError, match="^jobs: ") as info:
        sweep(scenario_file, tmp_path / "out", jobs=0)
    assert info.value.argument == "jobs"
    with pytest.raises(ConfigError, match="'seed' is both swept by the grid and given as seeds"):
        sweep(scenario_file, tmp_path / "out", grid={"seed": [1, 2]})
    with pytest.raises(ConfigError, match="no such overlay"):
        sweep(scenario_file, tmp_path / "out", overlays=[tmp_path / "missing.toml"])
    for options, argument in (({"seeds": []}, "seeds"), ({"grid": {"loops.pan.gains.kp": []}}, "grid"),
                              ({"backend": "dask"}, "backend"), ({"name": "a/b"}, "name"),
                              ({"jobs": True}, "jobs"), ({"jobs": 1.5}, "jobs")):
        with pytest.raises(ConfigError) as info:
            sweep(scenario_file, tmp_path / "out", **options)
        assert info.value.argument == argument, options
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
    direct = run_scenario(scenario).to_dict()["controllers"]  # all controllers at once
    for row in rows[-2:]:
        assert row["seed"] == 2 and row[RHO] == [0.2, 0.2, 0.2]
        for loop, metrics in direct[row["controller"]]["loops"].items():
            for metric, value in metrics.items():
                assert row[f"{loop}.{metric}"] == value, (row["controller"], loop, metric)


@pytest.mark.slow
def test_same_table_on_every_backend(scenario_file, tmp_path):
    serial = read(sweep(scenario_file, tmp_path / "serial"))
    pooled = read(sweep(scenario_file, tmp_path / "pool", jobs=2))
    assert pooled.equals(serial)


@pytest.mark.slow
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
    kd = "controllers.pid.loops.pan.kd"
    result = sweep(scenario_file, tmp_path, grid={kd: [3.5, 1e308]})
    table = read(result)
    controller = np.array(table.column("controller").to_pylist())
    diverged = np.array(table.column("diverged").to_pylist(), dtype=bool)
    # kd = 1e308 makes the textbook PID's derivative overflow: divergence rows.
    values = np.array(table.column(kd).to_pylist())
    huge = values > 1e300
    pid = controller == "pid"
    assert diverged[pid & huge].all() and not diverged[pid & ~huge].any()
    # One entry per grid point and controller, never pooled over points.
    assert [(e["point"], e["controller"]) for e in result.summary] == [
        ({kd: v}, c) for v in (3.5, 1e308) for c in CONTROLLERS]
    for entry in result.summary:
        mine = (controller == entry["controller"]) & (values == entry["point"][kd])
        assert entry["runs"] == mine.sum() == 3 and entry["diverged_fraction"] == diverged[mine].mean()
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
    text = result.format_summary()
    assert "rms_error (rad) median [5%, 95%]" in text and "overshoot_pct (%) median" in text
    lines = text.splitlines()
    huge_pid = [line.split() for line in lines if line.split()[:2] == ["1e+308", "pid"]]
    assert huge_pid == [["1e+308", "pid", loop, "3", "of", "3", "div", "div", "div"] for loop in ("pan", "tilt")]
    assert "div: the controller diverged" in text


# ------------------------------------------------------------------- resuming, cache


@pytest.mark.parametrize("jobs", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_resumed_sweep_gives_the_uninterrupted_table(scenario_file, tmp_path, jobs):
    whole = read(sweep(scenario_file, tmp_path / "whole"))
    first = sweep(scenario_file, tmp_path / "resumed", limit=4)  # stops after 4 of its 9 runs
    # Not run: seed 2 of the first rho0 (its PID row shared by the second) and the
    # second rho0's EC-PIDUNN rows.
    assert first.computed == 4 and sum(r["error"] == "not run" for r in first.rows) == 6
    resumed = sweep(scenario_file, tmp_path / "resumed", jobs=jobs)
    assert (resumed.computed, resumed.cached) == (5, 4)
    assert read(resumed).equals(whole)
    again = sweep(scenario_file, tmp_path / "resumed")
    assert again.computed == 0 and again.cached == 9 and read(again).equals(whole)


def test_changed_configuration_never_reuses_a_stored_run(scenario_file, tmp_path):
    base = sweep(scenario_file, tmp_path, seeds=[0])
    assert base.computed == 3
    hashes = {r["hash"] for r in base.rows}
    with pytest.raises(ConfigError, match="pan_test-sweep: holds the table of another sweep \\(other "
                                          "overrides: see sweep.json\\)"):
        sweep(scenario_file, tmp_path, seeds=[0], overrides=["loops.tilt.gains.kp=3.0"])
    assert pq.read_table(base.table).num_rows == len(base.rows) == 4  # the first table is untouched
    # With force the table is replaced, and the run store is shared by every sweep there.
    changed = sweep(scenario_file, tmp_path, seeds=[0], overrides=["loops.tilt.gains.kp=3.0"], force=True)
    assert changed.computed == 3 and not hashes & {r["hash"] for r in changed.rows}
    # So is an overlay, and editing the scenario file.
    overlay = tmp_path / "tuned.toml"
    overlay.write_text("[controllers.pid.loops.pan]\nkp = 3.3\n")
    tuned = sweep(scenario_file, tmp_path, seeds=[0], overlays=[overlay], force=True)
    assert tuned.computed == 1 and tuned.cached == 2  # only the PID's configuration changed
    assert tuned.rows[0]["pan.rms_error"] != base.rows[0]["pan.rms_error"]
    scenario_file.write_text(scenario_file.read_text().replace("kp = 2.9", "kp = 2.8"))
    edited = sweep(scenario_file, tmp_path, seeds=[0], force=True)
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
    from ecpid.studies import sweep as sweep_module

    real = sweep_module.run_batch

    def flaky(runs, **kwargs):  # the runs of seed 1 fail in their setup, the others run
        good = [j for j, (scenario, _) in enumerate(runs) if scenario.seed != 1]
        results = real([runs[j] for j in good], **kwargs)
        out = [RuntimeError("boom")] * len(runs)
        for j, result in zip(good, results):
            out[j] = result
        return out

    monkeypatch.setattr(sweep_module, "run_batch", flaky)
    result = sweep(scenario_file, tmp_path)
    failed = [r for r in result.rows if r["error"] is not None]
    assert len(failed) == 4 and all(r["seed"] == 1 for r in failed)
    assert all(r["error"] == "RuntimeError: boom" and r["diverged"] is None
               and r["pan.rms_error"] is None for r in failed)
    assert result.failed == 3 and result.computed == 6
    pid = [entry for entry in result.summary if entry["controller"] == "pid"]  # one per rho0 point
    assert [(e["failed"], e["diverged_fraction"]) for e in pid] == [(1, 0.0), (1, 0.0)]
    assert "4 rows have no result, their run failed with an error" in result.format_summary()
    monkeypatch.setattr(sweep_module, "run_batch", real)
    retried = sweep(scenario_file, tmp_path)  # failures are not stored: tried again
    assert (retried.computed, retried.failed) == (3, 0)
    assert all(r["error"] is None for r in retried.rows)


def test_divergence_is_recorded_with_its_reason(scenario_file, tmp_path):
    rows = sweep(scenario_file, tmp_path, grid={"controllers.pid.loops.pan.kd": [1e308]}, seeds=[0]).rows
    pid, ref = rows
    assert pid["diverged"] is True and pid["diverged_at"] == 0.0 and "not finite" in pid["reason"]
    assert pid["pan.rms_error"] is None and pid["error"] is None
    assert ref["error"] is None  # the other controller's run went on


def test_record_keeps_a_recording_per_run(scenario_file, tmp_path):
    result = sweep(scenario_file, tmp_path, grid={}, seeds=[0], record=True)
    for row in result.rows:
        assert (result.folder / "runs" / row["hash"] / "pan_test" / "recording.rrd").stat().st_size > 0
    assert sweep(scenario_file, tmp_path, grid={}, seeds=[0], record=True).cached == 2


# ------------------------------------------------------------------- the result, in Python


def test_the_result_holds_every_run_with_its_metrics(scenario_file, tmp_path):
    result = sweep(scenario_file, tmp_path, name="mine")
    assert isinstance(result, SweepResult)
    assert result.folder == tmp_path / "mine" and result.table == result.folder / "results.parquet"
    assert (result.computed, result.cached, result.failed, result.lost) == (9, 0, 0, 0)
    assert len(result.runs) == len(result.rows) == 12
    for sweep_run, row in zip(result.runs, result.rows):
        assert isinstance(sweep_run, SweepRun) and sweep_run.error is None
        assert (sweep_run.values, sweep_run.seed, sweep_run.controller, sweep_run.hash) == \
            ({RHO: row[RHO]}, row["seed"], row["controller"], row["hash"])
        assert sweep_run.values[RHO] in GRID[RHO]  # the Python values, as given
        run = sweep_run.run
        assert run is sweep_run.result.runs[sweep_run.controller] and list(sweep_run.result.runs) == [run.name]
        assert sweep_run.result.seed == row["seed"] and run.diverged is row["diverged"]
        for loop in ("pan", "tilt"):
            for metric, value in run.metrics[loop].items():
                expected = row[f"{loop}.{metric}"]
                assert value == expected or (expected is None and value is None), (loop, metric)
    assert table_rows(result.runs, ["pan", "tilt"]) == result.rows
    # Stored runs are read back the same.
    again = sweep(scenario_file, tmp_path, name="mine")
    assert again.cached == 9 and again.computed == 0 and again.rows == result.rows


def test_runs_of_equal_configuration_share_one_hash(scenario_file):
    tasks = plan_sweep(scenario_file, grid=GRID, seeds=[0, 1], controllers=CONTROLLERS)
    assert [(t.values, t.seed, t.controller) for t in tasks] == [
        (((RHO, rho),), seed, c) for rho in GRID[RHO] for seed in (0, 1) for c in CONTROLLERS]
    for task in tasks:
        assert task.config == run_config(task.scenario, task.controller) and task.key == run_hash(task.config)
        assert list(task.config["scenario"]["controllers"]) == [task.controller]  # the others left out
        assert len(task.key) == 16 and int(task.key, 16) >= 0
    pid = {t.seed: t.key for t in tasks if t.controller == "pid" and t.values[0][1] == GRID[RHO][0]}
    assert all(t.key == pid[t.seed] for t in tasks if t.controller == "pid")  # rho0 is not the PID's
    assert len({t.key for t in tasks}) == 6
    assert run_hash(tasks[0].config) == run_hash(json.loads(json.dumps(tasks[0].config)))  # canonical


def test_a_point_that_does_not_load_is_reported_as_plain_fields(scenario_file):
    loaded, names = load_point((str(scenario_file), ["duration=0.2"], [], ["pid"]))
    assert loaded.duration == 0.2 and names == ["pid"]
    loaded, names = load_point((str(scenario_file), ["duration=-1"], [], None))
    assert loaded is None
    message, source, key, argument = names
    # Said of the override that made it (the file alone loads).
    assert key == "duration" and source == f"{scenario_file}, override duration=-1" and argument is None
    assert "greater than 0" in message


def test_seeds_share_the_run_of_a_controller_without_random_parts(write_scenario, tmp_path):
    """Without noise the PID is the same run at every seed: computed once, stored once,
    its row at each seed that seed's (``experiment.runner.random_parts``); the network
    controller is computed at each seed."""
    path = write_scenario(duration=0.5)
    result = run_sweep(path, seeds=[0, 1, 2], controllers=CONTROLLERS, jobs=1, out=tmp_path)
    assert (result.computed, result.cached) == (1 + 3, 0)
    assert len(list((result.folder / "runs").glob("*.json"))) == 4
    pid = [r for r in result.runs if r.controller == "pid"]
    assert len({r.hash for r in pid}) == 1 and len({r.hash for r in result.runs}) == 4
    for run in result.runs:
        assert run.result.seed == run.seed
        alone = run_scenario(load_scenario(str(path)), [run.controller], seed=run.seed).runs[run.controller]
        stored = {loop: {k: v for k, v in m.items() if v is not None} for loop, m in run.run.metrics.items()}
        assert stored == {loop: {k: v for k, v in m.items() if v == v} for loop, m in alone.metrics.items()}  # NaN: null
    # With noise the PID's seeds are three runs.
    noisy = run_sweep(write_scenario(name="noisy", duration=0.5, extra=NOISE), seeds=[0, 1, 2],
                      controllers=["pid"], jobs=1, out=tmp_path)
    assert noisy.computed == 3 and len({r.hash for r in noisy.runs}) == 3


def test_the_store_key_covers_a_models_includes_and_a_controllers_helpers(tmp_path, own_modules):
    """Editing a file the model includes, or a module the controller's module imports from
    its folder, served the stale stored run."""
    example = Path(__file__).resolve().parents[2] / "examples" / "two_link_arm"
    for name in ("arm.xml", "arm_step.toml"):
        shutil.copy(example / name, tmp_path / name)
    model = tmp_path / "arm.xml"
    text = model.read_text()
    actuators = text[text.index("  <actuator>"):text.index("</actuator>") + len("</actuator>")]
    model.write_text(text.replace(actuators, '  <include file="acts.xml"/>'))
    (tmp_path / "acts.xml").write_text(f"<mujoco>\n{actuators}\n</mujoco>\n")
    (tmp_path / "lead_gain.py").write_text("GAIN = 1.0\n")
    (tmp_path / "my_controllers.py").write_text(
        (example / "my_controllers.py").read_text() + "\nimport lead_gain  # noqa: E402,F401\n")
    own_modules("my_controllers", "lead_gain")
    scenario = load_scenario(tmp_path / "arm_step.toml")
    key = {name: run_hash(run_config(scenario, name)) for name in ("pid", "leadlag")}
    (tmp_path / "acts.xml").write_text((tmp_path / "acts.xml").read_text().replace(
        'joint="elbow"/>', 'joint="elbow" gear="2"/>'))
    included = {name: run_hash(run_config(scenario, name)) for name in ("pid", "leadlag")}
    assert included["pid"] != key["pid"] and included["leadlag"] != key["leadlag"]
    (tmp_path / "lead_gain.py").write_text("GAIN = 2.0\n")
    helped = {name: run_hash(run_config(scenario, name)) for name in ("pid", "leadlag")}
    assert helped["leadlag"] != included["leadlag"]
    assert helped["pid"] == included["pid"]  # a built-in controller reads no module


def test_a_ctrl_c_in_one_of_several_sweeps_says_what_all_have_stored(tmp_path):
    """An audit said '0 of 11 runs are stored' of the sweep in flight, with 11 of another stored."""
    for name, count in (("a-mujoco", 3), ("b-mujoco", 2)):
        (tmp_path / name / "runs").mkdir(parents=True)
        for i in range(count):
            (tmp_path / name / "runs" / f"{i}.json").write_text("{}")
    with pytest.raises(Interrupted) as stop:
        with counting_stored(tmp_path):
            raise Interrupted(f"0 of 4 runs are stored in {tmp_path / 'c-mujoco' / 'runs'}")
    assert stop.value.saved == (f"5 runs are stored in {tmp_path}; of the sweep in flight, 0 of 4 runs are "
                                f"stored in {tmp_path / 'c-mujoco' / 'runs'}")
