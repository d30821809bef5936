"""What ships with ecpid: its version, the MJCF models and scenario files, and the
versions a result records.

A wheel carries models and scenarios in ``ecpid/_data``; an editable install or a
source checkout reads them from the repository's top-level ``models/`` and ``scenarios/``.
"""

from __future__ import annotations

import functools
import hashlib
import os
from importlib.metadata import PackageNotFoundError, version as _version
from pathlib import Path

try:
    __version__ = _version("ecpid")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"

_PACKAGE = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    packaged = _PACKAGE / "_data" / name
    if packaged.is_dir():
        return packaged
    return _PACKAGE.parent / name


def models_dir() -> Path:
    """Folder holding the shipped MJCF files."""
    return _data_dir("models")


def scenarios_dir() -> Path:
    """Folder holding the shipped scenario files (``*.toml``)."""
    return _data_dir("scenarios")


def mujoco_version() -> str:
    """The installed MuJoCo's version (what every result and cache key records)."""
    import mujoco  # its own __version__, not the wheel's metadata; loaded only when asked

    return mujoco.__version__


@functools.cache
def source_digest() -> str:
    """SHA-256 (16 hex digits) of the package's Python source and the shipped MJCF
    models: a stored result of another code or model is never taken for this one's."""
    digest = hashlib.sha256()
    for folder, pattern in ((_PACKAGE, "*.py"), (models_dir(), "*")):
        for path in sorted(p for p in folder.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts):
            digest.update(str(path.relative_to(folder)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


#: A run may hold at most this fraction of the machine's memory, or 4 GiB, whichever is less.
MEMORY_FRACTION = 0.5
MEMORY_CAP_GIB = 4.0


def memory_limit() -> float:
    """Bytes one run may hold (``ECPID_MEMORY_LIMIT_GB`` sets it, in GiB; default: half
    the machine's memory, at most 4 GiB)."""
    given = os.environ.get("ECPID_MEMORY_LIMIT_GB")
    if given:
        try:
            value = float(given)
        except ValueError:
            raise ValueError(f"ECPID_MEMORY_LIMIT_GB must be a number of GiB, got {given!r}") from None
        return value * 2**30
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not POSIX: the cap alone
        total = 2 * MEMORY_CAP_GIB * 2**30
    return min(MEMORY_FRACTION * total, MEMORY_CAP_GIB * 2**30)
