"""The shared incompressible fluid, paper (2.2)–(2.3).

``u_t + (u·∇)u + ∇p = νΔu + f``, ``∇·u = 0`` on the periodic box, unit density.

Four models, so that a scene pays only for what it needs:

``navier-stokes``
    The full equations.  Advection in rotational form ``u×ω`` (the gradient
    ``∇|u|²/2`` joins the pressure), products dealiased by the 2/3 rule, pressure by
    Leray projection, viscosity integrated exactly by ETD3 (:mod:`.timestepping`).
``stokes``
    Unsteady Stokes: no advection, same scheme.
``prescribed``
    An analytic velocity ``u(x, t)``; the interface gets no feedback.
``none``
    ``u ≡ 0``: no fluid arrays at all (a pure gradient flow of the interface).

Each step reports, at the time level it starts from, the kinetic energy
``Ekin = ½∫|u|²``, the viscous dissipation ``Dν = ν∫|∇u|²`` and the power of the
body force ``P = ∫ f·u``, so that a driver closes ``dEkin/dt = −Dν + P``.

Notes
-----
FFT count of one Navier–Stokes step in 3D: 3 backward (ω from ω̂ = ik×û), 3 forward
(``u×ω + f``), 3 backward (the new ``u`` from the new ``û``) = 9.  ``Dν`` uses
``∫|∇u|² = ∫|ω|²`` (exact for periodic, divergence-free ``u``), so all three
diagnostics are dot products of arrays the step holds anyway.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace
from typing import Callable, Protocol

import numpy as np

from . import fluid_kernels as kernels
from . import spectral
from .buffers import RecyclingPool
from .fft import Transform
from .grid import Grid
from .timestepping import ExponentialIntegrator

__all__ = [
    "FluidModel",
    "FluidState",
    "FluidReport",
    "FluidSolver",
    "NavierStokes",
    "PrescribedFlow",
    "NoFlow",
    "make_fluid",
]


#: Most state arrays of each kind (spectral ``û``/``N̂``, physical ``u``) the solver
#: keeps for reuse: a step holds at most 6 spectral (``û``, three ``N̂`` of ETD3, the new
#: ``û`` and ``N̂``) and 2 physical ones alive, so 8 covers a driver that keeps the
#: previous level too.
STATE_POOL_LIMIT = 8


class FluidModel(str, enum.Enum):
    """Which fluid a scene asks for."""

    NAVIER_STOKES = "navier-stokes"
    STOKES = "stokes"
    PRESCRIBED = "prescribed"
    NONE = "none"


@dataclass(frozen=True)
class FluidState:
    """The fluid at one time level.

    Attributes
    ----------
    t : float
        Time.
    u_hat : (d, *spectral_shape) complex array or None
        Velocity coefficients (``None`` for the ``none`` model and prescribed flows).
    u : (d, *shape) float array or None
        The same velocity in physical space (kept so a step never transforms twice).
    history : tuple of (array, float)
        The (unprojected) explicit terms of earlier levels with the step that followed
        each, newest first (the multistep scheme's memory; empty at the start).
    dt_prev : float or None
        The step that produced this level.
    """

    t: float
    u_hat: np.ndarray | None
    u: np.ndarray | None
    history: tuple = ()
    dt_prev: float | None = None


@dataclass(frozen=True)
class FluidReport:
    """Energetics of the fluid at the time level a step starts from (energy units)."""

    kinetic_energy: float
    viscous_dissipation: float
    force_power: float


class FluidSolver(Protocol):
    """What the coupling driver needs from any fluid model."""

    model: FluidModel

    def initial_state(self, u0: np.ndarray | None, t0: float = 0.0) -> FluidState: ...

    def step(self, state: FluidState, force: np.ndarray | None, dt: float) -> tuple[FluidState, FluidReport]: ...

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport: ...

    def max_stable_dt(self, state: FluidState, cfl: float) -> float: ...


class NavierStokes:
    """Pseudo-spectral (unsteady) Navier–Stokes or Stokes solver on a 3D grid.

    Parameters
    ----------
    grid : Grid
        A 3D grid.
    transform : Transform
        The FFT (shared with the interface backend).
    viscosity : float
        Kinematic viscosity ``ν ≥ 0`` (unit density).
    advection : bool
        ``False`` gives the Stokes model.
    scheme : str
        ``'etd3'`` (default: stable for explicit advection up to CFL ≈ 0.23, see
        :mod:`.timestepping`), ``'etd2'`` or ``'etd1'``.

    Notes
    -----
    The step is ``û⁺ = E û + P(Σ_j C_j N̂⁻ʲ)`` with ``N̂ = F[u×ω + f]`` (ETD3 by
    default, :mod:`.timestepping`; the 2/3 mask folded into the ``C_j``).  The Leray
    projector ``P`` commutes with the scalar multipliers ``E, C_j``, so it is applied
    once, to the combination, and the history is stored unprojected.  Outside its 9
    FFTs a step is memory-bound, so its elementwise work is three compiled, threaded
    passes (:mod:`.fluid_kernels`): ``ik×û``; ``u×ω + f`` with the report's three sums;
    the ETD update with the projection and the next FFT's ``1/N``.
    """

    def __init__(
        self,
        grid: Grid,
        transform: Transform,
        viscosity: float,
        advection: bool = True,
        scheme: str = "etd3",
    ) -> None:
        if not viscosity >= 0:
            raise ValueError(f"viscosity must be >= 0, got {viscosity!r}")
        if grid.ndim != 3:
            raise ValueError(f"the fluid solver needs a 3D grid, got shape {grid.shape}")
        self.grid = grid
        self.transform = transform
        self.viscosity = float(viscosity)
        self.advection = bool(advection)
        self.model = FluidModel.NAVIER_STOKES if advection else FluidModel.STOKES
        self.integrator = ExponentialIntegrator(
            -self.viscosity * grid.k2, scheme=scheme, explicit_mask=grid.dealias_mask
        )
        k2 = grid.k2_odd
        self._inv_k2 = np.where(k2 > 0, 1.0 / np.where(k2 > 0, k2, 1.0), 0.0)
        self._k1d = kernels.axis_wavenumbers(grid.k)
        # Work buffers reused by every step (never part of a returned state).
        self._w_hat = transform.empty_spectral((3,))
        self._omega = transform.empty_real((3,))
        self._rhs = transform.empty_real((3,))
        # The arrays of returned states (û, u, N̂) come from pools that reuse an array
        # once no state or view refers to it any more (:mod:`.buffers`): fresh pages
        # cost the kernel's zeroing, ~15 % of a step at 128³.
        self._spectral_pool = RecyclingPool(lambda: transform.empty_spectral((3,)), limit=STATE_POOL_LIMIT)
        self._real_pool = RecyclingPool(lambda: transform.empty_real((3,)), limit=STATE_POOL_LIMIT)

    # -- state ---------------------------------------------------------------
    def initial_state(self, u0: np.ndarray | None, t0: float = 0.0) -> FluidState:
        """Project ``u0`` (physical, ``(3, *shape)``; ``None`` = rest) onto resolved,
        divergence-free fields."""
        g = self.grid
        if u0 is None:
            u_hat = self.transform.empty_spectral((g.ndim,))
            u_hat[...] = 0.0
        else:
            u0 = np.asarray(u0, dtype=float)
            if u0.shape != (g.ndim, *g.shape):
                raise ValueError(f"initial velocity has shape {u0.shape}, expected {(g.ndim, *g.shape)}")
            u_hat = self.transform.forward(u0)
            spectral.leray_project(g, u_hat, out=u_hat)
            u_hat *= g.dealias_mask
        u = self.transform.backward(u_hat)
        return FluidState(t=float(t0), u_hat=u_hat, u=u)

    def velocity(self, state: FluidState) -> np.ndarray:
        """The physical velocity ``(3, *shape)`` at ``state``'s time level."""
        return state.u

    # -- stages of a step ------------------------------------------------------
    def _vorticity(self, u_hat: np.ndarray) -> np.ndarray:
        """ω = ∇×u in physical space, in the solver's work buffer (3 backward FFTs)."""
        # the inverse FFT's 1/N is folded into the kernel's pass
        kernels.vorticity_hat(kernels.as_floats(u_hat), *self._k1d, 1.0 / self.grid.size, kernels.as_floats(self._w_hat))
        return self.transform.backward(self._w_hat, out=self._omega, overwrite_input=True, normalized=False)

    def _level_terms(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        """Fill the work buffer with ``u×ω + f`` (``f`` alone for Stokes) and report the
        level: ``½∫|u|²``, ``ν∫|ω|² (= ν∫|∇u|²)`` and ``∫f·u``, summed in the same pass."""
        u = state.u
        omega = self._vorticity(state.u_hat)
        has_force = force is not None
        f = np.asarray(force, dtype=float) if has_force else u
        if has_force and f.shape != u.shape:
            raise ValueError(f"body force has shape {f.shape}, expected {u.shape}")
        uu, ww, fu = kernels.rotational_rhs(u, omega, f, has_force, self.advection, self._rhs)
        dv = self.grid.cell_volume
        return FluidReport(0.5 * uu * dv, self.viscosity * ww * dv, fu * dv)

    def _explicit(self, state: FluidState, force: np.ndarray | None) -> tuple[np.ndarray | None, FluidReport]:
        """The unprojected explicit term ``N̂ = F[u×ω + f]`` (3 forward FFTs) and the
        report of the time level it is evaluated at."""
        report = self._level_terms(state, force)
        if not self.advection and force is None:
            return None, report
        return self.transform.forward(self._rhs, out=self._spectral_pool.take()), report

    def _update(self, u_hat: np.ndarray, n_hat: np.ndarray | None, history: tuple, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``û⁺ = E û + P(Σ_j C_j N̂⁻ʲ)`` in one fused pass; returns ``û⁺`` and ``û⁺/N``
        (the latter in the work buffer, for the backward FFT to destroy)."""
        out = self._spectral_pool.take()
        if n_hat is None:
            c = self.integrator.coefficients(dt)
            coef, n = (), ()
        else:
            history = history[: self.integrator.history_length]
            c = self.integrator.coefficients(dt, *(h for _, h in history))
            n = (n_hat, *(nj for nj, _ in history))
            coef = c.C
        # unused slots get any array of the right shape (the kernel reads only len(n))
        n_terms = n
        coef = tuple(coef) + (c.E,) * (3 - len(coef))
        n = tuple(n) + (u_hat,) * (3 - len(n))
        kernels.etd_update(u_hat, c.E, *coef, *n, len(n_terms), *self._k1d, self._inv_k2, 1.0 / self.grid.size,
                           out, self._w_hat)
        return out, self._w_hat

    def step(self, state: FluidState, force: np.ndarray | None, dt: float) -> tuple[FluidState, FluidReport]:
        """Advance ``dt``: returns the new state and the report at the old time level.

        ``force`` is ``f`` at the old time level, physical ``(3, *shape)`` or ``None``.
        """
        kernels.use_threads(self.transform.threads)
        n_hat, report = self._explicit(state, force)
        u_hat, scaled = self._update(state.u_hat, n_hat, state.history, dt)
        # the c2r transform may destroy `scaled` (a work buffer): no copy, and the
        # 1/N was applied in the update's pass
        u = self.transform.backward(scaled, out=self._real_pool.take(), overwrite_input=True, normalized=False)
        history = () if n_hat is None else self.integrator.push(state.history, n_hat, dt, self.integrator.history_length)
        new = FluidState(t=state.t + dt, u_hat=u_hat, u=u, history=history, dt_prev=dt)
        return new, report

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        """The report at ``state``'s time level (costs the vorticity's 3 FFTs)."""
        kernels.use_threads(self.transform.threads)
        return self._level_terms(state, force)

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        """Advective bound ``cfl · h / max|u_a|`` (``inf`` at rest or for Stokes).

        Viscosity is integrated exactly and sets no bound.
        """
        if not self.advection:
            return float("inf")
        return _advective_bound(self.grid, state.u, cfl)


def _advective_bound(grid: Grid, u: np.ndarray, cfl: float) -> float:
    bound = float("inf")
    for a, h in enumerate(grid.spacing):
        umax = float(np.max(np.abs(u[a])))
        if umax > 0:
            bound = min(bound, cfl * h / umax)
    return bound


class PrescribedFlow:
    """A given velocity field ``u(x, t)``: the interface is carried, the flow is not
    affected.  ``velocity_fn(t)`` returns ``(d, *shape)``; ``steady`` flows are
    evaluated once.  The report's ``viscous_dissipation`` is that of the given field
    (for reference; nothing balances it)."""

    model = FluidModel.PRESCRIBED

    def __init__(
        self,
        grid: Grid,
        transform: Transform,
        velocity_fn: Callable[[float], np.ndarray],
        viscosity: float = 0.0,
        steady: bool = True,
    ) -> None:
        self.grid = grid
        self.transform = transform
        self.velocity_fn = velocity_fn
        self.viscosity = float(viscosity)
        self.steady = bool(steady)
        self._cache: tuple[np.ndarray, float] | None = None

    def _field(self, t: float) -> tuple[np.ndarray, float]:
        if self.steady and self._cache is not None:
            return self._cache
        u = np.asarray(self.velocity_fn(t), dtype=float)
        g = self.grid
        if u.shape != (g.ndim, *g.shape):
            raise ValueError(f"prescribed velocity has shape {u.shape}, expected {(g.ndim, *g.shape)}")
        u_hat = self.transform.forward(u)
        grad_sq = 0.0
        for ka in g.k:
            amp = (np.abs(1j * ka * u_hat) ** 2).sum(axis=0)
            grad_sq += float(np.sum(g.rfft_weights * amp))
        diss = self.viscosity * grad_sq * g.volume / g.size**2
        self._cache = (u, diss)
        return self._cache

    def initial_state(self, u0: np.ndarray | None = None, t0: float = 0.0) -> FluidState:
        u, _ = self._field(t0)
        return FluidState(t=float(t0), u_hat=None, u=u)

    def velocity(self, state: FluidState) -> np.ndarray:
        return state.u

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        u, diss = self._field(state.t)
        dv = self.grid.cell_volume
        ekin = 0.5 * spectral.dot(u, u) * dv
        power = 0.0 if force is None else spectral.dot(force, u) * dv
        return FluidReport(ekin, diss, power)

    def step(self, state: FluidState, force: np.ndarray | None, dt: float) -> tuple[FluidState, FluidReport]:
        report = self.report(state, force)
        u, _ = self._field(state.t + dt)
        return FluidState(t=state.t + dt, u_hat=None, u=u, dt_prev=dt), report

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        return _advective_bound(self.grid, state.u, cfl)


class NoFlow:
    """``u ≡ 0``: no arrays, no FFTs.  The interface relaxes as a pure gradient flow."""

    model = FluidModel.NONE

    def __init__(self, grid: Grid) -> None:
        self.grid = grid

    def initial_state(self, u0: np.ndarray | None = None, t0: float = 0.0) -> FluidState:
        if u0 is not None and np.any(u0):
            raise ValueError("fluid model 'none' cannot carry a non-zero initial velocity")
        return FluidState(t=float(t0), u_hat=None, u=None)

    def velocity(self, state: FluidState) -> None:
        return None

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        return FluidReport(0.0, 0.0, 0.0)

    def step(self, state: FluidState, force: np.ndarray | None, dt: float) -> tuple[FluidState, FluidReport]:
        return replace(state, t=state.t + dt, dt_prev=dt), FluidReport(0.0, 0.0, 0.0)

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        return float("inf")


def make_fluid(
    model: FluidModel | str,
    grid: Grid,
    transform: Transform,
    viscosity: float = 0.0,
    velocity_fn: Callable[[float], np.ndarray] | None = None,
    steady: bool = True,
    scheme: str = "etd3",
) -> FluidSolver:
    """Build the fluid model a scene names."""
    try:
        model = FluidModel(model)
    except ValueError:
        allowed = ", ".join(m.value for m in FluidModel)
        raise ValueError(f"fluid model {model!r} is not one of {allowed}") from None
    if model is FluidModel.NAVIER_STOKES:
        return NavierStokes(grid, transform, viscosity, advection=True, scheme=scheme)
    if model is FluidModel.STOKES:
        return NavierStokes(grid, transform, viscosity, advection=False, scheme=scheme)
    if model is FluidModel.PRESCRIBED:
        if velocity_fn is None:
            raise ValueError("fluid model 'prescribed' needs a velocity function")
        return PrescribedFlow(grid, transform, velocity_fn, viscosity=viscosity, steady=steady)
    return NoFlow(grid)
