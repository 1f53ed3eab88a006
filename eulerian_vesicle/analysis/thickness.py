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

Algorithm (the shrinking ball of Ma, Bai & Tanase, *Vis. Comput.* 28, 2012): start
every ball with radius :data:`INITIAL_RADIUS_FRACTION` of the box, find the vertex ``q``
nearest to its centre (a periodic k-d tree, :class:`scipy.spatial.cKDTree`); if ``q`` is
strictly inside, shrink the ball to the one through ``p`` and ``q``,

    r = |q − p|² / (2 (q − p)·m),        m = ∓n the direction into the region,

and repeat until no vertex is inside (to :data:`BALL_TOLERANCE` of the radius). The
vertices sample the surface at about a grid spacing, so a ball may slip between samples
by ``O(h²/r)``: the figure is a resolution diagnostic, accurate to a fraction of a cell
(``tests/test_thickness.py`` measures it on exact shapes), not a ruler-grade measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Thickness", "thinnest_feature", "vertex_normals", "INITIAL_RADIUS_FRACTION", "BALL_TOLERANCE",
           "MAX_SHRINK_STEPS"]

#: The balls start with this fraction of the box's smallest side as radius: a feature
#: wider than it (half the box) is reported at that width (no periodic image can be
#: farther than half the box from any point).
INITIAL_RADIUS_FRACTION = 0.5
#: A ball is empty when its centre's nearest vertex is at least ``(1 − BALL_TOLERANCE) r`` away.
BALL_TOLERANCE = 1e-6
#: Vertices nearest to a ball's centre examined for one that stops it.
NEIGHBOURS = 4
#: Vertices per leaf of the k-d tree: balls that start several cells wide visit many
#: leaves near a concave sheet, and larger leaves halve that cost (measured: 16 → 64).
TREE_LEAF_SIZE = 64
#: Every this many vertices a ball starts (all vertices can stop one): the figure varies
#: slowly along the surface near its minimum, and 3 keeps its error below a tenth of a
#: cell on the exact shapes of ``tests/test_thickness.py`` at a third of the cost.
SAMPLE_STRIDE = 3
#: The first pass starts a ball at every this many of the starts (an upper bound of
#: the minimum for the second pass to start from).
COARSE_STRIDE = 32
#: Threads of a k-d tree query (``-1``: all cores; the queries are independent).
QUERY_WORKERS = -1
#: The widest search for a vertex that stops a ball.
MAX_NEIGHBOURS = 768
#: Shrink steps before the remaining balls are accepted as they are (each step at
#: least halves the excess of a ball over its final radius in practice: 4–8 suffice).
MAX_SHRINK_STEPS = 30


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


def _shrink(tree, points: np.ndarray, directions: np.ndarray, lengths: np.ndarray, r0: np.ndarray,
            starts: np.ndarray) -> np.ndarray:
    """Radii of the maximal balls tangent at ``points`` with centres ``p + r m``, ``m = directions``.

    Only a vertex that faces back across the region (its own direction into the
    region points against ``m``) can stop a ball: the vertices of ``p``'s own sheet near
    it cannot, so the figure is the distance across a feature and not the radius of
    curvature of the sheet (nor the spacing of two nearly coincident vertices).
    ``points`` and ``directions`` may hold both sides at once (each vertex twice, with
    ``∓n``): the ``facing`` test compares directions of the same side only when
    ``tree`` indexes ``points`` modulo the vertex count (:func:`thinnest_feature`).
    """
    r_all = np.array(r0, dtype=float)  # each ball's starting radius
    active = np.asarray(starts)
    for _ in range(MAX_SHRINK_STEPS):
        if active.size == 0:
            break
        m = directions[active]
        centres = np.mod(points[active] + r_all[active, None] * m, lengths)
        q = _stopping_vertex(tree, centres, r_all[active], m, directions, active)
        has = q >= 0
        if not has.any():
            break
        a, q = active[has], q[has]
        # the image of q that lies in the ball (the one nearest the centre), from p
        d = r_all[a, None] * directions[a] + _min_image(points[q] - centres[has], lengths)
        along = np.einsum("ij,ij->i", d, directions[a])
        r_all[a] = np.minimum(r_all[a], np.einsum("ij,ij->i", d, d) / (2.0 * np.maximum(along, 1e-300)))
        active = a
    return r_all[np.asarray(starts)]


def _stopping_vertex(tree, centres, radii, m, directions, rows) -> np.ndarray:
    """Return the vertex nearest each ball's centre that lies in it and faces back (or −1).

    A vertex faces back when its own direction into the region points against ``m``.
    The :data:`NEIGHBOURS` nearest vertices are examined first; where all of them lie
    in the ball and none faces back, the search widens (×4, up to :data:`MAX_NEIGHBOURS`).
    """
    out = np.full(len(centres), -1)
    todo = np.arange(len(centres))
    # the tree indexes the V vertices; a ball of the outside pass (rows ≥ V) compares
    # with the outside directions of its candidates
    nv = tree.n
    side = (np.asarray(rows) >= nv) * nv
    k = min(NEIGHBOURS, tree.n)
    while todo.size:
        # only vertices inside a ball matter: the bound lets the tree stop early (an
        # empty ball's query ends once the nodes within its radius are seen)
        bound = float(np.max(radii[todo])) * (1.0 + BALL_TOLERANCE)
        dist, idx = tree.query(centres[todo], k=k, workers=QUERY_WORKERS, distance_upper_bound=bound)
        dist, idx = dist.reshape(len(todo), k), idx.reshape(len(todo), k)
        idx = np.minimum(idx, nv - 1)  # past the bound the tree answers n (and inf): never inside
        inside = dist < (1.0 - BALL_TOLERANCE) * radii[todo, None]
        hit = inside & (np.einsum("ikj,ij->ik", directions[idx + side[todo, None]], m[todo]) < 0.0)
        has = hit.any(axis=1)
        out[todo[has]] = idx[has, np.argmax(hit[has], axis=1)] + side[todo[has]]
        undecided = ~has & inside[:, -1]
        if k >= min(MAX_NEIGHBOURS, tree.n):
            break
        todo = todo[undecided]
        k = min(4 * k, MAX_NEIGHBOURS, tree.n)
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
    from scipy.spatial import cKDTree

    lengths = np.asarray(lengths, dtype=float)
    if len(vertices) == 0:
        return Thickness(np.inf, np.inf)
    pts = np.mod(np.asarray(vertices, dtype=float) - np.asarray(origin, dtype=float), lengths)
    pts = np.minimum(pts, np.nextafter(lengths, 0))  # cKDTree wants [0, L)
    n = vertex_normals(pts, faces, lengths) if normals is None else np.asarray(normals, dtype=float)
    tree = cKDTree(pts, leafsize=TREE_LEAF_SIZE, boxsize=lengths)
    r0 = INITIAL_RADIUS_FRACTION * float(np.min(lengths))
    if cap is not None:
        r0 = min(r0, 0.5 * float(cap))
    nv = len(pts)
    # balls start at every SAMPLE_STRIDE-th vertex (marching cubes numbers vertices cell
    # by cell, so a stride samples the whole surface); every vertex can stop a ball
    starts = np.arange(0, nv, SAMPLE_STRIDE)
    side = np.concatenate([starts, starts + nv])
    both_p, both_m = np.concatenate([pts, pts]), np.concatenate([-n, n])
    # two passes: the balls of a sparse subset bound each side's minimum from above;
    # then every start's ball begins at that bound (a ball converges to its maximal
    # radius from any start above it, and one wider than the bound cannot be the
    # minimum), so the searches stay small where the figure is small
    k = len(starts)
    coarse = np.concatenate([np.arange(0, k, COARSE_STRIDE), k + np.arange(0, k, COARSE_STRIDE)])
    r_coarse = _shrink(tree, both_p, both_m, lengths, np.full(len(both_p), r0), side[coarse])
    kc = len(coarse) // 2
    bound = np.empty(len(both_p))
    bound[:nv] = min(r0, float(np.min(r_coarse[:kc])) * (1.0 + BALL_TOLERANCE))
    bound[nv:] = min(r0, float(np.min(r_coarse[kc:])) * (1.0 + BALL_TOLERANCE))
    r = _shrink(tree, both_p, both_m, lengths, bound, side)
    return Thickness(inside=2.0 * float(np.min(r[:k])), outside=2.0 * float(np.min(r[k:])))
