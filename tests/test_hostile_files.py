"""What ecpid reads back never imports or unpickles anything.

Only scenario files (and the overlays and claims files that name scenarios) run code:
``kind = "module:Class"`` imports that module, like a ``conftest.py``. Everything else
ecpid reads is data: ``results.json`` and the sweep store ``runs/<hash>.json`` (JSON),
``traces.parquet`` (pyarrow), recordings (Rerun's own reader, in Rust) and the tuning
storage (Optuna's journal file: JSON lines; or its RDBStorage on SQLite: JSON strings
in tables). Each test plants a
file of one kind crafted to leave a marker file if anything imported the module it
names or unpickled the payload it carries, makes ecpid read it, and checks the marker
is absent.
"""

from __future__ import annotations

import json
import pickle
import sqlite3
import sys

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ecpid.experiment.runner import run_scenario
from ecpid.recording.viewer import resolve_recording
from ecpid.sim.results import ScenarioResult


class _Payload:
    """Unpickling it writes the marker (a pickle calls ``exec`` with this code)."""

    def __init__(self, marker):
        self.code = f"open({str(marker)!r}, 'w').write('unpickled')"

    def __reduce__(self):
        return (exec, (self.code,))


@pytest.fixture
def hostile(tmp_path, monkeypatch):
    """``(marker, pickled payload, module name)``: the module ``ecpid_hostile`` is
    importable from here (on ``sys.path``) and writes the marker when imported."""
    marker = tmp_path / "MARKER"
    (tmp_path / "ecpid_hostile.py").write_text(
        f"open({str(marker)!r}, 'w').write('imported')\nclass Evil:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "ecpid_hostile", raising=False)
    yield marker, pickle.dumps(_Payload(marker)), "ecpid_hostile"
    assert not marker.exists(), f"ecpid ran the hostile file's code: {marker.read_text()}"
    assert "ecpid_hostile" not in sys.modules


def _laced(document: dict, payload: bytes, module: str) -> dict:
    """``document`` with what a pickle-, class- or import-aware reader would act on."""
    laced = dict(document)
    laced["pickle"] = payload.hex()
    laced["py/object"] = f"{module}.Evil"  # jsonpickle's tag
    laced["__class__"] = f"{module}:Evil"
    laced["kind"] = f"{module}:Evil"  # the form a scenario's user controller takes
    return laced


def test_results_json_is_read_as_data(hostile, short_scenario, tmp_path):
    marker, payload, module = hostile
    scenario = short_scenario(duration=0.2)
    result = run_scenario(scenario, ["pid"], out=tmp_path / "out")
    path = result.folder / "results.json"
    document = _laced(json.loads(path.read_text()), payload, module)
    document["controllers"]["pid"] = _laced(document["controllers"]["pid"], payload, module)
    path.write_text(json.dumps(document))
    back = ScenarioResult.from_dict(json.loads(path.read_text()), scenario)
    assert back.metrics["pid"]["pan"]["rms_error"] == result.metrics["pid"]["pan"]["rms_error"]


def test_the_sweep_store_is_read_as_data(hostile, write_scenario, tmp_path):
    from ecpid.studies.sweep import sweep

    marker, payload, module = hostile
    path = str(write_scenario(duration=0.2))
    first = sweep(path, controllers=["pid"], seeds=[0], jobs=1, out=tmp_path / "out", progress=False)
    stores = sorted((tmp_path / "out").glob("*/runs/*.json"))
    assert stores
    for store in stores:
        document = _laced(json.loads(store.read_text()), payload, module)
        document["results"] = _laced(document["results"], payload, module)
        store.write_text(json.dumps(document))
    again = sweep(path, controllers=["pid"], seeds=[0], jobs=1, out=tmp_path / "out", progress=False)
    assert (again.computed, again.cached) == (0, first.computed)  # the laced stores were read and reused


def test_traces_parquet_is_read_as_data(hostile, tmp_path):
    # A column of pyarrow's pickle-based extension type ("arrow.py_extension_type"), which
    # pyarrow before 14.0.1 unpickled on read (CVE-2023-47248); ecpid needs pyarrow >= 18.
    marker, payload, _ = hostile
    field = pa.field("measured", pa.float64(), metadata={b"ARROW:extension:name": b"arrow.py_extension_type",
                                                         b"ARROW:extension:metadata": payload})
    table = pa.table({"measured": pa.array([0.0, 1.0])}, schema=pa.schema([field], metadata={b"pandas": payload}))
    path = tmp_path / "traces.parquet"
    pq.write_table(table, path)
    back = pq.read_table(path)  # as the README reads traces
    assert back.column("measured").to_pylist() == [0.0, 1.0]


def test_a_recording_is_never_parsed_by_ecpid(hostile, tmp_path):
    import rerun as rr

    from ecpid.errors import ConfigError

    marker, payload, _ = hostile
    pickled = tmp_path / "pickled" / "recording.rrd"
    pickled.parent.mkdir()
    pickled.write_bytes(payload)
    with pytest.raises(ConfigError, match="not a Rerun recording"):
        resolve_recording(pickled.parent)
    # One that starts like a recording goes to the viewer (Rerun's Rust reader) as it is.
    disguised = tmp_path / "disguised.rrd"
    disguised.write_bytes(b"RRF2" + payload)
    assert resolve_recording(disguised) == disguised
    with pytest.raises(Exception):
        rr.chunk.RrdReader(disguised).store()


LACED_KEYS = ("cma:optimizer", "cma:optimizer:0", "tpe:relative_params:0")


def _lace_journal(path, laced_value, module):
    """The first trial's and the study's system attributes, and a user attribute, set to
    ``laced_value`` in the journal file at ``path`` (lines added after the trial's creation)."""
    lines = path.read_text().splitlines()
    at = next(i for i, line in enumerate(lines) if json.loads(line)["op_code"] == 4) + 1  # CREATE_TRIAL
    worker = json.loads(lines[at - 1])["worker_id"]
    added = []
    for key in (*LACED_KEYS, f"{module}:Evil"):
        added.append({"op_code": 9, "worker_id": worker, "trial_id": 0, "system_attr": {key: laced_value}})
        added.append({"op_code": 3, "worker_id": worker, "study_id": 0, "system_attr": {key: laced_value}})
    added.append({"op_code": 8, "worker_id": worker, "trial_id": 0, "user_attr": {"pickle": laced_value}})
    lines[at:at] = [json.dumps(entry) for entry in added]
    path.write_text("\n".join(lines) + "\n")


def _lace_database(path, laced_value, module):
    """The same attributes planted in the SQLite database at ``path``."""
    laced = json.dumps(laced_value)
    with sqlite3.connect(path) as db:  # what Optuna's samplers and the study's attrs read back
        (trial,) = db.execute("SELECT trial_id FROM trials").fetchone()
        (study,) = db.execute("SELECT study_id FROM studies").fetchone()
        for key in (*LACED_KEYS, f"{module}:Evil"):
            db.execute("INSERT INTO trial_system_attributes (trial_id, key, value_json) VALUES (?, ?, ?)",
                       (trial, key, laced))
            db.execute("INSERT INTO study_system_attributes (study_id, key, value_json) VALUES (?, ?, ?)",
                       (study, key, laced))
        db.execute("INSERT INTO trial_user_attributes (trial_id, key, value_json) VALUES (?, ?, ?)",
                   (trial, "pickle", laced))


@pytest.mark.parametrize("backend", ["journal", "sqlite"])
def test_the_tuning_storage_is_read_as_data(hostile, write_scenario, tmp_path, backend):
    import optuna  # what a study loads (slow): only these tests need it

    from ecpid.studies.tune.storage import open_storage
    from ecpid.studies.tune.study import tune

    marker, payload, module = hostile
    path = str(write_scenario(duration=0.2))
    database = tmp_path / "study.db"
    storage = None if backend == "journal" else f"sqlite:///{database}"
    options = dict(controller="pid_aw", trials=1, seeds=1, out=tmp_path / "tune", storage=storage,
                   progress=False)
    first = tune(path, **options)
    if backend == "journal":
        _lace_journal(first.folder / "study.journal", payload.hex(), module)
    else:
        _lace_database(database, payload.hex(), module)
    again = tune(path, **{**options, "trials": 2})  # continues the laced study
    assert again.trials_finished == 2
    opened = open_storage(again.storage)
    read = optuna.load_study(study_name=again.study_name, storage=opened)
    assert read.trials[0].user_attrs["pickle"] == payload.hex()  # the laced values were read
    assert read.trials[0].system_attrs["cma:optimizer"] == payload.hex()
    assert opened.get_study_system_attrs(read._study_id)["cma:optimizer"] == payload.hex()


def test_the_planted_payloads_do_leave_the_marker_when_run(tmp_path, monkeypatch):
    # The control: unpickling the payload, or importing the module, writes the marker,
    # so the tests above would see it.
    import importlib

    marker = tmp_path / "MARKER"
    pickle.loads(pickle.dumps(_Payload(marker)))
    assert marker.read_text() == "unpickled"
    marker.unlink()
    (tmp_path / "ecpid_hostile_control.py").write_text(f"open({str(marker)!r}, 'w').write('imported')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "ecpid_hostile_control", raising=False)
    importlib.import_module("ecpid_hostile_control")
    assert marker.read_text() == "imported"
