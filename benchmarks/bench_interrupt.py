"""How fast Ctrl-C is honoured: a long recorded run, interrupted twice.

    python benchmarks/bench_interrupt.py [--after 5]

Starts ``ecpid run pan_tilt_step --duration 3600`` (recording on, camera included),
sends Ctrl-C ``--after`` seconds into the simulation, and prints how long until
``results.json`` exists, then sends a second Ctrl-C (skipping the recording of the
interrupted controller) and prints how long until the process exits. Targets: results
within 1 s, exit within a few seconds of the second Ctrl-C.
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--after", type=float, default=5.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as out:
        folder = Path(out) / "pan_tilt_step"
        proc = subprocess.Popen([sys.executable, "-m", "ecpid", "run", "pan_tilt_step", "--duration", "3600",
                                 "--out", out], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        wait_for(lambda: (folder / "recording.rrd").exists(), 60)
        time.sleep(args.after)
        proc.send_signal(signal.SIGINT)
        to_results = wait_for(lambda: (folder / "results.json").exists(), 60)
        time.sleep(1.0)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=120)
        to_exit = time.monotonic() - sent
    print(f"Ctrl-C after {args.after:g} s of simulation: results.json in {to_results:.2f} s; "
          f"second Ctrl-C 1 s later: exit {proc.returncode} in {to_exit:.2f} s")


if __name__ == "__main__":
    main()
