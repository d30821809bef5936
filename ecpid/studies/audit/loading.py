"""Reading a claims file: the strict schema, then every name that only the scenarios
know, all before any run. Every problem is one ConfigError line naming the file, the
claim (by id) and the key: ``claims.toml: claims.lower-rms.rule.metric: unknown metric ...``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ecpid.analysis.metrics import METRICS, STEP_METRICS
from ecpid.checks import check_positive_int
from ecpid.errors import ConfigError, checked, one_of, suggest
from ecpid.experiment.metrics import segment_bounds
from ecpid.resources import scenarios_dir
from ecpid.sim.loading import read_toml, shipped_scenarios
from ecpid.sim.scenario import load_scenario
from ecpid.sim.schema import Scenario
from ecpid.sim.schema_errors import config_error
from ecpid.studies.audit.rules import plant_label, plant_phrase
from ecpid.studies.audit.schema import Claim, ClaimsFile, min_seeds

#: The key of a ``[plants]`` entry that names the plant in the report (not an override).
PLANT_LABEL_KEY = "label"
#: Where shipped claims files live (``ecpid audit NAME`` finds them by name).
CLAIMS_FOLDER = "claims"


def claims_dir() -> Path:
    """Folder of the shipped claims files."""
    return scenarios_dir() / CLAIMS_FOLDER


def shipped_claims() -> dict[str, Path]:
    """Shipped claims files by name (file stem)."""
    return {p.stem: p for p in sorted(claims_dir().glob("*.toml"))}


@dataclass(frozen=True)
class Target:
    """One verdict to reach: a claim about one of its controllers (compared with
    ``baseline`` for a comparison), on ``loops`` of ``scenario`` on ``plants``."""

    claim: Claim
    controller: str
    baseline: str | None
    scenario: str  # what ``load_scenario``/``sweep`` take: a shipped name or an absolute path
    loops: tuple[str, ...]
    plants: tuple[str, ...]


@dataclass
class ClaimSet:
    """A validated claims file: its model, where it is, the seeds to run, every scenario
    it uses loaded on each plant it is judged on, and the verdicts to reach in order."""

    file: ClaimsFile
    source: Path
    seeds: int
    scenarios: dict[tuple[str, str], Scenario]  # (scenario, plant) -> the scenario on that plant
    targets: list[Target]

    @property
    def name(self) -> str:
        return self.file.name

    def overrides(self, plant: str) -> dict[str, Any]:
        """The overrides that put a scenario on ``plant`` (key path -> value)."""
        return plant_overrides(self.file.plants[plant])

    @property
    def labels(self) -> dict[str, str]:
        """How tables name each plant."""
        return {p: plant_label(p, entry) for p, entry in self.file.plants.items()}

    @property
    def phrases(self) -> dict[str, str]:
        """How verdicts name each plant ("under MuJoCo")."""
        return {p: plant_phrase(p, entry) for p, entry in self.file.plants.items()}

    def runs(self) -> dict[tuple[str, str], list[str]]:
        """``(scenario, plant) -> controllers`` to run over the seeds (each claim's
        controller and baseline; shared by every claim on that scenario), in the
        scenario's order."""
        needed: dict[tuple[str, str], set[str]] = {}
        for t in self.targets:
            for plant in t.plants:
                needed.setdefault((t.scenario, plant), set()).update({t.controller, t.baseline} - {None})
        return {key: [c for c in self.scenarios[key].controllers if c in names] for key, names in needed.items()}


def plant_overrides(entry: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A ``[plants]`` entry as flat key paths: ``{model_params = {tyre_model = "contact"}}``
    sets that one parameter, as ``"model_params.tyre_model" = "contact"`` does; its
    ``label`` (how the report names the plant) is no override."""
    out: dict[str, Any] = {}
    for key, value in entry.items():
        if not prefix and key == PLANT_LABEL_KEY:
            continue
        path = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(plant_overrides(value, f"{path}."))
        else:
            out[path] = value
    return out


def resolve_claims_path(name_or_path: str | Path) -> Path:
    """A shipped claims file by name, or an existing path; else ConfigError listing names."""
    text = str(name_or_path)
    shipped = shipped_claims()
    if text in shipped:
        return shipped[text]
    path = Path(text)
    if path.is_file():
        return path
    if path.suffix == ".toml" or path.exists():
        raise ConfigError("no such claims file", source=text)
    raise ConfigError(f"unknown claims file '{text}'{suggest(text, shipped)}; shipped claims files are "
                      f"{one_of(shipped)}, or give a path to a .toml file")


def load_claims(name_or_path: str | Path, *, seeds: int | None = None) -> ClaimSet:
    """Read and validate a claims file (a path, or a shipped name) and resolve it against
    its scenarios; ``seeds`` replaces the file's. ConfigError (one line) on bad input."""
    if seeds is not None:
        seeds = checked("seeds", check_positive_int, seeds)
    path = resolve_claims_path(name_or_path)
    data, _ = read_toml(path)
    return resolve(data, path, seeds=seeds)


def resolve(data: dict, path: Path, *, seeds: int | None = None) -> ClaimSet:
    """Validate the parsed file ``data`` read from ``path`` (see :func:`load_claims`)."""
    source = str(path)
    try:
        model = ClaimsFile.model_validate(data)
    except ValidationError as error:
        raise _named(config_error(error, source, ClaimsFile), data) from None
    first: dict[str, int] = {}
    for index, claim in enumerate(model.claims):
        if claim.id in first:
            raise ConfigError(f"duplicate claim id '{claim.id}' (claims {first[claim.id] + 1} and {index + 1})",
                              source=source, key=f"claims.{claim.id}.id")
        first[claim.id] = index
    seeds = model.seeds if seeds is None else seeds
    scenarios: dict[tuple[str, str], Scenario] = {}
    targets = []
    for claim in model.claims:
        targets += _targets(model, claim, path, seeds, scenarios)
    return ClaimSet(model, path, seeds, scenarios, targets)


def check_seeds(model: ClaimsFile, claim: Claim, seeds: int, source: str) -> None:
    """ConfigError if a comparison claim cannot reach the file's alpha with ``seeds`` pairs."""
    needed = min_seeds(model.alpha)
    if claim.rule.form == "comparison" and seeds < needed:
        raise ConfigError(f"a comparison at alpha = {model.alpha:g} needs at least {needed} seeds: with n pairs "
                          f"the smallest one-sided p is 2^-n, {2.0 ** -seeds:.3g} with the {seeds} seeds given "
                          f"(seeds = {seeds})", source=source, key=f"claims.{claim.id}.rule.better_than")


def with_seeds(claims: ClaimSet, seeds: int) -> ClaimSet:
    """``claims`` over seeds 0..seeds-1 instead (checked like :func:`load_claims`'s)."""
    seeds = checked("seeds", check_positive_int, seeds)
    for claim in claims.file.claims:
        check_seeds(claims.file, claim, seeds, str(claims.source))
    return replace(claims, seeds=seeds)


def _named(error: ConfigError, data: dict) -> ConfigError:
    """``claims.3.rule`` as ``claims.<id>.rule``, where the claim has a usable id."""
    parts = (error.key or "").split(".")
    claims = data.get("claims")
    if len(parts) >= 2 and parts[0] == "claims" and parts[1].isdigit() and isinstance(claims, list):
        entry = claims[int(parts[1])] if int(parts[1]) < len(claims) else None
        name = entry.get("id") if isinstance(entry, dict) else None
        if isinstance(name, str) and name and parts[2:3] != ["id"]:
            parts[1] = name
        error.key = ".".join(parts)
    return error


def scenario_ref(name: str, path: Path, key: str) -> str:
    """A scenario named in the claims file at ``path`` as ``load_scenario`` takes it: a
    shipped name, or a path relative to the claims file (made absolute); ConfigError on
    ``key`` if it is neither."""
    shipped = shipped_scenarios()
    if name in shipped:
        return name
    beside = path.parent / name
    if beside.is_file():
        return str(beside.resolve())
    raise ConfigError(f"unknown scenario '{name}'{suggest(name, shipped)}: not a shipped scenario "
                      f"({one_of(shipped)}) nor a file at {beside}", source=str(path), key=key)


def _targets(model: ClaimsFile, claim: Claim, path: Path, seeds: int,
             scenarios: dict[tuple[str, str], Scenario]) -> list[Target]:
    source = str(path)

    def fail(key: str, message: str):
        raise ConfigError(message, source=source, key=f"claims.{claim.id}.{key}")

    plants = list(claim.plants or model.plants)
    for plant in plants:
        if plant not in model.plants:
            fail("plants", f"unknown plant '{plant}'{suggest(plant, model.plants)}; the file's plants are "
                           f"{one_of(model.plants)}")
    ref = scenario_ref(claim.scenario, path, f"claims.{claim.id}.scenario")
    for plant in plants:
        if (ref, plant) not in scenarios:
            try:
                scenarios[ref, plant] = load_scenario(ref, plant_overrides(model.plants[plant]))
            except ConfigError as error:
                fail("scenario", f"'{claim.scenario}' does not load on plant '{plant}' ({error})")
    scenario = scenarios[ref, plants[0]]
    rule = claim.rule
    controllers = scenario.controllers
    key = "controller" if claim.controller is not None else "controllers"
    for name in claim.targets:
        if name not in controllers:
            fail(key, f"unknown controller '{name}'{suggest(name, controllers)}; {scenario.name}'s "
                      f"controllers are {one_of(controllers)}")
    if rule.form == "comparison":
        if rule.better_than not in controllers:
            fail("rule.better_than", f"unknown controller '{rule.better_than}'"
                                     f"{suggest(rule.better_than, controllers)}; {scenario.name}'s controllers "
                                     f"are {one_of(controllers)}")
        if rule.better_than in claim.targets:
            fail("rule.better_than", f"'{rule.better_than}' is compared with itself")
        check_seeds(model, claim, seeds, source)
    loops = list(claim.loops or scenario.loops)
    for loop in loops:
        if loop not in scenario.loops:
            fail("loops", f"unknown loop '{loop}'{suggest(loop, scenario.loops)}; {scenario.name}'s loops are "
                          f"{one_of(scenario.loops)}")
    if len(set(loops)) != len(loops):
        fail("loops", "a loop is listed twice")
    if rule.metric is not None:
        if rule.metric not in METRICS:
            fail("rule.metric", f"unknown metric '{rule.metric}'{suggest(rule.metric, METRICS)}; allowed: "
                                f"{one_of(METRICS)}")
        if rule.metric in STEP_METRICS:
            for loop in loops:
                bounds = segment_bounds(scenario, loop)
                if bounds is None:
                    fail("loops", f"'{rule.metric}' is a step metric but loop '{loop}' of {scenario.name} has "
                                  "no setpoint steps")
                if rule.segment is not None and rule.segment >= len(bounds):
                    fail("rule.segment", f"loop '{loop}' of {scenario.name} has {len(bounds)} setpoint "
                                         f"segment(s), so no step {rule.segment}")
        elif rule.segment is not None:
            fail("rule.segment", f"'{rule.metric}' is a whole-run metric; segment applies to step metrics "
                                 f"({', '.join(STEP_METRICS)})")
    if rule.form == "reference" and rule.near == 0.0:
        fail("rule.near", "a relative tolerance of a reported 0 is no tolerance; use a threshold (max = ...)")
    return [Target(claim, name, rule.better_than, ref, tuple(loops), tuple(plants)) for name in claim.targets]
