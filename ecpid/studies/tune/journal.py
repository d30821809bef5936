"""Optuna's journal file storage with the heartbeats of running trials.

Optuna's ``JournalStorage`` keeps a study as an append-only file of JSON lines (read
with ``json`` only: the file backend keeps no pickled snapshots) under a file lock, so
processes on one machine share it (each heartbeat is its writer's clock). It records
no heartbeats; this one records each as a trial system attribute, so a trial left
RUNNING by a killed process is failed once its heartbeat is older than the grace
period, as Optuna's ``RDBStorage`` does. Unlike there, a running trial that never beat
(its process was killed between asking for it and its first beat) counts as beating
when it started, so it cannot hold its slot for ever.
"""

from __future__ import annotations

import math
import time

from optuna.storages import JournalStorage
from optuna.storages._heartbeat import BaseHeartbeat
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

#: The trial system attribute holding a running trial's last heartbeat (Unix time, s).
HEARTBEAT_ATTR = "ecpid:heartbeat"


class HeartbeatJournalStorage(JournalStorage, BaseHeartbeat):
    """``JournalStorage`` on the file ``path`` whose running trials beat every
    ``heartbeat_interval`` s and are stale after ``grace_period`` s without a beat."""

    def __init__(self, path: str, *, heartbeat_interval: int, grace_period: int):
        super().__init__(JournalFileBackend(path))
        self.heartbeat_interval = heartbeat_interval
        self.grace_period = grace_period

    def record_heartbeat(self, trial_id: int) -> None:
        self.set_trial_system_attr(trial_id, HEARTBEAT_ATTR, time.time())

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        oldest = time.time() - self.grace_period
        running = self.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,))
        return [t._trial_id for t in running if _last_beat(t) < oldest]

    def get_heartbeat_interval(self) -> int:
        return self.heartbeat_interval

    def get_heartbeat_stale_trial_callback(self):
        return None


def _last_beat(trial) -> float:
    """When ``trial`` last beat (Unix time, s): its heartbeat, else its start; infinity
    for a heartbeat that is no number (a hand-edited file: never failed for it)."""
    beat = trial.system_attrs.get(HEARTBEAT_ATTR)
    if beat is None:
        return trial.datetime_start.timestamp() if trial.datetime_start is not None else math.inf
    return float(beat) if isinstance(beat, (int, float)) and not isinstance(beat, bool) else math.inf
