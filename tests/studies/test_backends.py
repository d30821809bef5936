"""The local process pool's shutdown."""

from ecpid.studies.backends import ProcessPool


def test_an_unclean_close_ends_the_pools_manager_thread():
    """Closed on an error or a Ctrl-C (``clean=False``), the pool's workers are ended and its
    manager thread has finished when ``close`` returns. Left running, that thread closes
    its wake-up pipe while the interpreter's exit hook writes to it (CPython 3.11's
    ``concurrent.futures`` does not lock the two), which printed an ``OSError: Bad file
    descriptor`` traceback after a one-line error (seen once in a full suite run)."""
    for _ in range(5):
        pool = ProcessPool(2)
        assert list(pool.map(abs, [-1, -2, -3])) == [1, 2, 3]
        thread = pool._pool._executor_manager_thread
        processes = list(pool._pool._processes.values())
        assert thread.is_alive()
        pool.close(clean=False)
        assert not thread.is_alive()
        assert not any(p.is_alive() for p in processes)
