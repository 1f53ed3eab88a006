"""Phase-field energies of a vesicle and their first variations.

Du, Liu, Ryham & Wang, Physica D 238 (2009), §2, with docs/phasefield.md's conventions:
``φ ≈ +1`` inside the vesicle, ``φ ≈ −1`` outside, interface width ``ε``,
spontaneous curvature ``κ`` (the bending modulus ``κ0`` is 1)::

    W(φ)   = Δφ − (φ² − 1)φ/ε² − 2κ(φ² − 1)/ε
    G_ε(φ) = (1/c0) ∫ (ε/2) W² dx,                          c0 = 8√2/3    (2.1)
    S_ε(φ) = (1/c1) ∫ (ε/2)|∇φ|² + (φ² − 1)²/(4ε) dx,       c1 = 2√2/3
    V(φ)   = ∫ g(φ) dx,  g(φ) = (3φ − φ³)/2        (enclosed volume = (V + |Ω|)/2)

(``g = φ``, the paper's ``V = ∫φ``, is kept as the ``"bulk"`` volume functional, see
below), and the Euler–Lagrange operators ``∫ E'(φ) v dx = d/ds E(φ + s v)|_{s=0}`` (the
definition after (2.1)), for ``κ`` independent of ``φ``::

    G_ε'(φ) = (ε/c0) [ΔW − ((3φ² − 1)/ε² + 4κφ/ε) W]
    S_ε'(φ) = (1/c1) [−εΔφ + (φ³ − φ)/ε]
    V'(φ)   = g'(φ) = 3(1 − φ²)/2        (1 for the bulk functional)

Why ``g``: a multiplier or penalty ``λ`` on ``V`` adds ``λ V'`` to the chemical
potential.  With ``V' = 1`` it acts in the bulk too and shifts both bulk phases by
``δ ≈ −λ c0 ε³/4``, which the whole box turns into a change of the *enclosed* volume
(``∫φ`` can be held to round-off while the vesicle inflates).  ``g'(±1) = 0`` confines
the variation to the interface, ``g(±1) = ±1`` keeps ``(V + |Ω|)/2`` the enclosed
volume, and ``g`` odd keeps the flat-interface bias zero.  For the tanh profile the
curvature bias of the enclosed volume is ``4 I_g ε² ∫H dS`` with
``I_g = ∫_0^∞ (1 − g(tanh s)) s ds``: ``π²/24`` for ``g = φ`` and ``(π²/6 − 1)/4`` for the
cubic (2.6 times smaller).

Derivation: ``δW = Δv − (3φ² − 1)v/ε² − 4κφ v/ε``, so
``δG_ε = (ε/c0) ∫ W δW`` and ``Δ`` is moved onto ``W`` (self-adjoint on the periodic
box).  ``κ`` enters ``W`` algebraically, so the same formula holds for a prescribed
field ``κ(x)`` with no extra term; only a ``κ`` that itself depends on ``φ`` (e.g.
one carried by the membrane) would add ``−(2/ε)(φ² − 1) (∂κ/∂φ) v`` to ``δW``.

Normalization: for ``φ = tanh(d/(√2ε))`` with ``d`` the signed distance (positive
inside), ``φ''(d) = (φ³ − φ)/ε²`` and ``|∇d| = 1`` give exactly
``W = φ'(d) (Δd + 2√2 κ)`` and ``(ε/2)|∇φ|² = (φ² − 1)²/(4ε)``.  With ``Δd = −2H``
on the level sets (``H = (k1 + k2)/2 > 0`` on a sphere) and ``∫ φ'² dd = 2√2/(3ε)``,
``S_ε → area`` and ``G_ε → ∫ ½ (H − √2 κ)² dS`` as ``ε → 0``.  Note the ``√2``: the
sharp-limit spontaneous curvature of (2.1) is ``√2 κ``, not the ``κ`` of (1.2)
(``tests/test_phasefield_functional.py`` checks it on spheres).

Notes
-----
Discretization.  On the ``N³`` periodic grid, with ``Δ_h = F⁻¹(−|k|²)F`` the
spectral Laplacian (Nyquist modes kept, :attr:`Grid.k2`) and ``Σ_h = h³ Σ_j`` the
trapezoid rule, the energies *are defined* as

* ``G_h(φ) = (ε/2c0) Σ_h W_h²`` with ``W_h = Δ_h φ − (φ² − 1)φ/ε² − 2κ(φ² − 1)/ε``
  evaluated pointwise on the nodes (products in physical space),
* ``S_h(φ) = (1/c1) Σ_h [(ε/2) φ (−Δ_h φ) + (φ² − 1)²/(4ε)]``,
* ``V_h(φ) = Σ_h φ``.

``Δ_h`` is a real symmetric (circulant) matrix on grid functions, so the variations
above, with ``Δ`` replaced by ``Δ_h``, are the *exact* gradients of these discrete
energies in the ``Σ_h`` inner product: ``d/ds G_h(φ + s v) = Σ_h G_h'(φ) v`` holds to
round-off for every grid function ``v``, band-limited or not.  That is what makes a
discrete energy law possible later.

The gradient energy is ``⟨φ, −Δ_h φ⟩`` (by Parseval, ``Σ_k |k|² |φ̂_k|²``), which
equals ``Σ_h |∇_h φ|²`` with the spectral gradient except on the Nyquist modes, where
the gradient has no real symbol (:class:`Grid` zeroes it).  Using the gradient would
make the exact gradient of ``S_h`` a Laplacian without Nyquist modes, inconsistent
with ``S_h'``; the two differ by ``Σ_{Nyquist} |k|² |φ̂|²``: for a smooth periodic tanh
sphere at ``64³``, ``1.6e-8`` relative at ``ε = 1.5h`` and ``4e-12`` at ``ε = 2.5h``; more
for a field creased at the box faces (``6e-6`` at ``32³``, ``ε = 2.5h``, ``R = 1.5``).

No dealiasing.  These functions evaluate a functional of a given grid function; the
trapezoid rule applied to pointwise products is the definition above, not an
approximation of a time step's nonlinearity.  A 2/3 filter would change the
functional (and then its exact gradient would need the adjoint filter); it is not
needed for accuracy: the discrete ``G_h`` of a tanh sphere (``R = 1.5``, ``ε = 0.15``) is
within ``1e-4``, ``7e-8`` and ``2e-10`` relative of its exact continuum value ``2π`` at
``ε/h = 1.15, 1.53, 2.29`` (``tests/test_phasefield_functional.py``).

FFT counts (each ``phi_hat`` supplied saves one forward transform):
:func:`area_functional` 1, :func:`curvature_field`, :func:`bending_energy` and
:func:`area_variation` 2, :func:`bending_variation`,
:func:`bending_energy_and_variation` and :func:`functional_terms` 4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eulerian_vesicle.numerics import spectral
from eulerian_vesicle.numerics.fft import Transform
from eulerian_vesicle.numerics.grid import Grid

from .config import VOLUME_FUNCTIONALS

__all__ = [
    "BENDING_NORMALIZATION",
    "AREA_NORMALIZATION",
    "PhaseFieldParameters",
    "FunctionalTerms",
    "curvature_field",
    "laplacian_on_nodes",
    "curvature_from_laplacian",
    "area_from_laplacian",
    "bending_energy",
    "bending_variation",
    "bending_energy_and_variation",
    "area_functional",
    "area_variation",
    "volume_functional",
    "volume_variation",
    "values_from_laplacian",
    "enclosed_volume",
    "functional_terms",
    "chemical_potential",
]

#: ``c0 = 8√2/3``: makes ``G_ε → ∫ ½ H² dS`` for the tanh profile (docs/phasefield.md).
BENDING_NORMALIZATION = 8.0 * math.sqrt(2.0) / 3.0

#: ``c1 = 2√2/3``: makes ``S_ε → area`` for the tanh profile (docs/phasefield.md).
AREA_NORMALIZATION = 2.0 * math.sqrt(2.0) / 3.0


@dataclass(frozen=True, eq=False)
class PhaseFieldParameters:
    """Physical parameters of the phase-field functionals.

    Parameters
    ----------
    interface_width : float
        ``ε > 0`` (length).  The profile ``tanh(d/(√2ε))`` goes from ``−0.76`` to
        ``0.76`` over ``|d| < √2 ε``.  Resolution: the discretization error of ``G_h``
        is ``≈ 1e-3`` relative at ``ε = h``, ``≲ 1e-6`` at ``ε = 1.5h`` and ``≲ 1e-9`` at
        ``ε = 2.5h`` (the paper's ``64³`` scene); far below the ``O(ε²)`` modelling bias
        (``studies/calibration/phasefield_epsilon_bias.py``).
    spontaneous_curvature : float or ndarray
        ``κ`` of (2.1) (inverse length): a constant, or a field broadcastable to the
        grid shape (the paper's "suitable extension of κ(x) over Ω").  The sharp limit
        of ``G_ε`` has spontaneous curvature ``√2 κ`` in the convention ``H > 0`` on a
        sphere (see the module docstring).  Default 0.

    Notes
    -----
    Compared by identity (``eq=False``) because ``κ`` may be an array.
    """

    interface_width: float
    spontaneous_curvature: float | np.ndarray = 0.0
    volume_functional: str = "interface"

    def __post_init__(self) -> None:
        if self.volume_functional not in VOLUME_FUNCTIONALS:
            raise ValueError(f"volume_functional {self.volume_functional!r} is not one of "
                             f"{', '.join(VOLUME_FUNCTIONALS)}")
        eps = float(self.interface_width)
        if not (eps > 0 and math.isfinite(eps)):
            raise ValueError(f"interface_width must be positive and finite, got {self.interface_width!r}")
        object.__setattr__(self, "interface_width", eps)
        kappa = self.spontaneous_curvature
        if np.ndim(kappa) == 0:
            kappa = float(kappa)
            if not math.isfinite(kappa):
                raise ValueError(f"spontaneous_curvature must be finite, got {kappa!r}")
        else:
            kappa = np.array(kappa, dtype=float)
            if not np.all(np.isfinite(kappa)):
                raise ValueError("spontaneous_curvature field must be finite everywhere")
            kappa.setflags(write=False)
        object.__setattr__(self, "spontaneous_curvature", kappa)

    @property
    def has_spontaneous_curvature(self) -> bool:
        """Whether ``κ`` is not identically zero (the ``κ`` terms are skipped if not)."""
        return bool(np.any(self.spontaneous_curvature != 0.0))


@dataclass(frozen=True, eq=False)
class FunctionalTerms:
    """Energies and variations at one ``φ``, from :func:`functional_terms`.

    Attributes
    ----------
    bending_energy : float
        ``G_ε(φ)`` (energy; ``2π`` for a sphere).
    area : float
        ``S_ε(φ)`` (length²).
    volume : float
        ``V(φ) = ∫ g(φ)`` (length³); the enclosed volume is ``(V + |Ω|)/2``.
    curvature : (N_x, N_y, N_z) ndarray
        ``W(φ)`` on the nodes (``≈ −2φ'(d)(H − √2κ)``).
    bending_variation : (N_x, N_y, N_z) ndarray
        ``G_ε'(φ)`` on the nodes.
    area_variation : (N_x, N_y, N_z) ndarray
        ``S_ε'(φ)`` on the nodes.
    volume_variation : (N_x, N_y, N_z) ndarray or float
        ``V'(φ) = g'(φ)`` on the nodes (the float ``1.0`` for the bulk functional).
    """

    bending_energy: float
    area: float
    volume: float
    curvature: np.ndarray
    bending_variation: np.ndarray
    area_variation: np.ndarray
    volume_variation: np.ndarray | float = 1.0


# --- the pieces, in physical space ---------------------------------------------------


def _to_spectral(transform: Transform, phi: np.ndarray, phi_hat: np.ndarray | None) -> np.ndarray:
    return transform.forward(phi) if phi_hat is None else phi_hat


def laplacian_on_nodes(grid: Grid, transform: Transform, f_hat: np.ndarray) -> np.ndarray:
    """``Δ_h f`` on the nodes (one backward FFT; ``f_hat`` is left untouched)."""
    if f_hat.ndim != 3 or not f_hat.flags.c_contiguous:
        return transform.backward(spectral.laplacian(grid, f_hat), overwrite_input=True)
    from . import _spectral_kernels as k

    lap_hat = transform.empty_spectral()
    k.laplacian_hat(f_hat, grid.k2, 1.0 / grid.size, lap_hat)  # the backward FFT's 1/N folded in
    return transform.backward(lap_hat, overwrite_input=True, normalized=False)


def curvature_from_laplacian(phi: np.ndarray, lap_phi: np.ndarray,
                             params: PhaseFieldParameters) -> np.ndarray:
    """Return ``W = Δφ − (φ² − 1)φ/ε² − (2κ/ε)(φ² − 1)`` on the nodes, from ``φ`` and ``Δ_h φ``.

    Units: 1/length².

    The paper's (2.1) integrand: ``G_ε = ε/(2c₀) ∫ W²`` (``c₀`` =
    :data:`BENDING_NORMALIZATION`); ``κ`` is the phase field's spontaneous curvature.
    """
    eps = params.interface_width
    well = phi * phi - 1.0
    w = lap_phi - well * phi / eps**2
    if params.has_spontaneous_curvature:
        w -= (2.0 / eps) * params.spontaneous_curvature * well
    return w


def _bending_from_curvature(
    grid: Grid, transform: Transform, phi: np.ndarray, w: np.ndarray, params: PhaseFieldParameters
) -> tuple[float, np.ndarray]:
    eps = params.interface_width
    energy = eps / (2.0 * BENDING_NORMALIZATION) * spectral.inner(grid, w, w)
    lap_w = laplacian_on_nodes(grid, transform, transform.forward(w))
    # ∂W/∂φ = Δ − [(3φ² − 1)/ε² + 4κφ/ε]: its adjoint applied to W.
    slope = (3.0 * phi * phi - 1.0) / eps**2
    if params.has_spontaneous_curvature:
        slope += (4.0 / eps) * params.spontaneous_curvature * phi
    variation = lap_w
    variation -= slope * w
    variation *= eps / BENDING_NORMALIZATION
    return energy, variation


def area_from_laplacian(
    grid: Grid, phi: np.ndarray, lap_phi: np.ndarray, params: PhaseFieldParameters
) -> tuple[float, np.ndarray]:
    """Return ``S_ε`` and its variation ``S_ε'`` on the nodes from ``φ`` and ``Δ_h φ``.

    ``S_ε = (1/a₀) ∫ (ε/2)|∇φ|² + (φ² − 1)²/(4ε)`` (length²; ``a₀`` =
    :data:`AREA_NORMALIZATION`, so that ``S_ε`` → the area as ε → 0) with
    ``∫|∇φ|² = −⟨φ, Δ_h φ⟩``, and ``S_ε' = (−εΔφ + (φ² − 1)φ/ε)/a₀`` (length).
    """
    eps = params.interface_width
    well = phi * phi - 1.0
    gradient_energy = -spectral.inner(grid, phi, lap_phi)  # ⟨φ, −Δ_h φ⟩
    area = (0.5 * eps * gradient_energy + spectral.inner(grid, well, well) / (4.0 * eps)) / AREA_NORMALIZATION
    variation = (-eps * lap_phi + well * phi / eps) / AREA_NORMALIZATION
    return area, variation


# --- public API ----------------------------------------------------------------------


def curvature_field(
    grid: Grid,
    transform: Transform,
    phi: np.ndarray,
    params: PhaseFieldParameters,
    phi_hat: np.ndarray | None = None,
) -> np.ndarray:
    """``W(φ) = Δφ − (φ² − 1)φ/ε² − 2κ(φ² − 1)/ε``, the integrand of (2.1).

    Parameters
    ----------
    grid : Grid
    transform : Transform
        FFT on ``grid.shape``.
    phi : (N_x, N_y, N_z) ndarray
        Phase field on the nodes (``+1`` inside).
    params : PhaseFieldParameters
        ``ε`` and ``κ``.
    phi_hat : ndarray, optional
        ``transform.forward(phi)`` if already known (saves one FFT).

    Returns
    -------
    W : (N_x, N_y, N_z) ndarray
        Inverse length².  For ``φ = tanh(d/(√2ε))``, ``W = −2φ'(d)(H_d − √2κ)`` exactly,
        ``H_d`` the mean curvature of the level set of ``d`` (``> 0`` on a sphere).

    Notes
    -----
    ``Δ`` is spectral (``−|k|²``, Nyquist kept); products on the nodes.  2 FFTs.
    """
    phi_hat = _to_spectral(transform, phi, phi_hat)
    return curvature_from_laplacian(phi, laplacian_on_nodes(grid, transform, phi_hat), params)


def bending_energy(
    grid: Grid,
    transform: Transform,
    phi: np.ndarray,
    params: PhaseFieldParameters,
    phi_hat: np.ndarray | None = None,
) -> float:
    """Phase-field bending energy ``G_ε(φ) = (1/c0) ∫ (ε/2) W(φ)² dx``, paper (2.1).

    Parameters are those of :func:`curvature_field`.

    Returns
    -------
    float
        ``G_h(φ)`` as defined in the module Notes (trapezoid rule, no dealiasing).
        Project units (``κ0 = 1``): ``2π`` for any sphere when ``κ = 0``.  2 FFTs.
    """
    w = curvature_field(grid, transform, phi, params, phi_hat)
    return params.interface_width / (2.0 * BENDING_NORMALIZATION) * spectral.inner(grid, w, w)


def bending_energy_and_variation(
    grid: Grid,
    transform: Transform,
    phi: np.ndarray,
    params: PhaseFieldParameters,
    phi_hat: np.ndarray | None = None,
) -> tuple[float, np.ndarray]:
    """``G_ε(φ)`` and ``G_ε'(φ) = (ε/c0)[ΔW − ((3φ² − 1)/ε² + 4κφ/ε) W]``, computing W once.

    Parameters are those of :func:`curvature_field`.

    Returns
    -------
    energy : float
        ``G_ε(φ)``, as :func:`bending_energy`.
    variation : (N_x, N_y, N_z) ndarray
        ``G_ε'(φ)`` on the nodes: the exact gradient of the discrete energy in the
        ``h³``-weighted inner product (module Notes).

    Notes
    -----
    4 FFTs (3 with ``phi_hat``): ``φ → φ̂``, ``Δφ̂ → Δφ``, ``W → Ŵ``, ``ΔŴ → ΔW``.
    """
    phi_hat = _to_spectral(transform, phi, phi_hat)
    w = curvature_from_laplacian(phi, laplacian_on_nodes(grid, transform, phi_hat), params)
    return _bending_from_curvature(grid, transform, phi, w, params)


def bending_variation(
    grid: Grid,
    transform: Transform,
    phi: np.ndarray,
    params: PhaseFieldParameters,
    phi_hat: np.ndarray | None = None,
) -> np.ndarray:
    """``G_ε'(φ)`` on the nodes; see :func:`bending_energy_and_variation`."""
    return bending_energy_and_variation(grid, transform, phi, params, phi_hat)[1]


def area_functional(
    grid: Grid,
    transform: Transform,
    phi: np.ndarray,
    params: PhaseFieldParameters,
    phi_hat: np.ndarray | None = None,
) -> float:
    """Phase-field area ``S_ε(φ) = (1/c1) ∫ (ε/2)|∇φ|² + (φ² − 1)²/(4ε) dx`` (paper §2).

    Parameters are those of :func:`curvature_field` (``κ`` is not used).

    Returns
    -------
    float
        Length².  The gradient term is ``⟨φ, −Δ_h φ⟩ = Σ |k|² |φ̂|²`` by Parseval
        (module Notes).  1 FFT (none with ``phi_hat``).
    """
    phi_hat = _to_spectral(transform, phi, phi_hat)
    eps = params.interface_width
    gradient_energy = spectral.spectral_inner(grid, phi_hat, grid.k2 * phi_hat)
    well = phi * phi - 1.0
    return (0.5 * eps * gradient_energy + spectral.inner(grid, well, well) / (4.0 * eps)) / AREA_NORMALIZATION


def area_variation(
    grid: Grid,
    transform: Transform,
    phi: np.ndarray,
    params: PhaseFieldParameters,
    phi_hat: np.ndarray | None = None,
) -> np.ndarray:
    """``S_ε'(φ) = (1/c1)[−εΔφ + (φ³ − φ)/ε]`` on the nodes.

    Parameters are those of :func:`curvature_field`.  Inverse length.  2 FFTs.
    """
    phi_hat = _to_spectral(transform, phi, phi_hat)
    return area_from_laplacian(grid, phi, laplacian_on_nodes(grid, transform, phi_hat), params)[1]


def volume_functional(grid: Grid, phi: np.ndarray, kind: str = "interface") -> float:
    """``V(φ) = ∫ g(φ) dx`` (length³) by the trapezoid rule; enclosed volume ``(V + |Ω|)/2``.

    ``kind = "interface"``: ``g = (3φ − φ³)/2``; ``"bulk"``: ``g = φ`` (module docstring).
    """
    if kind == "bulk":
        return float(spectral.integral(grid, phi))
    return float(0.5 * spectral.integral(grid, phi * (3.0 - phi * phi)))


def volume_variation(grid: Grid, phi: np.ndarray | None = None, kind: str = "interface") -> np.ndarray:
    """``V'(φ) = g'(φ)`` on the nodes: ``3(1 − φ²)/2``, or ``1`` for ``kind = "bulk"``."""
    if kind == "bulk":
        return np.ones(grid.local_shape)
    if phi is None:
        raise ValueError("the interface volume functional's variation needs phi")
    return 1.5 * (1.0 - phi * phi)


def enclosed_volume(grid: Grid, phi: np.ndarray, kind: str = "interface") -> float:
    """Volume of the region ``φ > 0`` as the phase field measures it: ``(V(φ) + |Ω|)/2``."""
    return 0.5 * (volume_functional(grid, phi, kind) + grid.volume)


def functional_terms(
    grid: Grid,
    transform: Transform,
    phi: np.ndarray,
    params: PhaseFieldParameters,
    phi_hat: np.ndarray | None = None,
) -> FunctionalTerms:
    """All energies and variations at ``φ``, sharing ``Δφ`` and ``W``.

    Parameters are those of :func:`curvature_field`.

    Returns
    -------
    FunctionalTerms
        ``G_ε``, ``S_ε``, ``V``, ``W``, ``G_ε'``, ``S_ε'``, ``V'``.

    Notes
    -----
    4 FFTs (3 with ``phi_hat``), the same as the bending part alone: ``S_ε'`` reuses
    ``Δφ``, and the gradient energy is ``⟨φ, −Δφ⟩`` on the nodes.
    """
    phi_hat = _to_spectral(transform, phi, phi_hat)
    lap_phi = laplacian_on_nodes(grid, transform, phi_hat)
    if _takes_compiled(phi, lap_phi, params):
        return _compiled_terms(grid, transform, phi, lap_phi, params)
    w = curvature_from_laplacian(phi, lap_phi, params)
    area, area_var = area_from_laplacian(grid, phi, lap_phi, params)
    energy, bending_var = _bending_from_curvature(grid, transform, phi, w, params)
    kind = params.volume_functional
    return FunctionalTerms(
        bending_energy=energy,
        area=area,
        volume=volume_functional(grid, phi, kind),
        curvature=w,
        bending_variation=bending_var,
        area_variation=area_var,
        volume_variation=1.0 if kind == "bulk" else volume_variation(grid, phi, kind),
    )


def _takes_compiled(phi: np.ndarray, lap_phi: np.ndarray, params: PhaseFieldParameters) -> bool:
    """Whether the compiled passes take these arrays (3D contiguous float64, a constant ``κ``)."""
    return bool(phi.ndim == 3 and phi.dtype == np.float64 and phi.flags.c_contiguous
                and lap_phi.flags.c_contiguous and np.ndim(params.spontaneous_curvature) == 0)


def values_from_laplacian(grid: Grid, phi: np.ndarray, lap_phi: np.ndarray, params: PhaseFieldParameters,
                          transform: Transform | None = None, curvature: bool = True,
                          ) -> tuple[float, float, float, np.ndarray | None, np.ndarray, np.ndarray | float]:
    """Return ``(G_ε, S_ε, V, W, S_ε', V')`` at ``φ`` from ``φ`` and ``Δ_h φ`` (no FFT).

    Everything :func:`functional_terms` gives but the bending variation (which needs
    ``ΔW``, 2 FFTs).  One compiled pass (:mod:`phasefield._functional_kernels`) for 3D
    contiguous arrays and a constant ``κ``; the numpy pieces above otherwise (they are
    the reference the pass is tested against).  ``V'`` is the float ``1.0`` for the bulk
    volume functional.  With ``transform``, the compiled pass writes into its (aligned,
    recycled) arrays, which its FFTs then take without a copy.  ``curvature=False``: ``W``
    is not kept (``None``; the compiled pass then writes one array fewer).
    """
    eps = params.interface_width
    kind = params.volume_functional
    interface = kind != "bulk"
    if not _takes_compiled(phi, lap_phi, params):
        w = curvature_from_laplacian(phi, lap_phi, params)
        area, sp_ = area_from_laplacian(grid, phi, lap_phi, params)
        energy = eps / (2.0 * BENDING_NORMALIZATION) * spectral.inner(grid, w, w)
        vp_ = volume_variation(grid, phi, kind) if interface else 1.0
        return energy, area, volume_functional(grid, phi, kind), w if curvature else None, sp_, vp_
    from . import _functional_kernels as k

    def empty():
        return np.empty_like(phi) if transform is None else transform.empty_real()

    sp_ = empty()
    w = empty() if curvature else sp_  # not written without `curvature`
    vp_ = empty() if interface else phi  # not written for the bulk functional
    acc = np.empty((phi.shape[0], k.TERM_SUMS))
    kappa = float(params.spontaneous_curvature)
    k.terms_pass(phi, lap_phi, eps, kappa, AREA_NORMALIZATION, interface, curvature, w, sp_, vp_, acc)
    phi_lap, well2, w2, g_sum = grid.decomposition.sum(acc.sum(axis=0)) * grid.cell_volume
    return (eps / (2.0 * BENDING_NORMALIZATION) * w2,
            (0.5 * eps * (-phi_lap) + well2 / (4.0 * eps)) / AREA_NORMALIZATION,
            g_sum, w if curvature else None, sp_, vp_ if interface else 1.0)


def _compiled_terms(grid: Grid, transform: Transform, phi: np.ndarray, lap_phi: np.ndarray,
                    params: PhaseFieldParameters) -> FunctionalTerms:
    """Compute :func:`functional_terms` from ``Δφ`` in two compiled passes and the 2 FFTs of ``ΔW``.

    The compiled passes are :mod:`phasefield._functional_kernels`; the numpy pieces above
    are the reference it is tested against.
    """
    from . import _functional_kernels as k

    energy, area, volume, w, sp_, vp_ = values_from_laplacian(grid, phi, lap_phi, params, transform)
    lap_w = laplacian_on_nodes(grid, transform, transform.forward(w))
    k.variation_pass(phi, w, lap_w, params.interface_width, float(params.spontaneous_curvature),
                     BENDING_NORMALIZATION)
    return FunctionalTerms(
        bending_energy=energy,
        area=area,
        volume=volume,
        curvature=w,
        bending_variation=lap_w,
        area_variation=sp_,
        volume_variation=vp_,
    )


def chemical_potential(
    terms: FunctionalTerms, volume_multiplier: float = 0.0, area_multiplier: float = 0.0
) -> np.ndarray:
    """``ξ = G_ε'(φ) + λ V'(φ) + μ S_ε'(φ)`` (paper (2.2), (2.4), with the slip fixed).

    Parameters
    ----------
    terms : FunctionalTerms
        From :func:`functional_terms`.
    volume_multiplier : float
        ``λ`` (pressure-like, multiplies ``V'``).
    area_multiplier : float
        ``μ`` (tension-like, multiplies ``S_ε'``).

    Returns
    -------
    xi : (N_x, N_y, N_z) ndarray
    """
    xi = terms.bending_variation + volume_multiplier * terms.volume_variation
    if area_multiplier:
        xi = xi + area_multiplier * terms.area_variation
    return xi
