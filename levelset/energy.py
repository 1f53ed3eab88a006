"""The averaged Helfrich energy of all level sets and its force on the fluid (paper §5).

Energy
------
Paper (5.2), by the co-area formula and regularized (:mod:`levelset.geometry`)::

    F(ρ) = ∫_Ω w(ρ) |∇ρ|_δ H²  dx,     H = −½ ∇·m,  m = ∇ρ/|∇ρ|_δ,

with ``w ≡ 1`` (the paper: every level counts) or a localization window
(:class:`~levelset.geometry.LocalizationWindow`, ``∫w = 1``).  By co-area
``F = ∫ w(c) (∫_{ρ=c} H² dS) dc``: each level contributes ``∫H² dS = 2E`` of that level
in the package's ``E(Σ) = ∫_Σ ½H² dS`` (``4π`` for any sphere).  So ``F`` is **twice**
the project's bending energy per level: with ``w ≡ 1`` it is ``2E`` summed over the
range of ρ values (``F ≈ 4π (ρ_max − ρ_min)`` for nested spheres), and with a window of
unit mass it is a weighted mean of ``2E`` over the levels ``|c| < a``, tending to
``2E(Σ)`` of ``Σ = {ρ = 0}`` as ``a → 0``.

First variation (derived for the discrete energy)
-------------------------------------------------
Let ``G_a`` be the spectral derivatives (odd wavenumbers, Nyquist zeroed: real skew
matrices, so ``D = −Gᵀ`` is the spectral divergence under ``⟨f, g⟩ = h³ Σ f g``), and
``M = (G_aG_bρ)`` the discrete Hessian.  The discrete energy is a pointwise function of
``(ρ, g = Gρ, M)``: ``F = ⟨1, w(ρ) a H²⟩`` with ``a = √(|g|² + δ²)``, ``m = g/a``,
``P = I − m⊗m`` and ``H = −tr(PM)/(2a)``.  Its partial derivatives are
``∂H/∂M = −P/(2a)`` and, using ``tr M − m·Mm = −2aH``,
``2aH ∂H/∂g = −2H² m + (2H/a) P M m``.  Summing by parts (``Gᵀ = −D``,
``(G_aG_b)ᵀ = G_aG_b``)::

    μ := δF/δρ = w'(ρ) a H² − D V − Σ_ab G_a G_b T_ab,
    V = w (−H² m + (2H/a) P ∇²ρ m),     T = w H P.

This is the **exact gradient of the discrete F** — ``dF/dt = ⟨μ, ρ_t⟩`` to round-off
for any grid function ``ρ_t`` (measured: 9–12 digits by extrapolated central differences) — and a
consistent discretization of the continuum variation.  (``P∇²ρ m = P∇a`` is the
tangential gradient of ``|∇ρ|_δ``.)  With a filter ``S`` it becomes ``Sμ``.

Force and its sign (the ledger decides)
---------------------------------------
Along the transport (5.1), ``ρ_t = −u·∇ρ``, ``dF/dt = −∫ μ ∇ρ·u``.  The fluid gains
``dEkin/dt = −ν∫|∇u|² + ∫f·u`` from a body force ``f``; the energy law (5.4),
``d/dt(Ekin + F) = −ν∫|∇u|²``, closes iff ``∫f·u = −dF/dt``, i.e.

    **f = μ ∇ρ = (δF/δρ) ∇ρ.**

Continuum limit.  For ``δ → 0`` and ``w ≡ 1``,
``μ = −∇·(H² n) − ∇·(|∇ρ|⁻¹ P ∇(|∇ρ| H))
= −Δ_ΣH − H(Δ_Σ|∇ρ|/|∇ρ| − 2|∇_Σ|∇ρ||²/|∇ρ|² + 2∂_n H) + 2H³``, and the bracket is
``4H² − 2K`` (it is the rate of ``2H`` along the foliation, whose normal speed is
``1/|∇ρ|``: ``2∂_nH = |∇ρ| Δ_Σ|∇ρ|⁻¹ + 4H² − 2K``; check on spheres ``ρ = R − r``:
``2∂_nH = 2/r² = 4H² − 2K``).  Hence

    ``μ = −(Δ_Σ H + 2H(H² − K))``,   ``f = −(Δ_Σ H + 2H(H² − K)) ∇ρ``,

which reproduces the paper's rate (5.3) ``dF/dt = ∫(Δ_ΣH + 2H(H² − K)) u·∇ρ`` with the
paper's ``n = ∇ρ/|∇ρ|, H = −½∇·n`` — but the body force that closes (5.4) carries a
**minus** sign: the text's ``+(Δ_ΣH + 2H(H² − K))∇ρ`` would double ``dF/dt`` instead of
cancelling it.  ``f`` is even in ρ (``H, Δ_ΣH`` and ``∇ρ`` all flip), so the sign does
not depend on which side is called inside.  A localized window gives, in the same
limit, ``μ = −w(ρ)(Δ_ΣH + 2H(H² − K))``: each level is carried by the flow, so its
``2E`` changes at the single-surface rate and the window only weights the levels
(the ``w'`` term cancels against the ``w'`` parts of the divergence).  For ``δ > 0``
the continuum variation is, exactly,
``μ_w = w μ_δ + δ² [w'H²/a − w' ∇ρ·∇(aH)/a³ − ∇·(w' H ∇ρ/a²)]`` with
``μ_δ = −Δ_Σ H + 2H³ − H(Δ_Σ a/a − 2|P∇a|²/a² + 2m·∇H)``, which tends to the forms
above as ``O(δ²/|∇ρ|²)`` where ``|∇ρ| ≫ δ`` — with a coefficient that contains
``w'' ∼ 1/a_w³`` for a window of half-width ``a_w``, so ``δ ≪ a_w`` matters
(measured ``∝ δ²`` in ``tests/test_levelset_energy.py``).  :func:`helfrich_potential`
evaluates the paper's form for comparison.

A sphere feels no net bending force: every level of a radial ρ is a sphere, scale
invariant, so ``μ`` vanishes as ``δ → 0``; for ``δ > 0`` it is a radial function, and
``μ∇ρ`` is a gradient the pressure absorbs.

Notes
-----
FFT count of :func:`bending_force` from ``ρ̂`` (a vector counts 3, the symmetric
``T`` 6): geometry 10 (``ρ``, ``∇ρ``, ``∇²ρ``), ``V̂`` 3, ``T̂`` 6, ``μ`` 1: **20**;
a filter adds 3 (the unfiltered ``∇ρ`` of the transport), plus 1 when localized.
The energy alone costs the 10 of the geometry.  At 64³ with two FFTW threads one
force takes 0.08–0.1 s on idle cores (one scalar FFT 1.3 ms, so the FFTs are about a
third; the rest is the pointwise tensor algebra), 0.2–0.5 s when the cores are shared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eulerian_vesicle.numerics import spectral
from eulerian_vesicle.numerics.fft import Transform
from eulerian_vesicle.numerics.grid import Grid

from .geometry import (
    LevelSetGeometry,
    LevelSetParameters,
    filter_symbol,
    level_set_geometry,
    surface_laplacian,
)

__all__ = [
    "BendingForce",
    "averaged_bending_energy",
    "bending_force",
    "helfrich_potential",
]


@dataclass(frozen=True)
class BendingForce:
    """The averaged (or localized) bending energy, its variation and its force.

    Attributes
    ----------
    energy : float
        ``F = ∫ w(ρ)|∇ρ|_δ H²`` (``2E`` per level, see the module docstring).
    potential : (*shape) array
        ``μ = δF/δρ``, the exact gradient of the discrete ``F``.
    force : (3, *shape) array
        ``f = μ ∇ρ``: the body force on the fluid, so that
        ``dF/dt = −∫ f·u`` along ``ρ_t = −u·∇ρ``.
    geometry : LevelSetGeometry
        The geometry it was computed from (for diagnostics).
    """

    energy: float
    potential: np.ndarray
    force: np.ndarray
    geometry: LevelSetGeometry


def _energy(grid: Grid, geometry: LevelSetGeometry, weight: np.ndarray | None) -> float:
    density = geometry.gradient_norm * geometry.mean_curvature**2
    if weight is not None:
        density = weight * density
    return float(spectral.integral(grid, density))


def averaged_bending_energy(
    grid: Grid, transform: Transform, rho_hat: np.ndarray, parameters: LevelSetParameters
) -> float:
    """``F(ρ) = ∫ w(ρ) |∇ρ|_δ H² dx`` (paper (5.2); ``2E`` per level).  10 FFTs."""
    geometry = level_set_geometry(grid, transform, rho_hat, parameters)
    window = parameters.localization
    return _energy(grid, geometry, None if window is None else window.weight(geometry.rho))


def bending_force(
    grid: Grid, transform: Transform, rho_hat: np.ndarray, parameters: LevelSetParameters
) -> BendingForce:
    """Energy, exact discrete variation ``μ = δF/δρ`` and force ``f = μ∇ρ``.

    Parameters
    ----------
    grid : Grid
    transform : Transform
    rho_hat : complex array, spectral shape
        ``ρ̂`` (positive inside).
    parameters : LevelSetParameters

    Returns
    -------
    BendingForce
        ``μ = w' a H² − D V + Σ_ab G_a G_b (−T_ab)`` (times ``S`` when filtered), with
        ``V = w(−H² m + (2H/a) P ∇²ρ m)`` and ``T = w H P``; ``f = μ ∇ρ`` with the
        unfiltered ``∇ρ`` that the transport uses.
    """
    geometry = level_set_geometry(grid, transform, rho_hat, parameters)
    a, m, H = geometry.gradient_norm, geometry.normal, geometry.mean_curvature
    window = parameters.localization
    if window is None:
        w = None
        wH = H
    else:
        w, w_prime = window.weight_and_derivative(geometry.rho)
        wH = w * H
    # V = ∂(w a H²)/∂(∇ρ) and −T = ∂(w a H²)/∂(∇²ρ), with ∇a = ∇²ρ m:
    hess_m = np.einsum("ij...,j...->i...", geometry.hessian, m)
    tangential = hess_m - m * np.einsum("i...,i...->...", m, hess_m)
    vector_hat = transform.forward(wH * (-H * m + (2.0 / a) * tangential))
    k = grid.k
    # μ̂ = −i k·V̂ + Σ_ab k_a k_b T̂_ab   (G_a ↔ i k_a, so −G_aG_b ↔ +k_a k_b)
    mu_hat = -1j * (k[0] * vector_hat[0] + k[1] * vector_hat[1] + k[2] * vector_hat[2])
    for i in range(3):
        for j in range(i, 3):
            t_ij = wH * ((1.0 if i == j else 0.0) - m[i] * m[j])
            mu_hat += (1.0 if i == j else 2.0) * (k[i] * k[j]) * transform.forward(t_ij)
    # the window's own dependence on ρ: pointwise, no FFT unless filtered
    w_prime_term = None if window is None else w_prime * a * H * H
    sigma = filter_symbol(grid, parameters)
    if sigma is None:
        mu = transform.backward(mu_hat)
        if w_prime_term is not None:
            mu += w_prime_term
        grad_rho = geometry.gradient
    else:
        if w_prime_term is not None:
            mu_hat += transform.forward(w_prime_term)
        mu = transform.backward(sigma * mu_hat)
        grad_rho = transform.backward(spectral.gradient(grid, rho_hat))
    return BendingForce(
        energy=_energy(grid, geometry, w),
        potential=mu,
        force=mu * grad_rho,
        geometry=geometry,
    )


def helfrich_potential(
    grid: Grid,
    transform: Transform,
    rho_hat: np.ndarray,
    parameters: LevelSetParameters,
    geometry: LevelSetGeometry | None = None,
    form: str = "divergence",
) -> np.ndarray:
    """Evaluate the paper's analytic form ``−w(ρ)(Δ_Σ H + 2H(H² − K))``, physical space.

    Built from the regularized ``H_δ``, ``K_δ`` and ``Δ_Σ`` (``form`` as in
    :func:`~levelset.geometry.surface_laplacian`).  It is the ``δ → 0`` limit of
    ``δF/δρ`` (module docstring), not the exact variation of the discrete ``F``
    (:func:`bending_force`); where ``|∇ρ| ≫ δ`` the two differ by ``O(δ²)`` plus the
    discretization error.  A diagnostic: ``Δ_Σ H`` differentiates ``H_δ`` over the
    whole box, including its peaks ``≈ |Δρ|/(2δ)`` at the critical points of ρ, which
    must be resolved (``δ ≳ |∇²ρ| h`` there) for the result to mean anything.

    Parameters
    ----------
    grid, transform, rho_hat, parameters
        As for :func:`bending_force`.
    geometry : LevelSetGeometry, optional
        Saves its 10 FFTs.  The rest costs 8 (``Ĥ`` 1, ``Δ_Σ H`` 7) in divergence form.
    form : {'divergence', 'expanded'}
    """
    if geometry is None:
        geometry = level_set_geometry(grid, transform, rho_hat, parameters)
    H = geometry.mean_curvature
    K = geometry.gaussian_curvature
    lap_H = surface_laplacian(grid, transform, geometry, transform.forward(H), form=form)
    out = -(lap_H + 2.0 * H * (H * H - K))
    if parameters.localization is not None:
        out = parameters.localization.weight(geometry.rho) * out
    return out
