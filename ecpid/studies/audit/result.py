"""What an audit produced: a verdict per claim and controller, and everything behind it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ecpid.studies.audit.loading import ClaimSet, Target
from ecpid.studies.audit.rules import PlantResult
from ecpid.studies.sweep import SweepResult


@dataclass
class Verdict:
    """One claim about one controller: per plant its outcome and loops, the verdict
    over plants, and why (the linear analysis, per plant; None where not analysed)."""

    target: Target
    plants: dict[str, PlantResult]
    verdict: str
    why: dict[str, str] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return self.target.claim.id


@dataclass
class AuditResult:
    """An audit's verdicts, its claims, the sweeps (one per scenario and plant, shared by
    the claims on it), the linear analysis (``(scenario, plant) -> {controller: entry}``,
    ``ecpid.experiment.linear.analyze``), run counts and where it was written."""

    claims: ClaimSet
    folder: Path
    verdicts: list[Verdict]
    sweeps: dict[tuple[str, str], SweepResult]
    analysis: dict[tuple[str, str], dict] = field(default_factory=dict)
    wall_time_s: float = 0.0
    command: str = ""
    files: dict[str, Path] = field(default_factory=dict)  # verdicts, values, report -> path

    @property
    def computed(self) -> int:
        return sum(s.computed for s in self.sweeps.values())

    @property
    def cached(self) -> int:
        return sum(s.cached for s in self.sweeps.values())

    @property
    def failed(self) -> int:
        return sum(s.failed + s.lost for s in self.sweeps.values())
