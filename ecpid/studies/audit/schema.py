"""The claims file: pydantic models of its tables, strict (unknown keys are errors).

A claims file names the plants every claim is judged on, the seeds, the significance
of comparisons and the claims; each claim has exactly one rule form (:class:`Rule`).
Names the scenarios know (loops, controllers) are checked in ``audit.loading``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictStr, model_validator

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Name = Annotated[StrictStr, Field(pattern=r"^[A-Za-z0-9_-]+$")]

#: Plants used when a file has no ``[plants]`` table: the ideal twin and MuJoCo.
DEFAULT_PLANTS: dict[str, dict[str, Any]] = {"ideal": {"plant": "ideal"}, "mujoco": {"plant": "mujoco"}}
DEFAULT_SEEDS = 20
DEFAULT_ALPHA = 0.05

#: The statistics a threshold takes over the seeds (``every``: each seed on its own).
STATISTICS = ("median", "mean", "p95", "max", "every")
#: Each rule form and the keys that make it (``metric`` and ``segment`` are shared).
FORM_KEYS: dict[str, tuple[str, ...]] = {
    "threshold": ("max", "min", "statistic"),
    "comparison": ("better_than",),
    "divergence": ("diverged_fraction",),
    "reference": ("near", "rel"),
}
#: Ways to combine a claim's loops into one value per seed (``rms``: the root of the sum
#: of squares, the RMS of the error vector of RMS-type metrics).
COMBINE = {"rms": ("rms_error", "control_rms")}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FractionBound(_Strict):
    """The largest fraction of runs allowed to diverge, in [0, 1]."""

    max: Annotated[float, Field(ge=0.0, le=1.0)]


class Rule(_Strict):
    """One rule form, by its keys (lower is better for every metric):

    - threshold: ``metric`` and ``max`` (or ``min``), optional ``statistic``;
    - comparison: ``metric`` and ``better_than`` (a controller of the scenario);
    - divergence: ``diverged_fraction = { max = F }``;
    - reference: ``metric``, ``near`` (a reported figure) and ``rel`` (relative tolerance).

    ``segment`` (metric forms): the step metrics of the loop's N-th setpoint step (0:
    the first) instead of its worst step, the summary ``results.json`` gives.
    """

    metric: StrictStr | None = None
    segment: Annotated[int, Field(ge=0, strict=True)] | None = None
    max: FiniteFloat | None = None
    min: FiniteFloat | None = None
    statistic: Literal["median", "mean", "p95", "max", "every"] | None = None
    better_than: StrictStr | None = None
    diverged_fraction: FractionBound | None = None
    near: FiniteFloat | None = None
    rel: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> "Rule":
        given = {k for k in self.model_fields_set if getattr(self, k) is not None}
        forms = [f for f, keys in FORM_KEYS.items() if given & set(keys)]
        if len(forms) > 1:
            raise ValueError(f"two rule forms in one claim: {' and '.join(forms)} (keys "
                             f"{', '.join(sorted(given - {'metric', 'segment'}))}); give one rule per claim")
        if not forms:
            raise ValueError("no rule form: give max or min (threshold), better_than (comparison), "
                             "diverged_fraction (divergence) or near and rel (reference)")
        form = forms[0]
        if form == "divergence":
            if given & {"metric", "segment"}:
                raise ValueError("a divergence rule takes no metric or segment")
            return self
        if self.metric is None:
            raise ValueError(f"a {form} rule needs a metric")
        if form == "threshold" and (self.max is None) == (self.min is None):
            raise ValueError("a threshold needs max or min (one of them)")
        if form == "reference" and (self.near is None or self.rel is None):
            raise ValueError("a reference rule needs near and rel")
        return self

    @property
    def form(self) -> str:
        """``threshold``, ``comparison``, ``divergence`` or ``reference``."""
        return next(f for f, keys in FORM_KEYS.items() if any(getattr(self, key) is not None for key in keys))

    @property
    def stat(self) -> str:
        """The statistic over seeds of a threshold or reference (median by default)."""
        return self.statistic or "median"

    def describe(self) -> str:
        """The rule in a few words: ``median rms_error <= 0.1``."""
        where = f" (step {self.segment})" if self.segment is not None else ""
        form = self.form
        if form == "threshold":
            bound = f"<= {self.max:g}" if self.max is not None else f">= {self.min:g}"
            stat = "every seed's" if self.stat == "every" else self.stat
            return f"{stat} {self.metric}{where} {bound}"
        if form == "comparison":
            return f"{self.metric}{where} lower than {self.better_than}'s, paired by seed"
        if form == "divergence":
            return f"diverged fraction <= {self.diverged_fraction.max:g}"
        return f"median {self.metric}{where} within {100 * self.rel:g} % of {self.near:g}"

    def document(self) -> dict:
        """The rule as the file wrote it (for ``verdicts.json``)."""
        return self.model_dump(mode="json", exclude_none=True)


class Claim(_Strict):
    """One claim: a statement, where it is made, the scenario, the controller(s) it is
    about, the loops it must hold on and its rule."""

    id: Name
    statement: StrictStr
    source: StrictStr | None = None
    scenario: StrictStr
    controller: StrictStr | None = None
    controllers: Annotated[list[StrictStr], Field(min_length=1)] | None = None
    loops: Annotated[list[StrictStr], Field(min_length=1)] | None = None
    combine: Literal["rms"] | None = None
    plants: Annotated[list[StrictStr], Field(min_length=1)] | None = None
    rule: Rule

    @model_validator(mode="after")
    def _targets(self) -> "Claim":
        if (self.controller is None) == (self.controllers is None):
            raise ValueError("give controller or controllers (one of them)")
        if self.combine is not None:
            if self.rule.form == "divergence":
                raise ValueError("combine needs a rule on a metric")
            if self.rule.metric not in COMBINE[self.combine]:
                raise ValueError(f"combine = '{self.combine}' applies to "
                                 f"{' and '.join(COMBINE[self.combine])}, not {self.rule.metric}")
        return self

    @property
    def targets(self) -> list[str]:
        """The controllers the claim is about, in order."""
        return [self.controller] if self.controller is not None else list(self.controllers)


class ClaimsFile(_Strict):
    """A claims file: ``name`` (its output folder), what it is about, the seeds 0..N-1
    of every scenario it uses, the significance of comparisons, the plants (name ->
    overrides applied to every run on that plant) and the claims.

    ``studies``: tables of the command that extends the audit with study sections (the
    paper's, ``ecpid reproduce``, which validates them); ``ecpid audit`` does not run them.
    """

    name: Name
    description: StrictStr = ""
    seeds: Annotated[int, Field(ge=1, strict=True)] = DEFAULT_SEEDS
    alpha: Annotated[float, Field(gt=0.0, lt=1.0)] = DEFAULT_ALPHA
    plants: dict[Name, dict[StrictStr, Any]] = Field(default_factory=lambda: dict(DEFAULT_PLANTS))
    claims: Annotated[list[Claim], Field(min_length=1)]
    studies: dict[StrictStr, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _unique(self) -> "ClaimsFile":
        if not self.plants:
            raise ValueError("needs at least one plant")
        return self


def min_seeds(alpha: float) -> int:
    """The fewest pairs at which a one-sided comparison can reach ``alpha``: with n pairs
    the smallest one-sided p of the signed-rank test is 2^-n."""
    return max(1, math.ceil(math.log2(1.0 / alpha) - 1e-12))
