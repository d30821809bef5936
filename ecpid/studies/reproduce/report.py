"""The reproduction report: ``report.md`` from the evidence, with its figures.

Every number in the markdown goes through :func:`~ecpid.studies.reproduce.evidence.cell`:
a value that does not exist is written as what it means ("diverged", "not settled",
"not reached"), never as NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ecpid.experiment.metrics import segment_bounds
from ecpid.files import write_atomic
from ecpid.resources import __version__, mujoco_version
from ecpid.studies.reproduce.claims import CLAIMS, PAPER_PAN_TILT_RMS, PAPER_TABLE2
from ecpid.studies.reproduce.evidence import (MISSING, STEP_KEYS, TABLE_SEGMENT, Record, Reproduction, cell,
                                              describe_divergence, grid_cell, headline, pan_tilt_rms,
                                              robustness_values, sensitivity_values)
from ecpid.studies.reproduce.figures import MAIN_FIGURE, make_figures
from ecpid.studies.reproduce.settings import (CAR_SCENARIOS, CAR_STEP_SCENARIO, PAN_TILT_DISTURBED,
                                              PAN_TILT_SCENARIO, PERIOD_SCENARIOS, PLANT_LABELS, PLANT_PHRASES,
                                              SENSITIVITY_SCENARIO, TABLE_SCENARIO, TYRE_VARIANT,
                                              VARIANT_LABELS)
from ecpid.studies.reproduce.why import CLAIM_SCENARIOS, loop_radius, mechanism, radius_phrase, summary_sentences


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
    for plant in rep.available + (rep.variants if scenario in CAR_SCENARIOS else []):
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
        for plant in rep.available + (rep.variants if scenario in CAR_SCENARIOS else []):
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


def _pan_tilt_cells(records: list[Record | None]) -> list[str]:
    """pan, tilt and both-axes RMS of each record, or why there is none."""
    cells = []
    for record in records:
        if record is None:
            cells += ["not run"] * 3
        elif record.diverged:
            cells += ["diverged"] * 3
        else:
            cells += [cell(record.get("pan", "rms_error")), cell(record.get("tilt", "rms_error")),
                      cell(pan_tilt_rms(record))]
    return cells


def section_pan_tilt(rep: Reproduction, figures: dict[str, str]) -> list[str]:
    header = ["source", "controller", "pan", "tilt", "both axes", "pan (disturbed)",
              "tilt (disturbed)", "both axes (disturbed)"]
    rows = [["paper (reported)", "Classical PID", "", "", "", "", "", f"{PAPER_PAN_TILT_RMS['Classical PID']:g}"],
            ["paper (reported)", "EC-PIDUNN", "", "", "", "", "", f"{PAPER_PAN_TILT_RMS['EC-PIDUNN']:g}"]]
    for plant in rep.available:
        for controller in rep.controllers:
            cells = _pan_tilt_cells([rep.record(s, plant, controller) for s in (PAN_TILT_SCENARIO, PAN_TILT_DISTURBED)])
            if any(c != "not run" for c in cells):
                rows.append([PLANT_LABELS[plant], controller, *cells])
    for controller in rep.controllers:
        cells = _pan_tilt_cells([rep.after_step.get((s, controller)) for s in (PAN_TILT_SCENARIO, PAN_TILT_DISTURBED)])
        if any(c != "not run" for c in cells):
            rows.append(["ideal twin, after-step error (the authors' sampling)", controller, *cells])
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
        "The error is sampled two ways. ecpid's default (`[metrics] error_sampling = \"control\"`) "
        "is the error the controller reads, `setpoint(t_k) - angle(t_k)`. The authors' notebook "
        "stores `setpoint(t_k) - angle(t_{k+1})`, the error after the plant step against the "
        "previous setpoint (`error_sampling = \"after_step\"`, rows \"after-step error\"). "
        "The same run gives both; on the twin the after-step rows are the authors' figures, "
        "so the gap between the twin's default rows and the paper is a definition, not a "
        "difference of equations.",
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
        for plant in rep.available + (rep.variants if scenario in CAR_SCENARIOS else []):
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


def _analysis_radius(rep: Reproduction, scenario: str, variant: str, controller: str, loop: str) -> str:
    radius = loop_radius(rep, scenario, variant, controller, loop)
    return "n/a" if radius is None else f"{radius:.4g}"


def section_why(rep: Reproduction) -> list[str]:
    """For each verdict, the mechanism with the linear analysis's numbers."""
    variants = [v for v in VARIANT_LABELS if any(k[1] == v for k in rep.analysis)]
    header = ["scenario", "controller", *(VARIANT_LABELS[v] for v in variants)]
    rows = []
    for scenario, loop in ((PAN_TILT_SCENARIO, "pan"), (PAN_TILT_SCENARIO, "tilt"), (TABLE_SCENARIO, "yaw"),
                           (TABLE_SCENARIO, "speed"), (CAR_STEP_SCENARIO, "yaw"), (CAR_STEP_SCENARIO, "speed")):
        for controller in rep.controllers:
            cells = [_analysis_radius(rep, scenario, v, controller, loop) for v in variants]
            if any(c != "n/a" for c in cells):
                rows.append([f"{scenario} {loop}", controller, *cells])
    lines = [
        "## 7. Why the verdicts come out as they do",
        "",
        "The linear analysis of every loop (`ecpid analyze`, `ecpid/analysis/`): each plant over "
        "one control period linearised by finite differences of the simulation's own map at a "
        "trimmed operating point (the scenario's initial state and each setpoint segment's "
        "target), each controller as a discrete linear system (the PIDs exactly, without their "
        "limits; the reference law by its slope at zero error; Algorithm 1 is not LTI and is "
        "described by its gains along the run), closed. A spectral radius (largest closed-loop "
        "pole magnitude per control period) below 1 is a stable loop. Validated against the "
        "twin's Euler maps written out, MuJoCo's substep map, python-control's ZOH "
        "discretisation, and simulation at small amplitude for every shipped scenario "
        "(`tests/analysis/`).",
        "",
        "Spectral radius of each loop alone (the car's at the worst setpoint segment target, "
        "where the loops work; the pan-tilt's at the initial state):",
        "",
        table(header, rows),
        "",
        *(sentence + "\n" for sentence in summary_sentences(rep)),
        table(["claim", "controller", "verdict", "mechanism"],
              [[v.claim, v.controller, f"**{v.verdict}**", mechanism(rep, v)] for v in rep.verdicts]),
        "",
        "The classical PID on the same scenarios, for comparison: "
        + "; ".join(f"`{s}`: {radius_phrase(rep, s, 'pid') or 'not analysed'}"
                    for s in dict.fromkeys(x for xs in CLAIM_SCENARIOS.values() for x in xs)) + ".",
        "",
    ]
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


def section_periods(rep: Reproduction, figures: dict[str, str]) -> list[str]:
    lines = [
        "## 8. Control-period study",
        "",
        "Each step scenario over control periods (`--set physics.control_period=...`, gains "
        "unchanged), on the twin in both Euler orders and under MuJoCo. The car's periods start "
        "at its MuJoCo timestep, 2 ms (a period must be a multiple of it). Cells: spectral radius "
        "of all loops closed (the worst operating point; above 1: unstable) / simulated overshoot "
        "of the worse loop. The reference law's slope `Kp0 + Ki0 dt/tau + Kd0 tau/dt` changes "
        "with the period, so its stability does too.",
        "",
    ]
    for scenario in PERIOD_SCENARIOS:
        if scenario not in rep.periods:
            continue
        periods = list(rep.settings.periods[scenario])
        variants = list(dict.fromkeys(r.plant for r in rep.periods[scenario].records))
        rows = []
        for controller in dict.fromkeys(r.controller for r in rep.periods[scenario].records):
            for variant in variants:
                rows.append([controller, VARIANT_LABELS[variant],
                             *(period_cell(rep, scenario, variant, p, controller) for p in periods)])
        lines += [f"### {scenario}", "", table(["controller", "plant", *(f"dt {p:g} s" for p in periods)], rows), ""]
    if "periods" in figures:
        lines += [_image(figures["periods"], "control-period study"), ""]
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
    if rep.variants:
        lines += [
            "### Does a car verdict depend on the tyre model?",
            "",
            "MuJoCo's car runs the Magic Formula tyres on a sprung suspension (the default, "
            "validated against CommonRoad's multi-body model: README, Validation). Each claim "
            "decided on car runs is decided again with MuJoCo's contact friction on the rigid "
            f"car (`model_params.tyre_model = \"contact\"`) in MuJoCo's place: "
            f"{', '.join(f'`{c}`' for c in CAR_SCENARIOS)} and their seed sweeps.",
            "",
            table(["claim", "controller", "verdict (Magic Formula)", "depends on the tyre model",
                   "MuJoCo, contact tyres"],
                  [[v.claim, v.controller, f"**{v.verdict}**", v.tyre_dependence,
                    v.evidence.get(TYRE_VARIANT, "")] for v in rep.verdicts if v.tyre_variant is not None]),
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
        mine = [r for (s, p, c), r in rep.records.items() if c == controller and p in rep.available]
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
                 "mujoco": "the MJCF rigid-body models under MuJoCo (the car on its Magic Formula "
                           "tyres and suspension"
                           + ("; the car's claims decided again with contact tyres, section 6)"
                              if rep.variants else ")")}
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
        table(["claim", "controller", "verdict", "depends on the car's tyre model"],
              [[v.statement, v.controller, f"**{v.verdict}**", v.tyre_dependence] for v in rep.verdicts]),
        "",
        *findings(rep),
        "",
        f"Main figure: `{MAIN_FIGURE}` (section 1). Verdict rules and evidence: section 6; why they "
        "come out so (the linear analysis): section 7; control periods: section 8.",
        "",
        *section_table2(rep, figures),
        *section_pan_tilt(rep, figures),
        *section_seeds(rep, figures),
        *section_sensitivity(rep, figures),
        *section_robustness(rep, figures),
        *section_verdicts(rep),
        *section_why(rep),
        *section_periods(rep, figures),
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
