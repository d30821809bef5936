"""The linear analysis of a scenario's loops: every controller on the scenario's plant,
at its initial operating point and at each setpoint segment's target.

:func:`analyze` returns plain data (the ``analysis.json`` document's per-plant part);
no printing here. Design notes and definitions: ``docs/design.md`` (section
``ecpid.experiment.linear``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ecpid.analysis import linear
from ecpid.analysis.linearize import SETTLE_S, Linearization, operating_point
from ecpid.experiment.metrics import segment_bounds
from ecpid.angles import wrap_angle
from ecpid.controllers.ecpidunn import ECPIDUNN
from ecpid.controllers.pid import PID
from ecpid.errors import one_of
from ecpid.plants import registry as _plants
from ecpid.sim.plan import Plan
from ecpid.sim.profiles import Constant
from ecpid.experiment.runner import (build_controllers, make_run_plant, resolved_model_params, run_scenario,
                                     select_controllers)



@dataclass
class OperatingPoint:
    """Where a plant is linearised: a label, the control step it stands for, the
    initial-state values set, the linearisation, and the loops whose setpoint target
    could not be set (``{loop: target}``: their measure is no initial-state key, such as
    a user model's ``sensor:NAME``; they stay at the initial value)."""

    label: str
    step: int
    state: dict[str, float]
    lin: Linearization
    unset: dict[str, float] = field(default_factory=dict)


def initial_state(scenario, plant) -> dict[str, float]:
    """The plant's state after the scenario's ``[initial]``, as ``reset`` keywords: every
    initial-state key that is also a signal, read back. A key that is not a signal is an
    alias of one (a user model's bare joint name ``elbow`` stands for ``joint:elbow``),
    set through the signal's key."""
    plant.reset(**scenario.initial)
    return {k: float(plant.reader(k)()) for k in plant.initial_state_keys if k in plant.signals}


def operating_points(scenario, plant, observed=()) -> list[OperatingPoint]:
    """The initial state, then each setpoint segment's target (loops that step set their
    measured state to the target; the others keep the initial value); duplicates once.
    ``observed`` signals (of multi-loop controllers) are outputs after the loops'."""
    dt = scenario.physics.control_period
    loops = list(scenario.loops.values())
    plan = Plan(scenario, plant)
    initial = initial_state(scenario, plant)
    measured = [float(plant.reader(loop.measure)()) for loop in loops]
    points: list[tuple[str, int, dict[str, float], dict[str, float]]] = [("initial", 0, initial, {})]
    starts = sorted({start for name in scenario.loops for start, _ in (segment_bounds(scenario, name) or [])})
    for k in starts:
        state, unset = dict(initial), {}
        for i, (name, loop) in enumerate(scenario.loops.items()):
            if segment_bounds(scenario, name) is None:
                continue
            target = float(plan.setpoint[i, k])
            if loop.measure in state:
                state[loop.measure] = target
            elif not math.isclose(target, measured[i], rel_tol=1e-9, abs_tol=1e-12):
                unset[name] = target
        points.append((f"segment at {k * dt:g} s", k, state, unset))
    out, seen = [], []
    actuators = [loop.actuator for loop in loops]
    signals = [loop.measure for loop in loops]
    for label, k, state, unset in points:
        if (state, unset) in seen:
            continue
        seen.append((state, unset))
        lin = operating_point(plant, state, actuators, signals, scenario.control_substeps, dt,
                              settle=SETTLE_S[scenario.plant], observed=tuple(observed))
        out.append(OperatingPoint(label, k, state, lin, unset))
    return out


def controller_law(controller, dt: float, amplitude: float) -> tuple[linear.System | None, dict]:
    """The controller as a discrete linear system (None when it is not LTI) and what
    the analysis says about it: its law, and for EC-PIDUNN reference mode the static
    slope and the size of the quadratic term at the error ``amplitude``."""
    if isinstance(controller, PID):
        note = {"law": f"PID ({controller.preset}): kp {controller.kp:g}, ki {controller.ki:g}, "
                       f"kd {controller.kd:g}, derivative filter Tf {controller.derivative_filter:g} s",
                "exact": True}
        if controller.anti_windup != "none" or controller.derivative_on != "error":
            note["note"] = ("linear part: anti-windup inactive below the limits; derivative on "
                            "the measurement equals derivative on the error with the setpoint held")
        return linear.pid_system(controller.kp, controller.ki, controller.kd, dt,
                                 controller.derivative_filter), note
    if isinstance(controller, ECPIDUNN) and controller.mode == "reference":
        k = controller.kp + controller.ki * dt / controller.tau + controller.kd * controller.tau / dt
        controller.reset()
        controller.update(0.0, 0.0)
        h = controller.signals[6:9]  # rho_p, rho_i, rho_d: the network's h at e = 0
        q = float(h[0] + h[1] * dt / controller.tau + h[2] * controller.tau / dt)
        controller.reset()
        note = {"law": f"EC-PIDUNN reference: static slope Kp0 + Ki0 dt/tau + Kd0 tau/dt = {k:.6g}",
                "exact": False, "slope": k, "quadratic": q, "error_amplitude": amplitude,
                "quadratic_ratio": abs(q) * amplitude / abs(k) if k else None}
        return linear.static_gain(k), note
    if isinstance(controller, ECPIDUNN):
        return None, {"law": "EC-PIDUNN (paper): the network rewrites the gains every step: "
                             "time-varying, not LTI", "exact": False, "not_lti": NOT_LTI["time_varying"]}
    own = getattr(getattr(controller, "controller", controller), "state_space", None)
    if own is not None:  # a user's class that says what it is: (A, B, C, D) from the error to u
        system = linear.System(*(np.asarray(x, dtype=float) for x in own()))
        return system, {"law": f"{_kind_name(controller)}: its own state space (order {system.order})",
                        "exact": True}
    return None, {"law": f"{_kind_name(controller)}: no linear model known to ecpid (it has those of "
                         "its PIDs, EC-PIDUNN's reference law and any class with state_space()), so "
                         "not analysed as LTI", "exact": False, "not_lti": NOT_LTI["unknown"]}


def _kind_name(controller) -> str:
    """``module:Class`` of a controller (the user's class, not the loop's adapter)."""
    cls = type(getattr(controller, "controller", controller))
    return f"{cls.__module__}:{cls.__qualname__}"


#: Why a controller has no poles or margins (a law's ``not_lti``).
NOT_LTI = {"time_varying": "time-varying gains", "unknown": "no linear model known"}


def _amplitudes(scenario, plant) -> list[float]:
    """Per loop, the largest distance of the setpoint from the initial measurement."""
    plan = Plan(scenario, plant)
    plant.reset(**scenario.initial)
    out = []
    for i, loop in enumerate(scenario.loops.values()):
        y0 = plant.reader(loop.measure)()
        d = plan.setpoint[i] - y0
        if loop.angle:
            d = np.array([wrap_angle(x) for x in d])
        out.append(float(np.max(np.abs(d))) if d.size else 0.0)
    return out


def loop_analysis(point: OperatingPoint, blocks: list[linear.Block], names: list[str], *,
                  margins: bool = True) -> dict:
    """Poles, radius, wn, zeta of all loops closed and of each loop alone (its controller
    alone; a multi-loop controller driving that loop only), and each loop's margins
    broken at its actuator (alone, and with the others closed)."""
    A, B, C, dt = point.lin.A, point.lin.B, point.lin.C, point.lin.dt
    loops = len(names)
    all_poles = np.linalg.eigvals(linear.closed_loop(A, B, C, blocks))
    out = {"operating_point": {"label": point.label, "time": point.step * dt, "state": point.state,
                               "measured": dict(zip(names, map(float, point.lin.y0[:loops]))),
                               "trim": dict(zip(names, map(float, point.lin.u0))),
                               "states": len(point.lin.states), "removed_states": point.lin.removed,
                               "targets_not_set": dict(point.unset)},
           "all_loops": linear.summarize(all_poles, dt), "loops": {}}
    open_poles = np.linalg.eigvals(A) if A.size else np.zeros(0)
    for i, name in enumerate(names):
        block = next(b for b in blocks if i in b.outputs)
        alone = {"controllers": [block], "active": [i]}
        closed = np.linalg.eigvals(linear.closed_loop(A, B, C, **alone))
        own = block.system
        reference = np.concatenate([open_poles, np.linalg.eigvals(own.A) if own.order else []])
        moved, unmoved = linear.moved_poles(closed, reference)
        if len(moved):
            entry = linear.summarize(moved, dt, unmoved)
        else:  # closing the loop changes nothing: report the loop's closed loop as it is
            entry = linear.summarize(closed, dt)
            entry["note"] = "the loop moves no pole here: no authority at this operating point"
        if name in point.unset:
            entry["note"] = "; ".join(filter(None, [entry.get("note"), (
                f"target {point.unset[name]:g} not set (its measure is no initial-state key): "
                "linearised at the initial value")]))
        if not margins:
            out["loops"][name] = entry
            continue
        entry.update(linear.margins(*linear.closed_loop(A, B, C, broken=i, **alone), dt))
        if len(names) > 1:
            entry["with_others_closed"] = linear.margins(*linear.closed_loop(A, B, C, blocks, broken=i), dt)
        out["loops"][name] = entry
    return out


def gains_along_run(scenario, name: str) -> dict:
    """A time-varying controller's effective gains along its simulated run: first
    value, range, and where the run stopped."""
    result = run_scenario(scenario, [name])
    run = result.runs[name]
    n = run.steps_done
    loops = {}
    for loop, trace in run.loops.items():
        entry = {}
        for g in ("kp", "ki", "kd"):
            if g not in trace.internal_names:
                continue
            values = trace.internals[:n, trace.internal_names.index(g)]
            good = values[np.isfinite(values)]
            entry[g] = {"first": float(values[0]) if n else None,
                        "min": float(good.min()) if good.size else None,
                        "max": float(good.max()) if good.size else None}
        loops[loop] = entry
    return {"diverged": bool(run.diverged), "diverged_at": run.diverged_at, "reason": run.reason,
            "loops": loops}


def analyze(scenario, controllers=None, *, margins: bool = True) -> dict:
    """The linear analysis of ``controllers`` (default: all) on the scenario's plant:
    ``{controller: {"lti", "laws", "loops", "all_loops", "operating_point", "segments"}}``
    for LTI controllers (the top-level loops at the initial operating point, one entry
    per further segment target in ``segments``), ``{"lti": False, "laws", "gains"}``
    otherwise. ``margins=False`` leaves the gain and phase margins out (faster)."""
    names = select_controllers(scenario, controllers)
    plant = make_run_plant(scenario, resolved_model_params(scenario))
    loop_names = list(scenario.loops)
    amplitudes = _amplitudes(scenario, plant)
    # The outputs: the loops' measured signals, then every signal a multi-loop controller observes.
    observed = list(dict.fromkeys(signal for name in names for signal in scenario.controllers[name].observe))
    points = operating_points(scenario, plant, observed)
    out = {}
    for name in names:
        blocks, notes = controller_blocks(scenario, name, amplitudes, observed)
        entry = {"laws": notes}
        if any(b is None for b in blocks):
            entry["lti"] = False
            why = next(note["not_lti"] for note in notes.values() if "not_lti" in note)
            entry["not_lti"] = why
            entry["note"] = (("not LTI: the gains change every step with the network's output"
                              if why == NOT_LTI["time_varying"] else
                              f"not analysed as LTI: ecpid has no linear model of "
                              f"{scenario.controllers[name].kind}") +
                             ", so no poles or margins; its run instead (with the gains kp, ki, kd "
                             "along it where the controller logs them)")
            entry["gains"] = gains_along_run(scenario, name)
        else:
            entry["lti"] = True
            analysed = [loop_analysis(p, blocks, loop_names, margins=margins) for p in points]
            entry.update(analysed[0])
            entry["segments"] = analysed[1:]
        out[name] = entry
    return out


def controller_blocks(scenario, name: str, amplitudes: list[float], observed: list[str]):
    """The blocks (``analysis.linear.Block``; None where a controller is not LTI) of a
    run of controller ``name`` and the law of each loop: one single-loop controller per
    loop, or a multi-loop one on its loops (its ``state_space()``, if it has one) and its
    ``rest`` on the others. Outputs: the loops' measured signals, then ``observed``."""
    dt = scenario.physics.control_period
    loop_names = list(scenario.loops)
    built = build_controllers(scenario, name)
    blocks, notes, done = [], {}, set()
    for i, (loop, controller) in enumerate(zip(loop_names, built)):
        if getattr(controller, "drives", None) is None:
            system, notes[loop] = controller_law(controller, dt, amplitudes[i])
            blocks.append(None if system is None else linear.Block(system, (i,), (i,)))
            continue
        if id(controller) in done:
            notes[loop] = notes[controller.drives[0]]
            continue
        done.add(id(controller))
        driven = tuple(loop_names.index(d) for d in controller.drives)
        rows = driven + tuple(len(loop_names) + observed.index(o) for o in controller.observe)
        state_space = getattr(getattr(controller, "controller", controller), "state_space", None)
        if state_space is None:
            blocks.append(None)
            notes[loop] = {"law": f"{_kind_name(controller)}: a multi-loop controller without "
                                  "state_space(): not analysed as LTI", "exact": False,
                           "not_lti": NOT_LTI["unknown"]}
            continue
        matrices = [np.asarray(x, dtype=float) for x in state_space()]
        blocks.append(linear.Block(linear.System(*matrices), rows, driven))
        notes[loop] = {"law": f"{type(controller).__name__} of loops {', '.join(controller.drives)}"
                              f"{' seeing ' + ', '.join(controller.observe) if controller.observe else ''}: "
                              f"state space of order {matrices[0].shape[0]}", "exact": True}
    return blocks, notes


#: Small-amplitude check: the initial offset of each loop's measurement (rad, or
#: relative to max(1, |y0|) in the loop's units) and the run's length in time constants
#: of the predicted radius, within [SMALL_MIN_S, SMALL_MAX_S] seconds.
SMALL_OFFSET = 1e-3
SMALL_TIME_CONSTANTS = 5.0
SMALL_MIN_S, SMALL_MAX_S = 3.0, 120.0
#: The "early" motion: over this many first steps (a fast unstable mode has saturated
#: within ten).
SMALL_FIRST_STEPS = 3


def small_amplitude(scenario, controller: str, point: dict, radius: float | None = None) -> dict:
    """Simulate ``controller`` from operating point ``point`` (an analysis entry's
    ``operating_point``; ``radius``, its predicted spectral radius, sets the length)
    with each loop's measurement offset by a small amount, the setpoints held there and
    no disturbances. The error's motion ``|e_{k+1} - e_k|`` (relative to the offset;
    a loop without integral action settles at an offset, which is not growth) over the
    run's last tenth, divided by that over its first steps, is ``growth``: above 1 the
    motion grew, as that of an unstable linear loop does (up to the limits)."""
    dt = scenario.physics.control_period
    if radius is not None and radius > 0.0 and radius != 1.0:
        duration = SMALL_TIME_CONSTANTS * dt / abs(math.log(radius))
    else:
        duration = SMALL_MAX_S
    duration = min(max(duration, SMALL_MIN_S, scenario.duration), SMALL_MAX_S)
    initial = dict(point["state"])
    loops, offsets = {}, []
    for name, loop in scenario.loops.items():
        y0 = point["measured"][name]
        offset = SMALL_OFFSET * (1.0 if loop.angle else max(1.0, abs(y0)))
        offsets.append(offset)
        if loop.measure in initial:
            initial[loop.measure] = initial[loop.measure] + offset
        loops[name] = loop.model_copy(update={"setpoint": Constant(type="constant", value=y0)})
    variant = scenario.model_copy(update={"loops": loops, "initial": initial, "disturbances": [],
                                          "duration": duration, "expect": {}})
    run = run_scenario(variant, [controller]).runs[controller]
    n = run.steps_done
    motion = np.max([np.abs(np.diff(run.loops[name].error[:n])) / off
                     for name, off in zip(scenario.loops, offsets)], axis=0)
    first = SMALL_FIRST_STEPS
    early = float(np.max(motion[:first])) if motion.size else 0.0
    late = float(np.max(motion[-max(1, n // 10):])) if motion.size else 0.0
    growth = math.inf if run.diverged else late / early if early > 0.0 else None
    return {"duration": duration, "diverged": bool(run.diverged), "early": early, "late": late,
            "growth": growth}


def worst_radius(entry: dict) -> float | None:
    """The largest all-loops spectral radius over an LTI entry's operating points."""
    if not entry.get("lti"):
        return None
    radii = [entry["all_loops"]["spectral_radius"]] + [s["all_loops"]["spectral_radius"]
                                                        for s in entry.get("segments", [])]
    return max(radii)


__all__ = ["NOT_LTI", "OperatingPoint", "analyze", "analysis_document", "controller_law", "gains_along_run",
           "initial_state", "loop_analysis", "operating_points", "plants_to_analyze", "small_amplitude",
           "worst_radius", "SETTLE_S"]


def plants_to_analyze(scenario, wanted: Sequence[str]) -> tuple[list[str], dict[str, str]]:
    """Which of the ``wanted`` plants (``"mujoco"``, ``"ideal"``) exist for the scenario's
    model, and why each other one is left out (``{plant: reason}``): the ideal twin
    exists for the shipped models only."""
    kept, left_out = [], {}
    for plant in wanted:
        if plant == "ideal" and _plants.is_model_file(scenario.model_ref):
            left_out[plant] = (f"no ideal twin: it exists for {one_of(_plants.MODEL_NAMES)} only, "
                               f"not for {scenario.model}")
        else:
            kept.append(plant)
    return kept, left_out


def analysis_document(scenarios: dict, controllers=None, *, left_out: dict[str, str] | None = None) -> dict:
    """The ``analysis.json`` document of one scenario loaded for each plant
    (``{plant: Scenario}``): ``controllers.<name>.plants.<plant>`` is :func:`analyze`'s
    entry for that controller; ``left_out`` (``{plant: reason}``, from
    :func:`plants_to_analyze`) says which plants were not analysed and why."""
    first = next(iter(scenarios.values()))
    doc = {"scenario": first.name, "control_period": first.physics.control_period,
           "seed": first.seed, "overrides": list(first.overrides),
           "plants": {p: {"integrator": s.physics.integrator, "timestep": s.timestep}
                      for p, s in scenarios.items()},
           "left_out": dict(left_out or {}),
           "controllers": {}}
    for plant, scenario in scenarios.items():
        for name, entry in analyze(scenario, controllers).items():
            doc["controllers"].setdefault(name, {"kind": scenario.controllers[name].kind, "plants": {}})
            doc["controllers"][name]["plants"][plant] = entry
    return doc
