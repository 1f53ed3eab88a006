"""Compiled kernels of the surface ruler (numba, ``cache=True``).

Everything here is a loop that numpy cannot vectorise without large temporaries or
repeated work: per-cell interpolation polynomials, the closest-point projection and
curved-triangle quadrature of each point, the edge table and connected components of
the mesh, the lift of components into ``R^3``, and the one pass over the grid that
finds where the surface is.  The numerics are documented where they are used
(:mod:`.interpolation`, :mod:`.curvature`, :mod:`.mesh`, :mod:`.topology`); this module
only implements them.  The compiled code is cached on disk, so only the first call on a
machine compiles (about 10–20 s, see ``docs/ruler.md``).

Reductions over faces are left to numpy (``np.sum``, pairwise summation), so that the
totals do not depend on the number of threads.

Importing this module sets ``OMP_WAIT_POLICY=PASSIVE`` unless it is set (as
:mod:`eulerian_vesicle.model.fluid_kernels` does): with spinning OpenMP threads the
scikit-image and numpy stages that follow each parallel kernel ran 2–8× slower on two
cores (a 64³ Clifford torus measurement 0.14 s → 0.047 s).
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

_JIT = {"cache": True, "nogil": True, "fastmath": {"contract"}}


# --- the grid: where the surface is, and the cropped, protected copy for marching cubes ---


@nb.njit(parallel=True, **_JIT)
def max_abs_deviation(field, level):  # pragma: no cover - compiled
    """``max |field − level|`` over the grid (one pass)."""
    n0 = field.shape[0]
    part = np.zeros(n0)
    for i in nb.prange(n0):
        m = 0.0
        for j in range(field.shape[1]):
            for k in range(field.shape[2]):
                d = abs(field[i, j, k] - level)
                if d > m:
                    m = d
        part[i] = m
    return part.max()


@nb.njit(parallel=True, **_JIT)
def crossing_planes(field, level):  # pragma: no cover - compiled
    """Node planes, per axis, that touch an edge crossing the level (periodic).

    A node is *inside* when ``field ≥ level``.  An edge whose two nodes differ marks
    both nodes; the returned ``(3, max N)`` int8 array has ``occ[a, i] = 1`` when some
    marked node has index ``i`` on axis ``a``.  Every edge of the mesh then lies in the
    box spanned by the marked planes.
    """
    n0, n1, n2 = field.shape
    nmax = max(n0, max(n1, n2))
    occ_rows = np.zeros((n0, 3, nmax), dtype=np.int8)
    for i in nb.prange(n0):
        ip = (i + 1) % n0
        for j in range(n1):
            jp = (j + 1) % n1
            for k in range(n2):
                kp = k + 1 if k + 1 < n2 else 0
                s = field[i, j, k] >= level
                if (field[ip, j, k] >= level) != s:
                    occ_rows[i, 0, i] = 1
                    occ_rows[i, 0, ip] = 1
                    occ_rows[i, 1, j] = 1
                    occ_rows[i, 2, k] = 1
                if (field[i, jp, k] >= level) != s:
                    occ_rows[i, 0, i] = 1
                    occ_rows[i, 1, j] = 1
                    occ_rows[i, 1, jp] = 1
                    occ_rows[i, 2, k] = 1
                if (field[i, j, kp] >= level) != s:
                    occ_rows[i, 0, i] = 1
                    occ_rows[i, 1, j] = 1
                    occ_rows[i, 2, k] = 1
                    occ_rows[i, 2, kp] = 1
    occ = np.zeros((3, nmax), dtype=np.int8)
    for i in range(n0):
        for a in range(3):
            for m in range(nmax):
                if occ_rows[i, a, m]:
                    occ[a, m] = 1
    return occ


@nb.njit(parallel=True, **_JIT)
def cropped_protected(field, level, shift, start, size):  # pragma: no cover - compiled
    """Copy the sub-box ``start + [0, size)`` of the periodic field, protected.

    Indices wrap; values within ``shift`` of the level are moved to ``level ± shift``
    (``+`` when ``≥ level``); float64.  ``shift = 0`` copies.
    """
    n0, n1, n2 = field.shape
    out = np.empty((size[0], size[1], size[2]))
    kk = np.empty(size[2], dtype=np.int64)
    for c in range(size[2]):
        kk[c] = (start[2] + c) % n2
    for a in nb.prange(size[0]):
        i = (start[0] + a) % n0
        for b in range(size[1]):
            j = (start[1] + b) % n1
            for c in range(size[2]):
                v = field[i, j, kk[c]]
                d = v - level
                if abs(d) < shift:
                    v = level + shift if d >= 0 else level - shift
                out[a, b, c] = v
    return out


@nb.njit(**_JIT)
def vertex_keys(verts, start, shape):  # pragma: no cover - compiled
    """Edge key, wrapped lower node and axis of each marching-cubes vertex (welding, step 3).

    ``verts`` are sub-box index coordinates (float32, as scikit-image returns them).  A
    vertex strictly inside a grid edge has two integer coordinates; its key is that
    edge, ``((i N1 + j) N2 + k) 3 + axis`` with ``(i, j, k)`` its wrapped lower node and
    ``axis`` the coordinate with the largest fractional part.  A vertex with more than
    one non-integer coordinate (Lewiner's interior vertex of an ambiguous cube) gets
    the key ``3 N0 N1 N2 + its index``: no other vertex shares it.

    Returns ``(key, node, axis)``: ``(V,)``, ``(V, 3)``, ``(V,)`` int64.
    """
    nv = verts.shape[0]
    key = np.empty(nv, dtype=np.int64)
    node = np.empty((nv, 3), dtype=np.int64)
    axis = np.empty(nv, dtype=np.int64)
    n0, n1, n2 = shape[0], shape[1], shape[2]
    beyond = 3 * n0 * n1 * n2
    for v in range(nv):
        best = -1.0
        ax = 0
        nonint = 0
        for a in range(3):
            x = np.float64(verts[v, a])
            b = math.floor(x)
            fr = x - b
            if fr > 0.0:
                nonint += 1
            if fr > best:
                best = fr
                ax = a
            node[v, a] = (np.int64(b) + start[a]) % shape[a]
        axis[v] = ax
        if nonint > 1:
            key[v] = beyond + v
        else:
            key[v] = ((node[v, 0] * n1 + node[v, 1]) * n2 + node[v, 2]) * 3 + ax
    return key, node, axis


@nb.njit(**_JIT)
def weld_faces(verts, faces, inverse, axis, sub, start, shape):  # pragma: no cover - compiled
    """Welded faces, each face's grid cube and the orientation vote (steps 3 and 4).

    ``verts`` (float32 sub-box index coordinates) and ``faces`` are marching cubes'
    output, ``inverse`` maps each vertex to its welded index, ``axis`` is each vertex's
    edge axis (:func:`vertex_keys`) and ``sub`` the cropped field minus the level.  A
    face's cube is the floor of its centroid (marching cubes keeps each triangle inside
    one cube), wrapped.  The vote counts the faces whose normal points from the inside
    node of their first vertex's edge to its outside node.

    Returns ``(welded, cells, votes, degenerate)``: the ``(F, 3)`` welded faces, the
    ``(F, 3)`` wrapped lower nodes of their cubes, the number of outward votes and
    whether a welded face repeats a vertex.
    """
    nf = faces.shape[0]
    welded = np.empty((nf, 3), dtype=np.int64)
    cells = np.empty((nf, 3), dtype=np.int64)
    votes = 0
    degenerate = False
    for f in range(nf):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        p0 = np.float64(verts[a, 0])
        p1 = np.float64(verts[a, 1])
        p2 = np.float64(verts[a, 2])
        u0 = np.float64(verts[b, 0]) - p0
        u1 = np.float64(verts[b, 1]) - p1
        u2 = np.float64(verts[b, 2]) - p2
        w0 = np.float64(verts[c, 0]) - p0
        w1 = np.float64(verts[c, 1]) - p1
        w2 = np.float64(verts[c, 2]) - p2
        for d in range(3):
            centroid = (np.float64(verts[a, d]) + np.float64(verts[b, d]) + np.float64(verts[c, d])) / 3.0
            cells[f, d] = (np.int64(math.floor(centroid)) + start[d]) % shape[d]
        ax = axis[a]
        if ax == 0:
            along = u1 * w2 - u2 * w1
        elif ax == 1:
            along = u2 * w0 - u0 * w2
        else:
            along = u0 * w1 - u1 * w0
        inside = sub[np.int64(math.floor(p0)), np.int64(math.floor(p1)), np.int64(math.floor(p2))] > 0.0
        if (along if inside else -along) > 0.0:
            votes += 1
        ia = inverse[a]
        ib = inverse[b]
        ic = inverse[c]
        welded[f, 0] = ia
        welded[f, 1] = ib
        welded[f, 2] = ic
        if ia == ib or ib == ic or ia == ic:
            degenerate = True
    return welded, cells, votes, degenerate


@nb.njit(parallel=True, **_JIT)
def digital_euler_counts(field, after, level):  # pragma: no cover - compiled
    """``V − E + F − C`` of the nodes ``field ≥ level`` as a cubical complex (6-connected).

    Each node of the set is a vertex; two neighbouring nodes of the set an edge, four
    round a square a face and eight round a cube a cube.  Every cell is counted at its
    lower node, so a slab of planes ``field`` needs only ``after``, the plane that
    follows its last (``field[:1]`` for the whole periodic box); the second and third
    axes are periodic.  Returns the slab's share of the Euler characteristic.
    """
    nx, ny, nz = field.shape
    part = np.zeros(nx, dtype=np.int64)
    for i in nb.prange(nx):
        here = field[i]
        nxt = field[i + 1] if i + 1 < nx else after[0]
        total = 0
        for j in range(ny):
            jp = j + 1 if j + 1 < ny else 0
            for k in range(nz):
                if not here[j, k] >= level:
                    continue
                kp = k + 1 if k + 1 < nz else 0
                b = nxt[j, k] >= level
                c = here[jp, k] >= level
                d = here[j, kp] >= level
                bc = b and c and nxt[jp, k] >= level
                bd = b and d and nxt[j, kp] >= level
                cd = c and d and here[jp, kp] >= level
                cube = bc and bd and cd and nxt[jp, kp] >= level
                total += 1 - (b + c + d) + (bc + bd + cd) - cube
        part[i] = total
    return part.sum()


# --- per-cell interpolation polynomials -------------------------------------------------


#: Cells per scratch allocation in :func:`cell_coefficients`.
_COEF_CHUNK = 64


@nb.njit(parallel=True, **_JIT)
def cell_coefficients(field, cells, cmat, half, out):  # pragma: no cover - compiled
    """Monomial coefficients of the tensor Lagrange interpolant of each cell.

    For the cell with lower node ``(i, j, k)`` the stencil is the nodes
    ``i − half … i − half + p`` per axis (wrapped), and
    ``out[r, a, b, c] = Σ_{lmn} C[l, a] C[m, b] C[n, c] f[l, m, n]``, the coefficient of
    ``v_x^a v_y^b v_z^c`` with ``v`` the position relative to the cell centre in grid
    units (:mod:`.interpolation`): three passes of ``(p+1)^4 / 2`` multiply-adds
    (folded by the symmetry of the nodes).
    """
    n0, n1, n2 = field.shape
    p1 = cmat.shape[0]
    ncells = cells.shape[0]
    nchunks = (ncells + _COEF_CHUNK - 1) // _COEF_CHUNK
    half_p = p1 // 2
    for chunk in nb.prange(nchunks):
        t1 = np.empty((p1, p1, p1))
        even = np.empty(half_p)
        odd = np.empty(half_p)
        ki = np.empty(p1, dtype=np.int64)
        for r in range(chunk * _COEF_CHUNK, min(ncells, (chunk + 1) * _COEF_CHUNK)):
            i0 = cells[r, 0] - half
            j0 = cells[r, 1] - half
            k0 = cells[r, 2] - half
            for c in range(p1):
                ki[c] = (k0 + c) % n2
            # Gather a stencil row and contract it along z.  The nodes are symmetric
            # about the cell centre, so C[p − m, k] = (−1)^k C[m, k]: fold the row into
            # its even and odd parts and contract half as many terms.
            for a in range(p1):
                i = (i0 + a) % n0
                for b in range(p1):
                    j = (j0 + b) % n1
                    for m in range(half_p):
                        lo = field[i, j, ki[m]]
                        hi = field[i, j, ki[p1 - 1 - m]]
                        even[m] = lo + hi
                        odd[m] = lo - hi
                    for kk in range(p1):
                        s = 0.0
                        if kk % 2 == 0:
                            for m in range(half_p):
                                s += even[m] * cmat[m, kk]
                        else:
                            for m in range(half_p):
                                s += odd[m] * cmat[m, kk]
                        t1[a, b, kk] = s
            # along y, into out[r] as scratch
            for a in range(p1):
                for kk in range(p1):
                    for m in range(half_p):
                        lo = t1[a, m, kk]
                        hi = t1[a, p1 - 1 - m, kk]
                        even[m] = lo + hi
                        odd[m] = lo - hi
                    for jj in range(p1):
                        s = 0.0
                        if jj % 2 == 0:
                            for m in range(half_p):
                                s += even[m] * cmat[m, jj]
                        else:
                            for m in range(half_p):
                                s += odd[m] * cmat[m, jj]
                        out[r, a, jj, kk] = s
            # along x
            for jj in range(p1):
                for kk in range(p1):
                    for m in range(half_p):
                        lo = out[r, m, jj, kk]
                        hi = out[r, p1 - 1 - m, jj, kk]
                        even[m] = lo + hi
                        odd[m] = lo - hi
                    for ii in range(p1):
                        s = 0.0
                        if ii % 2 == 0:
                            for m in range(half_p):
                                s += even[m] * cmat[m, ii]
                        else:
                            for m in range(half_p):
                                s += odd[m] * cmat[m, ii]
                        t1[ii, jj, kk] = s
            for ii in range(p1):
                for jj in range(p1):
                    for kk in range(p1):
                        out[r, ii, jj, kk] = t1[ii, jj, kk]


@nb.njit(inline="always", **_JIT)
def _fold6(v0, v1, v2, v3, v4, v5, c):  # pragma: no cover - compiled
    """Return the six monomial coefficients of a degree-5 Lagrange line.

    ``c``: the 18 entries of ``C`` that the fold by the symmetry of the nodes uses.
    """
    e0 = v0 + v5
    e1 = v1 + v4
    e2 = v2 + v3
    o0 = v0 - v5
    o1 = v1 - v4
    o2 = v2 - v3
    return (
        c[0] * e0 + c[1] * e1 + c[2] * e2,
        c[3] * o0 + c[4] * o1 + c[5] * o2,
        c[6] * e0 + c[7] * e1 + c[8] * e2,
        c[9] * o0 + c[10] * o1 + c[11] * o2,
        c[12] * e0 + c[13] * e1 + c[14] * e2,
        c[15] * o0 + c[16] * o1 + c[17] * o2,
    )


@nb.njit(parallel=True, **_JIT)
def cell_coefficients6(field, cells, cmat, out):  # pragma: no cover - compiled
    """:func:`cell_coefficients` for degree 5 (the default), unrolled: 4–5× faster."""
    n0, n1, n2 = field.shape
    c = (
        cmat[0, 0], cmat[1, 0], cmat[2, 0], cmat[0, 1], cmat[1, 1], cmat[2, 1],
        cmat[0, 2], cmat[1, 2], cmat[2, 2], cmat[0, 3], cmat[1, 3], cmat[2, 3],
        cmat[0, 4], cmat[1, 4], cmat[2, 4], cmat[0, 5], cmat[1, 5], cmat[2, 5],
    )  # fmt: skip
    ncells = cells.shape[0]
    nchunks = (ncells + _COEF_CHUNK - 1) // _COEF_CHUNK
    for chunk in nb.prange(nchunks):
        t1 = np.empty((6, 6, 6))
        t2 = np.empty((6, 6, 6))
        for r in range(chunk * _COEF_CHUNK, min(ncells, (chunk + 1) * _COEF_CHUNK)):
            i0 = cells[r, 0] - 2
            j0 = cells[r, 1] - 2
            k0 = cells[r, 2] - 2
            kq0 = k0 % n2
            kq1 = (k0 + 1) % n2
            kq2 = (k0 + 2) % n2
            kq3 = (k0 + 3) % n2
            kq4 = (k0 + 4) % n2
            kq5 = (k0 + 5) % n2
            for a in range(6):
                i = (i0 + a) % n0
                for b in range(6):
                    j = (j0 + b) % n1
                    w = _fold6(
                        field[i, j, kq0], field[i, j, kq1], field[i, j, kq2],
                        field[i, j, kq3], field[i, j, kq4], field[i, j, kq5], c,
                    )  # fmt: skip
                    for k in range(6):
                        t1[a, b, k] = w[k]
            for a in range(6):
                for k in range(6):
                    w = _fold6(
                        t1[a, 0, k], t1[a, 1, k], t1[a, 2, k], t1[a, 3, k], t1[a, 4, k], t1[a, 5, k], c
                    )
                    for j in range(6):
                        t2[a, j, k] = w[j]
            for j in range(6):
                for k in range(6):
                    w = _fold6(
                        t2[0, j, k], t2[1, j, k], t2[2, j, k], t2[3, j, k], t2[4, j, k], t2[5, j, k], c
                    )
                    for i in range(6):
                        out[r, i, j, k] = w[i]


@nb.njit(inline="always", **_JIT)
def _powers5(v, k):  # pragma: no cover - compiled
    """``(v^k, d/dv v^k, d²/dv² v^k)`` for ``k ≤ 5`` (``k`` a loop index)."""
    if k == 0:
        return 1.0, 0.0, 0.0
    if k == 1:
        return v, 1.0, 0.0
    v2 = v * v
    if k == 2:
        return v2, 2.0 * v, 2.0
    if k == 3:
        return v2 * v, 3.0 * v2, 6.0 * v
    if k == 4:
        return v2 * v2, 4.0 * v2 * v, 12.0 * v2
    return v2 * v2 * v, 5.0 * v2 * v2, 20.0 * v2 * v


@nb.njit(**_JIT)
def poly_eval2_6(coef, r, vx, vy, vz):  # pragma: no cover - compiled
    """:func:`poly_eval2` for degree 5, in the power basis.

    The sums along z and y are independent products rather than Horner's dependent
    chain (1.4× faster).
    """
    z2 = vz * vz
    z3 = z2 * vz
    z4 = z2 * z2
    z5 = z4 * vz
    f = 0.0
    fx = 0.0
    fxx = 0.0
    fy = 0.0
    fxy = 0.0
    fz = 0.0
    fxz = 0.0
    fyy = 0.0
    fyz = 0.0
    fzz = 0.0
    for a in range(6):
        b00 = 0.0
        b10 = 0.0
        b20 = 0.0
        b01 = 0.0
        b11 = 0.0
        b02 = 0.0
        for b in range(6):
            c0 = coef[r, a, b, 0]
            c1 = coef[r, a, b, 1]
            c2 = coef[r, a, b, 2]
            c3 = coef[r, a, b, 3]
            c4 = coef[r, a, b, 4]
            c5 = coef[r, a, b, 5]
            a0 = c0 + c1 * vz + c2 * z2 + c3 * z3 + c4 * z4 + c5 * z5
            a1 = c1 + 2.0 * c2 * vz + 3.0 * c3 * z2 + 4.0 * c4 * z3 + 5.0 * c5 * z4
            a2 = 2.0 * c2 + 6.0 * c3 * vz + 12.0 * c4 * z2 + 20.0 * c5 * z3
            yb, dyb, ddyb = _powers5(vy, b)
            b00 += a0 * yb
            b01 += a1 * yb
            b02 += a2 * yb
            b10 += a0 * dyb
            b11 += a1 * dyb
            b20 += a0 * ddyb
        xa, dxa, ddxa = _powers5(vx, a)
        f += b00 * xa
        fx += b00 * dxa
        fxx += b00 * ddxa
        fy += b10 * xa
        fxy += b10 * dxa
        fz += b01 * xa
        fxz += b01 * dxa
        fyy += b20 * xa
        fyz += b11 * xa
        fzz += b02 * xa
    return f, fx, fy, fz, fxx, fxy, fxz, fyy, fyz, fzz


@nb.njit(**_JIT)
def poly_eval2_6x2(coef, r, ax, ay, az, bx, by, bz):  # pragma: no cover - compiled
    """:func:`poly_eval2_6` at two points ``a`` and ``b`` of one cell at once.

    The two evaluations share the coefficient loads and interleave their independent
    chains (1.3–1.4× the throughput of two single calls).  Returns the 10 values of
    ``a`` then the 10 of ``b``.
    """
    az2 = az * az
    az3 = az2 * az
    az4 = az2 * az2
    az5 = az4 * az
    bz2 = bz * bz
    bz3 = bz2 * bz
    bz4 = bz2 * bz2
    bz5 = bz4 * bz
    f = fx = fxx = fy = fxy = fz = fxz = fyy = fyz = fzz = 0.0
    g = gx = gxx = gy = gxy = gz = gxz = gyy = gyz = gzz = 0.0
    for a in range(6):
        p00 = p10 = p20 = p01 = p11 = p02 = 0.0
        q00 = q10 = q20 = q01 = q11 = q02 = 0.0
        for b in range(6):
            c0 = coef[r, a, b, 0]
            c1 = coef[r, a, b, 1]
            c2 = coef[r, a, b, 2]
            c3 = coef[r, a, b, 3]
            c4 = coef[r, a, b, 4]
            c5 = coef[r, a, b, 5]
            u0 = c0 + c1 * az + c2 * az2 + c3 * az3 + c4 * az4 + c5 * az5
            u1 = c1 + 2.0 * c2 * az + 3.0 * c3 * az2 + 4.0 * c4 * az3 + 5.0 * c5 * az4
            u2 = 2.0 * c2 + 6.0 * c3 * az + 12.0 * c4 * az2 + 20.0 * c5 * az3
            w0 = c0 + c1 * bz + c2 * bz2 + c3 * bz3 + c4 * bz4 + c5 * bz5
            w1 = c1 + 2.0 * c2 * bz + 3.0 * c3 * bz2 + 4.0 * c4 * bz3 + 5.0 * c5 * bz4
            w2 = 2.0 * c2 + 6.0 * c3 * bz + 12.0 * c4 * bz2 + 20.0 * c5 * bz3
            ya, dya, ddya = _powers5(ay, b)
            yb, dyb, ddyb = _powers5(by, b)
            p00 += u0 * ya
            p01 += u1 * ya
            p02 += u2 * ya
            p10 += u0 * dya
            p11 += u1 * dya
            p20 += u0 * ddya
            q00 += w0 * yb
            q01 += w1 * yb
            q02 += w2 * yb
            q10 += w0 * dyb
            q11 += w1 * dyb
            q20 += w0 * ddyb
        xa, dxa, ddxa = _powers5(ax, a)
        xb, dxb, ddxb = _powers5(bx, a)
        f += p00 * xa
        fx += p00 * dxa
        fxx += p00 * ddxa
        fy += p10 * xa
        fxy += p10 * dxa
        fz += p01 * xa
        fxz += p01 * dxa
        fyy += p20 * xa
        fyz += p11 * xa
        fzz += p02 * xa
        g += q00 * xb
        gx += q00 * dxb
        gxx += q00 * ddxb
        gy += q10 * xb
        gxy += q10 * dxb
        gz += q01 * xb
        gxz += q01 * dxb
        gyy += q20 * xb
        gyz += q11 * xb
        gzz += q02 * xb
    return f, fx, fy, fz, fxx, fxy, fxz, fyy, fyz, fzz, g, gx, gy, gz, gxx, gxy, gxz, gyy, gyz, gzz


@nb.njit(**_JIT)
def poly_eval2(coef, r, vx, vy, vz):  # pragma: no cover - compiled
    """Value, gradient and Hessian (grid units) of cell ``r``'s polynomial at ``v``.

    Nested Horner: along z for each ``(a, b)`` with the first two derivatives, then
    along y, then along x.  Returns ``f, fx, fy, fz, fxx, fxy, fxz, fyy, fyz, fzz``.
    """
    p1 = coef.shape[1]
    f00 = 0.0
    f10 = 0.0
    f20 = 0.0  # f, f_x, f_xx / 2
    y0 = 0.0
    y1 = 0.0  # f_y, f_xy
    z0 = 0.0
    z1 = 0.0  # f_z, f_xz
    yy = 0.0
    yz = 0.0
    zz = 0.0  # f_yy / 2, f_yz, f_zz / 2
    for a in range(p1 - 1, -1, -1):
        b00 = 0.0
        b10 = 0.0
        b20 = 0.0
        b01 = 0.0
        b11 = 0.0
        b02 = 0.0
        for b in range(p1 - 1, -1, -1):
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for c in range(p1 - 1, -1, -1):
                a2 = a2 * vz + a1
                a1 = a1 * vz + a0
                a0 = a0 * vz + coef[r, a, b, c]
            b20 = b20 * vy + b10
            b10 = b10 * vy + b00
            b00 = b00 * vy + a0
            b11 = b11 * vy + b01
            b01 = b01 * vy + a1
            b02 = b02 * vy + a2
        f20 = f20 * vx + f10
        f10 = f10 * vx + f00
        f00 = f00 * vx + b00
        y1 = y1 * vx + y0
        y0 = y0 * vx + b10
        z1 = z1 * vx + z0
        z0 = z0 * vx + b01
        yy = yy * vx + b20
        yz = yz * vx + b11
        zz = zz * vx + b02
    return f00, f10, y0, z0, 2.0 * f20, y1, z1, 2.0 * yy, yz, 2.0 * zz


@nb.njit(**_JIT)
def poly_eval1(coef, r, vx, vy, vz):  # pragma: no cover - compiled
    """Value and gradient (grid units) of cell ``r``'s polynomial at ``v``."""
    p1 = coef.shape[1]
    f00 = 0.0
    f10 = 0.0
    y0 = 0.0
    z0 = 0.0
    for a in range(p1 - 1, -1, -1):
        b00 = 0.0
        b10 = 0.0
        b01 = 0.0
        for b in range(p1 - 1, -1, -1):
            a0 = 0.0
            a1 = 0.0
            for c in range(p1 - 1, -1, -1):
                a1 = a1 * vz + a0
                a0 = a0 * vz + coef[r, a, b, c]
            b10 = b10 * vy + b00
            b00 = b00 * vy + a0
            b01 = b01 * vy + a1
        f10 = f10 * vx + f00
        f00 = f00 * vx + b00
        y0 = y0 * vx + b10
        z0 = z0 * vx + b01
    return f00, f10, y0, z0


@nb.njit(parallel=True, **_JIT)
def evaluate_cells(
    coef, cells, origin, spacing, lengths, rows, points, nderiv, out
):  # pragma: no cover - compiled
    """Evaluate the polynomial of cell ``rows[m]`` at ``points[m]`` (physical units).

    ``out[m]``: ``f``, then ``∇f`` (``nderiv ≥ 1``), then the six Hessian entries
    ``xx, xy, xz, yy, yz, zz`` (``nderiv = 2``).
    """
    hx, hy, hz = 1.0 / spacing[0], 1.0 / spacing[1], 1.0 / spacing[2]
    for m in nb.prange(points.shape[0]):
        r = rows[m]
        cx, cy, cz = _cell_centre(
            cells, r, origin, spacing, lengths, points[m, 0], points[m, 1], points[m, 2]
        )
        vx = (points[m, 0] - cx) * hx
        vy = (points[m, 1] - cy) * hy
        vz = (points[m, 2] - cz) * hz
        if nderiv < 2:
            f, fx, fy, fz = poly_eval1(coef, r, vx, vy, vz)
            out[m, 0] = f
            if nderiv == 1:
                out[m, 1] = fx * hx
                out[m, 2] = fy * hy
                out[m, 3] = fz * hz
        else:
            if coef.shape[1] == 6:
                f, fx, fy, fz, fxx, fxy, fxz, fyy, fyz, fzz = poly_eval2_6(coef, r, vx, vy, vz)
            else:
                f, fx, fy, fz, fxx, fxy, fxz, fyy, fyz, fzz = poly_eval2(coef, r, vx, vy, vz)
            out[m, 0] = f
            out[m, 1] = fx * hx
            out[m, 2] = fy * hy
            out[m, 3] = fz * hz
            out[m, 4] = fxx * hx * hx
            out[m, 5] = fxy * hx * hy
            out[m, 6] = fxz * hx * hz
            out[m, 7] = fyy * hy * hy
            out[m, 8] = fyz * hy * hz
            out[m, 9] = fzz * hz * hz


# --- closest-point projection and curvature of one point --------------------------------


@nb.njit(inline="always", **_JIT)
def _model_solve(
    f, gx, gy, gz, hxx, hxy, hxz, hyy, hyz, hzz, e0, e1, e2, y0, y1, y2, model_iter, tol2
):  # pragma: no cover
    """Closest point of ``y`` on the level set of the quadratic model about ``e``.

    ``q(x) = f + g·d + ½ dᵀ H d``, ``d = x − e`` (``f`` already minus the level).  Steps
    ``x ← y + ((−q − ∇q·(y − x)) / |∇q|²) ∇q`` from ``x = e``, at most ``model_iter``,
    until one moves less than ``√tol2``.
    """
    x0 = e0
    x1 = e1
    x2 = e2
    for _m in range(model_iter):
        d0 = x0 - e0
        d1 = x1 - e1
        d2 = x2 - e2
        q0 = gx + hxx * d0 + hxy * d1 + hxz * d2
        q1 = gy + hxy * d0 + hyy * d1 + hyz * d2
        q2 = gz + hxz * d0 + hyz * d1 + hzz * d2
        q = f + 0.5 * ((gx + q0) * d0 + (gy + q1) * d1 + (gz + q2) * d2)
        s = (-q - (q0 * (y0 - x0) + q1 * (y1 - x1) + q2 * (y2 - x2))) / (q0 * q0 + q1 * q1 + q2 * q2)
        n0 = y0 + s * q0
        n1 = y1 + s * q1
        n2 = y2 + s * q2
        m0 = n0 - x0
        m1 = n1 - x1
        m2 = n2 - x2
        x0 = n0
        x1 = n1
        x2 = n2
        if m0 * m0 + m1 * m1 + m2 * m2 <= tol2:
            break
    return x0, x1, x2


@nb.njit(inline="always", **_JIT)
def _geometry(gx, gy, gz, hxx, hxy, hxz, hyy, hyz, hzz, e0, e1, e2, x0, x1, x2):  # pragma: no cover
    """Outward normal of the model at ``x``, and ``H``, ``K`` from ``∇f, ∇²f`` at ``e``.

    ``H = −(|∇f|² tr ∇²f − ∇fᵀ∇²f∇f)/(2|∇f|³)``, ``K = ∇fᵀ adj(∇²f) ∇f / |∇f|⁴``.
    """
    d0 = x0 - e0
    d1 = x1 - e1
    d2 = x2 - e2
    q0 = gx + hxx * d0 + hxy * d1 + hxz * d2
    q1 = gy + hxy * d0 + hyy * d1 + hyz * d2
    q2 = gz + hxz * d0 + hyz * d1 + hzz * d2
    qn = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    g2 = gx * gx + gy * gy + gz * gz
    gn = math.sqrt(g2)
    trace = hxx + hyy + hzz
    ghg = (
        gx * (hxx * gx + hxy * gy + hxz * gz)
        + gy * (hxy * gx + hyy * gy + hyz * gz)
        + gz * (hxz * gx + hyz * gy + hzz * gz)
    )
    mean = -(g2 * trace - ghg) / (2.0 * gn * g2)
    a00 = hyy * hzz - hyz * hyz
    a11 = hxx * hzz - hxz * hxz
    a22 = hxx * hyy - hxy * hxy
    a01 = hxz * hyz - hxy * hzz
    a02 = hxy * hyz - hxz * hyy
    a12 = hxy * hxz - hxx * hyz
    gadjg = (
        gx * gx * a00 + gy * gy * a11 + gz * gz * a22 + 2.0 * (gx * gy * a01 + gx * gz * a02 + gy * gz * a12)
    )
    return -q0 / qn, -q1 / qn, -q2 / qn, mean, gadjg / (g2 * g2)


@nb.njit(inline="always", **_JIT)
def _eval_phys(coef, r, cx, cy, cz, inv_h, x0, x1, x2):  # pragma: no cover - compiled
    """``f, ∇f, ∇²f`` (physical units) of cell ``r``'s polynomial at ``x``."""
    hx, hy, hz = inv_h[0], inv_h[1], inv_h[2]
    if coef.shape[1] == 6:
        f, fx, fy, fz, fxx, fxy, fxz, fyy, fyz, fzz = poly_eval2_6(
            coef, r, (x0 - cx) * hx, (x1 - cy) * hy, (x2 - cz) * hz
        )
    else:
        f, fx, fy, fz, fxx, fxy, fxz, fyy, fyz, fzz = poly_eval2(
            coef, r, (x0 - cx) * hx, (x1 - cy) * hy, (x2 - cz) * hz
        )
    return (
        f,
        fx * hx,
        fy * hy,
        fz * hz,
        fxx * hx * hx,
        fxy * hx * hy,
        fxz * hx * hz,
        fyy * hy * hy,
        fyz * hy * hz,
        fzz * hz * hz,
    )


@nb.njit(**_JIT)
def _project(coef, r, cx, cy, cz, inv_h, y0, y1, y2, level, passes, pass_tol, model_iter, model_tol):
    """Closest point of ``y`` on the level set of cell ``r``'s polynomial.

    Each *pass* evaluates ``f, ∇f, ∇²f`` at the current point ``e`` and moves to the
    closest point of ``y`` on the level set of the quadratic model about ``e``
    (``_model_solve``).  The model is exact to third order in the distance moved, so a
    pass from a point at distance ``t`` of the foot point lands within ``~κ² t³`` of it;
    passes stop when one moves less than ``pass_tol`` (physical units) or after
    ``passes``.

    Returns the foot point, the outward unit normal there (of the model), ``H`` and
    ``K`` (at the last evaluated point, within the last move of the foot point) and the
    length of the last move (the residual).
    """
    x0 = y0
    x1 = y1
    x2 = y2
    e0 = x0
    e1 = x1
    e2 = x2
    last = 0.0
    tol2 = model_tol * model_tol
    gx = gy = gz = hxx = hxy = hxz = hyy = hyz = hzz = 0.0
    for _ in range(passes):
        e0 = x0
        e1 = x1
        e2 = x2
        f, gx, gy, gz, hxx, hxy, hxz, hyy, hyz, hzz = _eval_phys(coef, r, cx, cy, cz, inv_h, e0, e1, e2)
        x0, x1, x2 = _model_solve(
            f - level, gx, gy, gz, hxx, hxy, hxz, hyy, hyz, hzz, e0, e1, e2, y0, y1, y2, model_iter, tol2
        )
        m0 = x0 - e0
        m1 = x1 - e1
        m2 = x2 - e2
        last = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        if last <= pass_tol:
            break
    n0, n1, n2, mean, gauss = _geometry(gx, gy, gz, hxx, hxy, hxz, hyy, hyz, hzz, e0, e1, e2, x0, x1, x2)
    return x0, x1, x2, n0, n1, n2, mean, gauss, last


@nb.njit(**_JIT)
def _project_pair(
    coef, r, cx, cy, cz, inv_h, ya0, ya1, ya2, yb0, yb1, yb2, level, passes, pass_tol, model_iter, model_tol
):  # pragma: no cover - compiled
    """``_project`` of two points of one cell in lockstep (passes until both settle)."""
    hx, hy, hz = inv_h[0], inv_h[1], inv_h[2]
    xa0, xa1, xa2 = ya0, ya1, ya2
    xb0, xb1, xb2 = yb0, yb1, yb2
    ea0, ea1, ea2 = xa0, xa1, xa2
    eb0, eb1, eb2 = xb0, xb1, xb2
    la = lb = 0.0
    tol2 = model_tol * model_tol
    ga0 = ga1 = ga2 = ha00 = ha01 = ha02 = ha11 = ha12 = ha22 = 0.0
    gb0 = gb1 = gb2 = hb00 = hb01 = hb02 = hb11 = hb12 = hb22 = 0.0
    for _ in range(passes):
        ea0, ea1, ea2 = xa0, xa1, xa2
        eb0, eb1, eb2 = xb0, xb1, xb2
        (fa, fax, fay, faz, faxx, faxy, faxz, fayy, fayz, fazz,
         fb, fbx, fby, fbz, fbxx, fbxy, fbxz, fbyy, fbyz, fbzz) = poly_eval2_6x2(
            coef, r, (ea0 - cx) * hx, (ea1 - cy) * hy, (ea2 - cz) * hz,
            (eb0 - cx) * hx, (eb1 - cy) * hy, (eb2 - cz) * hz,
        )  # fmt: skip
        ga0, ga1, ga2 = fax * hx, fay * hy, faz * hz
        ha00, ha01, ha02 = faxx * hx * hx, faxy * hx * hy, faxz * hx * hz
        ha11, ha12, ha22 = fayy * hy * hy, fayz * hy * hz, fazz * hz * hz
        gb0, gb1, gb2 = fbx * hx, fby * hy, fbz * hz
        hb00, hb01, hb02 = fbxx * hx * hx, fbxy * hx * hy, fbxz * hx * hz
        hb11, hb12, hb22 = fbyy * hy * hy, fbyz * hy * hz, fbzz * hz * hz
        xa0, xa1, xa2 = _model_solve(
            fa - level, ga0, ga1, ga2, ha00, ha01, ha02, ha11, ha12, ha22, ea0, ea1, ea2, ya0, ya1, ya2,
            model_iter, tol2,
        )  # fmt: skip
        xb0, xb1, xb2 = _model_solve(
            fb - level, gb0, gb1, gb2, hb00, hb01, hb02, hb11, hb12, hb22, eb0, eb1, eb2, yb0, yb1, yb2,
            model_iter, tol2,
        )  # fmt: skip
        la = math.sqrt((xa0 - ea0) ** 2 + (xa1 - ea1) ** 2 + (xa2 - ea2) ** 2)
        lb = math.sqrt((xb0 - eb0) ** 2 + (xb1 - eb1) ** 2 + (xb2 - eb2) ** 2)
        if la <= pass_tol and lb <= pass_tol:
            break
    na0, na1, na2, ma, ka = _geometry(
        ga0, ga1, ga2, ha00, ha01, ha02, ha11, ha12, ha22, ea0, ea1, ea2, xa0, xa1, xa2
    )
    nb0, nb1, nb2, mb, kb = _geometry(
        gb0, gb1, gb2, hb00, hb01, hb02, hb11, hb12, hb22, eb0, eb1, eb2, xb0, xb1, xb2
    )
    return (xa0, xa1, xa2, na0, na1, na2, ma, ka, la, xb0, xb1, xb2, nb0, nb1, nb2, mb, kb, lb)


@nb.njit(inline="always", **_JIT)
def _cell_centre(cells, r, origin, spacing, lengths, px, py, pz):  # pragma: no cover - compiled
    """Physical centre of cell ``r``, the periodic image nearest ``p``."""
    cx = origin[0] + (cells[r, 0] + 0.5) * spacing[0]
    cy = origin[1] + (cells[r, 1] + 0.5) * spacing[1]
    cz = origin[2] + (cells[r, 2] + 0.5) * spacing[2]
    cx += lengths[0] * math.floor((px - cx) / lengths[0] + 0.5)
    cy += lengths[1] * math.floor((py - cy) / lengths[1] + 0.5)
    cz += lengths[2] * math.floor((pz - cz) / lengths[2] + 0.5)
    return cx, cy, cz


@nb.njit(parallel=True, **_JIT)
def project_points(
    coef, cells, origin, spacing, lengths, rows, points, level, passes, pass_tol, model_iter, model_tol,
    out, residual,
):  # pragma: no cover - compiled  # fmt: skip
    """Foot points of ``points[m]`` on the level set of cell ``rows[m]``'s polynomial.

    ``cells, origin, spacing, lengths`` locate each cell's centre (the image nearest the
    point).  ``out[m]``: foot point, outward normal, ``H``, ``K`` (8 columns);
    ``residual[m]``: length of the last move (see ``_project``).
    """
    inv_h = 1.0 / spacing
    for m in nb.prange(points.shape[0]):
        r = rows[m]
        px = points[m, 0]
        py = points[m, 1]
        pz = points[m, 2]
        cx, cy, cz = _cell_centre(cells, r, origin, spacing, lengths, px, py, pz)
        x0, x1, x2, n0, n1, n2, mean, gauss, last = _project(
            coef, r, cx, cy, cz, inv_h, px, py, pz, level, passes, pass_tol, model_iter, model_tol
        )
        out[m, 0] = x0
        out[m, 1] = x1
        out[m, 2] = x2
        out[m, 3] = n0
        out[m, 4] = n1
        out[m, 5] = n2
        out[m, 6] = mean
        out[m, 7] = gauss
        residual[m] = last


@nb.njit(parallel=True, **_JIT)
def face_quadrature(
    coef, cells, origin, spacing, lengths, face_rows, vertices, faces, centre, face_label,
    bary, weights, level, passes, pass_tol, model_iter, model_tol, out,
):  # pragma: no cover - compiled  # fmt: skip
    """Curved-triangle quadrature of every face (:func:`.curvature.face_quadrature`).

    Face ``f``'s corners are ``vertices[faces[f]]`` unwrapped around corner 0 (minimum
    image), oriented outward.  Its points ``y_q = Σ_k bary[q, k] corner_k`` are projected
    on the level set of the polynomial of cell ``face_rows[f]`` and, with
    ``t = (y − x)·n``, weighted by ``w_q A_T (n·N_T) / (1 + 2tH + t²K)``.  ``out[f]``:
    ``Σ w``, ``Σ ½H² w``, ``Σ K w``, ``Σ (x − c)·n w / 3`` (``c = centre[face_label[f]]``,
    in the unwrapping of corner 0), the largest residual, the largest principal
    curvature magnitude, the flat area and the sum of the three corner angles.
    """
    nq = weights.shape[0]
    inv_h = 1.0 / spacing
    lx, ly, lz = lengths[0], lengths[1], lengths[2]
    for fi in nb.prange(faces.shape[0]):
        r = face_rows[fi]
        v0 = faces[fi, 0]
        v1 = faces[fi, 1]
        v2 = faces[fi, 2]
        p0x, p0y, p0z = vertices[v0, 0], vertices[v0, 1], vertices[v0, 2]
        ux = vertices[v1, 0] - p0x
        uy = vertices[v1, 1] - p0y
        uz = vertices[v1, 2] - p0z
        ux -= lx * math.floor(ux / lx + 0.5)
        uy -= ly * math.floor(uy / ly + 0.5)
        uz -= lz * math.floor(uz / lz + 0.5)
        wx = vertices[v2, 0] - p0x
        wy = vertices[v2, 1] - p0y
        wz = vertices[v2, 2] - p0z
        wx -= lx * math.floor(wx / lx + 0.5)
        wy -= ly * math.floor(wy / ly + 0.5)
        wz -= lz * math.floor(wz / lz + 0.5)
        p1x, p1y, p1z = p0x + ux, p0y + uy, p0z + uz
        p2x, p2y, p2z = p0x + wx, p0y + wy, p0z + wz
        cx, cy, cz = _cell_centre(
            cells, r, origin, spacing, lengths,
            (p0x + p1x + p2x) / 3.0, (p0y + p1y + p2y) / 3.0, (p0z + p1z + p2z) / 3.0,
        )  # fmt: skip
        lab = face_label[fi]
        ox, oy, oz = centre[lab, 0], centre[lab, 1], centre[lab, 2]
        # cross = 2 A_T N_T
        crx = uy * wz - uz * wy
        cry = uz * wx - ux * wz
        crz = ux * wy - uy * wx
        area = 0.0
        bend = 0.0
        gsum = 0.0
        vol = 0.0
        res = 0.0
        kmax = 0.0
        paired = coef.shape[1] == 6 and nq % 2 == 0
        q = 0
        while q < nq:
            y0 = bary[q, 0] * p0x + bary[q, 1] * p1x + bary[q, 2] * p2x
            y1 = bary[q, 0] * p0y + bary[q, 1] * p1y + bary[q, 2] * p2y
            y2 = bary[q, 0] * p0z + bary[q, 1] * p1z + bary[q, 2] * p2z
            if paired:
                z0 = bary[q + 1, 0] * p0x + bary[q + 1, 1] * p1x + bary[q + 1, 2] * p2x
                z1 = bary[q + 1, 0] * p0y + bary[q + 1, 1] * p1y + bary[q + 1, 2] * p2y
                z2 = bary[q + 1, 0] * p0z + bary[q + 1, 1] * p1z + bary[q + 1, 2] * p2z
                pair = _project_pair(
                    coef, r, cx, cy, cz, inv_h, y0, y1, y2, z0, z1, z2, level, passes, pass_tol, model_iter,
                    model_tol,
                )  # fmt: skip
            else:
                one = _project(
                    coef, r, cx, cy, cz, inv_h, y0, y1, y2, level, passes, pass_tol, model_iter, model_tol
                )
                pair = one + one
                z0, z1, z2 = y0, y1, y2
            for k in range(2 if paired else 1):
                x0, x1, x2 = pair[9 * k], pair[9 * k + 1], pair[9 * k + 2]
                n0, n1, n2 = pair[9 * k + 3], pair[9 * k + 4], pair[9 * k + 5]
                mean, gauss, last = pair[9 * k + 6], pair[9 * k + 7], pair[9 * k + 8]
                if k == 0:
                    u0, u1, u2 = y0, y1, y2
                else:
                    u0, u1, u2 = z0, z1, z2
                t = (u0 - x0) * n0 + (u1 - x1) * n1 + (u2 - x2) * n2
                jac = 0.5 * (n0 * crx + n1 * cry + n2 * crz)
                w = weights[q + k] * jac / (1.0 + 2.0 * t * mean + t * t * gauss)
                area += w
                bend += 0.5 * mean * mean * w
                gsum += gauss * w
                vol += ((x0 - ox) * n0 + (x1 - oy) * n1 + (x2 - oz) * n2) * w
                if last > res:
                    res = last
                disc = mean * mean - gauss
                kk = abs(mean) + math.sqrt(disc if disc > 0.0 else 0.0)
                if kk > kmax:
                    kmax = kk
            q += 2 if paired else 1
        out[fi, 0] = area
        out[fi, 1] = bend
        out[fi, 2] = gsum
        out[fi, 3] = vol / 3.0
        out[fi, 4] = res
        out[fi, 5] = kmax
        out[fi, 6] = 0.5 * math.sqrt(crx * crx + cry * cry + crz * crz)
        # corner angles atan2(|a × b|, a · b); corners p0, p0 + u, p0 + w
        vx_ = wx - ux
        vy_ = wy - uy
        vz_ = wz - uz
        angles = _angle(ux, uy, uz, wx, wy, wz)
        angles += _angle(-ux, -uy, -uz, vx_, vy_, vz_)
        angles += _angle(-wx, -wy, -wz, -vx_, -vy_, -vz_)
        out[fi, 7] = angles


@nb.njit(inline="always", **_JIT)
def _angle(ax, ay, az, bx, by, bz):  # pragma: no cover - compiled
    """Angle between ``a`` and ``b``: ``atan2(|a × b|, a · b)``."""
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), ax * bx + ay * by + az * bz)


# --- mesh combinatorics -----------------------------------------------------------------


@nb.njit(**_JIT)
def edge_table(faces, n_vertices):  # pragma: no cover - compiled
    """Undirected edges of a triangle mesh, sorted by ``(lo, hi)``, with face counts.

    Half-edges are bucketed by their lower vertex (counting sort, ``O(F)``) and sorted
    within each bucket (a handful of entries).  Returns ``edges (E, 2)``,
    ``counts (E,)`` and ``oriented``: every edge is in exactly two faces that traverse
    it in opposite directions.
    """
    nf = faces.shape[0]
    nh = 3 * nf
    lo = np.empty(nh, dtype=np.int64)
    hi = np.empty(nh, dtype=np.int64)
    fwd = np.empty(nh, dtype=np.int8)
    for f in range(nf):
        for k in range(3):
            a = faces[f, k]
            b = faces[f, (k + 1) % 3]
            h = 3 * f + k
            if a < b:
                lo[h] = a
                hi[h] = b
                fwd[h] = 1
            else:
                lo[h] = b
                hi[h] = a
                fwd[h] = 0
    start = np.zeros(n_vertices + 1, dtype=np.int64)
    for h in range(nh):
        start[lo[h] + 1] += 1
    for v in range(n_vertices):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    bh = np.empty(nh, dtype=np.int64)
    bf = np.empty(nh, dtype=np.int8)
    for h in range(nh):
        p = fill[lo[h]]
        bh[p] = hi[h]
        bf[p] = fwd[h]
        fill[lo[h]] += 1
    # insertion sort inside each bucket
    for v in range(n_vertices):
        for p in range(start[v] + 1, start[v + 1]):
            key = bh[p]
            kf = bf[p]
            q = p - 1
            while q >= start[v] and bh[q] > key:
                bh[q + 1] = bh[q]
                bf[q + 1] = bf[q]
                q -= 1
            bh[q + 1] = key
            bf[q + 1] = kf
    edges = np.empty((nh, 2), dtype=np.int64)
    counts = np.empty(nh, dtype=np.int64)
    ne = 0
    oriented = True
    for v in range(n_vertices):
        p = start[v]
        while p < start[v + 1]:
            q = p
            nfwd = 0
            while q < start[v + 1] and bh[q] == bh[p]:
                nfwd += bf[q]
                q += 1
            c = q - p
            edges[ne, 0] = v
            edges[ne, 1] = bh[p]
            counts[ne] = c
            if c != 2 or nfwd != 1:
                oriented = False
            ne += 1
            p = q
    return edges[:ne].copy(), counts[:ne].copy(), oriented


@nb.njit(**_JIT)
def component_labels(edges, n_vertices):  # pragma: no cover - compiled
    """Label the connected components of the vertex graph by union–find.

    Labels are numbered in the order of each component's smallest vertex (as
    ``scipy.sparse.csgraph.connected_components``).  Returns ``(count, labels)``.
    """
    parent = np.arange(n_vertices)
    for e in range(edges.shape[0]):
        a = edges[e, 0]
        b = edges[e, 1]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            if a < b:
                parent[b] = a
            else:
                parent[a] = b
    labels = np.empty(n_vertices, dtype=np.int64)
    root_label = np.full(n_vertices, -1, dtype=np.int64)
    n = 0
    for v in range(n_vertices):
        a = v
        while parent[a] != a:
            a = parent[a]
        if root_label[a] < 0:
            root_label[a] = n
            n += 1
        labels[v] = root_label[a]
    return n, labels


@nb.njit(**_JIT)
def lift_components(verts, edges, labels, n_components, lengths):  # pragma: no cover - compiled
    """Integer box shifts that unwrap each component into ``R^3``.

    Breadth-first search from the smallest vertex of each component; a vertex's shift
    is its parent's plus the shift that makes the tree edge its own minimum image.
    Every edge is then checked.  Returns ``lifted (V, 3)`` and ``wraps (C,)``.
    """
    n = verts.shape[0]
    deg = np.zeros(n + 1, dtype=np.int64)
    for e in range(edges.shape[0]):
        deg[edges[e, 0] + 1] += 1
        deg[edges[e, 1] + 1] += 1
    for v in range(n):
        deg[v + 1] += deg[v]
    fill = deg[:-1].copy()
    adj = np.empty(2 * edges.shape[0], dtype=np.int64)
    for e in range(edges.shape[0]):
        a = edges[e, 0]
        b = edges[e, 1]
        adj[fill[a]] = b
        fill[a] += 1
        adj[fill[b]] = a
        fill[b] += 1
    shift = np.zeros((n, 3))
    seen = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    for root in range(n):
        if seen[root]:
            continue
        seen[root] = True
        head = 0
        tail = 1
        queue[0] = root
        while head < tail:
            u = queue[head]
            head += 1
            for p in range(deg[u], deg[u + 1]):
                w = adj[p]
                if seen[w]:
                    continue
                seen[w] = True
                for a in range(3):
                    d = verts[w, a] - verts[u, a]
                    img = d - lengths[a] * math.floor(d / lengths[a] + 0.5)
                    shift[w, a] = shift[u, a] + round((img - d) / lengths[a])
                queue[tail] = w
                tail += 1
    lifted = np.empty((n, 3))
    for v in range(n):
        for a in range(3):
            lifted[v, a] = verts[v, a] + shift[v, a] * lengths[a]
    wraps = np.zeros(n_components, dtype=np.bool_)
    for e in range(edges.shape[0]):
        a = edges[e, 0]
        b = edges[e, 1]
        for k in range(3):
            d = lifted[b, k] - lifted[a, k]
            img = d - lengths[k] * math.floor(d / lengths[k] + 0.5)
            if abs(img - d) > 1e-9 * lengths[k]:
                wraps[labels[a]] = True
    return lifted, wraps


# --- sums --------------------------------------------------------------------------------


@nb.njit(**_JIT)
def compensated_sum(x):  # pragma: no cover - compiled
    """``Σ x`` by Neumaier's compensated summation, in array order.

    Accurate to a few units in the last place of the total for the ruler's per-face
    arrays (tens of thousands of terms of one sign, or of both with a total of their
    size), and deterministic: one order, no SIMD reassociation, so a resumed run
    measures the same bits.  ``math.fsum`` (exactly rounded) costs 50–100× more.
    """
    total = 0.0
    comp = 0.0
    for i in range(x.shape[0]):
        v = x[i]
        t = total + v
        if abs(total) >= abs(v):
            comp += (total - t) + v
        else:
            comp += (v - t) + total
        total = t
    return total + comp
