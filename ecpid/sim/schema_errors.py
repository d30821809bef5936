"""Pydantic validation errors as one-line ConfigErrors naming the file's key path."""

from __future__ import annotations

import types
import typing
from typing import Annotated, Any, Union

from pydantic import BaseModel, ValidationError

from ecpid.errors import ConfigError, one_of, suggest
from ecpid.sim.profiles import SIGNAL_TYPES
from ecpid.sim.schema import PROVENANCE, Scenario

def config_error(error: ValidationError, source: str, root: type[BaseModel] = Scenario) -> ConfigError:
    """The first error of ``error`` as a one-line ConfigError naming the key path in
    ``source``; ``root`` is the model validated (for the allowed keys of a table)."""
    errors = error.errors()
    # An unknown key first: a misspelt key also makes the key it meant "missing".
    first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc = [str(part) for part in first["loc"]]
    kind = first["type"]
    if kind == "extra_forbidden":
        parent, name = loc[:-1], loc[-1]
        allowed = _allowed_keys(parent, root)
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
    if kind == "union_tag_not_found":  # a table of a union without its ``type``
        tags = _tags(loc, root)
        listing = f"; allowed: {one_of(tags)}" if tags else ""
        return ConfigError(f"missing required key{listing}", source=source,
                           key=".".join(_strip_tags(loc + ["type"])))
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


def _allowed_keys(loc: list[str], root: type[BaseModel]) -> set[str]:
    """Field names of the model found at ``loc`` in the ``root`` schema (best effort)."""
    node: Any = root
    for part in loc:
        node = _child(node, part)
        if node is None:
            return set()
    node = _unwrap(node)
    if isinstance(node, type) and issubclass(node, BaseModel):
        return {n for n in node.model_fields if n not in PROVENANCE}
    return set()


def _tags(loc: list[str], root: type[BaseModel]) -> list[str]:
    """The ``type`` tags of the discriminated union at ``loc`` in the ``root`` schema."""
    node: Any = root
    for part in loc:
        node = _child(node, part)
        if node is None:
            return []
    node = _unwrap(node)
    tags = []
    for member in node if isinstance(node, list) else []:
        field = getattr(member, "model_fields", {}).get("type")
        if field is not None:
            tags += typing.get_args(field.annotation)
    return sorted(tags)


def _unwrap(annotation):
    """The model or container type under ``Annotated`` and ``Optional``; a union's members
    as a flat list (a union of unions, as a setpoint's signals and target, flattened)."""
    while typing.get_origin(annotation) is Annotated:
        annotation = typing.get_args(annotation)[0]
    if typing.get_origin(annotation) in (Union, types.UnionType):
        options = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(options) == 1:
            return _unwrap(options[0])
        flat = []
        for option in options:
            unwrapped = _unwrap(option)
            flat += unwrapped if isinstance(unwrapped, list) else [option]
        return flat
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
