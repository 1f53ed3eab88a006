"""Which part of the global grid this process holds, and the collectives over all parts.

A serial run holds everything (:data:`SERIAL`).  A run under MPI holds a *slab*: the
physical arrays are split along the first axis and the spectral (real-FFT) arrays
along the second, the layout of mpi4py-fft's slab decomposition
(:class:`~eulerian_vesicle.numerics.fft.DistributedTransform`, ``docs/parallel.md``).
The last axis is never split, so the half spectrum's Parseval weights and every
operator that works on planes of the last axis stay local.

Every global quantity the physics needs — an integral, the inner products of the
energy law, the maximum speed of the step bound, the multipliers' Gram sums — is a sum
or a maximum of per-process parts.  :meth:`Decomposition.sum` and
:meth:`Decomposition.max` make each of them *one* collective (``MPI_Allreduce`` of
a small vector), so a caller that needs several sums passes them together.  In a
serial run both return their argument unchanged, with no MPI import.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Decomposition", "DecompositionError", "SERIAL", "slab_decomposition"]


class DecompositionError(ValueError):
    """A grid that the processes of a run cannot share (more processes than planes)."""


Span = tuple[int, int]


@dataclass(frozen=True, eq=False)
class Decomposition:
    """One process's part of the global arrays.

    Attributes
    ----------
    real_spans : tuple of (start, stop)
        Index range held along each axis of a physical array.
    spectral_spans : tuple of (start, stop)
        Index range held along each axis of a spectral (real-FFT) array.
    comm : mpi4py communicator or None
        ``None`` for a serial run.
    """

    real_spans: tuple[Span, ...] | None = None
    spectral_spans: tuple[Span, ...] | None = None
    comm: object | None = None
    #: Every process's spans, by this process's own (:meth:`all_spans`): fixed for the
    #: run, gathered once per kind (physical, spectral) on every process alike.
    _span_tables: dict = field(default_factory=dict, init=False, repr=False)

    @property
    def distributed(self) -> bool:
        """Return whether the arrays are split over processes (a communicator is set)."""
        return self.comm is not None

    @property
    def rank(self) -> int:
        """Return this process's rank (0 in a serial run)."""
        return 0 if self.comm is None else self.comm.Get_rank()

    @property
    def size(self) -> int:
        """Return the number of processes sharing the grid (1 in a serial run)."""
        return 1 if self.comm is None else self.comm.Get_size()

    @property
    def is_root(self) -> bool:
        """Return whether this process writes the run's files (rank 0)."""
        return self.rank == 0

    def real_slices(self, shape: tuple[int, ...]) -> tuple[slice, ...]:
        """Return the slices of a global physical array of ``shape`` held here."""
        if self.real_spans is None:
            return tuple(slice(0, n) for n in shape)
        return tuple(slice(a, b) for a, b in self.real_spans)

    def spectral_slices(self, shape: tuple[int, ...]) -> tuple[slice, ...]:
        """Return the slices of a global spectral array of ``shape`` held here."""
        if self.spectral_spans is None:
            return tuple(slice(0, n) for n in shape)
        return tuple(slice(a, b) for a, b in self.spectral_spans)

    # -- collectives -----------------------------------------------------------
    # Only buffer-based (upper-case) MPI calls: nothing is pickled between processes.
    def _allreduce(self, value, op_name: str):
        if self.comm is None:
            return value
        from mpi4py import MPI

        scalar = np.isscalar(value)
        local = np.atleast_1d(np.asarray(value, dtype=float)).copy()
        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=getattr(MPI, op_name))
        return float(out[0]) if scalar else out.reshape(np.shape(value))

    def sum(self, value):
        """Return the sum over processes of ``value`` (a float or a small array): one collective.

        ``MPI_Allreduce``; a serial run returns ``value`` unchanged.
        """
        return self._allreduce(value, "SUM")

    def max(self, value):
        """Return the maximum over processes of ``value`` (a float or a small array): one collective."""
        return self._allreduce(value, "MAX")

    def broadcast_text(self, text: str | None, root: int = 0) -> str:
        """Return ``root``'s string on every process (UTF-8 bytes; two ``MPI_Bcast``).

        Used only for the run's control data (a measurement's row as JSON, an error's
        message); fields never travel this way.
        """
        if self.comm is None:
            return text
        data = (text or "").encode() if self.rank == root else b""
        n = np.array([len(data)], dtype=np.int64)
        self.comm.Bcast(n, root=root)
        if self.rank == root:
            buf = np.frombuffer(data, dtype=np.uint8).copy()
        else:
            buf = np.empty(int(n[0]), np.uint8)
        self.comm.Bcast(buf, root=root)
        return buf.tobytes().decode()

    def all_spans(self, spans: tuple[Span, ...]) -> np.ndarray:
        """Return every process's ``spans`` as an ``(size, ndim, 2)`` int array.

        One ``MPI_Allgather`` the first time a kind of spans is asked for, kept after:
        every process asks for the same kinds in the same order (a physical and a
        spectral span never coincide, their last axes differ), so the caches agree.
        """
        key = tuple(tuple(int(v) for v in span) for span in spans)
        table = self._span_tables.get(key)
        if table is not None:
            return table
        mine = np.asarray(key, dtype=np.int64).reshape(1, -1, 2)
        if self.comm is None:
            return mine
        table = np.empty((self.size,) + mine.shape[1:], dtype=np.int64)
        self.comm.Allgather(mine, table)
        self._span_tables[key] = table
        return table

    def gather_array(self, local: np.ndarray, spans: tuple[Span, ...], global_shape: tuple[int, ...],
                     root: int = 0) -> np.ndarray | None:
        """Assemble a global array on ``root`` from each process's part; ``None`` elsewhere.

        ``local`` holds the index ranges ``spans`` of the last ``len(global_shape)``
        axes; leading (component) axes are kept.  The root receives each part point to
        point and holds the global array (its memory, on the root only).
        """
        if self.comm is None:
            return local
        table = self.all_spans(spans)
        local = np.ascontiguousarray(local)
        lead = local.shape[: local.ndim - len(global_shape)]
        if self.rank != root:
            self.comm.Send(local, dest=root, tag=71)
            return None
        out = np.empty(lead + tuple(global_shape), dtype=local.dtype)
        for r in range(self.size):
            index = (Ellipsis, *(slice(int(a), int(b)) for a, b in table[r]))
            if r == root:
                out[index] = local
            else:
                part = np.empty(out[index].shape, dtype=local.dtype)
                self.comm.Recv(part, source=r, tag=71)
                out[index] = part
        return out

    def scatter_array(self, full: np.ndarray | None, spans: tuple[Span, ...], lead: tuple[int, ...] = (),
                      dtype=float, root: int = 0) -> np.ndarray:
        """Return this process's part ``spans`` of a global array held by ``root``.

        The root sends each process its part (point to point); the others pass
        ``None``.  ``lead`` is the shape of the leading (component) axes.
        """
        if self.comm is None:
            return full
        table = self.all_spans(spans)
        if self.rank != root:
            shape = tuple(lead) + tuple(int(b - a) for a, b in table[self.rank])
            part = np.empty(shape, dtype=dtype)
            self.comm.Recv(part, source=root, tag=72)
            return part
        mine = None
        for r in range(self.size):
            index = (Ellipsis, *(slice(int(a), int(b)) for a, b in table[r]))
            part = np.ascontiguousarray(full[index], dtype=dtype)
            if r == root:
                mine = part
            else:
                self.comm.Send(part, dest=r, tag=72)
        return mine

    def ring_planes(self, local: np.ndarray, first: int, count: int, n: int) -> np.ndarray:
        """Return the planes ``first … first + count − 1`` (mod ``n``) along the first axis.

        ``local`` is this process's slab of an array split along its first axis into
        ``n`` planes (:attr:`real_spans`); every process asks for its own run of planes
        (a slab with its halo, say) in the same call.  The owners send them point to
        point (one ``MPI_Allgather`` of the requests, then non-blocking sends and
        receives); the result is ``(count, *local.shape[1:])``.
        """
        local = np.ascontiguousarray(local)
        out = np.empty((count,) + local.shape[1:], dtype=local.dtype)
        if self.comm is None:
            return local[np.mod(first + np.arange(count), n)]
        spans = self.all_spans(self.real_spans)[:, 0, :]
        asks = np.empty((self.size, 2), dtype=np.int64)
        self.comm.Allgather(np.array([first, count], dtype=np.int64), asks)
        me = self.rank
        x0 = spans[me, 0]

        def owned_by(r: int, start: int, length: int) -> np.ndarray:
            planes = np.mod(start + np.arange(length), n)
            return np.flatnonzero((planes >= spans[r, 0]) & (planes < spans[r, 1]))

        requests, received = [], []
        for r in range(self.size):
            rows = owned_by(r, first, count)
            if rows.size == 0:
                continue
            if r == me:
                out[rows] = local[np.mod(first + rows, n) - x0]
            else:
                buf = np.empty((rows.size,) + local.shape[1:], dtype=local.dtype)
                requests.append(self.comm.Irecv(buf, source=r, tag=73))
                received.append((rows, buf))
        sent = []
        for r in range(self.size):
            if r == me:
                continue
            rows = owned_by(me, int(asks[r, 0]), int(asks[r, 1]))
            if rows.size:
                part = np.ascontiguousarray(local[np.mod(asks[r, 0] + rows, n) - x0])
                sent.append(part)  # kept alive until the sends complete
                requests.append(self.comm.Isend(part, dest=r, tag=73))
        from mpi4py import MPI

        MPI.Request.Waitall(requests)
        for rows, buf in received:
            out[rows] = buf
        return out


#: The decomposition of a serial run: everything held here, no communicator.
SERIAL = Decomposition()


def slab_decomposition(comm, real_slices, spectral_slices) -> Decomposition:
    """Return the decomposition of mpi4py-fft's local slices on ``comm``."""
    def spans(slices):
        return tuple((int(s.start), int(s.stop)) for s in slices)

    return Decomposition(spans(real_slices), spans(spectral_slices), comm)
