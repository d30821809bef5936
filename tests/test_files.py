"""ecpid.files: atomic writes, JSON without NaN, output folders proven writable."""

import json
import math

import pyarrow as pa
import pytest

from ecpid.errors import ConfigError
from ecpid.files import WriteError, json_safe, output_folder, write_atomic, write_json, write_parquet


def test_write_atomic_replaces_the_whole_file(tmp_path):
    path = tmp_path / "a.txt"
    write_atomic(path, "old")
    write_atomic(path, "new text")
    assert path.read_text() == "new text" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]


@pytest.mark.parametrize("write", [lambda path: write_atomic(path, "text"),
                                   lambda path: write_parquet(path, pa.table({"x": [1.0]}))],
                         ids=["text", "parquet"])
def test_a_file_that_cannot_be_written_is_named_in_one_line_and_leaves_nothing(tmp_path, write):
    path = tmp_path / "results.json"
    path.mkdir()  # in the way: os.replace cannot put a file there
    with pytest.raises(WriteError) as raised:
        write(path)
    assert isinstance(raised.value, ConfigError)  # the CLI's one line, exit 2
    assert str(raised.value) == f"cannot write {path}: Is a directory"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]  # no temporary file left


def test_json_has_null_for_nan_and_infinities(tmp_path):
    document = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": (2, "x"), "e": None}
    assert json_safe(document) == {"a": None, "b": [1.0, None, {"c": None}], "d": [2, "x"], "e": None}
    path = tmp_path / "doc.json"
    write_json(path, document)
    text = path.read_text()
    assert text.endswith("\n") and "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == json_safe(document)


def test_output_folder_is_created_and_proven_writable(tmp_path):
    folder = output_folder(tmp_path / "out", "run")
    assert folder == tmp_path / "out" / "run" and folder.is_dir() and not any(folder.iterdir())
    assert output_folder(tmp_path / "out", "run") == folder  # again: fine
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="output folder is not writable") as info:
        output_folder(blocker, "run")
    assert info.value.source == str(blocker / "run")
    for bad in ("", ".", "..", "a/b", "a\\b"):
        with pytest.raises(ConfigError, match="must be a plain folder name") as info:
            output_folder(tmp_path, bad)
        assert info.value.argument == "name"
