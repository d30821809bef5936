"""Why each verdict comes out as it does: the mechanism, in a sentence or two, with the
numbers of the linear analysis (``ecpid analyze``) behind it. Pure text from the evidence.
"""

from __future__ import annotations

from ecpid.studies.reproduce.evidence import Reproduction, Verdict, cell
from ecpid.studies.reproduce.settings import (CAR_STEP_SCENARIO, PAN_TILT_SCENARIO, PAN_TILT_STEP,
                                              TABLE_SCENARIO, VARIANT_LABELS)

VARIANT_PHRASES = {v: ("under " if v == "mujoco" else "on the ") + label for v, label in VARIANT_LABELS.items()}

#: The scenario whose analysis explains each claim (pan_tilt_disturbed's loops are
#: pan_tilt_paper's: the analysis ignores disturbances).
CLAIM_SCENARIOS = {"zero_overshoot": (TABLE_SCENARIO, CAR_STEP_SCENARIO),
                   "faster_settling": (TABLE_SCENARIO, CAR_STEP_SCENARIO),
                   "critically_damped": (PAN_TILT_STEP,),
                   "lower_rms": (PAN_TILT_SCENARIO,),
                   "no_training": (PAN_TILT_STEP, CAR_STEP_SCENARIO)}


def _points(entry: dict) -> list[dict]:
    return [entry, *entry.get("segments", [])]


def worst_point(entry: dict) -> dict:
    """The operating point with the largest all-loops spectral radius among the setpoint
    segments' targets (where the loops work), or the initial one without segments."""
    return max(entry.get("segments") or [entry], key=lambda p: p["all_loops"]["spectral_radius"])


def radius_phrase(rep: Reproduction, scenario: str, controller: str) -> str | None:
    """``radius r (loop, operating point) on <variant>; ...`` over the analysed variants,
    at each variant's worst operating point; None if not analysed or not LTI."""
    parts = []
    for (name, variant), entries in rep.analysis.items():
        entry = entries.get(controller) if name == scenario else None
        if entry is None or not entry.get("lti"):
            continue
        point = worst_point(entry)
        loop, worst = max(point["loops"].items(), key=lambda kv: kv[1]["spectral_radius"])
        zeta = worst.get("zeta")
        where = point["operating_point"]["label"]
        parts.append(f"{worst['spectral_radius']:.4g} {VARIANT_PHRASES[variant]} ({loop} loop, {where}"
                     + (f", zeta {zeta:.2g}" if zeta is not None else "") + ")")
    if not parts:
        return None
    return "spectral radius " + "; ".join(parts)


def law_phrase(rep: Reproduction, scenario: str, controller: str) -> str | None:
    """The reference law's static slope and quadratic term, or a paper-mode controller's
    gain growth, from the MuJoCo (else any) analysis."""
    for variant in ("mujoco", "ideal", "ideal_euler"):
        entry = rep.analysis.get((scenario, variant), {}).get(controller)
        if entry is None:
            continue
        if not entry.get("lti"):
            gains = entry["gains"]
            def spread(item):
                kp = item[1].get("kp", {})
                return (kp.get("max") or 0.0) - (kp.get("min") or 0.0)

            loop, g = max(gains["loops"].items(), key=spread)
            kp = g.get("kp", {})
            stop = (f"its output overflowed at {gains['diverged_at']:.3g} s" if gains["diverged"]
                    else "it ran to the end")
            if kp.get("min") == kp.get("max"):
                moved = f"kp stayed at {cell(kp.get('first'))} on every loop until then"
            else:
                moved = (f"on the {loop} loop kp went from {cell(kp.get('first'))} to between "
                         f"{cell(kp.get('min'))} and {cell(kp.get('max'))}")
            return f"not LTI: the network rewrites the gains every step ({moved}) and {stop}"
        laws = [(loop, law) for loop, law in entry["laws"].items() if "slope" in law]
        if laws:
            text = ", ".join(f"{loop} {law['slope']:.4g}" for loop, law in laws)
            ratio = max(law["quadratic_ratio"] or 0.0 for _, law in laws)
            return (f"a static gain (slope at zero error: {text}; the quadratic term is at most "
                    f"{ratio:.2g} of it at the setpoint's amplitude), no integral action")
        return None
    return None


def mechanism(rep: Reproduction, verdict: Verdict) -> str:
    """One or two sentences: why ``verdict`` comes out as it does."""
    parts = []
    for scenario in CLAIM_SCENARIOS.get(verdict.claim, ()):
        law = law_phrase(rep, scenario, verdict.controller)
        radius = radius_phrase(rep, scenario, verdict.controller)
        text = "; ".join(x for x in (law, radius) if x)
        if text:
            parts.append(f"`{scenario}`: {text}")
    if not parts:
        return "not analysed"
    return ". ".join(parts) + "."


def loop_radius(rep: Reproduction, scenario: str, variant: str, controller: str, loop: str) -> float | None:
    """A loop's spectral radius alone at the worst segment target (or the initial point)."""
    entry = rep.analysis.get((scenario, variant), {}).get(controller)
    if entry is None or not entry.get("lti"):
        return None
    return worst_point(entry)["loops"][loop]["spectral_radius"]


def summary_sentences(rep: Reproduction) -> list[str]:
    """The two findings the analysis explains, stated only as far as the numbers say them."""
    out = []
    ref = {v: loop_radius(rep, PAN_TILT_SCENARIO, v, "ecpidunn_ref", "pan") for v in VARIANT_LABELS}
    if all(r is not None for r in ref.values()):
        stable = [VARIANT_LABELS[v] for v, r in ref.items() if r < 1.0]
        out.append(
            "The reference law on the pan-tilt is a static gain of about 353 with almost no damping "
            f"(pan: I = 0.3, b = 0.3). Its pan loop's spectral radius is {ref['ideal']:.4g} on the twin "
            f"(semi-implicit Euler: `|z|^2 = 1 - dt b/I` whatever the gain), {ref['mujoco']:.4g} under "
            f"MuJoCo (1 ms substeps, near the exact zero-order-hold sampling of the same equations) and "
            f"{ref['ideal_euler']:.4g} with explicit Euler: stable "
            + (f"only on the {', '.join(stable)}" if stable else "on none of them")
            + ". Where it is unstable the head oscillates out to the torque limit.")
    car = {(c, v): loop_radius(rep, TABLE_SCENARIO, v, c, "yaw") for c in rep.controllers
           for v in ("ideal", "mujoco")}
    car = {k: r for k, r in car.items() if r is not None}
    if car:
        unstable = all(r > 1.0 for r in car.values())
        low, high = min(car.values()), max(car.values())
        out.append(
            f"On the car at 42 m/s and dt = 0.1 s the yaw loop's radius is {low:.3g} to {high:.3g} "
            "over the analysed controllers and both plants"
            + (": unstable for every one of them, so the steer command chatters between its limits and no "
               "controller settles yaw or avoids overshoot." if unstable else "."))
    return out
