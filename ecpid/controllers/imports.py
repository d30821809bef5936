"""Importing a user's module by name, its scenario file's folder first on ``sys.path``
(a ``module:Class`` controller kind, a ``module:callable`` policy)."""

from __future__ import annotations

import importlib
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
        return importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        where = f" (looked in {folder} and on sys.path)" if folder else ""
        raise ValueError(f"cannot import module '{module_name}'{where}: {error}") from None
    except Exception as error:  # the user's module raised while importing
        raise ValueError(f"importing module '{module_name}' raised {type(error).__name__}: {error}") from None
    finally:
        if folder is not None:
            sys.path.remove(folder)
