"""Compiled kernels: the per-pair inner loops as machine code (numba).

The live path's per-pair work is a few hundred small array operations per target
(radial edge profiles, ellipse fits, outlier loops). In numpy each costs its call
overhead (~5-15 k instructions) whatever the array size, so on the Raspberry Pi budget
(issue 13: <= 10 M instructions per pair, decoding included) the overhead, not the
arithmetic, dominated. A kernel here is one compiled call per view.

Rules for a kernel:

- Decorate with :func:`kernel` (numba ``njit`` with this project's settings: cached
  machine code on disk, the GIL released, numpy's error model, no fast-math so results
  are the IEEE ones and agree across x86-64 and aarch64 to rounding).
- Pure functions on arrays and scalars, shapes documented like every geometry
  function; no Python objects, no exceptions for bad data (return a status or NaN).
- Each kernel is tested against the simulator's truth and against a plain numpy
  reference written in the test (tests/…).
- Compile before the first pair: call :func:`warm` with a small example input from
  the code that builds the target (targets are built before a source starts), so a
  live camera's watchdog never sees a pair that waited for the compiler. The first
  run on a machine compiles (~0.5-3 s per kernel); later processes load the cache.

``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python (slow; for debugging).
``NUMBA_CACHE_DIR`` moves the cache (default: ``__pycache__`` beside the module, or
the user cache when that is not writable).

Dependency: numba (BSD-2-Clause, wheels for x86-64 and aarch64 Linux on PyPI).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

_WARMED: set[int] = set()


def kernel(fn: F) -> F:
    """``fn`` compiled with numba's ``njit`` (cache=True, nogil=True,
    error_model="numpy", fastmath off)."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)  # type: ignore[return-value]


def inline_kernel(fn: F) -> F:
    """:func:`kernel` inlined into the kernels that call it (numba's ``inline="always"``:
    its body is compiled into each caller, no call per use). For the few-line helpers a
    kernel calls in its inner loop (a bilinear sample, an undistortion): as a call they
    cost ~5-10 % of the loop. Called from Python it is an ordinary kernel."""
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)  # type: ignore[return-value]


def warm(fn: Callable[..., Any], *example: Any) -> None:
    """Compile ``fn`` (a :func:`kernel`) for the argument types of ``example`` now,
    by calling it once (once per process and kernel; later calls return at once)."""
    key = id(fn)
    if key in _WARMED:
        return
    fn(*example)
    _WARMED.add(key)
