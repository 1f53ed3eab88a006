"""Reinitialization of the level-set indicator to the profile of a signed distance.

``ρ ← g(d)``, ``g(d) = λ(√π/2) erf(d/λ)`` (the backend's profile), ``d`` the signed
distance (positive inside) to the current membrane ``Σ = {ρ = 0}``, so that the levels
around ``Σ`` are again evenly spaced offsets of it and the localization window keeps
its width in space.

Method ``'closest-point'``: high-order closest points (Chopp, SIAM J. Sci. Comput. 23,
2001; Saye, Commun. Appl. Math. Comput. Sci. 9, 2014)
-----------------------------------------------------------------------------------
1. **Seeds on Σ.**  Every node next to a sign change of ρ (along any axis) is
   projected onto ``Σ`` by the orthogonal-projection iteration of
   :func:`eulerian_vesicle.analysis.curvature.closest_points` on the local
   degree-``p`` tensor Lagrange interpolant of ρ
   (:class:`~eulerian_vesicle.analysis.interpolation.LocalInterpolator`, ``p = 5``:
   values ``O(h⁶)``, gradients ``O(h⁵)``).  The seeds are a cloud on ``Σ`` with spacing
   ``≲ h``.
2. **Nearest seed.**  Each node's nearest seed (a periodic k-d tree,
   :class:`scipy.spatial.cKDTree` with ``boxsize``) starts it within ``≈ h/2`` of its foot
   point.
3. **Newton refinement** (compiled, :mod:`levelset._reinit_kernels`; the numpy
   reference is :func:`_newton_foot_points`) of the foot point ``x`` of node ``y`` (nodes with
   ``|d| < REFINE_WIDTHS · λ`` only; farther out ``g`` is flat to ``g' < 2e-3`` and the
   seed distance is kept): ``x ← y + s n̂(x)``, ``s = (−ρ(x) − ∇ρ(x)·(y − x))/|∇ρ(x)|``,
   whose fixed point is the orthogonal foot point, ``REFINE_ITERATIONS`` times.

``Σ`` itself stays where the interpolant puts it (nodes next to it get ``g(d)`` with
``d`` their distance to it): the reinitialization moves the membrane only by the
interpolation error, and the new field is smooth wherever the distance is (its kinks
are those of ``d`` itself: medial surfaces, where ``g`` is flat if they are far).

Why not the alternatives.
* **Fast marching** (scikit-fmm, first or second order): its first layer comes from
  linear interpolation of ρ along grid lines, which moves ``Σ`` by ``O(h²)`` with a
  grid-scale pattern.  The spectral bending force differentiates that four times: on a
  sphere (``R = 1.5``, 64³, ``λ = 5h``, window 3 cells) the fast-marched indicator gave
  ``F/2 = 26–28`` instead of ``2π`` and ``max|f| ≈ 1e4`` instead of 11, with the volume
  moved by ``1.3e-3`` (measured; the exact distance gives ``F/2 = 6.2828``).
* **PDE-based** (Sussman–Smereka–Osher ``ψ_τ = S(ψ0)(1 − |∇ψ|)``): a Hamilton–Jacobi
  equation needs upwinding (ENO/WENO, with a sub-cell fix near ``Σ``), i.e. the
  dissipative non-spectral operators the transport avoids, and tens of pseudo-steps to
  fill the profile's band (``≈ 3λ/(0.5h) = 30`` at ``λ = 5h``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from eulerian_vesicle.analysis.curvature import closest_points
from eulerian_vesicle.analysis.interpolation import LocalInterpolator
from eulerian_vesicle.numerics.fft import Transform
from eulerian_vesicle.numerics.grid import Grid

from .backend import REINITIALIZATION_METHODS as METHODS
from .backend import erf_profile

__all__ = ["METHODS", "reinitialize", "signed_distance"]

#: Degree of the local interpolant (odd; 5 → 6³ stencil, as the surface measurement).
INTERPOLATION_ORDER = 5

#: Nodes with ``|d| < REFINE_WIDTHS · λ`` get Newton-refined foot points; beyond,
#: ``g'(d) = e^{−d²/λ²} < 2e-3`` and the nearest-seed distance (error ``≲ h²/R``) is
#: kept.
REFINE_WIDTHS = 2.5

#: Distances beyond ``CAP_WIDTHS · λ`` are set to ``±CAP_WIDTHS · λ``: ``g`` differs from
#: its plateau there by ``2e-5 λ`` and its slope is ``1.2e-4`` (the crease this leaves).
CAP_WIDTHS = 3.0

#: Newton iterations of the foot points from the nearest seed (quadratic convergence
#: from within ``≈ h/2``).
REFINE_ITERATIONS = 3


def _node_points(grid: Grid, mask: np.ndarray, first: int = 0) -> np.ndarray:
    """Return the coordinates of the nodes ``mask`` selects; the mask's plane 0 is global plane ``first``.

    Coordinates are those of the global node (index mod ``N``), computed as a serial
    run computes them, so a slab's points are the serial run's bit for bit.
    """
    idx = list(np.nonzero(mask))
    idx[0] = np.mod(idx[0] + first, grid.shape[0])
    return np.stack([o + h * i for o, h, i in zip(grid.origin, grid.spacing, idx)], axis=1)


def _interface_nodes(rho: np.ndarray) -> np.ndarray:
    """Nodes with a neighbour (periodic, along an axis) of the other sign."""
    positive = rho > 0
    near = np.zeros(rho.shape, dtype=bool)
    for axis in range(rho.ndim):
        for shift in (1, -1):
            near |= positive != np.roll(positive, shift, axis=axis)
    return near


def _wrap(points: np.ndarray, grid: Grid) -> np.ndarray:
    """Coordinates in ``[0, L)`` per axis (the k-d tree's periodic box)."""
    lengths = np.asarray(grid.lengths)
    return np.mod(points - np.asarray(grid.origin), lengths)


def _newton_foot_points(
    interp: LocalInterpolator, y: np.ndarray, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Find the foot points of ``y`` on ``{ρ = 0}``, starting from ``x``.

    Newton on the Lagrange system of ``min |x − y|²`` s.t. ``ρ(x) = 0``:
    ``x − y + ℓ∇ρ(x) = 0``, ``ρ(x) = 0``.

    The Jacobian ``[[I + ℓ∇²ρ, ∇ρ], [∇ρᵀ, 0]]`` (Chopp 2001, Saye 2014) converges
    quadratically where the fixed-point projection contracts only by ``κd/(1 + κd)``
    (0.72 per iteration 10 cells outside the rim of the paper's disc).
    """
    f, g = interp.evaluate(x, 1)
    lam = np.einsum("mi,mi->m", y - x, g) / np.einsum("mi,mi->m", g, g)
    for _ in range(REFINE_ITERATIONS):
        f, g, hess = interp.evaluate(x, 2)
        m = len(y)
        jac = np.zeros((m, 4, 4))
        jac[:, :3, :3] = np.eye(3) + lam[:, None, None] * hess
        jac[:, :3, 3] = g
        jac[:, 3, :3] = g
        rhs = np.concatenate([x - y + lam[:, None] * g, f[:, None]], axis=1)
        step = np.linalg.solve(jac, -rhs[..., None])[..., 0]
        x = x + step[:, :3]
        lam = lam + step[:, 3]
    return x, lam


def _compiled_foot_points(interp: LocalInterpolator, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """:func:`_newton_foot_points` in one compiled pass (:mod:`levelset._reinit_kernels`); returns ``x``."""
    from . import _reinit_kernels

    out = np.array(x, dtype=float, order="C")
    _reinit_kernels.foot_points(*interp.stencil_tables(), np.ascontiguousarray(y, dtype=float), out,
                                REFINE_ITERATIONS)
    return out


#: Planes beyond the farthest seed a slab's nodes can need that its halo also holds: the
#: interpolant's reach (3 cells for the degree-5 stencil) and one cell for the seed
#: nodes' own distance from ``Σ``, plus one to spare (:func:`_slab_with_halo`).
HALO_MARGIN_CELLS = 5


def _slab_with_halo(grid: Grid, rho: np.ndarray, cap: float) -> tuple[np.ndarray, int, int]:
    """Return this process's slab of ρ with a halo, the global index of its first plane, and the halo.

    The halo reaches ``cap`` (the farthest foot point a node of the slab can have)
    plus :data:`HALO_MARGIN_CELLS`, so that every seed within ``cap`` of the slab's
    nodes, and every stencil the projection and the Newton steps evaluate, lies inside
    it.  Where slab and halo would cover the whole ring of planes, the block is the
    whole field (its first plane is 0; the own planes start at the slab's start).
    """
    d = grid.decomposition
    n, h = grid.shape[0], grid.spacing[0]
    x0 = d.real_slices(grid.shape)[0].start
    m = rho.shape[0]
    halo = int(np.ceil(cap / h)) + HALO_MARGIN_CELLS
    if m + 2 * halo >= n:
        return d.ring_planes(rho, 0, n, n), 0, x0
    return d.ring_planes(rho, x0 - halo, m + 2 * halo, n), x0 - halo, halo


def signed_distance(grid: Grid, rho: np.ndarray, refine_width: float, cap: float = np.inf) -> np.ndarray:
    """Return the signed distance (positive where ``ρ > 0``) to ``{ρ = 0}`` at every node.

    Parameters
    ----------
    grid : Grid
    rho : array, ``grid.local_shape``
        The indicator (any profile; only its zero level and sign are used); on a
        distributed grid this process's slab, whose halo :func:`_slab_with_halo` fetches.
    refine_width : float
        Nodes closer than this (a length) get Newton-refined foot points.
    cap : float
        Distances beyond ``cap`` are returned as ``±cap`` (the k-d tree prunes them);
        finite on a distributed grid (it sets the halo).

    Returns
    -------
    array
        ``d`` (a field without a zero level raises).

    Notes
    -----
    A Newton foot point is kept only where it is nearer than the seed it started
    from: the seed lies on ``Σ``, so its distance bounds the true one from above, and
    a node near a focal point or the medial surface, whose Newton iteration runs off
    to another part of ``Σ`` or diverges, keeps the seed's distance instead (at 32³ a
    node 1.2 λ inside an ellipsoid got 69 before; ``tests/test_levelset_reinit.py``).
    """
    rho = np.asarray(rho, float)
    d = grid.decomposition
    if d.distributed:
        if not np.isfinite(cap):
            raise ValueError("a distributed reinitialization needs a finite cap (the halo's reach)")
        block, first, halo = _slab_with_halo(grid, rho, cap)
    else:
        block, first, halo = rho, 0, 0
    whole = block.shape[0] == grid.shape[0]
    m = rho.shape[0]
    near = _interface_nodes(block)
    if not whole:  # seeds only where the block's rolled neighbours are real ones
        reach = int(np.ceil(cap / grid.spacing[0])) + 2
        keep = np.zeros(block.shape[0], dtype=bool)
        keep[halo - reach: halo + m + reach] = True
        near &= keep[:, None, None]
    if not d.max(float(near.any())):
        raise ValueError("the indicator has no zero level on the grid: nothing to reinitialize to")
    own = np.zeros(block.shape, dtype=bool)
    own[halo: halo + m] = True
    nodes = _node_points(grid, own, first)
    dist = np.full(nodes.shape[0], float(cap))
    if near.any():
        planes = None if whole else (first, grid.shape[0])
        interp = LocalInterpolator(block, grid.spacing, grid.origin, order=INTERPOLATION_ORDER, planes=planes)
        seeds, _ = closest_points(interp, _node_points(grid, near, first))
        lengths = np.asarray(grid.lengths)
        tree = cKDTree(_wrap(seeds, grid), boxsize=lengths)
        # the query is the largest part left once the foot points are compiled: threaded like the kernels
        import numba

        dist, nearest = tree.query(_wrap(nodes, grid), k=1, distance_upper_bound=cap,
                                   workers=numba.get_num_threads())
        dist[~np.isfinite(dist)] = cap
        refine = dist < refine_width
        y = nodes[refine]
        x = seeds[nearest[refine]]
        # minimum image of the seed relative to its node
        x = y + (np.mod(x - y + lengths / 2, lengths) - lengths / 2)
        x = _compiled_foot_points(interp, y, x)
        newton = np.sqrt(np.einsum("mi,mi->m", y - x, y - x))
        dist[refine] = np.minimum(newton, dist[refine])
    sign = np.where(rho.reshape(-1) > 0, 1.0, -1.0)
    return (sign * dist).reshape(rho.shape)


def reinitialize(
    grid: Grid, transform: Transform, rho: np.ndarray, profile_width: float, method: str = "closest-point"
) -> np.ndarray:
    """``g(d)`` of the signed distance ``d`` to ``{ρ = 0}`` (module docstring).

    Parameters
    ----------
    grid, transform
        The grid (the transform is unused by ``'closest-point'``; kept for methods that
        work in Fourier space).
    rho : array
        The indicator on the nodes.
    profile_width : float
        ``λ`` of ``g(d) = λ(√π/2) erf(d/λ)``.
    method : {'closest-point'}

    Returns
    -------
    array
        The reinitialized indicator on the nodes.
    """
    if method not in METHODS:
        raise ValueError(f"reinitialization method {method!r} is not one of {', '.join(METHODS)}")
    d = signed_distance(grid, rho, REFINE_WIDTHS * profile_width, CAP_WIDTHS * profile_width)
    return erf_profile(d, profile_width)
