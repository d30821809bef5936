"""ecpid: a physics validation testbed for the EC-PIDUNN controller.

The Python API is what the ``ecpid`` command runs::

    import ecpid
    sc = ecpid.load_scenario("pan_tilt_step", overrides={"duration": 4.0})
    res = ecpid.run(sc, controllers=["pid", "ecpidunn_ref"], seed=0)
    res.metrics["pid"]["pan"]["overshoot_pct"]

``sweep``, ``tune`` and ``reproduce`` take typed keyword options likewise.

The names are loaded when first used (PEP 562): ``import ecpid`` itself loads neither
MuJoCo nor Rerun, so the ``ecpid`` command (whose every module is under this package)
starts at once and a Ctrl-C while it loads the library is its own clean exit.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: Each public name: (module, attribute).
_API = {
    "__version__": ("ecpid.resources", "__version__"),
    "ConfigError": ("ecpid.errors", "ConfigError"),
    "ControllerRun": ("ecpid.sim.results", "ControllerRun"),
    "LoopTrace": ("ecpid.sim.results", "LoopTrace"),
    "ScenarioResult": ("ecpid.sim.results", "ScenarioResult"),
    "run": ("ecpid.experiment.runner", "run_scenario"),
    "load_scenario": ("ecpid.sim.scenario", "load_scenario"),
    "Scenario": ("ecpid.sim.schema", "Scenario"),
    "reproduce": ("ecpid.studies.reproduce.plan", "reproduce"),
    "SweepResult": ("ecpid.studies.sweep", "SweepResult"),
    "sweep": ("ecpid.studies.sweep", "sweep"),
    "TuneResult": ("ecpid.studies.tune.study", "TuneResult"),
    "tune": ("ecpid.studies.tune.study", "tune"),
}

__all__ = sorted(_API)

if TYPE_CHECKING:  # what type checkers and editors see; at run time, __getattr__
    from ecpid.errors import ConfigError
    from ecpid.resources import __version__
    from ecpid.experiment.runner import run_scenario as run
    from ecpid.sim.results import ControllerRun, LoopTrace, ScenarioResult
    from ecpid.sim.scenario import load_scenario
    from ecpid.sim.schema import Scenario
    from ecpid.studies.reproduce.plan import reproduce
    from ecpid.studies.sweep import SweepResult, sweep
    from ecpid.studies.tune.study import TuneResult, tune


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'ecpid' has no attribute '{name}'")
    module, attribute = _API[name]
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value  # loaded once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})
