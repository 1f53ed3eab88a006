"""What a run under MPI does on all processes together: files from the root, fields gathered to it.

A distributed run (:mod:`.parallel`) steps in parallel, each process on its slab of
every field (:mod:`eulerian_vesicle.numerics.decomposition`), and writes one run
directory, the same as a serial run's, from rank 0:

* **checkpoints** are gathered: each field of the level's arrays is assembled on the
  root and written in the serial format, so that a serial run resumes a parallel one
  and back (:func:`gather_arrays`, :func:`scatter_arrays`);
* **outputs**: the fields an output's observers read (the indicator for the surface
  ruler, the velocity for the VTK files) are gathered to the root, which measures and
  writes; the others go on to the next step (:func:`gather_field`);
* **decisions** taken from files (a run directory refused, a checkpoint unreadable)
  are taken by the root and told to all (:func:`agree`), so that every process stops
  with the same error instead of waiting for a partner that has stopped.

Which arrays are fields is read off their shape: an array whose trailing axes are the
grid's physical shape is a physical field, one whose trailing axes are the spectral
shape a spectral field (the two never coincide: the last axes differ, ``N`` against
``N/2 + 1``); every other array (the clock's scalars, the ledger, the multipliers) is
the same on every process and is taken from the root.
"""

from __future__ import annotations

import json
from typing import Callable, Mapping, TypeVar

import numpy as np

from ..numerics.grid import Grid

__all__ = ["field_kind", "gather_arrays", "scatter_arrays", "gather_field", "agree",
           "read_checkpoint_on_root", "world_decomposition"]

T = TypeVar("T")


def field_kind(shape: tuple[int, ...], grid: Grid, local: bool) -> str | None:
    """Return ``"real"``, ``"spectral"`` or ``None`` (not a field) for an array of ``shape``.

    ``local``: compare with this process's slab shapes, else with the global ones.
    """
    nd = grid.ndim
    if len(shape) < nd:
        return None
    tail = tuple(shape[-nd:])
    real = grid.local_shape if local else grid.shape
    spec = grid.local_spectral_shape if local else grid.spectral_shape
    if tail == tuple(real):
        return "real"
    if tail == tuple(spec):
        return "spectral"
    return None


def _spans(grid: Grid, kind: str) -> tuple[tuple[int, int], ...]:
    d = grid.decomposition
    cut = d.real_slices(grid.shape) if kind == "real" else d.spectral_slices(grid.spectral_shape)
    return tuple((s.start, s.stop) for s in cut)


def gather_field(local: np.ndarray, grid: Grid, kind: str = "real") -> np.ndarray | None:
    """Return the global field on the root from each process's slab (``None`` elsewhere).

    Costs the global array on the root: ``N³`` doubles per component for a physical
    field (a 256³ indicator: 134 MB), received from each process in turn.
    """
    d = grid.decomposition
    shape = grid.shape if kind == "real" else grid.spectral_shape
    return d.gather_array(local, _spans(grid, kind), shape)


def gather_arrays(arrays: Mapping[str, np.ndarray], grid: Grid) -> dict[str, np.ndarray] | None:
    """Return a level's named arrays with every field assembled, on the root; ``None`` elsewhere.

    Non-field arrays are the root's own (they are equal on every process).
    """
    d = grid.decomposition
    if not d.distributed:
        return dict(arrays)
    out: dict[str, np.ndarray] = {}
    for name in sorted(arrays):  # one order on every process: the gathers pair up
        value = np.asarray(arrays[name])
        kind = field_kind(value.shape, grid, local=True)
        if kind is None:
            out[name] = value
        else:
            out[name] = gather_field(value, grid, kind)
    return out if d.is_root else None


def scatter_arrays(arrays: Mapping[str, np.ndarray] | None, grid: Grid) -> dict[str, np.ndarray]:
    """Return this process's part of the global named arrays the root holds (others pass ``None``).

    The root sends a manifest first (names, dtypes, shapes: JSON, no pickle), then each
    field's slabs point to point and each other array to all.
    """
    d = grid.decomposition
    if not d.distributed:
        return dict(arrays)
    manifest = None
    if d.is_root:
        manifest = json.dumps([[name, np.asarray(arrays[name]).dtype.str, list(np.shape(arrays[name]))]
                               for name in sorted(arrays)])
    entries = json.loads(d.broadcast_text(manifest))
    out: dict[str, np.ndarray] = {}
    for name, dtype, shape in entries:
        shape = tuple(shape)
        kind = field_kind(shape, grid, local=False)
        full = np.asarray(arrays[name]) if d.is_root else None
        if kind is None:
            kind_of = np.dtype(dtype)
            buf = np.array(full, dtype=kind_of) if d.is_root else np.empty(shape, dtype=kind_of)
            if buf.size:  # as bytes: any fixed dtype (numbers, the stored names' codes) travels
                d.comm.Bcast(buf.reshape(-1).view(np.uint8), root=0)
            out[name] = buf
        else:
            lead = shape[: len(shape) - grid.ndim]
            out[name] = d.scatter_array(full, _spans(grid, kind), lead, dtype=np.dtype(dtype))
    return out


def agree(grid_or_decomposition, action: Callable[[], T],
          errors: tuple[type[BaseException], ...]) -> T | None:
    """Run ``action`` on the root only; raise its error (one of ``errors``) on every process.

    Returns the root's result on the root and ``None`` elsewhere.  An error of another
    type propagates on the root alone (a bug: the command line then aborts the job).
    """
    d = getattr(grid_or_decomposition, "decomposition", grid_or_decomposition)
    if not d.distributed:
        return action()
    result, failure = None, None
    if d.is_root:
        try:
            result = action()
        except errors as exc:
            failure = exc
    told = None
    if failure is not None:
        try:
            told = json.dumps([type(failure).__name__, list(failure.args)])
        except TypeError:  # arguments that are not JSON: the message alone
            told = json.dumps([type(failure).__name__, [str(failure)]])
    said = json.loads(d.broadcast_text(json.dumps(None) if told is None else told))
    if said is None:
        return result
    if failure is not None:
        raise failure
    kind = next((e for e in errors if e.__name__ == said[0]), errors[0])
    raise kind(*said[1])


def world_decomposition():
    """Return the decomposition of the launcher's world before any grid exists (serial: :data:`SERIAL`).

    It serves :func:`agree` and the broadcasts; it holds no slabs.
    """
    from ..numerics.decomposition import SERIAL, Decomposition
    from .parallel import world

    comm = world()
    return SERIAL if comm is None else Decomposition(comm=comm)


def read_checkpoint_on_root(file, decomposition, asked=None):
    """Read a checkpoint on the root; return ``(header, parts)`` there and ``(header, None)`` elsewhere.

    ``asked`` is the path the user gave (for the message).  The header (JSON) is told to
    every process; the arrays stay on the root until
    :func:`scatter_arrays` deals them out.  An unreadable file raises the same
    :class:`~eulerian_vesicle.storage.CheckpointError` on every process.
    """
    from ..storage import CheckpointError
    from .checkpoint import read_checkpoint

    def read():
        if not file.exists():
            raise FileNotFoundError(f"{asked or file} holds no checkpoint.npz to resume from")
        return read_checkpoint(file)

    got = agree(decomposition, read, (CheckpointError, FileNotFoundError))
    if not decomposition.distributed:
        return got
    header = json.loads(decomposition.broadcast_text(json.dumps(got[0]) if decomposition.is_root else None))
    return header, (got[1] if decomposition.is_root else None)
