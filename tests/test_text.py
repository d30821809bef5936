"""ecpid.text: the number format and the table layout."""

import math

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
