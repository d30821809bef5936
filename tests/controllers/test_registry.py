"""ecpid.controllers.registry: make_controller specs from plain mappings and TOML, errors
naming the key, option listing."""

import inspect
import tomllib

import numpy as np
import pytest

from ecpid.controllers import ECPIDUNN, LQR, PID, Controller, MultiLoopController, Policy
from ecpid.controllers.registry import (CONTROLLER_KINDS, REQUIRED, controller_option_types,
                                       controller_options, make_controller)

TOML = """
[textbook]
kind = "pid"
kp = 2.9
ki = 1.5
kd = 3.5

[fair]
kind = "pid"
preset = "fair"
kp = 1
ki = 2
kd = 0.1
output_limits = [-5, 5]

[paper]
kind = "ecpidunn"
kp = 2.9
ki = 1.5
kd = 3.5
rho0 = [0.2, 0.1, 0.05]
hidden = [12, 8, 3]
seed = 3
output_limits = [-inf, inf]
gain_limits = [[0, 10], [0, 10], [0, 10]]

[reference]
kind = "ecpidunn"
mode = "reference"
kp = 700
ki = 100
kd = 20
rho0 = [0.1, 0.3, 0.4]
tau = 1
seed = 11
"""


def outputs(controller, n=50):
    controller.set_actuator_limits(-3.0, 3.0)
    t = np.arange(n) * 0.01
    return [controller.update(s, m) for s, m in zip(1e-3 * np.sin(t), 1e-3 * np.cos(2 * t))]


@pytest.mark.parametrize("name", ["textbook", "fair", "paper", "reference"])
def test_toml_specs_round_trip(name):
    spec = tomllib.loads(TOML)[name]
    built = make_controller(spec, dt=0.01)
    options = {k: v for k, v in spec.items() if k != "kind"}
    cls = CONTROLLER_KINDS[spec["kind"]]
    direct = cls(**{k: tuple(map(tuple, v)) if k == "gain_limits" else
                    tuple(v) if isinstance(v, list) else v for k, v in options.items()}, dt=0.01)
    assert type(built) is cls and built.dt == 0.01
    a, b = outputs(built), outputs(direct)
    assert np.all(np.isfinite(a)) and a == b


def test_kinds():
    assert CONTROLLER_KINDS == {"pid": PID, "ecpidunn": ECPIDUNN, "lqr": LQR, "policy": Policy}
    assert issubclass(PID, Controller) and issubclass(ECPIDUNN, Controller)
    assert issubclass(LQR, MultiLoopController) and issubclass(Policy, MultiLoopController)


@pytest.mark.parametrize("kind", ["ecpidunn", "pid"])
def test_options_list_every_keyword_but_dt(kind):
    signature = inspect.signature(CONTROLLER_KINDS[kind])
    options = controller_options(kind)
    assert list(options) == [n for n in signature.parameters if n != "dt"]
    assert [n for n, d in options.items() if d is REQUIRED] == ["kp", "ki", "kd"]
    assert controller_option_types(kind)["kp"] == "float"
    # Every default is accepted as is.
    defaults = {n: d for n, d in options.items() if d is not REQUIRED}
    make_controller({"kind": kind, "kp": 1.0, "ki": 0.5, "kd": 0.1, **defaults}, dt=0.1)


def test_lqr_options_and_their_checks():
    options = controller_options("lqr")
    assert [n for n, d in options.items() if d is REQUIRED] == ["drives", "q", "r"]
    lqr = make_controller({"kind": "lqr", "drives": ["pan", "tilt"], "observe": ["pan_rate"],
                           "q": [1, 1, 0.1], "r": [0.01, 0.01]}, dt=0.01)
    assert lqr.design is None and lqr.signal_names == ("pan.feedback", "pan.integral", "tilt.feedback",
                                                       "tilt.integral")
    for bad, key in (({"q": [1, 1]}, "q must have 3 entries"), ({"r": [0.01, 0.0]}, "r: every entry must be > 0"),
                     ({"integral": [1.0]}, "integral must have 2 entries")):
        with pytest.raises(ValueError, match=key):
            make_controller({"kind": "lqr", "drives": ["pan", "tilt"], "observe": ["pan_rate"],
                             "q": [1, 1, 0.1], "r": [0.01, 0.01], **bad}, dt=0.01)


@pytest.mark.parametrize("spec, key", [
    ({"kp": 1, "ki": 1, "kd": 1}, "kind"),
    ({"kind": "mpc", "kp": 1}, "kind"),
    ({"kind": ["pid"]}, "kind"),
    ({"kind": "pid", "kp": 1, "ki": 1}, "kd"),
    ({"kind": "pid", "kp": 1, "ki": 1, "kd": 1, "Kp": 2}, "Kp"),
    ({"kind": "pid", "kp": 1, "ki": 1, "kd": 1, "rho0": [0, 0, 0]}, "rho0"),
    ({"kind": "pid", "kp": 1, "ki": 1, "kd": 1, "dt": 0.1}, "dt"),
    ({"kind": "ecpidunn", "kp": 1, "ki": 1, "kd": 1, "mode": "papr"}, "mode"),
    ({"kind": "ecpidunn", "kp": 1, "ki": 1, "kd": 1, "rho0": [1, 2]}, "rho0"),
])
def test_bad_specs_name_the_key(spec, key):
    with pytest.raises(ValueError, match=f"^{key}"):
        make_controller(spec, dt=0.01)


def test_unknown_option_lists_the_allowed_ones():
    with pytest.raises(ValueError) as info:
        make_controller({"kind": "pid", "kp": 1, "ki": 1, "kd": 1, "kpp": 2}, dt=0.01)
    message = str(info.value)
    assert "did you mean 'kp'" in message
    assert all(f"'{name}'" in message for name in controller_options("pid"))


def test_spec_is_not_modified():
    spec = {"kind": "pid", "kp": 1, "ki": 1, "kd": 1}
    make_controller(spec, dt=0.01)
    assert spec == {"kind": "pid", "kp": 1, "ki": 1, "kd": 1}
    with pytest.raises(ValueError, match="mapping"):
        make_controller([("kind", "pid")], dt=0.01)


def test_installed_kinds_come_from_the_entry_point_group(tmp_path, monkeypatch):
    import importlib.metadata as md

    from ecpid.controllers import registry

    (tmp_path / "plugin_mod.py").write_text(
        "class Gain:\n"
        "    def __init__(self, *, dt, k=1.0):\n        self.k = k\n"
        "    def update(self, setpoint, measurement):\n        return self.k * (setpoint - measurement)\n"
        "    def reset(self):\n        pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    points = md.EntryPoints([md.EntryPoint(name="gain", value="plugin_mod:Gain", group=registry.ENTRY_POINT_GROUP)])
    monkeypatch.setattr(registry.importlib.metadata, "entry_points",
                        lambda group=None: points if group == registry.ENTRY_POINT_GROUP else md.EntryPoints([]))
    assert registry.installed_kinds() == {"gain": "plugin_mod:Gain"}
    assert "installed (plugin_mod:Gain)" in registry.available_kinds()["gain"]
    controller = registry.make_controller({"kind": "gain", "k": 3.0, "kp": 9.0}, dt=0.01)
    assert controller.update(1.0, 0.5) == 1.5  # kp is not passed: Gain does not take it
    with pytest.raises(ValueError, match="unknown controller kind 'gian' \\(did you mean 'gain'\\?\\)"):
        registry.controller_class("gian")


def test_module_class_kind_is_imported_from_the_given_folder_first(tmp_path):
    from ecpid.controllers import registry

    (tmp_path / "folder_first_mod.py").write_text(
        "class Twice:\n"
        "    def __init__(self, *, dt, kp):\n        self.kp = kp\n"
        "    def update(self, setpoint, measurement):\n        return 2 * self.kp * (setpoint - measurement)\n"
        "    def reset(self):\n        pass\n")
    controller = registry.make_controller({"kind": "folder_first_mod:Twice", "kp": 1.5, "ki": 7.0}, dt=0.01,
                                          search_path=tmp_path)
    assert controller.update(1.0, 0.0) == 3.0  # kp passed (the class takes it), ki dropped
    assert str(tmp_path) not in __import__("sys").path  # the folder is not left on sys.path
    with pytest.raises(ValueError, match="kp: missing, required for kind 'folder_first_mod:Twice'"):
        registry.make_controller({"kind": "folder_first_mod:Twice"}, dt=0.01, search_path=tmp_path)
