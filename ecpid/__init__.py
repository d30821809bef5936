"""ecpid: a physics validation testbed for the EC-PIDUNN controller.

The Python API is what the ``ecpid`` command runs::

    import ecpid
    sc = ecpid.load_scenario("pan_tilt_step", overrides={"duration": 4.0})
    res = ecpid.run(sc, controllers=["pid", "ecpidunn_ref"], seed=0)
    res.metrics["pid"]["pan"]["overshoot_pct"]

``sweep``, ``tune``, ``audit`` (claims judged over seeds) and ``reproduce`` take typed
keyword options likewise.
"""

from ecpid.errors import ConfigError
from ecpid.resources import __version__
from ecpid.sim.results import ControllerRun, LoopTrace, ScenarioResult
from ecpid.experiment.runner import run_scenario as run
from ecpid.sim.scenario import load_scenario
from ecpid.sim.schema import Scenario
from ecpid.studies.audit.result import AuditResult
from ecpid.studies.audit.plan import audit
from ecpid.studies.reproduce.plan import reproduce
from ecpid.studies.sweep import SweepResult, sweep
from ecpid.studies.tune.study import TuneResult, tune

__all__ = ["ConfigError", "AuditResult", "ControllerRun", "LoopTrace", "Scenario", "ScenarioResult", "SweepResult",
           "TuneResult", "__version__", "audit", "load_scenario", "reproduce", "run", "sweep", "tune"]
