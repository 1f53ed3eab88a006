"""Recycling of the large arrays that frozen, step-by-step states are made of.

A solver whose states are immutable (a new level each step, the old one left intact
for whoever still holds it) allocates its new arrays every step.  Fresh memory is
expensive out of proportion: the kernel zeroes every page it hands out, so a fresh
``(3, 128, 128, 65)`` complex array costs 8 ms to allocate and first write against
~3 ms to overwrite a recycled one (measured on the 2-core development machine) —
about a sixth of a Navier–Stokes step at 128³, for three such arrays per step.
glibc's ``malloc`` cannot be told to keep blocks that large (its mmap threshold is
capped at 32 MiB), so the solver keeps them itself.

:class:`RecyclingPool` hands out arrays and takes one back only when nothing outside
the pool refers to it *or to any view of it*: CPython reference counts of the array
and of every array in its ``base`` chain (numpy views point at the memory's owner,
so a view held anywhere raises the owner's count).  A state the caller still holds
is therefore never overwritten; states that were dropped give their memory back.

:class:`ScratchPool` does the same for arrays whose size changes from call to call
(the surface ruler's per-cell coefficients, whose count follows the surface): flat
buffers handed out as views of the size asked for, under the same rule.
"""

from __future__ import annotations

import sys
from typing import Callable

import numpy as np

__all__ = ["RecyclingPool", "ScratchPool", "prefaulted_empty"]

#: References to a pooled array while :meth:`RecyclingPool._free` inspects it: the
#: pool's list, the loop variable and ``getrefcount``'s own argument.
_POOL_REFERENCES = 3
#: References to each array of its ``base`` chain: its child's ``.base`` and the
#: argument of ``getrefcount`` (the chain walk holds it in a local as well).
_BASE_REFERENCES = 3


class _Pool:
    """What both pools keep: at most ``limit`` arrays, and counts of reuses and allocations."""

    def __init__(self, limit: int) -> None:
        if limit < 0:
            raise ValueError(f"limit must be >= 0, got {limit}")
        self._limit = int(limit)
        self._arrays: list[np.ndarray] = []
        self.reused = 0
        self.allocated = 0

    def __len__(self) -> int:
        return len(self._arrays)


class RecyclingPool(_Pool):
    """Arrays of one shape and dtype, reused once no one else refers to them.

    Parameters
    ----------
    allocate : callable
        Makes a new array (e.g. an FFT-aligned buffer).
    limit : int
        Most arrays the pool keeps track of; beyond it, ``take`` returns fresh,
        untracked arrays (so a caller that keeps every state costs no more memory
        than without the pool, plus ``limit`` arrays).
    """

    def __init__(self, allocate: Callable[[], np.ndarray], limit: int = 8) -> None:
        super().__init__(limit)
        self._allocate = allocate

    @staticmethod
    def _unshared(base: object) -> bool:
        while isinstance(base, np.ndarray):
            if sys.getrefcount(base) > _BASE_REFERENCES:
                return False
            base = base.base
        return True

    def take(self) -> np.ndarray:
        """Return an array nobody else refers to (its contents are garbage)."""
        for a in self._arrays:
            if sys.getrefcount(a) <= _POOL_REFERENCES and self._unshared(a.base):
                self.reused += 1
                return a
        a = self._allocate()
        self.allocated += 1
        if len(self._arrays) < self._limit:
            self._arrays.append(a)
        return a


def prefaulted_empty(shape, dtype=float) -> np.ndarray:
    """Return a new array written once from the calling thread (contents: zeros).

    Its pages are faulted in here, before a parallel kernel writes it: fresh pages first
    written by two threads of a numba ``prange`` at once cost 57–60 ms for 12 MB on the
    2-core development VM (the page faults contend), against 0.55 ms from one thread and
    0.4 ms to rewrite them.
    """
    a = np.empty(shape, dtype=dtype)
    a.fill(0)
    return a


#: Growth of a :class:`ScratchPool` buffer when none fits: a new buffer holds this
#: multiple of the request, so that a slowly growing surface does not allocate anew at
#: every call.
SCRATCH_GROWTH = 1.25


class ScratchPool(_Pool):
    """Flat buffers of one dtype, handed out as arrays of any shape that fits.

    :meth:`take` returns a view of the first buffer that nothing outside the pool refers
    to (the rule of :class:`RecyclingPool`: the view handed out earlier, or any view of
    it, keeps its buffer taken) and that is large enough.  When none is, an idle buffer
    that is too small is replaced by one :data:`SCRATCH_GROWTH` times the request, or a
    new one is kept while fewer than ``limit`` are; beyond that the array is fresh and
    untracked.  The pool holds at most ``limit`` buffers between calls: their memory
    stays with the process, which is the point (fresh pages cost the kernel's zeroing,
    ``numerics/buffers.py``'s docstring).

    A new buffer is :func:`prefaulted_empty`, before any compiled kernel touches it.

    Parameters
    ----------
    dtype : numpy dtype
    limit : int
        Most buffers kept.
    """

    def __init__(self, dtype=float, limit: int = 2) -> None:
        super().__init__(limit)
        self._dtype = np.dtype(dtype)

    def take(self, shape: tuple[int, ...]) -> np.ndarray:
        """Return a C-contiguous array of ``shape`` that nobody else refers to (contents are garbage)."""
        shape = tuple(int(n) for n in shape)
        size = int(np.prod(shape, dtype=np.int64))
        idle_small = -1
        for i in range(len(self._arrays)):  # not enumerate: its reused tuple holds a reference
            buf = self._arrays[i]
            if sys.getrefcount(buf) > _POOL_REFERENCES:
                continue
            if buf.size >= size:
                self.reused += 1
                return buf[:size].reshape(shape)
            idle_small = i
        self.allocated += 1
        if idle_small < 0 and len(self._arrays) >= self._limit:
            return np.empty(shape, dtype=self._dtype)
        buf = prefaulted_empty(max(size, int(SCRATCH_GROWTH * size)), self._dtype)
        if idle_small >= 0:
            self._arrays[idle_small] = buf
        else:
            self._arrays.append(buf)
        return buf[:size].reshape(shape)
