"""Running an audit: one stored sweep per scenario and plant over the seeds (the runs
every claim on that scenario shares), then the verdicts and the linear analysis.

The sweeps go to ``DIR/<name>/sweeps/<scenario>-<plant>`` through
:func:`ecpid.studies.sweep.sweep`, so a repeated or interrupted audit computes only the
runs it has not stored yet; the analysis is stored under ``DIR/<name>/analysis``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

from ecpid.checks import check_choice, check_positive_int
from ecpid.errors import ConfigError, checked
from ecpid.files import output_folder, write_json
from ecpid.studies.audit.defaults import DEFAULT_OUT
from ecpid.studies.audit.loading import ClaimSet, Target, load_claims
from ecpid.studies.audit.report import write_outputs
from ecpid.studies.audit.result import AuditResult, Verdict
from ecpid.studies.audit.rules import PlantResult, combine, judge_plant
from ecpid.studies.audit.samples import Sample, loop_key, sample
from ecpid.studies.audit.why import analysis_entries, why
from ecpid.studies.backends import BACKENDS, import_ray
from ecpid.studies.sweep import SweepResult, counting_stored, sweep


#: What an audit folder is of (another claims file's audit is refused there without force).
DEFINITION_NAME = "audit.json"


def check_options(jobs: int | None, backend: str) -> None:
    """ConfigError naming the argument, before any work (a missing Ray included)."""
    if jobs is not None:
        checked("jobs", check_positive_int, jobs)
    checked("backend", check_choice, backend, BACKENDS)
    if backend == "ray":
        import_ray()


def prepare_folder(claims: ClaimSet, out: str | Path, *, force: bool = False) -> Path:
    """``out/<name>``, created and proven writable; ConfigError if it holds the audit of
    another claims file and not ``force`` (its stored runs are kept and reused)."""
    folder = output_folder(out, claims.name)
    path = folder / DEFINITION_NAME
    definition = {"name": claims.name, "claims": str(claims.source.resolve())}
    try:
        before = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        before = None
    if before is not None and before.get("claims") != definition["claims"] and not force:
        raise ConfigError(f"holds the audit of another claims file ({before.get('claims')}); give another "
                          "--out, or --force to audit here (its stored runs are kept and reused)",
                          source=str(folder))
    write_json(path, definition)
    return folder


def sweep_names(claims: ClaimSet) -> dict[tuple[str, str], str]:
    """The sweep folder of each ``(scenario, plant)``: ``<scenario name>-<plant>`` (with
    ``~2``, ``~3`` after the name when scenario files share a name)."""
    labels: dict[str, str] = {}
    for ref in dict.fromkeys(s for s, _ in claims.runs()):
        name = next(sc.name for (r, _), sc in claims.scenarios.items() if r == ref)
        same = sum(1 for label in labels.values() if label.split("~")[0] == name)
        labels[ref] = f"{name}~{same + 1}" if same else name
    return {(s, p): f"{labels[s]}-{p}" for s, p in claims.runs()}


def run_sweeps(claims: ClaimSet, folder: Path, *, jobs: int | None = None, backend: str = "local",
               progress: bool = False) -> dict[tuple[str, str], SweepResult]:
    """Every ``(scenario, plant)`` the claims use, over seeds 0..N-1, stored under
    ``folder/sweeps``."""
    seeds = list(range(claims.seeds))
    names = sweep_names(claims)
    results = {}
    with counting_stored(folder / "sweeps"):
        for (scenario, plant), controllers in claims.runs().items():
            results[scenario, plant] = sweep(scenario, seeds=seeds, controllers=controllers,
                                             overrides=claims.overrides(plant), jobs=jobs, backend=backend,
                                             out=folder / "sweeps", name=names[scenario, plant], progress=progress,
                                             force=True)  # the audit's own folder: its sweeps follow the claims
    return results


def target_samples(target: Target, result: SweepResult) -> dict[str, tuple[Sample, Sample | None]]:
    """Per loop entry, the samples of the controller (and baseline) in ``result``."""
    by = {(r.controller, r.seed): r.run for r in result.runs}
    seeds = sorted({r.seed for r in result.runs})
    rule, claim = target.claim.rule, target.claim

    def runs(controller: str):
        return [(s, by.get((controller, s))) for s in seeds]

    if rule.form == "divergence" or claim.combine is not None:
        groups = [list(target.loops)]
    else:
        groups = [[loop] for loop in target.loops]
    out = {}
    for loops in groups:
        mine = sample(runs(target.controller), loops, rule.metric, rule.segment, claim.combine)
        base = (sample(runs(target.baseline), loops, rule.metric, rule.segment, claim.combine)
                if target.baseline is not None else None)
        out[loop_key(loops)] = (mine, base)
    return out


def judge_targets(claims: ClaimSet, sweeps: dict[tuple[str, str], SweepResult]) -> list[Verdict]:
    """Every claim about every controller on every plant it names."""
    verdicts = []
    for target in claims.targets:
        plants: dict[str, PlantResult] = {}
        for plant in target.plants:
            samples = target_samples(target, sweeps[target.scenario, plant])
            plants[plant] = judge_plant(target.claim.rule, claims.file.alpha, samples)
        verdicts.append(Verdict(target, plants, combine({p: r.outcome for p, r in plants.items()}, claims.phrases)))
    return verdicts


def explain(claims: ClaimSet, verdicts: Sequence[Verdict], store: Path | None,
            progress: bool = False) -> dict[tuple[str, str], dict]:
    """Fill each verdict's ``why`` per plant from the linear analysis of its controllers
    (stored under ``store``); returns ``(scenario, plant) -> {controller: entry}``. A
    scenario the analysis cannot take (it raises) is said so; the verdicts stand."""
    wanted: dict[tuple[str, str], list[str]] = {}
    for v in verdicts:
        for plant in v.target.plants:
            names = wanted.setdefault((v.target.scenario, plant), [])
            names += [c for c in (v.target.controller, v.target.baseline) if c is not None and c not in names]
    analysis, failures = {}, {}
    for key, names in wanted.items():
        try:
            analysis[key] = analysis_entries(claims.scenarios[key], names, store)
        except Exception as error:  # the analysis explains a verdict; it never decides one
            failures[key] = f"not analysed: the linear analysis failed ({type(error).__name__}: {error})"
    for v in verdicts:
        t = v.target
        for plant in t.plants:
            key = (t.scenario, plant)
            v.why[plant] = failures[key] if key in failures else why(analysis[key], t.controller, t.baseline, t.loops)
    return analysis


def run_audit(claims: ClaimSet, folder: Path, *, jobs: int | None = None, backend: str = "local",
              progress: bool = False) -> AuditResult:
    """The runs, verdicts and analysis of ``claims`` in ``folder`` (nothing else written)."""
    started = time.perf_counter()
    sweeps = run_sweeps(claims, folder, jobs=jobs, backend=backend, progress=progress)
    verdicts = judge_targets(claims, sweeps)
    analysis = explain(claims, verdicts, folder / "analysis", progress)
    return AuditResult(claims, folder, verdicts, sweeps, analysis, time.perf_counter() - started)


def audit(claims: str | Path, *, seeds: int | None = None, jobs: int | None = None, backend: str = "local",
          out: str | Path = DEFAULT_OUT, force: bool = False, progress: bool = False) -> AuditResult:
    """Judge every claim of a claims file (a path or a shipped name) over seeds 0..N-1
    (``seeds``: N, else the file's) on every plant it names; write ``out/<name>/``
    ``verdicts.json``, ``values.json``, ``report.md`` and its figures.

    Everything is validated before any run (ConfigError, one line). ``jobs`` parallel
    runs (default: all cores) on ``backend`` (``local`` or ``ray``); runs are stored,
    so the same audit again reuses them. A folder holding another claims file's audit is
    refused unless ``force``. Ctrl-C (KeyboardInterrupt) keeps the finished runs.
    """
    started = time.perf_counter()
    check_options(jobs, backend)
    claim_set = load_claims(claims, seeds=seeds)
    folder = prepare_folder(claim_set, out, force=force)
    result = run_audit(claim_set, folder, jobs=jobs, backend=backend, progress=progress)
    parts = [f"ecpid audit {claims}"]
    if seeds is not None:
        parts.append(f"--seeds {seeds}")
    if Path(out) != Path(DEFAULT_OUT):
        parts.append(f"--out {out}")
    result.command = " ".join(parts)
    result.wall_time_s = time.perf_counter() - started
    write_outputs(result)
    return result
