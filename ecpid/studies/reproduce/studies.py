"""The study sections of the paper's claims file (its ``[studies]`` table): their strict
schema and their check against the claims and scenarios, before any run.

Every section is optional; ``ecpid reproduce`` runs and reports the ones a file has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictStr, ValidationError

from ecpid.analysis.metrics import STEP_METRICS
from ecpid.errors import ConfigError, one_of, suggest
from ecpid.sim.scenario import load_scenario
from ecpid.sim.schema_errors import config_error
from ecpid.studies.audit.loading import ClaimSet, plant_overrides, scenario_ref
from ecpid.studies.audit.rules import plant_label

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Level = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Names = Annotated[list[StrictStr], Field(min_length=1)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Table2(_Strict):
    """Reported step metrics (label -> loop -> metric -> value) beside the same metrics
    of every controller of ``scenario`` at its seed, on the loops' ``segment``-th step;
    the same table (without reported values) for each scenario of ``also``."""

    scenario: StrictStr
    also: list[StrictStr] = Field(default_factory=list)
    segment: Annotated[int, Field(ge=0)] = 0
    loops: Names
    metrics: Names = Field(default_factory=lambda: ["rise_time", "settling_time", "overshoot_pct"])
    plants: Names | None = None
    reported: dict[StrictStr, dict[StrictStr, dict[StrictStr, float]]] = Field(default_factory=dict)


class Rms(_Strict):
    """RMS tracking error per loop and of the loops combined, on ``scenarios``, in both
    error samplings on the twin, beside the ``reported`` figures (label -> value)."""

    scenarios: Names
    loops: Names
    reported: dict[StrictStr, float] = Field(default_factory=dict)


class Seeds(_Strict):
    """The audit's runs over the seeds of ``scenarios``, for ``controllers``."""

    scenarios: Names
    controllers: Names


class Sensitivity(_Strict):
    """A grid over two options of each controller: ``tau`` and ``rho0`` (as multiples of
    the scenario's)."""

    scenario: StrictStr
    controllers: Names
    tau: Annotated[list[PositiveFloat], Field(min_length=1)]
    rho0_scales: Annotated[list[PositiveFloat], Field(min_length=1)]


class RobustnessScenario(_Strict):
    """Sensor noise (std per loop at level 1, the loop's units) and another scenario's
    disturbances, scaled by the level; ``combine = "rms"``: report the loops' RMS as one."""

    noise: dict[StrictStr, PositiveFloat]
    disturbances: StrictStr
    combine: Literal["rms"] | None = None


class Robustness(_Strict):
    levels: Annotated[list[Level], Field(min_length=1)]
    scenarios: dict[StrictStr, RobustnessScenario]


class Analysis(_Strict):
    """The linear analysis of ``scenarios`` on each variant (name -> ``label`` and
    overrides); ``baseline``: the controller the Why section quotes for comparison."""

    scenarios: Names
    variants: dict[StrictStr, dict[StrictStr, Any]]
    baseline: StrictStr | None = None


class Figure(_Strict):
    """A response figure of ``scenario`` at its seed; ``error``: the tracking error (log
    scale) instead of the response; ``path``: also the car's path (``<name>_path.png``)."""

    scenario: StrictStr
    title: StrictStr
    error: bool = False
    path: bool = False


class Quick(_Strict):
    """What ``--quick`` replaces: fewer seeds and smaller grids."""

    seeds: Annotated[int, Field(ge=1, strict=True)]
    tau: list[PositiveFloat] | None = None
    rho0_scales: list[PositiveFloat] | None = None
    levels: list[Level] | None = None
    periods: dict[StrictStr, list[PositiveFloat]] | None = None


class Studies(_Strict):
    plants: Names | None = None
    table2: Table2 | None = None
    rms: Rms | None = None
    seeds: Seeds | None = None
    sensitivity: Sensitivity | None = None
    robustness: Robustness | None = None
    analysis: Analysis | None = None
    periods: dict[StrictStr, Annotated[list[PositiveFloat], Field(min_length=1)]] | None = None
    figures: dict[StrictStr, Figure] = Field(default_factory=dict)
    quick: Quick | None = None


@dataclass(frozen=True)
class Paper:
    """A claims file with its studies, as one reproduction runs them (``quick`` applied):
    the claims, the studies, the plants the studies run on, and the grids."""

    claims: ClaimSet
    studies: Studies
    plants: tuple[str, ...]
    tau: tuple[float, ...]
    rho0_scales: tuple[float, ...]
    levels: tuple[float, ...]
    periods: dict[str, tuple[float, ...]]

    def overrides(self, plant: str) -> dict[str, Any]:
        """Overrides of a plant of the file, else of a variant of the analysis."""
        if plant in self.claims.file.plants:
            return self.claims.overrides(plant)
        return self.variant_overrides(plant)

    def variant_overrides(self, variant: str) -> dict[str, Any]:
        """Overrides of a variant of the analysis (the control-period study's plants)."""
        return plant_overrides(self.studies.analysis.variants[variant])

    def label(self, plant: str) -> str:
        """How the report names a plant of the file (else an analysis variant)."""
        if plant in self.claims.file.plants:
            return self.claims.labels[plant]
        return self.variant_label(plant)

    def variant_label(self, variant: str) -> str:
        return plant_label(variant, self.studies.analysis.variants[variant])

    def ref(self, name: str) -> str:
        """A scenario the studies name, as ``load_scenario`` takes it (a shipped name, or a
        path relative to the claims file)."""
        return scenario_ref(name, self.claims.source, "studies")

    def load(self, name: str, overrides=None):
        """A scenario the studies name, loaded (with ``overrides``)."""
        return load_scenario(self.ref(name), overrides)

    @property
    def variants(self) -> list[str]:
        """The analysis variants, in file order (none without ``[studies.analysis]``)."""
        return list(self.studies.analysis.variants) if self.studies.analysis else []


def studies_of(claims: ClaimSet, *, quick: bool = False) -> Paper:
    """Validate the claims file's ``[studies]`` against its claims and scenarios;
    ConfigError naming the file and key ``studies.<section>.<key>``."""
    source = str(claims.source)
    try:
        studies = Studies.model_validate(claims.file.studies)
    except ValidationError as error:
        inner = config_error(error, source, Studies)
        raise ConfigError(inner.message, source=source, key="studies." + (inner.key or "")) from None

    def fail(key: str, message: str):
        raise ConfigError(message, source=source, key=f"studies.{key}")

    def load(name: str, key: str, overrides=None):
        return load_scenario(scenario_ref(name, claims.source, f"studies.{key}"), overrides)

    plants = list(studies.plants or [p for p in claims.file.plants][:2])
    for key, names in [("plants", plants), ("table2.plants", (studies.table2.plants or []) if studies.table2 else [])]:
        for plant in names:
            if plant not in claims.file.plants:
                fail(key, f"unknown plant '{plant}'{suggest(plant, claims.file.plants)}; the file's plants are "
                          f"{one_of(claims.file.plants)}")
    claimed = {t.claim.scenario for t in claims.targets}
    if studies.seeds is not None:
        for name in studies.seeds.scenarios:
            if name not in claimed:
                fail("seeds.scenarios", f"'{name}' is in no claim, so the audit has no runs of it over the seeds; "
                                        f"the claims' scenarios are {one_of(claimed)}")
        for name in studies.seeds.controllers:
            if not any(name in controllers for controllers in claims.runs().values()):
                fail("seeds.controllers", f"'{name}' is run over the seeds by no claim")
    if studies.table2 is not None:
        t = studies.table2
        for metric in t.metrics:
            if metric not in STEP_METRICS:
                fail("table2.metrics", f"unknown step metric '{metric}'; allowed: {one_of(STEP_METRICS)}")
        for name in [t.scenario, *t.also]:
            _check_loops(fail, "table2", load(name, "table2"), t.loops)
    if studies.rms is not None:
        for name in studies.rms.scenarios:
            _check_loops(fail, "rms", load(name, "rms.scenarios"), studies.rms.loops)
    if studies.sensitivity is not None:
        scenario = load(studies.sensitivity.scenario, "sensitivity.scenario")
        for name in studies.sensitivity.controllers:
            entry = scenario.controllers.get(name)
            if entry is None or "rho0" not in entry.options or "tau" not in entry.options:
                fail("sensitivity.controllers", f"'{name}' is no controller of {scenario.name} with tau and rho0")
    if studies.robustness is not None:
        for name, entry in studies.robustness.scenarios.items():
            _check_loops(fail, f"robustness.scenarios.{name}.noise", load(name, f"robustness.scenarios.{name}"),
                         list(entry.noise))
            load(entry.disturbances, f"robustness.scenarios.{name}.disturbances")
    if studies.periods is not None and studies.analysis is None:
        fail("periods", "needs [studies.analysis] (its variants are the plants of the study)")
    if studies.analysis is not None:
        for variant, entry in studies.analysis.variants.items():
            for name in studies.analysis.scenarios:
                try:
                    load(name, "analysis.scenarios", plant_overrides(entry))
                except ConfigError as error:
                    fail(f"analysis.variants.{variant}", f"'{name}' does not load on it ({error})")
    for key, figure in studies.figures.items():
        load(figure.scenario, f"figures.{key}.scenario")
    quick_entry = studies.quick if quick else None
    if quick and quick_entry is None:
        fail("quick", "--quick needs a [studies.quick] table")
    sensitivity, robustness = studies.sensitivity, studies.robustness

    def pick(name, full):
        value = getattr(quick_entry, name, None) if quick_entry is not None else None
        return tuple(value if value is not None else full)

    periods = dict(studies.periods or {})
    if quick_entry is not None and quick_entry.periods is not None:
        periods = {k: v for k, v in quick_entry.periods.items() if k in periods}
    return Paper(claims, studies, tuple(plants), pick("tau", sensitivity.tau if sensitivity else ()),
                 pick("rho0_scales", sensitivity.rho0_scales if sensitivity else ()),
                 pick("levels", robustness.levels if robustness else ()),
                 {k: tuple(v) for k, v in periods.items()})


def _check_loops(fail, key: str, scenario, loops) -> None:
    for loop in loops:
        if loop not in scenario.loops:
            fail(key, f"unknown loop '{loop}' of {scenario.name}{suggest(loop, scenario.loops)}; its loops are "
                      f"{one_of(scenario.loops)}")
