"""Compiled pointwise passes of the phase-field functionals (numba; :mod:`phasefield.functional`).

:func:`phasefield.functional.functional_terms` needs, from ``φ`` and ``Δφ`` on the
nodes, the curvature ``W``, the variations ``S_ε'`` and ``V'`` and four integrals, then
``G_ε' = (ε/c₀)(ΔW − W ∂_φW)`` from ``ΔW``.  Written with numpy that is some twenty
passes over the grid (each intermediate, ``φ² − 1``, ``W``, the products, a temporary);
here it is two, threaded over the first axis, each writing its outputs once:

* :func:`terms_pass`: ``W``, ``S_ε'``, ``V'`` and the per-plane sums of ``φΔφ``,
  ``(φ² − 1)²``, ``W²`` and ``g(φ)``;
* :func:`variation_pass`: ``G_ε'`` in place of ``ΔW``;
* :func:`projection_sums`: the nodal sums the constraint projection's Newton iterations
  need at ``φ + c_V a_V + c_S a_S`` without forming it (:mod:`phasefield.backend`);
* :func:`shifted`: that field, once the iterations have converged.

The formulas are those of :mod:`phasefield.functional` (equation numbers there), with
``ε``, ``κ``, ``c₀``, ``c₁`` passed in.
"""

from __future__ import annotations

import numba as nb

__all__ = ["terms_pass", "variation_pass", "projection_sums", "shifted", "TERM_SUMS", "PROJECTION_SUMS"]

_JIT = {"parallel": True, "cache": True, "fastmath": {"reassoc", "contract"}, "nogil": True}

#: Per-plane sums of :func:`terms_pass`: ``Σ φΔφ``, ``Σ (φ² − 1)²``, ``Σ W²``, ``Σ g(φ)``.
TERM_SUMS = 4


@nb.njit(**_JIT)
def terms_pass(phi, lap, eps, kappa, c1, interface_volume, store_w, w_out, sp_out, vp_out,
               acc):  # pragma: no cover
    """Compute the curvature ``W``, the variations ``S'`` and ``V'`` and the per-plane sums.

    ``W = Δφ − (φ² − 1)φ/ε² − 2κ(φ² − 1)/ε``, ``S' = (−εΔφ + (φ² − 1)φ/ε)/c₁``,
    ``V' = 3(1 − φ²)/2`` (or 1, ``interface_volume`` false) and the sums of
    :data:`TERM_SUMS` per plane ``i`` in ``acc[i]`` (``g = (3φ − φ³)/2`` or ``φ``).
    ``W`` is written only with ``store_w`` (its sum ``Σ W²`` always).
    """
    nx, ny, nz = phi.shape
    inv_e2 = 1.0 / (eps * eps)
    for i in nb.prange(nx):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for j in range(ny):
            for ell in range(nz):
                p = phi[i, j, ell]
                lp = lap[i, j, ell]
                well = p * p - 1.0
                w = lp - well * p * inv_e2 - (2.0 / eps) * kappa * well
                if store_w:
                    w_out[i, j, ell] = w
                sp_out[i, j, ell] = (-eps * lp + well * p / eps) / c1
                if interface_volume:
                    vp_out[i, j, ell] = -1.5 * well
                    s3 += 0.5 * p * (3.0 - p * p)
                else:
                    s3 += p
                s0 += p * lp
                s1 += well * well
                s2 += w * w
        acc[i, 0] = s0
        acc[i, 1] = s1
        acc[i, 2] = s2
        acc[i, 3] = s3


@nb.njit(**_JIT)
def variation_pass(phi, w, lap_w, eps, kappa, c0):  # pragma: no cover
    """``lap_w ← (ε/c₀)(ΔW − [(3φ² − 1)/ε² + 4κφ/ε] W)``: the bending variation ``G_ε'``."""
    nx, ny, nz = phi.shape
    inv_e2 = 1.0 / (eps * eps)
    scale = eps / c0
    for i in nb.prange(nx):
        for j in range(ny):
            for ell in range(nz):
                p = phi[i, j, ell]
                slope = (3.0 * p * p - 1.0) * inv_e2 + (4.0 / eps) * kappa * p
                lap_w[i, j, ell] = scale * (lap_w[i, j, ell] - slope * w[i, j, ell])


#: Per-plane sums of :func:`projection_sums`: ``Σ (φ_c² − 1)²``, ``Σ g(φ_c)``,
#: ``Σ (φ_c³ − φ_c) a_V``, ``Σ (φ_c³ − φ_c) a_S``, ``Σ g'(φ_c) a_V``, ``Σ g'(φ_c) a_S``.
PROJECTION_SUMS = 6


@nb.njit(**_JIT)
def projection_sums(phi, a_v, a_s, c_v, c_s, interface_volume, acc):  # pragma: no cover
    """Sum what ``S_ε``, ``V`` and their slopes need at ``φ_c = φ + c_V a_V + c_S a_S``.

    ``φ_c`` is not stored; ``g = (3φ − φ³)/2``, ``g' = 3(1 − φ²)/2`` (or ``g = φ``,
    ``g' = 1``, ``interface_volume`` false).  Sums of :data:`PROJECTION_SUMS` per plane.
    """
    nx, ny, nz = phi.shape
    for i in nb.prange(nx):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        s4 = 0.0
        s5 = 0.0
        for j in range(ny):
            for ell in range(nz):
                av = a_v[i, j, ell]
                as_ = a_s[i, j, ell]
                p = phi[i, j, ell] + c_v * av + c_s * as_
                well = p * p - 1.0
                s0 += well * well
                cubic = well * p
                s2 += cubic * av
                s3 += cubic * as_
                if interface_volume:
                    s1 += 0.5 * p * (3.0 - p * p)
                    slope = -1.5 * well
                    s4 += slope * av
                    s5 += slope * as_
                else:
                    s1 += p
                    s4 += av
                    s5 += as_
        acc[i, 0] = s0
        acc[i, 1] = s1
        acc[i, 2] = s2
        acc[i, 3] = s3
        acc[i, 4] = s4
        acc[i, 5] = s5


@nb.njit(**_JIT)
def shifted(phi, a_v, a_s, c_v, c_s, out):  # pragma: no cover
    """``out = φ + c_V a_V + c_S a_S`` (works on spectra too: the arrays may be complex)."""
    nx, ny, nz = phi.shape
    for i in nb.prange(nx):
        for j in range(ny):
            for ell in range(nz):
                out[i, j, ell] = phi[i, j, ell] + c_v * a_v[i, j, ell] + c_s * a_s[i, j, ell]
