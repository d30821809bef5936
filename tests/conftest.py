"""Shared test helpers: small scenarios written on the fly; pytest's ``pytester`` (the
tests of ecpid's pytest plugin run pytest inside pytest); SIGINT's handler, set for a test."""

import signal
import sys
import textwrap

import pytest

from ecpid.sim.scenario import load_scenario

pytest_plugins = ["pytester"]

PAN_STEP = """
    extends = "{controllers}"
    name = "{name}"
    description = "short pan-tilt step for tests"
    model = "pan_tilt"
    duration = {duration}
    seed = 3
    [physics]
    control_period = 0.01
    [loops.pan]
    measure = "pan"
    actuator = "pan_torque"
    setpoint = {{ type = "steps", initial = 0.0, times = [0.1], values = [0.4] }}
    gains = {{ kp = 2.9, ki = 1.5, kd = 3.5 }}
    [loops.tilt]
    measure = "tilt"
    actuator = "tilt_torque"
    setpoint = {{ type = "constant", value = 0.2 }}
    gains = {{ kp = 2.9, ki = 1.5, kd = 3.5 }}
"""


@pytest.fixture
def write_scenario(tmp_path):
    """Write a scenario file (the short pan-tilt step unless ``text`` is given)."""
    from ecpid.resources import scenarios_dir

    def write(text=None, *, name="pan_test", duration=1.0, extra=""):
        body = textwrap.dedent(text if text is not None else PAN_STEP).format(
            controllers=scenarios_dir() / "_controllers.toml", name=name, duration=duration)
        path = tmp_path / f"{name}.toml"
        path.write_text(body + textwrap.dedent(extra))
        return path

    return write


@pytest.fixture
def short_scenario(write_scenario):
    """Load the short pan-tilt step, optionally with extra TOML and overrides."""

    def load(extra="", overrides=None, **kwargs):
        return load_scenario(str(write_scenario(extra=extra, **kwargs)), overrides)

    return load


@pytest.fixture
def sigint_handler():
    """Set SIGINT's handler for a test (main thread), and put back what was there: a test
    of Ctrl-C sets Python's default, which a terminal gives, where the shell that started
    pytest in the background left SIGINT ignored."""
    before = signal.getsignal(signal.SIGINT)
    yield lambda handler: signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGINT, before)


@pytest.fixture
def own_modules():
    """``own_modules(*names)``: those modules are this test's own: not loaded before it
    and dropped after it (an edited copy left loaded would make another refused)."""
    before = {}

    def drop(*names):
        for name in names:
            before.setdefault(name, sys.modules.pop(name, None))

    yield drop
    for name, module in before.items():
        sys.modules.pop(name, None)
        if module is not None:
            sys.modules[name] = module
