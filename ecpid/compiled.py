"""Compiled kernels (numba), imported and compiled on first use, and the same functions
interpreted where numba is not installed.

A kernel is a module-level function written in the subset of Python numba compiles
(floats, loops, ``math``, numpy arrays). :func:`kernel` marks one; the helpers it calls
are marked with :func:`inline`. On the kernel's first call numba is imported (its import
costs about 0.4 s, which a process that never runs a kernel does not pay), the helpers
are registered for compiled callers, and the kernel is compiled with ``cache=True``
(the machine code is kept beside the source, in ``__pycache__``, for the next process).
Without numba (or with ``ECPID_COMPILE=0``) the kernel runs as the Python it is written
in: the same arithmetic in the same order, so the same numbers (tests compare both).
This module imports nothing of ecpid.
"""

from __future__ import annotations

import os
from collections.abc import Callable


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
    """A kernel: called like the function, compiled on the first call where
    :func:`compiling`; ``py_func`` is the function itself."""

    def __init__(self, function: Callable):
        self.py_func = function
        self.__doc__ = function.__doc__
        self.__name__ = function.__name__
        self._call: Callable | None = None

    def __call__(self, *args):
        call = self._call
        if call is None:
            call = self._call = self._compile()
            namespace = self.py_func.__globals__
            if call is not self.py_func and namespace.get(self.__name__) is self:
                # The module's later calls go to numba's dispatcher without this wrapper
                # (a few hundred ns a call, in per-step loops); it has ``py_func`` too.
                namespace[self.__name__] = call
        return call(*args)

    def _compile(self) -> Callable:
        if not compiling():
            return self.py_func
        # Imported here, on the first call: see the module docstring.
        from numba import njit
        from numba.extending import register_jitable

        namespace = self.py_func.__globals__
        for name, value in list(namespace.items()):
            if getattr(value, "__ecpid_inline__", False) and not getattr(value, "__ecpid_registered__", False):
                registered = register_jitable(value)
                registered.__ecpid_inline__ = registered.__ecpid_registered__ = True
                namespace[name] = registered  # compiled callers see the registered helper
        return njit(cache=True)(self.py_func)
