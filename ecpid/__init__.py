"""ecpid: a physics validation testbed for the EC-PIDUNN controller.

The Python API is what the ``ecpid`` command runs::

    import ecpid
    sc = ecpid.load_scenario("pan_tilt_step", overrides={"duration": 4.0})
    res = ecpid.run(sc, controllers=["pid", "ecpidunn_ref"], seed=0)
    res.metrics["pid"]["pan"]["overshoot_pct"]

``sweep``, ``tune``, ``audit`` (claims judged over seeds) and ``reproduce`` take typed
keyword options likewise; ``make_env`` and ``make_dm_env`` give any scenario as a
Gymnasium or dm_env environment, and the shipped ones are the Gymnasium ids
``ecpid/<scenario>-v0``.
"""

from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING

#: Rerun and pyarrow allocate through mimalloc, whose arenas reserve 1 GiB of address
#: space each by default: 2 GiB reserved before anything is recorded or written, so that
#: under an address-space limit (``ulimit -v``, as on many clusters) a long run failed
#: while recording. Set here, before anything of ecpid can load either, an arena
#: reserves 64 MiB, mimalloc adding more as they fill; a value the user set wins.
#: ``benchmarks/bench_long_run.py`` measures it.
os.environ.setdefault("MIMALLOC_ARENA_RESERVE", "64MiB")

from ecpid.envs import registration as _registration  # noqa: E402
from ecpid.errors import ConfigError  # noqa: E402
from ecpid.resources import __version__  # noqa: E402

#: Where each name of the API lives: ``name: (module, attribute)``. They are imported on
#: first use (PEP 562), because importing them loads MuJoCo, Rerun and Optuna (about
#: 1 s) and every ``ecpid.<module>`` import runs this file first: the pytest plugin
#: (``ecpid.testing.plugin``), loaded at every pytest start where ecpid is installed,
#: must cost nothing until it is asked for.
_API = {
    "AuditResult": ("ecpid.studies.audit.result", "AuditResult"),
    "audit": ("ecpid.studies.audit.plan", "audit"),
    "ControllerRun": ("ecpid.sim.results", "ControllerRun"),
    "LoopTrace": ("ecpid.sim.results", "LoopTrace"),
    "ScenarioResult": ("ecpid.sim.results", "ScenarioResult"),
    "run": ("ecpid.experiment.runner", "run_scenario"),
    "load_scenario": ("ecpid.sim.scenario", "load_scenario"),
    "make_dm_env": ("ecpid.envs.dm", "make_dm_env"),
    "make_env": ("ecpid.envs.gym", "make_env"),
    "Scenario": ("ecpid.sim.schema", "Scenario"),
    "reproduce": ("ecpid.studies.reproduce.plan", "reproduce"),
    "SweepResult": ("ecpid.studies.sweep", "SweepResult"),
    "sweep": ("ecpid.studies.sweep", "sweep"),
    "TuneResult": ("ecpid.studies.tune.study", "TuneResult"),
    "tune": ("ecpid.studies.tune.study", "tune"),
}

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from ecpid.envs.dm import make_dm_env
    from ecpid.envs.gym import make_env
    from ecpid.experiment.runner import run_scenario as run
    from ecpid.sim.results import ControllerRun, LoopTrace, ScenarioResult
    from ecpid.sim.scenario import load_scenario
    from ecpid.sim.schema import Scenario
    from ecpid.studies.audit.plan import audit
    from ecpid.studies.audit.result import AuditResult
    from ecpid.studies.reproduce.plan import reproduce
    from ecpid.studies.sweep import SweepResult, sweep
    from ecpid.studies.tune.study import TuneResult, tune


def __getattr__(name: str):
    try:
        module, attribute = _API[name]
    except KeyError:
        raise AttributeError(f"module 'ecpid' has no attribute '{name}'") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value  # once: later uses are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})


__all__ = ["AuditResult", "ConfigError", "ControllerRun", "LoopTrace", "Scenario", "ScenarioResult", "SweepResult",
           "TuneResult", "__version__", "audit", "load_scenario", "make_dm_env", "make_env", "reproduce", "run",
           "sweep", "tune"]

# The shipped scenarios' Gymnasium ids, registered when Gymnasium is imported (or now, if it is).
_registration.install()
