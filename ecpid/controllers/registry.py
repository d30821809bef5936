"""Build controllers from plain mappings such as a scenario file's ``[controllers.x]`` table.

A spec is ``{"kind": <kind>, <option>: <value>, ...}``; the options are the keyword
arguments of the kind's class (all but ``dt``, which the runner passes). TOML arrays are
accepted wherever a tuple is expected.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping

from ecpid.controllers.base import Controller
from ecpid.controllers.ecpidunn import ECPIDUNN
from ecpid.controllers.pid import PID
from ecpid.errors import one_of, suggest

#: Controller kinds a spec can name, and their classes.
CONTROLLER_KINDS: dict[str, type[Controller]] = {"pid": PID, "ecpidunn": ECPIDUNN}

#: Default value listed by :func:`controller_options` for an option that has none.
REQUIRED = inspect.Parameter.empty


def _controller_class(kind) -> type[Controller]:
    try:
        return CONTROLLER_KINDS[kind]
    except (KeyError, TypeError):
        raise ValueError(f"kind: unknown controller kind {kind!r}{suggest(str(kind), CONTROLLER_KINDS)}; "
                         f"allowed: {one_of(CONTROLLER_KINDS)}") from None


def _parameters(kind) -> dict[str, inspect.Parameter]:
    parameters = inspect.signature(_controller_class(kind)).parameters
    return {name: p for name, p in parameters.items() if name != "dt"}


def controller_options(kind: str) -> dict[str, object]:
    """Option name -> default for ``kind`` (``REQUIRED`` where there is none)."""
    return {name: p.default for name, p in _parameters(kind).items()}


def controller_option_types(kind: str) -> dict[str, str]:
    """Option name -> type annotation as written in the class signature (a string)."""
    return {name: str(p.annotation) for name, p in _parameters(kind).items()}


def make_controller(spec: Mapping, *, dt: float) -> Controller:
    """Build the controller ``spec`` describes, with control period ``dt`` (s).

    Raises ValueError naming the offending key for a missing or unknown kind, an unknown
    or missing option, or an invalid value.
    """
    if not isinstance(spec, Mapping):
        raise ValueError(f"controller spec must be a mapping, got {type(spec).__name__}")
    options = dict(spec)
    if "kind" not in options:
        raise ValueError(f"kind: missing; allowed: {one_of(CONTROLLER_KINDS)}")
    kind = options.pop("kind")
    parameters = _parameters(kind)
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
    return CONTROLLER_KINDS[kind](**options, dt=dt)
