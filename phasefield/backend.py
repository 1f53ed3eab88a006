"""The phase-field backend: paper §2 on the shared spectral grid.

State: the phase field ``φ`` (``+1`` inside, ``−1`` outside).  Dynamics, (2.2)–(2.5)::

    φ_t + u·∇φ = −γ ξ,        ξ = G_ε'(φ) + λ + μ S_ε'(φ),        f = ξ ∇φ  (on the fluid)

with ``λ, μ`` Lagrange multipliers, penalty slopes ``M_V (V − V0)``, ``M_A (S_ε − A0)``,
or zero, per constraint (:class:`~eulerian_vesicle.backend.ConstraintSpec`).

Time stepping
-------------
Exponential time differencing (ETD2, :mod:`eulerian_vesicle.timestepping`) with the
stiff linear part ``c(k) = −γ σ (ε/c0)(|k|² + 2/ε²)²`` taken exactly and everything
else explicit: ``N = −u·∇φ − γξ − cφ``.  ``(ε/c0)(Δ − 2/ε²)²`` is the linearization
of ``G_ε'`` about the bulk phases ``φ = ±1`` (where ``3φ² − 1 = 2``), so in the bulk
the explicit remainder vanishes; across the interface ``3φ² − 1`` ranges over
``[−1, 2]`` and the remainder is at most ``1/σ`` of ``|c|`` (the ratio
``(6a + 3)/(a + 2)²`` with ``a = ε²|k|²`` peaks at 1 for ``a = 1``).  The
stabilization factor ``σ`` (``stabilization``, default 2) keeps that ratio at ½.  Why
ETD rather than a stabilized semi-implicit (IMEX) step: ETD is exact for the linear
part, so fixed points of the full equation are fixed points of the scheme (an
equilibrium stays put at any Δt) and the Δt bound set by ``h⁴`` disappears (Cox &
Matthews 2002; Kassam & Trefethen 2005).  Same scheme as the fluid, so the coupled
step is one consistent second-order ETD2 step (:mod:`eulerian_vesicle.coupling`).

Constraints with multipliers
----------------------------
Asking ``dV/dt = 0`` and ``dS_ε/dt = 0`` along the (semi-discrete) transport gives
(``⟨·⟩`` the grid integral, ``S' = S_ε'``, ``G' = G_ε'``)::

    λ |Ω|   + μ ⟨S'⟩  = −⟨G'⟩                          (⟨u·∇φ⟩ = 0 exactly: u is
    λ ⟨S'⟩  + μ ⟨S'²⟩ = −⟨G' S'⟩ − γ⁻¹ ⟨S' u·∇φ⟩         divergence-free, band-limited)

The second right-hand side has a *minus* before ``γ⁻¹`` (the scanned paper prints +;
MODEL.md asks to derive it: ``dS/dt = ⟨S' φ_t⟩ = −⟨S' u·∇φ⟩ − γ⟨S'ξ⟩``).  The
determinant ``|Ω|⟨S'²⟩ − ⟨S'⟩²`` is positive by Cauchy–Schwarz unless ``S'`` is
constant.  A multiplier held only at the start of each step lets the constraint drift
by ``O(Δt²)`` per unit time; ``constraint_projection`` (default on) removes it after
each step by a Newton correction ``φ ← φ + a + b S'(φ)`` along the same two directions
(two or three iterations to ``1e-12``).  Its energy change, ``⟨G'(φ⁺) δφ⟩`` to second
order in the tiny correction, is booked as upkeep in the ledger.

Notes
-----
Spontaneous curvature: the sharp limit of (2.1) has spontaneous curvature ``√2 κ_pf``
(see :mod:`phasefield.functional`), so the backend passes ``κ_pf = κ/√2`` for the
project's ``E = ∫ ½ (H − κ)² dS``.

FFTs per step: ``∇φ`` 3, the functional 3, the explicit term 1, the new ``φ`` 1 (8),
plus 2 per projection iteration.  Products are evaluated on the nodes (collocation,
no dealiasing), which keeps ``G_h'`` the exact gradient of the discrete ``G_h`` and
makes the exchange terms ``⟨ξ ∇φ·u⟩`` of the fluid and of the interface identical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar, Mapping

import numpy as np

from eulerian_vesicle import spectral
from eulerian_vesicle.backend import ConstraintSpec, InterfaceMeasures, MembranePhysics
from eulerian_vesicle.fft import Transform
from eulerian_vesicle.grid import Grid
from eulerian_vesicle.shapes import tanh_profile
from eulerian_vesicle.timestepping import ExponentialIntegrator

from .functional import BENDING_NORMALIZATION, FunctionalTerms, PhaseFieldParameters, functional_terms

__all__ = ["PhaseFieldBackend", "PhaseFieldState"]

#: Newton iterations and tolerance of the constraint projection (relative to the
#: target); the correction is O(Δt³) per step, so one or two iterations reach it.
PROJECTION_MAX_ITERATIONS = 6
PROJECTION_TOLERANCE = 1e-13

#: Fraction of the explicit-penalty stability limit ``1/(γ M ⟨X'²⟩)`` that
#: :meth:`PhaseFieldBackend.max_stable_dt` allows.
PENALTY_SAFETY = 0.5


@dataclass(frozen=True, eq=False)
class PhaseFieldState:
    """The phase field at one time level, with everything derived from it.

    Attributes
    ----------
    t : float
    phi, phi_hat : arrays
        ``φ`` on the nodes and its coefficients.
    grad_phi : (3, *shape) array
        ``∇φ`` on the nodes.
    terms : FunctionalTerms
        ``G_ε, S_ε, V, W, G_ε', S_ε'`` at ``φ``.
    volume_multiplier, area_multiplier : float
        ``λ`` and ``μ`` at this level.
    xi : array
        The chemical potential ``ξ``.
    area_target, volume_target : float
        ``A0`` (of ``S_ε``) and ``V0`` (of ``V = ∫φ``).
    explicit_prev_hat, dt_prev
        ETD2 history (``None`` before the first step).
    upkeep : float
        Energy changed by the constraint projection in the step that produced it.
    """

    t: float
    phi: np.ndarray
    phi_hat: np.ndarray
    grad_phi: np.ndarray
    terms: FunctionalTerms
    volume_multiplier: float
    area_multiplier: float
    xi: np.ndarray
    area_target: float
    volume_target: float
    explicit_prev_hat: np.ndarray | None = None
    dt_prev: float | None = None
    upkeep: float = 0.0


class PhaseFieldBackend:
    """Paper §2 as an :class:`~eulerian_vesicle.backend.InterfaceBackend`.

    Parameters
    ----------
    grid, transform
        The shared grid and FFT.
    physics : MembranePhysics
        Spontaneous curvature and the area/volume constraints.
    interface_width : float, optional
        ``ε`` (length).  Give this or ``interface_width_cells``.
    interface_width_cells : float, optional
        ``ε/h``; default 2.5 (the paper's 0.2454 at 64³ on ``[−π, π)³``).
    mobility : float
        ``γ > 0`` of (2.4) (length⁴ per energy·time in these units); default 1e-3.
        Small ``γ`` keeps the motion close to material transport (the paper's
        asymptotics need ``γ ≪ ε³``); large ``γ`` relaxes the profile quickly.
    stabilization : float
        ``σ ≥ 1`` of the implicit symbol (module docstring); default 2.
    constraint_projection : bool
        Newton-restore multiplier constraints after each step (default True).
    cfl : float
        Advective bound ``cfl·h/max|u|`` of the explicit transport; default 0.5.
    scheme : str
        ``'etd2'`` (default) or ``'etd1'``.
    """

    name: ClassVar[str] = "phasefield"
    indicator_profile: ClassVar[str] = "tanh"

    def __init__(
        self,
        grid: Grid,
        transform: Transform,
        physics: MembranePhysics,
        interface_width: float | None = None,
        interface_width_cells: float | None = None,
        mobility: float = 1e-3,
        stabilization: float = 2.0,
        constraint_projection: bool = True,
        cfl: float = 0.5,
        scheme: str = "etd2",
    ) -> None:
        h = min(grid.spacing)
        if interface_width is not None and interface_width_cells is not None:
            raise ValueError("give interface_width or interface_width_cells, not both")
        eps = interface_width if interface_width is not None else h * (interface_width_cells or 2.5)
        if not mobility > 0:
            raise ValueError(f"mobility must be > 0, got {mobility!r}")
        if not stabilization >= 1:
            raise ValueError(f"stabilization must be >= 1, got {stabilization!r}")
        self.grid = grid
        self.transform = transform
        self.physics = physics
        self.params = PhaseFieldParameters(eps, physics.spontaneous_curvature / math.sqrt(2.0))
        self.mobility = float(mobility)
        self.stabilization = float(stabilization)
        self.constraint_projection = bool(constraint_projection)
        self.cfl = float(cfl)
        symbol = -self.mobility * self.stabilization * (eps / BENDING_NORMALIZATION) * (grid.k2 + 2.0 / eps**2) ** 2
        self._symbol = symbol
        self.integrator = ExponentialIntegrator(symbol, scheme=scheme)

    @property
    def interface_width(self) -> float:
        return self.params.interface_width

    # -- building a complete state -------------------------------------------
    def _multipliers(
        self, terms: FunctionalTerms, advection: np.ndarray | None, area_target: float, volume_target: float
    ) -> tuple[float, float]:
        """``(λ, μ)``: penalty slopes, zeros, or the solution of the multiplier system."""
        g = self.grid
        vol, area = self.physics.volume, self.physics.area
        lam = vol.stiffness * (terms.volume - volume_target) if vol.mode == "penalty" else 0.0
        mu = area.stiffness * (terms.area - area_target) if area.mode == "penalty" else 0.0
        unknown = [c for c, spec in (("lambda", vol), ("mu", area)) if spec.mode == "multipliers"]
        if not unknown:
            return lam, mu
        sp_ = terms.area_variation
        int_s = float(spectral.integral(g, sp_))
        int_g = float(spectral.integral(g, terms.bending_variation))
        int_ss = spectral.inner(g, sp_, sp_)
        int_gs = spectral.inner(g, terms.bending_variation, sp_)
        int_sa = 0.0 if advection is None else spectral.inner(g, sp_, advection)
        matrix = np.array([[g.volume, int_s], [int_s, int_ss]])
        rhs = np.array([-int_g, -int_gs - int_sa / self.mobility])
        if unknown == ["lambda", "mu"]:
            lam, mu = np.linalg.solve(matrix, rhs)
        elif unknown == ["lambda"]:
            lam = (rhs[0] - matrix[0, 1] * mu) / matrix[0, 0]
        else:
            mu = (rhs[1] - matrix[1, 0] * lam) / matrix[1, 1]
        return float(lam), float(mu)

    def _complete(
        self,
        t: float,
        phi: np.ndarray,
        phi_hat: np.ndarray,
        velocity: np.ndarray | None,
        area_target: float,
        volume_target: float,
        explicit_prev_hat: np.ndarray | None = None,
        dt_prev: float | None = None,
        upkeep: float = 0.0,
        terms: FunctionalTerms | None = None,
    ) -> PhaseFieldState:
        g = self.grid
        grad_phi = self.transform.backward(spectral.gradient(g, phi_hat), overwrite_input=True)
        if terms is None:
            terms = functional_terms(g, self.transform, phi, self.params, phi_hat)
        advection = None if velocity is None else np.einsum("a...,a...->...", velocity, grad_phi)
        lam, mu = self._multipliers(terms, advection, area_target, volume_target)
        xi = terms.bending_variation + lam
        if mu:
            xi = xi + mu * terms.area_variation
        return PhaseFieldState(
            t=t, phi=phi, phi_hat=phi_hat, grad_phi=grad_phi, terms=terms, volume_multiplier=lam,
            area_multiplier=mu, xi=xi, area_target=area_target, volume_target=volume_target,
            explicit_prev_hat=explicit_prev_hat, dt_prev=dt_prev, upkeep=upkeep,
        )

    # -- InterfaceBackend -------------------------------------------------------
    def initialize(self, distance: np.ndarray, t0: float = 0.0) -> PhaseFieldState:
        """``φ0 = tanh(d/(√2ε))`` of the signed distance ``d`` (positive inside)."""
        return self.from_phase_field(tanh_profile(distance, self.interface_width), t0)

    def from_phase_field(self, phi: np.ndarray, t0: float = 0.0) -> PhaseFieldState:
        """A state from a given ``φ`` (targets from the scene or from ``φ`` itself)."""
        phi = np.array(phi, dtype=float)
        if phi.shape != self.grid.shape:
            raise ValueError(f"phase field has shape {phi.shape}, expected {self.grid.shape}")
        phi_hat = self.transform.forward(phi)
        terms = functional_terms(self.grid, self.transform, phi, self.params, phi_hat)
        a0 = self.physics.area.target if self.physics.area.target is not None else terms.area
        v0 = self.physics.volume.target if self.physics.volume.target is not None else terms.volume
        return self._complete(t0, phi, phi_hat, None, a0, v0, terms=terms)

    def force(self, state: PhaseFieldState) -> np.ndarray:
        """``f = ξ ∇φ`` of (2.2) on the nodes."""
        return state.xi * state.grad_phi

    def _explicit_hat(self, state: PhaseFieldState, velocity: np.ndarray | None) -> np.ndarray:
        rhs = -self.mobility * state.xi
        if velocity is not None:
            rhs = rhs - np.einsum("a...,a...->...", velocity, state.grad_phi)
        n_hat = self.transform.forward(rhs)
        n_hat -= self._symbol * state.phi_hat
        return n_hat

    def _project(self, phi: np.ndarray, area_target: float, volume_target: float) -> tuple[np.ndarray, np.ndarray, FunctionalTerms, np.ndarray]:
        """Newton-restore the multiplier-held functionals; returns φ, φ̂, terms, δφ."""
        g = self.grid
        hold_v = self.physics.volume.mode == "multipliers"
        hold_a = self.physics.area.mode == "multipliers"
        phi0 = phi
        for _ in range(PROJECTION_MAX_ITERATIONS):
            phi_hat = self.transform.forward(phi)
            terms = functional_terms(g, self.transform, phi, self.params, phi_hat)
            rv = terms.volume - volume_target if hold_v else 0.0
            ra = terms.area - area_target if hold_a else 0.0
            if abs(rv) <= PROJECTION_TOLERANCE * max(abs(volume_target), g.volume) and abs(ra) <= PROJECTION_TOLERANCE * abs(area_target):
                break
            sp_ = terms.area_variation
            int_s = float(spectral.integral(g, sp_))
            j = np.array([[g.volume, int_s], [int_s, spectral.inner(g, sp_, sp_)]])
            if hold_v and hold_a:
                a, b = np.linalg.solve(j, [-rv, -ra])
            elif hold_v:
                a, b = -rv / g.volume, 0.0
            else:
                a, b = 0.0, -ra / j[1, 1]
            phi = phi + a + b * sp_
        return phi, phi_hat, terms, phi - phi0

    def advance(self, state: PhaseFieldState, velocity: np.ndarray | None, dt: float) -> PhaseFieldState:
        """One ETD2 step of ``φ_t = −u·∇φ − γξ`` (``u = u^n``)."""
        n_hat = self._explicit_hat(state, velocity)
        phi_hat = self.integrator.step(state.phi_hat, n_hat, state.explicit_prev_hat, dt, state.dt_prev)
        phi = self.transform.backward(phi_hat)
        upkeep = 0.0
        terms = None
        projecting = self.constraint_projection and "multipliers" in (self.physics.area.mode, self.physics.volume.mode)
        if projecting:
            phi, phi_hat, terms, dphi = self._project(phi, state.area_target, state.volume_target)
            upkeep = spectral.inner(self.grid, terms.bending_variation, dphi)
        # The multipliers of the new level see u^n (the velocity of the new level is
        # not known to the interface in a Jacobi step); they only enter ξ^{n+1}.
        return self._complete(
            state.t + dt, phi, phi_hat, velocity, state.area_target, state.volume_target,
            explicit_prev_hat=n_hat, dt_prev=dt, upkeep=upkeep, terms=terms,
        )

    def energy(self, state: PhaseFieldState) -> Mapping[str, float]:
        out = {"bending": state.terms.bending_energy}
        if self.physics.area.mode == "penalty":
            out["area_penalty"] = 0.5 * self.physics.area.stiffness * (state.terms.area - state.area_target) ** 2
        if self.physics.volume.mode == "penalty":
            out["volume_penalty"] = 0.5 * self.physics.volume.stiffness * (state.terms.volume - state.volume_target) ** 2
        return out

    def dissipation(self, state: PhaseFieldState) -> float:
        """``γ ∫ ξ²`` of (2.18)."""
        return self.mobility * spectral.inner(self.grid, state.xi, state.xi)

    def upkeep_energy_change(self, state: PhaseFieldState) -> float:
        return state.upkeep

    def indicator(self, state: PhaseFieldState) -> np.ndarray:
        return state.phi

    def measures(self, state: PhaseFieldState) -> InterfaceMeasures:
        return InterfaceMeasures(area=state.terms.area, volume=0.5 * (state.terms.volume + self.grid.volume))

    def max_stable_dt(self, state: PhaseFieldState, velocity: np.ndarray | None) -> float:
        """The smaller of the advective bound ``cfl · h / max|u|`` and the penalty bound.

        A penalty ``(M/2)(X − X0)²`` is explicit; its Hessian ``M X'⊗X'`` has the one
        eigenvalue ``M⟨X'²⟩`` (``M_V|Ω|`` for the volume, ``M_A⟨S_ε'²⟩`` for the
        area), and Adams–Bashforth-type steps of ``−γ`` times it are stable for
        ``Δt < 1/(γ M⟨X'²⟩)``; the bound keeps :data:`PENALTY_SAFETY` of that.
        """
        bound = float("inf")
        if velocity is not None:
            umax = max(float(np.max(np.abs(c))) for c in velocity)
            if umax > 0:
                bound = self.cfl * min(self.grid.spacing) / umax
        stiffness = 0.0
        if self.physics.volume.mode == "penalty":
            stiffness += self.physics.volume.stiffness * self.grid.volume
        if self.physics.area.mode == "penalty":
            sp_ = state.terms.area_variation
            stiffness += self.physics.area.stiffness * spectral.inner(self.grid, sp_, sp_)
        if stiffness > 0:
            bound = min(bound, PENALTY_SAFETY / (self.mobility * stiffness))
        return bound

    # -- checkpoints -------------------------------------------------------------
    def to_arrays(self, state: PhaseFieldState) -> dict[str, np.ndarray]:
        out = {
            "t": np.array(state.t),
            "phi": state.phi,
            "area_target": np.array(state.area_target),
            "volume_target": np.array(state.volume_target),
            "dt_prev": np.array(np.nan if state.dt_prev is None else state.dt_prev),
            "upkeep": np.array(state.upkeep),
            "volume_multiplier": np.array(state.volume_multiplier),
            "area_multiplier": np.array(state.area_multiplier),
        }
        if state.explicit_prev_hat is not None:
            out["explicit_prev_hat"] = state.explicit_prev_hat
        return out

    def from_arrays(self, arrays: Mapping[str, np.ndarray]) -> PhaseFieldState:
        phi = np.array(arrays["phi"], dtype=float)
        phi_hat = self.transform.forward(phi)
        terms = functional_terms(self.grid, self.transform, phi, self.params, phi_hat)
        state = self._complete(
            float(arrays["t"]), phi, phi_hat, None, float(arrays["area_target"]), float(arrays["volume_target"]),
            terms=terms,
        )
        # Multipliers are part of the level (they saw u^{n-1}); restore them, not recompute.
        lam, mu = float(arrays["volume_multiplier"]), float(arrays["area_multiplier"])
        xi = terms.bending_variation + lam
        if mu:
            xi = xi + mu * terms.area_variation
        dt_prev = float(arrays["dt_prev"])
        return replace(
            state, volume_multiplier=lam, area_multiplier=mu, xi=xi,
            explicit_prev_hat=np.array(arrays["explicit_prev_hat"]) if "explicit_prev_hat" in arrays else None,
            dt_prev=None if math.isnan(dt_prev) else dt_prev, upkeep=float(arrays["upkeep"]),
        )
