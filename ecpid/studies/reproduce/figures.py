"""The figures of the reproduction report: PNG files drawn from the evidence.

Drawn with matplotlib's object API (``matplotlib.figure.Figure`` rendered by Agg), so
nothing needs a display and no global pyplot state is touched.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ecpid.sim.results import ControllerRun
from ecpid.studies.reproduce.evidence import (MISSING, Reproduction, finite, grid_cell, headline,
                                              robustness_values, sensitivity_values)
from ecpid.studies.reproduce.settings import (CAR_STEP_SCENARIO, PAN_TILT_DISTURBED, PAN_TILT_SCENARIO,
                                              PAN_TILT_STEP, PERIOD_SCENARIOS, PLANT_LABELS,
                                              SENSITIVITY_SCENARIO, TABLE_SCENARIO, UNTRAINED, VARIANT_LABELS)

FIGURE_DPI = 110
#: The figure the README shows: step responses as in the paper's Figure 6(a).
MAIN_FIGURE = "car_steps.png"
_PLANT_STYLE = {"ideal": "-", "mujoco": "--", "ideal_euler": ":"}


def _figure(rows: int, cols: int, width: float = 6.0, height: float = 3.2):
    from matplotlib.figure import Figure  # heavy optional import: only a report draws figures

    fig = Figure(figsize=(width * cols, height * rows), layout="constrained")
    axes = np.atleast_2d(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def _save(fig, folder: Path, name: str) -> str:
    fig.savefig(folder / name, dpi=FIGURE_DPI)
    return name


def _colors(rep: Reproduction) -> dict[str, str]:
    palette = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
               "#17becf", "#7f7f7f", "#bcbd22"]
    return {c: palette[i % len(palette)] for i, c in enumerate(rep.controllers)}


def _label(run: ControllerRun) -> str:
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


def response_figure(rep: Reproduction, folder: Path, name: str, scenario: str,
                    loops: list[tuple[str, str, float]], title: str, error: bool = False) -> str:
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
                ax.set_title(f"{PLANT_LABELS[plant]}: {scenario}")
            if row == len(loops) - 1:
                ax.set_xlabel("time (s)")
        axes[0, col].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _save(fig, folder, name)


def path_figure(rep: Reproduction, folder: Path) -> str | None:
    """The car's (x, y) path (m) of each controller on ackermann_paper; None without frames."""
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
            run = rep.runs[TABLE_SCENARIO, plant].runs[controller]
            ax.plot(x, y, color=colors[controller], lw=1.3, label=_label(run))
            ax.plot(x[-1], y[-1], "o", color=colors[controller], ms=4)
        ax.plot(0.0, 0.0, "ks", ms=5, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
        ax.set_title(f"{PLANT_LABELS[plant]}: car path, {TABLE_SCENARIO}")
        ax.legend(fontsize=7)
    return _save(fig, folder, "car_path.png")


def seed_figure(rep: Reproduction, folder: Path, scenario: str) -> str:
    """Box plots over seeds: rows loops, columns overshoot / settling / RMS."""
    sweep = rep.seeds[scenario]
    loops = list(dict.fromkeys(loop for r in sweep.records for loop in r.metrics))
    if not loops:
        loops = list(rep.runs[scenario, rep.available[0]].scenario.loops)
    has_step = any("overshoot_pct" in r.metrics.get(loop, {}) for r in sweep.records for loop in loops)
    metrics = [("overshoot_pct", "overshoot (%)"), ("settling_time", "settling time (s)")] if has_step else []
    metrics.append(("rms_error", "RMS error"))
    fig, axes = _figure(len(loops), len(metrics), 4.6, 3.0)
    groups = [(c, p) for c in UNTRAINED for p in rep.available]
    for row, loop in enumerate(loops):
        for col, (metric, label) in enumerate(metrics):
            ax = axes[row, col]
            data, names, empty = [], [], []
            for controller, plant in groups:
                mine = [r for r in sweep.records if r.controller == controller and r.plant == plant
                        and r.error is None]
                values = [r.get(loop, metric) for r in mine if not r.diverged]
                values = [v for v in values if finite(v)]
                diverged = sum(r.diverged for r in mine)
                empty.append("all diverged" if mine and diverged == len(mine) else
                             MISSING.get(metric, "no value") if mine else "not run")
                data.append(values if values else [np.nan])
                names.append(f"{controller}\n{PLANT_LABELS[plant]}\n"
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


def sensitivity_figure(rep: Reproduction, folder: Path, controller: str) -> str:
    """Heat maps over tau x rho0 scale of the worse axis's settling time and overshoot."""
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
                    ax.text(j, i, grid_cell(grid[i, j], unit, missing).replace(" ", "\n", 1),
                            ha="center", va="center", fontsize=7,
                            color="black" if not np.isfinite(grid[i, j]) else "white")
            ax.set_xticks(range(len(scales)), [f"{s:g}" for s in scales])
            ax.set_yticks(range(len(taus)), [f"{t:g}" for t in taus])
            ax.set_xlabel("rho0 scale (x authors' [0.1, 0.3, 0.4])")
            ax.set_ylabel("tau")
            ax.set_title(f"{PLANT_LABELS[plant]}: {label}, worse axis")
            if finite_values.size:
                fig.colorbar(image, ax=ax, shrink=0.8)
    fig.suptitle(f"{controller} on {SENSITIVITY_SCENARIO}: sensitivity to tau and rho0 "
                 "(grey: diverged or not settled)")
    return _save(fig, folder, f"sensitivity_{controller}.png")


def _cmap():
    import matplotlib  # heavy optional import: only a report draws figures

    return matplotlib.colormaps["viridis"].with_extremes(bad="0.85")


def robustness_figure(rep: Reproduction, folder: Path) -> str:
    """RMS error against the noise level and the disturbance scale, per controller and plant."""
    rows = [(PAN_TILT_SCENARIO, None, "pan-tilt RMS, both axes (rad)"),
            (CAR_STEP_SCENARIO, "speed", "car speed RMS (m/s)"),
            (CAR_STEP_SCENARIO, "yaw", "car yaw RMS (rad)")]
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
                    ys = [y if finite(y) else np.nan for y in ys]
                    if np.isfinite(ys).any():
                        ax.plot(range(len(levels)), ys, _PLANT_STYLE[plant], marker="o", ms=3,
                                color=colors[controller], label=f"{controller}, {PLANT_LABELS[plant]}")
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


def period_figure(rep: Reproduction, folder: Path) -> str:
    """Per step scenario: spectral radius and simulated overshoot (worse loop) against the
    control period, per controller and plant variant."""
    scenarios = [s for s in PERIOD_SCENARIOS if s in rep.periods]
    fig, axes = _figure(len(scenarios), 2, 5.8, 3.4)
    colors = _colors(rep)
    for row, scenario in enumerate(scenarios):
        periods = list(rep.settings.periods[scenario])
        records = rep.periods[scenario].records
        for controller in dict.fromkeys(r.controller for r in records):
            for variant in dict.fromkeys(r.plant for r in records):
                radii = [rep.period_radius.get((scenario, variant, p, controller)) for p in periods]
                over = []
                for p in periods:
                    r = next((r for r in records if r.plant == variant and r.controller == controller
                              and abs(float(r.values["physics.control_period"]) - p) < 1e-12), None)
                    values = [] if r is None or r.error or r.diverged else \
                        [r.get(loop, "overshoot_pct") for loop in r.metrics]
                    over.append(max(values) if values and all(finite(v) for v in values) else np.nan)
                style = dict(color=colors.get(controller, "k"), ls=_PLANT_STYLE[variant], marker="o", ms=3)
                label = f"{controller}, {VARIANT_LABELS[variant]}"
                if any(r is not None for r in radii):
                    axes[row, 0].plot(periods, [np.nan if r is None else r for r in radii], label=label, **style)
                axes[row, 1].plot(periods, over, label=label, **style)
        ax = axes[row, 0]
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_ylabel("spectral radius (all loops)")
        axes[row, 1].set_ylabel("overshoot, worse loop (%)")
        for ax in axes[row]:
            ax.set_xscale("log")
            ax.set_xlabel("control period (s)")
            ax.grid(alpha=0.3)
            ax.set_title(scenario, fontsize=9)
    axes[0, 0].legend(fontsize=5, ncol=2)
    fig.suptitle("Control-period study: linear stability and simulated overshoot "
                 "(solid: twin semi-implicit, dotted: twin explicit Euler, dashed: MuJoCo)")
    return _save(fig, folder, "periods.png")


def make_figures(rep: Reproduction, folder: Path) -> dict[str, str]:
    """Draw every figure into ``folder``; returns key -> file name."""
    deg = 180.0 / math.pi
    figures = {
        "car_steps": response_figure(
            rep, folder, MAIN_FIGURE, TABLE_SCENARIO,
            [("speed", "speed (m/s)", 1.0), ("yaw", "yaw (deg)", deg)],
            "Car step responses (as the paper's Figure 6a): speed 0 -> 42 m/s, six yaw targets"),
        "car_step_small": response_figure(
            rep, folder, "car_step_small.png", CAR_STEP_SCENARIO,
            [("speed", "speed (m/s)", 1.0), ("yaw", "yaw (deg)", deg)],
            "Car steps the tyres can follow: speed 10 -> 15 m/s at 1 s, yaw 0 -> 5 deg at 15 s"),
        "pan_tilt_tracking": response_figure(
            rep, folder, "pan_tilt_tracking.png", PAN_TILT_SCENARIO,
            [("pan", "pan (rad)", 1.0), ("tilt", "tilt (rad)", 1.0)],
            "Pan-tilt tracking (as the paper's Figure 6b): target (2 sin t, cos t) at 10 m"),
        "pan_tilt_error": response_figure(
            rep, folder, "pan_tilt_error.png", PAN_TILT_DISTURBED,
            [("pan", "|pan error| (rad)", 1.0), ("tilt", "|tilt error| (rad)", 1.0)],
            "Pan-tilt tracking error with the authors' disturbance torques (log scale)", error=True),
        "pan_tilt_step": response_figure(
            rep, folder, "pan_tilt_step.png", PAN_TILT_STEP,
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
    if rep.periods:
        figures["periods"] = period_figure(rep, folder)
    return figures
