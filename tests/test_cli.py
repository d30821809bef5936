"""The ``ecpid`` command: exit codes, one-line errors, interruption."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

ECPID = [sys.executable, "-m", "ecpid"]


def ecpid(*args, cwd=None):
    return subprocess.run([*ECPID, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def _one_clear_line(proc):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


def test_help_and_version():
    assert ecpid("--help").returncode == 0
    out = ecpid("--version")
    assert out.returncode == 0 and out.stdout.startswith("ecpid ")


def test_list_shows_shipped_scenarios_with_descriptions():
    out = ecpid("list")
    assert out.returncode == 0
    assert "pan_tilt_paper" in out.stdout and "Authors' pan-tilt tracking" in out.stdout


def test_unknown_scenario_exits_2_and_lists_available():
    line = _one_clear_line(ecpid("run", "ackerman_paper", "--no-record"))
    assert "did you mean 'ackermann_paper'" in line and "pan_tilt_step" in line


def test_malformed_toml_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    line = _one_clear_line(ecpid("run", str(bad)))
    assert str(bad) in line and "malformed TOML" in line


def test_unknown_key_and_wrong_type_exit_2(write_scenario):
    path = write_scenario(extra="speling = 1\n")
    assert "unknown key 'speling'" in _one_clear_line(ecpid("run", str(path)))
    path = write_scenario()
    line = _one_clear_line(ecpid("run", str(path), "--set", "physics.control_period=abc"))
    assert "physics.control_period" in line


def test_control_period_not_a_multiple_exits_2(write_scenario):
    line = _one_clear_line(ecpid("run", str(write_scenario()), "--set", "physics.control_period=0.0105"))
    assert "integer multiple" in line


def test_unknown_controller_exits_2(write_scenario):
    line = _one_clear_line(ecpid("run", str(write_scenario()), "--controllers", "pid,pdi"))
    assert "did you mean 'pid'" in line


def test_unwritable_output_folder_is_reported_before_simulating(write_scenario, tmp_path,
                                                                 monkeypatch, capsys):
    from ecpid import cli, runner

    def must_not_run(*args, **kwargs):
        raise AssertionError("simulated before checking the output folder")

    monkeypatch.setattr(runner, "run_scenario", must_not_run)
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    assert cli.main(["run", str(write_scenario()), "--out", str(blocker)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "not writable" in lines[0]
    line = _one_clear_line(ecpid("run", str(write_scenario()), "--out", str(blocker)))
    assert "not writable" in line


def test_run_writes_results_and_recording(write_scenario, tmp_path):
    out = ecpid("run", str(write_scenario(duration=0.3)), "--out", str(tmp_path), "--controllers", "pid,pid_aw")
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "pan_test" / "results.json").read_text())
    assert set(doc) >= {"scenario", "seed", "ecpid_version", "mujoco_version", "controllers"}
    assert set(doc["controllers"]) == {"pid", "pid_aw"}
    run = doc["controllers"]["pid"]
    assert set(run) >= {"diverged", "diverged_at", "reason", "wall_time_s", "loops"}
    assert "rms_error" in run["loops"]["pan"]
    assert (tmp_path / "pan_test" / "recording.rrd").stat().st_size > 0
    assert "rms_error" in out.stdout and "pid_aw" in out.stdout


def test_ctrl_c_leaves_readable_recording_and_interrupted_results(tmp_path):
    from rerun.chunk import RrdReader

    # A shell that started pytest in the background ignores SIGINT, and children inherit
    # that; restore the default so the child sees Ctrl-C as a terminal user's run would.
    # The run is made far longer than the test waits, so it cannot finish first.
    proc = subprocess.Popen([*ECPID, "run", "ackermann_paper", "--set", "duration=3000",
                             "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    rrd = tmp_path / "ackermann_paper" / "recording.rrd"
    deadline = time.monotonic() + 60
    while not (rrd.exists() and rrd.stat().st_size > 0) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert rrd.exists(), "the run never started its recording"
    time.sleep(1.0)  # inside the first controller's 30000 control steps
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    doc = json.loads((tmp_path / "ackermann_paper" / "results.json").read_text())
    assert doc["interrupted"] is True
    assert any(c["interrupted"] for c in doc["controllers"].values())
    RrdReader(rrd).store().stream().to_chunks()  # readable: the footer was written
