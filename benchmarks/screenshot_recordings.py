"""Screenshots of recordings in the Rerun web viewer, in a real (headless) browser.

    python benchmarks/screenshot_recordings.py [--out docs/recordings] [--at 0.5] [RECORDING.rrd ...]

Without recordings it records the two shipped scenarios docs/recordings.md shows
(``ackermann_step``, ``pan_tilt_paper``) into a temporary folder first. Each recording
is served by the web viewer of the installed rerun-sdk on 127.0.0.1 only
(``ecpid.recording.viewer.web_command``), opened in Chromium through Playwright
(Debian's ``chromium``, WebGL in software through SwiftShader; 30-40 s to load), the
time cursor is moved to ``--at`` of the run and paused, and ``<name>.png`` is saved.
Prints, per recording, the load time and how much of the page is not blank.

Needs ``pip install playwright`` (the ``browser`` extra; never ``playwright install``:
the system's Chromium is used) and ``apt-get install chromium``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

from ecpid.recording.viewer import web_command, web_url

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox")
VIEWPORT = {"width": 1600, "height": 1000}
SHIPPED = ("ackermann_step", "pan_tilt_paper")
TIMELINE = "sim_time"


def missing() -> str | None:
    """Why no screenshot can be taken here (None if one can)."""
    if not Path(CHROMIUM).exists() and shutil.which("chromium") is None:
        return "no Chromium (apt-get install chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "no Playwright (pip install 'ecpid[browser]')"
    return None


# -- the Viewer Control messages of the web viewer (protobuf, written by hand) -------------

def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def set_time_request(seconds: float) -> bytes:
    """``ViewerControlRequest{set_time_cursor{timeline{name}, time{time: ns}}}``."""
    body = _field(2, _field(1, TIMELINE.encode())) + _field(3, _varint(1 << 3) + _varint(round(seconds * 1e9)))
    return _field(6, body)


def _read_fields(buf: bytes):
    i = 0
    while i < len(buf):
        key, i = _read_varint(buf, i)
        number, kind = key >> 3, key & 7
        if kind == 0:
            value, i = _read_varint(buf, i)
        elif kind == 2:
            size, i = _read_varint(buf, i)
            value, i = buf[i:i + size], i + size
        elif kind in (1, 5):
            size = 8 if kind == 1 else 4
            value, i = buf[i:i + size], i + size
        else:
            return
        yield number, kind, value


def _read_varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = buf[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, i


def current_time(state: bytes) -> float | None:
    """The time cursor (s) in a ``GetViewerStateResponse``: recordings (3) -> current_time
    (3) -> time (3) -> time (1), in nanoseconds."""
    for number, kind, recording in _read_fields(state):
        if number == 3 and kind == 2:
            for n2, k2, cursor in _read_fields(recording):
                if n2 == 3 and k2 == 2:
                    for n3, k3, when in _read_fields(cursor):
                        if n3 == 3 and k3 == 2:
                            for n4, k4, ns in _read_fields(when):
                                if n4 == 1 and k4 == 0:
                                    return (ns - (1 << 64) if ns >= 1 << 63 else ns) / 1e9
    return None


# -- one screenshot ---------------------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _duration(recording: Path) -> float:
    """Last time (s) on the recording's timeline."""
    import pyarrow as pa
    import rerun as rr

    end = 0.0
    for chunk in rr.chunk.RrdReader(recording).store().stream().to_chunks():
        batch = chunk.to_record_batch()
        if not chunk.is_static and TIMELINE in batch.schema.names:
            end = max(end, float(batch.column(TIMELINE).cast(pa.int64()).to_numpy().max()) / 1e9)
    return end


_CONTROL = ("async (r) => { try { return Array.from(await window._handle.viewer_control(new Uint8Array(r))); }"
            " catch (e) { return 'error: ' + e.message; } }")
_STATE = "() => Array.from(window._handle.viewer_state())"


def screenshot(recording: Path, out: Path, *, at: float = 0.5, load_timeout: float = 120.0,
               settle: float = 12.0) -> dict:
    """Serve ``recording``, open it in headless Chromium, move the cursor to ``at`` of its
    duration, pause there and save ``out``. Returns figures: load time (s), cursor time
    (s) and the fraction of non-blank pixels."""
    from playwright.sync_api import sync_playwright  # optional (the browser extra)
    import numpy as np
    from PIL import Image

    target = at * _duration(recording)
    port, grpc_port = _free_port(), _free_port()
    server = subprocess.Popen(web_command(recording, port=port, grpc_port=grpc_port), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)  # its own group: ends whole
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_FLAGS))
            page = browser.new_page(viewport=VIEWPORT)
            started = time.perf_counter()
            for _ in range(50):  # the server takes a moment to listen
                try:
                    page.goto(web_url(port, grpc_port))
                    break
                except Exception:  # noqa: BLE001 - connection refused while starting
                    time.sleep(0.2)
            page.wait_for_function("() => window._handle !== undefined", timeout=load_timeout * 1000)
            answer = "not tried"
            while time.perf_counter() - started < load_timeout:  # until the recording has its timeline
                answer = page.evaluate(_CONTROL, list(set_time_request(target)))
                if not isinstance(answer, str):
                    break
                page.wait_for_timeout(1000)
            if isinstance(answer, str):
                raise RuntimeError(f"{recording}: the viewer never showed the recording ({answer})")
            loaded = time.perf_counter() - started
            # A loaded file plays: until the cursor stays put, toggle play/pause (Space) and seek again.
            cursor = None
            for _ in range(4):
                page.wait_for_timeout(settle * 1000)
                cursor = current_time(bytes(page.evaluate(_STATE)))
                if cursor is None or abs(cursor - target) < 1e-6:
                    break
                page.mouse.move(VIEWPORT["width"] / 2, 20)
                page.keyboard.press("Space")
                page.evaluate(_CONTROL, list(set_time_request(target)))
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out))
            browser.close()
    finally:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait()
    pixels = np.asarray(Image.open(out).convert("L"), dtype=float)
    background = np.median(pixels)
    return {"load_s": loaded, "cursor_s": cursor, "target_s": target,
            "not_blank": float(np.mean(np.abs(pixels - background) > 8))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recordings", nargs="*", type=Path, help="recording.rrd files (default: record the "
                        "shipped ackermann_step and pan_tilt_paper)")
    parser.add_argument("--out", type=Path, default=Path("docs/recordings"))
    parser.add_argument("--at", type=float, default=0.5, help="where the time cursor goes, fraction of the run")
    args = parser.parse_args()
    problem = missing()
    if problem:
        raise SystemExit(f"screenshot_recordings: {problem}")
    recordings = list(args.recordings)
    with tempfile.TemporaryDirectory() as folder:
        if not recordings:
            from ecpid.experiment.runner import run_scenario
            from ecpid.sim.scenario import load_scenario

            for name in SHIPPED:
                run_scenario(load_scenario(name), out=folder, recording=True)
                recordings.append(Path(folder) / name / "recording.rrd")
        for rrd in recordings:
            name = rrd.parent.name if rrd.name == "recording.rrd" else rrd.stem
            figures = screenshot(rrd, args.out / f"{name}.png", at=args.at)
            print(f"{name}: loaded in {figures['load_s']:.1f} s, cursor {figures['cursor_s']} s "
                  f"(asked {figures['target_s']:.3f} s), {100 * figures['not_blank']:.0f} % of the page "
                  f"not blank -> {args.out / (name + '.png')}")


if __name__ == "__main__":
    main()
