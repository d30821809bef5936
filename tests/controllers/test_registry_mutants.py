"""ecpid.controllers.registry, pinned where mutation testing found it unwatched: the file
that defines a user's ``module:Class`` kind (what a cache of results is keyed by), the
files its options make it read, and its option types, each looked up in the scenario's
folder."""

import sys
import textwrap
import types
import uuid
from pathlib import Path

import numpy as np

from ecpid.controllers.policy import MLP
from ecpid.controllers.registry import controller_option_types, kind_source, option_sources

GAIN = """
    from __future__ import annotations
    from pathlib import Path

    class Gain:
        def __init__(self, *, dt: float, k: float = 1.0, table: str = "gains.csv"):
            self.k = k
        def update(self, setpoint, measurement):
            return self.k * (setpoint - measurement)
        def reset(self):
            pass
        @staticmethod
        def sources(options, search_path=None):
            return {"table": Path(search_path) / options.get("table", "gains.csv")}
"""


def fresh_kind(tmp_path) -> tuple[str, Path]:
    """A ``module:Class`` kind whose module was never imported: only a lookup that
    searches ``tmp_path`` (the scenario's folder) finds it. Returns the kind and its file."""
    name = f"registry_mod_{uuid.uuid4().hex}"
    file = tmp_path / f"{name}.py"
    file.write_text(textwrap.dedent(GAIN))
    return f"{name}:Gain", file


def test_kind_source_is_the_file_of_a_module_class_kind(tmp_path):
    kind, file = fresh_kind(tmp_path)
    assert kind_source(kind, tmp_path) == file
    assert kind_source("pid", tmp_path) is None  # built in: keyed by ecpid's version, not a file


def test_kind_source_of_a_class_from_a_module_without_a_file_is_none(monkeypatch):
    """A module with no ``__file__`` (built in, or made at run time): no source, no error."""
    name = f"fileless_{uuid.uuid4().hex}"
    module = types.ModuleType(name)
    exec(textwrap.dedent(GAIN), module.__dict__)  # Gain.__module__ is the module's name
    monkeypatch.setitem(sys.modules, name, module)
    assert kind_source(f"{name}:Gain") is None


def test_option_sources_ask_the_class_found_in_the_scenario_folder(tmp_path):
    """The class's own sources(options, search_path), for a kind found only there."""
    kind, _ = fresh_kind(tmp_path)
    assert option_sources(kind, {"table": "t.csv"}, tmp_path) == {"table": tmp_path / "t.csv"}


def test_option_sources_of_a_policy_are_its_file(tmp_path):
    MLP([np.zeros((1, 3))], [np.zeros(1)], loops=["pan"]).save(tmp_path / "p.npz")
    assert option_sources("policy", {"policy": "p.npz"}, tmp_path) == {"policy": tmp_path / "p.npz"}


def test_option_types_of_a_kind_found_in_the_scenario_folder(tmp_path):
    """The annotations as written (a postponed-annotations module: the strings), all but dt."""
    kind, _ = fresh_kind(tmp_path)
    assert controller_option_types(kind, tmp_path) == {"k": "float", "table": "str"}
