"""Reading scenario files: shipped names, TOML, ``extends`` bases, overlays and
``key.path=value`` overrides, merged into one plain dict for validation."""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from ecpid.errors import ConfigError, one_of, suggest
from ecpid.resources import scenarios_dir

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
            raise ConfigError("a folder, not a scenario file" if path.is_dir() else "no such scenario file",
                              source=str(path))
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


def scenario_name(scenario) -> str:
    """``scenario``, a shipped name or a file path, as text; ConfigError on argument
    ``scenario`` for anything else (a loaded Scenario: a study's workers load it
    themselves, from its name or file, with the study's overrides)."""
    if isinstance(scenario, str | Path):
        return str(scenario)
    raise ConfigError(f"must be a shipped scenario's name or a file path (got {type(scenario).__name__}"
                      + ("; give its file, scenario.source, and the changes as overrides" if
                         hasattr(scenario, "source") else "") + ")", argument="scenario")


def check_list(argument: str, value, what: str) -> None:
    """ConfigError on ``argument`` if ``value`` is one string or number where a list of
    ``what`` is expected (a string would be taken character by character)."""
    if isinstance(value, str | int | float):
        raise ConfigError(f"must be a list of {what} (got {value!r}; give [{value!r}])", argument=argument)


def toml_value(value: Any) -> str:
    """``value`` (numbers, strings, bools, lists, dicts) as an inline TOML value: what
    ``parse_override`` reads back, for ``--set`` values, grids and overlays; numpy's
    scalars and arrays as Python's numbers and lists."""
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):  # np.float64(2.0), np.linspace(...),
        value = value.tolist()  # known by name: the command line's parser is built without numpy
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            raise ValueError(f"must be finite (got {value})")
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


class ScenarioSource(NamedTuple):
    """A scenario as read, before validation: the merged dict and where it came from."""

    data: dict
    source: str
    text: str
    overrides: tuple[str, ...]
    overlays: tuple[str, ...]


def override_texts(overrides: Mapping[str, Any] | Sequence[str] | None) -> list[str]:
    """Overrides as ``key.path=value`` texts: from such texts, or from a mapping of key
    paths to Python values (written as TOML)."""
    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        texts = []
        for key, value in overrides.items():
            try:
                texts.append(f"{key}={toml_value(value)}")
            except ValueError as error:  # NaN, a value with no TOML form: said of its key
                raise ConfigError(str(error), key=str(key)) from None
        return texts
    if isinstance(overrides, str):
        raise ConfigError(f"overrides must be a list of key.path=value texts or a mapping, "
                          f"got the string {overrides!r}")
    return [str(o) for o in overrides]


def read_scenario(
    name_or_path: str | Path,
    overrides: Mapping[str, Any] | Sequence[str] | None = None,
    *,
    overlays: Sequence[str | Path] | None = None,
) -> ScenarioSource:
    """Read a scenario with its bases, then merge ``overlays`` (TOML files, in order, the
    overlay winning) and apply ``overrides`` (last); ConfigError with one line."""
    texts = override_texts(overrides)
    check_list("overlays", str(overlays) if isinstance(overlays, Path) else overlays, "files")
    path = resolve_path(str(name_or_path))
    data, text = _read_with_bases(path, chain=())
    for overlay in overlays or []:
        overlay_path = Path(overlay)
        if not overlay_path.is_file():
            raise ConfigError("a folder, not an overlay file" if overlay_path.is_dir() else "no such overlay file",
                              source=str(overlay_path))
        extra, extra_text = read_toml(overlay_path)
        if "extends" in extra:
            raise ConfigError("an overlay cannot extend a scenario", source=str(overlay_path),
                              key="extends")
        data = _deep_merge(data, extra)
        text = f"{text}\n# ---- overlay {overlay_path.name} ----\n{extra_text}"
    for override in texts:
        key, value = parse_override(override)
        _check_named_entry(data, key, str(path))
        apply_override(data, key, value)
    _check_new_entries(data, str(path))
    return ScenarioSource(data, str(path), text, tuple(texts), tuple(str(o) for o in overlays or ()))


#: What a new entry of a named table must say, and so what one lacking it is not.
_ENTRY_KEY = {"loops": "measure", "controllers": "kind"}


def _check_new_entries(data: dict, source: str) -> None:
    """A loop or controller without its ``measure`` or ``kind`` whose name is close to
    another's is a misspelt table header (``[controllers.pid_tunned.loops.pan]``), not a
    new entry: say so, not that the key is missing."""
    for table, required in _ENTRY_KEY.items():
        entries = data.get(table)
        if not isinstance(entries, dict):
            continue
        complete = [n for n, e in entries.items() if isinstance(e, dict) and required in e]
        for name, entry in entries.items():
            hint = suggest(name, complete) if isinstance(entry, dict) and required not in entry else ""
            if hint:
                raise ConfigError(f"no {NAMED_TABLES[table]} '{name}' in this scenario{hint}; a new one needs its "
                                  f"{required}", source=source, key=f"{table}.{name}")


#: Tables of named entries, and what one entry is called in messages.
NAMED_TABLES = {"loops": "loop", "controllers": "controller"}


def _check_named_entry(data: dict, key: list[str], source: str) -> None:
    """An override inside a loop or controller the scenario does not have is a typo (or
    a wrong scenario), not a new entry: say so and list the entries. A whole new entry
    is still one override of its table (``loops.NAME={...}``)."""
    what = NAMED_TABLES.get(key[0])
    if what is None or len(key) < 3:
        return
    entries = data.get(key[0])
    entries = entries if isinstance(entries, dict) else {}
    if key[1] not in entries:
        raise ConfigError(f"no {what} '{key[1]}' in this scenario{suggest(key[1], entries)}; its "
                          f"{key[0]} are {one_of(entries)} (a new {what} is set as one table: "
                          f"{key[0]}.{key[1]}={{...}})", source=source, key=".".join(key))


def read_toml(path: Path) -> tuple[dict, str]:
    """A TOML file's table and text; ConfigError naming the file if it cannot be read."""
    source = str(path)
    try:
        # utf-8-sig: the byte-order mark some editors put first is not TOML (tomllib
        # refuses it as "Invalid statement" at 1:1), and says nothing.
        text = path.read_text(encoding="utf-8-sig")
        return tomllib.loads(text), text
    except OSError as error:
        raise ConfigError(f"cannot read: {error.strerror}", source=source) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"malformed TOML: {error}", source=source) from None
    except UnicodeDecodeError:
        raise ConfigError("not a UTF-8 text file", source=source) from None


def _read_with_bases(path: Path, chain: tuple[Path, ...]) -> tuple[dict, str]:
    """Read a file and the scenario it ``extends`` (tables merged, the file winning)."""
    data, text = read_toml(path)
    base_name = data.pop("extends", None)
    if base_name is None:
        return data, text
    if not isinstance(base_name, str):
        raise ConfigError("must be a scenario name or a path", source=str(path), key="extends")
    base_path = _base_path(base_name, path)
    if base_path.resolve() in chain:
        raise ConfigError("scenarios extend each other in a cycle", source=str(path), key="extends")
    base, base_text = _read_with_bases(base_path, chain + (path.resolve(),))
    merged = _deep_merge(base, data)
    return merged, f"{text}\n# ---- extends {base_path.name} ----\n{base_text}"


def _base_path(base_name: str, path: Path) -> Path:
    """The file ``extends = base_name`` in ``path`` names: a file beside ``path`` (or at a
    path relative to it), else a shipped base or scenario of that name, wherever ``path``
    is; ConfigError naming where it looked."""
    beside = path.parent / base_name
    if beside.is_file():
        return beside
    shipped = scenarios_dir() / Path(base_name).name
    if shipped.suffix == ".toml" and shipped.is_file() and Path(base_name).name == base_name:
        return shipped
    if base_name in shipped_scenarios():
        return shipped_scenarios()[base_name]
    bases = sorted(p.name for p in scenarios_dir().glob("_*.toml"))
    raise ConfigError(f"no scenario file '{base_name}': not at {beside} and not a shipped base "
                      f"({', '.join(bases) or 'none'}) or scenario in {scenarios_dir()}",
                      source=str(path), key="extends")


#: The keys of a bound (``{ min = ..., max = ... }``, ``{ nan = true }``).
_BOUND_KEYS = frozenset({"min", "max", "nan"})


def _merged(base, top) -> bool:
    """Whether ``top`` is merged into ``base`` key by key (both tables), rather than
    replacing it: a table is merged, except a value of its own, which the file that
    gives it means whole: a bound, or a setpoint or signal of another ``type``."""
    if not (isinstance(base, dict) and isinstance(top, dict)):
        return False
    if "type" in top and top["type"] != base.get("type"):
        return False
    return not (top and set(top) <= _BOUND_KEYS and set(base) <= _BOUND_KEYS)


def kept_by_merge(base: dict, top: dict, prefix: str = "") -> list[str]:
    """The dotted keys of ``base``'s leaves that merging ``top`` over it (as ``extends``
    and overlays merge) leaves in place."""
    kept = []
    for key, value in base.items():
        if key not in top:
            kept.append(f"{prefix}{key}")
        elif _merged(value, top[key]):
            kept += kept_by_merge(value, top[key], f"{prefix}{key}.")
    return kept


def _deep_merge(base: dict, top: dict) -> dict:
    """``top`` over ``base``: tables merged key by key (:func:`_merged`), ``top`` winning."""
    out = dict(base)
    for key, value in top.items():
        out[key] = _deep_merge(out[key], value) if _merged(out.get(key), value) else value
    return out
