"""Importing a user's module by name, its scenario file's folder first on ``sys.path``
(a ``module:Class`` controller kind, a ``module:callable`` policy)."""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from types import ModuleType


def is_import_path(target: str) -> bool:
    """Whether ``target`` reads ``module:name`` (dotted module, identifier)."""
    module_name, _, name = target.partition(":")
    return bool(module_name and name and all(p.isidentifier() for p in module_name.split("."))
                and name.isidentifier())


def import_module_from(module_name: str, search_path: str | Path | None) -> ModuleType:
    """Module ``module_name``, imported with ``search_path`` (a folder) first on
    ``sys.path``; ``ValueError`` saying why it cannot be (not found, or it raised)."""
    folder = str(Path(search_path).resolve()) if search_path is not None else None
    if folder is not None:
        sys.path.insert(0, folder)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        where = f" (looked in {folder} and on sys.path)" if folder else ""
        raise ValueError(f"cannot import module '{module_name}'{where}: {error}") from None
    except Exception as error:  # the user's module raised while importing
        raise ValueError(f"importing module '{module_name}' raised {type(error).__name__}: {error}") from None
    finally:
        if folder is not None:
            sys.path.remove(folder)
    local = _local_file(folder, module_name) if folder is not None else None
    if local is not None and not _same_source(local, getattr(module, "__file__", None)):
        # A process holds one module of a name: another folder's (or the standard library's)
        # would silently stand in for this one, and its code give this scenario's numbers.
        raise ValueError(f"cannot import module '{module_name}' from {local}: another module of that name "
                         f"is loaded already, from {getattr(module, '__file__', None) or 'a built-in'}; "
                         "rename one of them")
    return module


def _same_source(local: Path, loaded: str | None) -> bool:
    """Whether the loaded module's file is ``local`` or a copy of it, byte for byte."""
    if loaded is None:
        return False
    loaded_path = Path(loaded).resolve()
    try:
        return loaded_path == local or loaded_path.read_bytes() == local.read_bytes()
    except OSError:
        return False


def _local_file(folder: str, module_name: str) -> Path | None:
    """The file that defines ``module_name`` in ``folder`` (``a/b.py`` or
    ``a/b/__init__.py``), or None where the folder has none."""
    base = Path(folder, *module_name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate.resolve()
    return None


def modules_beside(source: str | Path) -> list[Path]:
    """The files of the loaded modules in ``source``'s folder or below it, ``source``
    left out, outside Python's installation (so a virtual environment kept in that folder
    is left out too): a user's helpers, which a cache of results must also be keyed by."""
    folder = os.path.dirname(os.path.abspath(source)) + os.sep
    installed = tuple({os.path.abspath(p) + os.sep for p in (sys.prefix, sys.base_prefix, sys.exec_prefix)})
    own = os.path.abspath(source)
    files = set()
    for module in list(sys.modules.values()):
        file = getattr(module, "__file__", None)
        if isinstance(file, str) and file.endswith(".py"):
            file = os.path.abspath(file)
            if file.startswith(folder) and not file.startswith(installed) and file != own:
                files.add(file)
    return [Path(f) for f in sorted(files)]
