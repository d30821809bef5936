"""The local process pool: its workers' start and its shutdown."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ecpid.compiled import compiling
from ecpid.studies.backends import ProcessPool, start_worker_server


def test_an_unclean_close_ends_the_pools_manager_thread():
    """Closed on an error or a Ctrl-C (``clean=False``), the pool's workers are ended and its
    manager thread has finished when ``close`` returns. Left running, that thread closes
    its wake-up pipe while the interpreter's exit hook writes to it (CPython 3.11's
    ``concurrent.futures`` does not lock the two), which printed an ``OSError: Bad file
    descriptor`` traceback after a one-line error (seen once in a full suite run)."""
    for _ in range(5):
        pool = ProcessPool(2)
        assert list(pool.map(abs, [-1, -2, -3])) == [1, 2, 3]
        thread = pool._pool._executor_manager_thread
        processes = list(pool._pool._processes.values())
        assert thread.is_alive()
        pool.close(clean=False)
        assert not thread.is_alive()
        assert not any(p.is_alive() for p in processes)


def _loaded(name: str) -> bool:
    return name in sys.modules


def test_workers_start_with_the_simulation_code_and_a_ready_compiler():
    """Workers fork from a server that imported the simulation code and readied numba
    (``ecpid.studies.preload``), started early by a command line that will open a pool."""
    start_worker_server()
    with ProcessPool(1) as pool:
        loaded = list(pool.map(_loaded, ["ecpid.studies.tune.study", "ecpid.experiment.runner",
                                         "numba.np.arraymath"]))  # numba's registries, loaded at a first compile
    assert loaded == [True, True, compiling()]


SERVER_CTRL_C = """
import os, signal, time
from ecpid.studies.backends import start_worker_server
start_worker_server(ignoring_ctrl_c=True)
signal.signal(signal.SIGINT, signal.SIG_IGN)  # the Ctrl-C below is for the server
time.sleep(0.2)  # the server is importing
os.killpg(0, signal.SIGINT)
time.sleep(0.2)
"""


def test_a_ctrl_c_while_the_worker_server_imports_prints_nothing():
    """Started by a command, the server ignores Ctrl-C from its start (CPython's, only
    after its imports: a Ctrl-C in a command's first seconds printed the server's
    KeyboardInterrupt traceback after the command's one-line message)."""
    done = subprocess.run([sys.executable, "-c", SERVER_CTRL_C], capture_output=True, text=True,
                          start_new_session=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr, done.stderr


def test_starting_the_server_ignoring_ctrl_c_keeps_this_process_handler():
    previous = signal.getsignal(signal.SIGINT)
    start_worker_server(ignoring_ctrl_c=True)
    assert signal.getsignal(signal.SIGINT) is previous


SERVER_PID = """
from pathlib import Path
import os, sys
from ecpid.studies.backends import start_worker_server
start_worker_server(ignoring_ctrl_c=True)
for entry in Path("/proc").iterdir():  # the server: this process's child running forkserver's main
    if entry.name.isdigit() and b"forkserver" in (entry / "cmdline").read_bytes():
        if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == os.getpid():
            Path(sys.argv[1]).write_text(entry.name)
"""


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.skipif(sys.platform != "linux", reason="PR_SET_PDEATHSIG is Linux's")
def test_the_worker_server_ends_with_a_command_that_stops_early(tmp_path):
    """A command that ends at once (bad input, Ctrl-C) takes its server with it, though the
    server is still importing (1-2 s): it held the command's output pipes open."""
    found = tmp_path / "server.pid"
    subprocess.run([sys.executable, "-c", SERVER_PID, str(found)], check=True, timeout=120)  # no pipes
    pid = int(found.read_text())
    # Ended, it is gone within milliseconds; left, it imports for 1-2 s more (measured):
    # 0.5 s lies between, with room for a loaded machine.
    deadline = time.monotonic() + 0.5
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _gone(pid)


UNGUARDED_SCRIPT = """
import ecpid
ecpid.sweep("pan_tilt_step", seeds=[0, 1], controllers=["pid"], jobs=2, out={out!r},
            overrides=["duration=0.2"])
"""


@pytest.mark.skipif(sys.platform != "linux", reason="the pool's probe runs where workers fork from a server")
def test_a_script_that_starts_workers_unguarded_is_told_why_they_cannot_start(tmp_path):
    """Each worker imports the calling script (multiprocessing's ``__mp_main__``), whose
    top-level call then starts a pool again, which Python refuses: the caller learns why in
    one line, not from a broken pool's traceback."""
    script = tmp_path / "study.py"
    script.write_text(UNGUARDED_SCRIPT.format(out=str(tmp_path / "runs")))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError: worker processes cannot start"), done.stderr[-2000:]
    assert "if __name__ == \"__main__\":" in last
    assert "BrokenProcessPool" not in done.stderr
