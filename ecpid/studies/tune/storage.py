"""Where a study lives: the Optuna storage and heartbeats of running trials.

The storage is a journal file (Optuna's ``JournalStorage``: JSON lines appended under
a file lock), by default ``<folder>/study.journal``, or any SQLAlchemy URL Optuna's
``RDBStorage`` takes (``sqlite:///path.db``, ``postgresql://...``). A trial costs the
journal several times less than SQLite through SQLAlchemy (docs/design.md). Several
processes can work on one study through one journal file on a local disk (or one
database; a server such as PostgreSQL for several machines). A trial left RUNNING by a
killed process is failed once its heartbeat is older than ``GRACE_PERIOD_S``.
"""

from __future__ import annotations

import contextlib
import threading
import warnings
from pathlib import Path

from ecpid.errors import ConfigError

#: Seconds between heartbeats of running trials, and age after which a trial
#: without one is failed (its process is gone).
HEARTBEAT_INTERVAL_S = 10
GRACE_PERIOD_S = 60


def default_storage(folder: Path) -> str:
    """The storage of a study written into ``folder``: the journal file
    ``<folder>/study.journal``, or the SQLite URL of ``<folder>/study.db`` where a study
    that an earlier ecpid stored in SQLite is there and no journal is, so that it resumes."""
    folder = Path(folder).resolve()
    journal, database = folder / "study.journal", folder / "study.db"
    if database.exists() and not journal.exists():
        return f"sqlite:///{database}"
    return str(journal)


def open_storage(storage: str):
    """The Optuna storage ``storage`` names (a journal file path or a database URL),
    with heartbeats; ConfigError on argument ``storage`` if it cannot open."""
    if "://" not in storage:  # a path, not a database URL (scheme://...)
        from ecpid.studies.tune.journal import HeartbeatJournalStorage  # imports optuna: only a study loads it

        path = Path(storage).expanduser()
        try:
            _check_journal(path)
            return HeartbeatJournalStorage(str(path), heartbeat_interval=HEARTBEAT_INTERVAL_S,
                                           grace_period=GRACE_PERIOD_S)
        except Exception as error:
            raise ConfigError(f"cannot open storage '{storage}' as a journal file ({type(error).__name__}: "
                              f"{error}); a database is named by a URL such as sqlite:///study.db",
                              argument="storage") from None
    return _open_database(storage)


def _check_journal(path: Path) -> None:
    """ValueError if ``path`` holds something other than a journal (whose lines are JSON
    objects): a journal is appended to, and must never be appended to another file."""
    if not path.is_file():
        return  # missing (it is made) or a folder (opening says so)
    with path.open("rb") as file:
        start = file.read(16)
    if start.startswith(b"SQLite format 3\0"):
        raise ValueError(f"it is an SQLite database: name it sqlite:///{path.resolve()}")
    if start and not start.startswith(b"{"):
        raise ValueError("it is not an Optuna journal (its lines are JSON objects)")


def _open_database(url: str):
    """Optuna ``RDBStorage`` at ``url`` with heartbeats (SQLite in write-ahead-log mode)."""
    import optuna  # slow to import: only a study loads it

    sqlite = url.startswith("sqlite")
    engine_kwargs = {"connect_args": {"timeout": 60}} if sqlite else None
    try:
        storage = optuna.storages.RDBStorage(url, engine_kwargs=engine_kwargs,
                                             heartbeat_interval=HEARTBEAT_INTERVAL_S,
                                             grace_period=GRACE_PERIOD_S)
    except Exception as error:  # SQLAlchemy's text goes on to a line of links: its first line says it
        said = (str(error).strip().splitlines() or [""])[0]
        raise ConfigError(f"cannot open storage '{url}': {type(error).__name__}: {said}",
                          argument="storage") from None
    if sqlite:
        import sqlalchemy  # optuna's dependency, loaded with it

        # A trial writes a dozen small transactions; with the default rollback journal each
        # waits for a disk sync (~10 ms here). Write-ahead logging without a sync per commit
        # survives a crash of the process (a power cut may lose the last trials, not the file).
        def _pragmas(connection, _record):
            cursor = connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA synchronous=NORMAL")
            cursor.close()

        sqlalchemy.event.listen(storage.engine, "connect", _pragmas)
        storage.engine.dispose()  # connections opened before the listener get it too
    return storage


def quiet_optuna() -> None:
    """Optuna's log at WARNING, and none of the warnings a study here would print anyway."""
    import optuna  # slow to import: only a study loads it

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # The study records the heartbeats itself (ask-and-tell, not Study.optimize).
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")


class Heartbeat:
    """Records the heartbeat of this process's running trials every ``HEARTBEAT_INTERVAL_S``."""

    def __init__(self, storage):
        self.storage = storage
        self.trial_ids: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True, name="ecpid-tune-heartbeat")
        self._thread.start()

    def add(self, trial_id: int) -> None:
        """Beat for ``trial_id`` now and from now on."""
        self.storage.record_heartbeat(trial_id)  # at once: a trial with none is never failed
        with self._lock:
            self.trial_ids.add(trial_id)

    def discard(self, trial_id: int) -> None:
        """Stop beating for ``trial_id`` (it is finished)."""
        with self._lock:
            self.trial_ids.discard(trial_id)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_INTERVAL_S):
            with self._lock:
                ids = list(self.trial_ids)
            for trial_id in ids:
                with contextlib.suppress(Exception):  # a finished trial, a busy database
                    self.storage.record_heartbeat(trial_id)

    def close(self) -> None:
        """Stop the heartbeat thread."""
        self._stop.set()
        self._thread.join(timeout=2 * HEARTBEAT_INTERVAL_S)  # a daemon: never hang on it
