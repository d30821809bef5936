"""The search space: which of a scenario controller's values a study searches, and how.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.studies.tune.space``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ecpid.controllers.registry import controller_options
from ecpid.errors import ConfigError, one_of, suggest
from ecpid.sim.schema import Scenario

#: Gains are searched within this factor of their start value, both ways.
GAIN_FACTOR = 20.0
#: Absolute range (loop units) of a gain that starts at zero.
ZERO_GAIN_RANGE = (1e-3, 1e3)
#: tau is searched within this factor of its start value, both ways.
TAU_FACTOR = 20.0
#: Range of each ``rho0`` component (widened to include the start value).
RHO0_RANGE = (0.0, 1.0)
RHO0_NAMES = ("rho0_p", "rho0_i", "rho0_d")
#: The controller kinds a study can tune.
TUNABLE_KINDS = ("ecpidunn", "pid")
GAINS = ("kp", "ki", "kd")


@dataclass(frozen=True)
class Parameter:
    """One searched value: Optuna samples ``low..high`` (log-uniform if ``log``);
    the controller gets ``sign * value``."""

    name: str
    low: float
    high: float
    log: bool
    start: float
    sign: float = 1.0

    def distribution(self):
        """Optuna's ``FloatDistribution`` of this parameter."""
        from optuna.distributions import FloatDistribution  # optuna loads only for a study

        return FloatDistribution(self.low, self.high, log=self.log)


def gain_parameter(name: str, gain: float) -> Parameter:
    """The parameter of a gain that starts at ``gain`` (loop units; its sign is kept)."""
    if gain == 0.0:
        low, high = ZERO_GAIN_RANGE
        return Parameter(name, low, high, True, low)
    magnitude = abs(gain)
    return Parameter(name, magnitude / GAIN_FACTOR, magnitude * GAIN_FACTOR, True, magnitude,
                     1.0 if gain > 0 else -1.0)


class SearchSpace:
    """The parameters of controller ``controller`` of ``scenario`` that a study searches.

    ``entry(params)`` is the tuned controller's table (``[controllers.<name>]``) for
    Optuna's ``params``; ``start`` are the params of the controller as it is. A controller
    that does not exist, has another kind or pins its network seed is a ConfigError on
    argument ``controller``.
    """

    def __init__(self, scenario: Scenario, controller: str):
        if controller not in scenario.controllers:
            raise ConfigError(f"unknown controller '{controller}'{suggest(controller, scenario.controllers)}; "
                              f"allowed: {one_of(scenario.controllers)}", argument="controller")
        source = scenario.controllers[controller]
        if source.kind not in TUNABLE_KINDS:
            raise ConfigError(f"cannot tune kind '{source.kind}'; allowed: {one_of(TUNABLE_KINDS)}",
                              argument="controller")
        if "seed" in source.options or any("seed" in table for table in source.loops.values()):
            raise ConfigError(f"controller '{controller}' pins its network seed; the tuned result would "
                              "describe one draw of weights (remove 'seed', the seeds vary it)",
                              argument="controller")
        self.controller = controller
        self.kind = source.kind
        self.source = source
        self.loops = list(scenario.loops)
        params: list[Parameter] = []
        for loop in self.loops:
            spec = scenario.controller_spec(controller, loop)
            params += [gain_parameter(f"{loop}.{g}", float(spec[g])) for g in GAINS]
        self.tuned_options: tuple[str, ...] = GAINS
        if self.kind == "ecpidunn":
            defaults = controller_options("ecpidunn")
            spec = {"tau": defaults["tau"], "rho0": defaults["rho0"],
                    **scenario.controller_spec(controller, self.loops[0])}
            tau = float(spec["tau"])
            params.append(Parameter("tau", tau / TAU_FACTOR, tau * TAU_FACTOR, True, tau))
            for name, rho in zip(RHO0_NAMES, spec["rho0"]):
                rho = float(rho)
                params.append(Parameter(name, min(RHO0_RANGE[0], rho), max(RHO0_RANGE[1], rho), False, rho))
            self.tuned_options += ("tau", "rho0")
        self.parameters = params

    @property
    def distributions(self) -> dict:
        """``name -> FloatDistribution``: what a study asks Optuna for."""
        return {p.name: p.distribution() for p in self.parameters}

    @property
    def start(self) -> dict[str, float]:
        """The params of the controller as it is (the first trial)."""
        return {p.name: p.start for p in self.parameters}

    def values(self, params: dict[str, float]) -> dict[str, float]:
        """Optuna's params as the controller gets them (signed gains)."""
        return {p.name: p.sign * float(params[p.name]) for p in self.parameters}

    def describe(self) -> dict[str, list]:
        """``name -> [low, high, "log" or "uniform", sign]`` (stored with the study)."""
        return {p.name: [p.low, p.high, "log" if p.log else "uniform", p.sign] for p in self.parameters}

    def entry(self, params: dict[str, float]) -> dict[str, Any]:
        """The tuned controller's table: the source's kind and options, the params' values."""
        values = self.values(params)
        entry: dict[str, Any] = {"kind": self.kind}
        entry.update((k, v) for k, v in self.source.options.items() if k not in self.tuned_options)
        if self.kind == "ecpidunn":
            entry["tau"] = values["tau"]
            entry["rho0"] = [values[n] for n in RHO0_NAMES]
        loops = {}
        for loop in self.loops:
            table = {k: v for k, v in self.source.loops.get(loop, {}).items() if k not in self.tuned_options}
            table.update((g, values[f"{loop}.{g}"]) for g in GAINS)
            loops[loop] = table
        entry["loops"] = loops
        return entry
