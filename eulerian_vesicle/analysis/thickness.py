"""The thinnest feature of a surface: the smallest ball that fits inside, and outside.

A grid resolves a membrane only where the regions on both sides of it are several grid
spacings across. This module measures how wide they are, on the ruler's mesh (its
vertices projected onto the level set, with outward normals ``n``):

* **inside** — for each vertex ``p`` the largest ball tangent to the surface at ``p``
  and lying in the enclosed region, centre ``p − r n``; the figure is the smallest
  diameter ``2r`` over the surface;
* **outside** — the same on the excluded side, centre ``p + r n``.

The smallest such diameter is the thickness at the thinnest neck, wall or gap, or twice
the smallest radius of curvature of a bump (whichever is smaller): what the grid must
resolve. A sphere of radius ``R`` gives ``2R`` inside and, in a periodic box of side
``L``, the gap ``L − 2R`` to its own image outside; a torus ``(R, r)`` gives ``2r``
inside and the hole's width ``2(R − r)`` outside.

Algorithm. The ball at ``p`` with centre ``p + r m`` (``m = ∓n``, the direction into the
region) contains a vertex ``q`` strictly exactly when ``r > ρ(q)``, with

    ρ(q) = |q − p|² / (2 (q − p)·m),        (q − p)·m > 0,

so its maximal radius is the minimum of ``ρ`` over the vertices that face back across
the region (``n_q·n_p < 0``; the vertices of ``p``'s own sheet cannot stop it, so the
figure is a width across a feature, not the radius of curvature of one sheet). This is
the fixed point of the shrinking ball of Ma, Bai & Tanase (*Vis. Comput.* 28, 2012),
taken directly: a compiled loop (:mod:`._thickness_kernels`) visits, for each ball, the
vertices of a periodic bucket grid that lie in the ball of the current bound (only
they can lower it). The vertices sample the surface at about a grid spacing, so a
ball may slip between samples by ``O(h²/r)``: the figure is a resolution diagnostic,
accurate to a fraction of a cell (``tests/test_thickness.py`` measures it on exact
shapes), not a ruler-grade measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Thickness", "thinnest_feature", "vertex_normals", "INITIAL_RADIUS_FRACTION", "SAMPLE_STRIDE",
           "COARSE_STRIDE", "BUCKETS_PER_BOUND"]

#: The balls start with this fraction of the box's smallest side as radius: a feature
#: wider than it (half the box) is reported at that width (no periodic image can be
#: farther than half the box from any point).
INITIAL_RADIUS_FRACTION = 0.5
#: Every this many vertices a ball starts (all vertices can stop one): the figure varies
#: slowly along the surface near its minimum, and 3 keeps its error below a tenth of a
#: cell on the exact shapes of ``tests/test_thickness.py`` at a third of the cost.
SAMPLE_STRIDE = 3
#: The first pass starts a ball at every this many of the starts (an upper bound of
#: the minimum, the second pass's bound: only vertices within it are visited).
COARSE_STRIDE = 32
#: Buckets across the diameter of a bound ball (at most ``(8V)^(1/3)`` per axis): more
#: buckets visit fewer vertices and more empty buckets; 2 and 8 were 10–70 % slower than
#: 4 on the final surfaces of the shipped scenes (32³–64³).
BUCKETS_PER_BOUND = 4


@dataclass(frozen=True)
class Thickness:
    """The thinnest feature on each side of a surface (lengths; ``inf`` without a surface).

    Attributes
    ----------
    inside : float
        The smallest diameter of a maximal ball in the enclosed region (length).
    outside : float
        The same in the excluded region (length).
    """

    inside: float
    outside: float

    @property
    def thinnest(self) -> float:
        """The smaller of :attr:`inside` and :attr:`outside` (length)."""
        return min(self.inside, self.outside)


def _min_image(d: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Differences of periodic coordinates mapped to ``[−L/2, L/2)``."""
    return d - lengths * np.round(d / lengths)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Return the unit outward normal at each vertex: the area-weighted mean of its faces' normals.

    ``vertices`` are periodic coordinates (edges taken as minimum images), ``faces`` are
    oriented with normals out of the region (:class:`.mesh.PeriodicMesh`).
    """
    p0 = vertices[faces[:, 0]]
    e1 = _min_image(vertices[faces[:, 1]] - p0, lengths)
    e2 = _min_image(vertices[faces[:, 2]] - p0, lengths)
    face_n = np.cross(e1, e2)  # twice the area times the unit normal
    n = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(n, faces[:, k], face_n)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


def _bucket_counts(lengths: np.ndarray, bound: float, n_vertices: int) -> np.ndarray:
    """Buckets per axis: :data:`BUCKETS_PER_BOUND` across a bound, at most ``(8V)^(1/3)`` per axis."""
    most = max(1, int(np.ceil((8.0 * n_vertices) ** (1.0 / 3.0))))
    return np.clip(np.floor(lengths * BUCKETS_PER_BOUND / (2.0 * bound)), 1, most).astype(np.int64)


def _radii(points, normals, sign, starts, bound, lengths) -> np.ndarray:
    """Maximal-ball radii, capped at ``bound``, of the balls at ``starts`` (:mod:`._thickness_kernels`)."""
    from . import _thickness_kernels as k

    counts = _bucket_counts(lengths, bound, len(points))
    first, order = k.bucket_vertices(points, lengths, counts)
    out = np.empty(len(starts))
    k.ball_radii(points, normals, float(sign), np.ascontiguousarray(starts),
                 float(bound), lengths, counts, first, order, out)
    return out


def thinnest_feature(vertices: np.ndarray, faces: np.ndarray, lengths, origin=(0.0, 0.0, 0.0),
                     normals: np.ndarray | None = None, cap: float | None = None) -> Thickness:
    """Return the thinnest feature inside and outside a closed periodic surface mesh.

    Parameters
    ----------
    vertices : (V, 3) array
        Vertex coordinates on the periodic box (length), any image; the ruler passes the
        mesh's vertices projected onto the level set.
    faces : (F, 3) int array
        Triangles oriented with normals out of the enclosed region.
    lengths : (3,) sequence
        The box's periods (length).
    origin : (3,) sequence, optional
        Coordinates of the box's corner (length).
    normals : (V, 3) array, optional
        Unit outward normals at the vertices (default :func:`vertex_normals`, whose
        ``O(h)`` error of a degree or two costs a few per cent of the figure: the ruler
        passes the field's normals at the projected vertices).
    cap : float, optional
        The widest feature measured (length): balls start at diameter ``cap``, so a
        side with no narrower feature reports ``cap`` (the ruler passes
        :data:`.measure.THICKNESS_CAP_CELLS` grid spacings: a feature that wide is
        resolved, and a small start keeps each ball's search local).  Default: the
        box (``2 ×`` :data:`INITIAL_RADIUS_FRACTION` × the smallest side).

    Returns
    -------
    Thickness
        ``inf`` on both sides for an empty mesh; a side with no feature narrower than
        ``cap`` reports ``cap``.
    """
    lengths = np.asarray(lengths, dtype=float)
    if len(vertices) == 0:
        return Thickness(np.inf, np.inf)
    pts = np.mod(np.asarray(vertices, dtype=float) - np.asarray(origin, dtype=float), lengths)
    pts = np.ascontiguousarray(np.minimum(pts, np.nextafter(lengths, 0)))  # buckets want [0, L)
    n = vertex_normals(pts, faces, lengths) if normals is None else np.asarray(normals, dtype=float)
    n = np.ascontiguousarray(n)
    r0 = INITIAL_RADIUS_FRACTION * float(np.min(lengths))
    if cap is not None:
        r0 = min(r0, 0.5 * float(cap))
    # balls start at every SAMPLE_STRIDE-th vertex (marching cubes numbers vertices cell
    # by cell, so a stride samples the whole surface); every vertex can stop a ball
    starts = np.arange(0, len(pts), SAMPLE_STRIDE)
    out = []
    for sign in (-1.0, 1.0):  # inside (m = −n), outside (m = +n)
        # two passes: the balls of a sparse subset bound the side's minimum from above;
        # the second visits, for every start, only the vertices within that bound
        coarse = starts[::COARSE_STRIDE]
        bound = float(np.min(_radii(pts, n, sign, coarse, r0, lengths)))
        r = _radii(pts, n, sign, starts, bound, lengths) if bound > 0 else [0.0]
        out.append(2.0 * float(np.min(r)))
    return Thickness(inside=out[0], outside=out[1])
