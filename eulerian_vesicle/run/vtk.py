"""Fields as VTK XML image data (``.vti``) and a ``.pvd`` collection of their times.

ParaView (and VTK's ``vtkXMLImageDataReader``) open both directly.  A ``.vti`` file
holds point data on the grid's nodes — ``WholeExtent`` ``0 … N−1`` per axis,
``Origin`` the node ``(0, 0, 0)`` (``−L/2`` per axis), ``Spacing`` ``h`` — as
``Float64`` arrays in raw appended binary (little-endian, each block preceded by its
byte count as ``UInt64``; ``x`` varies fastest, a vector's components interleaved),
and its time as the field-data array ``TimeValue``.  The periodic box's duplicate
node at ``+L/2`` is not written.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..storage import RunFileError, atomic_write_bytes, atomic_write_text

__all__ = ["write_vti", "PvdCollection"]


def _point_data(values: np.ndarray, shape: tuple[int, ...]) -> tuple[int, bytes]:
    """Return ``(components, bytes)`` of a scalar ``shape`` or vector ``(c, *shape)`` field."""
    a = np.asarray(values, dtype="<f8")
    if a.shape == shape:
        return 1, np.ascontiguousarray(a.transpose(2, 1, 0)).tobytes()
    if a.ndim == 4 and a.shape[1:] == shape:
        return a.shape[0], np.ascontiguousarray(np.transpose(a, (3, 2, 1, 0))).tobytes()
    raise ValueError(f"a field of shape {a.shape} is neither {shape} nor (components, *{shape})")


def write_vti(path: str | Path, fields: Mapping[str, np.ndarray], spacing: Sequence[float],
              origin: Sequence[float], time: float | None = None) -> Path:
    """Write ``fields`` (name → scalar ``(nx, ny, nz)`` or vector ``(3, nx, ny, nz)``) atomically.

    Parameters
    ----------
    path : path
    fields : mapping of str to array
        Point data on the grid's nodes (index ``[i, j, k]`` at ``origin + (i, j, k) h``).
    spacing, origin : sequence of 3 floats
    time : float, optional
        Stored as the field-data array ``TimeValue``.

    Returns
    -------
    Path
    """
    if not fields:
        raise ValueError("write_vti needs at least one field")
    shape = None
    blocks, arrays_xml = [], []
    offset = 0
    scalars = vectors = None
    for name, values in fields.items():
        if shape is None:
            v = np.asarray(values)
            shape = v.shape if v.ndim == 3 else v.shape[1:]
            if len(shape) != 3:
                raise ValueError(f"field {name!r} has shape {v.shape}: a 3D grid is needed")
        comps, data = _point_data(values, shape)
        if comps == 1:
            scalars = scalars or name
        elif comps == 3:
            vectors = vectors or name
        arrays_xml.append(f'        <DataArray type="Float64" Name="{name}" NumberOfComponents="{comps}" '
                          f'format="appended" offset="{offset}"/>')
        block = np.array([len(data)], dtype="<u8").tobytes() + data
        blocks.append(block)
        offset += len(block)
    extent = " ".join(f"0 {n - 1}" for n in shape)
    attrs = "".join(f' {k}="{v}"' for k, v in (("Scalars", scalars), ("Vectors", vectors)) if v)
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="ImageData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        f'  <ImageData WholeExtent="{extent}" Origin="{" ".join(repr(float(o)) for o in origin)}" '
        f'Spacing="{" ".join(repr(float(h)) for h in spacing)}">',
    ]
    if time is not None:
        lines += ["    <FieldData>",
                  f'      <DataArray type="Float64" Name="TimeValue" NumberOfTuples="1" format="ascii">'
                  f"{float(time)!r}</DataArray>",
                  "    </FieldData>"]
    lines += [f'    <Piece Extent="{extent}">', f"      <PointData{attrs}>", *arrays_xml,
              "      </PointData>", "    </Piece>", "  </ImageData>", '  <AppendedData encoding="raw">',
              "   _"]
    head = ("\n".join(lines)).encode()
    tail = b"\n  </AppendedData>\n</VTKFile>\n"
    atomic_write_bytes(Path(path), head + b"".join(blocks) + tail)
    return Path(path)


class PvdCollection:
    """A ``.pvd`` file listing ``.vti`` files with their times, rewritten atomically.

    Parameters
    ----------
    path : path
        The ``.pvd`` file; its datasets' ``file`` attributes are relative to its folder.
    keep : bool
        Read the entries the file already lists (a resumed run) instead of starting empty.

    Notes
    -----
    Entries are kept by step (parsed from a file name ending in ``_<step>.vti``), so
    that a resumed run can drop those of levels it computes again (:meth:`truncate`).
    """

    _STEP = re.compile(r"_(\d+)\.vti$")

    def __init__(self, path: str | Path, keep: bool = False) -> None:
        self.path = Path(path)
        self.entries: dict[int, tuple[float, str]] = {}
        if keep and self.path.exists():
            try:
                for ds in ET.parse(self.path).getroot().iter("DataSet"):
                    m = self._STEP.search(ds.get("file", ""))
                    if m:
                        self.entries[int(m.group(1))] = (float(ds.get("timestep")), ds.get("file"))
            except (ET.ParseError, TypeError, ValueError) as exc:
                raise RunFileError(f"{self.path} is not a readable .pvd collection ({exc}): the file is "
                                   "damaged") from None

    def add(self, step: int, time: float, file: str) -> None:
        """List ``file`` (relative to the ``.pvd``'s folder) at ``time`` and rewrite the file."""
        self.entries[int(step)] = (float(time), file)
        self.write()

    def truncate(self, last_step: int | None) -> None:
        """Drop the entries of steps after ``last_step`` (``None``: all) and rewrite the file."""
        self.entries = {s: e for s, e in self.entries.items() if last_step is not None and s <= last_step}
        self.write()

    def write(self) -> None:
        """Rewrite the ``.pvd`` file."""
        rows = "".join(f'    <DataSet timestep="{t!r}" group="" part="0" file="{f}"/>\n'
                       for _, (t, f) in sorted(self.entries.items()))
        atomic_write_text(self.path, '<?xml version="1.0"?>\n'
                          '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                          f"  <Collection>\n{rows}  </Collection>\n</VTKFile>\n")
