"""Where a sweep's work runs: in this process, on a local process pool, or on Ray.

A backend offers ``map(fn, items)`` (an iterator of results in order; exceptions propagate),
``run(fn, items)`` (yields ``(item, result)`` as each finishes, ``result`` a
:class:`Lost` when the worker running it was lost) and ``close(clean=...)``; as a
context manager it closes cleanly (waiting for its workers) unless the block raised
(a Ctrl-C included: then its workers are ended).
``fn`` must be a module-level function (workers import it by name) that catches
its own exceptions. Ray is imported only by the Ray backend.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from ecpid.errors import ConfigError, one_of

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Lost:
    """The worker running an item died or vanished: the item has no result."""

    why: str


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


class Backend:
    """What the backends share: ``with open_backend(...) as pool:`` closes the pool."""

    def close(self, *, clean: bool) -> None:
        pass

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.close(clean=exc_type is None)
        return False


class InProcess(Backend):
    """Everything in the calling process, one item after another (``--jobs 1``)."""

    def map(self, fn: Callable, items: Iterable) -> Iterator:
        return map(fn, items)

    def run(self, fn: Callable, items: Iterable) -> Iterator[tuple[Any, Any]]:
        for item in items:
            yield item, fn(item)


def _init_worker(initializer: Callable | None, initargs: tuple) -> None:
    # Ctrl-C is the parent's to handle: it stops the sweep (or study) and ends the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


def _context():
    import multiprocessing

    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        # Workers fork from a clean server (no Python threads, idle BLAS threads aside; no
        # MuJoCo state) that imported the simulation code and readied numba once, so each
        # worker starts in milliseconds.
        context.set_forkserver_preload(["ecpid.studies.preload"])
        return context
    return multiprocessing.get_context("spawn")


def start_worker_server(*, ignoring_ctrl_c: bool = False) -> None:
    """Start now the server that local pools fork their workers from, where the forkserver
    start method exists (multiprocessing's one server, shared with any other forkserver
    process this process starts): it imports the simulation code and readies numba
    (``ecpid.studies.preload``, 1-2 s) while this process does its own start-up.
    ``ignoring_ctrl_c`` (a command's, whose Ctrl-C is its own; main thread only) starts
    it, and so the workers it forks, with SIGINT ignored from the first instant: CPython's
    server ignores it only after its imports, so an early Ctrl-C printed its traceback. A
    server already running is left as it is."""
    if _context().get_start_method() != "forkserver":
        return
    from multiprocessing import forkserver, resource_tracker

    previous = signal.getsignal(signal.SIGINT)
    if not ignoring_ctrl_c or previous is None or threading.current_thread() is not threading.main_thread():
        _spawn_server(forkserver)
        return
    resource_tracker.ensure_running()  # first: it sets and clears its own signal mask
    # An ignored signal stays ignored across exec, and Python then leaves it so. A Ctrl-C
    # in the milliseconds the server takes to spawn is ignored here too.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _spawn_server(forkserver)
    finally:
        signal.signal(signal.SIGINT, previous)


#: The environment variable that tells a starting worker server its parent's pid.
_PARENT = "ECPID_WORKER_SERVER_PARENT"


def _spawn_server(forkserver) -> None:
    """``forkserver.ensure_running()``, the server told this process's pid (``end_with_parent``)."""
    os.environ[_PARENT] = str(os.getpid())
    try:
        forkserver.ensure_running()
    finally:
        os.environ.pop(_PARENT, None)


def end_with_parent() -> None:
    """Have the kernel end this process when its parent ends (Linux's PR_SET_PDEATHSIG;
    elsewhere nothing). For the worker server: a command that stops early (bad input, an
    early Ctrl-C) would otherwise leave it finishing its imports for 1-2 s, holding the
    command's output pipes open; the workers it forks do not inherit the setting."""
    if sys.platform != "linux":
        return
    import ctypes

    ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    parent = os.environ.get(_PARENT)
    if parent is not None and os.getppid() != int(parent):  # it ended before the call
        os._exit(0)


#: Why a pool's first process fails, most often: it imports the calling script as
#: multiprocessing does (``__mp_main__``), and the script's top level starts a pool again,
#: which Python refuses in a process still starting; its workers would then die one by
#: one, and the caller would see only a broken pool.
WORKERS_FAILED = ("worker processes cannot start (the first exited with code {code}); from a script, "
                  "call ecpid under 'if __name__ == \"__main__\":' (each worker imports the script), "
                  "or run it in one process (jobs=1; for tune, workers=1)")


class ProcessPool(Backend):
    """A local pool of ``jobs`` worker processes (forkserver, else spawn; never fork,
    which would copy the parent's threads and open files). ``initializer(*initargs)``
    runs once in each worker; workers ignore Ctrl-C, which is the parent's."""

    def __init__(self, jobs: int, *, initializer: Callable | None = None, initargs: tuple = ()):
        from concurrent.futures import ProcessPoolExecutor

        self.jobs = jobs
        self._context = _context()
        self._server_ready = self._context.get_start_method() != "forkserver"
        if not self._server_ready:
            start_worker_server()  # if not running yet; not waited for
        self._pool = ProcessPoolExecutor(max_workers=jobs, mp_context=self._context,
                                         initializer=_init_worker, initargs=(initializer, initargs))

    def _wait_for_server(self) -> None:
        """Before the first work is sent, fork one trivial process from the server and wait
        for it. A worker the server forks only once its imports are done (1-2 s) outlives a
        Ctrl-C meanwhile: it then starts for a pool already closed, and prints a traceback.
        Once the server has forked one, it forks the workers at once. RuntimeError, saying
        why, if the probe fails: every worker would (see :data:`WORKERS_FAILED`)."""
        if not self._server_ready:
            probe = self._context.Process(target=int, daemon=True)
            probe.start()
            probe.join()
            code = probe.exitcode
            probe.close()
            if code != 0:
                raise RuntimeError(WORKERS_FAILED.format(code=code))
            self._server_ready = True

    def map(self, fn: Callable, items: Iterable) -> Iterator:
        self._wait_for_server()
        items = list(items)
        chunk = max(1, len(items) // (4 * self.jobs))  # few messages, still balanced
        return self._pool.map(fn, items, chunksize=chunk)

    def run(self, fn: Callable, items: Iterable) -> Iterator[tuple[Any, Any]]:
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        self._wait_for_server()
        futures = {self._pool.submit(fn, item): item for item in items}
        for future in as_completed(futures):
            try:
                result = future.result()
            except BrokenProcessPool as error:
                result = Lost(f"worker process died: {error}")
            yield futures[future], result

    def close(self, *, clean: bool) -> None:
        if not clean:  # interrupted: running workers would otherwise finish their runs
            for process in list((getattr(self._pool, "_processes", None) or {}).values()):
                process.terminate()
        # Wait even so (the workers are ended: milliseconds): a manager thread left running
        # closes its wake-up pipe while the interpreter's exit hook writes to it, which
        # CPython 3.11 does not lock, and a traceback follows the last line printed.
        self._pool.shutdown(wait=True, cancel_futures=True)


def import_ray():
    """The ``ray`` module, or ConfigError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError("the ray backend needs Ray: pip install 'ecpid[ray]'", argument="backend") from None
    return ray


class Ray(Backend):
    """Ray tasks of one CPU each: on the instance already initialised, else on the
    cluster at ``RAY_ADDRESS``, else on a new local instance with ``jobs`` CPUs.

    ``map`` runs in the calling process: scenario files are read where they are.
    """

    def __init__(self, jobs: int):
        self.ray = import_ray()
        self.jobs = jobs
        self._started = False
        self._pending: list = []

    def map(self, fn: Callable, items: Iterable) -> Iterator:
        return map(fn, items)

    def run(self, fn: Callable, items: Iterable) -> Iterator[tuple[Any, Any]]:
        ray = self.ray
        items = list(items)
        if not items:  # all stored already: no need to start Ray
            return
        if not ray.is_initialized():
            address = os.environ.get("RAY_ADDRESS")
            try:
                if address:
                    ray.init()  # reads RAY_ADDRESS
                else:
                    ray.init(num_cpus=self.jobs, include_dashboard=False, log_to_driver=False)
            except Exception as error:  # Ray raises several kinds; the user needs one line
                where = f"the Ray cluster at RAY_ADDRESS={address}" if address else "a local Ray instance"
                first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
                raise ConfigError(f"cannot start {where}: {first}", argument="backend") from None
            self._started = True
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        items_of = {remote.remote(item): item for item in items}
        self._pending = list(items_of)
        while self._pending:
            # In batches, so a sweep of many runs does not rescan every pending ref per run.
            ready, self._pending = ray.wait(self._pending, num_returns=min(len(self._pending), 64),
                                            timeout=0.5)
            for ref in ready:
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as error:  # worker or node lost
                    result = Lost(f"ray task failed: {type(error).__name__}: {error}")
                yield items_of.pop(ref), result

    def close(self, *, clean: bool) -> None:
        for ref in self._pending:
            self.ray.cancel(ref, force=True)
        self._pending = []
        if self._started:
            self.ray.shutdown()
            self._started = False


def open_backend(name: str, jobs: int | None) -> Backend:
    """The backend ``name`` (``local`` or ``ray``) with ``jobs`` workers (None: every core
    this process may use, :func:`default_jobs`)."""
    if jobs is None:
        jobs = default_jobs()
    if name == "ray":
        return Ray(jobs)
    if name == "local":
        return InProcess() if jobs == 1 else ProcessPool(jobs)
    raise ConfigError(f"unknown backend '{name}'; allowed: {one_of(BACKENDS)}", argument="backend")
