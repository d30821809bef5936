"""The ``ecpid`` fixture of the command-line tests: the program in this process, or as a
subprocess (``python -m ecpid``, marked slow)."""

import subprocess
import sys
from typing import NamedTuple

import pytest

from ecpid.__main__ import main

ECPID = [sys.executable, "-m", "ecpid"]


class Done(NamedTuple):
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture(params=["in_process", pytest.param("subprocess", marks=pytest.mark.slow)])
def ecpid(request, capsys, tmp_path, monkeypatch):
    """Run ``ecpid ARGS...`` (in a scratch working folder) and return its exit code and output."""
    work = tmp_path / "cwd"
    work.mkdir()
    if request.param == "subprocess":
        def run(*args):
            return subprocess.run([*ECPID, *args], capture_output=True, text=True, cwd=work, timeout=300)
        return run

    monkeypatch.chdir(work)

    def run(*args):
        capsys.readouterr()
        try:
            code = main(list(args))
        except SystemExit as stop:  # argparse's --help, --version and usage errors
            code = stop.code if isinstance(stop.code, int) else 0 if stop.code is None else 1
        out = capsys.readouterr()
        return Done(code, out.out, out.err)
    return run
