"""What importing ecpid sets for the memory of Rerun and pyarrow (``ecpid/__init__.py``):
mimalloc's arenas reserve 64 MiB of address space, not 1 GiB, unless the user says otherwise."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# Run in a fresh interpreter: the setting acts only when mimalloc starts, at the first
# import of Rerun or pyarrow. Prints the option as the process sees it and its address
# space (MiB) with a recording open and an arrow array made.
_PROBE = """
import os, re, sys
import numpy as np
import ecpid
import pyarrow as pa
import rerun as rr
stream = rr.RecordingStream("probe")
stream.save(sys.argv[1])
stream.send_columns("a", indexes=[rr.TimeColumn("t", duration=np.arange(1e5))],
                    columns=rr.Scalars.columns(scalars=np.zeros(100_000)))
array = pa.array(np.arange(1e6))
stream.flush()
size = int(re.search(r"VmSize:\\s+(\\d+)", open("/proc/self/status").read()).group(1)) // 1024
print(os.environ["MIMALLOC_ARENA_RESERVE"], size)
"""


def _probe(tmp_path, name: str, **env: str) -> subprocess.Popen:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MIMALLOC_")}
    # One glibc arena: its reserves (64 MiB a thread) would otherwise vary with the threads.
    env = {**clean, "MALLOC_ARENA_MAX": "1", **env}
    return subprocess.Popen([sys.executable, "-c", _PROBE, str(tmp_path / f"{name}.rrd")], env=env,
                            stdout=subprocess.PIPE, text=True)


def _read(probe: subprocess.Popen) -> tuple[str, int]:
    try:
        out, _ = probe.communicate(timeout=120)
    finally:
        probe.kill()  # ended already, unless it timed out
    assert probe.returncode == 0
    reserve, size = out.split()
    return reserve, int(size)


def test_rerun_and_pyarrow_reserve_a_gibibyte_less_each_unless_the_user_says(tmp_path):
    if not os.path.exists("/proc/self/status"):
        pytest.skip("the address space is read from /proc (Linux)")
    # Both at once: each is a second of imports.
    probes = _probe(tmp_path, "ours"), _probe(tmp_path, "theirs", MIMALLOC_ARENA_RESERVE="1GiB")
    (reserve, ours), (their_reserve, theirs) = map(_read, probes)
    assert reserve == "64MiB"
    assert their_reserve == "1GiB"  # the user's value wins
    # Measured 2026-12-18 (2 cores, Rerun 0.41, pyarrow 26): 596 against 2516 MiB, the two
    # 1 GiB arenas less 2 x 64 MiB; the bound leaves 384 MiB of that 1920 as margin.
    assert theirs - ours >= 1536, f"address space {ours} MiB with ecpid's settings, {theirs} MiB without"
