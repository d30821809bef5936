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

FIGURE_DPI = 110
_STYLES = ("-", "--", ":", "-.")


def _style(rep: Reproduction, plant: str) -> str:
    """A line style per plant or variant, in the order the file names them."""
    order = list(dict.fromkeys([*rep.paper.plants, *rep.paper.variants, *rep.paper.claims.file.plants]))
    return _STYLES[order.index(plant) % len(_STYLES)] if plant in order else "-"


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


def response_figure(rep: Reproduction, folder: Path, name: str, scenario: str, title: str,
                    error: bool = False) -> str:
    """Rows: the scenario's loops, in their units; columns: plants. Every controller
    overlaid on the setpoint (or, with ``error``, the tracking error)."""
    plants = [p for p in rep.paper.plants if (scenario, p) in rep.runs]
    loaded = rep.runs[scenario, plants[0]].scenario
    loops = [(loop, f"{'|' + loop + ' error|' if error else loop}"
                    + (f" ({loaded.units.get(spec.measure)})" if loaded.units.get(spec.measure) else ""))
             for loop, spec in loaded.loops.items()]
    fig, axes = _figure(len(loops), len(plants))
    colors = _colors(rep)
    for col, plant in enumerate(plants):
        result = rep.runs[scenario, plant]
        for row, (loop, ylabel) in enumerate(loops):
            ax = axes[row, col]
            curves = []
            for run in result.runs.values():
                n = run.steps_done
                trace = run.trimmed(loop)
                y = np.abs(trace.error) if error else trace.measured
                curves.append(y)
                ax.plot(run.time[:n], y, color=colors[run.name], lw=0.9, label=_label(run))
                if run.diverged and n:
                    ax.plot(run.time[n - 1], y[-1] if math.isfinite(y[-1]) else 0.0, "x",
                            color=colors[run.name], ms=8, mew=2)
            if not error:
                # The setpoint is the same for every controller (angle loops: up to whole
                # turns); take it from the longest run.
                longest = max(result.runs.values(), key=lambda r: r.steps_done)
                setpoint = longest.trimmed(loop).setpoint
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
                ax.set_title(f"{rep.paper.label(plant)}: {scenario}")
            if row == len(loops) - 1:
                ax.set_xlabel("time (s)")
        axes[0, col].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _save(fig, folder, name)


def path_figure(rep: Reproduction, folder: Path, name: str, scenario: str) -> str | None:
    """The car's (x, y) path (m) of each controller on ``scenario``; None without frames."""
    plants = [p for p in rep.paper.plants if any(k[:2] == (scenario, p) for k in rep.paths)]
    if not plants:
        return None
    fig, axes = _figure(1, len(plants), 5.5, 5.0)
    colors = _colors(rep)
    for col, plant in enumerate(plants):
        ax = axes[0, col]
        for controller in rep.controllers:
            if (scenario, plant, controller) not in rep.paths:
                continue
            x, y = rep.paths[scenario, plant, controller]
            run = rep.runs[scenario, plant].runs[controller]
            ax.plot(x, y, color=colors[controller], lw=1.3, label=_label(run))
            ax.plot(x[-1], y[-1], "o", color=colors[controller], ms=4)
        ax.plot(0.0, 0.0, "ks", ms=5, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
        ax.set_title(f"{rep.paper.label(plant)}: path, {scenario}")
        ax.legend(fontsize=7)
    return _save(fig, folder, name)


def seed_figure(rep: Reproduction, folder: Path, scenario: str) -> str:
    """Box plots over seeds: rows loops, columns overshoot / settling / RMS."""
    sweep = rep.seeds[scenario]
    loops = list(dict.fromkeys(loop for r in sweep.records for loop in r.metrics))
    if not loops:
        loops = list(next(sc for sc in rep.paper.claims.scenarios.values() if sc.name == scenario).loops)
    has_step = any("overshoot_pct" in r.metrics.get(loop, {}) for r in sweep.records for loop in loops)
    metrics = [("overshoot_pct", "overshoot (%)"), ("settling_time", "settling time (s)")] if has_step else []
    metrics.append(("rms_error", "RMS error"))
    fig, axes = _figure(len(loops), len(metrics), 4.6, 3.0)
    plants = list(dict.fromkeys(r.plant for r in sweep.records))
    groups = [(c, p) for c in rep.paper.studies.seeds.controllers for p in plants]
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
                names.append(f"{controller}\n{rep.paper.label(plant)}\n"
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
    fig.suptitle(f"Seed robustness over {rep.paper.claims.seeds} seeds: {scenario} (whiskers 5-95 %)")
    return _save(fig, folder, f"seeds_{scenario}.png")


def sensitivity_figure(rep: Reproduction, folder: Path, controller: str) -> str:
    """Heat maps over tau x rho0 scale of the worse axis's settling time and overshoot."""
    plants = rep.paper.plants
    metrics = [("settling_time", "settling time (s)", "s", "not settled"),
               ("overshoot_pct", "overshoot (%)", "%", "n/a")]
    fig, axes = _figure(len(metrics), len(plants), 5.2, 4.2)
    taus, scales = rep.paper.tau, rep.paper.rho0_scales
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
            ax.set_xlabel(f"rho0 scale (x the scenario's, rho0[0] = {rep.sensitivity_base[controller]:g})")
            ax.set_ylabel("tau")
            ax.set_title(f"{rep.paper.label(plant)}: {label}, worse loop")
            if finite_values.size:
                fig.colorbar(image, ax=ax, shrink=0.8)
    fig.suptitle(f"{controller} on {rep.paper.studies.sensitivity.scenario}: sensitivity to tau and rho0 "
                 "(grey: diverged or not settled)")
    return _save(fig, folder, f"sensitivity_{controller}.png")


def _cmap():
    import matplotlib  # heavy optional import: only a report draws figures

    return matplotlib.colormaps["viridis"].with_extremes(bad="0.85")


def robustness_figure(rep: Reproduction, folder: Path) -> str:
    """RMS error against the noise level and the disturbance scale, per controller and plant."""
    rows = []
    for scenario, entry in rep.paper.studies.robustness.scenarios.items():
        if entry.combine:
            rows.append((scenario, None, f"{scenario}: RMS, loops combined"))
        else:
            rows += [(scenario, loop, f"{scenario}: {loop} RMS") for loop in entry.noise]
    kinds = [("noise", "sensor noise level"), ("disturbance", "disturbance scale")]
    fig, axes = _figure(len(rows), len(kinds), 5.5, 3.2)
    colors = _colors(rep)
    levels = rep.paper.levels
    for row, (scenario, loop, label) in enumerate(rows):
        values = robustness_values(rep, scenario)
        for col, (kind, xlabel) in enumerate(kinds):
            ax = axes[row, col]
            for controller in rep.controllers:
                for plant in rep.paper.plants:
                    ys = [headline(rep, values.get((kind, lv), {}).get((controller, plant)), scenario, loop)
                          for lv in levels]
                    ys = [y if finite(y) else np.nan for y in ys]
                    if np.isfinite(ys).any():
                        ax.plot(range(len(levels)), ys, _style(rep, plant), marker="o", ms=3,
                                color=colors[controller], label=f"{controller}, {rep.paper.label(plant)}")
            ax.set_xticks(range(len(levels)), [f"{lv:g}" for lv in levels])
            ax.set_yscale("log")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(label, fontsize=8)
            ax.grid(alpha=0.3)
            ax.set_title(f"{kind}: {scenario}", fontsize=9)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("Robustness: levels of sensor noise and of the scaled disturbances "
                 "(diverged runs are not drawn)")
    return _save(fig, folder, "robustness.png")


def period_figure(rep: Reproduction, folder: Path) -> str:
    """Per step scenario: spectral radius and simulated overshoot (worse loop) against the
    control period, per controller and plant variant."""
    scenarios = [s for s in rep.paper.periods if s in rep.periods]
    fig, axes = _figure(len(scenarios), 2, 5.8, 3.4)
    colors = _colors(rep)
    for row, scenario in enumerate(scenarios):
        periods = list(rep.paper.periods[scenario])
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
                style = dict(color=colors.get(controller, "k"), ls=_style(rep, variant), marker="o", ms=3)
                label = f"{controller}, {rep.paper.variant_label(variant)}"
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
    fig.suptitle("Control-period study: linear stability and simulated overshoot (line style: plant)")
    return _save(fig, folder, "periods.png")


def make_figures(rep: Reproduction, folder: Path) -> dict[str, str]:
    """Draw every figure of the studies into ``folder``; returns key -> file name."""
    figures = {}
    for key, figure in rep.paper.studies.figures.items():
        figures[key] = response_figure(rep, folder, f"{key}.png", figure.scenario, figure.title, error=figure.error)
        if figure.path:
            path = path_figure(rep, folder, f"{key}_path.png", figure.scenario)
            if path is not None:
                figures[f"{key}_path"] = path
    for scenario in rep.seeds:
        figures[f"seeds_{scenario}"] = seed_figure(rep, folder, scenario)
    for controller in rep.sensitivity:
        figures[f"sensitivity_{controller}"] = sensitivity_figure(rep, folder, controller)
    if rep.robustness:
        figures["robustness"] = robustness_figure(rep, folder)
    if rep.periods:
        figures["periods"] = period_figure(rep, folder)
    return figures
