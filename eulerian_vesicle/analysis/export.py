"""PLY export of a measured surface, written atomically."""

from __future__ import annotations

from pathlib import Path

from ..storage import atomic_write_bytes

__all__ = ["export_ply"]


def export_ply(measures_or_mesh, path) -> Path:
    """Write a mesh as binary PLY, atomically.

    The file is written to a temporary file in the destination's directory and moved
    into place with ``os.replace``, so a reader never sees a partial file and an
    interrupted export leaves the previous file intact.

    Parameters
    ----------
    measures_or_mesh : SurfaceMeasures or trimesh.Trimesh
        A :class:`~eulerian_vesicle.analysis.SurfaceMeasures` (its ``mesh`` is written)
        or a mesh.
    path : str or os.PathLike
        Destination, conventionally ending in ``.ply``.

    Returns
    -------
    pathlib.Path
        The written path.
    """
    mesh = getattr(measures_or_mesh, "mesh", measures_or_mesh)
    path = Path(path)
    atomic_write_bytes(path, mesh.export(file_type="ply", encoding="binary"))
    return path
