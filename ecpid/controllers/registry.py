"""Controller kinds and building them from plain mappings (a scenario's ``[controllers.x]``).

A kind is a built-in name (``pid``, ``ecpidunn``, ``lqr``, ``policy``), a name an installed package registers
in the entry-point group ``ecpid.controllers``, or ``module:Class``, imported with the
scenario file's folder first on ``sys.path``. A spec is ``{"kind": <kind>, <option>:
<value>, ...}``; the options are the class's keyword arguments (all but ``dt``, which
the runner passes). Problems are ``ValueError`` whose text starts with the key at fault.
"""

from __future__ import annotations

import functools
import importlib.metadata
import inspect
import sys
from collections.abc import Mapping
from pathlib import Path

from ecpid.controllers.ecpidunn import ECPIDUNN
from ecpid.controllers.imports import import_module_from, is_import_path
from ecpid.controllers.lqr import LQR
from ecpid.controllers.pid import PID
from ecpid.controllers.policy import Policy
from ecpid.errors import one_of, suggest

#: The kinds ecpid ships, and their classes.
CONTROLLER_KINDS: dict[str, type] = {"pid": PID, "ecpidunn": ECPIDUNN, "lqr": LQR, "policy": Policy}

#: Where installed packages register controller kinds (``name = "module:Class"``).
ENTRY_POINT_GROUP = "ecpid.controllers"

#: Default value listed by :func:`controller_options` for an option that has none.
REQUIRED = inspect.Parameter.empty

#: The loop gains a scenario passes to classes whose signature takes them.
GAINS = ("kp", "ki", "kd")

#: The option a multi-loop class takes (``[controllers.X] drives = [...]``): the loops it drives.
MULTI_LOOP_KEY = "drives"

#: Options the runner passes, not a scenario: a multi-loop class whose signature takes
#: ``linear_model`` gets the plant's linearisation at the scenario's initial operating
#: point (``analysis.linearize.Linearization``), ``None`` when it is only checked; one
#: whose signature takes ``search_path`` gets the folder its files are found in (the
#: scenario's, as for a ``module:Class`` kind).
RUNNER_OPTIONS = ("drives", "observe", "linear_model", "search_path")


def installed_kinds() -> dict[str, str]:
    """Kinds registered by installed packages: name -> ``module:Class``."""
    return {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def available_kinds() -> dict[str, str]:
    """Every kind a scenario can name without an import path: name -> where it comes from."""
    kinds = {name: f"built in ({cls.__module__}:{cls.__name__})" for name, cls in CONTROLLER_KINDS.items()}
    kinds.update((name, f"installed ({target})") for name, target in installed_kinds().items()
                 if name not in kinds)
    return kinds


def controller_class(kind, search_path: str | Path | None = None) -> type:
    """The class of ``kind``; ``search_path`` is the folder a ``module:Class`` kind is
    imported from first (a scenario's folder). ``ValueError`` says what is wrong."""
    if isinstance(kind, str) and kind in CONTROLLER_KINDS:
        return CONTROLLER_KINDS[kind]
    if isinstance(kind, str) and ":" in kind:
        cls = _import_class(kind, search_path)
    else:
        installed = installed_kinds()
        if not isinstance(kind, str) or kind not in installed:
            names = [*CONTROLLER_KINDS, *installed]
            raise ValueError(f"kind: unknown controller kind {kind!r}{suggest(str(kind), names)}; "
                             f"allowed: {one_of(names)}, or 'module:Class'")
        try:
            cls = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)[kind].load()
        except Exception as error:  # a broken plugin is bad input, not a crash
            raise ValueError(f"kind: cannot load installed kind '{kind}' ({installed[kind]}): "
                             f"{type(error).__name__}: {error}") from None
    _check_controller_class(kind, cls)
    return cls


def _import_class(kind: str, search_path: str | Path | None) -> type:
    module_name, _, class_name = kind.partition(":")
    if not is_import_path(kind):
        raise ValueError(f"kind: '{kind}' is not 'module:Class'")
    try:
        module = import_module_from(module_name, search_path)
    except ValueError as error:
        raise ValueError(f"kind: {error}") from None
    cls = getattr(module, class_name, None)
    if not isinstance(cls, type):
        classes = sorted(n for n, v in vars(module).items() if isinstance(v, type) and not n.startswith("_"))
        raise ValueError(f"kind: module '{module_name}' has no class '{class_name}'"
                         f"{suggest(class_name, classes)}; its classes: {one_of(classes)}")
    return cls


def kind_source(kind: str, search_path: str | Path | None = None) -> Path | None:
    """The file that defines a user's ``module:Class`` or installed kind (what a cache of
    results must also be keyed by); None for the built-in kinds."""
    if kind in CONTROLLER_KINDS:
        return None
    module = sys.modules.get(controller_class(kind, search_path).__module__)
    file = getattr(module, "__file__", None)
    return Path(file) if file else None


def option_sources(kind: str, options: Mapping, search_path: str | Path | None = None) -> dict[str, Path]:
    """Files a controller of ``kind`` reads because of its ``options`` (a policy's file),
    by name: what its class's ``sources(options, search_path)`` says, none if it has none."""
    sources = getattr(controller_class(kind, search_path), "sources", None)
    return dict(sources(options, search_path)) if callable(sources) else {}


def _check_controller_class(kind: str, cls: type) -> None:
    for method in ("update", "reset"):
        if not callable(getattr(cls, method, None)):
            raise ValueError(f"kind: '{kind}' is not a controller: class {cls.__name__} has no "
                             f"{method}() method (see ecpid.controllers.base.Controller)")
    try:
        parameters = inspect.signature(cls).parameters
    except (TypeError, ValueError):
        raise ValueError(f"kind: '{kind}': cannot read the signature of {cls.__name__}") from None
    if "dt" not in parameters and not any(p.kind is p.VAR_KEYWORD for p in parameters.values()):
        raise ValueError(f"kind: '{kind}' is not a controller: {cls.__name__}() takes no dt "
                         "(the control period, s)")


def _parameters(kind, search_path=None) -> dict[str, inspect.Parameter]:
    return dict(_class_parameters(controller_class(kind, search_path)))


@functools.lru_cache(maxsize=64)
def _class_parameters(cls) -> dict[str, inspect.Parameter]:
    # inspect.signature costs about 0.25 ms a class; a sweep builds thousands of controllers.
    parameters = inspect.signature(cls).parameters
    return {name: p for name, p in parameters.items()
            if name != "dt" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}


def controller_options(kind: str, search_path: str | Path | None = None) -> dict[str, object]:
    """Option name -> default for ``kind`` (``REQUIRED`` where there is none)."""
    return {name: p.default for name, p in _parameters(kind, search_path).items()}


def controller_option_types(kind: str, search_path: str | Path | None = None) -> dict[str, str]:
    """Option name -> type annotation as written in the class signature (a string)."""
    return {name: str(p.annotation) for name, p in _parameters(kind, search_path).items()}


def _check_kind_of_value(name: str, value, default) -> None:
    """ValueError unless ``value`` is of the kind its option's ``default`` is: a number (not
    a bool or text, which a constructor's ``float`` would take as 1 or parse) for a gain or
    a numeric default, a bool for a bool default. Other options are their class's to check."""
    numeric = name in GAINS or (isinstance(default, (int, float)) and not isinstance(default, bool))
    if numeric and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise ValueError(f"{name}: must be a number (got {value!r})")
    if isinstance(default, bool) and not isinstance(value, bool):
        raise ValueError(f"{name}: must be true or false (got {value!r})")


def make_controller(spec: Mapping, *, dt: float, search_path: str | Path | None = None):
    """Build the controller ``spec`` describes, with control period ``dt`` (s); the
    gains ``kp``/``ki``/``kd`` are passed only if the class takes them.

    Raises ValueError naming the offending key for a missing or unknown kind, an unknown
    or missing option, or an invalid value (an exception from a user class's constructor
    is reported with its type and message).
    """
    if not isinstance(spec, Mapping):
        raise ValueError(f"controller spec must be a mapping, got {type(spec).__name__}")
    options = dict(spec)
    if "kind" not in options:
        raise ValueError(f"kind: missing; allowed: {one_of(CONTROLLER_KINDS)}, or 'module:Class'")
    kind = options.pop("kind")
    cls = controller_class(kind, search_path)
    parameters = _parameters(kind, search_path)
    for gain in GAINS:  # a loop's gains reach only classes that take them
        if gain not in parameters:
            options.pop(gain, None)
    if "search_path" in parameters and "search_path" not in options:  # files beside the scenario
        options["search_path"] = None if search_path is None else str(search_path)
    for key in options:
        if key == "dt":
            raise ValueError(f"dt: not a controller option for kind '{kind}'; the control "
                             "period comes from the scenario")
        if key not in parameters:
            raise ValueError(f"{key}: unknown option for kind '{kind}'{suggest(str(key), parameters)}; "
                             f"allowed: {one_of(parameters)}")
    for name, p in parameters.items():
        if p.default is REQUIRED and name not in options:
            raise ValueError(f"{name}: missing, required for kind '{kind}'")
    for name, value in options.items():
        _check_kind_of_value(name, value, parameters[name].default)
    if kind in CONTROLLER_KINDS:
        return cls(**options, dt=dt)
    try:
        return cls(**options, dt=dt)
    except Exception as error:  # a user class's own check, or its bug: one line, not a traceback
        raise ValueError(f"{cls.__name__}(...) raised {type(error).__name__}: {error}") from None
