"""The ``ecpid`` command: exit codes, one-line errors, ``list``, ``run``, ``check``, interruption.

Most tests run twice: in this process through ``ecpid.__main__.main`` (fast), and as the
real program in a subprocess (``python -m ecpid``, marked slow).
"""

import argparse
import json
import signal
import subprocess
import sys
import time

import pytest

from ecpid.__main__ import commands
from ecpid.cli.parser import build_parser, flag, run_commands
from ecpid.errors import ConfigError

ECPID = [sys.executable, "-m", "ecpid"]


def _one_clear_line(proc):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


def test_help_and_version(ecpid):
    help_text = ecpid("--help")
    assert help_text.returncode == 0
    assert all(name in help_text.stdout for name in ("list", "run", "check", "sweep", "view"))
    out = ecpid("--version")
    assert out.returncode == 0 and out.stdout.startswith("ecpid ")
    assert ecpid().returncode == 0  # no command: the help


def test_the_command_line_is_built_without_the_heavy_libraries():
    """Every command's parser comes from its module's plain defaults: a command starts
    (and ``tune``, ``sweep``, ``reproduce`` and ``audit`` start their workers' server)
    before pydantic, numpy or MuJoCo load (the claims' schema alone cost 0.14 s)."""
    code = ("import sys; from ecpid.__main__ import commands; commands(); "
            "print(sorted(m for m in ('pydantic', 'numpy', 'mujoco', 'numba', 'optuna', 'scipy', 'rerun') "
            "if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


@pytest.mark.parametrize("argv, said", [
    (["sweep", "pan_tilt_step", "--seeds", "abc"], "ecpid sweep: error: argument --seeds: invalid int value: 'abc'"),
    (["tune", "pan_tilt_step"], "ecpid tune: error: the following arguments are required: --controller"),
    (["bogus"], "ecpid: error: argument COMMAND: invalid choice: 'bogus'"),
])
def test_a_usage_error_is_one_line_saying_where_the_usage_is(ecpid, argv, said):
    done = ecpid(*argv)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr  # argparse put its usage block first
    assert lines[0].startswith(said) and lines[0].endswith(f"(usage: ecpid{' ' + argv[0] if argv[0] != 'bogus' else ''} --help)")


def test_list_shows_shipped_scenarios_with_descriptions(ecpid):
    out = ecpid("list")
    assert out.returncode == 0
    assert "pan_tilt_paper" in out.stdout and "Authors' pan-tilt tracking" in out.stdout


def test_unknown_scenario_exits_2_and_lists_available(ecpid):
    line = _one_clear_line(ecpid("run", "ackerman_paper", "--no-record"))
    assert "did you mean 'ackermann_paper'" in line and "pan_tilt_step" in line


def test_malformed_toml_exits_2(ecpid, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    line = _one_clear_line(ecpid("run", str(bad)))
    assert str(bad) in line and "malformed TOML" in line


def test_unknown_key_and_wrong_type_exit_2(ecpid, write_scenario):
    path = write_scenario(extra="speling = 1\n")
    assert "unknown key 'speling'" in _one_clear_line(ecpid("run", str(path)))
    path = write_scenario()
    line = _one_clear_line(ecpid("run", str(path), "--set", "physics.control_period=abc"))
    assert "physics.control_period" in line


def test_control_period_not_a_multiple_exits_2(ecpid, write_scenario):
    line = _one_clear_line(ecpid("run", str(write_scenario()), "--set", "physics.control_period=0.0105"))
    assert "integer multiple" in line


def test_unknown_controller_exits_2(ecpid, write_scenario):
    line = _one_clear_line(ecpid("run", str(write_scenario()), "--controllers", "pid,pdi"))
    assert "did you mean 'pid'" in line and "--controllers: " in line
    for empty in (",", "", " "):
        line = _one_clear_line(ecpid("run", str(write_scenario()), "--controllers", empty))
        assert "--controllers: no controller named" in line


def test_unwritable_output_folder_is_reported_before_simulating(ecpid, write_scenario, tmp_path, monkeypatch):
    from ecpid.experiment import runner

    def must_not_run(*args, **kwargs):
        raise AssertionError("simulated before checking the output folder")

    monkeypatch.setattr(runner, "run_scenario", must_not_run)  # in this process only
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    line = _one_clear_line(ecpid("run", str(write_scenario()), "--out", str(blocker)))
    assert "not writable" in line


def test_run_writes_results_and_recording(ecpid, write_scenario, tmp_path):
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


def test_run_options_change_the_scenario_and_no_record_skips_the_recording(ecpid, write_scenario, tmp_path):
    out = ecpid("run", str(write_scenario()), "--out", str(tmp_path), "--controllers", "pid", "--no-record",
                "--seed", "9", "--duration", "0.2", "--set", "loops.pan.gains.kp=3.0")
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "pan_test" / "results.json").read_text())
    assert doc["seed"] == 9 and doc["overrides"] == ["loops.pan.gains.kp=3.0", "seed=9", "duration=0.2"]
    assert doc["controllers"]["pid"]["steps"] == 20
    assert not (tmp_path / "pan_test" / "recording.rrd").exists() and "recording:" not in out.stdout


def test_check_exits_1_when_an_expectation_fails(ecpid, write_scenario):
    met = write_scenario(name="met", extra="[expect.pid.pan]\nrms_error = { max = 1.0 }\n")
    unmet = write_scenario(name="unmet", extra="[expect.pid.pan]\nrms_error = { max = 0.01 }\n")
    out = ecpid("check", str(met), "--controllers", "pid")
    assert out.returncode == 0, out.stderr
    assert "met: all expectations met (1 divergence check and 1 metric bound checked)" in out.stdout
    out = ecpid("check", str(met), str(unmet), "--controllers", "pid,pid_aw")
    assert out.returncode == 1, out.stderr
    assert ("FAILED 1 expectation of unmet (2 divergence checks and 1 metric bound checked):"
            in out.stdout and "rms_error" in out.stdout)


def test_check_refuses_an_impossible_bound_given_by_set(ecpid, write_scenario):
    met = write_scenario(name="met", extra="[expect.pid.pan]\nrms_error = { max = 1.0 }\n")
    line = _one_clear_line(ecpid("check", str(met), "--set", "expect.pid.pan.rms_error.min=2"))
    assert line == (f"ecpid: error: {met}, override expect.pid.pan.rms_error.min=2: expect.pid.pan.rms_error: "
                    "impossible bound: min 2 is above "
                    "max 1 (got {'max': 1.0, 'min': 2})")


@pytest.mark.parametrize("command", ["run", "check", "sweep", "tune", "reproduce"])
@pytest.mark.parametrize("quiet", [False, True])
def test_quiet_turns_off_the_progress_bars(write_scenario, tmp_path, monkeypatch, capsys, command, quiet):
    import ecpid.studies.reproduce.plan
    import ecpid.studies.sweep
    import ecpid.studies.tune.optimize
    import ecpid.text
    from ecpid.__main__ import main

    asked, real = [], ecpid.text.progress_bar

    def recording_bar(*args, enabled=True, **kwargs):
        asked.append(enabled)
        return real(*args, enabled=False, **kwargs)

    for module in (ecpid.text, ecpid.studies.sweep, ecpid.studies.tune.optimize, ecpid.studies.reproduce.plan):
        monkeypatch.setattr(module, "progress_bar", recording_bar)

    def fake_reproduce(settings, *, progress=True):  # the report itself takes minutes
        asked.append(progress)
        raise KeyboardInterrupt
    monkeypatch.setattr(ecpid.studies.reproduce.plan, "reproduce", fake_reproduce)
    path = str(write_scenario(duration=0.2))
    argv = {"run": ["run", path, "--controllers", "pid", "--no-record", "--out", str(tmp_path)],
            "check": ["check", path, "--controllers", "pid"],
            "sweep": ["sweep", path, "--controllers", "pid", "--jobs", "1", "--out", str(tmp_path)],
            "tune": ["tune", path, "--controller", "pid_aw", "--trials", "1", "--seeds", "1",
                     "--out", str(tmp_path)],
            "reproduce": ["reproduce", "--quick", "--out", str(tmp_path / "reproduce")]}[command]
    assert main(argv + ["--quiet"] * quiet) == (130 if command == "reproduce" else 0), capsys.readouterr().err
    assert asked and all(enabled is not quiet for enabled in asked)


@pytest.mark.slow  # a real program, about 4 s
def test_progress_is_not_drawn_into_a_pipe(tmp_path):
    # 24 runs of 4 s of pan_tilt_step take about 2 s: longer than the sweep bar's 0.5 s
    # delay, so a bar would be drawn (measured: 349 bytes of \r-redrawn bar) if stderr
    # were taken for a terminal.
    done = subprocess.run([*ECPID, "sweep", "pan_tilt_step", "--duration", "4", "--seeds", "4", "--jobs", "1",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""


@pytest.mark.parametrize("command, words", [("run", "print a table"), ("check", "diverged = true")])
def test_run_and_check_help_describe_the_command(ecpid, command, words):
    out = ecpid(command, "--help")
    assert out.returncode == 0 and words in " ".join(out.stdout.split())


def test_library_arguments_are_shown_as_their_flags(capsys):
    assert flag("jobs") == "--jobs" and flag("seed_list") == "--seed-list"

    class Fails:
        @staticmethod
        def add_parser(subparsers):
            p = subparsers.add_parser("fail")
            p.add_argument("--argument")
            p.set_defaults(handler=lambda args: (_ for _ in ()).throw(
                ConfigError("must be at least 1", argument=args.argument)))

    for argument, shown in (("seed_list", "--seed-list"), ("--name", "--name")):
        assert run_commands([Fails], ["fail", f"--argument={argument}"]) == 2
        assert capsys.readouterr().err == f"ecpid: error: {shown}: must be at least 1\n"
    parser = build_parser(commands())
    assert isinstance(parser, argparse.ArgumentParser) and parser.prog == "ecpid"


@pytest.mark.slow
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


def test_analyze_prints_the_radii_and_writes_analysis_json(tmp_path, capsys):
    from ecpid.__main__ import main

    code = main(["analyze", "pan_tilt_paper", "--plant", "both", "--controllers", "ecpidunn_ref,ecpidunn",
                 "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    doc = json.loads((tmp_path / "pan_tilt_paper" / "analysis.json").read_text())
    loops = doc["controllers"]["ecpidunn_ref"]["plants"]
    assert loops["ideal"]["loops"]["pan"]["spectral_radius"] == pytest.approx(0.99499, abs=1e-5)
    assert loops["mujoco"]["loops"]["pan"]["stable"] is False
    assert "0.995" in out and "1.021" in out and "not LTI" in out


def test_analyze_bad_input_is_one_line(tmp_path, capsys):
    from ecpid.__main__ import main

    assert main(["analyze", "pan_tilt_paper", "--controllers", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--controllers" in err[0] and "pid_aw" in err[0]
    assert main(["analyze", "pan_tilt_paper", "--set", "metrics.error_sampling=1", "--out", str(tmp_path)]) == 2


@pytest.mark.parametrize("blocked", ["results.json", "traces.parquet", "recording.rrd"])
def test_an_output_file_that_cannot_be_written_stops_with_one_line_saying_what_is_saved(ecpid, tmp_path, blocked):
    (tmp_path / "pan_tilt_step" / blocked).mkdir(parents=True)  # a folder where the file goes
    done = ecpid("run", "pan_tilt_step", "--controllers", "pid", "--duration", "0.2", "--camera", "off",
                 "--out", str(tmp_path), "--force")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0].startswith(f"ecpid: error: cannot write {tmp_path / 'pan_tilt_step' / blocked}: ")
    results = tmp_path / "pan_tilt_step" / "results.json"
    # The traces come after the results, which are then saved, and the line says so.
    assert (blocked == "traces.parquet") == results.is_file() == lines[0].endswith(f"the results are saved: {results}")
    assert not list(tmp_path.rglob("*.tmp"))
