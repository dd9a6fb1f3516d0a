"""Compiled kernels on demand: plain Python for a short run, numba once the work pays for it.

The wire model's step (:mod:`smajoint_mj.core.sma`) and the slaved joint's loop
(:mod:`smajoint_mj.sim.slaved`) are plain Python functions marked :func:`kernel`. numba turns
them into one machine-code call per control tick, but importing numba and loading its cached
machine code costs a process ~0.9 s of CPU, as much as ~30,000 bundle-steps of the same code as
plain Python (~30 us each): a 0.5 s run (2,000 bundle-steps) would spend most of its life on it.

So a process runs its kernels as plain Python until the work it asked for (:func:`use_compiled`,
in bundle-steps) passes :data:`THRESHOLD_BUNDLE_STEPS`, then compiles every kernel at once
(:func:`compile_all`) and runs compiled from then on. numba looks up a kernel's callees in its
module's globals when it compiles, so every name that holds a kernel, in every module of the
project, is rebound to its dispatcher before the first compiled call.

The plain and the compiled kernels give the same bits (``tests/test_kernels.py`` checks a run with
every phase of the wire model), so where a process switches changes no result: a task gives the
same numbers in a fresh process and in a pool worker that already compiled.

``SMAJOINT_KERNELS`` overrides the choice: ``compiled`` (from the first call), ``python`` (never
compile) or ``auto`` (the default).
"""
from __future__ import annotations

import os
import sys
from collections.abc import Callable

# Half the break-even work (numba's ~0.9 s against ~30 us a bundle-step in Python): a run that
# stays in Python is never more than ~0.3 s slower than one that compiled at once.
THRESHOLD_BUNDLE_STEPS = 10_000
PACKAGES = ("smajoint_mj", "controllers", "hardware")  # where a name may hold a kernel

_KERNELS: list[Callable] = []  # the plain functions, in definition order
_AFTER_COMPILE: list[Callable[[], None]] = []
_state = {"work": 0, "compiled": False, "available": True}


def kernel(fn: Callable) -> Callable:
    """Mark ``fn`` as a kernel: plain Python until :func:`compile_all`, then numba (``cache=True``).
    A kernel defined once the process has compiled (its module imported later) is compiled at once:
    its callees, imported from modules that were rebound, are dispatchers already."""
    _KERNELS.append(fn)
    if _state["compiled"]:
        from numba import njit

        return njit(cache=True)(fn)
    return fn


def after_compile(hook: Callable[[], None]) -> None:
    """Call ``hook`` once the kernels are dispatchers and before any is called (a cache stamp)."""
    _AFTER_COMPILE.append(hook)
    if _state["compiled"]:
        hook()


def mode() -> str:
    value = os.environ.get("SMAJOINT_KERNELS", "auto").strip().lower() or "auto"
    return value if value in ("auto", "compiled", "python") else "auto"


def compiled() -> bool:
    """Whether the kernels are compiled in this process."""
    return _state["compiled"]


def use_compiled(work: int) -> bool:
    """Count ``work`` bundle-steps about to run; True if they should run compiled (compiling now if
    the process's work has passed the threshold). False where numba is absent."""
    if _state["compiled"]:
        return True
    how = mode()
    if how == "python" or not _state["available"]:
        return False
    _state["work"] += max(0, int(work))
    if how == "compiled" or _state["work"] >= THRESHOLD_BUNDLE_STEPS:
        return compile_all()
    return False


def compile_all() -> bool:
    """Make every kernel a numba dispatcher and rebind every project name that holds one; True if
    the kernels are compiled (False: numba is not installed, the kernels stay plain Python)."""
    if _state["compiled"]:
        return True
    try:
        from numba import njit
    except ImportError:  # numba is a dependency; without it everything still runs, in Python
        _state["available"] = False
        return False
    dispatchers = {id(fn): njit(cache=True)(fn) for fn in _KERNELS}
    plain = {id(fn) for fn in _KERNELS}
    for name, module in list(sys.modules.items()):
        if module is None or name.split(".")[0] not in PACKAGES:
            continue
        names = vars(module)
        for attr, value in list(names.items()):
            if id(value) in plain and callable(value):
                names[attr] = dispatchers[id(value)]
    _state["compiled"] = True
    for hook in _AFTER_COMPILE:
        hook()
    return True


def plain(fn: Callable) -> Callable:
    """The plain Python function of a kernel (itself before :func:`compile_all`)."""
    return getattr(fn, "py_func", fn)
