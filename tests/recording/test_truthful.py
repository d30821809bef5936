"""Recordings that tell the truth: a diverged controller is shown as diverged and does not
squash the others' plots, values left out are said, and the results table is inside.

One pan-tilt run with a controller that diverges (``ecpidunn``, Algorithm 1 as written:
non-finite output at 0.16 s) beside one that does not (``pid``), read back from disk.
"""

from __future__ import annotations

import io
import json
from collections import defaultdict

import numpy as np
import pyarrow as pa
import pytest

from ecpid.analysis.units import metric_unit
from ecpid.recording.series import ABSURD_FACTOR
from ecpid.recording.summary import TABLE_METRICS
from ecpid.experiment.runner import run_scenario
from ecpid.sim.scenario import load_scenario
from ecpid.text import format_number
from tests.recording.test_recorder import Recording, blueprint_views

CONTROLLERS = ["pid", "ecpidunn"]


@pytest.fixture(scope="module")
def diverged(tmp_path_factory):
    out = tmp_path_factory.mktemp("truthful")
    result = run_scenario(load_scenario("pan_tilt_paper", ["duration=1.0"]), CONTROLLERS, out=out, recording=True)
    assert result.runs["ecpidunn"].diverged and not result.runs["pid"].diverged
    folder = out / "pan_tilt_paper"
    return result, Recording(folder / "recording.rrd"), json.loads((folder / "results.json").read_text())


def _scalar_series(rec):
    """Every temporal ``Scalars`` series: entity -> values."""
    series = defaultdict(list)
    for entity, chunks in rec.chunks.items():
        for chunk in chunks:
            batch = chunk.to_record_batch()
            if not chunk.is_static and "Scalars:scalars" in batch.schema.names:
                series[entity] += [v for row in batch.column("Scalars:scalars").to_pylist() for v in row]
    return series


def test_no_scalar_is_non_finite_or_absurd(diverged):
    result, rec, _ = diverged
    series = _scalar_series(rec)
    assert len(series) > 20
    limit = 20.0  # N m, both motors in pan_tilt.xml
    for entity, values in series.items():
        values = np.array(values)
        assert np.all(np.isfinite(values)), entity
        assert np.all(np.abs(values) <= ABSURD_FACTOR * limit), entity
    # The diverged controller's gains were absurd before its output went non-finite:
    # the raw trace holds them, the recording does not.
    raw = result.runs["ecpidunn"].loops["pan"].internals
    assert not np.all(np.abs(raw[np.isfinite(raw)]) <= ABSURD_FACTOR * limit) or not np.all(np.isfinite(raw))


def test_each_divergence_and_each_cut_is_an_event(diverged):
    result, rec, _ = diverged
    times, texts = rec.temporal("/events", "TextLog:text")
    _, levels = rec.temporal("/events", "TextLog:level")
    run = result.runs["ecpidunn"]
    lines = [(t, text[0], level[0]) for t, text, level in zip(times, texts, levels)]
    divergences = [line for line in lines if " diverged at " in line[1]]
    assert len(divergences) == 1
    t, text, level = divergences[0]
    assert t == pytest.approx(run.diverged_at) and level == "ERROR"
    assert text.startswith("ecpidunn diverged at 0.16 s") and run.reason in text
    cuts = [line for line in lines if "not plotted" in line[1]]
    assert len(cuts) == 1 and cuts[0][1].startswith("ecpidunn:") and "pan command" in cuts[0][1]
    assert not any(text.startswith("pid") for _, text, _ in lines)


def test_results_table_holds_the_numbers_of_results_json(diverged):
    result, rec, document = diverged
    text = rec.static("/results", "TextDocument:text")[0]
    assert rec.static("/results", "TextDocument:media_type")[0] == "text/markdown"
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 + len(TABLE_METRICS) and cells[0] in CONTROLLERS:
            rows[(cells[0], cells[1])] = cells
    assert set(rows) == {(c, loop) for c in CONTROLLERS for loop in ("pan", "tilt")}
    units = {"pan": ("rad", "N m"), "tilt": ("rad", "N m")}  # pan_tilt.xml: hinges and motors
    step_metrics = {"rise_time", "settling_time", "overshoot_pct"}
    for (controller, loop), cells in rows.items():
        entry = document["controllers"][controller]
        for (metric, _), cell in zip(TABLE_METRICS, cells[2:]):
            value = entry["loops"][loop][metric]
            # The CLI's words for a missing number: div (diverged), n/a (no step), never
            # (never rose or settled: null in results.json), - (no value).
            expected = ("div" if entry["diverged"] else
                        "n/a" if metric in step_metrics and not entry["segments"][loop] else
                        ("never" if metric in step_metrics else "-") if value is None else
                        format_number(value, metric_unit(metric, *units[loop])))
            assert cell == expected, (controller, loop, metric)
        assert cells[-1] == ("no" if not entry["diverged"] else
                             f"diverged at {format_number(entry['diverged_at'])} s: {entry['reason']}")
    assert rows[("pid", "pan")][5].endswith(" rad")  # RMS error, with its unit
    assert rows[("ecpidunn", "pan")][2:-1] == ["div"] * len(TABLE_METRICS)
    assert rows[("pid", "pan")][2] == "n/a" and "NaN" not in text  # a tracking run: no step
    assert "n/a: no setpoint step in this loop" in text and "div: the controller diverged" in text
    # The same words as the CLI's table, cell for cell (that one has units in its header).
    cli = {tuple(line.split()[:2]): line.split() for line in result.table().splitlines()[2:6]}
    for key, cells in rows.items():
        shown = dict(zip(TABLE_METRICS, cells[2:]))
        for i, metric in enumerate(("rise_time", "settling_time", "overshoot_pct")):
            assert shown[next(m for m in TABLE_METRICS if m[0] == metric)].split(" ")[0] == cli[key][2 + i]


def test_plot_ranges_come_from_the_finite_controllers(diverged):
    result, rec, _ = diverged
    views = blueprint_views(rec.path)
    pid = result.runs["pid"]
    for loop in ("pan", "tilt"):
        trace = pid.trimmed(loop)
        for plot, values in (("tracking", np.concatenate([trace.measured, trace.setpoint])),
                             ("error", trace.error), ("control", trace.command)):
            name = [n for n in views if n.startswith(f"{loop}: {plot}")][0]
            low, high = views[name]["ScalarAxis:range"]
            finite = float(np.ptp(values))
            # pid's range padded by 5 % each side: 1.1 x; the bound is 100 x.
            assert high - low == pytest.approx(1.1 * finite, rel=1e-6), name
            assert low <= values.min() and high >= values.max()


def test_the_diverged_controller_says_so_in_plots_scene_and_camera(diverged):
    result, rec, _ = diverged
    run = result.runs["ecpidunn"]
    note = f"ecpidunn (diverged at {format_number(run.diverged_at)} s)"
    assert rec.static("/loops/pan/ecpidunn/measured", "SeriesLines:names") == [note]
    times, values = rec.temporal("/loops/pan/ecpidunn/diverged", "Scalars:scalars")
    k = run.steps_done - 1
    assert times[-1] == pytest.approx(run.time[k]) and values[-1][0] == pytest.approx(run.loops["pan"].measured[k])
    views = blueprint_views(rec.path)
    assert views[f"ecpidunn (diverged at {format_number(run.diverged_at)} s)"]["ViewBlueprint:class_identifier"] == "2D"
    # Its copy ends at the divergence: every shape emptied there, and a label in its place.
    shapes = [e for e in rec.chunks if e.startswith("/scene/ecpidunn/bodies/") and e.count("/") == 5]
    assert shapes
    for entity in shapes:
        batch_times, sizes = [], []
        for chunk in rec.chunks[entity]:
            batch = chunk.to_record_batch()
            for column in batch.schema.names:
                if column.endswith((":half_sizes", ":lengths", ":vertex_positions")) and not chunk.is_static:
                    batch_times += list(batch.column("sim_time").cast(pa.int64()).to_numpy() / 1e9)
                    sizes += [len(v or []) for v in batch.column(column).to_pylist()]
        last = int(np.argmax(batch_times))
        assert batch_times[last] == pytest.approx(run.diverged_at) and sizes[last] == 0, entity
    label_times, labels = rec.temporal("/scene/ecpidunn/diverged", "Points3D:labels")
    assert label_times[0] == pytest.approx(run.diverged_at) and "diverged at 0.16 s" in labels[0][0]
    # The others' copies are not touched.
    assert all(c.is_static for c in rec.chunks["/scene/pid/bodies/tilt_link/housing"])


def test_the_diverged_camera_goes_dark(diverged):
    from tests.recording.test_recorder import camera_problem
    if camera_problem() is not None:
        pytest.skip(f"offscreen rendering unavailable here: {camera_problem()}")
    from PIL import Image  # rerun-sdk's own dependency

    result, rec, _ = diverged
    run = result.runs["ecpidunn"]
    times, blobs = rec.temporal("/scene/ecpidunn/cameras/head_cam/image", "EncodedImage:blob")
    assert times[-1] == pytest.approx(run.diverged_at) and np.all(times[:-1] < run.diverged_at)
    last = np.asarray(Image.open(io.BytesIO(bytes(blobs[-1][0]))).convert("L"), dtype=float)
    assert last.std() < 3.0 and abs(last.mean() - 40) < 3  # one dark grey, no scene in it
    pid_times, _ = rec.temporal("/scene/pid/cameras/head_cam/image", "EncodedImage:blob")
    assert pid_times[-1] >= 0.9  # the finite controller's camera goes on


def test_setpoint_is_drawn_once_in_black_and_applied_only_where_it_is_not_the_command(diverged):
    result, rec, _ = diverged
    pid = result.runs["pid"].trimmed("pan")
    times, values = rec.temporal("/loops/pan", "Scalars:scalars")
    np.testing.assert_allclose([v[0] for v in values], pid.setpoint, rtol=1e-12)
    assert rec.static("/loops/pan", "SeriesLines:colors") == [0x000000FF]
    assert rec.static("/loops/pan", "SeriesLines:names") == ["setpoint"]
    differs = np.abs(pid.applied - pid.command) > 1e-9 * 40.0  # the actuator range, N m
    applied = rec.chunks.get("/loops/pan/pid/applied", [])
    logged = sum(len(c.to_record_batch()) for c in applied if not c.is_static)
    assert logged == int(differs.sum())
    assert "SeriesPoints:markers" in {n for c in applied for n in c.to_record_batch().schema.names}


def test_results_table_says_never_where_the_cli_does(short_scenario):
    from ecpid.recording.summary import results_markdown

    result = run_scenario(short_scenario(overrides=["seed=5"]), ["pid_aw"])  # does not settle in 1 s
    assert result.table().splitlines()[2].split()[3] == "never"
    text = results_markdown(result.scenario, result.runs, {"pan": ("rad", "N m"), "tilt": ("rad", "N m")})
    pan = [c.strip() for c in text.splitlines()[6].strip().strip("|").split("|")]
    assert pan[:2] == ["pid_aw", "pan"] and pan[3] == "never" and "NaN" not in text
    assert "never: did not reach 90 % of the step (rise_time) or stay within 2 % of it" in text
