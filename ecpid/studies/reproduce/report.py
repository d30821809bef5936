"""The reproduction report: ``report.md`` from the evidence, with its figures.

Every number in the markdown goes through :func:`~ecpid.studies.reproduce.evidence.cell`:
a value that does not exist is written as what it means ("diverged", "not settled",
"not reached"), never as NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecpid.analysis.segments import segment_bounds
from ecpid.files import write_atomic
from ecpid.resources import __version__, mujoco_version
from ecpid.studies.reproduce.claims import CLAIMS, PAPER_PAN_TILT_RMS, PAPER_TABLE2
from ecpid.studies.reproduce.evidence import (MISSING, STEP_KEYS, TABLE_SEGMENT, Record, Reproduction, cell,
                                              describe_divergence, grid_cell, headline, pan_tilt_rms,
                                              robustness_values, sensitivity_values)
from ecpid.studies.reproduce.figures import MAIN_FIGURE, make_figures
from ecpid.studies.reproduce.settings import (CAR_STEP_SCENARIO, PAN_TILT_DISTURBED, PAN_TILT_SCENARIO,
                                              PLANT_LABELS, PLANT_PHRASES, SENSITIVITY_SCENARIO,
                                              TABLE_SCENARIO)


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


def table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c).replace("|", "/") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _image(name: str, alt: str) -> str:
    return f"![{alt}]({name})"


def table2_rows(rep: Reproduction, scenario: str, with_paper: bool) -> list[list[str]]:
    rows = []
    if with_paper:
        for label, loops in PAPER_TABLE2.items():
            rows.append(["paper", label,
                         *(f"{loops[loop][m]:g}" + (" %" if m == "overshoot_pct" else "")
                           for m in STEP_KEYS for loop in ("yaw", "speed"))])
    for plant in rep.available:
        for controller in rep.controllers:
            record = rep.record(scenario, plant, controller)
            if record is None:
                continue
            rows.append([PLANT_LABELS[plant], controller,
                         *(metric_cell(record, loop, m) for m in STEP_KEYS for loop in ("yaw", "speed"))])
    return rows


TABLE2_HEADER = ["source", "controller", "rise yaw (s)", "rise speed (s)",
                 "settling yaw (s)", "settling speed (s)", "overshoot yaw",
                 "overshoot speed"]


def divergence_notes(rep: Reproduction, scenarios) -> list[str]:
    notes = []
    for scenario in scenarios:
        for plant in rep.available:
            for controller in rep.controllers:
                record = rep.record(scenario, plant, controller)
                if record is not None and record.diverged:
                    notes.append(f"- {controller}, {PLANT_LABELS[plant]}, {scenario}: "
                                 f"{describe_divergence(record)}")
    return notes


def section_table2(rep: Reproduction, figures: dict[str, str]) -> list[str]:
    segments = []
    for plant in rep.available:
        result = rep.runs[TABLE_SCENARIO, plant]
        run = next(r for r in result.runs.values() if not r.diverged) if any(
            not r.diverged for r in result.runs.values()) else None
        if run is not None:
            for loop in ("speed", "yaw"):
                seg = run.segments[loop][TABLE_SEGMENT]
                segments.append((plant, loop, seg))
    described = sorted({(loop, f"{seg['start']:g}-{seg['end']:g} s") for _, loop, seg in segments})
    lines = [
        "## 1. Table 2: car step response (ackermann_paper)",
        "",
        "The paper's Table 2 next to the same metrics from the ideal twin (the authors' "
        "equations: kinematic bicycle and `m dv/dt = F - b v^2`, one Euler step per 0.1 s "
        "control period) and from the MuJoCo car, same gains, rho0, tau, limits and targets "
        "(`scenarios/ackermann_paper.toml`).",
        "",
        "Definitions (`ecpid/analysis/metrics.py`): rise time = 10 % to 90 % of the step; settling "
        "time = time from the segment's start after which the response stays within 2 % of the "
        "step around the target; overshoot = peak beyond the target as % of the step. All are "
        "measured on the **first setpoint segment of each loop**: the speed step 0 -> 42 m/s at "
        "t = 0 (the whole 100 s run) and the yaw step 0 -> 30 deg over the first sixth of the "
        "run (0-16.7 s). It is the only segment every controller starts from the same state; "
        "the same segment is used for every column. Units of the paper's values are not stated "
        "(seconds assumed); the paper's \"steering\" columns are the heading loop, `yaw` in the "
        "scenarios and here. \"not settled\": still outside the 2 % band at the segment's end; "
        "\"not reached\": never reached 90 % of the step; \"diverged\": the run stopped "
        "(controller output or state not finite), so it has no metrics.",
        "",
    ]
    if described:
        lines += ["Segments measured: " + "; ".join(f"{loop} {span}" for loop, span in described), ""]
    lines += [table(TABLE2_HEADER, table2_rows(rep, TABLE_SCENARIO, True)), ""]
    notes = divergence_notes(rep, [TABLE_SCENARIO])
    if notes:
        lines += ["Diverged runs:", "", *notes, ""]
    lines += [_image(figures["car_steps"], "car step responses"), ""]
    if "car_path" in figures:
        lines += [_image(figures["car_path"], "car paths"), "",
                  "The car's path (rear-axle centre, from the simulation state) shows whether "
                  "the car followed the yaw targets or spun.", ""]
    lines += [
        "### 1b. The same metrics on ackermann_step",
        "",
        "Speed step 10 -> 15 m/s at 1 s and yaw step 0 -> 5 deg at 15 s, at a speed where "
        "the MuJoCo car's tyres can follow (`scenarios/ackermann_step.toml`); same definitions, "
        "each loop's one step.",
        "",
        table(TABLE2_HEADER, table2_rows(rep, CAR_STEP_SCENARIO, False)),
        "",
        _image(figures["car_step_small"], "car small steps"),
        "",
    ]
    return lines


def section_pan_tilt(rep: Reproduction, figures: dict[str, str]) -> list[str]:
    header = ["source", "controller", "pan", "tilt", "both axes", "pan (disturbed)",
              "tilt (disturbed)", "both axes (disturbed)"]
    rows = [["paper (reported)", "Classical PID", "", "", "", "", "", f"{PAPER_PAN_TILT_RMS['Classical PID']:g}"],
            ["paper (reported)", "EC-PIDUNN", "", "", "", "", "", f"{PAPER_PAN_TILT_RMS['EC-PIDUNN']:g}"]]
    for plant in rep.available:
        for controller in rep.controllers:
            cells = []
            for scenario in (PAN_TILT_SCENARIO, PAN_TILT_DISTURBED):
                record = rep.record(scenario, plant, controller)
                if record is None:
                    cells += ["not run"] * 3
                elif record.diverged:
                    cells += ["diverged"] * 3
                else:
                    cells += [cell(record.get("pan", "rms_error")), cell(record.get("tilt", "rms_error")),
                              cell(pan_tilt_rms(record))]
            if any(c != "not run" for c in cells):
                rows.append([PLANT_LABELS[plant], controller, *cells])
    lines = [
        "## 2. Pan-tilt RMS tracking error (rad)",
        "",
        "RMS of the tracking error over the whole 6.28 s run (`pan_tilt_paper`, and "
        "`pan_tilt_disturbed` with the authors' torques 0.1 sin 2t on pan and 0.05 cos 3t on "
        "tilt). The authors report one figure per controller, with disturbance, without saying "
        "whether it is one axis or both; \"both axes\" is the RMS of the pointing error "
        "vector, `sqrt(pan^2 + tilt^2)` (`ecpid.analysis.metrics.combined_rms`), the combination that "
        "comes near the authors' PID figure.",
        "",
        table(header, rows),
        "",
    ]
    notes = divergence_notes(rep, [PAN_TILT_SCENARIO, PAN_TILT_DISTURBED])
    if notes:
        lines += ["Diverged runs:", "", *notes, ""]
    lines += [_image(figures["pan_tilt_tracking"], "pan-tilt tracking"), "",
              _image(figures["pan_tilt_error"], "pan-tilt tracking error with disturbance"), ""]
    return lines


def section_seeds(rep: Reproduction, figures: dict[str, str]) -> list[str]:
    lines = [
        "## 3. Seed robustness of the untrained EC-PIDUNN modes",
        "",
        f"{rep.settings.seeds} seeds (0-{rep.settings.seeds - 1}); the scenario seed draws the "
        "untrained networks' weights (`ecpid sweep --seeds`). Median and 5-95 % range "
        "(`numpy.percentile`) over the seeds where the metric exists (n); step metrics on the "
        "first step of each loop as in section 1 (n/a: a tracking scenario has no step); "
        "\"none\": no seed gave a value (every run diverged, or never settled). Diverged: "
        "seeds whose run stopped.",
        "",
    ]
    header = ["scenario", "controller", "plant", "loop", "overshoot (%)", "settling (s)", "RMS error",
              "diverged"]
    rows = []
    for scenario in rep.seeds:
        loaded = rep.runs[scenario, rep.available[0]].scenario
        for plant in rep.available:
            loops = list(rep.runs[scenario, plant].scenario.loops)
            stats = rep.seeds[scenario].summary(plant, loops)  # Table 2 segments' step metrics
            for controller, entry in stats.items():
                fraction = entry["diverged_fraction"]
                div = "failed" if fraction is None else f"{entry['diverged']}/{entry['runs'] - entry['failed']}"
                for loop, metrics in entry["loops"].items():
                    tracking = segment_bounds(loaded, loop) is None  # no step: no step metrics
                    rows.append([scenario, controller, PLANT_LABELS[plant], loop,
                                 "n/a" if tracking else spread_cell(metrics["overshoot_pct"], ""),
                                 "n/a" if tracking else spread_cell(metrics["settling_time"], ""),
                                 spread_cell(metrics["rms_error"], ""), div])
    lines += [table(header, rows), ""]
    lines += [_image(figures[f"seeds_{s}"], f"seed robustness {s}") + "\n" for s in rep.seeds]
    return lines


def section_sensitivity(rep: Reproduction, figures: dict[str, str]) -> list[str]:
    lines = [
        f"## 4. Sensitivity to tau and rho0 ({SENSITIVITY_SCENARIO})",
        "",
        f"Grid: tau in {{{', '.join(f'{t:g}' for t in rep.settings.tau_values)}}} x rho0 = scale "
        f"x the authors' [0.1, 0.3, 0.4], scale in "
        f"{{{', '.join(f'{s:g}' for s in rep.settings.rho0_scales)}}} "
        "(`--set controllers.<name>.tau=...`, `controllers.<name>.rho0=[...]`), scenario seed. "
        "Scenario: `pan_tilt_step`, because its plant is the one the authors' gains and period "
        "were set for (a torque-driven inertia with damping, the same on both plants), steps "
        "are the response where settling and overshoot are defined, and a run takes a fraction "
        "of a second; the car's steps are limited by tyre grip under MuJoCo, which would mask "
        "the controller's own sensitivity. Each cell: the worse of the two axes, "
        "settling time / overshoot.",
        "",
    ]
    for controller in rep.sensitivity:
        scales = rep.settings.rho0_scales
        header = ["plant", "tau", *(f"rho0 x{s:g}" for s in scales)]
        rows = []
        for plant in rep.available:
            settle = sensitivity_values(rep, controller, plant, "settling_time")
            over = sensitivity_values(rep, controller, plant, "overshoot_pct")
            for i, tau in enumerate(rep.settings.tau_values):
                row = [PLANT_LABELS[plant], f"{tau:g}"]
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


def section_robustness(rep: Reproduction, figures: dict[str, str]) -> list[str]:
    levels = rep.settings.levels
    lines = [
        "## 5. Sensor noise and disturbances",
        "",
        "Sensor noise: zero-mean Gaussian noise added to the measurement the controller sees "
        "(the metrics use the true signal); level 1 is 1e-3 rad on pan and tilt "
        "(`pan_tilt_paper`), 0.1 m/s on speed and 2e-3 rad on yaw (`ackermann_step`). "
        "Disturbance: the authors' disturbances (those of `pan_tilt_disturbed` and "
        "`ackermann_paper_disturbed`) scaled by the level. Level 0 is the undisturbed scenario. "
        "Scenario seed (one noise realisation). Cells: RMS error over both axes (rad) for the "
        "pan-tilt; speed RMS (m/s) / yaw RMS (rad) for the car.",
        "",
    ]
    for scenario in rep.robustness:
        values = robustness_values(rep, scenario)
        header = ["controller", "plant", *(f"noise x{lv:g}" for lv in levels),
                  *(f"disturbance x{lv:g}" for lv in levels)]
        rows = []
        for controller in rep.controllers:
            for plant in rep.available:
                row = [controller, PLANT_LABELS[plant]]
                for kind in ("noise", "disturbance"):
                    for lv in levels:
                        record = values.get((kind, lv), {}).get((controller, plant))
                        if record is None:
                            row.append("not run")
                        elif record.error:
                            row.append("failed")
                        elif record.diverged:
                            row.append("diverged")
                        elif scenario == PAN_TILT_SCENARIO:
                            row.append(cell(headline(record, scenario)))
                        else:
                            row.append(f"{cell(headline(record, scenario, 'speed'))} / "
                                       f"{cell(headline(record, scenario, 'yaw'))}")
                if any(c != "not run" for c in row[2:]):
                    rows.append(row)
        lines += [f"### {scenario}", "", table(header, rows), ""]
    lines += [_image(figures["robustness"], "robustness"), ""]
    return lines


def section_verdicts(rep: Reproduction) -> list[str]:
    lines = [
        "## 6. Verdicts",
        "",
        "Computed by `ecpid/studies/reproduce/claims.py` from the numbers above, per EC-PIDUNN controller and "
        "plant; \"holds\" needs the claim to hold on both plants, \"holds only on the ideal "
        "twin\" on the authors' equations but not under MuJoCo. A diverged run never meets a "
        "claim. Rules:",
        "",
        *(f"- **{c.key}** ({c.statement}): {c.rule}." for c in CLAIMS),
        "",
        table(["claim", "controller", "verdict", "ideal twin", "MuJoCo", "figure"],
              [[v.claim, v.controller, f"**{v.verdict}**", v.evidence.get("ideal", ""),
                v.evidence.get("mujoco", ""), v.figure] for v in rep.verdicts]),
        "",
    ]
    return lines


def findings(rep: Reproduction) -> list[str]:
    """Counts that frame the verdicts, computed from the runs: how often each EC-PIDUNN
    controller diverged in the direct runs and over the seeds."""
    lines = []
    for controller in rep.controllers:
        if rep.kind(controller) != "ecpidunn":
            continue
        mine = [r for (s, p, c), r in rep.records.items() if c == controller]
        diverged = [r for r in mine if r.diverged]
        text = f"- `{controller}` diverged in {len(diverged)} of {len(mine)} scenario runs"
        if diverged:
            times = [r.diverged_at for r in diverged]
            text += f" (after {min(times):.3g} to {max(times):.3g} s)"
        seeds = [r for sweep in rep.seeds.values() for r in sweep.records
                 if r.controller == controller and r.error is None]
        if seeds:
            per_plant = []
            for plant in rep.available:
                runs = [r for r in seeds if r.plant == plant]
                per_plant.append(f"{sum(r.diverged for r in runs)} of {len(runs)} "
                                 f"{PLANT_PHRASES[plant]}")
            text += "; over the seeds: " + ", ".join(per_plant)
        lines.append(text + ".")
    return lines


def _ideal_integrator(rep: Reproduction) -> str:
    result = rep.runs.get((TABLE_SCENARIO, "ideal"))
    return result.scenario.physics.integrator.replace("_", "-") if result is not None else "n/a"


def render(rep: Reproduction, figures: dict[str, str]) -> str:
    """The markdown of the report."""
    s = rep.settings
    sweeps = [*rep.seeds.values(), *rep.sensitivity.values(), *rep.robustness.values()]
    computed, cached = sum(w.computed for w in sweeps), sum(w.cached for w in sweeps)
    described = {"ideal": "the paper's plant equations, one Euler step per control period "
                          f"({_ideal_integrator(rep)} update order, `ecpid/plants/ideal.py`)",
                 "mujoco": "the MJCF rigid-body models under MuJoCo"}
    plants = "; ".join(f"{PLANT_LABELS[p]}: " + (described[p] if why is None else
                                                    f"not available ({why})")
                       for p, why in rep.plants.items())
    lines = [
        "# EC-PIDUNN reproduction report",
        "",
        f"Produced by `{s.command()}` (ecpid {__version__}, MuJoCo {mujoco_version()}) in "
        f"{rep.wall_time_s:.0f} s{' (quick: reduced seeds, grid and levels)' if s.quick else ''}; "
        f"of its sweep runs {computed} were computed and {cached} found stored. "
        "Every number and figure below comes from that command; run it again to regenerate "
        "them (stored sweep runs under `sweeps/` are reused).",
        "",
        f"Plants: {plants}. Controllers: "
        + ", ".join(f"`{c}`" for c in rep.controllers)
        + " (`pid`: the authors' textbook PID; `pid_aw`: PID with anti-windup and filtered "
          "derivative; `ecpidunn`: Algorithm 1 as the paper writes it; `ecpidunn_ref`: the law "
          "the authors' public code computes"
        + ("; `*_tuned`: tuned by `ecpid tune` per scenario, where a scenario has them, "
           "see `scenarios/tuned/`" if any(c.endswith("_tuned") for c in rep.controllers) else "")
        + ").",
        "",
        "## Summary",
        "",
        table(["claim", "controller", "verdict"], [[v.statement, v.controller, f"**{v.verdict}**"]
                                                   for v in rep.verdicts]),
        "",
        *findings(rep),
        "",
        f"Main figure: `{MAIN_FIGURE}` (section 1). Verdict rules and evidence: section 6.",
        "",
        *section_table2(rep, figures),
        *section_pan_tilt(rep, figures),
        *section_seeds(rep, figures),
        *section_sensitivity(rep, figures),
        *section_robustness(rep, figures),
        *section_verdicts(rep),
        "## Regenerate",
        "",
        f"    {s.command()}",
        "",
        f"Seeds: {s.seeds}; tau grid {list(s.tau_values)}; rho0 scales {list(s.rho0_scales)}; "
        f"noise/disturbance levels {list(s.levels)}. Sweep tables: `sweeps/*/results.parquet`.",
        "",
    ]
    return "\n".join(lines)


def write_report(rep: Reproduction, folder: str | Path | None = None) -> Path:
    """Write ``report.md`` and its figures into ``folder`` (default: the settings' out)."""
    folder = Path(folder if folder is not None else rep.settings.out)
    folder.mkdir(parents=True, exist_ok=True)
    figures = make_figures(rep, folder)
    path = folder / "report.md"
    write_atomic(path, render(rep, figures))
    return path
