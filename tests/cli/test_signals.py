"""Ctrl-C, SIGTERM and SIGHUP, with real subprocesses: results first, one Ctrl-C ends the
program, nothing left running."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ecpid.__main__ import main

ECPID = [sys.executable, "-m", "ecpid"]


def _wait_for(predicate, timeout: float, step: float = 0.05) -> float:
    """Seconds until ``predicate()`` held; fails the test after ``timeout``."""
    started = time.monotonic()
    while not predicate():
        if time.monotonic() - started > timeout:
            pytest.fail(f"not within {timeout} s")
        time.sleep(step)
    return time.monotonic() - started


def _cpu_seconds(pid: int) -> float:
    """CPU time (s) process ``pid`` has used (Linux /proc; where there is none, wall time)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return time.monotonic()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


@pytest.mark.slow
def test_one_ctrl_c_saves_results_first_and_ends_the_program(tmp_path):
    out = tmp_path / "out"
    # Default SIGINT in the child: run from a background job, pytest (and so the child)
    # would ignore it.
    proc = subprocess.Popen([*ECPID, "run", "pan_tilt_step", "--duration", "3600", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    folder = out / "pan_tilt_step"
    _wait_for(lambda: (folder / "recording.rrd").exists(), 60)
    # Then 2 s of the program's own CPU time, not of wall time: on a loaded machine the
    # set-up after the recording file opens (its scene, the loop) can outlast 2 s of wall
    # time, and a Ctrl-C during set-up rightly saves nothing (the next test).
    started = _cpu_seconds(proc.pid)
    _wait_for(lambda: _cpu_seconds(proc.pid) - started >= 2.0, 120)  # the simulation runs
    proc.send_signal(signal.SIGINT)
    # results.json promptly: measured 0.10 s on an idle 2-core machine (metrics of ~10^5
    # steps included); 3 s leaves room for a loaded CI machine and still fails the old
    # behaviour (146-225 s of rendering before anything was saved).
    try:
        waited = _wait_for(lambda: (folder / "results.json").exists(), 10)
    except BaseException:
        proc.kill()
        print("the program's stderr:", proc.communicate(timeout=30)[1])
        raise
    assert waited < 3.0
    # No second Ctrl-C: the program ends by itself (benchmarks/bench_interrupt.py measures
    # how soon; before, the deferred camera images took minutes here).
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    assert "saving the recording of what ran...\n" in stderr and "Traceback" not in stderr  # no "Ctrl-C again"
    assert "camera images from" in stderr and "were not rendered (the run was interrupted)" in stderr
    results = json.loads((folder / "results.json").read_text())
    # The controllers run in lockstep: each one still running stopped at the same step
    # (Algorithm 1 diverged long before, and says so).
    runs = results["controllers"]
    running = [r for r in runs.values() if not r["diverged"]]
    assert results["interrupted"] and all(r["interrupted"] for r in running) and len(running) == len(runs) - 1
    assert len({r["steps"] for r in running}) == 1 and 0 < runs["pid"]["steps"] < 360000
    assert runs["ecpidunn"]["diverged"] and not runs["ecpidunn"]["interrupted"]
    assert (folder / "recording.rrd").read_bytes()[:4] == b"RRF2"


def test_ctrl_c_during_setup_says_nothing_was_run_and_leaves_no_folder(tmp_path, monkeypatch, capsys):
    from ecpid.experiment import runner

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "Plan", interrupted)
    code = 0
    try:
        main(["run", "pan_tilt_step", "--duration", "1", "--out", str(tmp_path / "out")])
    except SystemExit as stop:
        code = stop.code
    assert code == 130
    assert "interrupted while setting up pan_tilt_step: nothing of it was run" in capsys.readouterr().err
    assert list((tmp_path / "out").iterdir()) == []


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _descendants(pid: int) -> list[int]:
    found, queue = [], [pid]
    while queue:
        for child in _children(queue.pop()):
            found.append(child)
            queue.append(child)
    return found


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state == "Z"  # a zombie has ended; only its parent's wait is missing


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", ["SIGTERM", "SIGHUP", "SIGKILL"])
def test_view_web_server_ends_with_ecpid_whatever_the_signal(tmp_path, how):
    recording = tmp_path / "rec"
    assert main(["run", "pan_tilt_step", "--duration", "0.2", "--out", str(recording), "--camera", "off"]) == 0
    proc = subprocess.Popen([*ECPID, "view", "--web", str(recording / "pan_tilt_step"), "--port",
                             str(_free_port()), "--grpc-port", str(_free_port())],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for(lambda: _children(proc.pid), 30)
        time.sleep(1.0)
        started = _descendants(proc.pid)  # the viewer server and anything it started
        proc.send_signal(getattr(signal, how))
        proc.wait(timeout=15)
        _wait_for(lambda: all(_gone(pid) for pid in started), 15)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_view_refuses_a_file_that_is_not_a_recording(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("# not a recording\n")
    assert main(["view", str(readme)]) == 2
    err = capsys.readouterr().err
    assert "not a Rerun recording" in err and len(err.strip().splitlines()) == 1


# A Ctrl-C while the program is still loading: emulated by an import hook that raises
# KeyboardInterrupt when the named module is first imported, in a fresh interpreter
# started the way the `ecpid` console script starts it.
_START = """
import sys

class CtrlC:
    def find_spec(self, name, path=None, target=None):
        if name == {module!r}:
            if {extension!r}:  # an extension module's initialisation, interrupted (pybind11)
                raise ImportError("initialization failed") from KeyboardInterrupt()
            raise KeyboardInterrupt

sys.meta_path.insert(0, CtrlC())
sys.argv = ["ecpid", *{argv!r}]
from ecpid.__main__ import main
sys.exit(main())
"""


@pytest.mark.parametrize("module, extension", [("ecpid.cli.run", False), ("mujoco", False),  # the commands, the library
                                               ("mujoco._specs", True), ("ecpid.cli.parser", True)])
def test_ctrl_c_while_loading_is_a_clean_exit(tmp_path, module, extension):
    argv = ["run", "pan_tilt_step", "--duration", "0.1", "--no-record", "--out", str(tmp_path)]
    done = subprocess.run([sys.executable, "-c", _START.format(module=module, extension=extension, argv=argv)],
                          capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stderr) == (130, "ecpid: interrupted\n")


@pytest.mark.parametrize("argv", [["list"], ["sweep", "pan_tilt_step", "--controllers", "pid", "--duration",
                                             "0.1", "--jobs", "1"]])
def test_a_reader_gone_away_ends_it_quietly(tmp_path, argv):
    # `ecpid ... | head` once head has exited: every write to stdout is a broken pipe.
    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run([*ECPID, *argv, *(["--out", str(tmp_path)] if argv[0] == "sweep" else [])],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert (done.returncode, done.stderr) == (141, "")  # as a Unix tool ended by SIGPIPE, silent
