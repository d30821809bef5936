"""An audit's outputs: ``verdicts.json``, ``values.json`` (every per-seed value judged)
and ``report.md`` (the verdict table first, then each claim's evidence, figure and why).

``verdicts.json``: ``{"name", "seeds", "alpha", "claims": [{"id", "statement",
"source", "controller", "scenario", "rule", "verdict", "plants": {plant: {"outcome",
"loops": {loop: {"outcome", "n", "diverged", "statistic", "value", "baseline_value",
"p_value", "difference", "ci95"}}}}, "why"}]}``; fields that do not apply are null.
"""

from __future__ import annotations

from pathlib import Path

from ecpid.files import write_atomic, write_json
from ecpid.resources import __version__, mujoco_version
from ecpid.studies.audit.evidence import sentence, table, unit_of
from ecpid.studies.audit.figures import claim_figures
from ecpid.studies.audit.result import AuditResult, Verdict
from ecpid.studies.audit.samples import Sample
from ecpid.studies.audit.statistics import DIVERGED, FAILED, NEVER, OK

STATUS_NAMES = {OK: "ok", NEVER: "never", DIVERGED: "diverged", FAILED: "failed"}


def verdicts_document(result: AuditResult) -> dict:
    """The ``verdicts.json`` document."""
    claims = []
    for v in result.verdicts:
        claim = v.target.claim
        claims.append({
            "id": claim.id, "statement": claim.statement, "source": claim.source,
            "controller": v.target.controller, "scenario": claim.scenario, "rule": claim.rule.document(),
            "verdict": v.verdict,
            "plants": {plant: {"outcome": r.outcome, "loops": {k: o.document() for k, o in r.loops.items()}}
                       for plant, r in v.plants.items()},
            "why": dict(v.why) or None,
        })
    return {"name": result.claims.name, "seeds": result.claims.seeds, "alpha": result.claims.file.alpha,
            "claims": claims}


def _sample_document(sample: Sample | None) -> dict | None:
    if sample is None:
        return None
    return {"values": [None if s != OK else float(x) for x, s in zip(sample.values, sample.status)],
            "status": [STATUS_NAMES[int(s)] for s in sample.status]}


def values_document(result: AuditResult) -> dict:
    """Every per-seed value each verdict was judged on (``values.json``): per claim and
    controller, plant and loop, the controller's and baseline's values (null where the
    status is not ``ok``) and statuses, seed by seed."""
    seeds = list(range(result.claims.seeds))
    claims = []
    for v in result.verdicts:
        claims.append({"id": v.id, "controller": v.target.controller, "baseline": v.target.baseline,
                       "plants": {plant: {key: {"controller": _sample_document(mine),
                                                "baseline": _sample_document(base)}
                                          for key, (mine, base) in r.samples.items()}
                                  for plant, r in v.plants.items()}})
    return {"name": result.claims.name, "seeds": seeds, "claims": claims}


def verdict_table(result: AuditResult) -> str:
    """The verdict table: a row per claim and controller, a column per plant."""
    plants = list(dict.fromkeys(p for v in result.verdicts for p in v.plants))
    rows = [[v.id, v.target.claim.statement, f"`{v.target.controller}`", f"**{v.verdict}**",
             *(v.plants[p].outcome if p in v.plants else "" for p in plants)] for v in result.verdicts]
    return table(["claim", "statement", "controller", "verdict", *(result.claims.labels[p] for p in plants)], rows)


def evidence_lines(result: AuditResult, v: Verdict) -> list[str]:
    """One sentence per plant and loop."""
    t = v.target
    scenario = result.claims.scenarios[t.scenario, t.plants[0]]
    lines = []
    for plant, r in v.plants.items():
        for key, outcome in r.loops.items():
            lines.append("- " + sentence(t.claim.rule, outcome, plant=result.claims.labels[plant], loop=key,
                                         unit=unit_of(scenario, key, t.claim.rule.metric), baseline=t.baseline,
                                         alpha=result.claims.file.alpha))
    return lines


def claim_sections(result: AuditResult, figures: dict[str, str], level: int = 2) -> list[str]:
    """Per claim: what it says and its rule, then per controller the verdict, evidence,
    figure and why."""
    h = "#" * level
    lines: list[str] = []
    for claim_id, verdicts in by_claim(result).items():
        claim = verdicts[0].target.claim
        t = verdicts[0].target
        lines += [f"{h} {claim_id}: {claim.statement}", ""]
        about = [f"Scenario `{claim.scenario}`", f"loops {', '.join(t.loops)}"
                 + (" combined (root of the sum of squares)" if claim.combine else ""),
                 f"rule: {claim.rule.describe()}"]
        if claim.source:
            about.insert(0, f"Source: {claim.source}")
        lines += ["; ".join(about) + ".", ""]
        if claim_id in figures:
            lines += [f"![{claim_id} per seed]({figures[claim_id]})", ""]
        for v in verdicts:
            lines += [f"{h}# `{v.target.controller}`: **{v.verdict}**", "", *evidence_lines(result, v), ""]
            if v.why:
                lines += ["Why (linear analysis at the scenario's seed):", ""]
                lines += [f"- {result.claims.labels[p]}: {text}" for p, text in v.why.items()] + [""]
    return lines


RULES_TEXT = (
    "Every metric is lower-is-better. A diverged run, or a run whose metric has no value "
    "(never rose, never settled), counts as the worst value; diverged ranks below never. "
    "Threshold: the statistic over seeds (median, mean, p95 = the 95 % quantile as an order "
    "statistic, max, or every seed) against the bound. Comparison: paired by seed, one-sided "
    "Wilcoxon signed-rank tests (`scipy.stats.wilcoxon`, zero differences dropped, worst values "
    "ranked last): holds if significantly lower at alpha, does not hold if significantly higher, "
    "inconclusive otherwise (all ties included); the effect is the median paired difference with a "
    "bootstrap 95 % interval (2000 resamples, seed 0). Divergence: the fraction of runs that diverged "
    "against its bound. Reference: the median within the relative tolerance of the reported figure. "
    "A plant holds when every loop holds and does not hold when any loop does not.")


def by_claim(result: AuditResult) -> dict[str, list[Verdict]]:
    """The verdicts grouped by claim, in file order."""
    groups: dict[str, list[Verdict]] = {}
    for v in result.verdicts:
        groups.setdefault(v.id, []).append(v)
    return groups


def figures_of(result: AuditResult, folder: Path) -> dict[str, str]:
    """Every claim's figure in ``folder`` (claim id -> file name)."""
    groups = by_claim(result)
    documents: dict[str, list] = {}
    for entry in values_document(result)["claims"]:
        documents.setdefault(entry["id"], []).append(entry)
    scenarios = {i: result.claims.scenarios[vs[0].target.scenario, vs[0].target.plants[0]] for i, vs in groups.items()}
    return claim_figures(groups, scenarios, {i: {"entries": d, "labels": result.claims.labels} for i, d in documents.items()},
                         result.claims.labels, folder)


def render(result: AuditResult, figures: dict[str, str]) -> str:
    """The markdown of ``report.md``."""
    claims = result.claims
    plants = "; ".join(f"{claims.labels[p]} (`{p}`: " + ", ".join(f"{k} = {val!r}" for k, val in
                                                                 claims.overrides(p).items()) + ")"
                       for p in claims.file.plants)
    lines = [
        f"# Audit: {claims.name}",
        "",
        *([claims.file.description, ""] if claims.file.description else []),
        f"Produced by `{result.command or 'ecpid audit ' + str(claims.source)}` (ecpid {__version__}, "
        f"MuJoCo {mujoco_version()}) in {result.wall_time_s:.0f} s: seeds 0-{claims.seeds - 1} of every "
        f"scenario, alpha = {claims.file.alpha:g}; of its runs {result.computed} were computed and "
        f"{result.cached} found stored" + (f", {result.failed} failed" if result.failed else "") + ". "
        f"Plants: {plants}.",
        "",
        "## Verdicts",
        "",
        verdict_table(result),
        "",
        "## How a verdict is reached",
        "",
        RULES_TEXT,
        "",
        "## Claims",
        "",
        *claim_sections(result, figures, level=3),
    ]
    return "\n".join(lines)


def write_outputs(result: AuditResult, folder: Path | None = None) -> dict[str, Path]:
    """Write ``verdicts.json``, ``values.json``, ``report.md`` and its figures into
    ``folder`` (default: the audit's)."""
    folder = Path(folder if folder is not None else result.folder)
    files = write_data(result, folder)
    figures = figures_of(result, folder)
    files["report"] = folder / "report.md"
    write_atomic(files["report"], render(result, figures))
    result.files.update(files)
    return files


def write_data(result: AuditResult, folder: Path) -> dict[str, Path]:
    """``verdicts.json`` and ``values.json`` in ``folder``."""
    files = {"verdicts": folder / "verdicts.json", "values": folder / "values.json"}
    write_json(files["verdicts"], verdicts_document(result))
    write_json(files["values"], values_document(result), indent=1)
    return files
