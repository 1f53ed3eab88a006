"""The phase-field backend: paper §2 on the shared spectral grid.

State: the phase field ``φ`` (``+1`` inside, ``−1`` outside).  Dynamics, (2.2)–(2.5)::

    φ_t + u·∇φ = −γ ξ,        ξ = G_ε'(φ) + λ V'(φ) + μ S_ε'(φ),        f = ξ ∇φ  (on the fluid)

with the volume functional ``V = ∫ g(φ)``, ``g = (3φ − φ³)/2`` by default (its
variation vanishes in the bulk, so a multiplier cannot leak volume through the bulk
phases; ``volume_functional = "bulk"`` is the paper's ``∫φ``), ``λ, μ`` Lagrange
multipliers, penalty slopes ``M_V (V − V0)``, ``M_A (S_ε − A0)``,
or zero, per constraint (:class:`~eulerian_vesicle.model.backend.ConstraintSpec`).  The
energy of the law (2.18) is ``G_ε`` plus, for penalties, ``(M_A/2)(S_ε − A0)²`` and
``(M_V/2)(V − V0)²``; its dissipation is ``γ∫ξ²``.

The module implements :class:`PhaseFieldBackend`: the state, its functionals
(:mod:`phasefield.functional`), the step (the SAV step of :mod:`phasefield.sav` by
default, or ETD2/ETD1), the multipliers or penalties that hold area and volume, the
constraint projection, the step bounds and the checkpoint.  The derivations and the
measurements behind each choice (the ETD2 split and its stability, the multiplier
system and its velocity extrapolation, the penalties, the FFT count of a step) are in
``docs/phasefield.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import ClassVar, Mapping

import numexpr as ne
import numpy as np

from eulerian_vesicle.model.backend import InterfaceMeasures, MembranePhysics
from eulerian_vesicle.model.constraints import HELD_ORDER, held_residual, newton_coefficients
from eulerian_vesicle.model.shapes import tanh_profile
from eulerian_vesicle.numerics import spectral
from eulerian_vesicle.numerics.fft import RecyclingTransform, Transform
from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.numerics.timestepping import (
    ExponentialIntegrator,
    advective_bound,
    history_from_arrays,
    history_to_arrays,
)

from . import functional as _functional
from . import sav as _sav
from .config import (
    DEFAULT_CFL,
    DEFAULT_INTERFACE_WIDTH_CELLS,
    DEFAULT_MOBILITY,
    DEFAULT_SAV_RELAXATION,
    DEFAULT_SCHEME,
    DEFAULT_STABILIZATION,
    PHASEFIELD_SCHEMES,
)
from .functional import BENDING_NORMALIZATION, FunctionalTerms, PhaseFieldParameters, functional_terms

__all__ = [
    "PhaseFieldBackend",
    "PhaseFieldState",
    "PHASEFIELD_SCHEMES",
    "DEFAULT_SCHEME",
    "MULTIPLIER_FEEDBACK_LIMIT_SAV",
    "DEFAULT_MOBILITY",
    "DEFAULT_STABILIZATION",
    "DEFAULT_INTERFACE_WIDTH_CELLS",
    "DEFAULT_CFL",
]

#: The largest shortfall of the field from its bulk value ``±1`` between two walls of
#: the membrane at which they still count as separate (:meth:`PhaseFieldBackend.resolved_width`).
PROFILE_OVERLAP = 0.05

#: Newton iterations and tolerance of the constraint projection (relative to the
#: target); the correction is O(Δt³) per step, so one iteration reaches it.
PROJECTION_MAX_ITERATIONS = 6
PROJECTION_TOLERANCE = 1e-13
#: Halvings of a Newton step of the projection that does not shrink the residual
#: (never needed on the steps of the tests and scenes; a grid-scale ripple of a
#: hundredth of a cell in the distance made the full step overshoot by 1e3).
PROJECTION_BACKTRACKS = 12
#: Fresh starts of the projection (new directions at the point reached, 3 FFTs each)
#: when the plane of the directions holds no root: never on the tests' and scenes' steps.
PROJECTION_RESTARTS = 4

#: Fraction of the explicit-penalty stability limit ``1/(γ M ⟨X'²⟩)`` that
#: :meth:`PhaseFieldBackend.max_stable_dt` allows.
PENALTY_SAFETY = 0.5

#: Stability limit of ``ΛΔt`` for the lagged multiplier–flow feedback (module
#: docstring) with the fluid's default ETD3: ``u^{n+1} = u^n − z Σ_j b_j m^{n−j}``
#: (``b = 23/12, −16/12, 5/12``), ``m^n = 2u^{n−1} − u^{n−2}``, has a root outside the unit
#: disc for ``z > 0.2755`` (0.40 with ETD2's weights 3/2, −1/2).
MULTIPLIER_FEEDBACK_LIMIT = 0.2755

#: The same limit for the SAV scheme, whose multipliers solve the constraint for the
#: step's own Adams–Bashforth-3 transport (no velocity extrapolation): the multiplier
#: of level ``n`` sees ``m^n = (23u^{n−1} − 16u^{n−2} + 5u^{n−3})/12`` and the fluid's
#: AB3 weights act on it; ``ζ⁴ − ζ³ + z (b∗b)(ζ)`` has a root outside the unit disc for
#: ``z > 0.2543``.  Measured (32³ relaxed prolate, Stokes ν = 0.1, γ = 1e-4, Λ = 1604):
#: bounded over 300 steps at 1.1× the limit, blown up at 1.15× (step 271) and 1.3× (141).
MULTIPLIER_FEEDBACK_LIMIT_SAV = 0.2543

#: Fraction of :data:`MULTIPLIER_FEEDBACK_LIMIT` that :meth:`PhaseFieldBackend.max_stable_dt`
#: allows (the measured threshold sits on the predicted one).
MULTIPLIER_FEEDBACK_SAFETY = 0.8

#: ``ωΔt`` allowed for the area-penalty oscillation ``ω² = M_A ‖P(S'∇φ)‖²`` (area
#: elasticity exchanging energy with the fluid through the explicit, Jacobi-coupled
#: tension).  Measured, not derived (32³ relaxed prolate spheroid, Stokes ν = 0.01,
#: γ = 1e-5, M_A = 1e4, ω = 46.4): bounded over 300 steps at ωΔt = 0.40, unbounded at
#: 0.45; the bound keeps 0.3.
PENALTY_OSCILLATION_LIMIT = 0.3

#: The Leray-projected norm ``‖P(S'∇φ)‖²`` behind the two bounds above costs 3 FFTs;
#: :meth:`PhaseFieldBackend.max_stable_dt` refreshes it every this many calls (the
#: shape changes little in a few steps).
TENSION_REFRESH_CALLS = 10


@dataclass(frozen=True, eq=False)
class PhaseFieldState:
    """The phase field at one time level, with everything derived from it.

    Attributes
    ----------
    t : float
    phi, phi_hat : arrays
        ``φ`` on the nodes and its coefficients.
    grad_phi : (3, *shape) array or None
        ``∇φ`` on the nodes; computed with the level when there is a flow, otherwise
        on first use by :meth:`PhaseFieldBackend.force` (a derived cache).
    terms : FunctionalTerms
        ``G_ε, S_ε, V, W, G_ε', S_ε'`` at ``φ``.
    volume_multiplier, area_multiplier : float
        ``λ`` and ``μ`` at this level (multipliers from the predicted velocity, or
        penalty slopes).
    xi : array
        The chemical potential ``ξ``.
    area_target, volume_target : float
        ``A0`` (of ``S_ε``) and ``V0`` (of ``V = ∫φ``).
    history : tuple of (array, float)
        The ETD scheme's history, newest first: each explicit term ``N̂`` with the step
        that followed it (:data:`eulerian_vesicle.numerics.timestepping.History`; empty
        before the first step).
    dt_prev : float or None
        The step that produced this level (``None`` before the first step).
    upkeep : float
        Energy changed by the constraint projection in the step that produced it.
    velocity_prev : (3, *shape) array or None
        ``u^{n−1}``, the velocity of the step that produced this level (for the
        multipliers' velocity extrapolation; ``None`` at level 0 or without a flow).
    sav_r, sav_offset : float
        The SAV scheme's auxiliary scalar ``r`` and its offset ``C``
        (:mod:`phasefield.sav`; NaN for the ETD schemes).
    sav_gap : float
        ``r² − (E₁ + C)``: the modified energy minus the true one (0 whenever the
        relaxation closes, which is almost always).
    transport_history : tuple of (array, float)
        ``(F[u·∇φ], Δt)`` of earlier levels, newest first (the SAV scheme's
        Adams–Bashforth transport).
    sav_penalty : tuple of float
        ``(s_V, s_A)``: the SAV scheme's auxiliary constraint values of the penalties
        (``X − X0`` whenever the relaxation could reset them; empty at level 0, where
        they are the true values).
    """

    t: float
    phi: np.ndarray
    phi_hat: np.ndarray
    grad_phi: np.ndarray | None
    terms: FunctionalTerms
    volume_multiplier: float
    area_multiplier: float
    xi: np.ndarray
    area_target: float
    volume_target: float
    history: tuple = ()
    dt_prev: float | None = None
    upkeep: float = 0.0
    velocity_prev: np.ndarray | None = None
    sav_r: float = math.nan
    sav_offset: float = math.nan
    sav_gap: float = 0.0
    transport_history: tuple = ()
    sav_penalty: tuple = ()
    #: ``‖P(S'∇φ)‖²`` of the tension–flow step bounds (:meth:`PhaseFieldBackend.max_stable_dt`)
    #: as of ``tension_age`` levels ago (NaN: not known; computed when asked).  Carried
    #: by the levels, refreshed every :data:`TENSION_REFRESH_CALLS` of them, and
    #: checkpointed, so that a resumed run chooses the same steps.
    tension_norm: float = math.nan
    tension_age: int = 0
    #: ``½⟨φ, Lφ⟩`` of the SAV split at this level: a derived cache, computed on first use
    #: (:meth:`PhaseFieldBackend._sav_quadratic`), so that a step does not recompute its
    #: predecessor's.
    sav_quad: float | None = None


class PhaseFieldBackend:
    """Paper §2 as an :class:`~eulerian_vesicle.model.backend.InterfaceBackend`.

    Parameters
    ----------
    grid, transform
        The shared grid and FFT.
    physics : MembranePhysics
        Spontaneous curvature and the area/volume constraints.
    interface_width : float, optional
        ``ε`` (length).  Give this or ``interface_width_cells``.
    interface_width_cells : float, optional
        ``ε/h``; default :data:`DEFAULT_INTERFACE_WIDTH_CELLS`.
    mobility : float
        ``γ > 0`` of (2.4); default :data:`DEFAULT_MOBILITY` (its docstring gives the
        reason).
    stabilization : float
        ``σ ≥ 1`` of the implicit symbol; default :data:`DEFAULT_STABILIZATION`.
    constraint_projection : bool
        Newton-restore multiplier constraints after each step (default True).
    cfl : float
        Advective bound ``cfl·h/max|u|`` of the explicit transport; default
        :data:`DEFAULT_CFL`.
    scheme : str
        ``'etd2'`` (default) or ``'etd1'``.

    Notes
    -----
    Penalty stiffness.  At a quasi-static state a penalty's slope equals the
    multiplier it replaces, ``M (X − X0) ≈ μ*``, so the constraint error is
    ``μ*/M`` (``tests/test_phasefield_backend.py`` measures the ``1/M`` law).  The
    explicit penalty is stable for ``γ M ⟨X'²⟩ Δt ≲ 1`` (``⟨1²⟩ = |Ω|`` for the
    volume, ``⟨S'²⟩ ≈ 4.2 ε ∫H² dS`` for the area); with a fluid, the area penalty
    also makes an oscillation ``ω² = M_A ‖P(S'∇φ)‖²`` (see :meth:`max_stable_dt`).
    """

    name: ClassVar[str] = "phasefield"
    indicator_profile: ClassVar[str] = "tanh"
    bending_scale: ClassVar[float] = 1.0

    def __init__(
        self,
        grid: Grid,
        transform: Transform,
        physics: MembranePhysics,
        interface_width: float | None = None,
        interface_width_cells: float | None = None,
        mobility: float = DEFAULT_MOBILITY,
        stabilization: float = DEFAULT_STABILIZATION,
        constraint_projection: bool = True,
        cfl: float = DEFAULT_CFL,
        scheme: str = DEFAULT_SCHEME,
        volume_functional: str = "interface",
        sav_relaxation: float = DEFAULT_SAV_RELAXATION,
    ) -> None:
        h = min(grid.spacing)
        if interface_width is not None and interface_width_cells is not None:
            raise ValueError("give interface_width or interface_width_cells, not both")
        cells = interface_width_cells or DEFAULT_INTERFACE_WIDTH_CELLS
        eps = interface_width if interface_width is not None else h * cells
        if not mobility > 0:
            raise ValueError(f"mobility must be > 0, got {mobility!r}")
        if not stabilization >= 1:
            raise ValueError(f"stabilization must be >= 1, got {stabilization!r}")
        if scheme not in PHASEFIELD_SCHEMES:
            raise ValueError(f"scheme {scheme!r} is not one of {', '.join(PHASEFIELD_SCHEMES)}")
        if not 0.0 <= sav_relaxation <= 1.0:
            raise ValueError(f"sav_relaxation must be in [0, 1], got {sav_relaxation!r}")
        self.grid = grid
        # the step makes and drops some twenty grid-sized arrays: recycled, not fresh pages
        self.transform = RecyclingTransform(transform)
        self.physics = physics
        kappa = physics.spontaneous_curvature / math.sqrt(2.0)
        self.params = PhaseFieldParameters(eps, kappa, volume_functional)
        self.scheme = scheme
        self.sav_relaxation = float(sav_relaxation)
        self.mobility = float(mobility)
        self.stabilization = float(stabilization)
        self.constraint_projection = bool(constraint_projection)
        self.cfl = float(cfl)
        bulk_hessian = (eps / BENDING_NORMALIZATION) * (grid.k2 + 2.0 / eps**2) ** 2
        # L of the SAV split (energy units per φ²): the bulk Hessian, taken implicitly
        self._sav_symbol = self.stabilization * bulk_hessian
        symbol = -self.mobility * self.stabilization * bulk_hessian
        if physics.volume.penalized and volume_functional == "bulk" and scheme != "sav":
            # The volume penalty's slope M_V (V − V0) is linear in the mean mode alone
            # (V = |Ω| φ̂_0 / N): its part −γ M_V |Ω| of the k = 0 symbol is integrated
            # exactly, so it sets no step bound (only the constant −γ M_V V0 is explicit).
            if grid.holds_mean_mode:
                mean = spectral.mean_mode_index(grid)
                symbol[mean] -= self.mobility * physics.volume.stiffness * grid.volume
        self._symbol = symbol
        self.integrator = ExponentialIntegrator(symbol, scheme="etd2" if scheme == "sav" else scheme)
        # Adams–Bashforth-3 weights of the SAV scheme's transport: ETD3 of a zero symbol
        self._transport_weights = ExponentialIntegrator(np.zeros(1), scheme="etd3")

    @property
    def interface_width(self) -> float:
        """``ε`` (length)."""
        return self.params.interface_width

    @property
    def _holds_with_multipliers(self) -> bool:
        return "multipliers" in (self.physics.area.mode, self.physics.volume.mode)

    # -- pieces of a level ---------------------------------------------------------
    def _compiled(self, *arrays: np.ndarray) -> bool:
        """Whether the compiled passes take these arrays (3D, contiguous, one grid)."""
        return self.grid.ndim == 3 and all(a.flags.c_contiguous for a in arrays)

    def _gradient(self, phi_hat: np.ndarray) -> np.ndarray:
        """``∇φ`` on the nodes (3 backward FFTs, one batch)."""
        if not self._compiled(phi_hat):
            return self.transform.backward(spectral.gradient(self.grid, phi_hat), overwrite_input=True)
        from . import _spectral_kernels as k

        grad_hat = self.transform.empty_spectral((3,))
        k.gradient_hat(phi_hat, *self._k1d, 1.0 / self.grid.size, grad_hat)  # the FFT's 1/N folded in
        return self.transform.backward(grad_hat, overwrite_input=True, normalized=False)

    @cached_property
    def _k1d(self) -> tuple[np.ndarray, ...]:
        """The Nyquist-free wavenumbers of each axis as 1D arrays (:attr:`Grid.k`)."""
        return tuple(np.ascontiguousarray(ka.reshape(-1)) for ka in self.grid.k)

    @property
    def _nyquist_plane(self) -> bool:
        return self.grid.shape[-1] % 2 == 0

    def _quadratic_form(self, phi_hat: np.ndarray) -> float:
        """``½⟨φ, Lφ⟩`` of the SAV split (Parseval; no FFT)."""
        g = self.grid
        if not self._compiled(phi_hat):
            return 0.5 * spectral.spectral_inner(g, phi_hat, self._sav_symbol * phi_hat)
        from . import _spectral_kernels as k

        local = float(np.sum(k.quadratic(phi_hat, self._sav_symbol, self._nyquist_plane)))
        return 0.5 * g.decomposition.sum(local) * (g.volume / g.size**2)

    def _grad(self, state: PhaseFieldState) -> np.ndarray:
        """``∇φ`` of ``state``, computed on first use and kept (a derived cache)."""
        if state.grad_phi is None:
            object.__setattr__(state, "grad_phi", self._gradient(state.phi_hat))
        return state.grad_phi

    def _flow_rates(
        self, terms: FunctionalTerms, grad_phi: np.ndarray, velocity: np.ndarray | None,
        velocity_prev: np.ndarray | None, ratio: float,
    ) -> tuple[float, float]:
        """``(⟨V' ũ·∇φ⟩, ⟨S' ũ·∇φ⟩)`` for ``ũ = (1 + r) u − r u_prev``.

        ``u`` alone if there is no ``u_prev``; zeros without a flow.  Dot products only,
        no temporaries of ũ.
        """
        if velocity is None:
            return 0.0, 0.0
        dv = self.grid.cell_volume
        vp_, sp_ = terms.volume_variation, terms.area_variation
        with_prev = velocity_prev is not None and ratio != 0.0
        if self._compiled(sp_, grad_phi, velocity) and (np.ndim(vp_) == 0 or vp_.flags.c_contiguous):
            from . import _spectral_kernels as k

            bulk = np.ndim(vp_) == 0
            acc = k.flow_rates(sp_ if bulk else vp_, sp_, grad_phi, velocity,
                               velocity_prev if with_prev else velocity, with_prev, bulk)
            rv, ra, rv_prev, ra_prev = self.grid.decomposition.sum(acc.sum(axis=0)) * dv
            if bulk:
                rv, rv_prev = float(vp_) * rv, float(vp_) * rv_prev
            if with_prev:
                return (1.0 + ratio) * rv - ratio * rv_prev, (1.0 + ratio) * ra - ratio * ra_prev
            return rv, ra
        s_grad = terms.area_variation * grad_phi  # S'∇φ
        vp_ = terms.volume_variation
        v_grad = grad_phi if np.ndim(vp_) == 0 else vp_ * grad_phi  # V'∇φ (V' = 1: ∇φ)
        prev = velocity_prev if velocity_prev is not None and ratio != 0.0 else velocity
        sums = self.grid.decomposition.sum(np.array([
            spectral.dot(v_grad, velocity), spectral.dot(s_grad, velocity),
            spectral.dot(v_grad, prev), spectral.dot(s_grad, prev)])) * dv  # one collective
        rate_v, rate_a = sums[0], sums[1]
        if velocity_prev is not None and ratio != 0.0:
            rate_v = (1.0 + ratio) * rate_v - ratio * sums[2]
            rate_a = (1.0 + ratio) * rate_a - ratio * sums[3]
        return float(rate_v), float(rate_a)

    def _multipliers(
        self, terms: FunctionalTerms, rates: tuple[float, float], area_target: float, volume_target: float
    ) -> tuple[float, float]:
        """``(λ, μ)``: penalty slopes, zeros, or the solution of the multiplier system.

        ``rates = (⟨u·∇φ⟩, ⟨S' u·∇φ⟩)`` for the velocity the level is predicted to see.
        """
        g = self.grid
        vol, area = self.physics.volume, self.physics.area
        lam, mu = self._penalty_slopes(terms, area_target, volume_target)
        unknown = [c for c, spec in (("lambda", vol), ("mu", area)) if spec.mode == "multipliers"]
        if not unknown:
            return lam, mu
        sp_, vp_, gp_ = terms.area_variation, terms.volume_variation, terms.bending_variation
        int_vv, int_vs, int_vg, int_ss, int_gs = self._volume_gram(  # one collective for the five
            vp_, sp_, gp_, (spectral.inner(g, sp_, sp_, collective=False),
                            spectral.inner(g, gp_, sp_, collective=False)))
        matrix = np.array([[int_vv, int_vs], [int_vs, int_ss]])
        rhs = np.array([-int_vg - rates[0] / self.mobility, -int_gs - rates[1] / self.mobility])
        if unknown == ["lambda", "mu"]:
            lam, mu = np.linalg.solve(matrix, rhs)
        elif unknown == ["lambda"]:
            lam = (rhs[0] - matrix[0, 1] * mu) / matrix[0, 0]
        else:
            mu = (rhs[1] - matrix[1, 0] * lam) / matrix[1, 1]
        return float(lam), float(mu)

    def _gram(self, vp_, sp_) -> tuple[float, float, float]:
        """``(⟨V'V'⟩, ⟨V'S'⟩, ⟨S'S'⟩)``: the Gram matrix of the constraint directions."""
        g = self.grid
        bulk = np.ndim(vp_) == 0
        if self._compiled(sp_) and (bulk or vp_.flags.c_contiguous):
            from . import _spectral_kernels as k

            local = k.gram(sp_ if bulk else vp_, sp_, bulk).sum(axis=0)
            vv, vs, ss = g.decomposition.sum(local) * g.cell_volume
            if bulk:
                return float(vp_) ** 2 * g.volume, float(vp_) * vs, ss
            return vv, vs, ss
        own_ss = spectral.inner(g, sp_, sp_, collective=False)
        int_vv, int_vs, _, int_ss = self._volume_gram(vp_, sp_, sp_, (own_ss,))
        return int_vv, int_vs, int_ss

    def _volume_gram(self, vp_, sp_, gp_, more: tuple[float, ...] = ()) -> tuple[float, ...]:
        """``(⟨V'V'⟩, ⟨V'S'⟩, ⟨V'G'⟩, *more)`` summed over the processes in one collective.

        ``V' = 1`` for the bulk functional gives ``|Ω|``, ``∫S'``, ``∫G'``; ``more`` are
        further per-process parts summed with them (``collective=False`` values).
        """
        g = self.grid
        bulk = np.ndim(vp_) == 0
        if bulk:
            local = [0.0, spectral.integral(g, sp_, collective=False),
                     spectral.integral(g, gp_, collective=False)]
        else:
            pairs = ((vp_, vp_), (vp_, sp_), (vp_, gp_))
            local = [spectral.inner(g, a, b, collective=False) for a, b in pairs]
        total = [float(v) for v in g.decomposition.sum(np.array([*local, *more], dtype=float))]
        if bulk:
            total[:3] = [float(vp_) ** 2 * g.volume, float(vp_) * total[1], float(vp_) * total[2]]
        return tuple(total)

    def _chemical_potential(self, terms: FunctionalTerms, lam: float, mu: float) -> np.ndarray:
        """``ξ = G_ε' + λ V' + μ S_ε'`` on the nodes."""
        gp, sp_, vp_ = terms.bending_variation, terms.area_variation, terms.volume_variation
        bulk = np.ndim(vp_) == 0
        if self._compiled(gp, sp_) and ((bulk and vp_ == 1.0) or (not bulk and vp_.flags.c_contiguous)):
            from . import _spectral_kernels as k

            out = self.transform.empty_real()
            k.potential(gp, sp_ if bulk else vp_, sp_, float(lam), float(mu), bulk, out)
            return out
        env = {"gp": gp, "sp": sp_, "vp": vp_, "lam": lam, "mu": mu}
        return ne.evaluate("gp + lam * vp + mu * sp" if mu else "gp + lam * vp", local_dict=env)

    def _complete(
        self,
        t: float,
        phi: np.ndarray,
        phi_hat: np.ndarray,
        terms: FunctionalTerms,
        area_target: float,
        volume_target: float,
        velocity: np.ndarray | None = None,
        velocity_prev: np.ndarray | None = None,
        ratio: float = 0.0,
        history: tuple = (),
        dt_prev: float | None = None,
        upkeep: float = 0.0,
        solved: tuple[float, float] | None = None,
    ) -> PhaseFieldState:
        """Build a complete level.

        ``∇φ`` if there is a flow, the multipliers for the velocity
        ``(1 + ratio) velocity − ratio velocity_prev`` (or, for the SAV scheme, the
        ``solved = (λ, μ)`` of its step for the multiplier-held constraints), and ``ξ``.
        With ``solved``, nothing here reads ``∇φ``: it is left to :meth:`_grad` (first
        use), so a level that is only measured and then rebuilt (a SAV step's new level
        absorbed in an outflow zone) costs no gradient, 3 FFTs.
        """
        grad_phi = None if velocity is None or solved is not None else self._gradient(phi_hat)
        if solved is None:
            rates = self._flow_rates(terms, grad_phi, velocity, velocity_prev, ratio)
            lam, mu = self._multipliers(terms, rates, area_target, volume_target)
        else:
            lam, mu = self._penalty_slopes(terms, area_target, volume_target)
            if self.physics.volume.mode == "multipliers":
                lam = solved[0]
            if self.physics.area.mode == "multipliers":
                mu = solved[1]
        return PhaseFieldState(
            t=t, phi=phi, phi_hat=phi_hat, grad_phi=grad_phi, terms=terms, volume_multiplier=lam,
            area_multiplier=mu, xi=self._chemical_potential(terms, lam, mu), area_target=area_target,
            volume_target=volume_target, history=history, dt_prev=dt_prev, upkeep=upkeep,
            velocity_prev=velocity,
        )

    def _penalty_slopes(
        self, terms: FunctionalTerms, area_target: float, volume_target: float
    ) -> tuple[float, float]:
        """``(M_V (V − V0), M_A (S − A0))`` of the penalized constraints (0 for the others)."""
        return (self.physics.volume.penalty_slope(terms.volume, volume_target),
                self.physics.area.penalty_slope(terms.area, area_target))

    # -- InterfaceBackend -------------------------------------------------------
    def initialize(
        self, distance: np.ndarray, t0: float = 0.0, velocity: np.ndarray | None = None
    ) -> PhaseFieldState:
        """``φ0 = tanh(d/(√2ε))`` of the signed distance ``d`` (positive inside).

        ``velocity`` (physical ``(3, *shape)``): the fluid's ``u^0``, so that the
        multipliers of level 0 see it (without it they see no flow, and the first
        step's constraint rates and energy law are off by the flow's part).
        """
        return self.from_phase_field(tanh_profile(distance, self.interface_width), t0, velocity)

    def from_phase_field(
        self, phi: np.ndarray, t0: float = 0.0, velocity: np.ndarray | None = None
    ) -> PhaseFieldState:
        """Build the state of a given ``φ`` (targets from the scene or from ``φ`` itself).

        ``velocity`` as in :meth:`initialize`.
        """
        phi = np.array(phi, dtype=float)
        if phi.shape != self.grid.local_shape:
            raise ValueError(f"phase field has shape {phi.shape}, expected {self.grid.local_shape}")
        phi_hat = self.transform.forward(phi)
        terms = functional_terms(self.grid, self.transform, phi, self.params, phi_hat)
        a0 = self.physics.area.target_or(terms.area)
        v0 = self.physics.volume.target_or(terms.volume)
        state = self._complete(t0, phi, phi_hat, terms, a0, v0, velocity=velocity)
        state = replace(state, velocity_prev=None)  # level 0 has no u^{-1}
        if self.scheme == "sav":
            quad, bending = self._sav_quadratic(phi_hat), terms.bending_energy
            offset = _sav.offset_for(quad, bending)
            state = replace(state, sav_r=math.sqrt(bending - quad + offset), sav_offset=offset)
        return state

    def _sav_quadratic(self, state_or_hat) -> float:
        """``½⟨φ, Lφ⟩`` of the SAV split (Parseval; no FFT), kept on a state once computed."""
        if not isinstance(state_or_hat, PhaseFieldState):
            return self._quadratic_form(state_or_hat)
        if state_or_hat.sav_quad is None:
            object.__setattr__(state_or_hat, "sav_quad", self._quadratic_form(state_or_hat.phi_hat))
        return state_or_hat.sav_quad

    def force(self, state: PhaseFieldState) -> np.ndarray:
        """``f = ξ ∇φ`` of (2.2) on the nodes."""
        grad = self._grad(state)
        out = self.transform.empty_real((grad.shape[0],))
        if self._compiled(state.xi, grad):
            from . import _spectral_kernels as k

            k.force(state.xi, grad, out)
            return out
        for a in range(grad.shape[0]):
            ne.evaluate("xi * ga", local_dict={"xi": state.xi, "ga": grad[a]}, out=out[a])
        return out

    def _transport(self, velocity: np.ndarray, grad: np.ndarray) -> np.ndarray:
        """``u·∇φ`` on the nodes (one pass)."""
        if self._compiled(velocity, grad):
            from . import _spectral_kernels as k

            out = self.transform.empty_real()
            k.transport(velocity, grad, out)
            return out
        return ne.evaluate("u0 * d0 + u1 * d1 + u2 * d2", local_dict={
            **{f"u{a}": velocity[a] for a in range(3)}, **{f"d{a}": grad[a] for a in range(3)}})

    def _extrapolated_transport(self, adv_hat: np.ndarray, history: tuple, dt: float) -> np.ndarray:
        """``Σ_j C_j T̂⁻ʲ``: Adams–Bashforth over the step (the ETD3 weights of a zero symbol)."""
        weights = self._transport_weights
        levels = (adv_hat, *(a for a, _ in history[: weights.history_length]))
        if not self._compiled(*levels):
            return weights.combine(adv_hat, history, dt)
        from . import _spectral_kernels as k

        constants = weights.constant_weights(dt, history)
        count = len(constants)
        scalars = np.array([*constants, *(0.0,) * (3 - count)])
        out = self.transform.empty_spectral()
        k.weighted_sum(scalars, *levels[:count], *(adv_hat,) * (3 - count), count, out)
        return out

    def _explicit_hat(self, state: PhaseFieldState, velocity: np.ndarray | None) -> np.ndarray:
        """``N̂ = F[−γξ − u·∇φ] − c φ̂`` (1 forward FFT)."""
        env = {"g": -self.mobility, "xi": state.xi}
        if velocity is None:
            rhs = ne.evaluate("g * xi", local_dict=env)
        else:
            grad = self._grad(state)
            env.update({f"u{a}": velocity[a] for a in range(3)})
            env.update({f"d{a}": grad[a] for a in range(3)})
            rhs = ne.evaluate("g * xi - (u0 * d0 + u1 * d1 + u2 * d2)", local_dict=env)
        n_hat = self.transform.forward(rhs)
        n_hat -= self._symbol * state.phi_hat
        return n_hat

    def _project(
        self, phi: np.ndarray, phi_hat: np.ndarray, area_target: float, volume_target: float,
    ) -> tuple[np.ndarray, np.ndarray, FunctionalTerms, float]:
        """Newton-restore the multiplier-held functionals along the variations at ``φ``.

        ``φ_c = φ + c_V a_V + c_S a_S`` with ``a_V = V'(φ)``, ``a_S = S_ε'(φ)`` fixed and
        ``(c_V, c_S)`` solving the held constraints by Newton's method in that plane
        (docs/phasefield.md, "Constraint projection").  (The step's own level-``n``
        rows would save the directions' 2 FFTs, but after a large SAV step they point at
        where the interface was: an oblate start then gained energy in the projection.)

        Returns ``φ_c, φ̂_c``, the functional terms at ``φ_c`` and the exact energy change
        ``E(φ_c) − E(φ)`` (bending plus any penalty).  FFTs: ``Δφ`` 1, the directions
        2 (1 for the bulk volume functional, whose ``V' = 1``), the terms at ``φ_c`` 3;
        the iterations none: ``S_ε(φ_c)`` is
        ``(1/c₁)[(ε/2)⟨φ_c, −Δφ_c⟩ + ∫(φ_c² − 1)²/(4ε)]`` with the first term a quadratic in
        ``(c_V, c_S)`` of Parseval sums taken once, and ``V(φ_c)`` is pointwise.
        """
        g, p, tr = self.grid, self.params, self.transform
        hold_v = self.physics.volume.mode == "multipliers"
        hold_a = self.physics.area.mode == "multipliers"
        holds = tuple(w for w, on in zip(HELD_ORDER, (hold_v, hold_a)) if on)
        targets = {"volume": volume_target, "area": area_target}
        # V = ∫φ may vanish: its residual is judged against the box's volume too
        scales = {"volume": max(abs(volume_target), g.volume), "area": abs(area_target)}
        energy_before = None
        for restart in range(PROJECTION_RESTARTS + 1):
            lap = _functional.laplacian_on_nodes(g, tr, phi_hat)
            energy, area, volume, _, sp_, vp_ = _functional.values_from_laplacian(g, phi, lap, p, tr,
                                                                                         curvature=False)
            energy += self.physics.penalty_energy(area, volume, area_target, volume_target)
            del lap
            if energy_before is None:
                energy_before = energy
            residual = held_residual(holds, {"volume": volume, "area": area}, targets, scales,
                                     PROJECTION_TOLERANCE)
            if residual is None:
                if restart == 0:  # already on the constraint: nothing changes
                    return phi, phi_hat, functional_terms(g, tr, phi, p, phi_hat), 0.0
                break
            own = {"volume": np.broadcast_to(vp_, g.local_shape), "area": sp_}
            directions = {name: (np.ascontiguousarray(own[name]), tr.forward(own[name])) for name in holds}
            # an unheld constraint's coefficient stays 0: any held direction fills its slot
            a_v, av_hat = directions.get("volume", directions[holds[-1]])
            a_s, as_hat = directions.get("area", directions[holds[0]])
            coef, converged = self._newton_in_plane(phi, phi_hat, (a_v, a_s), (av_hat, as_hat), holds,
                                                    residual, targets, scales)
            phi, phi_hat = self._shifted(phi, a_v, a_s, coef), self._shifted(phi_hat, av_hat, as_hat, coef)
            if converged:
                break
        terms = functional_terms(g, tr, phi, p, phi_hat)
        energy_after = terms.bending_energy + self.physics.penalty_energy(
            terms.area, terms.volume, area_target, volume_target)
        return phi, phi_hat, terms, energy_after - energy_before

    def _newton_in_plane(self, phi, phi_hat, nodal, spectral_dirs, holds, residual, targets, scales
                         ) -> tuple[tuple[float, float], bool]:
        """Return ``(c_V, c_S)`` that put ``φ + c_V a_V + c_S a_S`` on the held constraints (no FFT).

        And whether they do (to :data:`PROJECTION_TOLERANCE`): the plane may hold no
        root, when the directions are far from the ones at the root; :meth:`_project`
        then starts again from the point reached.  ``residual`` is that of ``c = 0``.
        Each iteration is one compiled pass over the nodes
        (:func:`phasefield._functional_kernels.projection_sums`); the ``|k|²`` sums of
        ``⟨φ_c, −Δφ_c⟩`` are taken once (:func:`phasefield._spectral_kernels.stiffness_sums`).
        """
        from . import _functional_kernels as kf
        from . import _spectral_kernels as ks

        g, eps, c1 = self.grid, self.params.interface_width, _functional.AREA_NORMALIZATION
        a_v, a_s = (np.ascontiguousarray(a, dtype=float) for a in nodal)
        k = ks.stiffness_sums(phi_hat, *spectral_dirs, g.k2, self._nyquist_plane).sum(axis=0)
        k = g.decomposition.sum(k)
        k *= g.volume / g.size**2
        interface = self.params.volume_functional != "bulk"
        acc = np.empty((g.local_shape[0], kf.PROJECTION_SUMS))
        c = np.zeros(2)
        cols = [{"volume": 0, "area": 1}[name] for name in holds]
        size = max(abs(r) / scales[name] for r, name in zip(residual, holds))

        def evaluate(trial):
            """Return the held residual at ``trial`` (None: on target) and its scaled size; fill ``acc``."""
            kf.projection_sums(phi, a_v, a_s, trial[0], trial[1], interface, acc)
            well2, vol = g.decomposition.sum(acc[:, :2].sum(axis=0)) * g.cell_volume
            grad_energy = (k[0] + 2.0 * (trial[0] * k[1] + trial[1] * k[2]) + trial[0] ** 2 * k[3]
                           + 2.0 * trial[0] * trial[1] * k[4] + trial[1] ** 2 * k[5])
            area = (0.5 * eps * grad_energy + well2 / (4.0 * eps)) / c1
            values = {"volume": vol, "area": area}
            r = held_residual(holds, values, targets, scales, PROJECTION_TOLERANCE)
            return r, max(abs(values[name] - targets[name]) / scales[name] for name in holds)

        kf.projection_sums(phi, a_v, a_s, 0.0, 0.0, interface, acc)
        for _ in range(PROJECTION_MAX_ITERATIONS):
            _, _, cub_v, cub_s, slope_v, slope_s = g.decomposition.sum(acc.sum(axis=0)) * g.cell_volume
            # ∂S/∂c_j = (1/c₁)[ε⟨−Δφ_c, a_j⟩ + ⟨φ_c³ − φ_c, a_j⟩/ε],  ∂V/∂c_j = ⟨g'(φ_c), a_j⟩
            jac = {"volume": (slope_v, slope_s),
                   "area": ((eps * (k[1] + c[0] * k[3] + c[1] * k[4]) + cub_v / eps) / c1,
                            (eps * (k[2] + c[0] * k[4] + c[1] * k[5]) + cub_s / eps) / c1)}
            step = np.zeros(2)
            step[cols] = newton_coefficients([[jac[name][j] for j in cols] for name in holds], residual)
            # backtracking: a step that does not shrink the residual is halved (the
            # quadratic |k|² term can make the full Newton step overshoot on a rough field)
            for _ in range(PROJECTION_BACKTRACKS):
                trial = c + step
                new_residual, new_size = evaluate(trial)
                if new_size < size or new_residual is None:
                    break
                step *= 0.5
            c, residual, size = trial, new_residual, new_size
            if residual is None:
                break
        return (float(c[0]), float(c[1])), residual is None

    def _shifted(self, base: np.ndarray, a_v: np.ndarray, a_s: np.ndarray,
                 coef: tuple[float, float]) -> np.ndarray:
        """Return ``base + c_V a_V + c_S a_S`` (nodes or spectrum), in one pass."""
        if not self._compiled(base, a_v, a_s):
            return base + coef[0] * a_v + coef[1] * a_s
        from . import _functional_kernels as kf

        out = self.transform.empty_real() if base.dtype == np.float64 else self.transform.empty_spectral()
        kf.shifted(base, a_v, a_s, coef[0], coef[1], out)
        return out

    def advance(self, state: PhaseFieldState, velocity: np.ndarray | None, dt: float) -> PhaseFieldState:
        """Take one step of ``φ_t = −u·∇φ − γξ`` with the backend's scheme.

        ``sav``: :meth:`_advance_sav`.  ``etd2``/``etd1``: ``u = u^n`` and ``ξ = ξ^n``,
        the same ``ξ`` that made the force on the fluid.
        """
        if self.scheme == "sav":
            return self._aged_tension(state, self._advance_sav(state, velocity, dt), velocity)
        n_hat = self._explicit_hat(state, velocity)
        phi_hat = self.integrator.advance(state.phi_hat, n_hat, state.history, dt)
        phi = self.transform.backward(phi_hat)
        upkeep = 0.0
        if self.constraint_projection and self._holds_with_multipliers:
            phi, phi_hat, terms, upkeep = self._project(phi, phi_hat, state.area_target, state.volume_target)
        else:
            terms = functional_terms(self.grid, self.transform, phi, self.params, phi_hat)
        # The multipliers of the new level see the velocity extrapolated to it from
        # u^n and u^{n-1} (the interface does not know u^{n+1} in a Jacobi step).
        ratio = dt / state.dt_prev if (state.velocity_prev is not None and state.dt_prev) else 0.0
        new = self._complete(
            state.t + dt, phi, phi_hat, terms, state.area_target, state.volume_target,
            velocity=velocity, velocity_prev=state.velocity_prev, ratio=ratio,
            history=self.integrator.push(state.history, n_hat, dt), dt_prev=dt, upkeep=upkeep,
        )
        return self._aged_tension(state, new, velocity)

    # -- stages of the coupled ETDRK4 step (coupling.py; docs/coupling.md) -------
    @property
    def staged_coupling(self) -> bool:
        """Whether the coupled ETDRK4 step can evaluate this backend at its stages.

        It can with the ETD schemes (``etd1``, ``etd2``: ``φ_t = c φ + N(φ, u)`` with the
        stiff symbol ``c``); the SAV step is a scheme of its own.
        """
        return self.scheme in ("etd1", "etd2")

    def rk4_coefficients(self, dt: float):
        """Return the ETDRK4 multipliers of the backend's symbol ``c`` for ``dt``."""
        return self.integrator.rk4_coefficients(dt)

    def spectral_unknown(self, state: PhaseFieldState) -> np.ndarray:
        """Return ``φ̂``: what the coupled ETDRK4 step's stages combine."""
        return state.phi_hat

    def staged_max_stable_dt(self, state: PhaseFieldState, velocity: np.ndarray | None) -> float:
        """Return the step bound inside the coupled ETDRK4 step: :meth:`max_stable_dt`.

        The phase field's own bounds (its ETD symbol's, the penalties', the multipliers')
        are kept as measured for the multistep step; none was remeasured for the stages.
        """
        return self.max_stable_dt(state, velocity)

    def stage(self, level: PhaseFieldState, phi_hat: np.ndarray, t: float,
              velocity: np.ndarray | None) -> PhaseFieldState:
        """Return the state of a stage ``φ̂`` (no projection).

        The state holds its functionals, ``∇φ`` and the multipliers for the stage's own
        velocity (4 FFTs, 7 with a flow).
        """
        phi = self.transform.backward(phi_hat)
        terms = functional_terms(self.grid, self.transform, phi, self.params, phi_hat)
        return self._complete(t, phi, phi_hat, terms, level.area_target, level.volume_target,
                              velocity=velocity)

    def stage_rate(self, state: PhaseFieldState, velocity: np.ndarray | None) -> tuple[np.ndarray, float]:
        """``(N̂, 0)``: ``N̂ = F[−γξ − u·∇φ] − c φ̂`` at a stage (1 FFT).

        The multipliers' work is in the phase field's own energy law (booked with its
        projection), so the constraints' extra power is 0.
        """
        return self._explicit_hat(state, velocity), 0.0

    def finish_stages(self, level: PhaseFieldState, phi_hat: np.ndarray, t: float,
                      velocity: np.ndarray | None, dt: float,
                      constraint_work: float = 0.0) -> PhaseFieldState:
        """Return the new level from the step's combined ``φ̂`` (``constraint_work`` is 0 here).

        That is the projection onto the multiplier-held constraints (booked as upkeep)
        and the multipliers for the new velocity ``u⁺`` (known: the fluid advanced in the
        same stages).
        """
        phi = self.transform.backward(phi_hat)
        upkeep = 0.0
        if self.constraint_projection and self._holds_with_multipliers:
            phi, phi_hat, terms, upkeep = self._project(phi, phi_hat, level.area_target, level.volume_target)
        else:
            terms = functional_terms(self.grid, self.transform, phi, self.params, phi_hat)
        new = self._complete(t, phi, phi_hat, terms, level.area_target, level.volume_target,
                             velocity=velocity, dt_prev=dt, upkeep=upkeep)
        return self._aged_tension(level, new, velocity)

    def finish_stages_in_zone(self, level: PhaseFieldState, phi_hat: np.ndarray, t: float,
                              velocity: np.ndarray | None, dt: float, retain: np.ndarray,
                              constraint_work: float = 0.0) -> tuple[PhaseFieldState, float]:
        """Return :meth:`finish_stages` absorbed in an outflow zone, and the energy the absorption changed."""
        new = self.finish_stages(level, phi_hat, t, velocity, dt, constraint_work)
        before = sum(self.energy(new).values())
        new = self.absorb(new, retain)
        return new, float(sum(self.energy(new).values()) - before)

    @property
    def exchange_coupling(self) -> bool:
        """Whether :meth:`advance_exchange` exists for this configuration (the SAV scheme)."""
        return self.scheme == "sav"

    def advance_exchange(
        self, state: PhaseFieldState, velocity: np.ndarray, dt: float, fluid_fixed: float, fluid_slope: float,
        q: float, scale: float,
    ) -> tuple[PhaseFieldState, float, float]:
        """One step of the energy-stable coupled scheme (``docs/coupling.md``).

        The SAV step of :meth:`_advance_sav` with the transport ``Q⁺ Δt u^n·∇φ^n``
        (first order, no Adams–Bashforth history) and ``Q⁺`` solved with the other
        unknowns (:class:`phasefield.sav.ExchangeRow`; ``fluid_fixed = Δt⟨u_a, N_Q⟩``,
        ``fluid_slope = Δt⟨u_b, N_Q⟩``, ``scale = S``, all energies).  Returns the new
        level, ``Q⁺`` and ``Q⁺⟨μ⁺, T̂⟩`` (the energy the transport moved, energy units).
        Only the SAV scheme has this step.
        """
        if self.scheme != "sav":
            raise ValueError(f"the energy-stable coupled step needs phasefield.scheme = 'sav', not "
                             f"{self.scheme!r}")
        return self._advance_sav(state, velocity, dt, exchange=(fluid_fixed, fluid_slope, q, scale))

    def _advance_sav(self, state: PhaseFieldState, velocity: np.ndarray | None, dt: float,
                     exchange: tuple[float, float, float, float] | None = None):
        """One relaxed SAV step (:mod:`phasefield.sav`; derivation in ``docs/phasefield.md``).

        The relaxation (``L``) and the constraints are implicit, the rest of the
        energy's gradient enters through ``r b`` with ``b`` at level ``n``, the transport
        ``u·∇φ`` by Adams–Bashforth (1, 2, then 3 levels: the fluid's ETD3 weights with a
        zero symbol).  Multiplier-held constraints satisfy ``⟨a_i, φ⁺ − φ⟩ = 0`` exactly
        in the step (the projection then removes the second-order remainder).
        FFTs: ``b`` 1, one per held constraint, the transport 1 (with a flow), ``φ⁺`` 1,
        the functional at the new level 3, ``∇φ⁺`` 3 with a flow.
        """
        g, tr = self.grid, self.transform
        symbol = self._sav_symbol
        terms, a0, v0 = state.terms, state.area_target, state.volume_target
        quad = self._sav_quadratic(state)
        bending = terms.bending_energy  # E₁ = G_ε − ½⟨φ,Lφ⟩: the penalties are rows of the solve
        r, offset = state.sav_r, state.sav_offset
        if bending - quad + offset < _sav.OFFSET_MARGIN * offset:
            # re-anchor C, keeping Ẽ = ½⟨φ,Lφ⟩ + r² − C unchanged
            new_offset = max(_sav.offset_for(quad, bending), offset)
            r = math.sqrt(r * r + new_offset - offset)
            offset = new_offset
        big_r = math.sqrt(bending - quad + offset)
        # b̂ = (F[G'] − Lφ̂)/R: the quadratic part is subtracted in Fourier space (1 FFT),
        # by the solve's passes as they read F[G'] (b_scale)
        gp_hat = tr.forward(terms.bending_variation)
        # one row per held constraint: a multiplier (compliance 0) or a penalty (1/M)
        constraint_hats, compliances, offsets, held = [], [], [], []
        for name, spec, value, target, direction in (
            ("volume", self.physics.volume, terms.volume, v0, terms.volume_variation),
            ("area", self.physics.area, terms.area, a0, terms.area_variation),
        ):
            if spec.mode == "off":
                continue
            d = np.full(g.local_shape, float(direction)) if np.ndim(direction) == 0 else direction
            constraint_hats.append(tr.forward(d))
            penalty = spec.penalized
            compliances.append(1.0 / spec.stiffness if penalty else 0.0)
            aux = dict(zip(("volume", "area"), state.sav_penalty))
            offsets.append(aux.get(name, value - target) if penalty else 0.0)
            held.append(name)
        transport_hat, history, row = None, (), None
        if velocity is not None:
            grad = self._grad(state)
            adv_hat = tr.forward(self._transport(velocity, grad))
        if exchange is not None:
            adv_hat *= dt
            row = _sav.ExchangeRow(adv_hat, *exchange)
        elif velocity is not None:
            # Adams–Bashforth 3 extrapolation of the transport over the step (ETD3 weights of
            # a zero symbol)
            transport_hat = self._extrapolated_transport(adv_hat, state.transport_history, dt)
            history = self._transport_weights.push(state.transport_history, adv_hat, dt)
        sol = _sav.solve_step(g, state.phi_hat, transport_hat, gp_hat, tuple(constraint_hats), symbol, r,
                              self.mobility * dt, tuple(compliances), tuple(offsets), row,
                              out=tr.empty_spectral(), b_scale=1.0 / big_r)
        phi_hat = sol.phi_hat
        phi = tr.backward(phi_hat)
        quad_step = sol.quadratic  # ½⟨φ⁺, Lφ⁺⟩, summed by the solve's last pass
        upkeep = 0.0
        projected = self.constraint_projection and self._holds_with_multipliers
        if projected:
            phi, phi_hat, new_terms, upkeep = self._project(phi, phi_hat, a0, v0)
        else:
            new_terms = functional_terms(g, tr, phi, self.params, phi_hat)
        # the projection moved φ (its energy change alone does not say whether it did)
        quad_new = self._sav_quadratic(phi_hat) if projected else quad_step
        target_sq = new_terms.bending_energy - quad_new + offset
        # What the relaxation may give back: the numerical dissipation and η of the
        # physical one, less what the projection added to ½⟨φ,Lφ⟩.  It is spent first on
        # resetting each penalty's auxiliary value s to the true X − X0, then on moving r
        # towards R⁺ (Ẽ⁺ = the true energy when both fit).
        allowance = (sol.numerical_dissipation + self.sav_relaxation * sol.dissipation
                     - (quad_new - quad_step))
        true_values = {"volume": new_terms.volume - v0, "area": new_terms.area - a0}
        penalty_aux, gap = [], 0.0
        for name, c, x in zip(held, compliances, sol.multipliers):
            if c == 0:
                continue
            s_lin, s_true = c * x, true_values[name]
            cost = 0.5 * (s_true * s_true - s_lin * s_lin) / c
            if cost <= allowance:
                allowance -= cost
                penalty_aux.append(s_true)
            else:
                penalty_aux.append(s_lin)
                gap += 0.5 * (s_lin * s_lin - s_true * s_true) / c
        r_new = _sav.relaxed_auxiliary(sol.r, target_sq, allowance)
        gap += r_new * r_new - target_sq
        solved = dict(zip(held, sol.multipliers))
        solved = (solved.get("volume", 0.0), solved.get("area", 0.0))
        new = self._complete(state.t + dt, phi, phi_hat, new_terms, a0, v0, velocity=velocity, dt_prev=dt,
                             upkeep=upkeep, solved=solved)
        # penalties in the order (volume, area) of the state's field
        aux = dict(zip([n for n, c in zip(held, compliances) if c > 0], penalty_aux))
        penalty_state = (aux.get("volume", 0.0), aux.get("area", 0.0)) if aux else ()
        new = replace(new, sav_r=r_new, sav_offset=offset, sav_gap=gap, transport_history=history,
                      sav_penalty=penalty_state, sav_quad=quad_new)
        if exchange is not None:
            return new, sol.exchange_q, sol.exchange
        return new

    def absorb(self, state: PhaseFieldState, retain: np.ndarray) -> PhaseFieldState:
        """``φ ← −1 + (φ + 1)·retain`` (the exterior is ``φ = −1``), the level rebuilt.

        Operator-split after the ETD step (an outflow zone, :mod:`eulerian_vesicle.model.outflow`):
        the ETD history is kept; with multipliers they are recomputed for the absorbed
        level from ``u^n`` alone (first order in the zone only; the next projection
        restores the held functionals and books it as upkeep).  The step bounds' tension
        norm and its age are kept too: it is an estimate refreshed every
        :data:`TENSION_REFRESH_CALLS` levels, and dropping it here refreshed it (twice)
        at every step of a run with a zone.
        """
        phi = ne.evaluate("(phi + 1.0) * r - 1.0", local_dict={"phi": state.phi, "r": retain})
        phi_hat = self.transform.forward(phi)
        terms = functional_terms(self.grid, self.transform, phi, self.params, phi_hat)
        new = self._complete(
            state.t, phi, phi_hat, terms, state.area_target, state.volume_target,
            velocity=state.velocity_prev, history=state.history, dt_prev=state.dt_prev,
            upkeep=state.upkeep,
        )
        new = replace(new, tension_norm=state.tension_norm, tension_age=state.tension_age)
        if self.scheme == "sav":
            # r restarts at the absorbed level's true energy (the zone's energy change
            # is booked from energy() before and after, the auxiliary gap included)
            r = math.sqrt(terms.bending_energy - self._sav_quadratic(phi_hat) + state.sav_offset)
            new = replace(new, sav_r=r, sav_offset=state.sav_offset, sav_gap=0.0,
                          transport_history=state.transport_history, sav_penalty=())
        return new

    def energy(self, state: PhaseFieldState) -> Mapping[str, float]:
        """Return the named energy terms of the level.

        ``bending`` (``G_ε``), per penalized constraint ``(M/2)(X − X0)²`` and, for the SAV
        scheme, ``sav_auxiliary`` (the modified energy minus the true one: their sum is
        the energy the scheme decreases; the auxiliary term is 0 whenever the relaxation
        closes).
        """
        terms = state.terms
        out = {"bending": terms.bending_energy,
               **self.physics.penalty_terms(terms.area, terms.volume, state.area_target, state.volume_target)}
        if self.scheme == "sav":
            out["sav_auxiliary"] = state.sav_gap
        return out

    def dissipation(self, state: PhaseFieldState) -> float:
        """``γ ∫ ξ²`` of (2.18)."""
        return self.mobility * spectral.inner(self.grid, state.xi, state.xi)

    def upkeep_energy_change(self, state: PhaseFieldState) -> float:
        """Return the exact energy change of the constraint projection that produced ``state``."""
        return state.upkeep

    def indicator(self, state: PhaseFieldState) -> np.ndarray:
        """``φ`` itself (positive inside, profile ``tanh``)."""
        return state.phi

    def measures(self, state: PhaseFieldState) -> InterfaceMeasures:
        """``S_ε`` and the enclosed volume ``(V + |Ω|)/2``."""
        return InterfaceMeasures(area=state.terms.area, volume=0.5 * (state.terms.volume + self.grid.volume))

    def chemical_potential_spread(self, state: PhaseFieldState) -> tuple[float, float]:
        """How far ``ξ`` is from constant across the interface: ``(spread, scale)``.

        ``spread = (∫ (ξ − ξ̄)² |∇φ|² / ∫ |∇φ|²)^{1/2}`` with ``ξ̄ = ∫ ξ|∇φ|² / ∫ |∇φ|²``
        (the interface-weighted standard deviation of ``ξ``: zero exactly when ``ξ`` is
        constant on the interface, i.e. at a constrained equilibrium) and
        ``scale = (∫ G_ε'² |∇φ|² / ∫ |∇φ|²)^{1/2}`` (the same weighted size of the bending
        part alone, which is what the multipliers balance).
        """
        grad = self._grad(state)
        weight = np.einsum("a...,a...->...", grad, grad)
        xi, gp = state.xi, state.terms.bending_variation
        total = self.grid.decomposition.sum
        wsum, xw = total(np.array([float(weight.sum()), float(np.einsum("i,i->", xi.reshape(-1),
                                                                           weight.reshape(-1)))]))
        mean = xw / wsum
        dev = xi - mean
        w = weight.reshape(-1)
        dev2, gp2 = total(np.array([float(np.einsum("i,i,i->", dev.reshape(-1), dev.reshape(-1), w)),
                                    float(np.einsum("i,i,i->", gp.reshape(-1), gp.reshape(-1), w))]))
        return math.sqrt(dev2 / wsum), math.sqrt(gp2 / wsum)

    # -- step bounds ---------------------------------------------------------------
    def tension_coupling(self, state: PhaseFieldState) -> float:
        """Return ``‖P(S'∇φ)‖²``: how strongly an area tension ``μ`` drives the fluid.

        The gradient part of ``μ S'∇φ`` goes into the pressure.  3 forward FFTs.
        """
        g = self.grid
        sp_ = state.terms.area_variation
        grad = self._grad(state)
        if not self._compiled(sp_, grad):
            w_hat = self.transform.forward(sp_ * grad)
            spectral.leray_project(g, w_hat, out=w_hat)
            w = g.rfft_weights
            local = float(np.sum(w * (w_hat.real**2 + w_hat.imag**2)))
            return g.decomposition.sum(local) * g.volume / g.size**2
        from . import _spectral_kernels as k

        product = self.transform.empty_real((3,))
        k.force(sp_, grad, product)  # S'∇φ
        w_hat = self.transform.forward(product)
        local = float(np.sum(k.projected_norm(w_hat, *self._k1d, self._nyquist_plane)))
        return g.decomposition.sum(local) * g.volume / g.size**2

    def _tension_coupling_cached(self, state: PhaseFieldState) -> float:
        """``‖P(S'∇φ)‖²`` as the level carries it (:meth:`_aged_tension`), or computed."""
        if math.isnan(state.tension_norm):
            return self.tension_coupling(state)
        return state.tension_norm

    def _aged_tension(self, old: PhaseFieldState, new: PhaseFieldState,
                      velocity: np.ndarray | None) -> PhaseFieldState:
        """Return ``new`` with the tension norm carried from ``old`` one level older, or refreshed.

        The norm is refreshed (3 FFTs) every :data:`TENSION_REFRESH_CALLS` levels; only
        where the step bounds use it (a flow and an area constraint).
        """
        if velocity is None or self.physics.area.mode == "off":
            return new
        age = old.tension_age + 1
        if math.isnan(old.tension_norm) or age >= TENSION_REFRESH_CALLS:
            return replace(new, tension_norm=self.tension_coupling(new), tension_age=0)
        return replace(new, tension_norm=old.tension_norm, tension_age=age)

    def max_stable_dt(self, state: PhaseFieldState, velocity: np.ndarray | None) -> float:
        """Return the smallest of the advective, penalty and tension–flow bounds.

        * Advection (explicit): ``cfl · h / max|u|``.
        * A penalty ``(M/2)(X − X0)²`` is explicit; its Hessian ``M X'⊗X'`` has the one
          eigenvalue ``M⟨X'²⟩`` (``M_V|Ω|`` for the volume, ``M_A⟨S_ε'²⟩`` for the
          area), and ETD2 steps of ``−γ`` times it are stable for
          ``Δt < 1/(γ M⟨X'²⟩)``; the bound keeps :data:`PENALTY_SAFETY` of that.
        * With a flow, an area multiplier reacts to it one (extrapolated) step late:
          ``Δt ≤ 0.8 ·`` :data:`MULTIPLIER_FEEDBACK_LIMIT` ``/ Λ`` (ETD2;
          :data:`MULTIPLIER_FEEDBACK_LIMIT_SAV` for SAV) with
          ``Λ = ‖P(S'∇φ)‖²/(γ(⟨S'²⟩ − ⟨V'S'⟩²/⟨V'²⟩))`` (the part of ``S'`` the volume
          multiplier does not absorb; ``V' = 1`` gives ``⟨S'⟩²/|Ω|``); an area penalty
          oscillates with ``ω² = M_A‖P(S'∇φ)‖²``: ``Δt ≤`` :data:`PENALTY_OSCILLATION_LIMIT` ``/ ω``.
          ``‖P(S'∇φ)‖²`` is refreshed every :data:`TENSION_REFRESH_CALLS` calls.
        """
        g = self.grid
        bound = float("inf")
        if velocity is not None:
            bound = advective_bound(velocity, g.spacing, self.cfl, decomposition=g.decomposition)
        stiffness = 0.0
        sp_ = state.terms.area_variation
        int_ss = spectral.inner(g, sp_, sp_)
        if self.physics.area.penalized:
            stiffness += self.physics.area.stiffness * int_ss
        vp_ = state.terms.volume_variation
        if self.physics.volume.penalized and np.ndim(vp_) > 0:
            # the bulk functional's penalty is in the implicit symbol (no bound); the
            # interface functional's Hessian M_V V'⊗V' is explicit
            stiffness += self.physics.volume.stiffness * spectral.inner(g, vp_, vp_)
        if stiffness > 0 and self.scheme != "sav":  # the SAV step is stable at every Δt
            bound = min(bound, PENALTY_SAFETY / (self.mobility * stiffness))
        if velocity is not None and self.physics.area.mode in ("multipliers", "penalty"):
            coupling = self._tension_coupling_cached(state)
            if coupling > 0:
                if self.physics.area.mode == "multipliers":
                    var = int_ss
                    if self.physics.volume.mode == "multipliers":
                        int_vv, int_vs, _ = self._volume_gram(state.terms.volume_variation, sp_, sp_)
                        var -= int_vs**2 / int_vv
                    rate = coupling / (self.mobility * var)
                    sav = self.scheme == "sav"
                    limit = MULTIPLIER_FEEDBACK_LIMIT_SAV if sav else MULTIPLIER_FEEDBACK_LIMIT
                    bound = min(bound, MULTIPLIER_FEEDBACK_SAFETY * limit / rate)
                else:
                    omega = math.sqrt(self.physics.area.stiffness * coupling)
                    bound = min(bound, PENALTY_OSCILLATION_LIMIT / omega)
        return bound

    # -- checkpoints -------------------------------------------------------------
    def to_arrays(self, state: PhaseFieldState) -> dict[str, np.ndarray]:
        """Return the level as named arrays: ``φ``, targets, multipliers, scheme history."""
        out = {
            "t": np.array(state.t),
            "phi": state.phi,
            # the stepped φ̂ itself: F[φ] differs from it by round-off, and a resumed run
            # must continue from the same numbers
            "phi_hat": state.phi_hat,
            "tension_norm": np.array(state.tension_norm),
            "tension_age": np.array(state.tension_age),
            "area_target": np.array(state.area_target),
            "volume_target": np.array(state.volume_target),
            "dt_prev": np.array(np.nan if state.dt_prev is None else state.dt_prev),
            "upkeep": np.array(state.upkeep),
            "volume_multiplier": np.array(state.volume_multiplier),
            "area_multiplier": np.array(state.area_multiplier),
        }
        out.update(history_to_arrays(state.history))
        if state.velocity_prev is not None:
            out["velocity_prev"] = state.velocity_prev
        if self.scheme == "sav":
            out["sav_r"] = np.array(state.sav_r)
            out["sav_offset"] = np.array(state.sav_offset)
            out["sav_gap"] = np.array(state.sav_gap)
            if state.sav_penalty:
                out["sav_penalty"] = np.array(state.sav_penalty)
            if state.sav_quad is not None:
                # the step summed it in its update pass; recomputed by the separate pass it
                # differs in the last bits, and a resumed run would not be the same run
                out["sav_quad"] = np.array(state.sav_quad)
            out.update(history_to_arrays(state.transport_history, "transport"))
        return out

    def from_arrays(self, arrays: Mapping[str, np.ndarray]) -> PhaseFieldState:
        """Inverse of :meth:`to_arrays`.

        The multipliers are part of the level (they saw the velocity predicted for it)
        and are restored, not recomputed; so are ``φ̂`` and the step bounds' tension norm,
        so that a resumed run takes the same steps.
        """
        phi = np.array(arrays["phi"], dtype=float)
        if "phi_hat" in arrays:
            phi_hat = self.transform.empty_spectral()
            phi_hat[...] = arrays["phi_hat"]
        else:  # a checkpoint from before φ̂ was stored
            phi_hat = self.transform.forward(phi)
        terms = functional_terms(self.grid, self.transform, phi, self.params, phi_hat)
        lam, mu = float(arrays["volume_multiplier"]), float(arrays["area_multiplier"])
        dt_prev = float(arrays["dt_prev"])
        velocity_prev = None
        if "velocity_prev" in arrays:
            velocity_prev = np.array(arrays["velocity_prev"], dtype=float)
        return PhaseFieldState(
            t=float(arrays["t"]), phi=phi, phi_hat=phi_hat,
            grad_phi=None if velocity_prev is None else self._gradient(phi_hat), terms=terms,
            volume_multiplier=lam, area_multiplier=mu, xi=self._chemical_potential(terms, lam, mu),
            area_target=float(arrays["area_target"]), volume_target=float(arrays["volume_target"]),
            history=self._restored_history(arrays, dt_prev),
            dt_prev=None if math.isnan(dt_prev) else dt_prev, upkeep=float(arrays["upkeep"]),
            velocity_prev=velocity_prev,
            sav_r=float(arrays.get("sav_r", math.nan)), sav_offset=float(arrays.get("sav_offset", math.nan)),
            sav_gap=float(arrays.get("sav_gap", 0.0)),
            sav_penalty=tuple(float(v) for v in arrays["sav_penalty"]) if "sav_penalty" in arrays else (),
            transport_history=self._restored_transport(arrays),
            tension_norm=float(arrays.get("tension_norm", math.nan)),
            tension_age=int(arrays.get("tension_age", 0)),
            sav_quad=float(arrays["sav_quad"]) if "sav_quad" in arrays else None,
        )

    @staticmethod
    def _restored_history(arrays: Mapping[str, np.ndarray], dt_prev: float) -> tuple:
        """Return the ETD history of a checkpoint.

        One written before the shared history format holds the last explicit term as
        ``explicit_prev_hat``, followed by ``dt_prev``.
        """
        if "explicit_prev_hat" in arrays:
            return ((np.array(arrays["explicit_prev_hat"]), float(dt_prev)),)
        return history_from_arrays(arrays)

    @staticmethod
    def _restored_transport(arrays: Mapping[str, np.ndarray]) -> tuple:
        """Return the SAV transport's history.

        Older checkpoints hold it as ``transport_hat_<j>``, ``transport_dt_<j>``.
        """
        if "transport_hat_0" in arrays:
            return tuple((np.array(arrays[f"transport_hat_{j}"]), float(arrays[f"transport_dt_{j}"]))
                         for j in range(2) if f"transport_hat_{j}" in arrays)
        return history_from_arrays(arrays, "transport")

    # -- what the run's blow-up guard says of the resolution -------------------------
    def resolved_width(self, state: PhaseFieldState) -> float:
        """Return the separation below which two walls of the membrane overlap (length).

        Two profiles ``φ = tanh(d/(√2 ε))`` a distance ``s`` apart leave the field
        between them short of the bulk value by ``1 − tanh(s/(2√2 ε)) ≈ 2 e^{−s/(√2 ε)}``;
        that stays below :data:`PROFILE_OVERLAP` for ``s ≥ √2 ε ln(2/PROFILE_OVERLAP)``
        (5.2 ε).  Closer walls feel each other through the diffuse energy: the sharp
        membrane they stand for has no such interaction.
        """
        return math.sqrt(2.0) * self.interface_width * math.log(2.0 / PROFILE_OVERLAP)

    def resolution_hint(self, state: PhaseFieldState) -> str | None:
        """Name the resolution a blow-up may come from: ``ε`` against the grid."""
        eps, h = self.interface_width, min(self.grid.spacing)
        return f"Δt too large for ε = {eps:.4g} (ε/h = {eps / h:.3g}), or an interface narrower than the grid"
