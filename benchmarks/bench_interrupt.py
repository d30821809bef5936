"""How fast one Ctrl-C is honoured: a long recorded run, interrupted once.

    python benchmarks/bench_interrupt.py [--after 8] [--camera off|RATE] [--second]

Starts ``ecpid run pan_tilt_step --duration 3600`` (recording on, camera images
included unless ``--camera off``), sends one Ctrl-C ``--after`` seconds into the
simulation, and prints how long until ``results.json`` exists and until the process
exits, and what the recording holds (camera images, the event saying from when they
are missing). Targets: results within 1 s, exit within 2 s of the one Ctrl-C, whatever
the camera. ``--second`` sends a second Ctrl-C 1 s after the first (the old way to skip
the deferred camera frames; it must no longer be needed).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def wait_for(predicate, timeout: float) -> float:
    started = time.monotonic()
    while not predicate():
        if time.monotonic() - started > timeout:
            raise TimeoutError
        time.sleep(0.01)
    return time.monotonic() - started


def recording_summary(path: Path) -> str:
    """Camera images and event lines the recording holds (read back with Rerun's RrdReader)."""
    import rerun as rr

    images, events = 0, []
    for chunk in rr.chunk.RrdReader(str(path)).store().stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path.endswith("/image") and not chunk.is_static:
            images += batch.num_rows
        elif chunk.entity_path == "/events" and "TextLog:text" in batch.schema.names:
            events += [str(text[0] if isinstance(text, list) else text)
                       for text in batch.column("TextLog:text").to_pylist()]
    return f"{images} camera images; events: " + (" | ".join(events) if events else "none")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--after", type=float, default=8.0, help="seconds of simulation before the Ctrl-C")
    parser.add_argument("--camera", default=None, help="ecpid run --camera (default: its default, 10 Hz)")
    parser.add_argument("--second", action="store_true", help="send a second Ctrl-C 1 s after the first")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as out:
        folder = Path(out) / "pan_tilt_step"
        command = [sys.executable, "-m", "ecpid", "run", "pan_tilt_step", "--duration", "3600", "--out", out]
        if args.camera is not None:
            command += ["--camera", args.camera]
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for(lambda: (folder / "recording.rrd").exists(), 60)
        time.sleep(args.after)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        to_results = wait_for(lambda: (folder / "results.json").exists(), 60)
        if args.second:
            time.sleep(max(0.0, 1.0 - (time.monotonic() - sent)))
            proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=600)
        to_exit = time.monotonic() - sent
        held = recording_summary(folder / "recording.rrd")
    print(f"one Ctrl-C after {args.after:g} s of simulation (camera {args.camera or 'default'}"
          f"{', second Ctrl-C 1 s later' if args.second else ''}): results.json in {to_results:.2f} s, "
          f"exit {proc.returncode} in {to_exit:.2f} s")
    print(f"recording: {held}")
    print("stderr: " + " / ".join(line for line in stderr.splitlines() if line.strip()))


if __name__ == "__main__":
    main()
