"""The phase field's scene table ``[phasefield]`` and its declaration to the core.

:class:`PhaseFieldConfig` holds the keywords of
:class:`phasefield.backend.PhaseFieldBackend` (after ``grid, transform, physics``) with
their defaults, ranges and names; :data:`SPEC` declares the backend to the registry
(:data:`eulerian_vesicle.model.backend.BACKENDS`): its compiled kernels, its memory at a
run's peak and its load-time rules that read the rest of the scene.

A light module: the standard library, the core's declaration helpers and the time
schemes' constants, no numerics of the backend, so that a scene is validated before
they are imported.  The constants below are the backend's defaults; its heavy modules
import them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from eulerian_vesicle.errors import SceneError
from eulerian_vesicle.model.config import BackendContext, BackendSpec, param
from eulerian_vesicle.numerics.timestepping import MAX_CFL

__all__ = [
    "PhaseFieldConfig",
    "SPEC",
    "PHASEFIELD_SCHEMES",
    "DEFAULT_SCHEME",
    "VOLUME_FUNCTIONALS",
    "DEFAULT_MOBILITY",
    "DEFAULT_STABILIZATION",
    "DEFAULT_INTERFACE_WIDTH_CELLS",
    "DEFAULT_CFL",
    "DEFAULT_SAV_RELAXATION",
    "MIN_INTERFACE_CELLS",
    "WARN_INTERFACE_CELLS",
    "PHASEFIELD_ETD_CFL_WARN",
    "MEMORY_FIELDS",
]

#: ``ε/h`` by default: the paper's ``ε = 0.2454`` at ``64³`` on ``[−π, π)³``; the
#: discretization error of ``G_h`` is ``≲ 1e-9`` there (:mod:`phasefield.functional`).
DEFAULT_INTERFACE_WIDTH_CELLS = 2.5

#: Default mobility ``γ`` (length⁴ per energy·time).  The paper's asymptotics (§4) need
#: ``γ ≪ ε³`` (``ε³ = 0.0148`` at the paper's ``ε``) so that the relaxation does not
#: compete with transport; ``1e-3`` is ``ε³/15`` there, while the profile still relaxes
#: at the rate ``γ·4/(c0 ε³) ≈ 0.07`` per unit time.  Scenes with strong flows need a
#: larger ``γ`` to keep the profile resolved (``studies/paper_scene.py``).
DEFAULT_MOBILITY = 1e-3

#: Default ``σ``: 1, the exact bulk Hessian (module docstring: no bulk remainder, no
#: large-step overshoot; the largest step with a monotone ``G_ε`` is largest there).
DEFAULT_STABILIZATION = 1.0

#: Default advective CFL number of the explicit transport ``u·∇φ``.  ETD2 treats it like
#: Adams–Bashforth 2, which amplifies the eigenvalues ``iθ`` (``θ = π·CFL``) by
#: ``≈ 1 + θ⁴/4`` per step unless ``c`` damps them (only for large ``γ``).  Measured on
#: the paper's jet (64³, γ = 1e-3, prescribed flow): blow-up within 36 steps at CFL 0.3
#: and 11 at 0.5; at 0.2, ``G_ε`` agrees with CFL 0.05 to 1e-4 over 1000 steps (32³) and
#: the coupled scene with a quarter step to 0.2 % (``studies/calibration/phasefield_stability.py``).
DEFAULT_CFL = 0.2

#: The phase field's time schemes: ``"sav"`` (relaxed scalar auxiliary variable,
#: :mod:`phasefield.sav`: a modified energy decreases at every ``Δt``), ``"etd2"`` and
#: ``"etd1"`` (exponential time differencing, stable for a bounded ``Δt``).
PHASEFIELD_SCHEMES = ("sav", "etd2", "etd1")

#: Default scheme: the energy-stable one (``docs/phasefield.md`` compares them).
DEFAULT_SCHEME = "sav"

#: ``η`` of the SAV relaxation: the fraction of the physical dissipation ``γΔt‖μ‖²``
#: that relaxing ``r`` towards the true energy may give back (besides all of the
#: numerical dissipation).  ``Ẽ`` then still falls by ``(1 − η)γΔt‖μ‖²`` a step.
#: Jiang, Zhang & Zhao (2022) use values in ``[0, 1)``; 0.5 lets the modified energy
#: track the true one even when a large step's linearization is poor.
DEFAULT_SAV_RELAXATION = 0.5

#: The volume functionals ``V = ∫ g(φ)``: ``"interface"``, ``g = (3φ − φ³)/2`` (the
#: default: ``g'(±1) = 0``), and ``"bulk"``, ``g = φ`` (the paper's ``∫φ``).
VOLUME_FUNCTIONALS = ("interface", "bulk")

#: Interface widths below this many grid spacings are refused at load (the profile is
#: not resolved at all); below :data:`WARN_INTERFACE_CELLS` a warning is raised.
MIN_INTERFACE_CELLS = 1.0
WARN_INTERFACE_CELLS = 2.0

#: Above this ``phasefield.cfl`` an ETD-scheme phase field gets a warning (the measured
#: limit of :data:`DEFAULT_CFL`).
PHASEFIELD_ETD_CFL_WARN = 0.2

#: Grid fields (float64 arrays of ``N³``) the phase field holds at a run's peak, fitted
#: to the measured peaks with the rest of :data:`eulerian_vesicle.run.memory.FIELDS`
#: (``benchmarks/bench_memory.py``).
MEMORY_FIELDS = {
    "backend.phasefield": 23.0,     # φ, φ̂, ∇φ, the functional's terms, the SAV step
    "backend.phasefield.etd": 24.0,
    "coupled.phasefield": 27.0,     # the force, the transport history (with a dynamic fluid)
    "coupled.phasefield.energy-stable": 11.0,
}


@dataclass(frozen=True)
class PhaseFieldConfig:
    """The ``[phasefield]`` table: the keywords of :class:`phasefield.backend.PhaseFieldBackend`."""

    interface_width: float | None = param(
        None, unit="length",
        doc="`ε`, the interface width; give this or `interface_width_cells` (unset: by cells)")
    interface_width_cells: float | None = param(
        None, unit="grid spacings",
        doc=f"`ε/h`; unset: {DEFAULT_INTERFACE_WIDTH_CELLS:g} (at least {MIN_INTERFACE_CELLS:g}, a warning "
            f"below {WARN_INTERFACE_CELLS:g})")
    mobility: float = param(
        DEFAULT_MOBILITY, low=0.0, low_inclusive=False, unit="length⁴/(energy·time)",
        doc="`γ` of the relaxation `φ_t = −γξ`; the paper's asymptotics need `γ ≪ ε³`")
    stabilization: float = param(
        DEFAULT_STABILIZATION, low=1.0,
        doc="`σ` of the implicit symbol, a multiple of the bulk Hessian (1: exact)")
    constraint_projection: bool = param(
        True, doc="Newton-restore the multiplier constraints after each step")
    cfl: float = param(
        DEFAULT_CFL, low=0.0, low_inclusive=False,
        doc="advective bound `cfl·h/max|u|` of the explicit transport `u·∇φ`")
    scheme: str = param(
        DEFAULT_SCHEME, choices=PHASEFIELD_SCHEMES,
        doc="time scheme: `sav` (energy-stable, first order), `etd2` (its designed ETD scheme), `etd1`")
    volume_functional: str = param(
        "interface", choices=VOLUME_FUNCTIONALS,
        doc="`V = ∫g(φ)`: `interface`, `g = (3φ − φ³)/2`; `bulk`, `g = φ` (the paper's `∫φ`)")
    sav_relaxation: float = param(
        DEFAULT_SAV_RELAXATION, low=0.0, high=1.0,
        doc="`η`: the fraction of the physical dissipation the SAV relaxation may give back")


def _check_width(config: PhaseFieldConfig, ctx: BackendContext, warn: list[str]) -> None:
    """Check the interface width against the grid: refused below 1 spacing, a warning below 2."""
    if config.interface_width is not None and config.interface_width_cells is not None:
        raise SceneError(f"scene keys '{ctx.key('interface_width')}' = {config.interface_width!r} and "
                         f"'{ctx.key('interface_width_cells')}' = {config.interface_width_cells!r}: "
                         "give one of them, not both")
    h = ctx.h
    if config.interface_width is not None:
        key, value, cells = "interface_width", config.interface_width, config.interface_width / h
    elif config.interface_width_cells is not None:
        key, value = "interface_width_cells", config.interface_width_cells
        cells = value
    else:
        return
    if not cells >= MIN_INTERFACE_CELLS:
        raise SceneError(
            f"scene key '{ctx.key(key)}' = {value!r}: the interface is {cells:.3g} grid "
            f"spacings wide; it must be at least {MIN_INTERFACE_CELLS:g} (h = {h:.4g})"
        )
    if cells < WARN_INTERFACE_CELLS:
        warn.append(
            f"scene key '{ctx.key(key)}' = {value!r}: the interface is only {cells:.3g} grid "
            f"spacings wide (< {WARN_INTERFACE_CELLS:g}); the profile is under-resolved and the run may "
            "be inaccurate or unstable"
        )


def _check_stepping(config: PhaseFieldConfig, ctx: BackendContext, warn: list[str]) -> None:
    """Check the transport's CFL number against its scheme (:data:`MAX_CFL`)."""
    cfl, scheme = config.cfl, config.scheme
    # The SAV step transports φ by Adams-Bashforth 3 (the weights of a zero-symbol
    # ETD3; phasefield/backend.py): stable on the imaginary axis for CFL <= MAX_CFL["etd3"].
    if scheme == "sav" and cfl > MAX_CFL["etd3"]:
        raise SceneError(
            f"scene key '{ctx.key('cfl')}' = {cfl!r}: must be in (0, {MAX_CFL['etd3']:.4g}] with the phase "
            f"field's scheme \"sav\": its transport u·∇φ is Adams-Bashforth 3, stable on the imaginary "
            f"axis for CFL <= {MAX_CFL['etd3']:.4g} (scene.MAX_CFL)")
    if scheme in ("etd2", "etd1") and cfl > PHASEFIELD_ETD_CFL_WARN:
        warn.append(
            f"scene key '{ctx.key('cfl')}' = {cfl!r}: the phase field's {scheme} transport is "
            f"Adams-Bashforth {scheme[-1]}, unstable on the imaginary axis at every CFL unless the stiff "
            f"symbol damps it; measured on the paper's jet it blew up at 0.3 and held at "
            f"{PHASEFIELD_ETD_CFL_WARN:g} (phasefield/config.py, DEFAULT_CFL)")
    # ETD2 is the designed ETD scheme: its stiff symbol damps the largest wavenumbers
    # that AB2 would amplify (docs/phasefield.md, "The phase-field backend's steps"); ETD1 is not held.
    if scheme == "etd1" and ctx.advected:
        warn.append(
            f"scene key '{ctx.key('scheme')}' = 'etd1': with fluid.model = \"{ctx.fluid_model.value}\" "
            "the phase field is advected, and etd1 (exponential Euler) is unstable on the imaginary axis at "
            "every CFL; only the stiff symbol's damping holds it; \"etd2\" is the designed scheme"
        )


def _check_volume_target(ctx: BackendContext) -> None:
    """``membrane.volume.target`` is a value of ``V = ∫φ``: in ``(−|Ω|, 0)``.

    A vesicle encloses less than half the box, and a value >= 0 is almost surely an
    enclosed volume given by mistake.
    """
    volume = ctx.membrane.volume
    if volume.mode == "off" or volume.target is None:
        return
    v, box = volume.target, ctx.box_volume
    if not -box < v < 0:
        raise SceneError(
            f"scene key 'membrane.volume.target' = {v!r}: must be in (-|Omega|, 0) = ({-box:.6g}, 0): "
            "the phase field's volume functional is V = int phi = 2 x enclosed volume - |Omega| "
            f"(this value encloses "
            f"{(v + box) / 2:.6g} of the box's {box:.6g}; a vesicle encloses less than half of it); "
            "omit the target to hold the initial value"
        )


def check(config: PhaseFieldConfig, ctx: BackendContext) -> list[str]:
    """Apply the phase field's load-time rules; return the warnings (``SceneError`` for a refusal)."""
    warn: list[str] = []
    _check_width(config, ctx, warn)
    _check_stepping(config, ctx, warn)
    if ctx.membrane is not None:
        _check_volume_target(ctx)
    return warn


def memory(config: PhaseFieldConfig, ctx: BackendContext) -> dict[str, float]:
    """Grid fields at the peak: the phase field's state and, with a dynamic fluid, the coupling's."""
    key = "backend.phasefield" if config.scheme == "sav" else "backend.phasefield.etd"
    parts = {key: MEMORY_FIELDS[key]}
    if ctx.dynamic:
        key = "coupled.phasefield.energy-stable" if ctx.coupling == "energy-stable" else "coupled.phasefield"
        parts[key] = MEMORY_FIELDS[key]
    return parts


#: The phase field as the registry knows it.
SPEC = BackendSpec(
    name="phasefield",
    config=PhaseFieldConfig,
    target="phasefield.backend:PhaseFieldBackend",
    kernel_modules=(("phasefield", "_sav_kernels.py", 3), ("phasefield", "_functional_kernels.py", 3),
                    ("phasefield", "_spectral_kernels.py", 3)),
    check=check,
    memory=memory,
)
