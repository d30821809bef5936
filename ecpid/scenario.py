"""Scenario files: the one way a run is described, loaded and validated.

A scenario is a TOML file (see ``scenarios/`` and the README's "Scenario files"
section). ``load_scenario`` reads a shipped name or a path, applies ``--set``
overrides, validates everything strictly (unknown keys, wrong types, values out of
range, names that do not exist in the model) and returns a frozen ``Scenario``.
Every problem is a :class:`~ecpid.errors.ConfigError` whose text is one line:
``<file>: <key.path>: <what is allowed>``.
"""

from __future__ import annotations

import json
import math
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ecpid import controllers as _controllers
from ecpid import metrics as _metrics
from ecpid import models as _models
from ecpid.errors import ConfigError, one_of, suggest
from ecpid.resources import scenarios_dir
from ecpid.signals import SIGNAL_TYPES, Signal

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Vector3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class Physics(_Strict):
    """Time stepping: physics timestep (s, default: the model's), control period (s),
    and for ``plant = "ideal"`` the Euler update order (see ``ecpid.models.ideal``)."""

    timestep: PositiveFloat | None = None
    control_period: PositiveFloat
    integrator: Literal["euler", "semi_implicit"] | None = None


class TargetSetpoint(_Strict):
    """Angle (rad) that points the head at the moving target: ``atan2(axis, depth)``."""

    type: Literal["target"]
    axis: Literal["lateral", "vertical"]


Setpoint = Annotated[Union[Signal, TargetSetpoint], Field(discriminator="type")]


class Gains(_Strict):
    """Base PID gains of a loop, shared by every controller unless it overrides them."""

    kp: FiniteFloat
    ki: FiniteFloat
    kd: FiniteFloat


class Loop(_Strict):
    """One feedback loop: a measured signal driving one actuator toward a setpoint.

    ``angle = true`` wraps the error to (-pi, pi] (headings). ``limits`` narrows the
    actuator's range for this loop (for instance the paper's forward-only force).
    """

    measure: str
    actuator: str
    setpoint: Setpoint
    gains: Gains
    angle: bool = False
    limits: Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)] | None = None

    @model_validator(mode="after")
    def _check_limits(self):
        if self.limits is not None and not self.limits[0] < self.limits[1]:
            raise ValueError("limits must be [low, high] with low < high")
        return self


class Target(_Strict):
    """Path of the pan-tilt target in the head's frame: lateral (+y) and vertical (+z), m."""

    lateral: Signal
    vertical: Signal


class ControllerEntry(BaseModel):
    """A named controller: ``kind``, shared options, and per-loop overrides in ``loops``.

    Options are those of the controller class (``ecpid.controllers``); they are
    checked against its signature after parsing.
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    kind: str
    loops: dict[str, dict[str, Any]] = Field(default_factory=dict)

    @property
    def options(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class _LoopDisturbance(_Strict):
    loop: str


class Force(_Strict):
    """External force (N) on ``body`` along ``axis``, in the world or body frame."""

    type: Literal["force"]
    body: str
    axis: Vector3
    frame: Literal["world", "body"] = "world"
    signal: Signal


class Torque(_Strict):
    """External torque (N m) on ``body`` about ``axis``, in the world or body frame."""

    type: Literal["torque"]
    body: str
    axis: Vector3
    frame: Literal["world", "body"] = "world"
    signal: Signal


class JointTorque(_Strict):
    """Generalised force (N m on a hinge) added to ``joint``: the ideal model's torque term."""

    type: Literal["joint_torque"]
    joint: str
    signal: Signal


class SensorNoise(_LoopDisturbance):
    """Zero-mean Gaussian noise of ``std`` added to the loop's measurement."""

    type: Literal["sensor_noise"]
    std: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class ActuatorNoise(_LoopDisturbance):
    """Zero-mean Gaussian noise of ``std`` added to the loop's control before saturation."""

    type: Literal["actuator_noise"]
    std: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class ActuatorOffset(_LoopDisturbance):
    """A signal added to the loop's control before saturation (an input disturbance)."""

    type: Literal["actuator_offset"]
    signal: Signal


class SensorDelay(_LoopDisturbance):
    """The controller sees the measurement ``steps`` control periods late."""

    type: Literal["sensor_delay"]
    steps: Annotated[int, Field(ge=1, le=10_000)]


class ActuatorDelay(_LoopDisturbance):
    """The actuator receives the control ``steps`` control periods late."""

    type: Literal["actuator_delay"]
    steps: Annotated[int, Field(ge=1, le=10_000)]


class Wind(_Strict):
    """Wind velocity (m/s) = ``direction`` (world, normalised) times ``signal``."""

    type: Literal["wind"]
    direction: Vector3
    signal: Signal


class Randomize(_Strict):
    """Draw model parameter ``param`` uniformly from [low, high] (seeded) before the run."""

    type: Literal["randomize"]
    param: str
    low: FiniteFloat
    high: FiniteFloat

    @model_validator(mode="after")
    def _check(self):
        if not self.low <= self.high:
            raise ValueError("low must not exceed high")
        return self


Disturbance = Annotated[
    Union[
        Force, Torque, JointTorque, SensorNoise, ActuatorNoise, ActuatorOffset, SensorDelay,
        ActuatorDelay, Wind, Randomize,
    ],
    Field(discriminator="type"),
]


class Bound(_Strict):
    """Expected range of one metric; ``nan = true`` expects NaN (never rose or settled)."""

    min: FiniteFloat | None = None
    max: FiniteFloat | None = None
    nan: bool = False

    def check(self, value: float | None) -> bool:
        if value is None or math.isnan(value):
            return self.nan
        if self.nan:
            return False
        return (self.min is None or value >= self.min) and (self.max is None or value <= self.max)

    def describe(self) -> str:
        if self.nan:
            return "NaN"
        parts = []
        if self.min is not None:
            parts.append(f">= {self.min:g}")
        if self.max is not None:
            parts.append(f"<= {self.max:g}")
        return " and ".join(parts) or "any"


class ControllerExpectation(BaseModel):
    """Expectations of one controller: ``diverged`` and per-loop metric bounds."""

    model_config = ConfigDict(extra="allow", frozen=True)

    diverged: bool = False

    @property
    def loops(self) -> dict[str, dict[str, Bound]]:
        return dict(self.model_extra or {})


class Scenario(_Strict):
    """A validated scenario. Build with :func:`load_scenario`."""

    name: str
    description: str
    model: str
    plant: Literal["mujoco", "ideal"] = "mujoco"  # MJCF physics, or the paper's equations
    model_params: dict[str, FiniteFloat] = Field(default_factory=dict)
    duration: PositiveFloat
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    physics: Physics
    initial: dict[str, FiniteFloat] = Field(default_factory=dict)
    target: Target | None = None
    loops: Annotated[dict[str, Loop], Field(min_length=1)]
    controllers: Annotated[dict[str, ControllerEntry], Field(min_length=1)]
    disturbances: list[Disturbance] = Field(default_factory=list)
    expect: dict[str, ControllerExpectation] = Field(default_factory=dict)

    # Where it came from, for messages, results and recordings; not keys of the file
    # (``validate`` refuses them there) and not part of the dump.
    source: str = Field(default="<memory>", exclude=True)
    text: str = Field(default="", exclude=True, repr=False)
    overrides: tuple[str, ...] = Field(default=(), exclude=True)
    overlays: tuple[str, ...] = Field(default=(), exclude=True)

    @property
    def control_substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.physics.control_period / self.timestep)

    @property
    def timestep(self) -> float:
        """Physics timestep (s): the scenario's, else the model's default; for the ideal
        plant the control period (one Euler step per control step, as the authors)."""
        if self.physics.timestep is not None:
            return self.physics.timestep
        if self.plant == "ideal":
            return self.physics.control_period
        return _models.default_timestep(self.model)

    @model_validator(mode="after")
    def _resolve_integrator(self):
        # The ideal twin's Euler order defaults to semi-implicit (rates first, then
        # positions): the order consistent with every figure the authors report; classic
        # "euler" makes their reference controller unstable on the pan-tilt. Written into
        # the validated scenario, not left to a code default, so that its dump and the
        # sweep cache keyed by it say which order ran.
        if self.plant == "ideal" and self.physics.integrator is None:
            physics = self.physics.model_copy(update={"integrator": "semi_implicit"})
            object.__setattr__(self, "physics", physics)
        return self


    @property
    def n_control_steps(self) -> int:
        return int(math.floor(self.duration / self.physics.control_period + 1e-9))

    def controller_spec(self, controller: str, loop: str) -> dict[str, Any]:
        """Plain dict for :func:`ecpid.controllers.make_controller` (without seed resolution)."""
        entry = self.controllers[controller]
        gains = self.loops[loop].gains
        spec = {"kind": entry.kind, "kp": gains.kp, "ki": gains.ki, "kd": gains.kd}
        spec.update(entry.options)
        spec.update(entry.loops.get(loop, {}))
        return spec


# ---------------------------------------------------------------------------- loading


def shipped_scenarios() -> dict[str, Path]:
    """Shipped scenario names and their files."""
    # Files starting with "_" are shared bases that scenarios extend, not scenarios.
    return {p.stem: p for p in sorted(scenarios_dir().glob("*.toml")) if not p.name.startswith("_")}


def resolve_path(name_or_path: str) -> Path:
    """A shipped scenario's file, or an existing path; else ConfigError listing names."""
    shipped = shipped_scenarios()
    if name_or_path in shipped:
        return shipped[name_or_path]
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(f"no such scenario file", source=str(path))
        return path
    raise ConfigError(
        f"unknown scenario '{name_or_path}'{suggest(name_or_path, shipped)}; "
        f"shipped scenarios are {one_of(shipped)}, or give a path to a .toml file"
    )


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``key.path=value``; the value is read as TOML (``1``, ``[1,2]``, ``"x"``),
    falling back to a plain string."""
    if "=" not in text:
        raise ConfigError(f"--set expects key.path=value, got '{text}'")
    key, raw = text.split("=", 1)
    path = [p for p in key.strip().split(".")]
    if not all(path):
        raise ConfigError(f"--set expects key.path=value, got '{text}'")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return path, value


def toml_value(value: Any) -> str:
    """``value`` (numbers, strings, bools, lists, dicts) as an inline TOML value: what
    ``parse_override`` reads back, for ``--set`` values, grids and overlays."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            raise ValueError(f"value must be finite, got {value}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise ValueError(f"value of type {type(value).__name__} has no TOML form")


def apply_override(data: dict, path: list[str], value: Any) -> None:
    """Set ``data[path[0]][path[1]]... = value``, creating tables; list items by index."""
    node: Any = data
    for depth, part in enumerate(path[:-1]):
        key: Any = int(part) if isinstance(node, list) and part.isdigit() else part
        try:
            node = node[key] if isinstance(node, list) else node.setdefault(key, {})
        except (IndexError, TypeError, AttributeError):
            raise ConfigError(
                f"cannot set '{'.'.join(path)}': '{'.'.join(path[:depth + 1])}' is not a table"
            ) from None
    last = path[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ConfigError(f"cannot set '{'.'.join(path)}': no such list item")
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ConfigError(f"cannot set '{'.'.join(path)}': its parent is not a table")


def load_scenario(
    name_or_path: str | Path,
    overrides: list[str] | None = None,
    *,
    overlays: list[str | Path] | None = None,
) -> Scenario:
    """Read, overlay, override and validate a scenario; raise ConfigError with one line.

    ``overlays`` are TOML files merged on top of the scenario in order (tables merged,
    the overlay winning), for instance tuned gains from ``ecpid tune``; ``overrides``
    (``key.path=value``) are applied last.
    """
    path = resolve_path(str(name_or_path))
    data, text = _read_with_bases(path, chain=())
    for overlay in overlays or []:
        overlay_path = Path(overlay)
        if not overlay_path.is_file():
            raise ConfigError("no such overlay file", source=str(overlay_path))
        extra, extra_text = _read_toml(overlay_path)
        if "extends" in extra:
            raise ConfigError("an overlay cannot extend a scenario", source=str(overlay_path),
                              key="extends")
        data = _deep_merge(data, extra)
        text = f"{text}\n# ---- overlay {overlay_path.name} ----\n{extra_text}"
    for override in overrides or []:
        key, value = parse_override(override)
        apply_override(data, key, value)
    return validate(data, source=str(path), text=text, overrides=overrides or (),
                    overlays=[str(o) for o in overlays or ()])


def _read_toml(path: Path) -> tuple[dict, str]:
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
        return tomllib.loads(text), text
    except OSError as error:
        raise ConfigError(f"cannot read: {error.strerror}", source=source) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"malformed TOML: {error}", source=source) from None
    except UnicodeDecodeError:
        raise ConfigError("not a UTF-8 text file", source=source) from None


def _read_with_bases(path: Path, chain: tuple[Path, ...]) -> tuple[dict, str]:
    """Read a file and the scenario it ``extends`` (tables merged, the file winning)."""
    data, text = _read_toml(path)
    base_name = data.pop("extends", None)
    if base_name is None:
        return data, text
    if not isinstance(base_name, str):
        raise ConfigError("must be a scenario name or a path", source=str(path), key="extends")
    candidate = path.parent / base_name
    try:
        base_path = candidate if candidate.suffix == ".toml" and candidate.is_file() else resolve_path(base_name)
    except ConfigError as error:
        raise ConfigError(error.message, source=str(path), key="extends") from None
    if base_path.resolve() in chain:
        raise ConfigError("scenarios extend each other in a cycle", source=str(path), key="extends")
    base, base_text = _read_with_bases(base_path, chain + (path.resolve(),))
    merged = _deep_merge(base, data)
    return merged, f"{text}\n# ---- extends {base_path.name} ----\n{base_text}"


def _deep_merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


_PROVENANCE = ("source", "text", "overrides", "overlays")


def validate(data: dict, *, source: str = "<memory>", text: str = "", overrides=(),
             overlays=()) -> Scenario:
    """Validate a scenario given as a plain dict (the parsed TOML); ``source``, ``text``,
    ``overrides`` and ``overlays`` say where it came from."""
    for key in _PROVENANCE:
        if key in data:
            raise ConfigError(f"unknown key '{key}'", source=source, key=key)
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as error:
        raise _config_error(error, source) from None
    scenario = scenario.model_copy(update={"source": source, "text": text,
                                           "overrides": tuple(overrides), "overlays": tuple(overlays)})
    _check_references(scenario)
    return scenario


# ----------------------------------------------------------------- error translation


def _config_error(error: ValidationError, source: str) -> ConfigError:
    first = error.errors()[0]
    loc = [str(part) for part in first["loc"]]
    kind = first["type"]
    if kind == "extra_forbidden":
        parent, name = loc[:-1], loc[-1]
        allowed = _allowed_keys(parent)
        hint = suggest(name, allowed) if allowed else ""
        listing = f"; allowed keys: {', '.join(sorted(allowed))}" if allowed else ""
        return ConfigError(f"unknown key '{name}'{hint}{listing}", source=source,
                           key=".".join(_strip_tags(loc)))
    if kind == "union_tag_invalid":
        ctx = first.get("ctx", {})
        tag = str(ctx.get("tag", ""))
        expected = [e.strip(" '") for e in str(ctx.get("expected_tags", "")).split(",")]
        return ConfigError(
            f"unknown type '{tag}'{suggest(tag, expected)}; allowed: {one_of(expected)}",
            source=source, key=".".join(_strip_tags(loc + ["type"])),
        )
    if kind == "missing":
        return ConfigError("missing required key", source=source, key=".".join(_strip_tags(loc)))
    message = first["msg"]
    if message.startswith("Value error, "):
        message = message[len("Value error, "):]
    return ConfigError(f"{message} (got {first.get('input')!r})", source=source,
                       key=".".join(_strip_tags(loc)))


_DISTURBANCE_TAGS = {"force", "torque", "joint_torque", "sensor_noise", "actuator_noise", "actuator_offset",
                     "sensor_delay", "actuator_delay", "wind", "randomize"}
_SIGNAL_TAGS = {*SIGNAL_TYPES, "target"}


def _strip_tags(loc: list[str]) -> list[str]:
    """Drop pydantic's union-tag entries from a location, leaving the file's key path."""
    out = []
    for i, part in enumerate(loc):
        previous = loc[i - 1] if i else ""
        is_tag = part in (_DISTURBANCE_TAGS | _SIGNAL_TAGS) and (
            previous.isdigit() or previous in {"setpoint", "signal", "lateral", "vertical"}
        )
        if not is_tag:
            out.append(part)
    return out


def _allowed_keys(loc: list[str]) -> set[str]:
    """Field names of the model found at ``loc`` in the Scenario schema (best effort)."""
    node: Any = Scenario
    for part in loc:
        node = _child(node, part)
        if node is None:
            return set()
    node = _unwrap(node)
    if isinstance(node, type) and issubclass(node, BaseModel):
        return {n for n in node.model_fields if n not in _PROVENANCE}
    return set()


def _unwrap(annotation):
    while typing.get_origin(annotation) is Annotated:
        annotation = typing.get_args(annotation)[0]
    if typing.get_origin(annotation) in (Union, getattr(__import__("types"), "UnionType")):
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(options) == 1:
            return _unwrap(options[0])
        return options
    return annotation


def _child(node, part):
    node = _unwrap(node)
    if isinstance(node, list):  # discriminated union: pick the member tagged ``part``
        for option in node:
            option = _unwrap(option)
            tag = getattr(option, "model_fields", {}).get("type")
            if tag is not None and part in typing.get_args(tag.annotation):
                return option
        return None
    if isinstance(node, type) and issubclass(node, BaseModel):
        field = node.model_fields.get(part)
        return field.annotation if field else None
    origin = typing.get_origin(node)
    if origin is dict:
        return typing.get_args(node)[1]
    if origin is list:
        return typing.get_args(node)[0]
    return None


# ------------------------------------------------------------------ cross references


def _check_references(s: Scenario) -> None:
    """Check names that only the model, controllers and metrics know."""

    def fail(key: str, message: str):
        raise ConfigError(message, source=s.source, key=key)

    if s.model not in _models.MODEL_NAMES:
        fail("model", f"unknown model '{s.model}'{suggest(s.model, _models.MODEL_NAMES)}; "
                      f"allowed: {one_of(_models.MODEL_NAMES)}")
    defaults = _models.model_parameters(s.model)
    for name in s.model_params:
        if name not in defaults:
            fail(f"model_params.{name}", f"unknown parameter{suggest(name, defaults)}; "
                                         f"allowed: {one_of(defaults)}")
    for i, d in enumerate(s.disturbances):
        if isinstance(d, Randomize) and d.param not in defaults:
            fail(f"disturbances.{i}.param", f"unknown parameter '{d.param}'"
                                            f"{suggest(d.param, defaults)}; allowed: {one_of(defaults)}")
    if s.plant == "mujoco" and s.physics.integrator is not None:
        fail("physics.integrator", "applies to plant = 'ideal' only (MuJoCo uses the model's integrator)")
    try:
        plant = _models.make_plant(s.model, s.model_params, timestep=s.timestep, backend=s.plant,
                                   integrator=s.physics.integrator)
    except ValueError as error:
        fail("model_params", str(error))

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
        if isinstance(loop.setpoint, TargetSetpoint) and s.target is None:
            fail(f"loops.{name}.setpoint", "a 'target' setpoint needs a [target] table")
    if s.target is not None and not hasattr(plant, "set_target"):
        fail("target", f"model '{s.model}' has no movable target")

    bodies = set(plant.body_names) - {""}
    joints = set(plant.joint_names) - {""}
    for i, d in enumerate(s.disturbances):
        if isinstance(d, _LoopDisturbance) and d.loop not in s.loops:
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

    for cname, entry in s.controllers.items():
        kinds = _controllers.CONTROLLER_KINDS
        if entry.kind not in kinds:
            fail(f"controllers.{cname}.kind", f"unknown kind '{entry.kind}'{suggest(entry.kind, kinds)}; "
                                              f"allowed: {one_of(kinds)}")
        allowed = set(_controllers.controller_options(entry.kind)) - {"dt", "kp", "ki", "kd"}
        for key in entry.options:
            if key not in allowed:
                fail(f"controllers.{cname}.{key}", f"unknown option{suggest(key, allowed)} for kind "
                                                   f"'{entry.kind}'; allowed: {one_of(allowed)}")
        for loop_name, overrides in entry.loops.items():
            if loop_name not in s.loops:
                fail(f"controllers.{cname}.loops.{loop_name}",
                     f"unknown loop{suggest(loop_name, s.loops)}; allowed: {one_of(s.loops)}")
            for key in overrides:
                if key not in allowed | {"kp", "ki", "kd"}:
                    fail(f"controllers.{cname}.loops.{loop_name}.{key}",
                         f"unknown option{suggest(key, allowed)} for kind '{entry.kind}'; "
                         f"allowed: {one_of(allowed | {'kp', 'ki', 'kd'})}")
        for loop_name in s.loops:
            try:  # build once, so a bad value is reported before any simulation
                _controllers.make_controller(s.controller_spec(cname, loop_name),
                                             dt=s.physics.control_period)
            except (ValueError, TypeError) as error:
                fail(f"controllers.{cname}", f"loop '{loop_name}': {error}")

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
                    inner = _config_error(error, s.source)
                    fail(f"expect.{cname}.{loop_name}.{metric}" + (f".{inner.key}" if inner.key else ""),
                         inner.message)


def expectation_bounds(s: Scenario, controller: str) -> dict[str, dict[str, Bound]]:
    """Validated metric bounds of one controller, per loop."""
    expectation = s.expect.get(controller)
    if expectation is None:
        return {}
    return {loop: {m: Bound.model_validate(b) for m, b in bounds.items()}
            for loop, bounds in expectation.loops.items()}
