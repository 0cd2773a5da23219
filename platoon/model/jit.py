"""Compiled kernels: numba for the embedded engine, the same Python source everywhere else.

A kernel is a plain Python function over numpy arrays (a loop over the vehicles, scalar IEEE
arithmetic in the order of the model's equations). The engine runs it compiled (`compiled`),
which is what makes a step cheap: one pass over the vehicles instead of a hundred numpy calls,
each paying its overhead on a few hundred elements. Everything else (a CAV node planning its
one vehicle, the string-stability suite, tests) runs the same function interpreted, so a node
never pays numba's start-up (about a second and a hundred MB per process) and a lockstep run
still equals the embedded one bit for bit: numba compiles without fast-math, so it neither
reorders nor fuses (no FMA) the arithmetic, and `math.sqrt` is correctly rounded in both.

numba is imported on the first call of `compiled`, not with this module; compiled kernels are
cached on disk (`cache=True`, next to the source), so only the first process compiles.
`PLATOON_JIT=0` in the environment runs every kernel interpreted (slow: for tests that check
the compiled engine against the interpreted one, and for debugging a kernel in pdb).
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_compiled: dict[Callable[..., Any], Callable[..., Any]] = {}


def compiled(kernel: F) -> F:
    """`kernel` compiled by numba (once per process; numpy's error model: x / 0 is inf, not an
    exception, as in the numpy code the kernels replace)."""
    found = _compiled.get(kernel)
    if found is None and os.environ.get("PLATOON_JIT", "1") == "0":
        found = _compiled[kernel] = kernel
    if found is None:
        numba = importlib.import_module("numba")
        found = numba.njit(cache=True, error_model="numpy")(kernel)
        _compiled[kernel] = found
    return found  # type: ignore[return-value]


def kernel(fn: F, on: bool) -> F:
    """`fn` compiled if `on`, else `fn` itself (interpreted)."""
    return compiled(fn) if on else fn
