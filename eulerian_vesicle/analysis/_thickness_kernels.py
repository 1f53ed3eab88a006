"""Compiled kernels of the thinnest-feature figure (numba, ``cache=True``; :mod:`.thickness`).

The maximal ball tangent to the surface at ``p`` with centre ``p + r m`` (``m`` the unit
direction into the region) is stopped by the facing-back vertex ``q`` that minimises

    ρ(q) = |q − p|² / (2 (q − p)·m),        (q − p)·m > 0,

because ``q`` lies strictly inside the ball of radius ``r`` exactly when ``r > ρ(q)``.
The radius is therefore ``min(r0, min_q ρ(q))``, a minimum over vertices, and a vertex can
lower it below a bound ``b`` only if it lies in the ball of radius ``b`` about
``p + b m``. These kernels take that minimum directly over the vertices of a periodic
bucket grid that overlap that ball: no shrinking iterations, no tolerance.

Only the numerics live here; the figure and its accuracy are in :mod:`.thickness`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["bucket_vertices", "ball_radii"]

_JIT = {"cache": True, "nogil": True}


@nb.njit(**_JIT)
def bucket_vertices(points, lengths, counts):  # pragma: no cover - compiled
    """Sort ``points`` (in ``[0, L)``) into a periodic grid of ``counts`` buckets per axis.

    Returns ``(start, order)``: the vertices of bucket ``b`` (flat, C order) are
    ``order[start[b]:start[b + 1]]``.
    """
    nb0, nb1, nb2 = counts[0], counts[1], counts[2]
    nv = points.shape[0]
    key = np.empty(nv, np.int64)
    for v in range(nv):
        i = min(int(points[v, 0] / lengths[0] * nb0), nb0 - 1)
        j = min(int(points[v, 1] / lengths[1] * nb1), nb1 - 1)
        k = min(int(points[v, 2] / lengths[2] * nb2), nb2 - 1)
        key[v] = (i * nb1 + j) * nb2 + k
    start = np.zeros(nb0 * nb1 * nb2 + 1, np.int64)
    for v in range(nv):
        start[key[v] + 1] += 1
    for b in range(nb0 * nb1 * nb2):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    order = np.empty(nv, np.int64)
    for v in range(nv):
        order[fill[key[v]]] = v
        fill[key[v]] += 1
    return start, order


@nb.njit(inline="always", **_JIT)
def _wrap(d, length):  # pragma: no cover - compiled
    """``d`` mapped to ``[−L/2, L/2)`` (the minimum image)."""
    return d - length * math.floor(d / length + 0.5)


@nb.njit(parallel=True, **_JIT)
def ball_radii(points, normals, sign, starts, bound, lengths, counts, start, order, out):  # pragma: no cover
    """``out[s] = min(bound, min_q ρ(q))`` for the ball at vertex ``starts[s]``.

    The ball's direction is ``m = sign · n_p`` (``−1``: inside, ``+1``: outside). A
    vertex ``q`` faces back, and can stop the ball, when ``n_q · n_p < 0``; only the
    vertices in the buckets that overlap the ball of radius ``bound`` about ``p + bound m``
    are examined. ``bound`` must not exceed half the smallest period.
    """
    nb0, nb1, nb2 = counts[0], counts[1], counts[2]
    cell0, cell1, cell2 = lengths[0] / nb0, lengths[1] / nb1, lengths[2] / nb2
    b2 = bound * bound
    for s in nb.prange(starts.shape[0]):
        p = starts[s]
        px, py, pz = points[p, 0], points[p, 1], points[p, 2]
        nx, ny, nz = normals[p, 0], normals[p, 1], normals[p, 2]
        mx, my, mz = sign * nx, sign * ny, sign * nz
        cx, cy, cz = px + bound * mx, py + bound * my, pz + bound * mz
        lo0 = int(math.floor((cx - bound) / cell0))
        hi0 = int(math.floor((cx + bound) / cell0))
        lo1 = int(math.floor((cy - bound) / cell1))
        hi1 = int(math.floor((cy + bound) / cell1))
        lo2 = int(math.floor((cz - bound) / cell2))
        hi2 = int(math.floor((cz + bound) / cell2))
        # a ball as wide as the box visits each bucket once
        if hi0 - lo0 >= nb0:
            hi0 = lo0 + nb0 - 1
        if hi1 - lo1 >= nb1:
            hi1 = lo1 + nb1 - 1
        if hi2 - lo2 >= nb2:
            hi2 = lo2 + nb2 - 1
        best = bound
        for a in range(lo0, hi0 + 1):
            ia = a % nb0
            for b in range(lo1, hi1 + 1):
                ib = b % nb1
                for c in range(lo2, hi2 + 1):
                    bucket = (ia * nb1 + ib) * nb2 + c % nb2
                    for t in range(start[bucket], start[bucket + 1]):
                        q = order[t]
                        if normals[q, 0] * nx + normals[q, 1] * ny + normals[q, 2] * nz >= 0.0:
                            continue
                        # the image of q nearest the centre; inside the bound ball or irrelevant
                        ex = _wrap(points[q, 0] - cx, lengths[0])
                        ey = _wrap(points[q, 1] - cy, lengths[1])
                        ez = _wrap(points[q, 2] - cz, lengths[2])
                        if ex * ex + ey * ey + ez * ez >= b2:
                            continue
                        dx, dy, dz = ex + bound * mx, ey + bound * my, ez + bound * mz
                        along = dx * mx + dy * my + dz * mz  # > 0 inside the ball
                        rho = (dx * dx + dy * dy + dz * dz) / (2.0 * along)
                        if rho < best:
                            best = rho
        out[s] = best
