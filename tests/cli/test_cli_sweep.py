"""``ecpid sweep``: grid and seed parsing, bad input in one line, the printed summary, and a
killed sweep that resumes to the uninterrupted table."""

import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

from ecpid.cli.sweep import parse_grid, parse_seed_list, split_top_level
from ecpid.errors import ConfigError
from ecpid.studies.sweep import sweep

ECPID = [sys.executable, "-m", "ecpid"]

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


def _one_clear_line(proc):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


# ------------------------------------------------------------------------- parsing


def test_grid_values_split_on_top_level_commas_only():
    assert split_top_level("[0.1,0.3,0.4],[0.2,0.2,0.2]") == ["[0.1,0.3,0.4]", "[0.2,0.2,0.2]"]
    assert split_top_level('"a,b", \'c,d\',3') == ['"a,b"', "'c,d'", "3"]
    assert split_top_level("{ a = 1, b = [2, 3] },4") == ["{ a = 1, b = [2, 3] }", "4"]
    for bad in ("[1,2", "1]", "[1,2}", '"open'):
        with pytest.raises(ValueError):
            split_top_level(bad)
    # Values are read as TOML, like --set: the grid holds Python values.
    assert parse_grid([f"{RHO}=[0.1,0.3,0.4],[0.2,0.2,0.2]", "controllers.pid.preset=\"textbook\",\"fair\""]) == {
        RHO: [[0.1, 0.3, 0.4], [0.2, 0.2, 0.2]], "controllers.pid.preset": ["textbook", "fair"]}
    assert parse_grid(["loops.pan.gains.kp=1,2.5,x", "a={ b = 1 },true"]) == {
        "loops.pan.gains.kp": [1, 2.5, "x"], "a": [{"b": 1}, True]}
    for bad in (["kp"], ["=1,2"], ["a..b=1"], ["a=1,,2"], ["a=[1,2"], ["a=1", "a=2"]):
        with pytest.raises(ConfigError) as info:
            parse_grid(bad)
        assert info.value.argument == "grid"
    assert parse_seed_list("0, 3,7") == [0, 3, 7]
    for bad in ("0,x", "1,1"):
        with pytest.raises(ConfigError) as info:
            parse_seed_list(bad)
        assert info.value.argument == "seed_list"


# ----------------------------------------------------------------------------- CLI


def test_bad_sweep_input_exits_2_naming_the_flag(ecpid, scenario_file, tmp_path):
    out = tmp_path / "cli"
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--grid", "loops.pan.gains.kp=1,[2",
                                 "--out", str(out)))
    assert line.startswith("ecpid: error: --grid: ")
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--jobs", "0", "--out", str(out)))
    assert line == "ecpid: error: --jobs: must be a positive integer (got 0)"
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--seed", "3", "--seeds", "2", "--out", str(out)))
    assert "--seed: use one of --seed, --seeds" in line
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--seed-list", "1,1", "--out", str(out)))
    assert line == "ecpid: error: --seed-list: repeats a seed (1)"
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--seed-list", "2,-1", "--out", str(out)))
    assert line == "ecpid: error: --seed-list: must hold integers in [0, 2**63) (got -1)"  # not --seed
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--seeds", "0", "--out", str(out)))
    assert "--seeds: must be at least 1" in line
    line = _one_clear_line(ecpid("tune", str(scenario_file), "--controller", "pid", "--param", "nosuch",
                                 "--trials", "1", "--out", str(out)))
    assert line.startswith("ecpid: error: --param: 'nosuch' is not a tunable value of 'pid'")  # not --params
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--seed-list", "1", "--grid", "seed=1,2",
                                 "--out", str(out)))
    assert "--grid: 'seed' is swept by --grid and set by --seed-list" in line
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--controllers", "pdi", "--out", str(out)))
    assert "--controllers: unknown controller 'pdi'" in line
    line = _one_clear_line(ecpid("sweep", str(scenario_file), "--name", "a/b", "--out", str(out)))
    assert "--name: must be a plain folder name" in line
    assert not out.exists()


@pytest.mark.parametrize("jobs", ["1", pytest.param("2", marks=pytest.mark.slow)])
def test_cli_sweep_prints_summary_and_writes_the_table(ecpid, scenario_file, tmp_path, jobs):
    out = tmp_path / "cli"
    good = ecpid("sweep", str(scenario_file), "--seeds", "2", "--controllers", "pid",
                 "--grid", "loops.pan.gains.kp=2.9,3.1", "--jobs", jobs, "--out", str(out), "--name", "kp")
    assert good.returncode == 0, good.stderr
    assert "4 rows (4 runs): 4 computed, 0 stored before" in good.stdout
    assert f"table: {out / 'kp' / 'results.parquet'}" in good.stdout
    assert "overshoot_pct (%) median [5%, 95%]" in good.stdout
    table = pq.read_table(out / "kp" / "results.parquet")
    assert table.column("loops.pan.gains.kp").to_pylist() == [2.9, 2.9, 3.1, 3.1]
    again = ecpid("sweep", str(scenario_file), "--seed-list", "0,1", "--controllers", "pid",
                  "--grid", "loops.pan.gains.kp=2.9,3.1", "--jobs", jobs, "--out", str(out), "--name", "kp")
    assert "4 rows (4 runs): 0 computed, 4 stored before" in again.stdout
    # Another grid in the same folder is refused (nothing runs), or replaces the table with --force.
    other = ["sweep", str(scenario_file), "--seeds", "2", "--controllers", "pid", "--grid",
             "loops.pan.gains.kp=3.1,3.3", "--jobs", jobs, "--out", str(out), "--name", "kp"]
    refused = ecpid(*other)
    assert refused.returncode == 2 and refused.stderr.strip().splitlines() == [
        f"ecpid: error: {out / 'kp'}: holds the table of another sweep (other grid: see sweep.json); give "
        "another --name, or --force to replace its table (its stored runs are kept and reused)"]
    assert pq.read_table(out / "kp" / "results.parquet").column("loops.pan.gains.kp").to_pylist() == [
        2.9, 2.9, 3.1, 3.1]
    forced = ecpid(*other, "--force")
    assert forced.returncode == 0 and "4 rows (4 runs): 2 computed, 2 stored before" in forced.stdout


@pytest.mark.slow
@pytest.mark.parametrize("sig, jobs", [(signal.SIGKILL, 1), (signal.SIGINT, 2)])
def test_killed_sweep_resumes_to_the_uninterrupted_table(write_scenario, tmp_path, sig, jobs):
    path = write_scenario(duration=10.0, extra=NOISE)  # ~35 ms a run: time to stop it midway
    # Two durations are two control grids, so two lockstep batches (sim.loop) a worker stores
    # one after the other: the sweep is stopped after the first is stored, with work left.
    # 2 x 2 x 5 x 2 = 40 rows, 30 runs (pid's runs do not depend on rho0)
    options = {"grid": {**GRID, "duration": [10.0, 10.5]}, "seeds": list(range(5)), "controllers": CONTROLLERS,
               "jobs": 1}
    argv = [*ECPID, "sweep", str(path), "--seeds", "5", "--grid", f"{RHO}=[0.1,0.3,0.4],[0.2,0.2,0.2]",
            "--grid", "duration=10.0,10.5",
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
    assert 2 <= stored < 30
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "run the same command again" in stderr
        # What it stored, counted and where (the runs of its batch in flight are not results).
        assert f"; {stored} of 30 runs are stored in {runs};" in stderr
    whole = pq.read_table(sweep(path, out=tmp_path / "whole", **options).table)
    resumed = sweep(path, out=tmp_path / "cli", **options)
    assert resumed.computed == 30 - stored
    assert pq.read_table(resumed.table).equals(whole)
