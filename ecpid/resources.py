"""Where the shipped MJCF models and scenario files are found.

A wheel carries them in ``ecpid/_data``; an editable install or a source checkout
reads them from the repository's top-level ``models/`` and ``scenarios/``.
"""

from pathlib import Path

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
