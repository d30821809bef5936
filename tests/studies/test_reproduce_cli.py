"""``ecpid reproduce`` on the command line: bad input fails before anything runs."""

from __future__ import annotations

import pytest

from ecpid.cli import reproduce as reproduce_command
from ecpid.cli.parser import run_commands


def _reproduce(*argv):
    return run_commands([reproduce_command], ["reproduce", *argv])


@pytest.mark.parametrize("argv, flag", [(["--seeds", "0"], "--seeds"), (["--jobs", "0"], "--jobs")])
def test_cli_rejects_bad_counts_before_running(tmp_path, capsys, argv, flag):
    assert _reproduce("--out", str(tmp_path / "out"), *argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ecpid: error: {flag}: ") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("where", ["under a file", "/proc"])
def test_cli_checks_the_output_folder_before_running(tmp_path, capsys, monkeypatch, where):
    from ecpid.studies.reproduce import plan

    def must_not_run(*args, **kwargs):
        raise AssertionError("computed before checking the output folder")

    monkeypatch.setattr(plan, "reproduce", must_not_run)
    monkeypatch.setattr(plan, "run_direct", must_not_run)
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = blocker / "out" if where == "under a file" else "/proc/x"
    assert _reproduce("--out", str(out), "--quick") == 2
    err = capsys.readouterr().err
    assert "not writable" in err and len(err.strip().splitlines()) == 1


def test_a_ctrl_c_while_the_report_is_written_says_the_runs_are_stored(tmp_path, capsys, monkeypatch):
    """It was a bare 'ecpid: interrupted' after every run had been stored."""
    from ecpid.studies.reproduce import plan, report

    def stopped_in_the_figures(rep, folder=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(plan, "reproduce", lambda settings, progress: object())
    monkeypatch.setattr(report, "write_report", stopped_in_the_figures)
    assert _reproduce("--out", str(tmp_path / "out"), "--quick", "--jobs", "1") == 130
    assert capsys.readouterr().err.splitlines() == [
        f"ecpid: reproduce interrupted; every run is stored, and the report in {tmp_path / 'out'} was cut short; "
        "run the same command again to continue"]
