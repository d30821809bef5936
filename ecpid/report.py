"""The ``ecpid reproduce`` report: ``report.md`` and its PNG figures.

Figures are drawn with matplotlib's object API (``matplotlib.figure.Figure`` rendered by
Agg), so nothing needs a display and no global pyplot state is touched. Every number
in the markdown goes through :func:`cell`: a value that does not exist is written as
what it means ("diverged", "not settled", "not reached"), never as NaN.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ecpid import reproduce as rp

FIGURE_DPI = 110
#: The figure the README shows: step responses as in the paper's Figure 6(a).
MAIN_FIGURE = "car_steps.png"
_PLANT_STYLE = {"ideal": "-", "mujoco": "--"}
_MISSING = {"rise_time": "not reached", "settling_time": "not settled", "overshoot_pct": "n/a"}


# ----------------------------------------------------------------------- formatting


def cell(value, unit: str = "", missing: str = "n/a") -> str:
    """A number for a table: 3 significant digits and unit, or ``missing``."""
    return rp.fmt(value, unit, missing)


def metric_cell(record, loop: str, metric: str) -> str:
    """A step metric of a record: the value, "diverged", or what its absence means."""
    if record is None:
        return "not run"
    if record.error:
        return "failed"
    if record.diverged:
        return "diverged"
    unit = "%" if metric == "overshoot_pct" else ""  # times: the header gives seconds
    return cell(record.get(loop, metric), unit, _MISSING.get(metric, "n/a"))


def spread_cell(stats: dict, unit: str) -> str:
    """``median [p5, p95]`` of a :func:`ecpid.sweep.summarize` entry, with its count."""
    if not stats["n"]:
        return "none"
    return (f"{cell(stats['median'], unit)} [{cell(stats['p5'])}, {cell(stats['p95'])}]"
            f" (n={stats['n']})")


def table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c).replace("|", "/") for c in row) + " |" for row in rows]
    return "\n".join(lines)


# -------------------------------------------------------------------------- figures


def _figure(rows: int, cols: int, width: float = 6.0, height: float = 3.2):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * cols, height * rows), layout="constrained")
    axes = np.atleast_2d(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def _save(fig, folder: Path, name: str) -> str:
    fig.savefig(folder / name, dpi=FIGURE_DPI)
    return name


def _colors(rep) -> dict[str, str]:
    palette = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
               "#17becf", "#7f7f7f", "#bcbd22"]
    return {c: palette[i % len(palette)] for i, c in enumerate(rep.controllers)}


def _label(run) -> str:
    return run.name + (f" (diverged {run.diverged_at:.2g} s)" if run.diverged else "")


def _trace_limits(setpoint: np.ndarray, curves: list[np.ndarray]) -> tuple[float, float]:
    """y limits showing the setpoint, the curves' start and the bounded curves, clipped
    at 3 spans of the setpoint and start values either side, so a runaway trace does not
    flatten the rest."""
    starts = [float(c[0]) for c in curves if c.size and math.isfinite(c[0])]
    lo, hi = min([float(np.min(setpoint)), *starts]), max([float(np.max(setpoint)), *starts])
    span = max(hi - lo, 1e-3 * max(1.0, abs(hi)), 1e-6)
    data = [c[np.isfinite(c)] for c in curves]
    data = [d for d in data if d.size]
    if data:
        lo = max(min(lo, *(float(d.min()) for d in data)), lo - 3.0 * span)
        hi = min(max(hi, *(float(d.max()) for d in data)), hi + 3.0 * span)
    pad = 0.05 * (hi - lo)
    return lo - pad, hi + pad


def response_figure(rep, folder: Path, name: str, scenario: str, loops: list[tuple[str, str, float]],
                    title: str, error: bool = False) -> str:
    """Rows: ``(loop, y label, scale)``; columns: plants. Every controller overlaid on
    the setpoint (or, with ``error``, the tracking error)."""
    plants = rep.available
    fig, axes = _figure(len(loops), len(plants))
    colors = _colors(rep)
    for col, plant in enumerate(plants):
        result = rep.runs[scenario, plant]
        for row, (loop, ylabel, scale) in enumerate(loops):
            ax = axes[row, col]
            curves = []
            for run in result.runs.values():
                n = run.steps_done
                trace = run.trimmed(loop)
                y = (np.abs(trace.error) if error else trace.measured) * scale
                curves.append(y)
                ax.plot(run.time[:n], y, color=colors[run.name], lw=0.9, label=_label(run))
                if run.diverged and n:
                    ax.plot(run.time[n - 1], y[-1] if math.isfinite(y[-1]) else 0.0, "x",
                            color=colors[run.name], ms=8, mew=2)
            if not error:
                # The setpoint is the same for every controller (angle loops: up to whole
                # turns); take it from the longest run.
                longest = max(result.runs.values(), key=lambda r: r.steps_done)
                setpoint = longest.trimmed(loop).setpoint * scale
                ax.plot(longest.time[:longest.steps_done], setpoint, "k--", lw=1.0, label="setpoint")
                ax.set_ylim(*_trace_limits(setpoint, curves))
            else:  # |error| spans decades between controllers: log scale, bounded runs' range
                ax.set_yscale("log")
                bounded = [c[c > 0] for c, run in zip(curves, result.runs.values())
                           if not run.diverged and np.any(c > 0)]
                if bounded:
                    top = max(float(c.max()) for c in bounded)
                    ax.set_ylim(max(top * 1e-5, min(float(np.percentile(c, 5)) for c in bounded)), top * 2)
            ax.set_xlim(0.0, result.scenario.duration)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(f"{rp.PLANT_LABELS[plant]}: {scenario}")
            if row == len(loops) - 1:
                ax.set_xlabel("time (s)")
        axes[0, col].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _save(fig, folder, name)


def path_figure(rep, folder: Path) -> str | None:
    plants = [p for p in rep.available if any(k[0] == p for k in rep.paths)]
    if not plants:
        return None
    fig, axes = _figure(1, len(plants), 5.5, 5.0)
    colors = _colors(rep)
    for col, plant in enumerate(plants):
        ax = axes[0, col]
        for controller in rep.controllers:
            if (plant, controller) not in rep.paths:
                continue
            x, y = rep.paths[plant, controller]
            run = rep.runs[rp.TABLE_SCENARIO, plant].runs[controller]
            ax.plot(x, y, color=colors[controller], lw=1.3, label=_label(run))
            ax.plot(x[-1], y[-1], "o", color=colors[controller], ms=4)
        ax.plot(0.0, 0.0, "ks", ms=5, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
        ax.set_title(f"{rp.PLANT_LABELS[plant]}: car path, {rp.TABLE_SCENARIO}")
        ax.legend(fontsize=7)
    return _save(fig, folder, "car_path.png")


def seed_figure(rep, folder: Path, scenario: str) -> str:
    """Box plots over seeds: rows loops, columns overshoot / settling / RMS."""
    sweep = rep.seeds[scenario]
    loops = list(dict.fromkeys(loop for r in sweep.records for loop in r.metrics))
    if not loops:
        loops = list(rep.runs[scenario, rep.available[0]].scenario.loops)
    has_step = any("overshoot_pct" in r.metrics.get(loop, {}) for r in sweep.records for loop in loops)
    metrics = [("overshoot_pct", "overshoot (%)"), ("settling_time", "settling time (s)")] if has_step else []
    metrics.append(("rms_error", "RMS error"))
    fig, axes = _figure(len(loops), len(metrics), 4.6, 3.0)
    groups = [(c, p) for c in rp.UNTRAINED for p in rep.available]
    for row, loop in enumerate(loops):
        for col, (metric, label) in enumerate(metrics):
            ax = axes[row, col]
            data, names, empty = [], [], []
            for controller, plant in groups:
                mine = [r for r in sweep.records if r.controller == controller and r.plant == plant
                        and r.error is None]
                values = [r.get(loop, metric) for r in mine if not r.diverged]
                values = [v for v in values if rp.finite(v)]
                diverged = sum(r.diverged for r in mine)
                empty.append("all diverged" if mine and diverged == len(mine) else
                             _MISSING.get(metric, "no value") if mine else "not run")
                data.append(values if values else [np.nan])
                names.append(f"{controller}\n{rp.PLANT_LABELS[plant]}\n"
                             f"n={len(values)}" + (f", {diverged} div." if diverged else ""))
            ax.boxplot(data, whis=(5, 95), showfliers=True)
            ax.set_xticks(range(1, len(names) + 1), names, fontsize=7)
            ax.ticklabel_format(axis="y", useOffset=False)
            for i, (values, why) in enumerate(zip(data, empty), start=1):
                if not np.isfinite(values).any():
                    ax.text(i, 0.5, why, transform=ax.get_xaxis_transform(), ha="center",
                            fontsize=7, color="0.4")
            ax.set_ylabel(f"{loop} {label}")
            ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"Seed robustness over {rep.settings.seeds} seeds: {scenario} (whiskers 5-95 %)")
    return _save(fig, folder, f"seeds_{scenario}.png")


def sensitivity_values(rep, controller: str, plant: str, metric: str) -> np.ndarray:
    """Grid (tau rows, rho0-scale columns) of the worse loop's ``metric``; NaN where it
    does not exist; -inf marks a diverged run."""
    sweep = rep.sensitivity[controller]
    tau_key, rho_key = f"controllers.{controller}.tau", f"controllers.{controller}.rho0"
    taus = [float(t) for t in rep.settings.tau_values]
    base = _sensitivity_base(rep, controller)
    grid = np.full((len(taus), len(rep.settings.rho0_scales)), np.nan)
    for r in sweep.records:
        if r.plant != plant:
            continue
        i = _nearest(taus, float(r.values[tau_key]))
        j = _nearest(list(rep.settings.rho0_scales), float(r.values[rho_key][0]) / base)
        if r.diverged or r.error:
            grid[i, j] = -np.inf
            continue
        values = [r.get(loop, metric) for loop in r.metrics]
        grid[i, j] = max(values) if all(rp.finite(v) for v in values) else np.nan
    return grid


def _sensitivity_base(rep, controller: str) -> float:
    result = next(res for (s, _), res in rep.runs.items() if s == rp.SENSITIVITY_SCENARIO)
    return float(result.scenario.controllers[controller].options["rho0"][0])


def _nearest(options: list[float], value: float) -> int:
    return int(np.argmin([abs(o - value) for o in options]))


def _grid_text(value: float, unit: str, missing: str) -> str:
    if value == -np.inf:
        return "diverged"
    return cell(value, unit, missing)


def sensitivity_figure(rep, folder: Path, controller: str) -> str:
    plants = rep.available
    metrics = [("settling_time", "settling time (s)", "s", "not settled"),
               ("overshoot_pct", "overshoot (%)", "%", "n/a")]
    fig, axes = _figure(len(metrics), len(plants), 5.2, 4.2)
    taus, scales = rep.settings.tau_values, rep.settings.rho0_scales
    for col, plant in enumerate(plants):
        for row, (metric, label, unit, missing) in enumerate(metrics):
            ax = axes[row, col]
            grid = sensitivity_values(rep, controller, plant, metric)
            shown = np.where(np.isfinite(grid), grid, np.nan)
            cmap = _cmap()
            finite_values = shown[np.isfinite(shown)]
            image = ax.imshow(np.ma.masked_invalid(shown), cmap=cmap, origin="lower", aspect="auto",
                              vmin=float(finite_values.min()) if finite_values.size else 0.0,
                              vmax=float(finite_values.max()) if finite_values.size else 1.0)
            for i in range(len(taus)):
                for j in range(len(scales)):
                    ax.text(j, i, _grid_text(grid[i, j], unit, missing).replace(" ", "\n", 1),
                            ha="center", va="center", fontsize=7,
                            color="black" if not np.isfinite(grid[i, j]) else "white")
            ax.set_xticks(range(len(scales)), [f"{s:g}" for s in scales])
            ax.set_yticks(range(len(taus)), [f"{t:g}" for t in taus])
            ax.set_xlabel("rho0 scale (x authors' [0.1, 0.3, 0.4])")
            ax.set_ylabel("tau")
            ax.set_title(f"{rp.PLANT_LABELS[plant]}: {label}, worse axis")
            if finite_values.size:
                fig.colorbar(image, ax=ax, shrink=0.8)
    fig.suptitle(f"{controller} on {rp.SENSITIVITY_SCENARIO}: sensitivity to tau and rho0 "
                 "(grey: diverged or not settled)")
    return _save(fig, folder, f"sensitivity_{controller}.png")


def _cmap():
    import matplotlib

    return matplotlib.colormaps["viridis"].with_extremes(bad="0.85")


def robustness_values(rep, scenario: str) -> dict:
    """``{(kind, level): {(controller, plant): record}}`` of a robustness sweep."""
    sweep = rep.robustness[scenario]
    by_text = {}
    for kind, level, text in rp.robustness_levels(rep.settings, scenario):
        by_text.setdefault(text, []).append((kind, level))
    from ecpid.scenario import parse_override

    parsed = {repr(parse_override(f"v={text}")[1]): keys for text, keys in by_text.items()}
    out: dict = {}
    for r in sweep.records:
        for key in parsed[repr(r.values["disturbances"])]:
            out.setdefault(key, {})[r.controller, r.plant] = r
    return out


def headline(record, scenario: str, loop: str | None = None) -> float | None:
    """The robustness metric: pan-tilt RMS over both axes, a car loop's RMS."""
    if record is None or record.diverged or record.error:
        return None
    if scenario == rp.PAN_TILT_SCENARIO:
        return rp.pan_tilt_rms(record)
    return record.get(loop, "rms_error")


def robustness_figure(rep, folder: Path) -> str:
    rows = [(rp.PAN_TILT_SCENARIO, None, "pan-tilt RMS, both axes (rad)"),
            (rp.CAR_STEP_SCENARIO, "speed", "car speed RMS (m/s)"),
            (rp.CAR_STEP_SCENARIO, "yaw", "car heading RMS (rad)")]
    kinds = [("noise", "sensor noise level"), ("disturbance", "disturbance scale")]
    fig, axes = _figure(len(rows), len(kinds), 5.5, 3.2)
    colors = _colors(rep)
    levels = rep.settings.levels
    for row, (scenario, loop, label) in enumerate(rows):
        values = robustness_values(rep, scenario)
        for col, (kind, xlabel) in enumerate(kinds):
            ax = axes[row, col]
            for controller in rep.controllers:
                for plant in rep.available:
                    ys = [headline(values.get((kind, lv), {}).get((controller, plant)), scenario, loop)
                          for lv in levels]
                    ys = [y if rp.finite(y) else np.nan for y in ys]
                    if np.isfinite(ys).any():
                        ax.plot(range(len(levels)), ys, _PLANT_STYLE[plant], marker="o", ms=3,
                                color=colors[controller], label=f"{controller}, {rp.PLANT_LABELS[plant]}")
            ax.set_xticks(range(len(levels)), [f"{lv:g}" for lv in levels])
            ax.set_yscale("log")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.set_title(f"{kind}: {scenario}", fontsize=9)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("Robustness: levels of sensor noise and of the authors' disturbances "
                 "(diverged runs are not drawn)")
    return _save(fig, folder, "robustness.png")


def make_figures(rep, folder: Path) -> dict[str, str]:
    """Draw every figure into ``folder``; returns key -> file name."""
    deg = 180.0 / math.pi
    figures = {
        "car_steps": response_figure(
            rep, folder, MAIN_FIGURE, rp.TABLE_SCENARIO,
            [("speed", "speed (m/s)", 1.0), ("yaw", "heading (deg)", deg)],
            "Car step responses (as the paper's Figure 6a): speed 0 -> 42 m/s, six heading targets"),
        "car_step_small": response_figure(
            rep, folder, "car_step_small.png", rp.CAR_STEP_SCENARIO,
            [("speed", "speed (m/s)", 1.0), ("yaw", "heading (deg)", deg)],
            "Car steps the tyres can follow: speed 10 -> 15 m/s at 1 s, heading 0 -> 5 deg at 15 s"),
        "pan_tilt_tracking": response_figure(
            rep, folder, "pan_tilt_tracking.png", rp.PAN_TILT_SCENARIO,
            [("pan", "pan (rad)", 1.0), ("tilt", "tilt (rad)", 1.0)],
            "Pan-tilt tracking (as the paper's Figure 6b): target (2 sin t, cos t) at 10 m"),
        "pan_tilt_error": response_figure(
            rep, folder, "pan_tilt_error.png", rp.PAN_TILT_DISTURBED,
            [("pan", "|pan error| (rad)", 1.0), ("tilt", "|tilt error| (rad)", 1.0)],
            "Pan-tilt tracking error with the authors' disturbance torques (log scale)", error=True),
        "pan_tilt_step": response_figure(
            rep, folder, "pan_tilt_step.png", rp.PAN_TILT_STEP,
            [("pan", "pan (rad)", 1.0), ("tilt", "tilt (rad)", 1.0)],
            "Pan-tilt steps: pan 0 -> 0.5 rad, tilt 0 -> 0.3 rad at 0.5 s"),
    }
    path = path_figure(rep, folder)
    if path is not None:
        figures["car_path"] = path
    for scenario in rep.seeds:
        figures[f"seeds_{scenario}"] = seed_figure(rep, folder, scenario)
    for controller in rep.sensitivity:
        figures[f"sensitivity_{controller}"] = sensitivity_figure(rep, folder, controller)
    if rep.robustness:
        figures["robustness"] = robustness_figure(rep, folder)
    return figures


# --------------------------------------------------------------------------- report


def _image(name: str, alt: str) -> str:
    return f"![{alt}]({name})"


def table2_rows(rep, scenario: str, with_paper: bool) -> list[list[str]]:
    rows = []
    if with_paper:
        for label, loops in rp.PAPER_TABLE2.items():
            rows.append(["paper", label,
                         *(f"{loops[loop][m]:g}" + (" %" if m == "overshoot_pct" else "")
                           for m in rp.STEP_KEYS for loop in ("yaw", "speed"))])
    for plant in rep.available:
        for controller in rep.controllers:
            record = rep.record(scenario, plant, controller)
            if record is None:
                continue
            rows.append([rp.PLANT_LABELS[plant], controller,
                         *(metric_cell(record, loop, m) for m in rp.STEP_KEYS for loop in ("yaw", "speed"))])
    return rows


TABLE2_HEADER = ["source", "controller", "rise steering (s)", "rise speed (s)",
                 "settling steering (s)", "settling speed (s)", "overshoot steering",
                 "overshoot speed"]


def divergence_notes(rep, scenarios) -> list[str]:
    notes = []
    for scenario in scenarios:
        for plant in rep.available:
            for controller in rep.controllers:
                record = rep.record(scenario, plant, controller)
                if record is not None and record.diverged:
                    notes.append(f"- {controller}, {rp.PLANT_LABELS[plant]}, {scenario}: "
                                 f"{rp.describe_divergence(record)}")
    return notes


def section_table2(rep, figures) -> list[str]:
    segments = []
    for plant in rep.available:
        result = rep.runs[rp.TABLE_SCENARIO, plant]
        run = next(r for r in result.runs.values() if not r.diverged) if any(
            not r.diverged for r in result.runs.values()) else None
        if run is not None:
            for loop in ("speed", "yaw"):
                seg = run.segments[loop][rp.TABLE_SEGMENT]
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
        "Definitions (`ecpid/metrics.py`): rise time = 10 % to 90 % of the step; settling "
        "time = time from the segment's start after which the response stays within 2 % of the "
        "step around the target; overshoot = peak beyond the target as % of the step. All are "
        "measured on the **first setpoint segment of each loop**: the speed step 0 -> 42 m/s at "
        "t = 0 (the whole 100 s run) and the heading step 0 -> 30 deg over the first sixth of the "
        "run (0-16.7 s). It is the only segment every controller starts from the same state; "
        "the same segment is used for every column. Units of the paper's values are not stated "
        "(seconds assumed). \"not settled\": still outside the 2 % band at the segment's end; "
        "\"not reached\": never reached 90 % of the step; \"diverged\": the run stopped "
        "(controller output or state not finite), so it has no metrics.",
        "",
    ]
    if described:
        lines += ["Segments measured: " + "; ".join(f"{loop} {span}" for loop, span in described), ""]
    lines += [table(TABLE2_HEADER, table2_rows(rep, rp.TABLE_SCENARIO, True)), ""]
    notes = divergence_notes(rep, [rp.TABLE_SCENARIO])
    if notes:
        lines += ["Diverged runs:", "", *notes, ""]
    lines += [_image(figures["car_steps"], "car step responses"), ""]
    if "car_path" in figures:
        lines += [_image(figures["car_path"], "car paths"), "",
                  "The car's path (rear-axle centre, from the simulation state) shows whether "
                  "the car followed the heading targets or spun.", ""]
    lines += [
        "### 1b. The same metrics on ackermann_step",
        "",
        "Speed step 10 -> 15 m/s at 1 s and heading step 0 -> 5 deg at 15 s, at a speed where "
        "the MuJoCo car's tyres can follow (`scenarios/ackermann_step.toml`); same definitions, "
        "each loop's one step.",
        "",
        table(TABLE2_HEADER, table2_rows(rep, rp.CAR_STEP_SCENARIO, False)),
        "",
        _image(figures["car_step_small"], "car small steps"),
        "",
    ]
    return lines


def section_pan_tilt(rep, figures) -> list[str]:
    header = ["source", "controller", "pan", "tilt", "both axes", "pan (disturbed)",
              "tilt (disturbed)", "both axes (disturbed)"]
    rows = [["paper (reported)", "Classical PID", "", "", "", "", "", f"{rp.PAPER_PAN_TILT_RMS['Classical PID']:g}"],
            ["paper (reported)", "EC-PIDUNN", "", "", "", "", "", f"{rp.PAPER_PAN_TILT_RMS['EC-PIDUNN']:g}"]]
    for plant in rep.available:
        for controller in rep.controllers:
            cells = []
            for scenario in (rp.PAN_TILT_SCENARIO, rp.PAN_TILT_DISTURBED):
                record = rep.record(scenario, plant, controller)
                if record is None:
                    cells += ["not run"] * 3
                elif record.diverged:
                    cells += ["diverged"] * 3
                else:
                    cells += [cell(record.get("pan", "rms_error")), cell(record.get("tilt", "rms_error")),
                              cell(rp.pan_tilt_rms(record))]
            if any(c != "not run" for c in cells):
                rows.append([rp.PLANT_LABELS[plant], controller, *cells])
    lines = [
        "## 2. Pan-tilt RMS tracking error (rad)",
        "",
        "RMS of the tracking error over the whole 6.28 s run (`pan_tilt_paper`, and "
        "`pan_tilt_disturbed` with the authors' torques 0.1 sin 2t on pan and 0.05 cos 3t on "
        "tilt). The authors report one figure per controller, with disturbance, without saying "
        "whether it is one axis or both; \"both axes\" is the RMS of the pointing error "
        "vector, `sqrt(pan^2 + tilt^2)` (`ecpid.metrics.combined_rms`), the combination that "
        "comes near the authors' PID figure.",
        "",
        table(header, rows),
        "",
    ]
    notes = divergence_notes(rep, [rp.PAN_TILT_SCENARIO, rp.PAN_TILT_DISTURBED])
    if notes:
        lines += ["Diverged runs:", "", *notes, ""]
    lines += [_image(figures["pan_tilt_tracking"], "pan-tilt tracking"), "",
              _image(figures["pan_tilt_error"], "pan-tilt tracking error with disturbance"), ""]
    return lines


def _seed_stats(rep, scenario: str, plant: str) -> dict:
    """:func:`ecpid.sweep.summarize` of one seed sweep's records of one plant."""
    from ecpid.sweep import summarize

    rows = []
    for r in rep.seeds[scenario].records:
        if r.plant != plant:
            continue
        row = {"controller": r.controller, "error": r.error, "diverged": r.diverged}
        for loop in rep.runs[scenario, plant].scenario.loops:
            for metric in ("overshoot_pct", "settling_time", "rms_error"):
                row[f"{loop}.{metric}"] = r.get(loop, metric)
        rows.append(row)
    return summarize(rows)


def section_seeds(rep, figures) -> list[str]:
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
    from ecpid.runner import segment_bounds

    rows = []
    for scenario in rep.seeds:
        loaded = rep.runs[scenario, rep.available[0]].scenario
        for plant in rep.available:
            stats = _seed_stats(rep, scenario, plant)
            for controller, entry in stats.items():
                fraction = entry["diverged_fraction"]
                div = "failed" if fraction is None else f"{entry['diverged']}/{entry['runs'] - entry['failed']}"
                for loop, metrics in entry["loops"].items():
                    tracking = segment_bounds(loaded, loop) is None  # no step: no step metrics
                    rows.append([scenario, controller, rp.PLANT_LABELS[plant], loop,
                                 "n/a" if tracking else spread_cell(metrics["overshoot_pct"], ""),
                                 "n/a" if tracking else spread_cell(metrics["settling_time"], ""),
                                 spread_cell(metrics["rms_error"], ""), div])
    lines += [table(header, rows), ""]
    lines += [_image(figures[f"seeds_{s}"], f"seed robustness {s}") + "\n" for s in rep.seeds]
    return lines


def section_sensitivity(rep, figures) -> list[str]:
    lines = [
        f"## 4. Sensitivity to tau and rho0 ({rp.SENSITIVITY_SCENARIO})",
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
                row = [rp.PLANT_LABELS[plant], f"{tau:g}"]
                for j in range(len(scales)):
                    if settle[i, j] == -np.inf:
                        row.append("diverged")
                    else:
                        row.append(f"{_grid_text(settle[i, j], 's', 'not settled')} / "
                                   f"{_grid_text(over[i, j], '%', 'n/a')}")
                rows.append(row)
        lines += [f"### {controller}", "", table(header, rows), "",
                  _image(figures[f"sensitivity_{controller}"], f"sensitivity {controller}"), ""]
    return lines


def section_robustness(rep, figures) -> list[str]:
    levels = rep.settings.levels
    lines = [
        "## 5. Sensor noise and disturbances",
        "",
        "Sensor noise: zero-mean Gaussian noise added to the measurement the controller sees "
        "(the metrics use the true signal); level 1 is 1e-3 rad on pan and tilt "
        "(`pan_tilt_paper`), 0.1 m/s on speed and 2e-3 rad on heading (`ackermann_step`). "
        "Disturbance: the authors' disturbances (those of `pan_tilt_disturbed` and "
        "`ackermann_paper_disturbed`) scaled by the level. Level 0 is the undisturbed scenario. "
        "Scenario seed (one noise realisation). Cells: RMS error over both axes (rad) for the "
        "pan-tilt; speed RMS (m/s) / heading RMS (rad) for the car.",
        "",
    ]
    for scenario in rep.robustness:
        values = robustness_values(rep, scenario)
        header = ["controller", "plant", *(f"noise x{lv:g}" for lv in levels),
                  *(f"disturbance x{lv:g}" for lv in levels)]
        rows = []
        for controller in rep.controllers:
            for plant in rep.available:
                row = [controller, rp.PLANT_LABELS[plant]]
                for kind in ("noise", "disturbance"):
                    for lv in levels:
                        record = values.get((kind, lv), {}).get((controller, plant))
                        if record is None:
                            row.append("not run")
                        elif record.error:
                            row.append("failed")
                        elif record.diverged:
                            row.append("diverged")
                        elif scenario == rp.PAN_TILT_SCENARIO:
                            row.append(cell(headline(record, scenario)))
                        else:
                            row.append(f"{cell(headline(record, scenario, 'speed'))} / "
                                       f"{cell(headline(record, scenario, 'yaw'))}")
                if any(c != "not run" for c in row[2:]):
                    rows.append(row)
        lines += [f"### {scenario}", "", table(header, rows), ""]
    lines += [_image(figures["robustness"], "robustness"), ""]
    return lines


def section_verdicts(rep) -> list[str]:
    lines = [
        "## 6. Verdicts",
        "",
        "Computed by `ecpid/reproduce.py` from the numbers above, per EC-PIDUNN controller and "
        "plant; \"holds\" needs the claim to hold on both plants, \"holds only on the ideal "
        "twin\" on the authors' equations but not under MuJoCo. A diverged run never meets a "
        "claim. Rules:",
        "",
        *(f"- **{c.key}** ({c.statement}): {c.rule}." for c in rp.CLAIMS),
        "",
        table(["claim", "controller", "verdict", "ideal twin", "MuJoCo", "figure"],
              [[v.claim, v.controller, f"**{v.verdict}**", v.evidence.get("ideal", ""),
                v.evidence.get("mujoco", ""), v.figure] for v in rep.verdicts]),
        "",
    ]
    return lines


def findings(rep) -> list[str]:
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
                                 f"{rp.PLANT_PHRASES[plant]}")
            text += "; over the seeds: " + ", ".join(per_plant)
        lines.append(text + ".")
    return lines


def _ideal_integrator(rep) -> str:
    result = rep.runs.get((rp.TABLE_SCENARIO, "ideal"))
    return result.scenario.physics.integrator.replace("_", "-") if result is not None else "n/a"


def render(rep, figures: dict[str, str]) -> str:
    """The markdown of the report."""
    import mujoco

    from ecpid import __version__

    s = rep.settings
    sweeps = [*rep.seeds.values(), *rep.sensitivity.values(), *rep.robustness.values()]
    computed, cached = sum(w.computed for w in sweeps), sum(w.cached for w in sweeps)
    described = {"ideal": "the paper's plant equations, one Euler step per control period "
                          f"({_ideal_integrator(rep)} update order, `ecpid/models/ideal.py`)",
                 "mujoco": "the MJCF rigid-body models under MuJoCo"}
    plants = "; ".join(f"{rp.PLANT_LABELS[p]}: " + (described[p] if why is None else
                                                    f"not available ({why})")
                       for p, why in rep.plants.items())
    lines = [
        "# EC-PIDUNN reproduction report",
        "",
        f"Produced by `{s.command()}` (ecpid {__version__}, MuJoCo {mujoco.__version__}) in "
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


def write_report(rep, folder: str | Path | None = None) -> Path:
    """Write ``report.md`` and its figures into ``folder`` (default: the settings' out)."""
    from ecpid.results import write_atomic
    folder = Path(folder if folder is not None else rep.settings.out)
    folder.mkdir(parents=True, exist_ok=True)
    figures = make_figures(rep, folder)
    path = folder / "report.md"
    write_atomic(path, render(rep, figures))
    return path
