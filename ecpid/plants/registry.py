"""MJCF models, their named parameters and the plant adapters the runner drives.

Design notes and definitions: ``docs/design.md`` (section ``ecpid.plants.registry``).
"""

from __future__ import annotations

import copy
import functools
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType

import mujoco

with warnings.catch_warnings():
    # dm_control probes GLFW for on-screen rendering when imported; without a display
    # that probe warns, though mjcf (all we use) never renders.
    warnings.filterwarnings("ignore", message=r".*DISPLAY")
    from dm_control import mjcf

from ecpid.checks import check_finite, check_positive
from ecpid.errors import one_of, suggest
from ecpid.plants import ackermann, pan_tilt
from ecpid.plants.ackermann import CarPlant, ackermann_angles
from ecpid.plants.ideal import IdealCarPlant, IdealPanTiltPlant, IdealPlant, make_ideal_plant
from ecpid.plants.pan_tilt import PanTiltPlant, aim_angles
from ecpid.plants.base import Parameter, Plant
from ecpid.plants.mjcf import MjcfKind, MjcfPlant
from ecpid.resources import models_dir

_KINDS: dict[str, tuple[ModuleType, type[Plant]]] = {
    "ackermann_car": (ackermann, CarPlant),
    "pan_tilt": (pan_tilt, PanTiltPlant),
}

MODEL_NAMES: tuple[str, ...] = tuple(_KINDS)
#: Plant backends: the MJCF rigid-body model, or the paper's equations.
BACKENDS: tuple[str, ...] = ("mujoco", "ideal")

__all__ = [
    "BACKENDS",
    "MODEL_NAMES",
    "CarPlant",
    "IdealCarPlant",
    "IdealPanTiltPlant",
    "IdealPlant",
    "PanTiltPlant",
    "Parameter",
    "Plant",
    "ackermann_angles",
    "aim_angles",
    "build_model",
    "default_timestep",
    "make_plant",
    "model_parameters",
    "parameter_info",
]


def resolve_parameters(
    model: str, spec: Mapping[str, Parameter], params: Mapping[str, float] | None
) -> dict[str, float]:
    """Defaults overridden by ``params``, each validated (a number in its range, or one of a
    choice's names); ``ValueError`` names the culprit."""
    values = {key: p.default for key, p in spec.items()}
    for key, value in (params or {}).items():
        if key not in spec:
            raise ValueError(
                f"unknown {model} parameter '{key}'{suggest(key, spec)}; "
                f"valid parameters: {one_of(spec)}"
            )
        p = spec[key]
        if p.choices is not None:
            if value not in p.choices:
                raise ValueError(f"{key} must be one of {one_of(p.choices)}, got {value!r}")
            values[key] = value
            continue
        value = check_finite(key, value)
        if p.minimum is not None:
            if p.inclusive and value < p.minimum:
                raise ValueError(f"{key} must be >= {p.minimum} {p.unit}, got {value}")
            if not p.inclusive and value <= p.minimum:
                raise ValueError(f"{key} must be > {p.minimum} {p.unit}, got {value}")
        if p.maximum is not None and value >= p.maximum:
            raise ValueError(f"{key} must be < {p.maximum} {p.unit}, got {value}")
        values[key] = value
    return values


def is_model_file(name) -> bool:
    """Whether ``name`` names a user's MJCF file rather than a shipped model."""
    return isinstance(name, (str, Path)) and str(name).endswith(".xml")


def _kind(name: str):
    """``(kind, plant factory)`` of a shipped model name or a user's MJCF file path."""
    if is_model_file(name):
        path = Path(name)
        if not path.is_file():
            raise ValueError(f"no such MJCF file: {path}")
        kind = _mjcf_kind(str(path.resolve()))
        return kind, kind.make
    try:
        return _KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown model '{name}'{suggest(str(name), MODEL_NAMES)}; "
            f"valid models: {one_of(MODEL_NAMES)}, or the path of an MJCF file (.xml)"
        ) from None


def _mjcf_kind(path: str) -> MjcfKind:
    return MjcfKind(path)


def parameter_info(name: str) -> dict[str, Parameter]:
    """Every parameter of model ``name``: default, SI unit, meaning and allowed range."""
    return dict(_kind(name)[0].PARAMETERS)


def model_parameters(name: str) -> dict[str, float]:
    """Default values of the parameters of model ``name`` (units: ``parameter_info``)."""
    return {key: p.default for key, p in _kind(name)[0].PARAMETERS.items()}


def units(name: str) -> dict[str, str]:
    """SI units of the signals and actuators of model ``name`` that have one (``rad``,
    ``m/s``, ``N m``, ...); a name not in it has no unit ecpid knows (a user's sensor)."""
    return dict(_kind(name)[0].UNITS)


def default_timestep(name: str) -> float:
    """The physics timestep (s) model ``name`` is built with unless told otherwise."""
    return _kind(name)[0].TIMESTEP


def _resolve(name: str, params: Mapping[str, float] | None, timestep: float | None):
    module, _ = _kind(name)
    values = resolve_parameters(name, module.PARAMETERS, params)
    step = module.TIMESTEP if timestep is None else check_positive("timestep", timestep)
    return module, values, step


def build_model(
    name: str, params: Mapping[str, float] | None = None, *, timestep: float | None = None
) -> mujoco.MjModel:
    """Compile model ``name`` with ``params`` (defaults for the rest) and ``timestep`` (s).

    Unknown names or parameters and out-of-range values raise ``ValueError``.
    """
    module, values, step = _resolve(name, params, timestep)
    return _compile(module, values, step)


def make_plant(
    name: str,
    params: Mapping[str, float] | None = None,
    *,
    timestep: float | None = None,
    backend: str = "mujoco",
    integrator: str | None = None,
) -> Plant | IdealPlant:
    """Model ``name`` as a plant reset to the default state: the MJCF model in its
    adapter (``backend="mujoco"``) or its ideal-equation twin (``"ideal"``, whose
    ``timestep`` defaults to the authors' control period). Both take the same
    parameter names, validated alike. ``integrator`` picks the twin's Euler update order
    (``ideal.INTEGRATORS``; default ``"euler"`` here, scenarios default to
    ``"semi_implicit"``); the MuJoCo backend has its model's own."""
    if integrator is not None and backend != "ideal":
        raise ValueError("integrator applies to backend 'ideal' only")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend '{backend}'{suggest(str(backend), BACKENDS)}; "
                         f"valid backends: {one_of(BACKENDS)}")
    module, values, step = _resolve(name, params, timestep)
    if backend == "ideal":
        if is_model_file(name):
            raise ValueError(f"the ideal twin exists for {one_of(MODEL_NAMES)} only, not for {name}")
        return make_ideal_plant(name, values, None if timestep is None else step,
                                integrator=integrator or "euler", **getattr(module, "TWIN_OPTIONS", {}))
    return _kind(name)[1](_compile(module, values, step), values)


def scene_plant(plant: Plant | IdealPlant) -> Plant:
    """The MuJoCo adapter whose MJCF bodies draw ``plant`` in a recording's 3D scene:
    the plant itself, or for an ideal twin the MJCF model of the same name and
    parameters (its poses come from ``plant.scene_qpos``)."""
    if isinstance(plant, Plant):
        return plant
    return make_plant(plant.name, plant.params)


def _compile(module, values: dict[str, float], timestep: float) -> mujoco.MjModel:
    """A fresh ``MjModel`` (the caller may change it): a copy of a cached compilation.

    Loading, editing and compiling the MJCF takes 17-27 ms, most of a short run; sweeps
    and tuning build the same model again and again, so the compiled model is kept and
    copied (under 1 ms). A user's MJCF file compiles itself (``MjcfKind``, cached alike).
    """
    if isinstance(module, MjcfKind):
        return module.compile(values, timestep)
    return copy.copy(_compiled(module.__name__, tuple(sorted(values.items())), timestep))


@functools.lru_cache(maxsize=32)
def _compiled(module_name: str, values: tuple[tuple[str, float], ...], timestep: float) -> mujoco.MjModel:
    module = sys.modules[module_name]
    root = mjcf.from_path(str(models_dir() / module.XML))
    module.apply(root, dict(values), timestep)
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
