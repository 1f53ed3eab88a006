"""Local high-order interpolation of a periodic grid field, with derivatives.

The surface measurements need the field's value, gradient and Hessian at arbitrary
points on (or within a fraction of a cell of) its zero level.  A signed distance over a
periodic box has kinks (a sphere's centre, medial axes, the seam between a shape and
its periodic image), so a global representation — Fourier series or a B-spline whose
prefilter couples every node — spreads each kink's error over the whole box.  We use
instead the **tensor-product Lagrange polynomial of degree p on the (p+1)^3 nodes
around the cell** containing the point: strictly local (a kink farther than about
``(p+1)/2`` cells from the surface does not affect it), exact for polynomials of
degree ``p`` per axis, with errors ``O(h^{p+1})`` in the value, ``O(h^p)`` in the
gradient and ``O(h^{p-1})`` in the Hessian for a smooth field.  The interpolant is
continuous across cell faces; its derivatives jump there by the same small amounts.

The default degree :data:`DEFAULT_ORDER` ``= 5`` (a 6^3 stencil reaching 3 cells from
the point) gives a fourth-order Hessian, i.e. fourth-order curvature, while keeping
the stencil off the medial axis of the test shapes at ``N ≥ 64``.  At ``N = 32`` it is
not off them (their medial axes lie 1.9–3.6 cells from the surface), and the errors
there are set by those singularities: a quintic B-spline (a global prefilter) halves to
tenths the curvature error of the spheroids but spreads the tori's and the seam's kinks
(volume 10–40× worse); the degree-7 stencil, stencils shifted away from a kink or a
focal point and least-squares fits on ball-shaped stencils are worse overall (see
``docs/ruler.md``).

:class:`LocalInterpolator` evaluates the piecewise interpolant at any points (numpy);
:class:`CellPolynomials` stores it per cell in monomial form for the compiled fast path
of the ruler, which measures everything on a triangle with the polynomial of its cell.
"""

from __future__ import annotations

import numpy as np

from ..numerics.buffers import ScratchPool

__all__ = ["LocalInterpolator", "CellPolynomials", "DEFAULT_ORDER", "CHUNK_POINTS"]

#: Polynomial degree per axis of the local interpolant (odd: the stencil is centred
#: on the cell).  5 → 6^3 nodes, fourth-order curvature.
DEFAULT_ORDER = 5

#: The cells' coefficient arrays (``(K, p+1, p+1, p+1)``, 17 MB for the paper's disc at
#: 64³): recycled between measurements, since fresh pages of that size, first written by
#: the parallel kernel, cost a run 5× the kernel itself (22 against 4.4 ms per output in
#: the paper's scene at 64³; 66 against 2.2 ms for the torus's first measurement at 48³;
#: measured).  One buffer is reused while no ``CellPolynomials`` of an earlier call is
#: alive; a second serves a caller that keeps one.
_COEFFICIENTS = ScratchPool(float, limit=2)

#: Points per vectorised batch: bounds the gathered stencil array to about
#: ``CHUNK_POINTS · (p+1)^3 · 8`` bytes (≈ 35 MB at p = 5).
CHUNK_POINTS = 20_000


def _lagrange_coefficients(order: int) -> np.ndarray:
    """Monomial coefficients ``C[m, k]`` of the Lagrange basis on centred nodes.

    Nodes are ``v_m = m − order/2`` (``m = 0 … order``) and the basis is
    ``ℓ_m(v) = Σ_k C[m, k] v^k``; centring keeps the Vandermonde matrix well
    conditioned for ``v ∈ [−1/2, 1/2)``.
    """
    nodes = np.arange(order + 1) - order / 2.0
    vandermonde = np.vander(nodes, order + 1, increasing=True)  # V[m, k] = v_m^k
    # ℓ_m(v_n) = δ_mn  ⇔  C V^T = I
    return np.linalg.inv(vandermonde).T


class LocalInterpolator:
    """Value, gradient and Hessian of a periodic grid field at arbitrary points.

    Parameters
    ----------
    field : (N0, N1, N2) array
        Node values; node ``j`` of axis ``a`` sits at ``origin[a] + j spacing[a]`` and
        the field is periodic with period ``N_a spacing[a]``.
    spacing : float or (3,) sequence
        Grid spacing per axis.
    origin : (3,) sequence
        Coordinates of node ``(0, 0, 0)``.
    order : int, optional
        Odd polynomial degree per axis (default :data:`DEFAULT_ORDER`).
    planes : (int, int), optional
        ``(first, period)``: ``field`` holds only the planes ``first, first + 1, …`` (mod
        ``period``) along the first axis of a periodic field of ``period`` planes whose
        node 0 sits at ``origin`` (a process's slab with its halo,
        :mod:`levelset.reinit`).  Points are then given in the whole field's coordinates
        and evaluated exactly as the whole field's interpolant would (the same cells and
        local variables), as long as their stencils lie inside the held planes; a stencil
        that does not is clamped to the last held planes (a wrong value, never a read
        outside the array).

    Notes
    -----
    The stencil of a point in the cell ``[j, j+1)`` (in index units) is the nodes
    ``j − (p−1)/2 … j + (p+1)/2`` wrapped periodically; the local variable is
    ``v = s − j − 1/2 ∈ [−1/2, 1/2)`` so the stencil nodes are ``v = −p/2 … p/2``.
    """

    def __init__(self, field, spacing, origin, order: int = DEFAULT_ORDER,
                 planes: tuple[int, int] | None = None):
        field = np.ascontiguousarray(field, dtype=float)
        if field.ndim != 3:
            raise ValueError(f"LocalInterpolator needs a 3D field, got shape {field.shape}")
        if order < 1 or order % 2 == 0:
            raise ValueError(f"interpolation order must be odd and >= 1, got {order!r}")
        self.field = field
        self.shape = field.shape
        self.spacing = np.broadcast_to(np.asarray(spacing, float), (3,)).copy()
        self.origin = np.asarray(origin, float).reshape(3)
        self.order = int(order)
        # cell index → held index: (cell − offset) mod period, clamped to the held planes
        self.offset = np.zeros(3, dtype=np.int64)
        self.period = np.asarray(self.shape, dtype=np.int64)
        if planes is not None:
            self.offset[0], self.period[0] = int(planes[0]) % int(planes[1]), int(planes[1])
        coef = _lagrange_coefficients(self.order)  # C[m, k]
        # Monomial coefficients of ℓ_m, ℓ_m', ℓ_m'' side by side, as matrices acting on
        # the powers (1, v, …, v^p): d/dv maps C[m, k] to k C[m, k] at power k − 1.
        k = np.arange(self.order + 1)
        d1 = np.zeros_like(coef)
        d1[:, :-1] = coef[:, 1:] * k[1:]
        d2 = np.zeros_like(coef)
        d2[:, :-1] = d1[:, 1:] * k[1:]
        blocks = [coef.T, d1.T, d2.T]  # each (power k, node m)
        self._deriv_coef = [np.hstack(blocks[: n + 1]) for n in range(3)]
        self._inv_h_powers = (1.0 / self.spacing)[:, None] ** np.arange(3)  # (axis, k)
        # Pad periodically so that every stencil is a contiguous block of the padded
        # array: a gather is then one base index plus a fixed offset table.
        self._half = (self.order - 1) // 2
        lo, hi = self._half, self.order - self._half
        padded = np.pad(field, [(lo, hi)] * 3, mode="wrap")
        self._flat = padded.ravel()
        pshape = padded.shape
        self._strides = np.array([pshape[1] * pshape[2], pshape[2], 1], dtype=np.int64)
        r = np.arange(self.order + 1)
        self._offsets = (
            r[:, None, None] * self._strides[0] + r[None, :, None] * self._strides[1] + r[None, None, :]
        ).ravel()

    def stencil_tables(self) -> tuple[np.ndarray, ...]:
        """Return what a compiled evaluation of this interpolant needs, as contiguous arrays.

        ``(padded, strides, shape, offset, period, origin, spacing, coef)``: the
        periodically padded field (flat), its strides, the node counts, the held planes'
        offset and period (``planes``), and ``coef[d, k, m]`` the monomial
        coefficients (power ``k``) of ``d^d ℓ_m/dv^d``, ``d = 0, 1, 2``, in the local
        variable ``v`` of :meth:`_evaluate_chunk` (index units: scale by ``h^{-d}``).
        """
        p1 = self.order + 1
        coef = np.ascontiguousarray(self._deriv_coef[2].reshape(p1, 3, p1).transpose(1, 0, 2))
        return (self._flat, self._strides, np.asarray(self.shape, dtype=np.int64), self.offset, self.period,
                self.origin, self.spacing, coef)

    @property
    def lengths(self) -> np.ndarray:
        """Period per axis ``N_a h_a``."""
        return np.asarray(self.shape) * self.spacing

    def _weights(self, v: np.ndarray, nderiv: int) -> np.ndarray:
        """``(M, 3, nderiv+1, p+1)``: ``d^k ℓ_m / dx_a^k`` at ``v[:, a]``, ``k ≤ nderiv``.

        Derivatives are in physical units (``d/dx = h^{-1} d/dv``).
        """
        p1 = self.order + 1
        m = len(v)
        powers = np.empty((m, 3, p1))
        powers[..., 0] = 1.0
        for k in range(1, p1):
            powers[..., k] = powers[..., k - 1] * v
        w = (powers @ self._deriv_coef[nderiv]).reshape(m, 3, nderiv + 1, p1)
        if nderiv:
            w[:, :, 1:] *= self._inv_h_powers[:, 1 : nderiv + 1, None]
        return w

    def evaluate(self, points, nderiv: int = 1):
        """Interpolated derivatives at ``points``.

        Parameters
        ----------
        points : (M, 3) array
            Physical coordinates, anywhere (wrapped periodically).
        nderiv : {0, 1, 2}
            Highest derivative order wanted.

        Returns
        -------
        value : (M,) array
        gradient : (M, 3) array
            Only if ``nderiv >= 1``.
        hessian : (M, 3, 3) array
            Only if ``nderiv == 2``.
        """
        points = np.asarray(points, float).reshape(-1, 3)
        m = len(points)
        value = np.empty(m)
        grad = np.empty((m, 3)) if nderiv >= 1 else None
        hess = np.empty((m, 3, 3)) if nderiv >= 2 else None
        for start in range(0, m, CHUNK_POINTS):
            sl = slice(start, min(start + CHUNK_POINTS, m))
            out = self._evaluate_chunk(points[sl], nderiv)
            value[sl] = out[0]
            if nderiv >= 1:
                grad[sl] = out[1]
            if nderiv >= 2:
                hess[sl] = out[2]
        if nderiv == 0:
            return value
        if nderiv == 1:
            return value, grad
        return value, grad, hess

    def _evaluate_chunk(self, points, nderiv):
        p1 = self.order + 1
        nd = nderiv + 1
        m = len(points)
        s = (points - self.origin) / self.spacing  # index coordinates
        cell = np.floor(s)
        v = s - cell - 0.5
        cell = np.mod(cell.astype(np.int64) - self.offset, self.period)  # the point's cell, wrapped
        cell = np.minimum(cell, np.asarray(self.shape) - 1)  # inside the held planes
        # Padded index of the stencil's first node is ``cell - half + half = cell``.
        base = cell[:, 0] * self._strides[0] + cell[:, 1] * self._strides[1] + cell[:, 2]
        vals = self._flat[base[:, None] + self._offsets].reshape(m, p1 * p1, p1)
        w = self._weights(v, nderiv)  # (m, axis, derivative, node)
        # Contract z, then y, then x, keeping every derivative combination:
        # t[m, dx, dy, dz] = Σ_ijk wx[m,dx,i] wy[m,dy,j] wz[m,dz,k] f[m,i,j,k].
        a = vals @ w[:, 2].transpose(0, 2, 1)  # (m, i·j, dz)
        a = a.reshape(m, p1, p1, nd).transpose(0, 1, 3, 2).reshape(m, p1 * nd, p1)
        b = a @ w[:, 1].transpose(0, 2, 1)  # (m, i·dz, dy)
        t = (w[:, 0] @ b.reshape(m, p1, nd * nd)).reshape(m, nd, nd, nd)  # (m, dx, dz, dy)
        value = t[:, 0, 0, 0]
        if nderiv == 0:
            return (value,)
        grad = np.stack([t[:, 1, 0, 0], t[:, 0, 0, 1], t[:, 0, 1, 0]], axis=1)
        if nderiv == 1:
            return value, grad
        hxx, hyy, hzz = t[:, 2, 0, 0], t[:, 0, 0, 2], t[:, 0, 2, 0]
        hxy, hxz, hyz = t[:, 1, 0, 1], t[:, 1, 1, 0], t[:, 0, 1, 1]
        hess = np.stack([hxx, hxy, hxz, hxy, hyy, hyz, hxz, hyz, hzz], axis=1).reshape(m, 3, 3)
        return value, grad, hess


class CellPolynomials:
    """The local interpolant of :class:`LocalInterpolator`, one polynomial per cell.

    For each listed cell (lower node ``(i, j, k)``) the tensor Lagrange polynomial of
    degree ``p`` on its ``(p+1)^3`` stencil is stored in monomial form,

        ``P_c(v) = Σ_{abc} c_abc v_x^a v_y^b v_z^c``,  ``v = (x − x_c)/h``,

    with ``x_c`` the cell centre (``c_abc = Σ_{lmn} C_la C_mb C_nc f_lmn``, ``C`` from
    :func:`_lagrange_coefficients`).  Inside its cell ``P_c`` equals the interpolant of
    :class:`LocalInterpolator`; it is also used a little outside (a closest point may
    leave the cell of its triangle by ``O(h² κ)``), so that everything measured on one
    triangle comes from one smooth polynomial (no derivative jumps at cell faces inside
    a triangle's quadrature).

    Parameters
    ----------
    field : (N0, N1, N2) array
        Periodic node values.
    spacing : float or (3,) sequence
        Grid spacing per axis.
    origin : (3,) sequence
        Coordinates of node ``(0, 0, 0)``.
    cells : (K, 3) int array
        Lower nodes of the cells (wrapped into ``[0, N)``).
    order : int, optional
        Odd degree per axis (default :data:`DEFAULT_ORDER`).

    Notes
    -----
    Building costs ``3 (p+1)^4`` multiply-adds per cell; evaluating value, gradient
    and Hessian by nested Horner about ``3 (p+1)^3 + …`` (924 at ``p = 5``).
    """

    def __init__(self, field, spacing, origin, cells, order: int = DEFAULT_ORDER):
        from . import _kernels

        field = np.ascontiguousarray(field, dtype=float)
        if order < 1 or order % 2 == 0:
            raise ValueError(f"interpolation order must be odd and >= 1, got {order!r}")
        self.shape = np.asarray(field.shape)
        self.spacing = np.broadcast_to(np.asarray(spacing, float), (3,)).copy()
        self.origin = np.asarray(origin, float).reshape(3)
        self.order = int(order)
        self.cells = np.ascontiguousarray(np.asarray(cells, dtype=np.int64).reshape(-1, 3) % self.shape)
        p1 = self.order + 1
        self.coef = _COEFFICIENTS.take((len(self.cells), p1, p1, p1))
        cmat = np.ascontiguousarray(_lagrange_coefficients(self.order))
        if self.order == 5:
            _kernels.cell_coefficients6(field, self.cells, cmat, self.coef)
        else:
            _kernels.cell_coefficients(field, self.cells, cmat, (self.order - 1) // 2, self.coef)

    @property
    def lengths(self) -> np.ndarray:
        """Period per axis ``N_a h_a``."""
        return self.shape * self.spacing

    def centres(self, rows, near) -> np.ndarray:
        """Physical centres of cells ``rows``, each taken as the periodic image nearest ``near``.

        Parameters
        ----------
        rows : (M,) int array
            Rows of :attr:`cells`.
        near : (M, 3) array
            Points (unwrapped in any way) that the centres must be consistent with.

        Returns
        -------
        (M, 3) array
            ``x_c + L round((near − x_c)/L)`` with ``x_c = origin + (cell + ½) h``.
        """
        c = self.origin + (self.cells[rows] + 0.5) * self.spacing
        lengths = self.lengths
        return c + lengths * np.round((np.asarray(near, float) - c) / lengths)

    def evaluate(self, points, rows, nderiv: int = 2):
        """Value (and derivatives) of the polynomials of cells ``rows`` at ``points``.

        Parameters
        ----------
        points : (M, 3) array
            Physical coordinates.
        rows : (M,) int array
            Row of :attr:`cells` whose polynomial is used for each point.
        nderiv : {0, 1, 2}

        Returns
        -------
        value : (M,) array
        gradient : (M, 3) array
            Only if ``nderiv >= 1``.
        hessian : (M, 3, 3) array
            Only if ``nderiv == 2``.
        """
        from . import _kernels

        points = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 3))
        rows = np.ascontiguousarray(np.asarray(rows, dtype=np.int64).reshape(-1))
        width = (1, 4, 10)[nderiv]
        out = np.empty((len(points), width))
        _kernels.evaluate_cells(
            self.coef, self.cells, self.origin, self.spacing, self.lengths, rows, points, nderiv, out
        )
        if nderiv == 0:
            return out[:, 0]
        if nderiv == 1:
            return out[:, 0], out[:, 1:4]
        hess = out[:, [4, 5, 6, 5, 7, 8, 6, 8, 9]].reshape(-1, 3, 3)
        return out[:, 0], out[:, 1:4], hess
