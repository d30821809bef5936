"""Compiled kernels (numba), compiled once a kernel has been called often enough, and
the same functions interpreted until then or where numba is not installed.

A kernel is a module-level function written in the subset of Python numba compiles
(floats, loops, ``math``, numpy arrays). :func:`kernel` marks one; the helpers it calls
are marked with :func:`inline`. A kernel's first ``INTERPRETED_CALLS`` calls in a
process run as the Python it is written in; at the next one numba is imported, the
helpers are registered for compiled callers and the kernel is compiled with
``cache=True`` (the machine code is kept beside the source, in ``__pycache__``, for the
next process). numba's import and set-up cost a process about 1.3 s, which a short run
would spend on a few milliseconds of kernels: it then never pays them (the closed
loop's kernels are called once per control step for all the runs in lockstep, 2000
steps being 20 s of the head at 10 ms; the tyres once per physics step of each car, 2000
steps being 2 s of one car). Without numba (or with ``ECPID_COMPILE=0``) a kernel
is never compiled. Interpreted and compiled, a kernel does the same arithmetic in the
same order, so gives the same numbers, bit for bit (tests compare both, and runs that
switch in the middle): when a kernel compiles changes no result.
This module imports nothing of ecpid.
"""

from __future__ import annotations

import os
from collections.abc import Callable

#: Calls of a kernel run interpreted in a process before it is compiled. An interpreted
#: call costs 10-80 us more than a compiled one (the tyres' 80 us the most), so a long
#: run pays at most about 0.2 s for them; numba's import and set-up cost about 1.3 s.
INTERPRETED_CALLS = 2000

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


class kernel:  # noqa: N801  (used as a decorator)
    """A kernel: called like the function, interpreted for its first
    ``INTERPRETED_CALLS`` calls and compiled from then on where :func:`compiling`;
    ``py_func`` is the function itself."""

    def __init__(self, function: Callable):
        self.py_func = function
        self.__doc__ = function.__doc__
        self.__name__ = function.__name__
        self.calls = 0  # interpreted calls so far
        self._call: Callable | None = None
        KERNELS.append(self)

    def __call__(self, *args):
        call = self._call
        if call is None:
            if self.calls < INTERPRETED_CALLS:
                self.calls += 1
                return self.py_func(*args)
            call = self.compiled()
        return call(*args)

    def compiled(self) -> Callable:
        """The kernel as every later call runs it, compiled now if it is not yet:
        numba's dispatcher (which has ``py_func`` too), or ``py_func`` where not
        :func:`compiling`."""
        if self._call is None:
            self._call = self._compile()
            namespace = self.py_func.__globals__
            if self._call is not self.py_func and namespace.get(self.__name__) is self:
                # The module's later calls go to numba's dispatcher without this wrapper
                # (a few hundred ns a call, in per-step loops).
                namespace[self.__name__] = self._call
        return self._call

    def _compile(self) -> Callable:
        if not compiling():
            return self.py_func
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


def kernel_named(module: str, name: str) -> kernel:
    """The kernel ``name`` defined in module ``module`` (its dotted name), whatever that
    module's name ``name`` is bound to now (numba's dispatcher once compiled)."""
    for k in KERNELS:
        if k.__name__ == name and k.py_func.__module__ == module:
            return k
    raise LookupError(f"no kernel {name!r} in {module!r}")
