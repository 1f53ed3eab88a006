"""The interface a membrane model offers the shared driver, and the backend registry.

Both backends — ``phasefield`` (paper §2) and ``levelset`` (paper §5) — satisfy
:class:`InterfaceBackend` structurally; the driver (:mod:`.coupling`), the ledger
(:mod:`.energy`), the surface diagnostics and the CLI use only these methods and
never ask which backend they hold.

A backend's state ``S`` is its own frozen dataclass, *complete at its time level*:
``advance`` and ``initialize`` return a state whose force, energy and dissipation are
already evaluated (they are needed exactly once per step, by the force on the fluid
and by the ledger), so the accessors below are cheap reads and nothing is computed
twice.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Protocol, TypeVar, runtime_checkable

import numpy as np

from ..numerics.fft import Transform
from ..numerics.grid import Grid

__all__ = [
    "InterfaceBackend",
    "InterfaceMeasures",
    "MembranePhysics",
    "ConstraintSpec",
    "BACKENDS",
    "make_backend",
    "CONSTRAINT_MODES",
    "BackendConfigError",
]

S = TypeVar("S")

#: How a scene holds the area or the volume: Lagrange multipliers (exactly, up to the
#: time discretization), a quadratic penalty (the paper's simulation, §3), or not at all.
CONSTRAINT_MODES = ("multipliers", "penalty", "off")


@dataclass(frozen=True)
class ConstraintSpec:
    """One constraint (area or volume).

    Attributes
    ----------
    mode : str
        One of :data:`CONSTRAINT_MODES`.
    target : float or None
        The value to hold (the backend's functional: ``S_ε`` or ``V`` for the phase
        field); ``None`` holds the initial value.
    stiffness : float
        Penalty modulus ``M`` of ``(M/2)(X − X0)²`` (energy per squared unit); used only
        with ``mode = 'penalty'``.
    """

    mode: str = "off"
    target: float | None = None
    stiffness: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in CONSTRAINT_MODES:
            raise ValueError(f"constraint mode {self.mode!r} is not one of {', '.join(CONSTRAINT_MODES)}")
        if self.mode == "penalty" and not self.stiffness > 0:
            raise ValueError(f"a penalty constraint needs stiffness > 0, got {self.stiffness!r}")

    @property
    def penalized(self) -> bool:
        """Whether the constraint is a penalty (it then has an energy and a slope)."""
        return self.mode == "penalty"

    def target_or(self, initial: float) -> float:
        """Return the value to hold: :attr:`target`, or ``initial`` where none is given.

        ``initial`` is the initial value.
        """
        return initial if self.target is None else float(self.target)

    def penalty_energy(self, value: float, target: float) -> float:
        """``(M/2)(X − X0)²`` of a penalty (energy units), 0 otherwise."""
        return 0.5 * self.stiffness * (value - target) ** 2 if self.penalized else 0.0

    def penalty_slope(self, value: float, target: float) -> float:
        """``dE/dX = M (X − X0)`` of a penalty (energy per unit of ``X``), 0 otherwise.

        The penalty's force is this slope times the variation ``δX/δ(field)``: for the
        area it is a tension, for the volume a pressure.
        """
        return self.stiffness * (value - target) if self.penalized else 0.0


@dataclass(frozen=True)
class MembranePhysics:
    """Physical parameters shared by both backends (a backend swap compares like with like).

    Attributes
    ----------
    spontaneous_curvature : float
        ``κ`` of ``E = ∫ ½ (H − κ)² dS`` (docs/conventions.md; bending modulus ``κ0 = 1``).
    area, volume : ConstraintSpec
        How the membrane area and the enclosed volume are held.
    """

    spontaneous_curvature: float = 0.0
    area: ConstraintSpec = ConstraintSpec()
    volume: ConstraintSpec = ConstraintSpec()

    def penalty_terms(self, area: float, volume: float, area_target: float,
                      volume_target: float) -> dict[str, float]:
        """Return the penalty energy terms of the penalized constraints.

        The terms (``area_penalty``, ``volume_penalty``) are named as in
        :data:`eulerian_vesicle.model.energy_terms.ENERGY_TERMS`; a constraint held
        otherwise has no term.
        """
        out = {}
        if self.area.penalized:
            out["area_penalty"] = self.area.penalty_energy(area, area_target)
        if self.volume.penalized:
            out["volume_penalty"] = self.volume.penalty_energy(volume, volume_target)
        return out

    def penalty_energy(self, area: float, volume: float, area_target: float, volume_target: float) -> float:
        """Return the sum of :meth:`penalty_terms` (energy units)."""
        return self.area.penalty_energy(area, area_target) + self.volume.penalty_energy(volume, volume_target)


@dataclass(frozen=True)
class InterfaceMeasures:
    """What a backend's own functionals say of its surface (not the mesh's numbers).

    ``area`` is the backend's area functional (``S_ε`` for the phase field) and
    ``volume`` the enclosed volume (``(V + |Ω|)/2`` for the phase field).
    """

    area: float
    volume: float


@runtime_checkable
class InterfaceBackend(Protocol[S]):
    """What a membrane model offers the driver.  ``S`` is the backend's own state."""

    name: ClassVar[str]
    #: How the indicator varies across the membrane, for the surface measurement:
    #: ``"tanh"`` (a saturated profile such as the phase field's; measured through
    #: ``artanh``) or ``"identity"`` (distance-like).  See
    #: :func:`eulerian_vesicle.analysis.measure_surface`.
    indicator_profile: ClassVar[str]
    #: The backend's ``"bending"`` energy term per ``∫ ½ H² dS`` of its surface: 1 for the
    #: phase field's ``G_ε``, 2 for the level set's ``F = ∫ H²`` (paper §5).  A comparison
    #: across backends divides by it; each backend's own energy law is in its own units.
    bending_scale: ClassVar[float]
    #: Whether the backend takes the energy-stable coupled step
    #: (``advance_exchange(state, velocity, dt, fluid_fixed, fluid_slope, q, scale)``
    #: returning the new state, ``Q⁺`` and the transport's energy; ``docs/coupling.md``).
    exchange_coupling: bool
    grid: Grid

    def initialize(self, distance: np.ndarray, t0: float = 0.0, velocity: np.ndarray | None = None) -> S:
        """Return the state whose membrane is the zero level of ``distance``.

        ``distance`` is a signed distance, positive inside, physical ``grid.shape``;
        ``velocity`` is the flow at ``t0`` (``None``: none), for level-0 quantities that
        depend on it (the phase field's multipliers).
        """
        ...

    def force(self, state: S) -> np.ndarray:
        """Return the body force on the fluid at ``state``'s level, physical ``(3, *shape)``."""
        ...

    def advance(self, state: S, velocity: np.ndarray | None, dt: float) -> S:
        """Take one transport/relaxation step by ``dt`` in the velocity ``u^n`` (``None``: no flow).

        The step uses only time-level-``n`` data of the fluid.
        """
        ...

    def absorb(self, state: S, retain: np.ndarray) -> S:
        """Return the state with its indicator relaxed towards the exterior value where ``retain < 1``.

        The relaxation is ``ind ← ind_ext + (ind − ind_ext)·retain`` (an outflow zone,
        :mod:`eulerian_vesicle.model.outflow`), everything derived from it rebuilt and the
        step history kept.  ``retain`` is physical, broadcastable to ``grid.shape``.
        """
        ...

    def energy(self, state: S) -> Mapping[str, float]:
        """Named energy terms whose sum is the energy of the backend's energy law."""
        ...

    def dissipation(self, state: S) -> float:
        """Return the backend's own dissipation rate ``≥ 0`` (``γ∫ξ²`` for the phase field)."""
        ...

    def upkeep_energy_change(self, state: S) -> float:
        """Return the energy changed by upkeep in the step that produced ``state``.

        Upkeep is reinitialization or volume correction; the change is booked in its own
        ledger column, never hidden.
        """
        ...

    def indicator(self, state: S) -> np.ndarray:
        """Return a field positive inside whose zero level is the membrane (for marching cubes)."""
        ...

    def measures(self, state: S) -> InterfaceMeasures:
        """Area and enclosed volume by the backend's functionals."""
        ...

    def max_stable_dt(self, state: S, velocity: np.ndarray | None) -> float:
        """Return the backend's step bound (``inf`` where its scheme has none)."""
        ...

    def resolution_hint(self, state: S) -> str | None:
        """Return what a blow-up at ``state`` may owe to the backend's resolution, in words.

        The resolution is its interface width against the grid; the words are for the
        run's blow-up message; ``None``: nothing beyond its step bound.
        """
        ...

    def resolved_width(self, state: S) -> float:
        """Return the narrowest feature the backend represents faithfully (length).

        A region on either side of the membrane narrower than this (the ruler's
        thinnest feature, :mod:`eulerian_vesicle.analysis.thickness`) is under-resolved:
        the run writes an ``under-resolved`` event (``docs/run_directory.md``).
        """
        ...

    def to_arrays(self, state: S) -> dict[str, np.ndarray]:
        """Return the state as named arrays (scalars as 0-d arrays) for a pickle-free checkpoint."""
        ...

    def from_arrays(self, arrays: Mapping[str, np.ndarray]) -> S:
        """Inverse of :meth:`to_arrays`."""
        ...


@runtime_checkable
class StagedBackend(InterfaceBackend[S], Protocol[S]):
    """A backend the coupled ETDRK4 step can evaluate at its stages (``docs/coupling.md``).

    The backend's unknown ``y`` (its spectral coefficients) obeys ``y_t = c y + N(y, u)``
    with a fixed diagonal symbol ``c``; the coupling combines the stage rates with
    :class:`~eulerian_vesicle.numerics.timestepping.RungeKuttaCoefficients` of ``c`` and
    asks the backend for the stage states and for the new level.
    """

    #: Whether this configuration has stages (else the fluid holds the force over the step).
    staged_coupling: bool

    def spectral_unknown(self, state: S) -> np.ndarray:
        """Return ``y``: the spectral coefficients the stages combine."""
        ...

    def rk4_coefficients(self, dt: float):
        """Return the ETDRK4 multipliers of the backend's symbol ``c`` for ``dt``."""
        ...

    def stage(self, level: S, y_hat: np.ndarray, t: float, velocity: np.ndarray | None) -> S:
        """Return the state of a stage ``y_hat`` of the step from ``level`` (no upkeep)."""
        ...

    def stage_rate(self, state: S, velocity: np.ndarray | None) -> tuple[np.ndarray, float]:
        """Return ``(N̂, P_c)`` at a stage: ``N̂`` (spectral, a rate of ``y``) and the held constraints' power.

        ``P_c`` (energy/time) is what the multipliers put into the energy law that no
        energy of the backend accounts for (a tension's work on the fluid, a
        constraint-holding source's change of the energy); the new level's upkeep books
        its stage quadrature (``finish_stages``'s ``constraint_work``).
        """
        ...

    def finish_stages(self, level: S, y_hat: np.ndarray, t: float, velocity: np.ndarray | None,
                      dt: float, constraint_work: float = 0.0) -> S:
        """Return the new level from the step's combined ``y_hat`` (upkeep done and booked).

        ``constraint_work``: the stages' quadrature of the power of :meth:`stage_rate` times ``dt``.
        """
        ...

    def finish_stages_in_zone(self, level: S, y_hat: np.ndarray, t: float, velocity: np.ndarray | None,
                              dt: float, retain: np.ndarray, constraint_work: float = 0.0) -> tuple[S, float]:
        """Return ``absorb(finish_stages(...), retain)`` and the interface energy the absorption changed.

        A backend may skip what the unabsorbed level would hold that nothing reads (the
        level set its force potential); the returned level and energy change are those
        of the two calls.
        """
        ...

    def staged_max_stable_dt(self, state: S, velocity: np.ndarray | None) -> float:
        """Return the backend's step bound inside the coupled ETDRK4 step."""
        ...


__all__ += ["StagedBackend"]


#: Backend name → ``"module:SPEC"``: where the backend's declaration (a
#: :class:`~eulerian_vesicle.model.config.BackendSpec`) lives, in a light module that
#: loads no numerics.  Resolved lazily (:func:`backend_spec`), so the core never
#: imports a backend by name; a third backend costs one line here, or one call of
#: :func:`register_backend` at run time.
BACKENDS = {
    "phasefield": "phasefield.config:SPEC",
    "levelset": "levelset.config:SPEC",
}

__all__ += ["backend_spec", "register_backend"]


class BackendConfigError(ValueError):
    """A backend refused its numerical parameters (the message names the table and why)."""


def register_backend(name: str, target: str) -> None:
    """Register the backend ``name``, declared by the ``BackendSpec`` at ``target`` (``"module:SPEC"``).

    The same as ``BACKENDS[name] = target``; the declaration is imported (and checked)
    when a scene names the backend or holds its table.

    Raises
    ------
    ValueError
        ``name`` is ``"none"`` (a scene's fluid-only run), not an identifier, or
        ``target`` is not ``"module:attribute"``.
    """
    if not (isinstance(name, str) and name.isidentifier() and name != "none"):
        raise ValueError(f"backend name {name!r} must be an identifier other than 'none'")
    if not isinstance(target, str) or target.count(":") != 1:
        raise ValueError(f"backend {name!r}: target {target!r} must be 'module:SPEC'")
    BACKENDS[name] = target


def backend_spec(name: str):
    """Return the :class:`~eulerian_vesicle.model.config.BackendSpec` registered as ``name``.

    Imports only the module of the declaration (a light one: no numerics).

    Raises
    ------
    ValueError
        ``name`` is not registered.
    ImportError
        The declaration's module cannot be imported (the backend is not installed).
    TypeError
        What the registry names is not a ``BackendSpec``, or declares another name.
    """
    from .config import BackendSpec

    try:
        target = BACKENDS[name]
    except KeyError:
        raise ValueError(f"backend {name!r} is not one of {', '.join(BACKENDS)}") from None
    module, attribute = target.split(":")
    spec = getattr(importlib.import_module(module), attribute)
    if not isinstance(spec, BackendSpec):
        raise TypeError(f"backend {name!r}: {target} is a {type(spec).__name__}, not a BackendSpec")
    if spec.name != name:
        raise TypeError(f"backend {name!r}: {target} declares the backend {spec.name!r}")
    return spec


def make_backend(
    name: str,
    grid: Grid,
    transform: Transform,
    physics: MembranePhysics,
    config: Any = None,
) -> InterfaceBackend:
    """Build the backend registered as ``name`` with its own numerical configuration.

    Parameters
    ----------
    name : str
        A key of :data:`BACKENDS`.
    grid, transform, physics
        The shared grid and FFT, and the membrane physics.
    config : dataclass instance, mapping or None
        The backend's configuration (an instance of its spec's ``config`` class, as a
        scene holds it), or a mapping of some of its keywords (the rest take the
        backend's defaults), or ``None`` (every default).

    Raises
    ------
    BackendConfigError
        The backend refused a value (the message names its table).
    """
    import dataclasses

    spec = backend_spec(name)
    if config is None:
        kwargs: dict[str, Any] = {}
    elif isinstance(config, Mapping):
        kwargs = dict(config)
    elif isinstance(config, spec.config):
        kwargs = dataclasses.asdict(config)
    else:
        raise BackendConfigError(f"scene table [{name}]: the configuration is a {type(config).__name__}, "
                                 f"not a {spec.config.__name__} or a mapping of its keywords")
    module, cls = spec.target.split(":")
    backend_cls = getattr(importlib.import_module(module), cls)
    try:
        return backend_cls(grid, transform, physics, **kwargs)
    except (ValueError, TypeError) as exc:
        # a value the scene's checks let through but the backend's own did not:
        # reported as bad input, naming the table, before anything is written
        raise BackendConfigError(f"scene table [{name}]: {exc}") from None
