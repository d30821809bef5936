"""ecpid.controllers.base, .imports and .registry, pinned where mutation testing found them
unwatched: ``Each`` running a user's classes (which need not subclass Controller), a
user's module imported from its scenario's folder before ``sys.path``, and the exact
one-line message a user gets for each way a ``module:Class`` kind can be wrong."""

import math
import sys
import textwrap
import uuid
from pathlib import Path

import numpy as np
import pytest

from ecpid.controllers.base import Each
from ecpid.controllers.imports import import_module_from, is_import_path
from ecpid.controllers.registry import controller_class


@pytest.fixture
def fresh(tmp_path):
    """``fresh(source, folder=tmp_path)``: the name of a module never imported before,
    written in ``folder``; whatever it imported is dropped from ``sys.modules`` after."""
    names = []

    def write(source: str, folder: Path = tmp_path, name: str | None = None) -> str:
        name = name or f"base_imports_mod_{uuid.uuid4().hex}"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{name}.py").write_text(textwrap.dedent(source))
        names.append(name)
        return name

    yield write
    for name in names:
        sys.modules.pop(name, None)


def message(kind: str, search_path) -> str:
    """The one line controller_class refuses ``kind`` with."""
    with pytest.raises(ValueError) as info:
        controller_class(kind, search_path)
    return str(info.value)


# --- Each: a user's classes, called one by one ----------------------------------------------------


class Plain:
    """A user's controller that does not subclass Controller: no ``signals`` attribute at
    all, which is fine since it names no signals."""

    signal_names = ()

    def update(self, setpoint, measurement):
        return 2 * (setpoint - measurement)

    def reset(self):
        pass


def test_each_reads_no_signals_of_a_user_class_that_names_none():
    """Only a controller with signal names has its ``signals`` read: one without (and
    without the attribute) runs, it is not a failed lane."""
    bank = Each([Plain(), Plain()])
    np.testing.assert_array_equal(bank.update(np.array([1.0, 2.0]), np.array([0.5, 0.0])), [1.0, 4.0])
    assert bank.errors == {} and bank.signals.shape == (2, 0)


class Multi:
    """A user's multi-loop controller returning whatever ``make`` gives."""

    signal_names = ("n",)

    def __init__(self, make):
        self.make, self.drives, self.signals = make, ("a", "b"), np.zeros(1)

    def update(self, setpoints, measurements, observed):
        self.signals[0] = 7.0
        return self.make(setpoints - measurements)

    def reset(self):
        pass


def test_each_takes_any_real_numbers_as_float64_commands_but_fails_a_lane_returning_complex():
    """Ints and float32 become float64 commands; complex ones are that lane's error (its
    commands and signals nan), not silently cut to their real part."""
    bank = Each([Multi(lambda e: [int(v) for v in e]), Multi(lambda e: e.astype(np.float32)),
                 Multi(lambda e: [complex(v, 1.0) for v in e])], multi=True)
    out = bank.update(np.array([[3.0, 4.0]] * 3), np.array([[1.0, 0.5]] * 3), np.zeros((3, 0)))
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out[:2], [[2.0, 3.0], [2.0, 3.5]])
    np.testing.assert_array_equal(bank.signals[:2], [[7.0], [7.0]])
    assert np.isnan(out[2]).all() and np.isnan(bank.signals[2]).all()
    assert bank.errors == {2: "controller update raised TypeError: float() argument must be a string or "
                              "a real number, not 'complex'"}


# --- is_import_path -------------------------------------------------------------------------------


@pytest.mark.parametrize("target, expected", [
    ("a:C", True), ("a.b:C", True), ("pkg.sub.mod:Name_2", True),
    ("a:b:c", False), (":C", False), ("a:", False), ("1a:C", False), ("a.:C", False), ("a.1b:C", False),
    ("a b:C", False), ("a:1C", False), ("a", False),
])
def test_is_import_path_wants_a_dotted_module_and_an_identifier(target, expected):
    assert is_import_path(target) is expected


# --- importing a user's module ----------------------------------------------------------------------


def test_the_search_folder_comes_before_a_module_of_the_same_name_on_sys_path(tmp_path, fresh, monkeypatch):
    """The scenario's own file wins over one of the same name anywhere on sys.path, even
    its first entry; the folder is taken off sys.path again."""
    name = fresh("WHERE = 'elsewhere'\n", tmp_path / "elsewhere")
    fresh("WHERE = 'scenario'\n", tmp_path / "scenario", name=name)
    monkeypatch.setattr(sys, "path", [str(tmp_path / "elsewhere"), *sys.path])
    before = list(sys.path)
    assert import_module_from(name, tmp_path / "scenario").WHERE == "scenario"
    assert sys.path == before


def test_a_module_not_found_says_where_it_was_looked_for(tmp_path):
    """With a folder: that folder (resolved) and sys.path; without: nothing more."""
    name = f"missing_{uuid.uuid4().hex}"
    folder = Path(tmp_path).resolve()
    assert message(f"{name}:C", tmp_path) == (f"kind: cannot import module '{name}' (looked in {folder} and "
                                              f"on sys.path): No module named '{name}'")
    assert message(f"{name}:C", None) == f"kind: cannot import module '{name}': No module named '{name}'"


def test_a_module_that_raises_while_imported_is_reported_with_the_errors_type_and_text(tmp_path, fresh):
    name = fresh("raise RuntimeError('no plant here')\n")
    assert message(f"{name}:C", tmp_path) == (f"kind: importing module '{name}' raised RuntimeError: "
                                              "no plant here")


# --- a module:Class kind's checks -------------------------------------------------------------------


def test_a_kind_that_is_not_module_class_says_so():
    assert message("a.:C", None) == "kind: 'a.:C' is not 'module:Class'"


MODULE = """
    VALUE = 1

    def helper():
        pass

    class Gain:
        def __init__(self, *, dt):
            pass
        def update(self, setpoint, measurement):
            return 0.0
        def reset(self):
            pass

    class Other(Gain):
        pass

    class _Private(Gain):
        pass
"""


def test_a_missing_class_suggests_a_close_one_and_lists_the_public_classes(tmp_path, fresh):
    """Only classes, and not the private ones, are listed; a function of that name is no class."""
    name = fresh(MODULE)
    assert message(f"{name}:Gian", tmp_path) == (f"kind: module '{name}' has no class 'Gian' (did you mean "
                                                 "'Gain'?); its classes: 'Gain' or 'Other'")
    assert message(f"{name}:helper", tmp_path) == (f"kind: module '{name}' has no class 'helper'; "
                                                   "its classes: 'Gain' or 'Other'")


def test_a_module_without_public_classes_lists_none(tmp_path, fresh):
    name = fresh("class _Hidden:\n    pass\n")
    assert message(f"{name}:Gain", tmp_path) == f"kind: module '{name}' has no class 'Gain'; its classes: none"


CLASSES = """
    class NoReset:
        def __init__(self, *, dt):
            pass
        def update(self, setpoint, measurement):
            return 0.0

    class NoDt:
        def __init__(self, *, k=1.0):
            pass
        def update(self, setpoint, measurement):
            return 0.0
        def reset(self):
            pass

    class Options:
        def __init__(self, **options):
            pass
        def update(self, setpoint, measurement):
            return 0.0
        def reset(self):
            pass

    class Opaque(Options):
        __signature__ = "not a signature"  # inspect.signature raises TypeError
"""


def test_a_class_that_is_not_a_controller_is_refused_with_why(tmp_path, fresh):
    name = fresh(CLASSES)
    assert message(f"{name}:NoReset", tmp_path) == (f"kind: '{name}:NoReset' is not a controller: class NoReset "
                                                    "has no reset() method (see ecpid.controllers.base.Controller)")
    assert message(f"{name}:NoDt", tmp_path) == (f"kind: '{name}:NoDt' is not a controller: NoDt() takes no dt "
                                                 "(the control period, s)")
    assert message(f"{name}:Opaque", tmp_path) == f"kind: '{name}:Opaque': cannot read the signature of Opaque"


def test_a_class_taking_any_keyword_takes_dt(tmp_path, fresh):
    """``**options`` takes dt: such a class is a controller."""
    name = fresh(CLASSES)
    assert controller_class(f"{name}:Options", tmp_path).__name__ == "Options"



def test_a_second_module_of_a_loaded_name_is_refused_not_replaced(tmp_path, fresh):
    """A process holds one module of a name: the second folder's ``ctl`` ran the first's."""
    name = fresh("class C:\n    GAIN = 1.0\n", tmp_path / "a")
    fresh("class C:\n    GAIN = 0.0\n", tmp_path / "b", name=name)
    assert import_module_from(name, tmp_path / "a").C.GAIN == 1.0
    assert import_module_from(name, tmp_path / "a").C.GAIN == 1.0  # the same file again: the same module
    fresh("class C:\n    GAIN = 1.0\n", tmp_path / "copy", name=name)
    assert import_module_from(name, tmp_path / "copy").C.GAIN == 1.0  # a copy, byte for byte: the same code
    with pytest.raises(ValueError) as info:
        import_module_from(name, tmp_path / "b")
    assert str(info.value) == (f"cannot import module '{name}' from {tmp_path / 'b' / name}.py: another module of "
                               f"that name is loaded already, from {tmp_path / 'a' / name}.py; rename one of them")
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "signal.py").write_text("class S:\n    pass\n")  # the standard library's is loaded
    with pytest.raises(ValueError, match=r"^cannot import module 'signal' from .*: another module of that name is "
                                         r"loaded already, from .*signal\.py; rename one of them$"):
        import_module_from("signal", tmp_path / "c")
