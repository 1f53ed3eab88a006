"""Compiled foot points of the closest-point reinitialization (numba).

:func:`foot_points` is the Newton refinement of :mod:`levelset.reinit` (step 3 there) in
one threaded pass over the nodes: for a node ``y`` and a start ``x`` near its foot
point on ``Σ = {ρ = 0}``, Newton on the Lagrange system of ``min |x − y|²`` subject to
``ρ(x) = 0``,

    x − y + ℓ∇ρ(x) = 0,        ρ(x) = 0,

with the Jacobian ``[[I + ℓ∇²ρ, ∇ρ], [∇ρᵀ, 0]]`` (Chopp, SIAM J. Sci. Comput. 23, 2001;
Saye, Commun. Appl. Math. Comput. Sci. 9, 2014), ``ℓ`` started at
``(y − x)·∇ρ/|∇ρ|²``.  ``ρ`` and its derivatives come from the local tensor Lagrange
interpolant of :class:`eulerian_vesicle.analysis.interpolation.LocalInterpolator`
(degree ``p`` per axis on the ``(p+1)³`` nodes around the point's cell), evaluated here
point by point: the ``(p+1)³`` gathered values contracted axis by axis with the
per-axis weights of the derivatives 0–2 (about 950 multiply-adds a point at ``p = 5``),
instead of numpy's batched matrix products and their temporaries.
``tests/test_levelset_reinit.py`` checks it against the numpy path to round-off.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from eulerian_vesicle.model import fluid_kernels  # noqa: F401  (sets OMP_WAIT_POLICY before numba's runtime starts)

__all__ = ["foot_points"]

_JIT = {"parallel": True, "cache": True, "nogil": True}


@nb.njit(cache=True, nogil=True)
def _evaluate(flat, strides, shape, offset, period, origin, spacing, coef, p1, x0, x1, x2,
              out):  # pragma: no cover
    """Fill ``out`` with ``(ρ, ρ_x, ρ_y, ρ_z, ρ_xx, ρ_yy, ρ_zz, ρ_xy, ρ_xz, ρ_yz)`` at ``x``.

    ``coef`` is ``(3 derivatives, p+1 powers, p+1 nodes)``: the monomial coefficients of
    ``ℓ_m``, ``ℓ_m'``, ``ℓ_m''`` in the local variable ``v = s − j − 1/2``.
    """
    w = np.empty((3, 3, p1))  # axis, derivative, node
    base = 0
    xs = (x0, x1, x2)
    for a in range(3):
        s = (xs[a] - origin[a]) / spacing[a]
        cell = np.floor(s)
        v = s - cell - 0.5
        c = (int(cell) - offset[a]) % period[a]  # LocalInterpolator's held planes
        if c >= shape[a]:
            c = shape[a] - 1
        base += c * strides[a]
        inv_h = 1.0 / spacing[a]
        for d in range(3):
            scale = 1.0 if d == 0 else (inv_h if d == 1 else inv_h * inv_h)
            for m in range(p1):
                acc = 0.0
                vk = 1.0
                for k in range(p1):
                    acc += coef[d, k, m] * vk
                    vk *= v
                w[a, d, m] = acc * scale
    # contract z (axis 2) for dz = 0, 1, 2, then y for the six (dy, dz) pairs needed
    A = np.zeros((p1, p1, 3))
    for i in range(p1):
        for j in range(p1):
            row = base + i * strides[0] + j * strides[1]
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for k in range(p1):
                f = flat[row + k]
                a0 += w[2, 0, k] * f
                a1 += w[2, 1, k] * f
                a2 += w[2, 2, k] * f
            A[i, j, 0] = a0
            A[i, j, 1] = a1
            A[i, j, 2] = a2
    # B[i, q] for q: (0,0) (1,0) (0,1) (2,0) (0,2) (1,1) as (dy, dz)
    B = np.zeros((p1, 6))
    for i in range(p1):
        for j in range(p1):
            wy0, wy1, wy2 = w[1, 0, j], w[1, 1, j], w[1, 2, j]
            B[i, 0] += wy0 * A[i, j, 0]
            B[i, 1] += wy1 * A[i, j, 0]
            B[i, 2] += wy0 * A[i, j, 1]
            B[i, 3] += wy2 * A[i, j, 0]
            B[i, 4] += wy0 * A[i, j, 2]
            B[i, 5] += wy1 * A[i, j, 1]
    for q in range(10):
        out[q] = 0.0
    for i in range(p1):
        wx0, wx1, wx2 = w[0, 0, i], w[0, 1, i], w[0, 2, i]
        out[0] += wx0 * B[i, 0]
        out[1] += wx1 * B[i, 0]
        out[2] += wx0 * B[i, 1]
        out[3] += wx0 * B[i, 2]
        out[4] += wx2 * B[i, 0]
        out[5] += wx0 * B[i, 3]
        out[6] += wx0 * B[i, 4]
        out[7] += wx1 * B[i, 1]
        out[8] += wx1 * B[i, 2]
        out[9] += wx0 * B[i, 5]


@nb.njit(cache=True, nogil=True)
def _solve4(J, r, out):  # pragma: no cover
    """Solve ``J out = r`` (4×4, Gaussian elimination with partial pivoting; ``J``, ``r`` destroyed)."""
    n = 4
    for col in range(n):
        piv = col
        best = abs(J[col, col])
        for row in range(col + 1, n):
            if abs(J[row, col]) > best:
                best = abs(J[row, col])
                piv = row
        if piv != col:
            for k in range(n):
                J[col, k], J[piv, k] = J[piv, k], J[col, k]
            r[col], r[piv] = r[piv], r[col]
        for row in range(col + 1, n):
            f = J[row, col] / J[col, col]
            for k in range(col, n):
                J[row, k] -= f * J[col, k]
            r[row] -= f * r[col]
    for row in range(n - 1, -1, -1):
        acc = r[row]
        for k in range(row + 1, n):
            acc -= J[row, k] * out[k]
        out[row] = acc / J[row, row]


@nb.njit(**_JIT)
def foot_points(flat, strides, shape, offset, period, origin, spacing, coef, y, x,
                iterations):  # pragma: no cover
    """Refine ``x`` (M, 3) in place to the foot points of ``y`` (M, 3) on ``{ρ = 0}`` (module docstring)."""
    p1 = coef.shape[1]
    for n in nb.prange(y.shape[0]):
        e = np.empty(10)
        J = np.empty((4, 4))
        r = np.empty(4)
        step = np.empty(4)
        x0, x1, x2 = x[n, 0], x[n, 1], x[n, 2]
        _evaluate(flat, strides, shape, offset, period, origin, spacing, coef, p1, x0, x1, x2, e)
        gg = e[1] * e[1] + e[2] * e[2] + e[3] * e[3]
        lam = ((y[n, 0] - x0) * e[1] + (y[n, 1] - x1) * e[2] + (y[n, 2] - x2) * e[3]) / gg
        for _ in range(iterations):
            _evaluate(flat, strides, shape, offset, period, origin, spacing, coef, p1, x0, x1, x2, e)
            g0, g1, g2 = e[1], e[2], e[3]
            hxx, hyy, hzz, hxy, hxz, hyz = e[4], e[5], e[6], e[7], e[8], e[9]
            J[0, 0] = 1.0 + lam * hxx
            J[0, 1] = lam * hxy
            J[0, 2] = lam * hxz
            J[1, 0] = lam * hxy
            J[1, 1] = 1.0 + lam * hyy
            J[1, 2] = lam * hyz
            J[2, 0] = lam * hxz
            J[2, 1] = lam * hyz
            J[2, 2] = 1.0 + lam * hzz
            J[0, 3] = g0
            J[1, 3] = g1
            J[2, 3] = g2
            J[3, 0] = g0
            J[3, 1] = g1
            J[3, 2] = g2
            J[3, 3] = 0.0
            r[0] = -(x0 - y[n, 0] + lam * g0)
            r[1] = -(x1 - y[n, 1] + lam * g1)
            r[2] = -(x2 - y[n, 2] + lam * g2)
            r[3] = -e[0]
            _solve4(J, r, step)
            x0 += step[0]
            x1 += step[1]
            x2 += step[2]
            lam += step[3]
        x[n, 0] = x0
        x[n, 1] = x1
        x[n, 2] = x2
