"""The search space: which of a scenario controller's values a study searches, and how.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.studies.tune.space``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ecpid.controllers.registry import REQUIRED, controller_options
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
GAINS = ("kp", "ki", "kd")
#: Options never searched: a network seed is what the seeds vary.
UNTUNABLE = ("seed",)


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

    def __init__(self, scenario: Scenario, controller: str, params: Sequence[str] | None = None):
        if controller not in scenario.controllers:
            raise ConfigError(f"unknown controller '{controller}'{suggest(controller, scenario.controllers)}; "
                              f"allowed: {one_of(scenario.controllers)}", argument="controller")
        source = scenario.controllers[controller]
        if "seed" in source.options or any("seed" in table for table in source.loops.values()):
            raise ConfigError(f"controller '{controller}' pins its network seed; the tuned result would "
                              "describe one draw of weights (remove 'seed', the seeds vary it)",
                              argument="controller")
        self.controller = controller
        self.kind = source.kind
        self.source = source
        self.loops = list(scenario.loops)
        options = controller_options(source.kind, scenario.folder)
        gains = [g for g in GAINS if g in options]
        candidates: list[Parameter] = []
        for loop in self.loops:
            spec = scenario.controller_spec(controller, loop)
            candidates += [gain_parameter(f"{loop}.{g}", float(spec[g])) for g in gains]
        spec = {**{k: v for k, v in options.items() if v is not REQUIRED},
                **scenario.controller_spec(controller, self.loops[0])}
        if self.kind == "ecpidunn":
            tau = float(spec["tau"])
            candidates.append(Parameter("tau", tau / TAU_FACTOR, tau * TAU_FACTOR, True, tau))
            for name, rho in zip(RHO0_NAMES, spec["rho0"]):
                rho = float(rho)
                candidates.append(Parameter(name, min(RHO0_RANGE[0], rho), max(RHO0_RANGE[1], rho), False, rho))
        elif self.kind != "pid":  # a user's class: its float options, shared by the loops
            for name in options:
                value = spec.get(name)
                explicit = params is not None and name in params
                if name in GAINS or name in UNTUNABLE or isinstance(value, bool):
                    continue
                if isinstance(value, float) or (explicit and isinstance(value, int)):
                    candidates.append(gain_parameter(name, float(value)))
        if params is not None:
            by_name = {p.name: p for p in candidates}
            for name in params:
                if name not in by_name:
                    raise ConfigError(f"'{name}' is not a tunable value of '{controller}'"
                                      f"{suggest(name, by_name)}; tunable: {one_of(by_name)}",
                                      argument="params")
            candidates = [p for p in candidates if p.name in params]
        if not candidates:
            raise ConfigError(f"controller '{controller}' has nothing to tune (no gains kp/ki/kd and no "
                              "float option)", argument="controller")
        names = {p.name for p in candidates}
        self.tuned_options: tuple[str, ...] = tuple(
            dict.fromkeys([*(g for g in gains if any(n.endswith(f".{g}") for n in names)),
                           *(["tau"] if "tau" in names else []),
                           *(["rho0"] if names & set(RHO0_NAMES) else []),
                           *(n for n in names if "." not in n and n not in ("tau", *RHO0_NAMES))]))
        self.parameters = candidates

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
        """The tuned controller's table: the source's kind, what it drives, observes and
        leaves to another entry (a multi-loop controller's), its options, the params' values."""
        values = self.values(params)
        entry: dict[str, Any] = {"kind": self.kind}
        for key, default in (("drives", None), ("observe", []), ("rest", None)):
            if getattr(self.source, key) != default:
                entry[key] = list(getattr(self.source, key)) if key != "rest" else self.source.rest
        entry.update((k, v) for k, v in self.source.options.items() if k not in self.tuned_options)
        if "tau" in values:
            entry["tau"] = values["tau"]
        if all(n in values for n in RHO0_NAMES):
            entry["rho0"] = [values[n] for n in RHO0_NAMES]
        elif any(n in values for n in RHO0_NAMES):  # some components searched, the others kept
            start = self.source.options.get("rho0", controller_options("ecpidunn")["rho0"])
            entry["rho0"] = [values.get(n, float(r)) for n, r in zip(RHO0_NAMES, start)]
        entry.update((n, v) for n, v in values.items() if "." not in n and n not in ("tau", *RHO0_NAMES))
        loops = {}
        for loop in self.loops:
            table = {k: v for k, v in self.source.loops.get(loop, {}).items() if k not in self.tuned_options}
            table.update((n.split(".", 1)[1], v) for n, v in values.items() if n.startswith(f"{loop}."))
            if table:  # a multi-loop controller takes none (its options are its table's)
                loops[loop] = table
        if loops:
            entry["loops"] = loops
        return entry
