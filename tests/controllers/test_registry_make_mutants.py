"""ecpid.controllers.registry, pinned where mutation testing found it unwatched: an
installed kind that fails to load or is not a controller, and make_controller's own
checks: a spec that is not a mapping, ``dt`` in the table, the scenario's folder passed
to a class that takes ``search_path``, and a user constructor's exception in one line."""

import importlib.metadata as md
import sys
import textwrap
import types
import uuid

import pytest

from ecpid.controllers import registry
from ecpid.controllers.registry import make_controller

SOURCE = """
    class Gain:
        def __init__(self, *, dt, k=1.0, search_path=None):
            if k <= 0:
                raise ValueError(f"k must be positive, got {k}")
            self.k, self.search_path = k, search_path
        def update(self, setpoint, measurement):
            return self.k * (setpoint - measurement)
        def reset(self):
            pass

    class NoReset:
        def __init__(self, *, dt):
            pass
        def update(self, setpoint, measurement):
            return 0.0
"""


@pytest.fixture
def module(monkeypatch):
    """The name of a module holding SOURCE's classes, in ``sys.modules`` for this test only
    (importing it needs no file)."""
    name = f"registry_make_mod_{uuid.uuid4().hex}"
    mod = types.ModuleType(name)
    exec(textwrap.dedent(SOURCE), mod.__dict__)
    monkeypatch.setitem(sys.modules, name, mod)
    return name


def install(monkeypatch, **kinds):
    """Pretend installed packages register ``kinds`` (name -> ``module:Class``): the
    registry reads them from importlib.metadata.entry_points."""
    points = md.EntryPoints([md.EntryPoint(name=n, value=v, group=registry.ENTRY_POINT_GROUP)
                             for n, v in kinds.items()])
    monkeypatch.setattr(registry.importlib.metadata, "entry_points",
                        lambda group=None: points if group == registry.ENTRY_POINT_GROUP else md.EntryPoints([]))


def refusal(spec, **kwargs) -> str:
    """The one line make_controller refuses ``spec`` with."""
    with pytest.raises(ValueError) as info:
        make_controller(spec, **kwargs)
    return str(info.value)


def test_an_installed_kind_that_cannot_be_imported_says_which_and_why(monkeypatch):
    """A broken plugin: the kind, its target, and the import error's type and text."""
    missing = f"missing_plugin_{uuid.uuid4().hex}"
    install(monkeypatch, broken=f"{missing}:Gain")
    assert refusal({"kind": "broken"}, dt=0.01) == (
        f"kind: cannot load installed kind 'broken' ({missing}:Gain): "
        f"ModuleNotFoundError: No module named '{missing}'")


def test_an_installed_kind_that_is_not_a_controller_is_named_in_the_refusal(monkeypatch, module):
    """The check of the class names the kind the scenario wrote, not None."""
    install(monkeypatch, halfway=f"{module}:NoReset")
    assert refusal({"kind": "halfway"}, dt=0.01) == (
        "kind: 'halfway' is not a controller: class NoReset has no reset() method "
        "(see ecpid.controllers.base.Controller)")


def test_a_spec_that_is_not_a_mapping_names_its_type():
    assert refusal([("kind", "pid")], dt=0.01) == "controller spec must be a mapping, got list"


def test_dt_in_the_table_is_refused_as_the_scenarios_to_give():
    """Not the generic unknown-option line: dt has its own reason."""
    assert refusal({"kind": "pid", "kp": 1.0, "dt": 0.1}, dt=0.01) == (
        "dt: not a controller option for kind 'pid'; the control period comes from the scenario")


def test_a_class_taking_search_path_gets_the_scenario_folder_as_a_string(tmp_path, module):
    controller = make_controller({"kind": f"{module}:Gain"}, dt=0.01, search_path=tmp_path)
    assert controller.search_path == str(tmp_path)


def test_a_class_taking_search_path_gets_none_without_a_scenario_folder(module):
    # None, not the string "None": there is no folder to look in
    assert make_controller({"kind": f"{module}:Gain"}, dt=0.01).search_path is None


def test_the_users_own_search_path_option_wins_over_the_scenario_folder(tmp_path, module):
    controller = make_controller({"kind": f"{module}:Gain", "search_path": "mine"}, dt=0.01,
                                 search_path=tmp_path)
    assert controller.search_path == "mine"


def test_the_options_are_looked_up_in_the_scenario_folder_too(tmp_path, monkeypatch):
    """Both lookups make_controller does (the class, then its options) search the
    scenario's folder: here the module is forgotten (dropped from sys.modules) after the
    first, so the second must find its file again, only there."""
    name = f"registry_make_file_{uuid.uuid4().hex}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(SOURCE))
    check = registry._check_controller_class

    def check_then_forget(kind, cls):
        check(kind, cls)
        sys.modules.pop(name, None)

    monkeypatch.setattr(registry, "_check_controller_class", check_then_forget)
    try:
        controller = make_controller({"kind": f"{name}:Gain", "k": 2.0}, dt=0.01, search_path=tmp_path)
    finally:
        sys.modules.pop(name, None)
    assert controller.update(1.0, 0.5) == 1.0


def test_a_user_constructors_exception_is_one_line_with_its_type(module):
    assert refusal({"kind": f"{module}:Gain", "k": -1.0}, dt=0.01) == (
        "Gain(...) raised ValueError: k must be positive, got -1.0")
