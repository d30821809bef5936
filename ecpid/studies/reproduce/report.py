"""The reproduction report: ``report.md`` (the audit's verdicts first, then the study
sections and each claim's evidence), ``verdicts.json`` and ``values.json``, with figures.

Every number in the markdown goes through :func:`~ecpid.studies.audit.evidence.cell`:
a value that does not exist is written as what it means ("diverged", "not settled",
"not reached"), never as NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecpid.experiment.metrics import segment_bounds
from ecpid.files import write_atomic
from ecpid.resources import __version__, mujoco_version
from ecpid.studies.audit.evidence import cell, table
from ecpid.studies.audit.report import RULES_TEXT, claim_sections, figures_of, verdict_table, write_data
from ecpid.studies.reproduce.evidence import (MISSING, STEP_KEYS, TABLE_SEGMENT, Record, Reproduction, combined,
                                              grid_cell, headline, robustness_values, sensitivity_values)
from ecpid.studies.reproduce.figures import make_figures
from ecpid.studies.reproduce.why import loop_radius, radius_phrase, summary_sentences

_SHORT = {"rise_time": "rise", "settling_time": "settling", "overshoot_pct": "overshoot"}


def metric_cell(record: Record | None, loop: str, metric: str) -> str:
    """A step metric of a record: the value, "diverged", or what its absence means."""
    if record is None:
        return "not run"
    if record.error:
        return "failed"
    if record.diverged:
        return "diverged"
    unit = "%" if metric == "overshoot_pct" else ""  # times: the header gives seconds
    return cell(record.get(loop, metric), unit, MISSING.get(metric, "n/a"))


def spread_cell(stats: dict, unit: str) -> str:
    """``median [p5, p95]`` of a :func:`~ecpid.analysis.summary.spread`, with its count."""
    if not stats["n"]:
        return "none"
    return (f"{cell(stats['median'], unit)} [{cell(stats['p5'])}, {cell(stats['p95'])}]"
            f" (n={stats['n']})")


def _image(name: str, alt: str) -> str:
    return f"![{alt}]({name})"


def _header_of(metric: str, loop: str) -> str:
    return f"{_SHORT.get(metric, metric)} {loop}" + (" (s)" if metric != "overshoot_pct" else "")


def step_table(rep: Reproduction, scenario: str, with_reported: bool) -> str:
    """The Table 2 layout: reported rows (if any), then every controller on every plant."""
    t = rep.paper.studies.table2
    header = ["source", "controller", *(_header_of(m, loop) for m in t.metrics for loop in t.loops)]
    rows = []
    if with_reported:
        for label, loops in t.reported.items():
            rows.append(["paper", label, *(f"{loops[loop][m]:g}" + (" %" if m == "overshoot_pct" else "")
                                           if m in loops.get(loop, {}) else "" for m in t.metrics
                                           for loop in t.loops)])
    for plant in t.plants or rep.paper.plants:
        for controller in rep.controllers:
            record = rep.record(scenario, plant, controller)
            if record is not None:
                rows.append([rep.paper.label(plant), controller,
                             *(metric_cell(record, loop, m) for m in t.metrics for loop in t.loops)])
    return table(header, rows)


def divergence_notes(rep: Reproduction, scenarios) -> list[str]:
    notes = []
    for (scenario, plant, controller), record in rep.records.items():
        if scenario in scenarios and record.diverged:
            notes.append(f"- {controller}, {rep.paper.label(plant)}, {scenario}: diverged at "
                         f"{record.diverged_at:.3g} s ({record.reason})")
    return notes


def _segments_measured(rep: Reproduction, scenario: str) -> str:
    """``yaw 0-16.6 s; speed 0-99.9 s``: the step each loop's metrics are taken from."""
    t = rep.paper.studies.table2
    spans = {}
    for (name, plant), result in rep.runs.items():
        if name != scenario:
            continue
        for run in result.runs.values():
            for loop in t.loops:
                steps = run.segments.get(loop) or []
                if len(steps) > t.segment and loop not in spans:
                    step = steps[t.segment]
                    spans[loop] = (f"{loop} {step['start']:g}-{step['end']:g} s "
                                   f"({cell(step['y0'])} -> {cell(step['target'])})")
    return "; ".join(spans[loop] for loop in t.loops if loop in spans)


def section_table2(rep: Reproduction, figures: dict[str, str], number: int) -> list[str]:
    t = rep.paper.studies.table2
    lines = [
        f"## {number}. Table 2: step response ({t.scenario})",
        "",
        f"The paper's reported figures next to the same metrics at the scenario's seed on each plant "
        f"(`{t.scenario}`: {rep.runs[t.scenario, (t.plants or rep.paper.plants)[0]].scenario.description}).",
        "",
        "Definitions (`ecpid/analysis/metrics.py`): rise time = 10 % to 90 % of the step; settling "
        "time = time from the step's start after which the response stays within 2 % of the step "
        "around the target; overshoot = peak beyond the target as % of the step. All are measured on "
        f"setpoint step {t.segment} of each loop (0: the first, the only one every controller starts "
        "from the same state). \"not settled\": still outside the 2 % band at the step's end; "
        "\"not reached\": never reached 90 % of the step; \"diverged\": the run stopped (controller "
        "output or state not finite), so it has no metrics.",
        "",
        f"Steps measured: {_segments_measured(rep, t.scenario)}.",
        "",
        step_table(rep, t.scenario, True),
        "",
    ]
    notes = divergence_notes(rep, [t.scenario])
    if notes:
        lines += ["Diverged runs:", "", *notes, ""]
    for key, figure in rep.paper.studies.figures.items():
        if figure.scenario == t.scenario and key in figures:
            lines += [_image(figures[key], figure.title), ""]
            if f"{key}_path" in figures:
                lines += [_image(figures[f"{key}_path"], "paths"), "",
                          "The car's path (rear-axle centre, from the simulation state) shows whether it followed "
                          "the yaw targets or spun.", ""]
    for number_b, name in enumerate(t.also, start=1):
        lines += [f"### {number}.{number_b} The same metrics on {name}", "",
                  f"`{name}`: {rep.runs[name, (t.plants or rep.paper.plants)[0]].scenario.description}. Steps "
                  f"measured: {_segments_measured(rep, name)}.", "", step_table(rep, name, False), ""]
        for key, figure in rep.paper.studies.figures.items():
            if figure.scenario == name and key in figures:
                lines += [_image(figures[key], figure.title), ""]
    return lines


def _rms_cells(records: list[Record | None], loops: list[str]) -> list[str]:
    """Each loop's RMS and the loops' combined RMS of each record, or why there is none."""
    cells = []
    for record in records:
        if record is None:
            cells += ["not run"] * (len(loops) + 1)
        elif record.diverged:
            cells += ["diverged"] * (len(loops) + 1)
        else:
            cells += [cell(record.get(loop, "rms_error")) for loop in loops] + [cell(combined(record, loops))]
    return cells


def section_rms(rep: Reproduction, figures: dict[str, str], number: int) -> list[str]:
    r = rep.paper.studies.rms
    both = "+".join(r.loops)
    header = ["source", "controller", *(f"{x} ({name})" for name in r.scenarios for x in [*r.loops, both])]
    width = len(header) - 2
    rows = [["paper (reported)", label, *([""] * (width - 1)), f"{value:g}"] for label, value in r.reported.items()]
    for plant in rep.paper.plants:
        for controller in rep.controllers:
            cells = _rms_cells([rep.record(s, plant, controller) for s in r.scenarios], r.loops)
            if any(c != "not run" for c in cells):
                rows.append([rep.paper.label(plant), controller, *cells])
    for plant in rep.paper.plants:
        for controller in rep.controllers:
            cells = _rms_cells([rep.after_step.get((s, plant, controller)) for s in r.scenarios], r.loops)
            if any(c != "not run" for c in cells):
                rows.append([f"{rep.paper.label(plant)}, after-step error (the authors' sampling)", controller, *cells])
    lines = [
        f"## {number}. RMS tracking error ({', '.join(r.scenarios)})",
        "",
        f"RMS of the tracking error over the whole run of each scenario, per loop and of the loops "
        f"combined ({both}: the RMS of the error vector, `ecpid.analysis.metrics.combined_rms`), beside "
        "the figures the paper reports (the last column: it does not say which axes they are of).",
        "",
        "The error is sampled two ways. ecpid's default (`[metrics] error_sampling = \"control\"`) "
        "is the error the controller reads, `setpoint(t_k) - measured(t_k)`. The authors' notebook "
        "stores `setpoint(t_k) - measured(t_{k+1})`, the error after the plant step against the "
        "setpoint it was aimed at (`error_sampling = \"after_step\"`, rows \"after-step error\"). "
        "The same run gives both, so a gap between the two rows is a definition, not a difference "
        "of equations.",
        "",
        table(header, rows),
        "",
    ]
    notes = divergence_notes(rep, r.scenarios)
    if notes:
        lines += ["Diverged runs:", "", *notes, ""]
    for key, figure in rep.paper.studies.figures.items():
        if figure.scenario in r.scenarios and key in figures:
            lines += [_image(figures[key], figure.title), ""]
    return lines


def section_figures(rep: Reproduction, figures: dict[str, str], number: int, shown: set[str]) -> list[str]:
    """The response figures no other section shows."""
    rest = [(key, f) for key, f in rep.paper.studies.figures.items() if key in figures and f.scenario not in shown]
    if not rest:
        return []
    lines = [f"## {number}. Responses at the scenario's seed", ""]
    for key, figure in rest:
        lines += [f"`{figure.scenario}`: {rep.runs[figure.scenario, rep.paper.plants[0]].scenario.description}.", "",
                  _image(figures[key], figure.title), ""]
    return lines


def section_seeds(rep: Reproduction, figures: dict[str, str], number: int) -> list[str]:
    seeds = rep.paper.claims.seeds
    lines = [
        f"## {number}. Seed robustness",
        "",
        f"The audit's runs over seeds 0-{seeds - 1} (the seed draws the untrained networks' weights, and "
        "any noise). Median and 5-95 % range (`numpy.percentile`) over the seeds where the metric "
        "exists (n); step metrics on each loop's first step (n/a: a tracking scenario has no step); "
        "\"none\": no seed gave a value (every run diverged, or never settled). Diverged: seeds whose "
        "run stopped.",
        "",
    ]
    header = ["scenario", "controller", "plant", "loop", "overshoot (%)", "settling (s)", "RMS error", "diverged"]
    rows = []
    for scenario, sweep in rep.seeds.items():
        plants = list(dict.fromkeys(r.plant for r in sweep.records))
        loaded = rep.paper.claims.scenarios[next(t.scenario for t in rep.paper.claims.targets
                                                 if t.claim.scenario == scenario), plants[0]]
        loops = list(loaded.loops)
        for plant in plants:
            for controller, entry in sweep.summary(plant, loops).items():
                fraction = entry["diverged_fraction"]
                div = "failed" if fraction is None else f"{entry['diverged']}/{entry['runs'] - entry['failed']}"
                for loop, metrics in entry["loops"].items():
                    tracking = segment_bounds(loaded, loop) is None  # no step: no step metrics
                    rows.append([scenario, controller, rep.paper.label(plant), loop,
                                 "n/a" if tracking else spread_cell(metrics["overshoot_pct"], ""),
                                 "n/a" if tracking else spread_cell(metrics["settling_time"], ""),
                                 spread_cell(metrics["rms_error"], ""), div])
    lines += [table(header, rows), ""]
    lines += [_image(figures[f"seeds_{s}"], f"seed robustness {s}") + "\n" for s in rep.seeds]
    return lines


def section_sensitivity(rep: Reproduction, figures: dict[str, str], number: int) -> list[str]:
    s = rep.paper.studies.sensitivity
    lines = [
        f"## {number}. Sensitivity to tau and rho0 ({s.scenario})",
        "",
        f"Grid: tau in {{{', '.join(f'{t:g}' for t in rep.paper.tau)}}} x rho0 = scale x the scenario's "
        f"rho0, scale in {{{', '.join(f'{x:g}' for x in rep.paper.rho0_scales)}}} "
        "(`--set controllers.<name>.tau=...`, `controllers.<name>.rho0=[...]`), scenario seed. "
        "Each cell: the worse loop's settling time / overshoot.",
        "",
    ]
    for controller in rep.sensitivity:
        scales = rep.paper.rho0_scales
        header = ["plant", "tau", *(f"rho0 x{x:g}" for x in scales)]
        rows = []
        for plant in rep.paper.plants:
            settle = sensitivity_values(rep, controller, plant, "settling_time")
            over = sensitivity_values(rep, controller, plant, "overshoot_pct")
            for i, tau in enumerate(rep.paper.tau):
                row = [rep.paper.label(plant), f"{tau:g}"]
                for j in range(len(scales)):
                    if settle[i, j] == -np.inf:
                        row.append("diverged")
                    else:
                        row.append(f"{grid_cell(settle[i, j], 's', 'not settled')} / "
                                   f"{grid_cell(over[i, j], '%', 'n/a')}")
                rows.append(row)
        lines += [f"### {controller}", "", table(header, rows), "",
                  _image(figures[f"sensitivity_{controller}"], f"sensitivity {controller}"), ""]
    return lines


def section_robustness(rep: Reproduction, figures: dict[str, str], number: int) -> list[str]:
    r = rep.paper.studies.robustness
    levels = rep.paper.levels
    described = []
    for name, entry in r.scenarios.items():
        noise = ", ".join(f"{std:g} on {loop}" for loop, std in entry.noise.items())
        described.append(f"`{name}`: noise {noise} (the loops' units); the disturbances of `{entry.disturbances}`"
                         + ("; cells: the loops' RMS combined" if entry.combine else "; cells: each loop's RMS"))
    lines = [
        f"## {number}. Sensor noise and disturbances",
        "",
        "Sensor noise: zero-mean Gaussian noise added to the measurement the controller sees (the "
        "metrics use the true signal), its std at level 1 given per loop; disturbance: another "
        "scenario's disturbances scaled by the level. Level 0 is the undisturbed scenario. Scenario "
        "seed (one noise realisation). " + "; ".join(described) + ".",
        "",
    ]
    for scenario, entry in r.scenarios.items():
        values = robustness_values(rep, scenario)
        header = ["controller", "plant", *(f"noise x{lv:g}" for lv in levels),
                  *(f"disturbance x{lv:g}" for lv in levels)]
        loops = list(entry.noise)
        rows = []
        for controller in dict.fromkeys(r_.controller for r_ in rep.robustness[scenario].records):
            for plant in rep.paper.plants:
                row = [controller, rep.paper.label(plant)]
                for kind in ("noise", "disturbance"):
                    for lv in levels:
                        record = values.get((kind, lv), {}).get((controller, plant))
                        if record is None:
                            row.append("not run")
                        elif record.error:
                            row.append("failed")
                        elif record.diverged:
                            row.append("diverged")
                        elif entry.combine:
                            row.append(cell(headline(rep, record, scenario)))
                        else:
                            row.append(" / ".join(cell(headline(rep, record, scenario, loop)) for loop in loops))
                if any(c != "not run" for c in row[2:]):
                    rows.append(row)
        lines += [f"### {scenario}" + ("" if entry.combine else f" ({' / '.join(loops)})"), "",
                  table(header, rows), ""]
    lines += [_image(figures["robustness"], "robustness"), ""]
    return lines


def section_why(rep: Reproduction, number: int) -> list[str]:
    """The linear analysis of every analysed scenario's loops, and what it explains."""
    variants = rep.paper.variants
    header = ["scenario", "controller", *(rep.paper.variant_label(v) for v in variants)]
    rows = []
    for scenario in rep.paper.studies.analysis.scenarios:
        loops = next((list(e["laws"]) for e in rep.analysis.get((scenario, variants[0]), {}).values()), [])
        for loop in loops:
            for controller in rep.analysis.get((scenario, variants[0]), {}):
                cells = [loop_radius(rep, scenario, v, controller, loop) for v in variants]
                if any(c is not None for c in cells):
                    rows.append([f"{scenario} {loop}", controller, *("n/a" if c is None else f"{c:.4g}" for c in cells)])
    baseline = rep.paper.studies.analysis.baseline
    base_parts = []
    for scenario in rep.paper.studies.analysis.scenarios if baseline else []:
        phrase = radius_phrase(rep, scenario, baseline) if any(
            baseline in rep.analysis.get((scenario, v), {}) for v in variants) else None
        if phrase:
            base_parts.append(f"`{scenario}`: {phrase}")
    lines = [
        f"## {number}. Why the verdicts come out as they do",
        "",
        "The linear analysis of every loop (`ecpid analyze`, `ecpid/analysis/`): each plant over "
        "one control period linearised by finite differences of the simulation's own map at a "
        "trimmed operating point (the scenario's initial state and each setpoint segment's target), "
        "each controller as a discrete linear system (the PIDs exactly, without their limits; the "
        "reference law by its slope at zero error; Algorithm 1 is not LTI and is described by its "
        "gains along the run), closed. A spectral radius (largest closed-loop pole magnitude per "
        "control period) below 1 is a stable loop. Validated against the twin's Euler maps written "
        "out, MuJoCo's substep map, python-control's ZOH discretisation, and simulation at small "
        "amplitude for every shipped scenario (`tests/analysis/`). Each claim's own analysis, with "
        "margins, is under the claim (Claims, \"Why\").",
        "",
        "Spectral radius of each loop alone, at the worst operating point (the setpoint segment "
        "targets where the loops work, or the initial state):",
        "",
        table(header, rows),
        "",
        *(sentence + "\n" for sentence in summary_sentences(rep)),
    ]
    if base_parts:
        lines += [f"`{baseline}` on the same scenarios, for comparison: " + "; ".join(base_parts) + ".", ""]
    return lines


def period_cell(rep: Reproduction, scenario: str, variant: str, period: float, controller: str) -> str:
    """``radius / worse loop's overshoot`` of one controller at one control period."""
    radius = rep.period_radius.get((scenario, variant, period, controller))
    record = next((r for r in rep.periods[scenario].records if r.plant == variant and r.controller == controller
                   and abs(float(r.values["physics.control_period"]) - period) < 1e-12), None)
    if record is None:
        sim = "not run"
    elif record.error:
        sim = "failed"
    elif record.diverged:
        sim = "diverged"
    else:
        values = [record.get(loop, "overshoot_pct") for loop in record.metrics]
        ok = values and all(v is not None and v == v for v in values)
        sim = cell(max(max(values), 0.0) if max(values) > 1e-9 else 0.0, "%") if ok else "n/a"
    return (f"{radius:.4g}" if radius is not None else "not LTI") + f" / {sim}"


def section_periods(rep: Reproduction, figures: dict[str, str], number: int) -> list[str]:
    lines = [
        f"## {number}. Control-period study",
        "",
        "Each scenario over control periods (`--set physics.control_period=...`, gains unchanged), "
        f"on {', '.join(rep.paper.variant_label(v) for v in rep.paper.variants)}. A period must be a multiple "
        "of the physics timestep. Cells: spectral radius of all loops closed (the worst operating "
        "point; above 1: unstable) / simulated overshoot of the worse loop. The reference law's "
        "slope `Kp0 + Ki0 dt/tau + Kd0 tau/dt` changes with the period, so its stability does too.",
        "",
    ]
    for scenario, periods in rep.paper.periods.items():
        variants = list(dict.fromkeys(r.plant for r in rep.periods[scenario].records))
        rows = []
        for controller in dict.fromkeys(r.controller for r in rep.periods[scenario].records):
            for variant in variants:
                rows.append([controller, rep.paper.variant_label(variant),
                             *(period_cell(rep, scenario, variant, p, controller) for p in periods)])
        lines += [f"### {scenario}", "", table(["controller", "plant", *(f"dt {p:g} s" for p in periods)], rows), ""]
    if "periods" in figures:
        lines += [_image(figures["periods"], "control-period study"), ""]
    return lines


def findings(rep: Reproduction) -> list[str]:
    """Counts that frame the verdicts: how often each controller a claim is about
    diverged at the scenarios' seeds and over the seeds."""
    lines = []
    for controller in dict.fromkeys(t.controller for t in rep.paper.claims.targets):
        mine = [r for (s, p, c), r in rep.records.items() if c == controller and p in rep.paper.plants]
        diverged = [r for r in mine if r.diverged]
        text = f"- `{controller}` diverged in {len(diverged)} of {len(mine)} scenario runs at their seed"
        if diverged:
            times = [r.diverged_at for r in diverged]
            text += f" (after {min(times):.3g} to {max(times):.3g} s)"
        seeds = [r for sweep in rep.seeds.values() for r in sweep.records
                 if r.controller == controller and r.error is None]
        if seeds:
            per_plant = []
            for plant in rep.paper.plants:
                runs = [r for r in seeds if r.plant == plant]
                per_plant.append(f"{sum(r.diverged for r in runs)} of {len(runs)} on {rep.paper.label(plant)}")
            text += "; over the seeds: " + ", ".join(per_plant)
        lines.append(text + ".")
    return lines


def render(rep: Reproduction, figures: dict[str, str], claim_figures: dict[str, str]) -> str:
    """The markdown of the report."""
    s, audit, studies = rep.settings, rep.audit, rep.paper.studies
    sweeps = [*rep.sensitivity.values(), *rep.robustness.values(), *rep.periods.values()]
    computed = audit.computed + sum(w.computed for w in sweeps)
    cached = audit.cached + sum(w.cached for w in sweeps)
    claims = rep.paper.claims
    plants = "; ".join(f"{claims.labels[p]} (" + ", ".join(f"`{k} = {v!r}`" for k, v in claims.overrides(p).items())
                       + ")" for p in claims.file.plants)
    number = 0

    def n() -> int:
        nonlocal number
        number += 1
        return number

    body: list[str] = []
    shown: set[str] = set()
    if studies.table2 is not None:
        body += section_table2(rep, figures, n())
        shown |= {studies.table2.scenario, *studies.table2.also}
    if studies.rms is not None:
        body += section_rms(rep, figures, n())
        shown |= set(studies.rms.scenarios)
    body += section_figures(rep, figures, n(), shown) if any(
        f.scenario not in shown for f in studies.figures.values()) else []
    if studies.seeds is not None:
        body += section_seeds(rep, figures, n())
    if studies.sensitivity is not None:
        body += section_sensitivity(rep, figures, n())
    if studies.robustness is not None:
        body += section_robustness(rep, figures, n())
    claims_number = n()
    body += [f"## {claims_number}. Claims: evidence over the seeds", "", RULES_TEXT, "",
             *claim_sections(audit, claim_figures, level=3)]
    if studies.analysis is not None:
        body += section_why(rep, n())
    if rep.periods:
        body += section_periods(rep, figures, n())
    lines = [
        f"# Reproduction report: {claims.name}",
        "",
        f"Produced by `{s.command()}` (ecpid {__version__}, MuJoCo {mujoco_version()}) in "
        f"{rep.wall_time_s:.0f} s{' (quick: reduced seeds, grids and levels)' if s.quick else ''}; of its "
        f"sweep runs {computed} were computed and {cached} found stored. Every number and figure below "
        "comes from that command and the claims file "
        f"(`{_shown_path(claims.source)}`); run it again to regenerate them (stored runs under `sweeps/` "
        "are reused).",
        "",
        f"{claims.file.description}. Seeds 0-{claims.seeds - 1} of every claim's scenario, alpha = "
        f"{claims.file.alpha:g}. Plants: {plants}. Controllers: " + ", ".join(f"`{c}`" for c in rep.controllers)
        + " (see `scenarios/_controllers.toml` and the scenarios).",
        "",
        "## Verdicts",
        "",
        verdict_table(audit),
        "",
        *findings(rep),
        "",
        f"Each claim's evidence over the seeds, its per-seed figure and why: section {claims_number}; "
        "the verdicts as data: `verdicts.json`, every per-seed value judged: `values.json`.",
        "",
        *body,
        "## Regenerate",
        "",
        f"    {s.command()}",
        "",
        f"Seeds: {claims.seeds}" + (f"; tau grid {list(rep.paper.tau)}; rho0 scales {list(rep.paper.rho0_scales)}"
                                     if studies.sensitivity else "")
        + (f"; noise/disturbance levels {list(rep.paper.levels)}" if studies.robustness else "")
        + ". Sweep tables: `sweeps/*/results.parquet`.",
        "",
    ]
    return "\n".join(lines)


def _shown_path(path: Path) -> str:
    """The claims file as the report names it: relative to the working folder if inside it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def write_report(rep: Reproduction, folder: str | Path | None = None) -> Path:
    """Write ``report.md``, ``verdicts.json``, ``values.json`` and the figures into
    ``folder`` (default: the settings' out)."""
    folder = Path(folder if folder is not None else rep.settings.out)
    folder.mkdir(parents=True, exist_ok=True)
    rep.audit.files.update(write_data(rep.audit, folder))
    figures = make_figures(rep, folder)
    claim_figures = figures_of(rep.audit, folder)
    path = folder / "report.md"
    write_atomic(path, render(rep, figures, claim_figures))
    rep.audit.files["report"] = path
    return path
