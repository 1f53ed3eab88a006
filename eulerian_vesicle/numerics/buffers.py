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
"""

from __future__ import annotations

import sys
from typing import Callable

import numpy as np

__all__ = ["RecyclingPool"]

#: References to a pooled array while :meth:`RecyclingPool._free` inspects it: the
#: pool's list, the loop variable and ``getrefcount``'s own argument.
_POOL_REFERENCES = 3
#: References to each array of its ``base`` chain: its child's ``.base`` and the
#: argument of ``getrefcount`` (the chain walk holds it in a local as well).
_BASE_REFERENCES = 3


class RecyclingPool:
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
        if limit < 0:
            raise ValueError(f"limit must be >= 0, got {limit}")
        self._allocate = allocate
        self._limit = int(limit)
        self._arrays: list[np.ndarray] = []
        self.reused = 0
        self.allocated = 0

    def __len__(self) -> int:
        return len(self._arrays)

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
