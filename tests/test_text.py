"""ecpid.text: the number format, the table layout and the progress bar."""

import io
import math
import sys

import pytest

from ecpid.text import format_number, layout_table, progress_bar


def test_format_number():
    assert format_number(None) == "-" and format_number(None, missing="n/a") == "n/a"
    assert format_number(math.nan) == "NaN" and format_number(True) == "True"
    assert format_number(0.123456) == "0.1235" and format_number(12345.6, "m") == "1.235e+04 m"
    assert format_number(3, "s") == "3 s" and format_number("text") == "text"


def test_layout_table():
    text = layout_table(["name", "value"], [["a", "1"], ["longer", "22"]])
    assert text.splitlines() == ["name    value", "------  -----", "a       1", "longer  22"]
    assert layout_table(["x"], [["1"]], rule=False).splitlines() == ["x", "1"]


def test_progress_bar_can_be_disabled():
    bar = progress_bar(10, "work", unit="step", enabled=False)
    bar.update(3)
    bar.close()


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("stream, enabled, shown", [
    (_Terminal(), True, True), (_Terminal(), False, False), (io.StringIO(), True, False)])
def test_progress_bar_draws_only_on_a_terminal(monkeypatch, stream, enabled, shown):
    monkeypatch.setattr(sys, "stderr", stream)
    bar = progress_bar(10, "work", unit="step", delay=0.0, enabled=enabled)
    bar.update(3)
    bar.close()
    assert ("\r" in stream.getvalue() and "work" in stream.getvalue()) is shown
    assert shown or stream.getvalue() == ""
