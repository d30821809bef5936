"""Any MJCF model as a plant: a user's robot, driven in the model's own terms.

Signals are ``joint:NAME`` (position of a hinge or slide, rad or m), ``joint_rate:NAME``
(its velocity) and ``sensor:NAME`` (a scalar ``<sensor>``, recomputed after each control
step so it describes the state now); actuators are the model's ``<actuator>`` elements,
their ``ctrlrange`` the limits. Parameters are ``body_mass:BODY`` (kg; the body's
inertia scales with it) and ``joint_damping:JOINT`` / ``joint_armature:JOINT``.
"""

from __future__ import annotations

import copy
import functools
import hashlib
from collections.abc import Callable, Mapping
from pathlib import Path
from xml.etree import ElementTree

import mujoco

from ecpid.plants.base import Parameter, Plant

_SCALAR_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


class MjcfKind:
    """What the plant registry needs of a model kind, for one MJCF file: its parameters,
    default timestep, compilation with parameters, and the plant class."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.XML = str(self.path)
        base = _load(str(self.path), _digest(self.path))
        self.TIMESTEP = float(base.opt.timestep)
        self.PARAMETERS = _parameters(base)
        self.UNITS = _units(base)
        self.name = self.path.stem

    def compile(self, values: Mapping[str, float], timestep: float) -> mujoco.MjModel:
        """A fresh ``MjModel`` of the file with ``values`` written in and ``timestep`` (s)."""
        model = copy.copy(_load(str(self.path), _digest(self.path)))
        model.opt.timestep = timestep
        for key, value in values.items():
            what, _, name = key.partition(":")
            if what == "body_mass":
                body = model.body(name).id
                old = float(model.body_mass[body])
                model.body_mass[body] = value
                if old > 0.0:  # the same shape, denser or lighter: inertia scales with mass
                    model.body_inertia[body] *= value / old
            elif what == "joint_damping":
                model.dof_damping[model.joint(name).dofadr[0]] = value
            elif what == "joint_armature":
                model.dof_armature[model.joint(name).dofadr[0]] = value
        return model

    def make(self, model: mujoco.MjModel, values: Mapping[str, float]) -> "MjcfPlant":
        plant = MjcfPlant(model, values, name=self.name)
        plant.units = self.UNITS
        return plant


def _units(model: mujoco.MjModel) -> dict[str, str]:
    """SI units of the signals and actuators of ``model`` where the model says them: a
    hinge's position and rate (rad, rad/s), a slide's (m, m/s), and a motor's control on
    a hinge (N m) or a slide (N), joint position and velocity sensors; other sensors and
    actuators have no unit ecpid knows."""
    units: dict[str, str] = {}
    kinds = {int(mujoco.mjtJoint.mjJNT_HINGE): ("rad", "rad/s", "N m"),
             int(mujoco.mjtJoint.mjJNT_SLIDE): ("m", "m/s", "N")}
    for j in range(model.njnt):
        joint = model.joint(j)
        if joint.name and int(joint.type[0]) in kinds:
            position, rate, _ = kinds[int(joint.type[0])]
            units[f"joint:{joint.name}"], units[f"joint_rate:{joint.name}"] = position, rate
    for s in range(model.nsensor):
        sensor = model.sensor(s)
        sensed = {int(mujoco.mjtSensor.mjSENS_JOINTPOS): 0, int(mujoco.mjtSensor.mjSENS_JOINTVEL): 1}
        if sensor.name and int(sensor.type[0]) in sensed:
            joint_type = int(model.jnt_type[sensor.objid[0]])
            if joint_type in kinds:
                units[f"sensor:{sensor.name}"] = kinds[joint_type][sensed[int(sensor.type[0])]]
    for a in range(model.nu):
        actuator = model.actuator(a)
        is_motor = (int(actuator.trntype[0]) == int(mujoco.mjtTrn.mjTRN_JOINT)
                    and int(actuator.gaintype[0]) == int(mujoco.mjtGain.mjGAIN_FIXED)
                    and int(actuator.biastype[0]) == int(mujoco.mjtBias.mjBIAS_NONE))
        joint_type = int(model.jnt_type[actuator.trnid[0]]) if is_motor else None
        if actuator.name and joint_type in kinds:
            units[actuator.name] = kinds[joint_type][2]
    return units


def model_files(path: str | Path) -> list[Path]:
    """The files an MJCF model is built from: ``path``, the files it includes (and they
    include), and the other files its elements name (meshes, height fields, textures),
    each where it exists beside the file that names it, the model's folder or the
    compiler's asset folders; what a cache of results must be keyed by."""
    main = Path(path).resolve()
    found, queue = [main], [main]
    while queue:
        current = queue.pop()
        try:
            root = ElementTree.parse(current).getroot()
        except (OSError, ElementTree.ParseError):
            continue  # loading the model says what is wrong with it
        folders = [current.parent, main.parent]
        for compiler in root.iter("compiler"):
            folders += [main.parent / compiler.get(key) for key in ("assetdir", "meshdir", "texturedir")
                        if compiler.get(key)]
        for element in root.iter():
            name = element.get("file")
            if not name:
                continue
            for folder in folders:
                candidate = (folder / name).resolve()
                if candidate.is_file() and candidate not in found:
                    found.append(candidate)
                    if element.tag in ("include", "model"):
                        queue.append(candidate)
    return found


def _digest(path: Path) -> str:
    """The file's content hash: a changed file is compiled (and cached) anew."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as error:
        raise ValueError(f"cannot read MJCF file {path}: {error.strerror}") from None


@functools.lru_cache(maxsize=16)
def _load(path: str, digest: str) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_path(path)
    except ValueError as error:  # MuJoCo's own message: the element and line at fault, on several lines
        said = "; ".join(line.strip() for line in str(error).splitlines() if line.strip()) or "cannot compile"
        raise ValueError(f"MuJoCo cannot load {path}: {said.replace(':;', ':')}") from None


def _names(model: mujoco.MjModel, count: int, get) -> list[str]:
    return [get(i).name for i in range(count) if get(i).name]


def _parameters(model: mujoco.MjModel) -> dict[str, Parameter]:
    params: dict[str, Parameter] = {}
    for name in _names(model, model.nbody, model.body):
        if name != "world":
            params[f"body_mass:{name}"] = Parameter(float(model.body(name).mass[0]), "kg",
                                                    f"mass of body '{name}'", 0.0)
    for j in range(model.njnt):
        joint = model.joint(j)
        if joint.name and int(joint.type[0]) in _SCALAR_JOINTS:
            dof = int(joint.dofadr[0])
            params[f"joint_damping:{joint.name}"] = Parameter(
                float(model.dof_damping[dof]), "N m s/rad", f"damping of joint '{joint.name}'", 0.0,
                inclusive=True)
            params[f"joint_armature:{joint.name}"] = Parameter(
                float(model.dof_armature[dof]), "kg m^2", f"armature of joint '{joint.name}'", 0.0,
                inclusive=True)
    return params


class MjcfPlant(Plant):
    """A user's MJCF model: signals, actuators and initial state named in its own terms
    (module docstring). ``[initial]`` keys are a scalar joint's name (position) or
    ``joint:NAME`` / ``joint_rate:NAME``."""

    def __init__(self, model: mujoco.MjModel, params: Mapping[str, float], *, name: str):
        self.name = name
        self.actuators = tuple(_names(model, model.nu, model.actuator))
        joints = [model.joint(j) for j in range(model.njnt)]
        self._joints = {j.name: j for j in joints if j.name and int(j.type[0]) in _SCALAR_JOINTS}
        sensors = [model.sensor(s) for s in range(model.nsensor)]
        self._sensors = {s.name: int(s.adr[0]) for s in sensors if s.name and int(s.dim[0]) == 1}
        self.signals = (*(f"joint:{j}" for j in self._joints), *(f"joint_rate:{j}" for j in self._joints),
                        *(f"sensor:{s}" for s in self._sensors))
        self.initial_state_keys = (*self._joints, *(f"joint:{j}" for j in self._joints),
                                   *(f"joint_rate:{j}" for j in self._joints))
        super().__init__(model, params)
        self._forward_after_step = False  # set once a sensor is read: sensors need mj_forward
        for joint in self._joints:
            self._readers[f"joint:{joint}"] = self._qpos_reader(joint)
            self._readers[f"joint_rate:{joint}"] = self._qvel_reader(joint)

    def reader(self, signal: str) -> Callable[[], float]:
        if signal.startswith("sensor:") and signal[len("sensor:"):] in self._sensors:
            self._forward_after_step = True
            return functools.partial(self.data.sensordata.item, self._sensors[signal[len("sensor:"):]])
        return super().reader(signal)

    def step(self, nstep: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=nstep)
        if self._forward_after_step:  # mj_step leaves sensordata one substep old
            mujoco.mj_forward(self.model, self.data)

    @property
    def batchable(self) -> bool:
        """As MuJoCo alone steps while no sensor is read (``Plant.batchable``)."""
        return not self._forward_after_step and type(self)._bounds is Plant._bounds

    def _apply_initial(self, state: dict[str, float]) -> None:
        data = self.data
        for key, value in state.items():
            what, _, joint = key.rpartition(":")
            if what == "joint_rate":
                data.qvel[int(self._joints[joint].dofadr[0])] = value
            else:
                data.qpos[int(self._joints[joint].qposadr[0])] = value

    def initial_state(self, given: Mapping[str, float]) -> dict[str, float]:
        """Only the keys ``given`` (checked): the others keep the model's own ``qpos0``."""
        full = super().initial_state(given)
        return {key: full[key] for key in given}

    def insane(self) -> str | None:
        if not self._state_finite():
            return f"state is not finite at t={self.data.time:.4g} s"
        return None
