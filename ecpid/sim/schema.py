"""The scenario schema: pydantic models of every table of a scenario file.

Frozen and strict: unknown keys are errors, and so is a value of the wrong type, which
pydantic's strict mode never converts (an integer is a number, but "3" and true are not).
Units are SI, angles in radians. Loading, cross-references against the model and error
messages live in ``sim.scenario``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StrictStr, model_serializer, model_validator

from ecpid.checks import check_folder_name
from ecpid.sim.profiles import Signal

#: Keys of a Scenario that say where it came from; never keys of a file.
PROVENANCE = ("source", "text", "overrides", "overlays", "model_timestep", "folder", "units")

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Vector3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class Physics(_Strict):
    """Time stepping: physics timestep (s, default: the model's), control period (s),
    and for ``plant = "ideal"`` the Euler update order (see ``ecpid.plants.ideal``)."""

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
    checked against its signature after parsing. A multi-loop controller names the
    loops it ``drives`` (in the order of its arrays), the plant signals it ``observe``s
    besides their measurements, and the single-loop controller entry that drives the
    ``rest`` of the loops (required when it does not drive them all).
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    kind: str
    loops: dict[str, dict[str, Any]] = Field(default_factory=dict)
    drives: Annotated[list[StrictStr], Field(min_length=1)] | None = None
    observe: list[StrictStr] = Field(default_factory=list)
    rest: StrictStr | None = None

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # The multi-loop keys at their defaults are left out of dumps, so the sweep store
        # and tuning fingerprints of single-loop entries read as before they existed.
        dump = handler(self)
        if isinstance(dump, dict):
            for key, default in (("drives", None), ("observe", []), ("rest", None)):
                if dump.get(key, default) == default:
                    dump.pop(key, None)
        return dump

    @property
    def options(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class LoopDisturbance(_Strict):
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


class SensorNoise(LoopDisturbance):
    """Zero-mean Gaussian noise of ``std`` added to the loop's measurement."""

    type: Literal["sensor_noise"]
    std: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class ActuatorNoise(LoopDisturbance):
    """Zero-mean Gaussian noise of ``std`` added to the loop's control before saturation."""

    type: Literal["actuator_noise"]
    std: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class ActuatorOffset(LoopDisturbance):
    """A signal added to the loop's control before saturation (an input disturbance)."""

    type: Literal["actuator_offset"]
    signal: Signal


class SensorDelay(LoopDisturbance):
    """The controller sees the measurement ``steps`` control periods late."""

    type: Literal["sensor_delay"]
    steps: Annotated[int, Field(ge=1, le=10_000)]


class ActuatorDelay(LoopDisturbance):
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


class Metrics(_Strict):
    """How the metrics read the traces. ``error_sampling``: ``"control"`` takes the error
    the controller reads, ``setpoint(t_k) - measured(t_k)``; ``"after_step"`` the
    authors' notebook's, ``setpoint(t_k) - measured(t_{k+1})`` (see
    ``ecpid.experiment.metrics``)."""

    error_sampling: Literal["control", "after_step"] = "control"


NonNegativeFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class EnvReward(_Strict):
    """Weights of an environment's reward (``ecpid.envs``): per step, minus ``error``
    times the sum over the agent's loops of the squared error over the loop's setpoint
    range, minus ``effort`` times the sum of the squared applied command over the loop's
    command limit (the larger of ``|low|`` and ``|high|``)."""

    error: NonNegativeFloat = 1.0
    effort: NonNegativeFloat = 0.01


class Env(_Strict):
    """What an agent gets of the scenario as an environment (``ecpid.make_env``): the
    loops left to named controller entries (``controllers = { loop = "entry" }``; the
    others are the agent's action), the plant signals it observes after the loops' own
    ``[setpoint, measurement, error]`` (``observe``), and the reward's weights."""

    observe: list[StrictStr] = Field(default_factory=list)
    controllers: dict[str, StrictStr] = Field(default_factory=dict)
    reward: EnvReward = Field(default_factory=EnvReward)


class Bound(_Strict):
    """Expected range of one metric; ``nan = true`` expects NaN (never rose or settled)."""

    min: FiniteFloat | None = None
    max: FiniteFloat | None = None
    nan: bool = False

    @model_validator(mode="after")
    def _possible(self) -> "Bound":
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"impossible bound: min {self.min:g} is above max {self.max:g}")
        if self.nan and (self.min is not None or self.max is not None):
            raise ValueError("impossible bound: nan = true expects no value, so it takes no min or max")
        return self

    def check(self, value: float | None) -> bool:
        if value is None or math.isnan(value):
            return self.nan
        if self.nan:
            return False
        return (self.min is None or value >= self.min) and (self.max is None or value <= self.max)

    def describe(self) -> str:
        if self.nan:
            return "never (nan = true)"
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


def _output_name(value: str) -> str:
    """A scenario's name, which names its output folder."""
    try:
        return check_folder_name("name", value)
    except ValueError:
        raise ValueError("must be a plain folder name, as it names the run's output folder") from None


class Scenario(_Strict):
    """A validated scenario. Build with :func:`load_scenario`."""

    name: Annotated[str, AfterValidator(_output_name)]
    description: str
    model: str
    plant: Literal["mujoco", "ideal"] = "mujoco"  # MJCF physics, or the paper's equations
    model_params: dict[str, FiniteFloat | StrictStr] = Field(default_factory=dict)  # str: a choice
    duration: PositiveFloat
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    physics: Physics
    initial: dict[str, FiniteFloat] = Field(default_factory=dict)
    target: Target | None = None
    loops: Annotated[dict[str, Loop], Field(min_length=1)]
    controllers: Annotated[dict[str, ControllerEntry], Field(min_length=1)]
    disturbances: list[Disturbance] = Field(default_factory=list)
    metrics: Metrics = Field(default_factory=Metrics)
    env: Env = Field(default_factory=Env)
    expect: dict[str, ControllerExpectation] = Field(default_factory=dict)

    # Where it came from, for messages, results and recordings; not keys of the file
    # (``validate`` refuses them there) and not part of the dump.
    source: str = Field(default="<memory>", exclude=True)
    text: str = Field(default="", exclude=True, repr=False)
    overrides: tuple[str, ...] = Field(default=(), exclude=True)
    overlays: tuple[str, ...] = Field(default=(), exclude=True)
    # The model's default physics timestep (s), filled in by validation from the plant
    # registry, so the schema needs no model.
    model_timestep: float | None = Field(default=None, exclude=True)
    # The scenario file's folder (absolute), where a user model and a ``module:Class``
    # controller are found; filled in by validation.
    folder: str | None = Field(default=None, exclude=True)
    # SI units of the model's signals and actuators (``rad``, ``N m``; none for what the
    # model does not say), for table headers; filled in by validation.
    units: dict[str, str] = Field(default_factory=dict, exclude=True, repr=False)

    @property
    def model_ref(self) -> str:
        """What the plant registry builds: a shipped model's name, or a user's MJCF file
        (``model`` ending in ``.xml``) resolved against the scenario's folder."""
        if self.model.endswith(".xml") and self.folder is not None:
            return str(Path(self.folder) / self.model)
        return self.model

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
        if self.model_timestep is None:
            raise ValueError("the scenario was not validated (use ecpid.load_scenario)")
        return self.model_timestep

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

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # ``metrics`` at its default is left out of dumps, so the sweep cache and tuning
        # fingerprints of every scenario written before the table existed stay the same.
        # ``env`` shapes environments only, never a run's numbers: it is left out too, so a
        # scenario's [env] table changes neither (both are keyed by what a run depends on).
        dump = handler(self)
        if isinstance(dump, dict):
            if self.metrics == Metrics():
                dump.pop("metrics", None)
            dump.pop("env", None)
        return dump

    @property
    def n_control_steps(self) -> int:
        return int(math.floor(self.duration / self.physics.control_period + 1e-9))

    def controller_spec(self, controller: str, loop: str) -> dict[str, Any]:
        """Plain dict for :func:`ecpid.controllers.registry.make_controller` (network seed
        not resolved: ``experiment.runner.controller_spec``)."""
        entry = self.controllers[controller]
        gains = self.loops[loop].gains
        spec = {"kind": entry.kind, "kp": gains.kp, "ki": gains.ki, "kd": gains.kd}
        spec.update(entry.options)
        spec.update(entry.loops.get(loop, {}))
        return spec

    def multi_loop_spec(self, controller: str) -> dict[str, Any]:
        """Plain dict for :func:`ecpid.controllers.registry.make_controller` of a
        multi-loop controller: its kind, options, ``drives`` and ``observe``."""
        entry = self.controllers[controller]
        return {"kind": entry.kind, **entry.options, "drives": list(entry.drives),
                "observe": list(entry.observe)}

    def drivers(self, controller: str) -> dict[str, tuple[str, bool]]:
        """Per loop, the controller entry that drives it in a run of ``controller`` and
        whether that entry is a multi-loop one: the entry itself, or for a multi-loop
        entry, itself on the loops it drives and its ``rest`` on the others."""
        entry = self.controllers[controller]
        if entry.drives is None:
            return {loop: (controller, False) for loop in self.loops}
        return {loop: (controller, True) if loop in entry.drives else (entry.rest, False) for loop in self.loops}
