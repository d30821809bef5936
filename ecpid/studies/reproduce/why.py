"""The Why section's numbers: each loop's spectral radius on each analysis variant, and
the findings they support, stated only as far as the numbers say them."""

from __future__ import annotations

from ecpid.studies.audit.why import law_phrase, worst_point
from ecpid.studies.reproduce.evidence import Reproduction


def loop_radius(rep: Reproduction, scenario: str, variant: str, controller: str, loop: str) -> float | None:
    """A loop's spectral radius alone at the worst segment target (or the initial point)."""
    entry = rep.analysis.get((scenario, variant), {}).get(controller)
    if entry is None or not entry.get("lti"):
        return None
    return worst_point(entry)["loops"][loop]["spectral_radius"]


def _phrase(rep: Reproduction, variant: str) -> str:
    label = rep.paper.variant_label(variant)
    return ("under " if label.startswith("MuJoCo") else "on the ") + label


def radius_phrase(rep: Reproduction, scenario: str, controller: str) -> str | None:
    """``spectral radius r on <variant> (loop, operating point); ...`` at each variant's
    worst operating point; None if not analysed or not LTI."""
    parts = []
    for variant in rep.paper.variants:
        entry = rep.analysis.get((scenario, variant), {}).get(controller)
        if entry is None or not entry.get("lti"):
            continue
        point = worst_point(entry)
        loop, worst = max(point["loops"].items(), key=lambda kv: kv[1]["spectral_radius"])
        zeta = worst.get("zeta")
        parts.append(f"{worst['spectral_radius']:.4g} {_phrase(rep, variant)} ({loop} loop, "
                     f"{point['operating_point']['label']}" + (f", zeta {zeta:.2g}" if zeta is not None else "") + ")")
    return ("spectral radius " + "; ".join(parts)) if parts else None


def summary_sentences(rep: Reproduction) -> list[str]:
    """Per analysed scenario and loop: a controller stable on some variants and not on
    others, and a loop unstable for every controller on every variant."""
    out = []
    variants = rep.paper.variants
    for scenario in rep.paper.studies.analysis.scenarios if rep.paper.studies.analysis else []:
        entries = {v: rep.analysis.get((scenario, v), {}) for v in variants}
        controllers = list(dict.fromkeys(c for e in entries.values() for c, x in e.items() if x.get("lti")))
        loops = list(dict.fromkeys(loop for e in entries.values() for x in e.values() if x.get("lti")
                                   for loop in worst_point(x)["loops"]))
        for loop in loops:
            radii = {(c, v): loop_radius(rep, scenario, v, c, loop) for c in controllers for v in variants}
            radii = {k: r for k, r in radii.items() if r is not None}
            if radii and all(r > 1.0 for r in radii.values()):
                out.append(f"On `{scenario}` the {loop} loop is unstable for every analysed controller on every "
                           f"plant (spectral radius {min(radii.values()):.3g} to {max(radii.values()):.3g}): no "
                           "controller can settle it, whatever its law.")
                continue
            for c in controllers:
                mine = {v: r for (cc, v), r in radii.items() if cc == c}
                stable = [v for v, r in mine.items() if r < 1.0]
                if stable and len(stable) < len(mine):
                    law = law_phrase(entries[stable[0]][c])
                    out.append(
                        f"On `{scenario}` the {loop} loop of `{c}`" + (f" ({law})" if law else "") + " is stable "
                        + " and ".join(f"{_phrase(rep, v)} ({mine[v]:.4g})" for v in stable) + " but not "
                        + " or ".join(f"{_phrase(rep, v)} ({mine[v]:.4g})" for v in mine if v not in stable) + ".")
    return out
