"""``ecpid analyze``: the linearised closed loops of a scenario's controllers on each plant."""

from __future__ import annotations

import argparse

from ecpid.cli import common

PLANT_CHOICES = ("mujoco", "ideal", "both")


def table_rows(doc: dict) -> list[list[str]]:
    """One row per controller, plant, operating point and loop (and "all" loops closed)."""
    from ecpid.text import format_number

    rows = []
    for name, controller in doc["controllers"].items():
        for plant, entry in controller["plants"].items():
            if not entry["lti"]:
                gains = entry["gains"]
                stop = (f"diverged at {format_number(gains['diverged_at'])} s" if gains["diverged"]
                        else "ran to the end")
                why = entry.get("not_lti", "not LTI")
                rows.append([name, plant, "run", "-", "not LTI" if why.startswith("time") else "no model",
                             "-", "-", "-", "-", "-", f"{why}; {stop}"])
                continue
            for point in [entry, *entry["segments"]]:
                label = point["operating_point"]["label"]
                loops = dict(point["loops"])
                if len(loops) > 1:
                    loops = {"all": point["all_loops"], **loops}
                for loop, r in loops.items():
                    rows.append([name, plant, label, loop, format_number(r["spectral_radius"]),
                                 "yes" if r["stable"] else "NO", format_number(r["wn"]),
                                 format_number(r["zeta"]), format_number(r.get("gain_margin_db"), missing="inf" if loop != "all" else "-"),
                                 format_number(r.get("phase_margin_deg"), missing="inf" if loop != "all" else "-"),
                                 r.get("note", "")])
    return rows


HEADER = ["controller", "plant", "operating point", "loop", "radius", "stable", "wn (rad/s)", "zeta",
          "GM (dB)", "PM (deg)", "note"]


def cmd_analyze(args) -> int:
    from ecpid.experiment.linear import analysis_document, plants_to_analyze
    from ecpid.files import output_folder, write_json
    from ecpid.experiment.runner import select_controllers
    from ecpid.sim.scenario import load_scenario
    from ecpid.text import layout_table

    def load(plant):
        return load_scenario(args.scenario, [*common.overrides(args), f'plant="{plant}"'], overlays=args.overlay)

    left_out = {}
    if args.plant == "both":  # the plants that exist; an explicit --plant ideal is refused by load
        plants, left_out = plants_to_analyze(load("mujoco"), ("mujoco", "ideal"))
    else:
        plants = [args.plant]
    scenarios = {p: load(p) for p in plants}
    wanted = common.controller_names(args)
    for s in scenarios.values():
        select_controllers(s, wanted)  # a bad name fails before any work
    name = next(iter(scenarios.values())).name
    folder = output_folder(args.out, name)
    doc = analysis_document(scenarios, wanted, left_out=left_out)
    print(f"{name}: linearised closed loops, control period {doc['control_period']:g} s "
          "(radius: spectral radius per control period; GM/PM broken at the actuator, loop alone)")
    for plant, why in left_out.items():
        print(f"plant {plant} left out: {why}")
    print(layout_table(HEADER, table_rows(doc)))
    path = folder / "analysis.json"
    write_json(path, doc)
    print(f"analysis: {path}")
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "analyze", help="linear analysis of every loop: poles, spectral radius, margins",
        description="Linearise each controller's closed loops at the scenario's initial operating "
                    "point and at each setpoint segment's target, on MuJoCo and/or the ideal twin; "
                    "print poles' spectral radius, damping and margins, write DIR/<scenario>/analysis.json.")
    p.add_argument("scenario", metavar="SCENARIO", help="shipped name or path to a .toml")
    p.add_argument("--plant", choices=PLANT_CHOICES, default="both", help="plant(s) to analyse (default: both, those that exist for the model)")
    p.add_argument("--out", default="runs", metavar="DIR", help="output folder (default: runs)")
    p.add_argument("--controllers", metavar="A,B", help="analyse only these controllers")
    common.add_scenario_options(p)
    p.set_defaults(handler=cmd_analyze)
    return p
