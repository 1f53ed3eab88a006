"""What a run under MPI does on all processes together: files from the root, fields gathered to it.

A distributed run (:mod:`.parallel`) steps in parallel, each process on its slab of
every field (:mod:`eulerian_vesicle.numerics.decomposition`), and writes one run
directory, the same as a serial run's, from rank 0:

* **checkpoints** are gathered: each field of the level's arrays is assembled on the
  root in turn and written in the serial format, so that a serial run resumes a
  parallel one and back (:func:`save_gathered_checkpoint`, :func:`scatter_checkpoint`);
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

__all__ = ["field_kind", "gather_field", "save_gathered_checkpoint", "scatter_checkpoint", "agree",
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


def save_gathered_checkpoint(path, header: Mapping[str, object], arrays: Mapping[str, np.ndarray],
                             grid: Grid) -> None:
    """Write a level's checkpoint from every process's arrays: each field gathered to the root in turn.

    Collective.  The root writes the serial format member by member
    (:func:`~eulerian_vesicle.storage.save_checkpoint_items`), so that it holds one
    gathered field at a time; non-field arrays are the root's own.  A write that fails
    on the root (a full disk) raises the same ``OSError`` on every process, after the
    remaining fields have been gathered (the others are sending them).
    """
    from ..storage import save_checkpoint_items

    d = grid.decomposition
    names = sorted(arrays)  # one order on every process: the gathers pair up

    def gathered():
        for name in names:
            value = np.asarray(arrays[name])
            kind = field_kind(value.shape, grid, local=True)
            yield name, (value if kind is None else gather_field(value, grid, kind))

    def write() -> None:
        items = gathered()
        try:
            save_checkpoint_items(path, header, items)
        except OSError:
            for _ in items:  # the others are still sending their slabs
                pass
            raise

    if d.is_root:
        agree(d, write, (OSError,))
    else:
        for _ in gathered():
            pass
        agree(d, lambda: None, (OSError,))


def scatter_checkpoint(file, names: list[str] | None, grid: Grid) -> dict[str, np.ndarray]:
    """Return this process's part of a checkpoint's arrays, read by the root one at a time.

    Collective; ``names`` is the root's list of the file's arrays (``None`` elsewhere).
    Before each array the root tells its name, dtype and shape (JSON, no pickle), or
    that the file is damaged there (every process then raises the same
    :class:`~eulerian_vesicle.storage.CheckpointError`); then a field's slabs go to
    their processes and any other array to all.
    """
    from ..storage import CheckpointError, read_checkpoint_arrays

    d = grid.decomposition
    reader = read_checkpoint_arrays(file, names) if d.is_root else None
    out: dict[str, np.ndarray] = {}
    while True:
        told, full = None, None
        if d.is_root:
            try:
                name, full = next(reader)
                told = json.dumps({"name": name, "dtype": full.dtype.str, "shape": list(full.shape)})
            except StopIteration:
                told = json.dumps({"done": True})
            except CheckpointError as exc:
                told = json.dumps({"error": str(exc)})
        said = json.loads(d.broadcast_text(told))
        if "done" in said:
            return out
        if "error" in said:
            raise CheckpointError(said["error"])
        shape, dtype = tuple(said["shape"]), np.dtype(said["dtype"])
        kind = field_kind(shape, grid, local=False)
        if kind is None:
            buf = np.array(full, dtype=dtype) if d.is_root else np.empty(shape, dtype=dtype)
            if buf.size:  # as bytes: any fixed dtype (numbers, the stored names' codes) travels
                d.comm.Bcast(buf.reshape(-1).view(np.uint8), root=0)
            out[said["name"]] = buf
        else:
            lead = shape[: len(shape) - grid.ndim]
            out[said["name"]] = d.scatter_array(full, _spans(grid, kind), lead, dtype=dtype)
        del full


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
    """Read a checkpoint's header on the root and tell every process.

    Serially: ``(header, parts)`` with the arrays (:func:`~.checkpoint.read_checkpoint`).
    In parallel: ``(header, names)`` on the root and ``(header, None)`` elsewhere; the
    arrays are read later, one at a time, by :func:`scatter_checkpoint`.  ``asked`` is
    the path the user gave (for the message).  An unreadable file raises the same
    :class:`~eulerian_vesicle.storage.CheckpointError` on every process.
    """
    from ..storage import CheckpointError
    from .checkpoint import read_checkpoint, read_checkpoint_header

    def read():
        if not file.exists():
            raise FileNotFoundError(f"{asked or file} holds no checkpoint.npz to resume from")
        # a parallel run reads only the header and the names here (scatter_checkpoint reads the rest)
        return read_checkpoint_header(file) if decomposition.distributed else read_checkpoint(file)

    got = agree(decomposition, read, (CheckpointError, FileNotFoundError))
    if not decomposition.distributed:
        return got
    header = json.loads(decomposition.broadcast_text(json.dumps(got[0]) if decomposition.is_root else None))
    return header, (got[1] if decomposition.is_root else None)
