"""From a scenario file to a validated :class:`~ecpid.sim.schema.Scenario`: the one
way a run is described.

``load_scenario`` reads a shipped name or a path (``sim.loading``), validates the
schema strictly and then every name that only the model, the controllers and the
metrics know. Every problem is a :class:`~ecpid.errors.ConfigError` whose text is one
line: ``<file>: <key.path>: <what is allowed>``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ecpid.analysis import metrics as _metrics
from ecpid.controllers import registry as _controllers
from ecpid.errors import ConfigError, one_of, suggest
from ecpid.plants import registry as _plants
from ecpid.sim.loading import read_scenario, shipped_scenarios
from ecpid.sim.schema import (PROVENANCE, Bound, Env, Force, JointTorque, LoopDisturbance, Randomize, Scenario,
                              TargetSetpoint, Torque, Wind)
from ecpid.sim.schema_errors import config_error


def load_scenario(
    name_or_path: str | Path,
    overrides: Mapping[str, Any] | Sequence[str] | None = None,
    *,
    overlays: Sequence[str | Path] | None = None,
) -> Scenario:
    """Read, overlay, override and validate a scenario; raise ConfigError with one line.

    ``overrides``: ``key.path=value`` texts (the value read as TOML) or a mapping of key
    paths to values, applied last; ``overlays``: TOML files merged on top in order (for
    instance tuned gains from ``ecpid tune``).
    """
    read = read_scenario(name_or_path, overrides, overlays=overlays)
    try:
        return validate(read.data, source=read.source, text=read.text, overrides=read.overrides,
                        overlays=read.overlays)
    except ConfigError as error:
        if error.source != read.source or not (read.overlays or read.overrides):
            raise
        raise _blamed(name_or_path, read, error) from None


def _blamed(name_or_path, read, error: ConfigError) -> ConfigError:
    """``error`` said of what made the scenario invalid: the first overlay (its file) or
    override (``<file>, override KEY=VALUE``: ``--set``, ``--seed``, ``--duration``) after
    which it no longer validates, with that layer's own error; ``error`` itself where the
    file alone does not validate."""
    layers = [(read.overlays[:k], ()) for k in range(len(read.overlays) + 1)]
    layers += [(read.overlays, read.overrides[:m]) for m in range(1, len(read.overrides) + 1)]
    names = [read.source, *read.overlays, *(f"{read.source}, override {text}" for text in read.overrides)]
    for name, (overlays, overrides) in zip(names, layers):
        layer = read_scenario(name_or_path, list(overrides), overlays=list(overlays))
        try:
            validate(layer.data, source=layer.source, text=layer.text, overrides=layer.overrides,
                     overlays=layer.overlays)
        except ConfigError as first:
            return error if name == read.source else ConfigError(first.message, source=name, key=first.key)
    return error


def validate(data: dict, *, source: str = "<memory>", text: str = "", overrides=(),
             overlays=()) -> Scenario:
    """Validate a scenario given as a plain dict (the parsed TOML); ``source``, ``text``,
    ``overrides`` and ``overlays`` say where it came from."""
    for key in PROVENANCE:
        if key in data:
            raise ConfigError(f"unknown key '{key}'", source=source, key=key)
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as error:
        raise config_error(error, source) from None
    path = Path(source)
    folder = str(path.resolve().parent) if path.is_file() else str(Path.cwd())
    scenario = scenario.model_copy(update={"source": source, "text": text, "folder": folder,
                                           "overrides": tuple(overrides), "overlays": tuple(overlays)})
    try:
        timestep = _plants.default_timestep(scenario.model_ref)
    except ValueError as error:
        raise ConfigError(str(error), source=source, key="model") from None
    scenario = scenario.model_copy(update={"model_timestep": timestep,
                                           "units": _plants.units(scenario.model_ref)})
    _check_references(scenario)
    return scenario


def _check_references(s: Scenario) -> None:
    """Check names that only the model, controllers and metrics know."""

    def fail(key: str, message: str):
        raise ConfigError(message, source=s.source, key=key)

    defaults = _plants.model_parameters(s.model_ref)
    for name in s.model_params:
        if name not in defaults:
            fail(f"model_params.{name}", f"unknown parameter{suggest(name, defaults)}; "
                                         f"allowed: {one_of(defaults)}")
    info = _plants.parameter_info(s.model_ref)
    numeric = [name for name, p in info.items() if p.choices is None]
    for i, d in enumerate(s.disturbances):
        if isinstance(d, Randomize) and d.param not in numeric:
            fail(f"disturbances.{i}.param", f"unknown or non-numeric parameter '{d.param}'"
                                            f"{suggest(d.param, numeric)}; allowed: {one_of(numeric)}")
    if s.plant == "mujoco" and s.physics.integrator is not None:
        fail("physics.integrator", "applies to plant = 'ideal' only (MuJoCo uses the model's integrator)")
    try:
        plant = _plants.make_plant(s.model_ref, s.model_params, timestep=s.timestep, backend=s.plant,
                                   integrator=s.physics.integrator)
    except ValueError as error:
        fail("plant" if "ideal twin" in str(error) else "model_params", str(error))

    timestep = plant.timestep
    ratio = s.physics.control_period / timestep
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        fail("physics.control_period",
             f"must be an integer multiple of the physics timestep {timestep:g} s "
             f"(got {s.physics.control_period:g} s, ratio {ratio:g})")
    if s.duration < s.physics.control_period:
        fail("duration", f"must be at least one control period ({s.physics.control_period:g} s)")

    for key in s.initial:
        if key not in plant.initial_state_keys:
            fail(f"initial.{key}", f"unknown initial state{suggest(key, plant.initial_state_keys)}; "
                                   f"allowed: {one_of(plant.initial_state_keys)}")

    actuators_used: dict[str, str] = {}
    for name, loop in s.loops.items():
        if loop.measure not in plant.signals:
            fail(f"loops.{name}.measure", f"unknown signal '{loop.measure}'"
                                          f"{suggest(loop.measure, plant.signals)}; allowed: {one_of(plant.signals)}")
        if loop.actuator not in plant.actuators:
            fail(f"loops.{name}.actuator", f"unknown actuator '{loop.actuator}'"
                                           f"{suggest(loop.actuator, plant.actuators)}; allowed: {one_of(plant.actuators)}")
        if loop.actuator in actuators_used:
            fail(f"loops.{name}.actuator", f"actuator '{loop.actuator}' is already driven by loop "
                                           f"'{actuators_used[loop.actuator]}'")
        actuators_used[loop.actuator] = name
        if loop.limits is None and not all(map(math.isfinite, plant.actuator_range(loop.actuator))):
            fail(f"loops.{name}.limits", f"actuator '{loop.actuator}' has no control range in the model "
                                         "(ctrllimited false): give it a ctrlrange, or give this loop "
                                         "limits = [low, high]")
        if isinstance(loop.setpoint, TargetSetpoint) and s.target is None:
            fail(f"loops.{name}.setpoint", "a 'target' setpoint needs a [target] table")
    if s.target is not None and not hasattr(plant, "set_target"):
        fail("target", f"model '{s.model}' has no movable target")

    bodies = set(plant.body_names) - {""}
    joints = set(plant.joint_names) - {""}
    for i, d in enumerate(s.disturbances):
        if isinstance(d, LoopDisturbance) and d.loop not in s.loops:
            fail(f"disturbances.{i}.loop", f"unknown loop '{d.loop}'{suggest(d.loop, s.loops)}; "
                                           f"allowed: {one_of(s.loops)}")
        if isinstance(d, (Force, Torque)):
            if d.body not in bodies:
                fail(f"disturbances.{i}.body", f"unknown body '{d.body}'{suggest(d.body, bodies)}; "
                                               f"allowed: {one_of(bodies)}")
            if not any(d.axis):
                fail(f"disturbances.{i}.axis", "must not be the zero vector")
        if isinstance(d, JointTorque) and d.joint not in joints:
            fail(f"disturbances.{i}.joint", f"unknown joint '{d.joint}'{suggest(d.joint, joints)}; "
                                            f"allowed: {one_of(joints)}")
        if isinstance(d, Wind) and not any(d.direction):
            fail(f"disturbances.{i}.direction", "must not be the zero vector")

    folder = s.folder
    for cname, entry in s.controllers.items():
        try:
            options = _controllers.controller_options(entry.kind, folder)
        except ValueError as error:
            fail(f"controllers.{cname}.kind", str(error).removeprefix("kind: "))
        if entry.drives is not None:
            _check_multi_loop(s, cname, entry, options, plant, fail)
            continue
        for key in ("observe", "rest"):
            if getattr(entry, key):
                fail(f"controllers.{cname}.{key}", "applies to a multi-loop controller (one with drives = [...])")
        if _controllers.MULTI_LOOP_KEY in options:
            fail(f"controllers.{cname}", f"kind '{entry.kind}' drives several loops: name them with "
                                         f"drives = [...] (of {one_of(s.loops)})")
        gains = {g for g in _controllers.GAINS if g in options}
        allowed = set(options) - set(_controllers.GAINS)
        for key in entry.options:
            if key not in allowed:
                fail(f"controllers.{cname}.{key}", f"unknown option{suggest(key, allowed)} for kind "
                                                   f"'{entry.kind}'; allowed: {one_of(allowed)}")
        for loop_name, overrides in entry.loops.items():
            if loop_name not in s.loops:
                fail(f"controllers.{cname}.loops.{loop_name}",
                     f"unknown loop{suggest(loop_name, s.loops)}; allowed: {one_of(s.loops)}")
            for key in overrides:
                if key not in allowed | gains:
                    fail(f"controllers.{cname}.loops.{loop_name}.{key}",
                         f"unknown option{suggest(key, allowed | gains)} for kind '{entry.kind}'; "
                         f"allowed: {one_of(allowed | gains)}")
        for loop_name in s.loops:
            try:  # build once, so a bad value is reported before any simulation
                _controllers.make_controller(s.controller_spec(cname, loop_name),
                                             dt=s.physics.control_period, search_path=folder)
            except (ValueError, TypeError) as error:
                fail(f"controllers.{cname}", f"loop '{loop_name}': {error}")

    check_env_table(s, s.env, plant, lambda key, message: fail(f"env.{key}", message))

    metric_names = set(_metrics.STEP_METRICS) | set(_metrics.TRACKING_METRICS)
    for cname, expectation in s.expect.items():
        if cname not in s.controllers:
            fail(f"expect.{cname}", f"unknown controller{suggest(cname, s.controllers)}; "
                                    f"allowed: {one_of(s.controllers)}")
        for loop_name, bounds in expectation.loops.items():
            if loop_name not in s.loops:
                fail(f"expect.{cname}.{loop_name}", f"unknown loop{suggest(loop_name, s.loops)}; "
                                                    f"allowed: {one_of(s.loops)} or 'diverged'")
            if not isinstance(bounds, dict):
                fail(f"expect.{cname}.{loop_name}", "must be a table of metric bounds")
            for metric, bound in bounds.items():
                if metric not in metric_names:
                    fail(f"expect.{cname}.{loop_name}.{metric}",
                         f"unknown metric{suggest(metric, metric_names)}; allowed: {one_of(metric_names)}")
                try:
                    Bound.model_validate(bound)
                except ValidationError as error:
                    inner = config_error(error, s.source, Bound)  # its keys are the allowed ones
                    fail(f"expect.{cname}.{loop_name}.{metric}" + (f".{inner.key}" if inner.key else ""),
                         inner.message)



def check_env_table(s: Scenario, env: Env, plant, fail) -> None:
    """The names of an ``[env]`` table (or of ``make_env``'s arguments, given as one)
    against the scenario and its plant; ``fail(key, message)`` with ``key`` inside the
    table (``observe.0``, ``controllers.speed``)."""
    for i, signal in enumerate(env.observe):
        if signal not in plant.signals:
            fail(f"observe.{i}", f"unknown signal '{signal}'{suggest(signal, plant.signals)}; "
                                 f"the plant's signals: {one_of(plant.signals)}")
    for loop, entry in env.controllers.items():
        if loop not in s.loops:
            fail(f"controllers.{loop}", f"unknown loop{suggest(loop, s.loops)}; allowed: {one_of(s.loops)}")
        if entry not in s.controllers:
            fail(f"controllers.{loop}", f"unknown controller '{entry}'{suggest(entry, s.controllers)}; "
                                        f"allowed: {one_of(s.controllers)}")
        drives = s.controllers[entry].drives
        if drives is not None:
            missing = [d for d in drives if env.controllers.get(d) != entry]
            if missing:
                fail(f"controllers.{loop}", f"'{entry}' drives {', '.join(map(repr, drives))} together: "
                                            f"leave {', '.join(map(repr, missing))} to it as well")
    if env.controllers and all(loop in env.controllers for loop in s.loops):
        fail("controllers", "every loop is left to a controller: the agent would have no action")


def _check_multi_loop(s: Scenario, cname: str, entry, options: dict, plant, fail) -> None:
    """A multi-loop controller's ``drives``, ``observe``, ``rest`` and options."""
    where = f"controllers.{cname}"
    if _controllers.MULTI_LOOP_KEY not in options:
        fail(f"{where}.drives", f"kind '{entry.kind}' is a single-loop controller (its class takes no "
                                "drives); leave drives out")
    for i, loop in enumerate(entry.drives):
        if loop not in s.loops:
            fail(f"{where}.drives.{i}", f"unknown loop '{loop}'{suggest(loop, s.loops)}; allowed: {one_of(s.loops)}")
        if loop in entry.drives[:i]:
            fail(f"{where}.drives.{i}", f"loop '{loop}' is listed twice")
    for i, signal in enumerate(entry.observe):
        if signal not in plant.signals:
            fail(f"{where}.observe.{i}", f"unknown signal '{signal}'{suggest(signal, plant.signals)}; "
                                         f"the plant's signals: {one_of(plant.signals)}")
    undriven = [loop for loop in s.loops if loop not in entry.drives]
    if undriven and entry.rest is None:
        fail(f"{where}.rest", f"loops {one_of(undriven)} are not driven: name the single-loop "
                              "controller that drives them with rest = \"...\"")
    if entry.rest is not None:
        if not undriven:
            fail(f"{where}.rest", "every loop is driven by this controller: leave rest out")
        singles = [n for n, e in s.controllers.items() if e.drives is None]
        if entry.rest not in singles:
            fail(f"{where}.rest", f"unknown single-loop controller '{entry.rest}'{suggest(entry.rest, singles)}; "
                                  f"allowed: {one_of(singles)}")
    if entry.loops:
        fail(f"{where}.loops", "per-loop options apply to single-loop controllers; a multi-loop "
                               "controller's options are its table's")
    # Its own keyword arguments: kp, ki and kd too, which reach it from its table (no loop's).
    allowed = set(options) - set(_controllers.RUNNER_OPTIONS)
    for key in entry.options:
        if key not in allowed:
            fail(f"{where}.{key}", f"unknown option{suggest(key, allowed)} for kind '{entry.kind}'; "
                                   f"allowed: {one_of(allowed)}")
    if options.get("linear_model") is _controllers.REQUIRED:
        return  # built only with its linear model, by the runner, which reports a bad value
    try:  # build once (without its design), so a bad value is reported before any simulation
        _controllers.make_controller(s.multi_loop_spec(cname), dt=s.physics.control_period, search_path=s.folder)
    except (ValueError, TypeError) as error:
        fail(where, str(error))
