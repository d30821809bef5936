"""Compiled kernels (numba), compiled once a process has spent long enough in them
interpreted, and the same functions interpreted until then or where numba is not
installed.

A kernel is a module-level function written in the subset of Python numba compiles
(floats, loops, ``math``, numpy arrays). :func:`kernel` marks one; the helpers it calls
are marked with :func:`inline`. A process runs its kernels as the Python they are
written in until it has spent ``INTERPRETED_SECONDS`` in them; from then on each kernel
compiles at its next call (numba imported, the helpers registered for compiled callers,
``cache=True``: the machine code is kept beside the source, in ``__pycache__``, for the
next process). numba's import and set-up cost a process about 1.3 s, which a short run
would spend on a few milliseconds of kernels: it then never pays them; a long one pays
at most ``INTERPRETED_SECONDS`` more than compiled from the start. Without numba (or
with ``ECPID_COMPILE=0``) a kernel is never compiled; a process that will run many runs
(a study's worker) skips the interpreted start with :func:`compile_from_now`.
Interpreted and compiled, a kernel
does the same arithmetic in the same order, so gives the same numbers, bit for bit
(tests compare both, and runs that switch in the middle): when a kernel compiles changes
no result. A kernel whose loops are slow as Python (a network's matrix products) may name
an ``interpreted`` twin: whole-array numpy doing the same operations element by element
in the same order, which its interpreted calls run instead (a test holds the two, and the
compiled kernel, to the same bits).
This module imports nothing of ecpid.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

#: Seconds a process spends in interpreted kernels before they compile: an interpreted
#: call is 10 to 100 times slower than a compiled one (the tyres: 85 us against 4.4 us),
#: and numba's import and set-up cost about 1.3 s. Measured on calls, not counted in
#: calls: a bank's kernels loop over its lanes, so a call's cost grows with the batch.
INTERPRETED_SECONDS = 0.3

_interpreted_s = 0.0  # what this process has spent in interpreted kernels so far

#: Every kernel defined so far (its module imported), in the order defined.
KERNELS: list[kernel] = []


def inline(function: Callable) -> Callable:
    """Mark a helper that kernels call: compiled with them (numba's ``register_jitable``)."""
    function.__ecpid_inline__ = True
    return function


def compiling() -> bool:
    """Whether kernels are compiled here: numba is importable and not turned off."""
    if os.environ.get("ECPID_COMPILE", "1") == "0":
        return False
    try:
        import numba  # noqa: F401  (only whether it is there)
    except ImportError:
        return False
    return True


def compile_from_now() -> None:
    """From now on every kernel compiles at its next call (where :func:`compiling`; numba
    imported now): for a process that will spend long in its kernels from its first run,
    a study's worker, whose first runs would otherwise be interpreted (tens of times
    slower) before numba's import holds up a run in the middle."""
    global _interpreted_s
    if compiling():
        _interpreted_s = max(_interpreted_s, INTERPRETED_SECONDS)


def _ready() -> int:
    return 0


def prepare_compiler() -> None:
    """Import numba and ready its compiler now (where :func:`compiling`), by compiling a
    trivial function: what a process's first compiled kernel would wait for otherwise
    (0.6-1 s: numba loads its registries, scipy.linalg among them). For a process that
    others fork from (``ecpid.studies.preload``); the kernels are not compiled."""
    if compiling():
        from numba import njit

        njit(_ready)()


class kernel:  # noqa: N801  (used as a decorator)
    """A kernel: called like the function, interpreted until the process has spent
    ``INTERPRETED_SECONDS`` in its kernels and compiled from then on where
    :func:`compiling`; ``py_func`` is the function itself, ``interpreted`` what its
    interpreted calls run (``py_func`` unless a twin is given: see the module docstring)."""

    def __init__(self, function: Callable, interpreted: Callable | None = None):
        self.py_func = function
        self.interpreted = interpreted or function
        self.__doc__ = function.__doc__
        self.__name__ = function.__name__
        self._call: Callable | None = None
        KERNELS.append(self)

    def __call__(self, *args):
        global _interpreted_s
        call = self._call
        if call is None:
            if _interpreted_s < INTERPRETED_SECONDS:
                started = time.perf_counter()
                try:
                    return self.interpreted(*args)
                finally:
                    _interpreted_s += time.perf_counter() - started
            call = self.compiled()
        return call(*args)

    def compiled(self) -> Callable:
        """The kernel as every later call runs it, compiled now if it is not yet:
        numba's dispatcher (which has ``py_func`` too), or ``interpreted`` where not
        :func:`compiling`."""
        if self._call is None:
            self._call = self._compile()
            namespace = self.py_func.__globals__
            if self._call is not self.interpreted and namespace.get(self.__name__) is self:
                # The module's later calls go to numba's dispatcher without this wrapper
                # (a few hundred ns a call, in per-step loops).
                namespace[self.__name__] = self._call
        return self._call

    def _compile(self) -> Callable:
        if not compiling():
            return self.interpreted
        # Imported here, when first compiling: see the module docstring.
        from numba import njit
        from numba.extending import register_jitable

        namespace = self.py_func.__globals__
        for name, value in list(namespace.items()):
            if getattr(value, "__ecpid_inline__", False) and not getattr(value, "__ecpid_registered__", False):
                registered = register_jitable(value)
                registered.__ecpid_inline__ = registered.__ecpid_registered__ = True
                namespace[name] = registered  # compiled callers see the registered helper
        return njit(cache=True)(self.py_func)


def kernel_with(interpreted: Callable) -> Callable[[Callable], kernel]:
    """Mark a kernel (as :class:`kernel` does) whose interpreted calls run ``interpreted``."""
    return lambda function: kernel(function, interpreted)


def kernel_named(module: str, name: str) -> kernel:
    """The kernel ``name`` defined in module ``module`` (its dotted name), whatever that
    module's name ``name`` is bound to now (numba's dispatcher once compiled)."""
    for k in KERNELS:
        if k.__name__ == name and k.py_func.__module__ == module:
            return k
    raise LookupError(f"no kernel {name!r} in {module!r}")
