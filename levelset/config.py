"""The level set's scene table ``[levelset]`` and its declaration to the core.

:class:`LevelSetConfig` holds the keywords of :class:`levelset.backend.LevelSetBackend`
(after ``grid, transform, physics``) with their defaults, ranges and names; :data:`SPEC`
declares the backend to the registry (:data:`eulerian_vesicle.model.backend.BACKENDS`):
its compiled kernels (and the ruler's, which its reinitialization uses), its memory at
a run's peak and its load-time rules that read the rest of the scene.

A light module: the standard library, the core's declaration helpers and the time
schemes' constants, no numerics of the backend, so that a scene is validated before
they are imported.  The constants below are the backend's defaults; its heavy modules
import them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from eulerian_vesicle.errors import SceneError
from eulerian_vesicle.model.config import BackendContext, BackendSpec, param
from eulerian_vesicle.numerics.timestepping import MAX_CFL, SCHEMES

__all__ = [
    "LevelSetConfig",
    "SPEC",
    "ENERGIES",
    "FILTERS",
    "REINITIALIZATION_METHODS",
    "BENDING_STABILIZATIONS",
    "DEFAULT_CFL",
    "DEFAULT_LOCALIZATION_HALF_WIDTH_CELLS",
    "DEFAULT_LOCALIZATION_POWER",
    "DEFAULT_PROFILE_WIDTH_CELLS",
    "DEFAULT_FILTER_ORDER",
    "DEFAULT_REINITIALIZE_EVERY",
    "REINITIALIZATION_TOLERANCE",
    "MEMORY_FIELDS",
]

#: The averaged energies the backend offers (:mod:`levelset.energy`).
ENERGIES = ("localized", "all-levels")

#: Spectral filters accepted by :attr:`levelset.geometry.LevelSetParameters.filter`.
FILTERS = ("none", "exponential")

#: Reinitialization methods (:mod:`levelset.reinit`).
REINITIALIZATION_METHODS = ("closest-point",)

#: Bending stabilizations (:mod:`levelset.backend`'s docstring, docs/levelset.md).
BENDING_STABILIZATIONS = ("smereka", "none")

#: ``a/h`` of the window ``|ρ| < a`` by default.  The localized force differentiates
#: ``w(ρ)`` spectrally, so the window should span many cells; but the levels it averages
#: are offsets of ``Σ``, which turn singular at the focal distance (``0.27`` inside the
#: rim of the paper's disc, 2.7 cells at 64³).  3 cells (6 across) is the compromise: on
#: that disc at 64³, ``F/2`` is within 1.5 % (0.948-thick disc) and 4 % (0.809-thick) of
#: the exact ``E``.
DEFAULT_LOCALIZATION_HALF_WIDTH_CELLS = 3.0

#: Power ``p`` of the window ``cos^{2p}`` (:class:`~levelset.geometry.LocalizationWindow`).
DEFAULT_LOCALIZATION_POWER = 3

#: ``λ/h`` of the indicator profile ``g(d) = λ(√π/2) erf(d/λ)``.  At ``λ = 5h`` the window
#: ``|ρ| < 3h`` lies where ``g' > 0.69`` (levels still spaced like distances), and a kink
#: of ``d`` at the distance ``D`` is damped by ``e^{−D²/λ²}`` (1.3e-3 at 13 cells).
DEFAULT_PROFILE_WIDTH_CELLS = 5.0

#: Order ``p`` of the default exponential filter ``exp(−36 (|n|/(N/2))^p)`` of the energy.
#: ``p = 8`` keeps ``σ > 0.87`` below half the Nyquist wavenumber and ``σ = 0.25`` at the
#: fluid's 2/3 cutoff (modes the fluid never sees), and removes what aliasing and Gibbs
#: put above it.  Measured (erf profile, window 3 cells): the bending force on a sphere
#: (zero in the continuum) falls from max 11 to 0.26 at 64³ (6.6 to 0.055 at 32³) while
#: ``F/2E − 1`` stays −5.7e-5; the spurious currents around a sphere at rest fall 2–6×
#: (``tests/test_levelset_backend.py``); and the paper's disc in the jet runs to
#: ``t = 0.0257`` at 48³ and 64³, where without the filter it blows up at ``t ≈ 0.019``.
DEFAULT_FILTER_ORDER = 8

#: Reinitialize every this many steps by default (when the spacing has left the
#: tolerance).  The paper's jet shears the levels around the membrane by
#: ``|∂_r u_z| Δt ≈ 0.04`` per step at CFL 0.2, so ``|∇ρ|`` departs from 1 by ≈ 20 %
#: between reinitializations; without them the window collapses in the shear layer and
#: the run blows up (``t ≈ 0.012`` at 64³, ``t ≈ 0.019`` at 48³ with the filter).  Cost at
#: 64³: one reinitialization ≈ 2–4 s against ≈ 0.04 s per coupled step.
DEFAULT_REINITIALIZE_EVERY = 5

#: Reinitialize when the level spacing ``s = |∇Sρ|/g'(g⁻¹(Sρ))`` departs from the
#: profile's (``s = 1``) by more than this anywhere within
#: :data:`levelset.backend.SPACING_BAND_CELLS` of the membrane.  The paper's jet shears
#: the levels by ``|∂_r u_z|Δt ≈ 0.04`` a step at CFL 0.2, so 0.1 reinitializes every 2–3
#: steps there, well before the window collapses (the old fixed cadence of 5 steps let
#: ``s`` reach 1.2); a relaxation, whose levels strain slowly, rarely reaches it.  ``0``
#: reinitializes at every check.
REINITIALIZATION_TOLERANCE = 0.1

#: Advective bound ``Δt Σ_a max|u_a|/h_a ≤ cfl``: AB3 (ETD3 with the zero symbol) damps
#: spectral advection up to ``θ = π·cfl = 0.72`` (cfl 0.23); 0.2 keeps a margin.
DEFAULT_CFL = 0.2

#: Grid fields (float64 arrays of ``N³``) the level set holds at a run's peak, fitted to
#: the measured peaks with the rest of :data:`eulerian_vesicle.run.memory.FIELDS`
#: (``benchmarks/bench_memory.py``).
MEMORY_FIELDS = {
    "backend.levelset": 54.0,       # ρ̂, ρ, the curvature terms, the localized energy's arrays
    "coupled.levelset": 37.0,       # the velocities of the transport history, the force
    # the coupled ETDRK4 step's stage levels and rates (measured: the paper's scene at 64³,
    # peak 545.2 MiB staged against 511.2 MiB in the Jacobi step, 17 fields of 2 MiB)
    "coupled.levelset.staged": 17.0,
}


@dataclass(frozen=True)
class LevelSetConfig:
    """The ``[levelset]`` table: the keywords of :class:`levelset.backend.LevelSetBackend`."""

    energy: str = param(
        "localized", choices=ENERGIES,
        doc="`F` of the window `w(ρ)` (the membrane's neighbourhood) or of every level (the paper's (5.2))")
    localization_half_width_cells: float = param(
        DEFAULT_LOCALIZATION_HALF_WIDTH_CELLS, low=0.0, low_inclusive=False, unit="grid spacings",
        doc="`a/h` of the window `|ρ| < a`; it also defines the area and volume functionals")
    localization_power: int = param(
        DEFAULT_LOCALIZATION_POWER, low=1,
        doc="`p` of the window `cos^{2p}` (`C^{2p−1}`)")
    gradient_regularization: float | None = param(
        None, low=0.0,
        doc="`δ` of `|∇ρ|_δ`; unset: by energy (`levelset.backend.DEFAULT_GRADIENT_REGULARIZATION`)")
    filter: str = param(
        "exponential", choices=FILTERS,
        doc="the geometry's spectral filter `σ(k)`: the energy is that of `Sρ` (still exact)")
    filter_order: int = param(
        DEFAULT_FILTER_ORDER, low=2,
        doc="`p` of the filter `σ(k) = Π_a exp(−α(|n_a|/(N_a/2))^p)`")
    filter_strength: float = param(
        36.0, low=0.0, low_inclusive=False,
        doc="`α` of the filter")
    profile_width_cells: float = param(
        DEFAULT_PROFILE_WIDTH_CELLS, low=0.0, low_inclusive=False, unit="grid spacings",
        doc="`λ/h` of the indicator profile `g(d) = λ(√π/2) erf(d/λ)`")
    reinitialize_every: int = param(
        DEFAULT_REINITIALIZE_EVERY, low=0, unit="steps",
        doc="check for a reinitialization every this many steps (with a flow); 0: never")
    reinitialization_tolerance: float = param(
        REINITIALIZATION_TOLERANCE, low=0.0,
        doc="skip a reinitialization while the level spacing near the membrane is within this of 1; "
            "0: never skip")
    reinitialization: str = param(
        "closest-point", choices=REINITIALIZATION_METHODS,
        doc="the reinitialization method (high-order closest points, `levelset.reinit`)")
    bending_stabilization: str = param(
        "smereka", choices=BENDING_STABILIZATIONS,
        doc="the semi-implicit stabilization of the bending term (the identity below the unstabilized bound)")
    volume_correction: bool = param(
        False, doc="project the volume back to its target after every step (implied by volume multipliers)")
    area_tension: bool = param(
        True, doc="with area multipliers, put the area's tension into the force (the quasi-static Stokes "
                  "multiplier that keeps dA/dt = 0), so that an equilibrium stays at rest")
    cfl: float = param(
        DEFAULT_CFL, low=0.0, low_inclusive=False, high=1.0,
        doc="advective bound `Δt Σ_a max|u_a|/h_a ≤ cfl` of the transport (at most `MAX_CFL[scheme]`)")
    scheme: str = param(
        "etd3", choices=tuple(SCHEMES),
        doc="the transport's multistep scheme (`etd3`: Adams–Bashforth 3, stable advection)")


def _check_stepping(config: LevelSetConfig, ctx: BackendContext) -> None:
    """Check the transport's scheme and CFL number against :data:`MAX_CFL`.

    The transport is pure advection (a zero symbol): Adams–Bashforth on the imaginary
    axis, so the table applies directly.
    """
    scheme, cfl = config.scheme, config.cfl
    if ctx.advected and MAX_CFL[scheme] == 0:
        raise SceneError(
            f"scene key '{ctx.key('scheme')}' = {scheme!r}: with fluid.model = "
            f"\"{ctx.fluid_model.value}\" the level set is advected, and {scheme} is unstable on the "
            "imaginary axis at every CFL (it amplifies each advected mode at every step); use \"etd3\" "
            f"(stable for CFL <= {MAX_CFL['etd3']:.4g})"
        )
    if MAX_CFL[scheme] > 0 and cfl > MAX_CFL[scheme]:
        raise SceneError(
            f"scene key '{ctx.key('cfl')}' = {cfl!r}: must be in (0, {MAX_CFL[scheme]:.4g}]: the level "
            f"set's {scheme} transport is stable on the imaginary axis for CFL <= {MAX_CFL[scheme]:.4g} "
            "(scene.MAX_CFL)"
        )


def _check_volume_target(ctx: BackendContext) -> None:
    """``membrane.volume.target`` is the enclosed volume: in ``(0, |Ω|)``."""
    volume = ctx.membrane.volume
    if volume.mode == "off" or volume.target is None:
        return
    v, box = volume.target, ctx.box_volume
    if not 0 < v < box:
        raise SceneError(
            f"scene key 'membrane.volume.target' = {v!r}: must be in (0, |Omega|) = (0, {box:.6g}) "
            "(the enclosed volume; omit it to hold the initial volume)"
        )


def _check_spontaneous_curvature(ctx: BackendContext) -> None:
    """Refuse a spontaneous curvature: the averaged energy (5.2), ``∫|∇ρ|H²``, has none."""
    kappa = ctx.membrane.spontaneous_curvature
    if kappa != 0:
        raise SceneError(
            f"scene key 'membrane.spontaneous_curvature' = {kappa!r}: must be 0 with the level set: its "
            "averaged energy (5.2), int |grad rho| H^2, has no spontaneous curvature"
        )


def check(config: LevelSetConfig, ctx: BackendContext) -> list[str]:
    """Apply the level set's load-time rules (``SceneError`` for a refusal); it warns of nothing."""
    _check_stepping(config, ctx)
    if ctx.membrane is not None:
        _check_spontaneous_curvature(ctx)
        _check_volume_target(ctx)
    return []


def memory(config: LevelSetConfig, ctx: BackendContext) -> dict[str, float]:
    """Grid fields at the peak: the level set's state and, with a dynamic fluid, the coupling's."""
    parts = {"backend.levelset": MEMORY_FIELDS["backend.levelset"]}
    if ctx.dynamic:
        parts["coupled.levelset"] = MEMORY_FIELDS["coupled.levelset"]
        if ctx.time_scheme == "etdrk4" and ctx.coupling == "jacobi":
            parts["coupled.levelset.staged"] = MEMORY_FIELDS["coupled.levelset.staged"]
    return parts


def reinitializes(config: LevelSetConfig, ctx: BackendContext) -> bool:
    """Whether a flow carries the level set (its profile then drifts and is rebuilt)."""
    return ctx.advected and ctx.flow_kind != "zero"


#: The level set as the registry knows it.
SPEC = BackendSpec(
    name="levelset",
    config=LevelSetConfig,
    target="levelset.backend:LevelSetBackend",
    kernel_modules=(("levelset", "kernels.py", 10), ("levelset", "_reinit_kernels.py", 4)),
    uses_ruler_kernels=True,  # the reinitialization's closest-point projection
    check=check,
    memory=memory,
    reinitializes=reinitializes,
)
