"""Why a verdict comes out as it does: the linear analysis (``ecpid analyze``) of the
claim's controllers on each plant, stored beside the runs, in a sentence per plant.

An LTI controller (the PIDs, EC-PIDUNN's reference law) is described by the spectral
radius and margins of each loop at its worst operating point; a time-varying one
(Algorithm 1) by the gains its network set along the run.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from ecpid.experiment.linear import analyze
from ecpid.files import json_safe, write_json
from ecpid.sim.schema import Scenario
from ecpid.studies.sweep import run_config, run_hash


def analysis_entries(scenario: Scenario, controllers: Sequence[str], store: Path | None = None, *,
                     margins: bool = True) -> dict[str, dict]:
    """``{controller: analyze entry}`` (with gain and phase margins unless not
    ``margins``), each read from ``store`` (a folder) when it holds the entry of the same
    configuration, else computed and stored there."""
    out: dict[str, dict] = {}
    keys = {}
    for name in controllers:
        config = {"analysis": "linear" if margins else "linear, no margins", **run_config(scenario, name)}
        keys[name] = (run_hash(config), config)
        if store is not None:
            try:
                document = json.loads((store / f"{keys[name][0]}.json").read_text(encoding="utf-8"))
            except (OSError, ValueError):
                document = None
            if document is not None and document.get("config") == config:
                out[name] = document["entry"]
    missing = [name for name in controllers if name not in out]
    if missing:
        for name, entry in analyze(scenario, missing, margins=margins).items():
            entry = json.loads(json.dumps(json_safe(entry)))  # as it reads back from the store
            out[name] = entry
            if store is not None:
                store.mkdir(parents=True, exist_ok=True)
                key, config = keys[name]
                write_json(store / f"{key}.json", {"config": config, "entry": entry}, indent=1)
    return {name: out[name] for name in controllers}


def worst_point(entry: dict) -> dict:
    """The operating point with the largest all-loops spectral radius among the setpoint
    segments' targets (where the loops work), or the initial one without segments."""
    return max(entry.get("segments") or [entry], key=lambda p: p["all_loops"]["spectral_radius"])


def _number(value, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:.3g}{unit}"


def _margin(value, unit: str) -> str:
    """A margin; None is an infinite one (the loop never crosses the critical point)."""
    return "infinite" if value is None else f"{value:.3g}{unit}"


def loop_phrase(entry: dict, loop: str) -> str | None:
    """``spectral radius 1.02 (unstable) at segment at 0.5 s, gain margin 3.1 dB, phase
    margin 12 deg`` for one loop of an LTI entry (alone, at its worst operating point)."""
    if not entry.get("lti"):
        return None
    point = worst_point(entry)
    mine = point["loops"].get(loop)
    if mine is None:
        return None
    radius = mine["spectral_radius"]
    label = point["operating_point"]["label"]
    where = "the initial state" if label == "initial" else f"the target of the {label}"
    text = f"spectral radius {radius:.4g} ({'stable' if radius < 1.0 else 'unstable'}) at {where}"
    if "gain_margin_db" in mine:
        text += (f", gain margin {_margin(mine.get('gain_margin_db'), ' dB')}, phase margin "
                 f"{_margin(mine.get('phase_margin_deg'), ' deg')}")
    return text


def law_phrase(entry: dict) -> str | None:
    """A time-varying controller's gains along its run, or the reference law's static
    slope; None for a PID (its law is its gains)."""
    if not entry.get("lti"):
        gains = entry.get("gains") or {}
        loops = gains.get("loops") or {}
        reason = gains.get("reason") or ""
        if not gains.get("diverged"):
            stop = "it ran to the end"
        elif "not finite" in reason:  # its arithmetic overflowed to inf or nan
            stop = f"its output overflowed at {gains['diverged_at']:.3g} s"
        else:  # it raised, or a plant check stopped it: its own words
            stop = f"it stopped at {gains['diverged_at']:.3g} s ({reason})"

        def spread(item):
            kp = item[1].get("kp", {})
            return (kp.get("max") or 0.0) - (kp.get("min") or 0.0)

        with_gains = [(loop, g) for loop, g in loops.items() if g.get("kp")]
        if not with_gains:
            return f"not LTI and not analysed ({next(iter(entry['laws'].values()))['law']}); {stop}"
        loop, g = max(with_gains, key=spread)
        kp = g["kp"]
        if kp.get("min") == kp.get("max"):
            moved = f"kp stayed at {_number(kp.get('first'))} on every loop until then"
        else:
            moved = (f"on the {loop} loop kp went from {_number(kp.get('first'))} to between "
                     f"{_number(kp.get('min'))} and {_number(kp.get('max'))}")
        return f"not LTI: the network rewrites the gains every step ({moved}) and {stop}"
    laws = [(loop, law) for loop, law in entry["laws"].items() if "slope" in law]
    if laws:
        text = ", ".join(f"{loop} {law['slope']:.4g}" for loop, law in laws)
        ratio = max(law["quadratic_ratio"] or 0.0 for _, law in laws)
        return (f"a static gain (slope at zero error: {text}; the quadratic term is at most "
                f"{ratio:.2g} of it at the setpoint's amplitude), no integral action")
    return None


def controller_phrase(name: str, entry: dict, loops: Sequence[str]) -> str:
    """What the analysis says of one controller on the claim's loops."""
    law = law_phrase(entry)
    if not entry.get("lti"):
        return f"`{name}` is {law}"
    parts = [f"{loop} loop {phrase}" for loop in loops if (phrase := loop_phrase(entry, loop))]
    if len(entry["loops"]) > 1:
        radius = worst_point(entry)["all_loops"]["spectral_radius"]
        parts.append(f"all loops closed {radius:.4g}")
    return f"`{name}`" + (f" ({law})" if law else "") + ": " + "; ".join(parts)


def why(entries: dict[str, dict], controller: str, baseline: str | None, loops: Sequence[str]) -> str:
    """The "why" of one plant: the controller's analysis, then its baseline's."""
    text = controller_phrase(controller, entries[controller], loops)
    if baseline is not None:
        text += ". " + controller_phrase(baseline, entries[baseline], loops)
    return text + "."
