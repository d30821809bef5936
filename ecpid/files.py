"""Files on disk: atomic writes, JSON without NaN, and output folders checked before work."""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path

from ecpid.checks import check_folder_name
from ecpid.errors import ConfigError, checked


class WriteError(ConfigError):
    """An output file that cannot be written (the path is a folder, its folder is not
    writable, the disk is full): one line naming the file and the reason."""


def write_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old file or the whole new one,
    never half a file (a temporary file per process, then a rename); WriteError if it
    cannot be written."""
    path = Path(path)
    tmp = temporary_path(path)
    with writing(path, tmp):
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)


@contextlib.contextmanager
def writing(path: Path, tmp: Path | None = None) -> Iterator[None]:
    """Around the writing of ``path`` (through the temporary file ``tmp``): if it fails,
    ``tmp`` is removed, and an OSError becomes a :class:`WriteError` naming ``path``."""
    try:
        yield
    except BaseException as error:
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise WriteError(f"cannot write {path}: {error.strerror or error}") from None
        raise


def temporary_path(path: Path) -> Path:
    """A sibling of ``path`` for one process to write before ``os.replace``."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def json_safe(value):
    """``value`` with NaN and infinities as ``None`` (JSON null), through dicts and lists."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def write_json(path: str | Path, document, *, indent: int | None = 2) -> None:
    """Write ``document`` as JSON (NaN as null), atomically, ending in a newline
    (``indent`` None: on one line)."""
    write_atomic(path, json.dumps(json_safe(document), indent=indent) + "\n")


def write_parquet(path: str | Path, table=None, *, schema=None, batches=()) -> None:
    """Write a pyarrow ``table``, or record ``batches`` of ``schema`` one at a time (so a
    long table is never held whole), as Parquet, atomically (never half a file)."""
    # pyarrow only where a table is written
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    tmp = temporary_path(path)
    with writing(path, tmp):
        if table is not None:
            pq.write_table(table, tmp)
        else:
            with pq.ParquetWriter(tmp, schema) as writer:
                for batch in batches:
                    writer.write_batch(batch)
        os.replace(tmp, path)
    # pyarrow's pool keeps what the batches freed, which would otherwise add to what a
    # recording then needs.
    pa.default_memory_pool().release_unused()


def run_folder(out_dir: str | Path, name: str, *, overwrite: bool = False) -> Path:
    """The folder a run of ``name`` writes into: ``out_dir/name``, or, when that already
    holds a run (``results.json``) and not ``overwrite``, the first free ``name-2``,
    ``name-3``, ...; created and proven writable (``output_folder``)."""
    folder = output_folder(out_dir, name)
    number = 2
    while not overwrite and (folder / "results.json").exists():
        folder = output_folder(out_dir, f"{name}-{number}")
        number += 1
    return folder


def output_folder(out_dir: str | Path, name: str) -> Path:
    """Create ``out_dir/name`` and prove it writable, before any work; ConfigError if not."""
    checked("name", check_folder_name, name)
    folder = Path(out_dir) / name
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise ConfigError(f"output folder is not writable: {error.strerror}",
                          source=str(folder)) from None
    return folder
