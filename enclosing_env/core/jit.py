"""The compiler: numba, and the scalar angle helpers every kernel shares.

Every hot loop of the core is a numba function compiled once per machine (``cache=True``) and
written as a plain loop over environments and robots in the paper's symbols: ``inline`` for the
per-robot and per-environment ("row") functions, inlined into their callers, and ``kernel`` for
the loops over environments. Threads (``set_threads``) split the batch of the fused ideal-world
step into slices run concurrently by the same serial kernel — no second, parallel compilation
(numba's parallel loops compile slowly on kernels this size, and their on-disk cache does not
tell them from the serial ones).

``NUMBA_DISABLE_JIT=1`` turns every kernel back into the Python function it was written as
(``prange`` is then ``range``): slow, but every line can be stepped through in a debugger.

The angle helpers reproduce numpy's float semantics exactly (``np.mod`` is fmod plus a sign fix),
so a kernel gives the bits the numpy expression would.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numba
import numpy as np
from numba.core.dispatcher import Dispatcher

# Kernels loop over environments with ``prange``; compiled serially it is ``range``.
prange = range

__all__ = ["JIT_DISABLED", "announce_compiling", "is_cached", "notice_compiling",
           "kernel", "inline", "prange", "set_threads", "threads", "check_threads", "pick",
           "using_threads", "TWO_PI", "PI", "mod_2pi", "wrap", "angle_mod_2pi_s"]

PI = math.pi
TWO_PI = 2.0 * math.pi

#: True when numba is switched off (``NUMBA_DISABLE_JIT=1``): kernels run as plain Python.
JIT_DISABLED = bool(int(os.environ.get("NUMBA_DISABLE_JIT", "0") or "0"))

_OPTIONS: dict[str, Any] = dict(cache=True, nogil=True, error_model="numpy")


def _copy_callee_scopes_once() -> bool:
    """Make numba's inliner copy a callee's IR in time linear in its size (compiling the kernels
    then takes about half as long). ``InlineWorker.inline_ir`` deep-copies the callee block by
    block, each with a fresh memo, so every block copies the function's whole scope — every
    variable — again: quadratic in the size of a large ``inline="always"`` row function. Here
    the blocks of one copy share one memo per source scope (as one ``deepcopy`` of all blocks
    would: the same objects, shared as in the original IR). Returns whether it applies (numba's
    module has the expected shape); otherwise numba is left as it is."""
    import copy
    import functools
    import types

    from numba.core import inline_closurecall as icc
    from numba.core import ir

    if getattr(icc, "_enclosing_env_linear_copies", False):
        return True
    if getattr(icc, "copy", None) is not copy or not callable(getattr(icc.InlineWorker, "inline_ir", None)):
        return False
    memos: list[dict[int, dict[int, Any]]] = []  # one registry per inline_ir call in progress

    def deepcopy(x: Any, memo: dict[int, Any] | None = None) -> Any:
        if memo is None and memos and isinstance(x, ir.Block):
            memo = memos[-1].setdefault(id(x.scope), {})
        return copy.deepcopy(x, memo)

    original = icc.InlineWorker.inline_ir

    @functools.wraps(original)
    def inline_ir(self: Any, *args: Any, **kwargs: Any) -> Any:
        memos.append({})
        try:
            return original(self, *args, **kwargs)
        finally:
            memos.pop()

    icc.copy = types.SimpleNamespace(deepcopy=deepcopy, copy=copy.copy)
    icc.InlineWorker.inline_ir = inline_ir
    icc._enclosing_env_linear_copies = True
    return True


#: Whether ``_copy_callee_scopes_once`` applies to this numba.
LINEAR_INLINE_COPIES = JIT_DISABLED or _copy_callee_scopes_once()


def inline(fn: Callable) -> Callable:
    """A scalar or per-environment ("row") helper, inlined into its callers at numba's level
    (``inline="always"``): the array views a kernel passes to a row function then cost nothing,
    where a compiled call pays ~25 ns per view and environment."""
    return numba.njit(inline="always", **_OPTIONS)(fn)


def kernel(fn: Callable) -> Callable:
    """A batch loop over environments, compiled (serially: threads split the batch instead,
    see ``set_threads``)."""
    return numba.njit(**_OPTIONS)(fn)


# ------------------------------------------------------------------ the first run
# Compiling takes seconds (once per machine: ``cache=True``); the command line says so before it
# starts (``announce_compiling``), so that a first run does not look hung.
_NOTICE = {"enabled": False, "said": False}


def is_cached(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache holds ``dispatcher`` compiled for this source and this CPU
    (its index file, current, with an entry for this CPU and bytecode): False means its first call
    compiles.
    True for plain functions (``NUMBA_DISABLE_JIT=1``: nothing to compile)."""
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(cache, "_cache_file", None)
    if index is None:
        return not isinstance(dispatcher, Dispatcher)
    try:
        overloads = index._load_index()  # {} when missing, from another numba or for older source
        codegen = dispatcher.targetctx.codegen()
        # an entry for this CPU and this bytecode (the key numba itself looks up)
        return any(cache._index_key(key[0], codegen) == key for key in overloads)
    except Exception:  # noqa: BLE001 - an unreadable index: numba recompiles, so it is not cached
        return False


def announce_compiling(enabled: bool = True) -> None:
    """Let ``notice_compiling`` print (the command line turns it on; the library stays silent)."""
    _NOTICE["enabled"] = bool(enabled)


def notice_compiling(dispatchers: Sequence[Any], seconds: float) -> bool:
    """Print, once per process and only when announcing is on, "compiling the simulator's kernels
    (first run only, about N s)…" on stderr if any of ``dispatchers`` is not cached yet.
    Returns whether it printed."""
    if not _NOTICE["enabled"] or _NOTICE["said"] or JIT_DISABLED or all(is_cached(d) for d in dispatchers):
        return False
    _NOTICE["said"] = True
    print(f"compiling the simulator's kernels (first run only, about {seconds:.0f} s)…", file=sys.stderr, flush=True)
    return True


# The thread count; 1 (serial) by default: this project's machines have two shared cores, and a
# thread pays off only at large B (benchmarks/bench_step.py --threads).
_THREADS = [1]


def check_threads(count: object) -> int:
    """``count`` as a thread count, or a ValueError naming it."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"threads={count!r} is invalid: must be a positive int (1 = serial)")
    if count > numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"threads={count!r} is invalid: numba has {numba.config.NUMBA_NUM_THREADS} threads "
                         "on this machine (NUMBA_NUM_THREADS)")
    return int(count)


def set_threads(count: int | None) -> int:
    """Step the ideal world on ``count`` threads (1: serial; None: one per core). Returns the
    previous setting. The batch is cut into ``count`` slices, each run by the same compiled
    kernel on its own thread (kernels release the GIL), so the results are the serial bits."""
    prev = _THREADS[0]
    count = check_threads(numba.config.NUMBA_NUM_THREADS if count is None else count)
    _THREADS[0] = count
    return prev


def threads() -> int:
    """The current thread count of the batch kernels (``set_threads``)."""
    return _THREADS[0]


class using_threads:  # noqa: N801 - a context manager named like the function it scopes
    """``with using_threads(n): ...`` runs the block's kernels on n threads, then restores."""

    def __init__(self, count: int | None) -> None:
        self.count = count
        self.prev = 1

    def __enter__(self) -> None:
        self.prev = _THREADS[0] if self.count is None else set_threads(self.count)

    def __exit__(self, *exc: object) -> None:
        if self.count is not None:
            set_threads(self.prev)


# ------------------------------------------------------------------ indices
@inline
def pick(b: int, own: bool) -> int:
    """b where ``own`` (each environment has its own row), else 0 (one row shared by all).
    int64 on both sides: numba types a ``prange`` index as unsigned, and unifying it with a
    plain 0 would make the index a float in the threaded kernels."""
    return np.int64(b) if own else np.int64(0)


# ------------------------------------------------------------------ angles
@inline
def mod_2pi(x: float) -> float:
    """``np.mod(x, 2π)`` bit for bit: numpy's float remainder is fmod plus a sign fix (r + 2π
    where r < 0; +0.0 for a zero result). For x in [−2π, 4π) — every angle the step produces —
    fmod is exact and is x, or x − 2π for x ≥ 2π (Sterbenz), so the result is x + k·2π with
    k ∈ {−1, 0, 1}, the very additions numpy performs (x + 0.0 turns −0.0 into +0.0 as numpy
    does); elsewhere (and for NaN) fmod itself, which is several times slower."""
    if x >= 0.0:
        if x < TWO_PI:
            return x + 0.0
        if x < 2.0 * TWO_PI:
            return x - TWO_PI
    elif x >= -TWO_PI:
        return x + TWO_PI
    r = np.fmod(x, TWO_PI)
    if r != 0.0:
        if r < 0.0:
            r += TWO_PI
    else:
        r = 0.0
    return r


@inline
def wrap(a: float) -> float:
    """An angle wrapped to [−π, π): ``dynamics.wrap_angle`` for one value (the same bits)."""
    w = mod_2pi(a + PI) - PI
    if w >= PI:
        w -= TWO_PI
    return w


@inline
def angle_mod_2pi_s(a: float) -> float:
    """a mod 2π in [0, 2π), a result of exactly 2π mapped to 0 (``sensing.angle_mod_2pi``)."""
    r = mod_2pi(a)
    if r >= TWO_PI:
        r = 0.0
    return r
