"""Runs of a lockstep batch whose physics MuJoCo steps together (``mujoco.batch.Batch``).

The closed loop (``sim.loop``) steps each run's plant with a Python call per run and
control step, and checks it with another. Runs whose plants are MuJoCo's own stepping
(``Plant.batchable``) and whose signals are joint coordinates (``Plant.state_address``)
share instead one persistent ``Batch`` on one thread, each simulation on its own plant's
model or one equal to it byte for byte (``Batch.set_models``: the parameters stay each
run's): one call steps them all and one compiled pass checks them. The loop's readers,
control writes and loads read and write the batch's state rows. MuJoCo documents the
batch as bit-identical to one ``MjData`` per simulation; ``tests/sim/test_physics.py``
holds runs to that.

While the loop runs the batch holds the state: a plant's own ``MjData`` is brought up
to date (:meth:`PhysicsBatch.sync`) when its run fails a check, for the reason, and
when the loop finishes, so that the plant is then as if it had stepped itself.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable, Sequence

import mujoco
import numpy as np
from mujoco.batch import Batch

from ecpid.compiled import kernel
from ecpid.plants.base import BAD_WARNING_INDICES, state_ok

#: The fewest runs worth a batch: one run gains nothing from it.
MIN_RUNS = 2
_COUNT = 1  # in a warning's (lastinfo, number) pair: the count


def batchable(plant, signals: Sequence[str], plan) -> bool:
    """Whether a run of ``plant`` reading ``signals`` under ``plan`` may share a batch:
    the plant steps and checks as MuJoCo alone does, every signal is a state coordinate,
    and its loads write only state (no wind, which is a model field, nor body-frame
    loads, which read the body's pose)."""
    if not getattr(plant, "batchable", False):
        return False
    if plan.wind is not None or plan.body_frame:
        return False
    return all(plant.state_address(signal) is not None for signal in signals)


def layout(plant) -> tuple:
    """What runs must share to be simulations of one batch: the plant's kind, the sizes
    of what its ``MjData`` holds and the rate bound its check applies."""
    m = plant.model
    return (type(plant), m.nq, m.nv, m.nu, m.na, m.nbody, m.nmocap, m.nuserdata, m.neq, m.nplugin,
            m.nhistory, m.nsensordata, tuple(np.asarray(plant._rate_dofs).tolist()), float(plant._max_rate))


class PhysicsBatch:
    """The plants of ``runs`` (indices into the loop's runs), stepped ``nsub`` physics
    steps per control step by one ``mujoco.batch.Batch`` from their current states."""

    def __init__(self, runs: Sequence[int], plants: Sequence, nsub: int):
        self.runs = list(runs)
        self.plants = list(plants)
        self.nsub = nsub
        first = self.plants[0]
        batch = Batch(first.model, len(self.plants), nthread=1, persistent=True)
        # Runs whose models are equal byte for byte (seeds of one scenario) step on one of
        # them: the same numbers, and the simulations' working set, which the batch goes
        # through every step, a model's size smaller per run (5-11 % of a pan-tilt sweep,
        # measured in alternation).
        shared: dict[bytes, mujoco.MjModel] = {}
        batch.set_models([shared.setdefault(_content(plant.model), plant.model) for plant in self.plants])
        state = mujoco.mjtState.mjSTATE_INTEGRATION
        for i, plant in enumerate(self.plants):
            mujoco.mj_getState(plant.model, plant.data, batch.state[i], state)
        self._batch = batch
        self._fields = {name: batch.bind(name) for name in ("qpos", "qvel", "ctrl", "mocap_pos",
                                                            "xfrc_applied", "qfrc_applied")}
        self._qpos, self._qvel = self._fields["qpos"], self._fields["qvel"]
        self._flat, self._row_stride = {}, {}
        for name in ("qpos", "qvel", "ctrl"):
            rows = self._fields[name]
            stride, item = rows.strides[0], rows.itemsize
            if rows.strides[1] != item or stride % item:
                raise RuntimeError(f"a batch's {name} rows are not a whole number of entries apart")
            self._row_stride[name] = stride // item
            self._flat[name] = np.lib.stride_tricks.as_strided(
                rows, shape=((rows.shape[0] - 1) * (stride // item) + rows.shape[1],), strides=(item,),
                writeable=name == "ctrl")
        self._warnings = batch.warning
        self._rate_dofs = np.asarray(first._rate_dofs, dtype=np.int64)  # the same for all (layout)
        self._max_rate = float(first._max_rate)
        self._stepped = np.ones(len(self.plants), dtype=bool)  # per simulation: live
        self._ids = np.flatnonzero(self._stepped)  # the live simulations (rows), in order
        self._passed = np.ones(len(self.plants), dtype=np.bool_)
        self._row = {b: i for i, b in enumerate(self.runs)}
        self._mocap: list[tuple[np.ndarray, np.ndarray]] = []  # (batch row, plant's own): targets
        self.steps = 0  # control steps stepped: every live run has made this many

    # -- what the loop binds to ------------------------------------------------------

    @property
    def live(self) -> list[int]:
        """The runs still stepped, in the batch's order (from its mask of live rows)."""
        return [self.runs[i] for i in self._ids.tolist()]

    def reader(self, b: int, signal: str) -> Callable[[], float]:
        """Zero-argument callable returning run ``b``'s ``signal`` from the batch's state."""
        field, position = self.address(b, signal)
        return functools.partial(self._flat[field].item, position)

    def address(self, b: int, signal: str) -> tuple[str, int]:
        """Where run ``b``'s ``signal`` lies in :meth:`flat_field` of its field: ``(field,
        position)``."""
        field, index = self.plants[self._row[b]].state_address(signal)
        return field, self.position(b, field, index)

    def position(self, b: int, field: str, index: int) -> int:
        """Where entry ``index`` of run ``b``'s row of ``field`` lies in :meth:`flat_field`."""
        return self._row[b] * self._row_stride[field] + index

    def flat_field(self, name: str) -> np.ndarray:
        """The field ``name`` (``qpos``, ``qvel``: read-only; ``ctrl``) of every simulation
        as one flat live view, run ``b``'s entries at the positions :meth:`position` gives
        (the simulations' rows lie a fixed stride apart in the batch's memory; the view
        spans what lies between them)."""
        return self._flat[name]

    def field(self, name: str) -> np.ndarray:
        """The state field ``name`` of every simulation, ``(simulations, ...)``: a live view."""
        return self._fields[name]

    def row_of(self, b: int) -> int:
        """Run ``b``'s simulation (row) in the batch."""
        return self._row[b]

    def row(self, b: int, field: str) -> np.ndarray:
        """Run ``b``'s row of the state ``field`` (``ctrl``, ``xfrc_applied``, ...): a live view."""
        return self._fields[field][self._row[b]]

    def follow_mocap(self, b: int) -> None:
        """Copy run ``b``'s plant's ``mocap_pos`` (where its target is set) into the batch
        before every step."""
        i = self._row[b]
        self._mocap.append((self._fields["mocap_pos"][i], self.plants[i].data.mocap_pos))

    # -- a step --------------------------------------------------------------------

    def step(self) -> list[tuple[int, str]]:
        """Step every live run; return ``(run, reason)`` for each that must stop now."""
        for row, source in self._mocap:
            row[:] = source
        ids = self._ids
        # None while every simulation is live (the batch then checks no ids), then a mask of
        # the live ones: validated in 7 us a step, sorted ids in 11.
        self._batch.step(None if len(ids) == len(self.plants) else self._stepped, nstep=self.nsub)
        self.steps += 1
        if _check(self._qpos, self._qvel, self._warnings, BAD_WARNING_INDICES, self._rate_dofs, self._max_rate,
                  ids, self._passed):
            return []
        stopped = []
        for i in ids[~self._passed[:len(ids)]].tolist():
            self.sync(i)
            reason = self.plants[i].check()
            if reason is not None:
                stopped.append((self.runs[i], reason))
        return stopped

    def drop(self, b: int) -> None:
        """Run ``b`` stops: it is no longer stepped."""
        i = self._row[b]
        self._stepped[i] = False
        self._ids = np.flatnonzero(self._stepped)  # the live rows, in order: from the mask

    def sync(self, i: int | None = None) -> None:
        """Bring simulation ``i``'s plant (every plant for None) to the batch's state: its
        whole ``MjData`` as if it had stepped itself."""
        for j in range(len(self.plants)) if i is None else (i,):
            self._batch.get_data(j, self.plants[j].data)


def _content(model: mujoco.MjModel) -> bytes:
    """A digest of everything ``model`` holds (``mj_saveModel``'s bytes)."""
    buffer = np.empty(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buffer)
    return hashlib.blake2b(buffer, digest_size=16).digest()


def batches(candidates: Sequence[tuple[int, object]], nsub: int) -> list[PhysicsBatch]:
    """One :class:`PhysicsBatch` per group of at least ``MIN_RUNS`` candidate runs
    ``(run, plant)`` whose plants share a layout."""
    groups: dict[tuple, list[tuple[int, object]]] = {}
    for b, plant in candidates:
        groups.setdefault(layout(plant), []).append((b, plant))
    return [PhysicsBatch([b for b, _ in members], [p for _, p in members], nsub)
            for members in groups.values() if len(members) >= MIN_RUNS]


@kernel
def _check(qpos, qvel, warnings, bad, rate_dofs, max_rate, ids, passed) -> bool:
    """Whether every simulation of ``ids`` passes ``Plant.check``'s common case
    (``plants.base.state_ok``); ``passed[j]`` says it for ``ids[j]``."""
    every = True
    for j in range(len(ids)):
        i = ids[j]
        ok = state_ok(qpos[i], qvel[i], warnings[i, :, _COUNT], bad, rate_dofs, max_rate)
        passed[j] = ok
        every = every and ok
    return every
