"""The level-set backend: paper §5 on the shared spectral grid.

State: the indicator ``ρ`` (positive inside, distance-like at the membrane
``Σ = {ρ = 0}``).  Dynamics, (5.1) and the force that closes (5.4)::

    ρ_t + u·∇ρ = 0,        f = μ ∇ρ,        μ = δE/δρ,

    E(ρ) = F(ρ) + (M_A/2)(A(ρ) − A0)² + (M_V/2)(V(ρ) − V0)²     (penalties, if any)

with ``F = ∫ w(ρ)|∇ρ|_δ H²`` the localized (default) or the all-level (``w ≡ 1``,
paper (5.2)) averaged Helfrich energy of :mod:`levelset.energy` (``2E`` per level in
the package's ``E = ∫½H²``), and the level-set area and enclosed volume

    A(ρ) = ∫ w(ρ) |∇ρ|_δ dx,       V(ρ) = ∫ W(ρ) dx,       W' = w,

(``w`` the window of unit mass, ``W`` its smoothed Heaviside).  There is no interface
dissipation: the energy law is (5.4), ``d/dt (Ekin + E) = −ν∫|∇u|²``, plus what the
upkeep changes, booked in its own column.
``μ = δF/δρ`` is the exact gradient of the discrete ``F`` and ``f = +μ∇ρ``, the
opposite sign of the text after (5.3) (:mod:`levelset.energy` derives it).

The module implements :class:`LevelSetBackend`: the initial profile, the transport
(ETD3, with the bending stabilization; or the coupled ETDRK4 step's stages, with the
held constraints' source in each stage rate), the complete level (geometry, force, energy;
compiled passes in :mod:`levelset.kernels`), the upkeep (reinitialization, constraint
projection) and its booking, the step bounds and the checkpoint.  Each choice, with its
derivation, its parameters and their measurements, is described in ``docs/levelset.md``:
the FFT count of a step (24 for the complete level with the default filter, 1 for the
transport), the bending stabilization and its step bound, the reinitialization and the
booking of each upkeep; its last section summarizes the profile, the transport, the
upkeep, the constraints and the FFTs of every part of a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Mapping

import numpy as np
from scipy.special import erf

from eulerian_vesicle.model.backend import InterfaceMeasures, MembranePhysics
from eulerian_vesicle.model.constraints import HELD_ORDER, held_residual, newton_coefficients
from eulerian_vesicle.numerics import spectral
from eulerian_vesicle.numerics.fft import RecyclingTransform, Transform
from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.numerics.timestepping import (
    SCHEMES,
    ExponentialIntegrator,
    advective_bound,
    history_from_arrays,
    history_to_arrays,
)

from . import kernels
from .config import (
    BENDING_STABILIZATIONS,
    DEFAULT_CFL,
    DEFAULT_FILTER_ORDER,
    DEFAULT_LOCALIZATION_HALF_WIDTH_CELLS,
    DEFAULT_LOCALIZATION_POWER,
    DEFAULT_PROFILE_WIDTH_CELLS,
    DEFAULT_REINITIALIZE_EVERY,
    ENERGIES,
    REINITIALIZATION_METHODS,
    REINITIALIZATION_TOLERANCE,
)
from .geometry import LevelSetParameters, LocalizationWindow, filter_symbol

__all__ = [
    "LevelSetBackend",
    "LevelSetState",
    "ENERGIES",
    "REINITIALIZATION_METHODS",
    "BENDING_STABILIZATIONS",
    "DEFAULT_CFL",
    "DEFAULT_LOCALIZATION_HALF_WIDTH_CELLS",
    "DEFAULT_PROFILE_WIDTH_CELLS",
    "DEFAULT_FILTER_ORDER",
    "DEFAULT_REINITIALIZE_EVERY",
    "REINITIALIZATION_TOLERANCE",
    "BENDING_STABILITY_CONSTANT",
    "PROFILE_SPECTRUM_CUTOFF",
    "erf_profile",
    "window_heaviside",
]

#: With the area held by the projection alone (``area_tension=False``) the Jacobi step's
#: stabilized bending bound is capped at this multiple of the unstabilized one.  Measured
#: (ellipsoid relaxation, ν = 1, both projected, no tension, 300 fixed steps): the largest
#: stable step is 3.6× the unstabilized bound at 24³ (0.0275 against 0.0077) and 14.7× at
#: 32³; without the cap the reported bound (0.061 at 24³) was above the measured limit.
#: With the tension in the force (the default) the same relaxation is stable to 0.477 at
#: 24³ and 0.182 at 32³, 7.8 and 6.1 times the uncapped bound (0.061, 0.030); the staged
#: step (constraints held in its stage rates) to 1.53 and 0.88, 7.3 and 8.2 times its
#: uncapped bound (0.209, 0.108).  Neither is capped.
SMEREKA_PROJECTED_GAIN = 3.0

#: The level spacing ``s`` (the reinitialization's trigger, the stabilization's cutoff)
#: is measured where ``|Sρ| < SPACING_BAND_CELLS·h``: within a cell of the membrane,
#: where a flow's strain shows first and where no ridge of ``ρ`` lies unless the surface
#: is thinner than two cells (a thin disc's medial plane, at 2 cells from ``Σ`` at 32³,
#: has ``s → 0`` there, which no reinitialization changes).
SPACING_BAND_CELLS = 1.0

#: ``δ`` of ``|∇ρ|_δ`` by energy: the localized energy never sees the critical points
#: of ρ, so ``δ = 1e-2`` (a ``5e-5`` bias on a sphere); the all-level energy
#: differentiates the peaks ``|Δρ|/(2δ)`` of ``H_δ`` there and needs ``δ ≳ |∇²ρ| h``.
DEFAULT_GRADIENT_REGULARIZATION = {"localized": 1e-2, "all-levels": 0.1}

#: The Courant number's form of the level set's advective bound
#: (:data:`eulerian_vesicle.numerics.timestepping.COURANT_FORMS`): the sum over axes, which
#: bounds ``θ`` for every direction of the flow (the transport has no damping).
COURANT_FORM = "sum"

#: ``C_b`` of the bending bound ``Δt ≤ C_b/ω(k)`` (module docstring).  Measured
#: ``Δt_max ω(k_max)`` on a noisy sphere in a fluid at rest, ν = 0.1
#: (``studies/levelset_stability.py``): 1.68, 1.30, 1.45, 1.41 at N = 16, 24, 32, 48 with
#: the default filter (0.92, 0.86 at N = 16, 24 without it); ν = 10 (overdamped): 7.7,
#: 4.6, 4.5.  0.5 keeps a factor ≥ 2.6 (≥ 1.7 unfiltered).  The linear model of
#: docs/levelset.md (one bending mode, both explicit steps ETD3) gives 0.72 at ν ≤ 1.
BENDING_STABILITY_CONSTANT = 0.5

#: ``k_p λ`` of the stabilization's cutoff ``k_p``: the increment of a profile ``g'(d)``
#: translated along its normal has the spectrum ``e^{−k²λ²/4}``, of which a fraction
#: ``erfc(2) = 4.7e-3`` lies above ``4/λ``; so the filter slows a translation by at most
#: that, while acting on every bending mode shorter than ``2πλ/4 = 1.6λ``.
PROFILE_SPECTRUM_CUTOFF = 4.0

#: The coupled ETDRK4 step's bounds against the Jacobi step's (:meth:`LevelSetBackend.staged_max_stable_dt`):
#: the smaller of the linear models' ratios, RK4 against AB3 with a one-step lag, for one
#: bending mode (``Δt ω``: 2.82 against 0.72, 3.9; overdamped ``Δt λ``: 1.45 against 0.14)
#: and for advection on the imaginary axis (CFL 0.9003 against 0.2303, 3.9).
STAGED_GAIN = 3.9

#: The level-set bending modulus ``κ`` (``F`` per level is ``∫H² = ∫¼(Δζ)²``).
LEVEL_SET_BENDING_MODULUS = 0.5

#: The narrowest region the level set resolves, in grid spacings
#: (:meth:`LevelSetBackend.resolved_width`): across a thinner one the zero level of
#: the sampled field reconnects on the grid scale.
RESOLVED_CELLS = 2.0

#: Newton iterations and relative tolerance of the constraint projection.
PROJECTION_MAX_ITERATIONS = 8
PROJECTION_TOLERANCE = 1e-12


def erf_profile(distance: np.ndarray, width: float) -> np.ndarray:
    """``g(d) = λ (√π/2) erf(d/λ)``: ``≈ d`` near 0, ``g' = exp(−d²/λ²)``, ``|g| < λ√π/2``."""
    return width * (0.5 * math.sqrt(math.pi)) * erf(np.asarray(distance, float) / width)


def window_heaviside(window: LocalizationWindow, s: np.ndarray) -> np.ndarray:
    """``W(s) = ∫_{−∞}^{s} w``: the smoothed Heaviside of a window (0 below ``−a``, 1 above ``a``).

    From ``cos^{2p}θ = 4^{−p} [C(2p, p) + 2 Σ_{j=1}^{p} C(2p, p−j) cos 2jθ]`` with
    ``θ = π s/(2a)``: ``W = (2c_p/π) 4^{−p} [C(2p, p)(θ + π/2) + Σ_j C(2p, p−j) sin(2jθ)/j]``.
    """
    a, p = float(window.half_width), int(window.power)
    s = np.asarray(s, float)
    theta = (0.5 * np.pi / a) * np.clip(s, -a, a)
    total = math.comb(2 * p, p) * (theta + 0.5 * np.pi)
    for j in range(1, p + 1):
        total = total + math.comb(2 * p, p - j) * np.sin(2 * j * theta) / j
    value = (2.0 * window.normalization / np.pi) * 4.0**-p * total
    return np.where(s <= -a, 0.0, np.where(s >= a, 1.0, value))


@dataclass(frozen=True, eq=False)
class LevelSetState:
    """The level set at one time level, complete: everything the step and the ledger read.

    Attributes
    ----------
    t : float
    rho_hat : complex array, spectral shape
        ``ρ̂`` (the state proper; checkpoints store it, so a restart is exact).
    grad_rho : (3, *shape) array
        The spectral ``∇ρ`` on the nodes (unfiltered): the transport's and the force's.
    potential : array
        The force's potential ``m μ`` on the nodes: ``μ = δE/δρ`` (bending plus
        penalties, the exact discrete variation) through the stabilization's filter
        ``m`` (1 without it).
    potential_hat : complex array
        ``μ̂`` (unfiltered; for the Parseval pairings that book upkeep).
    bending_energy : float
        ``F`` (``2E`` per level).
    area, volume : float
        ``A(ρ)`` and ``V(ρ)`` (module docstring).
    area_target, volume_target : float
        ``A0``, ``V0``.
    distortion : float
        ``max |s − 1|`` of the level spacing in the window's band (the
        reinitialization's trigger).
    spacing : float
        ``max s`` there (shortens the profile width the stabilization's cutoff uses).
    history : tuple of (array, float)
        Explicit transport terms of earlier levels with the step that followed each,
        newest first (ETD memory; empty at the start).
    velocities : tuple of arrays
        The velocities those terms were made with (same order): a reinitialization's
        jump ``δ`` is carried into the history as ``N_j − F[u_j·∇δ]``.
    steps : int
        Steps taken since the start (schedules the reinitialization's check).
    reinitialization_energy_change, projection_energy_change : float
        Energy booked for each upkeep in the step that produced this level.
    coupling_filter : (float, float, float, float)
        ``(α, k_p, Δt_0, Δt)`` of the stabilization's filter
        ``m = 1/(1 + α(Δt − Δt_0)₊(|k|⁴ − k_p⁴)₊)`` that this level's force and the next
        step's transport share (``α = 0``: none).
    reinitialized : bool
        Whether the step that produced this level reinitialized.
    tension : float
        The area multiplier ``σ`` in this level's force (energy per length² in the
        units of ``F``; 0 unless the area is held by multipliers with ``area_tension``).
    tension_potential : array or None
        ``m μ_A`` on the nodes, the tension's potential per unit ``σ`` (its force is
        ``σ m μ_A ∇ρ``); ``None`` without the tension.
    area_variation_hat : complex array or None
        ``μ̂_A = S F[δA/δρ]`` (with the tension only).
    constraint_rows : _ConstraintRows or None
        The held constraints' variations, directions and Jacobian at this level, for the
        staged step's constraint-holding source (:meth:`LevelSetBackend.stage_rate`);
        ``None`` outside the staged step (made on first use there).
    """

    t: float
    rho_hat: np.ndarray
    grad_rho: np.ndarray
    potential: np.ndarray
    potential_hat: np.ndarray
    bending_energy: float
    area: float
    volume: float
    area_target: float
    volume_target: float
    distortion: float = 0.0
    spacing: float = 1.0
    history: tuple = ()
    velocities: tuple = ()
    steps: int = 0
    reinitialization_energy_change: float = 0.0
    projection_energy_change: float = 0.0
    coupling_filter: tuple = (0.0, math.inf, math.inf, 0.0)
    reinitialized: bool = False
    tension: float = 0.0
    tension_potential: np.ndarray | None = field(default=None, repr=False)
    area_variation_hat: np.ndarray | None = field(default=None, repr=False)
    constraint_rows: "_ConstraintRows | None" = field(default=None, repr=False)
    _transform: Any = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def rho(self) -> np.ndarray:
        """``ρ`` on the nodes (unfiltered; one backward FFT, on first use only)."""
        rho = self._cache.get("rho")
        if rho is None:
            rho = self._transform.backward(self.rho_hat)
            self._cache["rho"] = rho
        return rho

    @property
    def upkeep(self) -> float:
        """Energy booked for all upkeep in the step that produced this level."""
        return self.reinitialization_energy_change + self.projection_energy_change


@dataclass
class _Pending:
    """What the step hands its new level to book once ``μ̂⁺`` is known."""

    mu_hat: np.ndarray | None = None  # μ̂ⁿ of the level the step started from
    projection_delta: np.ndarray | None = None  # δ̂ of the projection
    dt: float = 0.0  # the step that produces the level (sets its coupling filter)
    energy_before_reinit: float | None = None  # E(ρ*) before a reinitialization
    projection: "_Projection | None" = None  # the Newton data, for further iterations
    filter_key: tuple | None = None  # a stage's coupling filter: its level's, not the state's own
    staged: bool = False  # a level of the coupled ETDRK4 step (staged constant; the constraints' rows)
    energy_before_projection: float | None = None  # E(ρ*) before the projection (staged: exact booking)
    constraint_work: float = 0.0  # the constraints' work over the staged step (tension on u, source on E)


@dataclass(frozen=True)
class _ConstraintRows:
    """The held constraints at one level: ``δX/δρ`` (spectral), the directions ``m d_X``, ``J``.

    ``J_XY = ⟨δX/δρ, m d_Y⟩`` (``d_V = |∇Sρ|_δ``, a uniform normal displacement;
    ``d_A = μ_A``), rows and columns in :data:`HELD_ORDER`.
    """

    holds: tuple
    variations: tuple
    directions: tuple
    jacobian: np.ndarray


@dataclass
class _Projection:
    """The projection's directions and Jacobian (reused by chord iterations)."""

    directions: list
    jacobian: np.ndarray
    holds: tuple  # ("volume", "area") in the order of the rows


def _staged_bookings(pending: _Pending, energy: float) -> tuple[float, float, bool]:
    """Return ``(reinitialization change, projection change, reinitialized)`` of a staged step's level.

    The stages integrate the unprojected path, so each upkeep is a jump booked exactly
    (``energy`` is the new level's), and the constraints' work (the stages' quadrature)
    goes with the projection.
    """
    before = pending.energy_before_projection
    after_reinit = energy if before is None else before
    projection_change = pending.constraint_work + (0.0 if before is None else energy - before)
    if pending.energy_before_reinit is None:
        return 0.0, projection_change, False
    return after_reinit - pending.energy_before_reinit, projection_change, True


class LevelSetBackend:
    """Paper §5 as an :class:`~eulerian_vesicle.model.backend.InterfaceBackend`.

    Parameters
    ----------
    grid, transform
        The shared grid and FFT.
    physics : MembranePhysics
        Spontaneous curvature (must be 0: the averaged energy (5.2) has none) and the
        area/volume constraints (module docstring, "Constraints").
    energy : {'localized', 'all-levels'}
        ``F`` of the window ``w(ρ)`` (default: the membrane's neighbourhood, robust) or
        of every level (the paper's (5.2); its force is fragile at the critical points
        of ρ, :mod:`levelset.energy`).
    localization_half_width_cells : float
        ``a/h`` of the window ``|ρ| < a``; default
        :data:`DEFAULT_LOCALIZATION_HALF_WIDTH_CELLS`.  The window also defines ``A`` and
        ``V`` for either energy.
    localization_power : int
        ``p`` of the ``cos^{2p}`` window (default 3, ``C⁵``).
    gradient_regularization : float, optional
        ``δ`` of ``|∇ρ|_δ``; default by energy (:data:`DEFAULT_GRADIENT_REGULARIZATION`).
    filter : {'exponential', 'none'}
        The geometry's spectral filter: the energy is that of ``Sρ`` and its variation
        ``Sμ``, still exact.  Default ``'exponential'`` (:data:`DEFAULT_FILTER_ORDER`).
    filter_order, filter_strength : int, float
        ``p`` and ``α`` of ``σ(k) = Π_a exp(−α(|n_a|/(N_a/2))^p)``; defaults
        :data:`DEFAULT_FILTER_ORDER` and 36.
    profile_width_cells : float
        ``λ/h`` of the indicator profile ``g(d) = λ(√π/2)erf(d/λ)``; default
        :data:`DEFAULT_PROFILE_WIDTH_CELLS`.
    reinitialize_every : int
        Reinitialize every this many steps (with a flow, and when the spacing is off);
        ``0`` never.  Default :data:`DEFAULT_REINITIALIZE_EVERY` (5).
    reinitialization_tolerance : float
        Skip a scheduled reinitialization while the level spacing within a cell of the
        membrane stays within this of the profile's (``≥ 0``; 0: never skip).  Default
        :data:`REINITIALIZATION_TOLERANCE` (0.1).
    reinitialization : {'closest-point'}
        The method (:mod:`levelset.reinit`: high-order closest points; fast marching and
        a pointwise normal-Newton pass are measured against in docs/levelset.md).
    bending_stabilization : {'smereka', 'none'}
        The semi-implicit stabilization of the bending term (module docstring,
        docs/levelset.md); default ``'smereka'`` (the identity at steps below the
        unstabilized bound).
    volume_correction : bool
        Project the volume back to its target after every step (booked); implied by
        ``membrane.volume.constraint = "multipliers"``.  Default False.
    area_tension : bool
        With ``membrane.area.constraint = "multipliers"``, add the area's tension
        ``σ μ_A ∇ρ`` to the force, ``σ`` the quasi-static (Stokes) multiplier of
        :meth:`_area_tension`; without it the area is held by the projection alone and
        a Helfrich equilibrium is not at rest (``docs/levelset.md``, "Tension").
        Default True.
    cfl : float
        Advective bound (:data:`DEFAULT_CFL`).
    scheme : {'etd3', 'etd2', 'etd1'}
        The transport's multistep scheme; default ``'etd3'`` (AB3: stable advection).
    """

    name: ClassVar[str] = "levelset"
    indicator_profile: ClassVar[str] = "identity"
    #: ``F = ∫ H²`` counts ``2E`` per level (:mod:`levelset.energy`)
    bending_scale: ClassVar[float] = 2.0
    #: No energy-stable coupled step: the level set's bending step is not an
    #: energy-stable gradient flow for the exchange scalar to complete.
    exchange_coupling: ClassVar[bool] = False
    #: The coupled ETDRK4 step evaluates the level set at its stages (the transport has
    #: the zero symbol: classical RK4, the force and ``u·∇ρ`` of each stage's level).
    staged_coupling: ClassVar[bool] = True

    def __init__(
        self,
        grid: Grid,
        transform: Transform,
        physics: MembranePhysics,
        energy: str = "localized",
        localization_half_width_cells: float = DEFAULT_LOCALIZATION_HALF_WIDTH_CELLS,
        localization_power: int = DEFAULT_LOCALIZATION_POWER,
        gradient_regularization: float | None = None,
        filter: str = "exponential",
        filter_order: int = DEFAULT_FILTER_ORDER,
        filter_strength: float = 36.0,
        profile_width_cells: float = DEFAULT_PROFILE_WIDTH_CELLS,
        reinitialize_every: int = DEFAULT_REINITIALIZE_EVERY,
        reinitialization_tolerance: float = REINITIALIZATION_TOLERANCE,
        reinitialization: str = "closest-point",
        bending_stabilization: str = "smereka",
        volume_correction: bool = False,
        area_tension: bool = True,
        cfl: float = DEFAULT_CFL,
        scheme: str = "etd3",
    ) -> None:
        if grid.ndim != 3:
            raise ValueError(f"the level-set backend needs a 3D grid, got shape {grid.shape}")
        if energy not in ENERGIES:
            raise ValueError(f"energy={energy!r} is not one of {', '.join(ENERGIES)}")
        if physics.spontaneous_curvature != 0:
            raise ValueError(
                "the level-set backend has no spontaneous curvature: the averaged energy (5.2) is "
                f"∫|∇ρ|H², got spontaneous_curvature = {physics.spontaneous_curvature!r}"
            )
        if not (localization_half_width_cells > 0 and math.isfinite(localization_half_width_cells)):
            raise ValueError(
                f"localization_half_width_cells must be > 0, got {localization_half_width_cells!r}"
            )
        if not (profile_width_cells > 0 and math.isfinite(profile_width_cells)):
            raise ValueError(f"profile_width_cells must be > 0, got {profile_width_cells!r}")
        if int(reinitialize_every) != reinitialize_every or reinitialize_every < 0:
            raise ValueError(
                f"reinitialize_every must be an integer >= 0 (0: never), got {reinitialize_every!r}"
            )
        if not (reinitialization_tolerance >= 0 and math.isfinite(reinitialization_tolerance)):
            raise ValueError(
                f"reinitialization_tolerance must be finite and >= 0, got {reinitialization_tolerance!r}"
            )
        if reinitialization not in REINITIALIZATION_METHODS:
            raise ValueError(
                f"reinitialization={reinitialization!r} is not one of {', '.join(REINITIALIZATION_METHODS)}"
            )
        if bending_stabilization not in BENDING_STABILIZATIONS:
            raise ValueError(
                f"bending_stabilization={bending_stabilization!r} is not one of "
                f"{', '.join(BENDING_STABILIZATIONS)}"
            )
        if not (0 < cfl <= 1):
            raise ValueError(f"cfl must be in (0, 1], got {cfl!r}")
        if scheme not in SCHEMES:
            raise ValueError(f"scheme={scheme!r} is not one of {', '.join(SCHEMES)}")
        for which, spec in (("area", physics.area), ("volume", physics.volume)):
            t = spec.target
            if t is None or spec.mode == "off":
                continue
            upper = math.inf if which == "area" else grid.volume
            if not (0 < t < upper):
                raise ValueError(
                    f"membrane.{which}.target = {t!r} is not a level-set {which} "
                    f"(it must lie in (0, {upper:.6g})): "
                    "targets are values of the backend's own functionals; the level set measures the area "
                    "and the enclosed volume of its zero level (a phase field's V = ∫φ is not one).  "
                    "Omit the target to hold the initial value."
                )
        h = min(grid.spacing)
        self.grid = grid
        # arrays made and dropped every step reuse memory, not fresh pages (RecyclingTransform)
        self.transform = RecyclingTransform(transform)
        self.physics = physics
        self.energy_kind = energy
        self.window = LocalizationWindow(localization_half_width_cells * h, int(localization_power))
        delta = (
            DEFAULT_GRADIENT_REGULARIZATION[energy]
            if gradient_regularization is None
            else gradient_regularization
        )
        self.params = LevelSetParameters(
            gradient_regularization=float(delta),
            filter=filter,
            filter_order=int(filter_order),
            filter_strength=float(filter_strength),
            localization=self.window if energy == "localized" else None,
        )
        self.profile_width = profile_width_cells * h
        self.reinitialize_every = int(reinitialize_every)
        self.reinitialization_tolerance = float(reinitialization_tolerance)
        self.reinitialization = reinitialization
        self.bending_stabilization = bending_stabilization
        self.volume_correction = bool(volume_correction)
        self.area_tension = bool(area_tension)
        self._inverse_k2: np.ndarray | None = None  # 1/|k|² (0 at k = 0), made on first use
        self.cfl = float(cfl)
        self.scheme = scheme
        self.integrator = ExponentialIntegrator(np.zeros(grid.local_spectral_shape), scheme=scheme)
        self._sigma = filter_symbol(grid, self.params)
        # per-axis wavenumbers and filter factors for the compiled passes
        self._k1 = kernels_axes(grid.k)
        self._sigma1 = _filter_axes(grid, self.params)
        self._binom = kernels.binomials(self.window.power)
        # the band where the level spacing is measured: |ρ| < SPACING_BAND_CELLS h (≤ a, ≤ g(λ))
        self._spacing_band = min(
            SPACING_BAND_CELLS * h,
            self.window.half_width,
            float(erf_profile(self.profile_width, self.profile_width)),
        )
        self._slope_table = kernels.profile_slope_table(self.profile_width, self._spacing_band)
        self._scratch: dict[str, np.ndarray] = {}
        self._coefficient_cache: tuple | None = None

    # -- small pieces ----------------------------------------------------------------
    @property
    def _holds_volume(self) -> bool:
        return self.volume_correction or self.physics.volume.mode == "multipliers"

    @property
    def _holds_area(self) -> bool:
        return self.physics.area.mode == "multipliers"

    @property
    def _filtered_flag(self) -> bool:
        return self._sigma is not None

    def _buffer(self, name: str, kind: str, batch: tuple = ()) -> np.ndarray:
        """Return a scratch array owned by the backend, reused by every step."""
        buf = self._scratch.get(name)
        if buf is None:
            T = self.transform
            buf = T.empty_real(batch) if kind == "real" else T.empty_spectral(batch)
            self._scratch[name] = buf
        return buf

    def _filtered(self, f_hat: np.ndarray) -> np.ndarray:
        return f_hat if self._sigma is None else self._sigma * f_hat

    def _window_args(self):
        w = self.window
        return float(w.half_width), int(w.power), float(w.normalization)

    # -- the level's geometry: 13 (10 unfiltered) backward FFTs -------------------------
    def _derivatives(self, rho_hat: np.ndarray, unfiltered_gradient: bool = True):
        """``(Sρ, ∇Sρ, ∇²Sρ)`` packed as 10 physical fields, and the unfiltered ``∇ρ``.

        One compiled pass builds the inputs (``1/N`` folded in), then 10 (+3 when
        filtered and asked) backward FFTs that may destroy them.
        """
        T, g = self.transform, self.grid
        s_hat = self._buffer("derivs_hat", "spectral", (10,))
        u_hat = self._buffer("grad_hat", "spectral", (3,))
        kx, ky, kz = self._k1
        sx, sy, sz = self._sigma1
        kernels.spectral_derivatives(rho_hat, kx, ky, kz, sx, sy, sz, 1.0 / g.size, self._filtered_flag,
                                     s_hat, u_hat)
        phys = self._buffer("derivs", "real", (10,))
        T.backward(s_hat, out=phys, overwrite_input=True, normalized=False)
        grad = None
        if unfiltered_gradient:
            grad = T.empty_real((3,))
            if self._filtered_flag:
                T.backward(u_hat, out=grad, overwrite_input=True, normalized=False)
            else:
                grad[...] = phys[1:4]
        return phys, grad

    def _functionals(self, phys: np.ndarray) -> tuple[float, float, float, float]:
        """Return ``(A, V, distortion, spacing)`` of the filtered level in ``phys``."""
        half, power, norm = self._window_args()
        lo, inv_step, slope = self._slope_table
        area, vol, dist, smax = kernels.functionals(
            phys[0], phys[1:4], self.params.gradient_regularization, half, power, norm, self._binom,
            self._spacing_band, lo, inv_step, slope,
        )
        cv = self.grid.cell_volume
        d = self.grid.decomposition
        area, vol = d.sum(np.array([area, vol]))  # one collective each for the sums and the maxima
        dist, smax = d.max(np.array([dist, smax]))
        return area * cv, vol * cv, float(dist), float(max(smax, 0.0))

    def _force_fields(self, phys: np.ndarray, ca: float, cv: float):
        """Return the 10 pointwise factors of ``μ`` (scratch) and ``F``."""
        half, power, norm = self._window_args()
        out = self._buffer("factors", "real", (10,))
        energy = kernels.force_fields(
            phys[0], phys[1:4], phys[4:10], self.params.gradient_regularization, half, power, norm,
            self.params.localization is not None, float(ca), float(cv), out[0:3], out[3:9], out[9],
        )
        return out, self.grid.decomposition.sum(energy) * self.grid.cell_volume

    def _penalty_coefficients(self, area, volume, a0, v0):
        """``(M_A (A − A0), M_V (V − V0))`` of the penalized constraints (0 for the others)."""
        return self.physics.area.penalty_slope(area, a0), self.physics.volume.penalty_slope(volume, v0)

    def _energy_of(self, rho_hat: np.ndarray, area_target: float, volume_target: float,
                   phys: np.ndarray | None = None) -> float:
        """Return the energy ``F + penalties`` of ``ρ̂`` alone (10 FFTs unless given ``phys``)."""
        if phys is None:
            phys, _ = self._derivatives(rho_hat, unfiltered_gradient=False)
        area, vol, _, _ = self._functionals(phys)
        _, f = self._force_fields(phys, 0.0, 0.0)
        return f + self.physics.penalty_energy(area, vol, area_target, volume_target)

    def _complete(self, t: float, rho_hat: np.ndarray, area_target: float | None,
                  volume_target: float | None, pending: _Pending | None = None, energy_only: bool = False,
                  **extra) -> LevelSetState:
        """Complete the level of ``ρ̂``: force potential, energies, ``∇ρ``, bookings.

        ``None`` targets take this level's values.  ``pending`` carries what the step
        books once ``μ̂`` of this level is known (and the projection's Newton data:
        if the level misses a held target, a chord iteration corrects it here).
        ``energy_only``: no force potential (``potential``, ``potential_hat``, the
        tension and the constraint rows are left empty), for a level that is only
        measured before it is rebuilt (:meth:`finish_stages_in_zone`); it saves the
        potential's 11–16 FFTs.  A staged level's bookings need no ``μ̂``.
        """
        g, T = self.grid, self.transform
        for _ in range(PROJECTION_MAX_ITERATIONS):
            phys, grad = self._derivatives(rho_hat)
            area, volume, distortion, spacing = self._functionals(phys)
            a0 = area if area_target is None else area_target
            v0 = volume if volume_target is None else volume_target
            proj = None if pending is None else pending.projection
            if proj is None:
                break
            residual = self._residuals(proj.holds, area, volume, a0, v0)
            if residual is None:
                break
            # a chord iteration (the Jacobian of the step's first Newton iteration)
            coef = newton_coefficients(proj.jacobian, residual)
            step = sum(c * d for c, d in zip(coef, proj.directions))
            rho_hat = rho_hat + step
            previous = pending.projection_delta
            pending.projection_delta = step if previous is None else previous + step
        ca, cv = self._penalty_coefficients(area, volume, a0, v0)
        factors, bending = self._force_fields(phys, ca, cv)
        if energy_only:
            return self._measured_only(t, rho_hat, grad, bending, area, volume, a0, v0, distortion, spacing,
                                       pending, extra)
        filtered = self._filtered_flag
        f_hat = self._buffer("factors_hat", "spectral", (10,))
        nf = 10 if filtered else 9
        T.forward(factors[:nf], out=f_hat[:nf])
        mu_hat = T.empty_spectral()
        scaled = self._buffer("mu_scaled", "spectral")
        kx, ky, kz = self._k1
        sx, sy, sz = self._sigma1
        kernels.assemble_potential(f_hat[0:3], f_hat[3:9], f_hat[9], filtered, kx, ky, kz, sx, sy, sz,
                                   filtered, 1.0 / g.size, mu_hat, scaled)
        if pending is not None and pending.filter_key is not None:
            alpha, kp, dt0, step_dt = pending.filter_key
        else:
            staged = pending is not None and pending.staged
            alpha, kp, dt0 = self._stabilization(spacing, self._tension_of(area, a0), staged)
            step_dt = 0.0 if pending is None else pending.dt
        m = self._coupling_filter(alpha, kp, dt0, step_dt)
        if m is not None:
            scaled *= m
        mu = T.empty_real()
        T.backward(scaled, out=mu, overwrite_input=True, normalized=False)
        if not filtered:
            mu += factors[9] if m is None else T.backward(m * T.forward(factors[9]))
        tension, mu_a, mu_a_hat = 0.0, None, None
        if self._holds_area and self.area_tension:
            tension, mu_a_hat, mu_a = self._area_tension(phys, grad, mu, m)
            mu_hat += tension * mu_a_hat
            mu += tension * mu_a
        rows = None
        if pending is not None and pending.staged and (self._holds_area or self._holds_volume):
            rows = self._constraint_rows(phys, mu_a_hat, m)
        energy_iface = bending + self.physics.penalty_energy(area, volume, a0, v0)
        reinit_change = projection_change = 0.0
        reinitialized = False
        if pending is not None and pending.staged:
            reinit_change, projection_change, reinitialized = _staged_bookings(pending, energy_iface)
        elif pending is not None and pending.mu_hat is not None:
            if pending.projection_delta is not None:
                mid = 0.5 * (pending.mu_hat + mu_hat)
                projection_change = spectral.spectral_inner(g, mid, pending.projection_delta)
            if pending.energy_before_reinit is not None:
                reinitialized = True
                reinit_change = energy_iface - pending.energy_before_reinit - projection_change
        return LevelSetState(
            t=t,
            rho_hat=rho_hat,
            grad_rho=grad,
            potential=mu,
            potential_hat=mu_hat,
            bending_energy=bending,
            area=area,
            volume=volume,
            area_target=a0,
            volume_target=v0,
            distortion=distortion,
            spacing=spacing,
            reinitialization_energy_change=float(reinit_change),
            projection_energy_change=float(projection_change),
            coupling_filter=(alpha, kp, dt0, step_dt) if m is not None else (0.0, math.inf, math.inf, 0.0),
            reinitialized=reinitialized,
            tension=tension,
            tension_potential=mu_a,
            area_variation_hat=mu_a_hat,
            constraint_rows=rows,
            _transform=T,
            **extra,
        )

    def _measured_only(self, t, rho_hat, grad, bending, area, volume, a0, v0, distortion, spacing, pending,
                       extra) -> LevelSetState:
        """Return the level of :meth:`_complete` with ``energy_only``: energies, a staged step's bookings.

        The bookings are those of the staged branch of :meth:`_complete` (the only one that
        comes here); the coupling filter's key is the level's own, for the rebuild.
        """
        if pending is None or not pending.staged:
            raise ValueError("an energy-only level is a staged step's new level (its bookings need no μ̂)")
        energy_iface = bending + self.physics.penalty_energy(area, volume, a0, v0)
        reinit_change, projection_change, reinitialized = _staged_bookings(pending, energy_iface)
        alpha, kp, dt0 = self._stabilization(spacing, self._tension_of(area, a0), True)
        m = self._coupling_filter(alpha, kp, dt0, pending.dt)
        return LevelSetState(
            t=t, rho_hat=rho_hat, grad_rho=grad, potential=None, potential_hat=None, bending_energy=bending,
            area=area, volume=volume, area_target=a0, volume_target=v0, distortion=distortion,
            spacing=spacing, reinitialization_energy_change=float(reinit_change),
            projection_energy_change=float(projection_change),
            coupling_filter=(alpha, kp, dt0, pending.dt) if m is not None else (0.0, math.inf, math.inf, 0.0),
            reinitialized=reinitialized, tension=0.0, tension_potential=None, area_variation_hat=None,
            constraint_rows=None, _transform=self.transform, **extra,
        )

    def _window_and_norm(self, s: np.ndarray, grad_s: np.ndarray):
        """Return ``(w(s), w'(s), |∇s|_δ)`` on the nodes, ``|∇s|_δ = √(|∇s|² + δ²)``."""
        w, dw = self.window.weight_and_derivative(s)
        delta2 = self.params.gradient_regularization**2
        return w, dw, np.sqrt(np.einsum("i...,i...->...", grad_s, grad_s) + delta2)

    def _area_variation_hat(self, w, dw, a, grad_s) -> np.ndarray:
        """Return ``μ̂_A = S F[δA/δρ]``, ``δA/δρ = w'|∇s|_δ − ∇·(w ∇s/|∇s|_δ)`` (4 forward FFTs)."""
        g, T = self.grid, self.transform
        return self._filtered(T.forward(dw * a) - spectral.divergence(g, T.forward(w * grad_s / a)))

    def _area_tension(self, phys: np.ndarray, grad: np.ndarray, mu: np.ndarray, m: np.ndarray | None):
        """Return ``(σ, μ̂_A, m μ_A)``: the tension that keeps the area in the Stokes flow of the force.

        With the force ``f = (m μ + σ m μ_A)∇ρ`` (``μ_A = δA/δρ``), a Stokes fluid moves at
        ``û = P f̂/(ν|k|²)`` (``P`` the Leray projector), and the area changes at
        ``dA/dt = −⟨μ_A, u·∇ρ⟩ = −⟨f_A, u⟩``, ``f_A = m μ_A ∇ρ``.  Asking ``dA/dt = 0``
        gives, independently of ``ν``,

            σ = −⟨P f̂_A, |k|⁻² P f̂_b⟩ / ⟨P f̂_A, |k|⁻² P f̂_A⟩,        f_b = m μ ∇ρ.

        At a constrained minimum of ``F`` (``μ + σ* μ_A + p* μ_V = 0`` on the band) this
        is ``σ*``: ``μ_V ∇ρ = ∇W(ρ)`` is a gradient, which ``P`` removes, so the force
        left is a gradient too and the fluid stays at rest.  The volume's multiplier
        ``p*`` is that gradient's pressure: it needs no force of its own.  In a
        Navier–Stokes fluid ``σ`` is the quasi-static tension; the projection holds
        what inertia changes.  FFTs: 11 (``μ̂_A`` 4, ``m μ_A`` 1, ``f̂_b`` and ``f̂_A`` 6).
        """
        g, T = self.grid, self.transform
        grad_s = phys[1:4]
        w, dw, a = self._window_and_norm(phys[0], grad_s)
        mu_a_hat = self._area_variation_hat(w, dw, a, grad_s)
        mu_a = T.backward(mu_a_hat if m is None else m * mu_a_hat)
        if self._inverse_k2 is None:
            k2 = np.array(g.k2, dtype=float)
            self._inverse_k2 = np.divide(1.0, k2, out=np.zeros_like(k2), where=k2 > 0)
        pf_b = spectral.leray_project(g, T.forward(mu * grad))
        pf_a = spectral.leray_project(g, T.forward(mu_a * grad))
        den = spectral.spectral_inner(g, pf_a, self._inverse_k2 * pf_a)
        if not den > 0:  # no surface (or one the flow cannot change): nothing to hold
            return 0.0, np.zeros_like(mu_a_hat), np.zeros_like(mu_a)
        sigma = -spectral.spectral_inner(g, pf_a, self._inverse_k2 * pf_b) / den
        return float(sigma), mu_a_hat, mu_a

    # -- upkeep ----------------------------------------------------------------------
    def _residuals(self, holds: tuple, area: float, volume: float, a0: float, v0: float) -> np.ndarray | None:
        """Return the held constraints' residuals, or ``None`` when all are within tolerance."""
        return held_residual(holds, {"volume": volume, "area": area}, {"volume": v0, "area": a0},
                             {"volume": abs(v0), "area": abs(a0)}, PROJECTION_TOLERANCE)

    def _project(self, rho_hat: np.ndarray, area_target: float, volume_target: float,
                 smoothing: np.ndarray | None = None, first: np.ndarray | None = None):
        """Newton steps ``ρ ← ρ + c_V |∇ρ|_δ + c_A μ_A`` onto the held targets.

        The first step uses the exact Jacobian at the transported level, later ones the
        same (chord).  Returns ``(ρ̂, δ̂, projection)`` (``δ̂ = None`` when the targets
        already hold); the level's completion checks the result again (and iterates with
        the same Jacobian if needed).  FFTs: each evaluation of ``A, V`` 4 backward
        (``Sρ, ∇Sρ``); the Jacobian 2 forward for the volume (``ŵ``, the direction
        ``|∇ρ|_δ``) and 4 for the area (``μ̂_A``).  An evaluation is skipped when the
        observed contraction predicts the next residual below a tenth of the tolerance.
        ``first``: ``(Sρ, ∇Sρ)`` of ``ρ̂`` when known (the first evaluation's 4 FFTs saved).
        """
        g, T = self.grid, self.transform
        holds = tuple(w for w, on in zip(HELD_ORDER, (self._holds_volume, self._holds_area)) if on)
        scale = np.array([abs(volume_target) if w == "volume" else abs(area_target) for w in holds])
        proj, total, previous = None, None, None
        for iteration in range(PROJECTION_MAX_ITERATIONS):
            if iteration == 0 and first is not None:
                rho_s, grad_s = first[0], first[1:4]
            else:
                s_hat = self._filtered(rho_hat)
                rho_s = T.backward(s_hat)
                grad_s = T.backward(spectral.gradient(g, s_hat))
            area, volume, _, _ = self._functionals(np.concatenate([rho_s[None], grad_s]))
            residual = self._residuals(holds, area, volume, area_target, volume_target)
            if residual is None:
                break
            if proj is None:
                w, dw, a = self._window_and_norm(rho_s, grad_s)
                variations, directions = [], []
                for which in holds:
                    if which == "volume":
                        variations.append(self._filtered(T.forward(w)))  # δV/δρ = S w
                        directions.append(T.forward(a))  # a uniform normal displacement
                    else:
                        mu_a = self._area_variation_hat(w, dw, a, grad_s)
                        variations.append(mu_a)
                        # any direction serves Newton (the Jacobian is exact); the area's is
                        # μ_A ≈ 2wH, a curvature motion, backward where the area must grow:
                        # through the coupling filter it puts no grid-scale content the
                        # filtered bending force would not damp
                        directions.append(mu_a if smoothing is None else smoothing * mu_a)
                jac = g.decomposition.sum(np.array(  # the Jacobian in one collective
                    [[spectral.spectral_inner(g, mv, d, collective=False) for d in directions]
                     for mv in variations]))
                proj = _Projection(directions, jac, holds)
            coef = newton_coefficients(proj.jacobian, residual)
            step = sum(c * d for c, d in zip(coef, proj.directions))
            rho_hat = rho_hat + step
            total = step if total is None else total + step
            size = float(np.max(np.abs(residual) / scale))
            if previous is not None and size * (size / previous) < 0.1 * PROJECTION_TOLERANCE:
                break  # the contraction observed predicts convergence: the completion checks it
            previous = size
        return rho_hat, total, proj

    def _reinitialize(self, rho_hat: np.ndarray, area_target: float, volume_target: float):
        """Reinitialize ``ρ̂`` (:mod:`levelset.reinit`); returns ``(ρ̂_R, E(before))``.

        FFTs: the energy before it 10, ``ρ`` 1, ``ρ̂_R`` 1.
        """
        from .reinit import reinitialize  # the meshing stack: imported only when used

        T = self.transform
        before = self._energy_of(rho_hat, area_target, volume_target)
        new = reinitialize(
            self.grid, T, T.backward(rho_hat), self.profile_width, method=self.reinitialization
        )
        return T.forward(new), before

    def _carry_history(self, history: tuple, velocities: tuple, delta_hat: np.ndarray) -> tuple:
        """Shift the history by a jump ``δ``: ``N_j − F[u_j·∇δ]``.

        3 backward FFTs for ``∇δ``, 1 forward per stored term.
        """
        if not history:
            return history
        grad_delta = self.transform.backward(spectral.gradient(self.grid, delta_hat))
        out = []
        for (n_hat, h), u in zip(history, velocities):
            out.append((n_hat - self.transform.forward(np.einsum("i...,i...->...", u, grad_delta)), h))
        return tuple(out)

    # -- the bending stabilization -------------------------------------------------------
    def stabilization(self, state: LevelSetState, staged: bool = False) -> tuple[float, float, float]:
        """Return ``(α, k_p, Δt_0)`` of the stabilization at ``state`` (``(0, inf, inf)`` off).

        ``staged``: for the coupled ETDRK4 step, whose bending constant is
        :data:`STAGED_GAIN` times the Jacobi step's.
        """
        return self._stabilization(state.spacing, self._tension(state), staged)

    def _stabilization(self, spacing: float, sigma: float,
                       staged: bool = False) -> tuple[float, float, float]:
        """``(α, k_p, Δt_0)`` from the level's tension ``|σ|`` (``spacing`` is not used).

        ``k_p = 4/λ`` (:data:`PROFILE_SPECTRUM_CUTOFF`); ``Δt_0 = C_b/ω(k_max)`` the
        unstabilized bound, below which the filter is the identity; and ``α`` the
        smallest coefficient for which every filtered mode ``k > k_p`` keeps
        ``Δt m(k) ω(k) ≤ C_b`` up to the step ``Δt_p = C_b/ω(k_p)`` of the unfiltered mode
        ``k_p`` (docs/levelset.md, "Stabilization")::

            α = max_{k_p < k ≤ k_max} (Δt_p ω(k) − C_b) / (C_b (Δt_p − Δt_0)(k⁴ − k_p⁴)),

        ``ω² = κk⁵/2 + |σ|k³/2``.  Units: ``α`` in L⁴/T.  All three are continuous in
        time (a jump of the filter would be a jump of the force, which the fluid's
        extrapolation turns into an ``O(1)`` ledger residual), so the cutoff uses the
        profile's own width rather than the level spacing, which the reinitialization
        keeps near 1 (:data:`REINITIALIZATION_TOLERANCE`).
        """
        if self.bending_stabilization == "none":
            return 0.0, math.inf, math.inf
        kp = PROFILE_SPECTRUM_CUTOFF / self.profile_width
        kmax = self.grid.max_resolved_wavenumber()
        if kp >= kmax:
            return 0.0, math.inf, math.inf
        cb = BENDING_STABILITY_CONSTANT * (STAGED_GAIN if staged else 1.0)
        dt0 = cb / math.sqrt(self._omega2(kmax, sigma))
        dtp = cb / math.sqrt(self._omega2(kp, sigma))
        k = np.linspace(kp, kmax, 257)[1:]
        need = (dtp * np.sqrt(self._omega2(k, sigma)) - cb) / (cb * (dtp - dt0) * (k**4 - kp**4))
        return float(max(np.max(need), 0.0)), kp, dt0

    def _coupling_filter(self, alpha: float, kp: float, dt0: float, dt: float) -> np.ndarray | None:
        """Return ``m = 1/(1 + α (Δt − Δt_0)₊ (|k|⁴ − k_p⁴)₊)`` (spectral shape).

        ``None`` when it is the identity (``α = 0``, no step yet, or ``Δt ≤ Δt_0``).
        Cached for the last key.
        """
        if alpha <= 0 or dt <= dt0:
            return None
        key = (alpha, kp, dt0, dt)
        cached = self._coefficient_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        k2 = self.grid.k2
        m = 1.0 / (1.0 + alpha * (dt - dt0) * np.maximum(k2 * k2 - kp**4, 0.0))
        self._coefficient_cache = (key, m)
        return m

    # -- InterfaceBackend ----------------------------------------------------------------
    def initialize(
        self, distance: np.ndarray, t0: float = 0.0, velocity: np.ndarray | None = None
    ) -> LevelSetState:
        """``ρ0 = g(d)`` (the erf profile) of the signed distance ``d`` (positive inside).

        ``velocity`` (the protocol's ``u⁰``) is not needed: the level set's level-0
        quantities do not depend on the flow.
        """
        d = np.asarray(distance, dtype=float)
        if d.shape != self.grid.local_shape:
            raise ValueError(f"distance has shape {d.shape}, expected {self.grid.local_shape}")
        return self.from_indicator(erf_profile(d, self.profile_width), t0)

    def from_indicator(self, rho: np.ndarray, t0: float = 0.0) -> LevelSetState:
        """Make a state from a given indicator ``ρ`` (positive inside), taken as it is."""
        rho = np.array(rho, dtype=float)
        if rho.shape != self.grid.local_shape:
            raise ValueError(f"indicator has shape {rho.shape}, expected {self.grid.local_shape}")
        return self._complete(
            float(t0), self.transform.forward(rho), self.physics.area.target, self.physics.volume.target
        )

    def force(self, state: LevelSetState) -> np.ndarray:
        """``f = μ∇ρ`` on the nodes (``μ`` bending plus penalties)."""
        out = self.transform.empty_real((3,))
        kernels.scale_vector(state.potential, state.grad_rho, out)
        return out

    def _explicit_hat(self, state: LevelSetState, velocity: np.ndarray) -> np.ndarray:
        """``N̂ = −F[u·∇ρ]`` (1 forward FFT; not dealiased, module docstring)."""
        adv = self._buffer("advection", "real")
        kernels.dot3(np.ascontiguousarray(velocity), state.grad_rho, adv)
        out = self.transform.forward(adv)
        out *= -1.0
        return out

    def advance(self, state: LevelSetState, velocity: np.ndarray | None, dt: float) -> LevelSetState:
        """One ETD step of ``ρ_t = −u·∇ρ`` in ``u = u^n``, then the scheduled upkeep.

        Without a flow (``velocity=None``) ``ρ`` does not move: the level set has no
        relaxation of its own, and no upkeep is done (there is nothing to repair).
        """
        steps = state.steps + 1
        keep = self.integrator.history_length
        pending = _Pending(mu_hat=state.potential_hat, dt=float(dt))
        if velocity is None:
            rho_hat, history, velocities = state.rho_hat, (), ()
        else:
            n_hat = self._explicit_hat(state, velocity)
            m = self._coupling_filter(*state.coupling_filter)
            if m is not None:  # the transport sees the filter the level's force saw
                n_hat *= m
            rho_hat = self.integrator.advance(state.rho_hat, n_hat, state.history[:keep], dt)
            history = self.integrator.push(state.history, n_hat, dt)
            velocities = (velocity, *state.velocities)[:keep] if keep else ()
        rho_hat, history = self._upkeep(state, rho_hat, history, velocities, steps, velocity is not None,
                                        pending)
        return self._complete(
            state.t + dt, rho_hat, state.area_target, state.volume_target, pending=pending,
            history=history, velocities=velocities, steps=steps,
        )

    def _upkeep(self, state: LevelSetState, rho_hat: np.ndarray, history: tuple, velocities: tuple,
                steps: int, moved: bool, pending: _Pending) -> tuple[np.ndarray, tuple]:
        """Do the scheduled upkeep of the transported ``ρ̂`` of the step from ``state``.

        A reinitialization when it is due (every :attr:`reinitialize_every` steps, while
        the level spacing is off by more than the tolerance), then the projection onto
        the held constraints; ``pending`` receives what the new level books.  Returns
        ``(ρ̂, history)`` (the history carried across a reinitialization's jump).
        """
        a0, v0 = state.area_target, state.volume_target
        do_reinit = (
            moved
            and self.reinitialize_every > 0
            and steps % self.reinitialize_every == 0
            and state.distortion > self.reinitialization_tolerance
        )
        if self.reinitialize_every > 0 and self.reinitialization_tolerance == 0:
            do_reinit = moved and steps % self.reinitialize_every == 0
        if do_reinit:
            before_hat = rho_hat
            rho_hat, pending.energy_before_reinit = self._reinitialize(rho_hat, a0, v0)
            history = self._carry_history(history, velocities, rho_hat - before_hat)
        if moved and (self._holds_volume or self._holds_area):
            first = None
            if pending.staged:  # E before the projection; its geometry is the projection's first
                phys, _ = self._derivatives(rho_hat, unfiltered_gradient=False)
                pending.energy_before_projection = self._energy_of(rho_hat, a0, v0, phys)
                first = phys[:4].copy()
            rho_hat, pending.projection_delta, pending.projection = self._project(
                rho_hat, a0, v0, smoothing=self._coupling_filter(*state.coupling_filter), first=first
            )
        return rho_hat, history

    # -- the coupled ETDRK4 step's stages (StagedBackend) ----------------------------------
    def spectral_unknown(self, state: LevelSetState) -> np.ndarray:
        """Return ``ρ̂``: what the coupled ETDRK4 step's stages combine (symbol ``c = 0``)."""
        return state.rho_hat

    def rk4_coefficients(self, dt: float):
        """Return the ETDRK4 multipliers of the transport's zero symbol: the classical RK4's.

        ``E = E½ = 1``, ``Q = Δt/2``, ``F₁ = F₃ = Δt/6``, ``F₂ = Δt/3`` (broadcast views).
        """
        return self.integrator.rk4_coefficients(dt)

    def stage(self, level: LevelSetState, rho_hat: np.ndarray, t: float,
              velocity: np.ndarray | None) -> LevelSetState:
        """Return the complete level of a stage ``ρ̂`` of the step from ``level`` (no upkeep).

        Every stage of a step shares ``level``'s coupling filter, so that the force and
        the transport of each stage see the same ``m`` (the exchange stays exact at every
        stage).  FFTs: the complete level's 24 (37 with both constraints held and the
        tension: its 11, the source's rows 2).
        """
        return self._complete(t, rho_hat, level.area_target, level.volume_target,
                              pending=_Pending(filter_key=level.coupling_filter, staged=True),
                              steps=level.steps)

    def stage_rate(self, state: LevelSetState, velocity: np.ndarray | None) -> tuple[np.ndarray, float]:
        """Return ``(N̂, P_c)`` at a stage: the transport with the held constraints' source, and its power.

        ``N̂ = −m F[u·∇ρ] + Σ_X c_X m d̂_X`` with ``c`` solving ``J c = −r``,
        ``r_X = ⟨δX/δρ, −m F[u·∇ρ]⟩``: the held functionals do not change along the
        stage's rate (so the stages stay on the constraints to the scheme's order and the
        projection after the step only removes the ``O(Δt⁵)`` drift).  ``P_c`` is the
        power the constraints put into the energy law, which no energy term accounts
        for: ``⟨μ_E, s⟩`` (the source's change of ``E``; ``μ_E = μ̂ − σ μ̂_A``, the
        potential without the tension) plus ``σ⟨m μ_A ∇ρ, u⟩`` (the tension's work on
        the fluid).  FFTs: 1 (the first step of a run: 6 more for its level's rows).
        """
        if velocity is None:
            return np.zeros_like(state.rho_hat), 0.0
        g = self.grid
        n_hat = self._explicit_hat(state, velocity)
        m = self._coupling_filter(*state.coupling_filter)
        if m is not None:
            n_hat *= m
        power = 0.0
        if self._holds_area or self._holds_volume:
            rows = state.constraint_rows
            if rows is None:
                phys, _ = self._derivatives(state.rho_hat, unfiltered_gradient=False)
                rows = self._constraint_rows(phys, state.area_variation_hat, m)
            rates = g.decomposition.sum(np.array(
                [spectral.spectral_inner(g, v, n_hat, collective=False) for v in rows.variations]))
            coef = newton_coefficients(rows.jacobian, rates)
            source = sum(c * d for c, d in zip(coef, rows.directions))
            n_hat += source
            mu_e = state.potential_hat
            if state.tension != 0.0 and state.area_variation_hat is not None:
                mu_e = mu_e - state.tension * state.area_variation_hat
            power += spectral.spectral_inner(g, mu_e, source)
        if state.tension != 0.0 and state.tension_potential is not None:
            adv = self._buffer("advection", "real")
            kernels.dot3(np.ascontiguousarray(velocity), state.grad_rho, adv)
            power += float(state.tension * spectral.inner(g, adv, state.tension_potential))
        return n_hat, float(power)

    def _constraint_rows(self, phys: np.ndarray, mu_a_hat: np.ndarray | None,
                         m: np.ndarray | None) -> _ConstraintRows:
        """Return the held constraints' :class:`_ConstraintRows` from a level's ``(Sρ, ∇Sρ)``.

        FFTs: 2 forward for the volume (``w``, ``|∇Sρ|_δ``), 4 for the area unless its
        ``μ̂_A`` is given (the tension's).
        """
        g, T = self.grid, self.transform
        holds = tuple(w for w, on in zip(HELD_ORDER, (self._holds_volume, self._holds_area)) if on)
        grad_s = phys[1:4]
        w, dw, a = self._window_and_norm(phys[0], grad_s)
        variations, directions = [], []
        for which in holds:
            if which == "volume":
                variations.append(self._filtered(T.forward(w)))
                d = T.forward(a)
            else:
                d = mu_a_hat if mu_a_hat is not None else self._area_variation_hat(w, dw, a, grad_s)
                variations.append(d)
            directions.append(d if m is None else m * d)
        jac = g.decomposition.sum(np.array(  # the Jacobian in one collective
            [[spectral.spectral_inner(g, v, d, collective=False) for d in directions] for v in variations]))
        return _ConstraintRows(holds, tuple(variations), tuple(directions), jac)

    def finish_stages(self, level: LevelSetState, rho_hat: np.ndarray, t: float,
                      velocity: np.ndarray | None, dt: float, constraint_work: float = 0.0) -> LevelSetState:
        """Return the new level from the step's combined ``ρ̂``: upkeep done and booked.

        The upkeep is that of :meth:`advance` (a due reinitialization, then the
        projection).  The stages integrate the energy law along the *unprojected* path
        to the scheme's order, so each upkeep is a jump booked exactly: a
        reinitialization ``E(ρ_R) − E(ρ*)``, the projection ``E(ρ⁺) − E(ρ_R)`` plus
        ``constraint_work``, the constraints' work that the stages' quadrature of the
        power of :meth:`stage_rate` gave (the tension's on the fluid and the source's on
        ``E``; no energy of the
        level set accounts for it).  The exact booking costs 6 FFTs (``E`` before the
        projection, whose geometry the projection reuses).  A one-step scheme carries no
        history.
        """
        steps = level.steps + 1
        pending = _Pending(dt=float(dt), staged=True, constraint_work=float(constraint_work))
        rho_hat, _ = self._upkeep(level, rho_hat, (), (), steps, velocity is not None, pending)
        return self._complete(t, rho_hat, level.area_target, level.volume_target, pending=pending,
                              steps=steps)

    def finish_stages_in_zone(self, level: LevelSetState, rho_hat: np.ndarray, t: float,
                              velocity: np.ndarray | None, dt: float, retain: np.ndarray,
                              constraint_work: float = 0.0) -> tuple[LevelSetState, float]:
        """Return :meth:`finish_stages` absorbed in an outflow zone, and the energy the absorption changed.

        The same level as ``absorb(finish_stages(...), retain)``, bit for bit, and the same
        energy change, but the unabsorbed level is only measured: its force potential,
        which nothing reads, is not built (11–16 FFTs of the 164 of a paper-scene step).
        """
        steps = level.steps + 1
        pending = _Pending(dt=float(dt), staged=True, constraint_work=float(constraint_work))
        rho_hat, _ = self._upkeep(level, rho_hat, (), (), steps, velocity is not None, pending)
        measured = self._complete(t, rho_hat, level.area_target, level.volume_target, pending=pending,
                                  steps=steps, energy_only=True)
        before = self.total_energy(measured)
        new = self.absorb(measured, retain)
        return new, self.total_energy(new) - before

    def absorb(self, state: LevelSetState, retain: np.ndarray) -> LevelSetState:
        """Absorb: ``ρ ← ρ_ext + (ρ − ρ_ext)·retain``, the level rebuilt (an outflow zone).

        ``ρ_ext = −g(∞) = −λ√π/2`` is the erf profile's exterior value
        (:mod:`eulerian_vesicle.model.outflow`).

        The absorption is a smooth source (``δ = O(Δt)``, the zone's rate times the
        step), so the multistep history, made on the absorbed levels, is kept as it is;
        counters, targets, the step's upkeep and the coupling filter's step are kept.
        """
        ext = -self.profile_width * math.sqrt(math.pi) / 2.0
        rho = ext + (state.rho - ext) * retain
        rho_hat = self.transform.forward(rho)
        new = self._complete(
            state.t, rho_hat, state.area_target, state.volume_target,
            pending=_Pending(filter_key=state.coupling_filter),  # the level's filter, kept
            history=state.history, velocities=state.velocities, steps=state.steps,
        )
        return replace(
            new, reinitialization_energy_change=state.reinitialization_energy_change,
            projection_energy_change=state.projection_energy_change, reinitialized=state.reinitialized,
            _cache={},
        )

    def total_energy(self, state: LevelSetState) -> float:
        """Return ``E = F + penalties``: the sum of :meth:`energy`."""
        return float(sum(self.energy(state).values()))

    def energy(self, state: LevelSetState) -> Mapping[str, float]:
        """Named terms: ``bending`` (``F``, ``2E`` per level) and the penalties."""
        return {"bending": state.bending_energy,
                **self.physics.penalty_terms(state.area, state.volume, state.area_target,
                                             state.volume_target)}

    def dissipation(self, state: LevelSetState) -> float:
        """Zero: the transported level set has no dissipation of its own ((5.4))."""
        return 0.0

    def upkeep_energy_change(self, state: LevelSetState) -> float:
        """``E`` booked for reinitialization and projection in the step that produced ``state``."""
        return state.upkeep

    def indicator(self, state: LevelSetState) -> np.ndarray:
        """``ρ`` on the nodes (positive inside, distance-like at the membrane)."""
        return state.rho

    def measures(self, state: LevelSetState) -> InterfaceMeasures:
        """``A(ρ)`` and ``V(ρ)`` (window-averaged over the levels ``|c| < a``)."""
        return InterfaceMeasures(area=state.area, volume=state.volume)

    # -- step bounds ---------------------------------------------------------------------
    def bending_frequency(self) -> float:
        """Return ``ω(k_max) = √(κ k_max⁵/2)``, ``κ = 1/2``.

        ``k_max`` is the largest dealiased wavenumber (the fluid sees the force through
        the 2/3 mask).
        """
        k = self.grid.max_resolved_wavenumber()
        return math.sqrt(0.5 * LEVEL_SET_BENDING_MODULUS * k**5)

    def _tension(self, state: LevelSetState) -> float:
        """``|σ| = M_A |A − A0|`` of an area penalty (0 otherwise)."""
        return self._tension_of(state.area, state.area_target)

    def _tension_of(self, area: float, area_target: float) -> float:
        return abs(self.physics.area.penalty_slope(area, area_target))

    @staticmethod
    def _omega2(k: float, sigma: float) -> float:
        """``ω² = κk⁵/2 + |σ|k³/2`` of a bending(-capillary) wave of wavenumber ``k``."""
        return 0.5 * LEVEL_SET_BENDING_MODULUS * k**5 + 0.5 * sigma * k**3

    def max_stable_dt(self, state: LevelSetState, velocity: np.ndarray | None) -> float:
        """Return the smaller of the advective and the bending(-capillary) bounds.

        * Advection (explicit, AB3): ``Δt ≤ cfl / Σ_a (max|u_a|/h_a)``.
        * Bending, explicit in the fluid: ``Δt ≤ C_b/ω(k)``,
          ``ω² = κk⁵/2 + |σ|k³/2`` (``σ`` an area penalty's or multiplier's tension), at ``k = k_max``
          without the stabilization and at its cutoff ``k_p`` with it; the stabilized
          modes' own bound equals that by the choice of ``α``
          (:meth:`stabilization`).

        Without a flow (``velocity=None``) nothing moves and there is no bound.
        """
        return self._step_bound(state, velocity, staged=False)

    def staged_max_stable_dt(self, state: LevelSetState, velocity: np.ndarray | None) -> float:
        """Return the step bound inside the coupled ETDRK4 step: :data:`STAGED_GAIN` times the Jacobi one.

        With the force and the transport evaluated at the same RK4 stages there is no lag:
        the linear model of one bending mode (docs/levelset.md, "Stages") is stable to
        ``Δt ω ≤ 2.82`` (inviscid) and ``Δt λ ≤ 1.45`` (overdamped) against the Jacobi
        step's 0.72 and 0.14, and the transport's RK4 to CFL 0.9003 against AB3's 0.2303:
        both bounds are the Jacobi step's times the smaller ratio, 3.9.
        """
        return self._step_bound(state, velocity, staged=True)

    def _step_bound(self, state: LevelSetState, velocity: np.ndarray | None, staged: bool) -> float:
        """Return the advective and bending(-capillary) bounds (the staged ones ×:data:`STAGED_GAIN`)."""
        if velocity is None:
            return math.inf
        g = self.grid
        gain = STAGED_GAIN if staged else 1.0
        bound = advective_bound(velocity, g.spacing, gain * self.cfl, form=COURANT_FORM,
                                 decomposition=g.decomposition)
        # a capillary wave of the penalty's tension and of the multiplier's
        sigma = self._tension(state) + abs(state.tension)
        alpha, kp, _ = self.stabilization(state, staged)
        k_max = g.max_resolved_wavenumber()
        k = kp if alpha > 0 else k_max
        cb = gain * BENDING_STABILITY_CONSTANT
        bending = cb / math.sqrt(self._omega2(k, sigma))
        if alpha > 0 and self._holds_area and not self.area_tension and not staged:
            # an area held by the projection alone is a backwards curvature motion the
            # factor does not see: the stabilized bound is capped at a measured multiple
            # of the unstabilized one (SMEREKA_PROJECTED_GAIN); with the tension in the
            # force, or in the staged step (the constraints in its stage rates), no cap
            # is needed (measured)
            plain = cb / math.sqrt(self._omega2(k_max, sigma))
            bending = min(bending, SMEREKA_PROJECTED_GAIN * plain)
        return min(bound, bending)

    # -- checkpoints -----------------------------------------------------------------------
    def to_arrays(self, state: LevelSetState) -> dict[str, np.ndarray]:
        """``ρ̂``, the history with its velocities and steps, targets, counters."""
        out = {
            "t": np.array(state.t),
            "rho_hat": state.rho_hat,
            "area_target": np.array(state.area_target),
            "volume_target": np.array(state.volume_target),
            "steps": np.array(state.steps),
            "reinitialization_energy_change": np.array(state.reinitialization_energy_change),
            "projection_energy_change": np.array(state.projection_energy_change),
            "coupling_filter": np.array(state.coupling_filter, dtype=float),
            "reinitialized": np.array(state.reinitialized),
            **history_to_arrays(state.history),
        }
        for j, u in enumerate(state.velocities):
            out[f"history_velocity{j}"] = u
        return out

    def from_arrays(self, arrays: Mapping[str, np.ndarray]) -> LevelSetState:
        """Inverse of :meth:`to_arrays` (``ρ̂`` and the history are stored: exact)."""
        history = history_from_arrays(arrays)
        velocities = tuple(
            np.array(arrays[f"history_velocity{j}"])
            for j in range(len(history))
            if f"history_velocity{j}" in arrays
        )
        state = self._complete(
            float(arrays["t"]),
            np.array(arrays["rho_hat"]),
            float(arrays["area_target"]),
            float(arrays["volume_target"]),
            # the filter the level was made with, as stored (a staged step's constant differs)
            pending=_Pending(filter_key=tuple(float(v) for v in np.atleast_1d(
                arrays.get("coupling_filter", np.array([0.0, math.inf, math.inf, 0.0]))))),
            history=history,
            velocities=velocities,
            steps=int(arrays["steps"]),
        )
        return replace(
            state,
            reinitialization_energy_change=float(arrays["reinitialization_energy_change"]),
            projection_energy_change=float(arrays["projection_energy_change"]),
            reinitialized=bool(arrays.get("reinitialized", False)),
            _cache={},
        )

    # -- what the run's blow-up guard says of the resolution -------------------------
    def resolved_width(self, state: LevelSetState) -> float:
        """Return :data:`RESOLVED_CELLS` grid spacings (length).

        A sharp surface needs a node on each side of each wall to keep two walls apart on
        the grid.
        """
        return RESOLVED_CELLS * min(self.grid.spacing)

    def resolution_hint(self, state: LevelSetState) -> str | None:
        """Name the resolution a blow-up may come from: nothing beyond the step bound.

        The level set's width is the grid's; its step bound (:meth:`max_stable_dt`),
        which the guard reports anyway, already carries the resolution.
        """
        return None


def kernels_axes(k: tuple) -> tuple[np.ndarray, ...]:
    """Return the broadcast wavenumber arrays of :attr:`Grid.k` as contiguous 1D arrays."""
    return tuple(np.ascontiguousarray(np.asarray(ka, dtype=float).ravel()) for ka in k)


def _filter_axes(grid: Grid, params: LevelSetParameters) -> tuple[np.ndarray, ...]:
    """Return the filter's per-axis factors ``exp(−α(|n_a|/(N_a/2))^p)`` (1 when unfiltered)."""
    out = []
    for a in range(grid.ndim):
        modes = np.abs(np.asarray(grid.k_full[a], dtype=float).ravel()) * grid.lengths[a] / (2 * np.pi)
        if params.filter == "none":
            out.append(np.ones_like(modes))
        else:
            out.append(np.exp(-params.filter_strength * (modes / (grid.shape[a] / 2)) ** params.filter_order))
    return tuple(np.ascontiguousarray(v) for v in out)
