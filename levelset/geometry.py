"""Geometry of all level sets of ρ on the spectral grid: n, H, K and Δ_Σ.

Conventions (docs/conventions.md, "Level set"; paper §1 and §5)
------------------------------------------------------------
The indicator ρ is **positive inside**, so ``∇ρ`` points inward.  As in paper §5 the
normal is ``n = ∇ρ/|∇ρ|`` (inward) and ``H = −½ ∇·n`` (1.3).  A sphere ``ρ = R − r``
then has ``n = −r̂``, ``∇·n = −2/r`` and **``H = +1/R``**: convex shapes have positive
``H = (k1 + k2)/2``.  Under ``ρ → −ρ`` both ``n`` and ``H`` flip; every other quantity
here (``K``, ``Δ_Σ``, ``H²``) is even in ρ.

* ``H = −½∇·n = −(Δρ − n·∇²ρ·n) / (2|∇ρ|)`` (expand the divergence; ``∇|∇ρ| = ∇²ρ n``).
* ``K = ∇ρᵀ adj(∇²ρ) ∇ρ / |∇ρ|⁴``, the Gaussian curvature of the level sets
  (``1/R²`` on a sphere, ``0`` on a cylinder).
* Surface Laplacian, the corrected form (docs/conventions.md) of the paper's §1 formula:
  ``Δ_Σ f = Δf − (∇·n)(n·∇f) − n·∇²f·n = Δf + 2H n·∇f − n·∇²f·n``
  (check: ``Δ_Σ r = 2/r − 2/r − 0 = 0`` on spheres).
* Its divergence form ``|∇ρ| Δ_Σ f = ∇·(|∇ρ| P ∇f)``, ``P = I − n⊗n``.  Proof:
  ``∇·(P∇f) = Δf − (∇·n)(n·∇f) − n·∇²f·n − (n·∇n)·∇f`` and ``|∇ρ|(n·∇n) = P∇|∇ρ|``,
  so the extra ``∇|∇ρ|·P∇f`` cancels the last term.  ``|∇ρ|Δ_Σ = ∇·A∇`` with ``A``
  symmetric is Prop. 5.1 (``∫|∇ρ|(Δ_Σ f) g = ∫|∇ρ| f Δ_Σ g``) in a form that survives
  discretization: the spectral divergence is minus the adjoint of the spectral
  gradient (real, skew, Nyquist zeroed), so the discrete operator is a symmetric
  matrix and Prop. 5.1 holds to round-off.

Regularization (named: :attr:`LevelSetParameters.gradient_regularization`, ``δ``)
---------------------------------------------------------------------------------
A smooth periodic ρ always has critical points (at least its maximum and minimum),
where ``n`` is undefined and ``H`` blows up.  Everywhere ``|∇ρ|`` becomes
``|∇ρ|_δ = √(|∇ρ|² + δ²)`` and ``n`` becomes ``m = ∇ρ/|∇ρ|_δ`` (``|m| < 1``):
``H_δ = −½∇·m = −(Δρ − m·∇²ρ·m)/(2|∇ρ|_δ)``, ``K_δ = ∇ρᵀ adj(∇²ρ)∇ρ / |∇ρ|_δ⁴`` and
``|∇ρ|_δ Δ_Σ f = ∇·(|∇ρ|_δ (I − m⊗m)∇f) = |∇ρ|_δ (Δf − (∇·m)(m·∇f) − m·∇²f·m)`` (both
identities hold exactly for ``δ > 0``, since ``∇|∇ρ|_δ = ∇²ρ m``).  For ``ρ = g(d)``
with ``d`` a distance, ``ψ = g'/√(g'² + δ²)``: ``H_δ = ψ H − ½ψ'(d)`` and
``K_δ = ψ⁴ K`` (tested), so where ``|∇ρ| ≫ δ`` the bias is ``O(δ²/|∇ρ|²)``; where
``|∇ρ| ≲ δ`` the geometry is damped, with peaks ``H_δ ≈ −Δρ/(2δ)`` on the scale
``δ/|∇²ρ|`` around each critical point.

Filter (named: :attr:`LevelSetParameters.filter`)
-------------------------------------------------
Optionally the geometry is that of ``Sρ``, with ``S`` the exponential filter
``σ(k) = Π_a exp(−α (|n_a|/(N_a/2))^p)``, default ``α = p = 36`` (Hou & Li, J. Comput.
Phys. 226, 2007).  It is for indicators with kinks (a raw signed distance on a periodic
box, whose geometry it turns from non-convergent into ``≈ O(N⁻²)``); smooth ρ needs
none.  ``S`` is real, even and diagonal in Fourier space, hence a symmetric matrix, so
energies of ``Sρ`` keep an exact discrete variation (:mod:`levelset.energy`).

Notes
-----
Derivatives are spectral (:mod:`eulerian_vesicle.numerics.spectral`, odd wavenumbers with the
Nyquist mode zeroed, second derivatives as compositions of first ones), products are
pointwise in physical space and nothing is dealiased: the fields are non-polynomial
in ρ (a 2/3 rule removes no aliasing exactly), and the discrete identities the energy
needs (``D = −Gᵀ``) hold for plain pseudo-spectral products.

``H`` and ``K`` are evaluated pointwise from the spectral ``∇ρ`` and ``∇²ρ`` rather
than as a spectral divergence of ``m``: ``m`` turns from ``∇ρ/δ`` into a unit vector
where ``|∇ρ| ≈ δ``, often within a cell, and differentiating it spreads that
transition over the box as Gibbs noise (on an erf-profiled sphere at 64³ the
divergence of ``m`` gave ``|H − 1/r| ≈ 0.3`` at the membrane, the pointwise form
``2e-8``).  The divergence form of ``Δ_Σ`` differentiates ``|∇ρ|_δ P``, which has a
rounded cone of radius ``δ/|∇²ρ|`` at each critical point; it is exactly symmetric
but converges only once those are resolved, whereas the expanded form is polluted
only through ``H`` (compare them in ``tests/test_levelset_geometry.py``).

FFT counts (a vector counts 3, from ``ρ̂``): :func:`level_set_geometry` 10 backward
(``ρ`` 1, ``∇ρ`` 3, ``∇²ρ`` 6), with ``H`` and ``K`` pointwise;
:func:`weighted_surface_laplacian` 7; :func:`surface_laplacian` 7 (divergence) or
9 (expanded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eulerian_vesicle.numerics import spectral
from eulerian_vesicle.numerics.fft import Transform
from eulerian_vesicle.numerics.grid import Grid

from .config import FILTERS

__all__ = [
    "LocalizationWindow",
    "LevelSetParameters",
    "LevelSetGeometry",
    "FILTERS",
    "filter_symbol",
    "regularized_gradient_norm",
    "level_set_geometry",
    "hessian",
    "surface_laplacian",
    "weighted_surface_laplacian",
]


@dataclass(frozen=True)
class LocalizationWindow:
    """A smoothed delta ``w(s)`` of unit mass that selects the levels ``|ρ| < half_width``.

    ``w(s) = (c_p/a) cos^{2p}(π s/(2a))`` for ``|s| < a``, zero outside, with
    ``a = half_width``, ``p = power`` and ``c_p = (2p)!! / (2 (2p − 1)!!)`` so that
    ``∫ w = 1``; ``p = 1`` is Peskin's ``(1 + cos(π s/a))/(2a)``.  ``w ∈ C^{2p−1}``.

    Parameters
    ----------
    half_width : float
        ``a > 0``, in units of ρ (a length when ρ is a signed distance).  The force
        differentiates ``w(ρ)`` twice spectrally, so the support ``2a/|∇ρ|`` must span
        many cells: ≳ 15 for 1e-3 accuracy in the measurements below.
    power : int
        ``p ≥ 1``.  Default 3 (``C⁵``).  Measured on nested spheres, whose exact
        localized force vanishes (``max |μ|`` at N = 64, 96, 128, half-width 0.4, against
        ``|μ| ≈ 30`` on an oblate shape of the same size): ``p = 1`` stays at ``≈ 1``
        (a grid-scale residual that does not converge), ``p = 2``: 8.6e-2, 3.7e-2,
        2.0e-2 (``≈ N⁻²``), ``p = 3``: 8.1e-1, 2.1e-3, 6.3e-4, ``p = 4``: 3.7, 2.8e-2,
        3.9e-4.  Larger ``p`` narrows the effective width
        (``cos^{2p} ≈ exp(−p π² t²/4)``) and needs more cells before it pays off.

    Notes
    -----
    By the co-area formula ``∫_Ω w(ρ)|∇ρ| H² = ∫ w(c) (∫_{ρ=c} H² dS) dc``, a weighted
    mean over the levels ``|c| < a`` of ``∫ H² dS = 2E`` (the package's ``E = ∫½H²``); as
    ``a → 0`` it tends to ``2E(Σ)`` of the zero level ``Σ = {ρ = 0}``.
    """

    half_width: float
    power: int = 3

    def __post_init__(self) -> None:
        if not (self.half_width > 0 and math.isfinite(self.half_width)):
            raise ValueError(f"LocalizationWindow.half_width must be positive, got {self.half_width!r}")
        if int(self.power) != self.power or self.power < 1:
            raise ValueError(f"LocalizationWindow.power must be an integer >= 1, got {self.power!r}")

    @property
    def normalization(self) -> float:
        """``c_p = 1/∫_{-1}^{1} cos^{2p}(π t/2) dt = (2p)!! / (2 (2p − 1)!!)``."""
        ratio = 1.0
        for j in range(1, int(self.power) + 1):
            ratio *= (2 * j) / (2 * j - 1)
        return 0.5 * ratio

    def weight(self, s: np.ndarray) -> np.ndarray:
        """``w(s)``."""
        return self.weight_and_derivative(s)[0]

    def weight_derivative(self, s: np.ndarray) -> np.ndarray:
        """``w'(s) = −(c_p/a)(π p/a) cos^{2p−1}(θ) sin θ``, ``θ = π s/(2a)``."""
        return self.weight_and_derivative(s)[1]

    def weight_and_derivative(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(w(s), w'(s))`` in one pass (evaluated on the support only)."""
        a, p = float(self.half_width), int(self.power)
        s = np.asarray(s, float)
        w = np.zeros(s.shape)
        dw = np.zeros(s.shape)
        inside = np.abs(s) < a
        theta = (0.5 * np.pi / a) * s[inside]
        cos = np.cos(theta)
        cos_odd = cos.copy()  # cos^{2p−1} by repeated multiplication (no pow)
        cos_sq = cos * cos
        for _ in range(p - 1):
            cos_odd *= cos_sq
        c = self.normalization / a
        w[inside] = c * cos_odd * cos
        dw[inside] = -c * (np.pi * p / a) * cos_odd * np.sin(theta)
        return w, dw


@dataclass(frozen=True)
class LevelSetParameters:
    """Numerical choices of the level-set geometry and energy.

    Parameters
    ----------
    gradient_regularization : float
        ``δ ≥ 0`` in ``|∇ρ|_δ = √(|∇ρ|² + δ²)``, in units of ``|∇ρ|`` (``1`` for a
        signed distance).  Default ``0.1``.  The energy law holds for every ``δ``
        (the force is the exact variation of the regularized energy); ``δ`` decides
        what the energy measures and whether its force is resolved.  At a membrane
        with ``|∇ρ| ≈ 1`` it biases ``H²`` by ``≈ δ²`` (``1e-2`` relative at the
        default).  The paper's all-level energy differentiates the peaks of ``H_δ`` at
        the critical points of ρ, which need ``δ ≳ |∇²ρ| h`` (about ``0.1`` for
        ``|∇²ρ| ≈ 1`` at 64³); the localized energy never sees them, and ``δ = 1e-2``
        suits it (bias ``5e-5`` on a sphere).  ``δ = 0`` is allowed only where ``∇ρ``
        has no zeros on the grid.
    filter : {'none', 'exponential'}
        Spectral filter applied to ``ρ̂`` before any geometry (see module notes).
        Default ``'none'``: the indicators the backend carries are smooth; the filter
        is for kinked input such as a raw periodic signed distance.
    filter_strength : float
        ``α`` of the exponential filter (36 ≈ −ln ε_machine, Hou–Li).
    filter_order : int
        ``p`` of the exponential filter (36, Hou–Li).
    localization : LocalizationWindow or None
        ``None`` (default): the paper's averaged energy (5.2) over **all** levels.
        A window ``w``: the localized energy ``∫ w(ρ) |∇ρ|_δ H²``.
    """

    gradient_regularization: float = 0.1
    filter: str = "none"
    filter_strength: float = 36.0
    filter_order: int = 36
    localization: LocalizationWindow | None = None

    def __post_init__(self) -> None:
        if not (self.gradient_regularization >= 0 and math.isfinite(self.gradient_regularization)):
            raise ValueError(
                "LevelSetParameters.gradient_regularization must be finite and >= 0, "
                f"got {self.gradient_regularization!r}"
            )
        if self.filter not in FILTERS:
            raise ValueError(f"LevelSetParameters.filter={self.filter!r} is not one of {', '.join(FILTERS)}")
        if not self.filter_strength > 0:
            raise ValueError(f"LevelSetParameters.filter_strength must be > 0, got {self.filter_strength!r}")
        if int(self.filter_order) != self.filter_order or self.filter_order < 2:
            raise ValueError(
                f"LevelSetParameters.filter_order must be an integer >= 2, got {self.filter_order!r}"
            )
        if self.localization is not None and not isinstance(self.localization, LocalizationWindow):
            raise TypeError("LevelSetParameters.localization must be a LocalizationWindow or None")


@dataclass(frozen=True)
class LevelSetGeometry:
    """First-order geometry of the level sets of (the filtered) ρ, physical space.

    Attributes
    ----------
    rho_hat : complex array, spectral shape
        The coefficients the geometry was computed from (``Sρ̂`` when filtered).
    rho : (*shape) array
        ``ρ`` (filtered) in physical space.
    gradient : (3, *shape) array
        ``∇ρ``.
    gradient_norm : (*shape) array
        ``|∇ρ|_δ = √(|∇ρ|² + δ²)``.
    normal : (3, *shape) array
        ``m = ∇ρ/|∇ρ|_δ`` (the inward unit normal where ``|∇ρ| ≫ δ``).
    hessian : (3, 3, *shape) array
        ``∇²ρ`` (symmetric).
    mean_curvature : (*shape) array
        ``H_δ = −tr(P ∇²ρ) / (2|∇ρ|_δ)`` ``= −½∇·m`` (``+1/R`` on a sphere).
    gaussian_curvature : (*shape) array
        ``K_δ = ∇ρᵀ adj(∇²ρ) ∇ρ / |∇ρ|_δ⁴`` (``1/R²`` on a sphere).
    regularization : float
        The ``δ`` used.
    """

    rho_hat: np.ndarray
    rho: np.ndarray
    gradient: np.ndarray
    gradient_norm: np.ndarray
    normal: np.ndarray
    hessian: np.ndarray
    mean_curvature: np.ndarray
    gaussian_curvature: np.ndarray
    regularization: float


def filter_symbol(grid: Grid, parameters: LevelSetParameters) -> np.ndarray | None:
    """Return the filter's Fourier multiplier ``σ(k)`` (spectral shape), or ``None``.

    ``σ = Π_a exp(−α (|n_a| / (N_a/2))^p)`` with integer mode numbers ``n_a``.
    """
    if parameters.filter == "none":
        return None
    alpha, p = float(parameters.filter_strength), int(parameters.filter_order)
    sigma = np.ones(grid.local_spectral_shape)
    for a in range(grid.ndim):
        modes = np.abs(grid.k_full[a]) * grid.lengths[a] / (2 * np.pi)
        sigma = sigma * np.exp(-alpha * (modes / (grid.shape[a] / 2)) ** p)
    return sigma


def regularized_gradient_norm(gradient: np.ndarray, regularization: float) -> np.ndarray:
    """``|∇ρ|_δ = √(|∇ρ|² + δ²)`` of a physical gradient ``(ndim, *shape)``."""
    return np.sqrt(np.einsum("i...,i...->...", gradient, gradient) + float(regularization) ** 2)


def level_set_geometry(
    grid: Grid, transform: Transform, rho_hat: np.ndarray, parameters: LevelSetParameters
) -> LevelSetGeometry:
    """``∇ρ``, ``∇²ρ``, ``|∇ρ|_δ``, ``m``, ``H`` and ``K`` of (the filtered) ρ.

    Parameters
    ----------
    grid : Grid
        A 3D grid.
    transform : Transform
        FFTs on ``grid.shape``.
    rho_hat : complex array, spectral shape
        ``ρ̂`` (positive inside).
    parameters : LevelSetParameters

    Returns
    -------
    LevelSetGeometry
        Costs 10 backward FFTs (``ρ`` 1, ``∇ρ`` 3, ``∇²ρ`` 6).

    Notes
    -----
    ``H`` is evaluated pointwise, ``H_δ = −(Δρ − m·∇²ρ·m)/(2|∇ρ|_δ)``, which equals
    ``−½∇·m`` identically in the continuum for every ``δ`` (``∇|∇ρ|_δ = ∇²ρ m``), rather
    than by a spectral divergence of ``m``: ``m`` turns from ``∇ρ/δ`` into a unit
    vector where ``|∇ρ| ≈ δ``, often over less than a cell, and differentiating it
    spectrally spreads that unresolved transition over the whole box as Gibbs noise.
    This way only ρ is differentiated, so ``H`` and ``K`` are as accurate as the
    spectral derivatives of ρ wherever ``|∇ρ| ≫ δ``.
    """
    if grid.ndim != 3:
        raise ValueError("level_set_geometry is defined for 3D grids")
    sigma = filter_symbol(grid, parameters)
    if sigma is not None:
        rho_hat = sigma * rho_hat
    rho = transform.backward(rho_hat)
    grad = transform.backward(spectral.gradient(grid, rho_hat))
    hess = hessian(grid, transform, rho_hat)
    delta = float(parameters.gradient_regularization)
    norm = regularized_gradient_norm(grad, delta)
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = grad / norm
        inv_norm = 1.0 / norm
    if not np.all(np.isfinite(inv_norm)):
        raise FloatingPointError("∇ρ vanishes on the grid and gradient_regularization = 0: choose δ > 0")
    lap = hess[0, 0] + hess[1, 1] + hess[2, 2]
    mm_hess = np.einsum("i...,ij...,j...->...", normal, hess, normal)
    H = -0.5 * (lap - mm_hess) * inv_norm
    K = _adjugate_quadratic_form(hess, grad) * inv_norm**4
    return LevelSetGeometry(
        rho_hat=rho_hat, rho=rho, gradient=grad, gradient_norm=norm, normal=normal, hessian=hess,
        mean_curvature=H, gaussian_curvature=K, regularization=delta,
    )


def hessian(grid: Grid, transform: Transform, f_hat: np.ndarray) -> np.ndarray:
    """``∇²f`` as a symmetric ``(3, 3, *shape)`` physical array (6 backward FFTs).

    Each entry is ``∂_a ∂_b`` with the odd-derivative wavenumbers (Nyquist zeroed): the
    composition of two spectral gradients, so that ``Σ_ab ⟨X_ab, ∂_a∂_b f⟩`` has the
    discrete adjoint ``Σ_ab ∂_a∂_b X_ab`` used by :mod:`levelset.energy`.
    """
    d = grid.ndim
    out = np.empty((d, d) + tuple(grid.local_shape))
    for a in range(d):
        for b in range(a, d):
            out[a, b] = transform.backward(-grid.k[a] * grid.k[b] * f_hat)
            if b != a:
                out[b, a] = out[a, b]
    return out


def _adjugate_quadratic_form(hess: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``vᵀ adj(M) v`` for a symmetric 3×3 field ``M`` and a vector field ``v``."""
    m = hess
    adj = {
        (0, 0): m[1, 1] * m[2, 2] - m[1, 2] ** 2,
        (1, 1): m[0, 0] * m[2, 2] - m[0, 2] ** 2,
        (2, 2): m[0, 0] * m[1, 1] - m[0, 1] ** 2,
        (0, 1): m[0, 2] * m[1, 2] - m[0, 1] * m[2, 2],
        (0, 2): m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1],
        (1, 2): m[0, 1] * m[0, 2] - m[0, 0] * m[1, 2],
    }
    out = np.zeros(v.shape[1:])
    for (a, b), val in adj.items():
        out += (1.0 if a == b else 2.0) * v[a] * v[b] * val
    return out


def weighted_surface_laplacian(
    grid: Grid, transform: Transform, geometry: LevelSetGeometry, f_hat: np.ndarray
) -> np.ndarray:
    """``|∇ρ|_δ Δ_Σ f = ∇·(|∇ρ|_δ ∇f − (∇ρ·∇f) ∇ρ / |∇ρ|_δ)``, physical space.

    The divergence form: a symmetric discrete operator (Prop. 5.1 to round-off) and
    ``−∫ g ∇·(A∇f) = ∫ ∇g·A∇f``.  7 FFTs.
    """
    grad_f = transform.backward(spectral.gradient(grid, f_hat))
    m = geometry.normal
    m_dot = np.einsum("i...,i...->...", m, grad_f)
    flux = geometry.gradient_norm * (grad_f - m * m_dot)
    return transform.backward(spectral.divergence(grid, transform.forward(flux)))


def surface_laplacian(
    grid: Grid,
    transform: Transform,
    geometry: LevelSetGeometry,
    f_hat: np.ndarray,
    form: str = "divergence",
) -> np.ndarray:
    """``Δ_Σ f`` on the level sets of ρ, physical space.

    Parameters
    ----------
    grid, transform, geometry
        As returned by :func:`level_set_geometry`.
    f_hat : complex array, spectral shape
        ``f̂``.
    form : {'divergence', 'expanded'}
        ``'divergence'`` (default, 7 FFTs): :func:`weighted_surface_laplacian`
        divided by ``|∇ρ|_δ``.  ``'expanded'`` (9 FFTs): the
        ``Δf + 2H m·∇f − m·∇²f·m`` (with ``2H = −∇·m``), pointwise from the spectral
        gradient and Hessian of ``f``; equal to the divergence form in the continuum,
        not a symmetric discrete operator.
    """
    if form == "divergence":
        return weighted_surface_laplacian(grid, transform, geometry, f_hat) / geometry.gradient_norm
    if form == "expanded":
        m = geometry.normal
        grad_f = transform.backward(spectral.gradient(grid, f_hat))
        hess = hessian(grid, transform, f_hat)
        lap = sum(hess[a, a] for a in range(grid.ndim))
        mm_hess = np.einsum("i...,ij...,j...->...", m, hess, m)
        m_grad = np.einsum("i...,i...->...", m, grad_f)
        return lap + 2.0 * geometry.mean_curvature * m_grad - mm_hess
    raise ValueError(f"surface_laplacian form={form!r} is not one of divergence, expanded")
