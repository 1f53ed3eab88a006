"""The shared incompressible fluid, paper (2.2)–(2.3).

``u_t + (u·∇)u + ∇p = νΔu + f``, ``∇·u = 0`` on the periodic box, unit density.

Four models, so that a scene pays only for what it needs:

``navier-stokes``
    The full equations.  Advection in rotational form ``u×ω`` (the gradient
    ``∇|u|²/2`` joins the pressure), products dealiased by the 2/3 rule, pressure by
    Leray projection, viscosity integrated exactly by ETD2 (:mod:`.timestepping`).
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

from . import spectral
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
    explicit_prev_hat : array or None
        The projected explicit term ``N⁻¹`` of the previous step (ETD2 history).
    dt_prev : float or None
        The previous step, paired with ``explicit_prev_hat``.
    """

    t: float
    u_hat: np.ndarray | None
    u: np.ndarray | None
    explicit_prev_hat: np.ndarray | None = None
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


def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``a × b`` for 3-vectors, or ``(a_y b, −a_x b)`` (= ``a × b e_z``) for a 2D ``a``
    and a scalar ``b``; written into ``out``."""
    if a.shape[0] == 2:
        np.multiply(a[1], b, out=out[0])
        np.multiply(a[0], b, out=out[1])
        np.negative(out[1], out=out[1])
        return out
    tmp = np.empty_like(out[0])
    for i, (j, k) in enumerate(((1, 2), (2, 0), (0, 1))):
        np.multiply(a[j], b[k], out=out[i])
        np.multiply(a[k], b[j], out=tmp)
        out[i] -= tmp
    return out


class NavierStokes:
    """Pseudo-spectral (unsteady) Navier–Stokes or Stokes solver.

    Parameters
    ----------
    grid : Grid
    transform : Transform
        The FFT (shared with the interface backend).
    viscosity : float
        Kinematic viscosity ``ν ≥ 0`` (unit density).
    advection : bool
        ``False`` gives the Stokes model.
    scheme : str
        ``'etd2'`` (default) or ``'etd1'``.
    """

    def __init__(
        self,
        grid: Grid,
        transform: Transform,
        viscosity: float,
        advection: bool = True,
        scheme: str = "etd2",
    ) -> None:
        if not viscosity >= 0:
            raise ValueError(f"viscosity must be >= 0, got {viscosity!r}")
        self.grid = grid
        self.transform = transform
        self.viscosity = float(viscosity)
        self.advection = bool(advection)
        self.model = FluidModel.NAVIER_STOKES if advection else FluidModel.STOKES
        self.integrator = ExponentialIntegrator(
            -self.viscosity * grid.k2, scheme=scheme, explicit_mask=grid.dealias_mask
        )
        self._ik = tuple(1j * ka for ka in grid.k)

    # -- state ---------------------------------------------------------------
    def initial_state(self, u0: np.ndarray | None, t0: float = 0.0) -> FluidState:
        """Project ``u0`` (physical, ``(d, *shape)``; ``None`` = rest) onto resolved,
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
        return state.u

    # -- the step ------------------------------------------------------------
    def _vorticity(self, u_hat: np.ndarray) -> np.ndarray:
        """ω in physical space (3 backward FFTs in 3D, 1 in 2D)."""
        w_hat = spectral.curl(self.grid, u_hat)
        return self.transform.backward(w_hat, overwrite_input=True)

    def _energetics(self, u: np.ndarray, omega: np.ndarray | None, force: np.ndarray | None) -> FluidReport:
        dv = self.grid.cell_volume
        ekin = 0.5 * float(np.vdot(u.ravel(), u.ravel())) * dv
        if omega is None:
            diss = self._dissipation_spectral(u)
        else:
            diss = self.viscosity * float(np.vdot(omega.ravel(), omega.ravel())) * dv
        power = 0.0 if force is None else float(np.vdot(force.ravel(), u.ravel())) * dv
        return FluidReport(ekin, diss, power)

    def _dissipation_spectral(self, u: np.ndarray) -> float:
        u_hat = self.transform.forward(u)
        g = self.grid
        amp = (u_hat.real**2 + u_hat.imag**2).sum(axis=0)
        return self.viscosity * float(np.sum(g.rfft_weights * g.k2 * amp)) * g.volume / g.size**2

    def _explicit(self, state: FluidState, force: np.ndarray | None) -> tuple[np.ndarray, FluidReport]:
        """Projected, transformed explicit term ``N̂ = P F[u×ω + f]`` and the report."""
        g = self.grid
        u = state.u
        if self.advection:
            omega = self._vorticity(state.u_hat)
            report = self._energetics(u, omega, force)
            rhs = self.transform.empty_real((g.ndim,))
            _cross(u, omega, rhs)
            del omega
            if force is not None:
                rhs += force
        else:
            report = self._energetics(u, None if self.viscosity == 0 else self._vorticity(state.u_hat), force)
            rhs = force
        if rhs is None:
            return None, report
        n_hat = self.transform.forward(rhs)
        spectral.leray_project(g, n_hat, out=n_hat)
        return n_hat, report

    def step(self, state: FluidState, force: np.ndarray | None, dt: float) -> tuple[FluidState, FluidReport]:
        """Advance ``dt``: returns the new state and the report at the old time level.

        ``force`` is ``f`` at the old time level, physical ``(d, *shape)`` or ``None``.
        """
        n_hat, report = self._explicit(state, force)
        if n_hat is None:
            c = self.integrator.coefficients(dt, None)
            u_hat = c.E * state.u_hat
        else:
            u_hat = self.integrator.step(state.u_hat, n_hat, state.explicit_prev_hat, dt, state.dt_prev)
        u = self.transform.backward(u_hat)
        new = FluidState(t=state.t + dt, u_hat=u_hat, u=u, explicit_prev_hat=n_hat, dt_prev=dt)
        return new, report

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        """The report at ``state``'s time level (costs the vorticity's FFTs)."""
        return self._energetics(state.u, self._vorticity(state.u_hat), force)

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        """Advective bound ``cfl · h / max|u_a|`` (``inf`` at rest or for Stokes).

        Viscosity is integrated exactly and sets no bound.
        """
        if not self.advection:
            return float("inf")
        bound = float("inf")
        for a, h in enumerate(self.grid.spacing):
            umax = float(np.max(np.abs(state.u[a])))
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
        ekin = 0.5 * float(np.vdot(u.ravel(), u.ravel())) * dv
        power = 0.0 if force is None else float(np.vdot(force.ravel(), u.ravel())) * dv
        return FluidReport(ekin, diss, power)

    def step(self, state: FluidState, force: np.ndarray | None, dt: float) -> tuple[FluidState, FluidReport]:
        report = self.report(state, force)
        u, _ = self._field(state.t + dt)
        return FluidState(t=state.t + dt, u_hat=None, u=u, dt_prev=dt), report

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        bound = float("inf")
        for a, h in enumerate(self.grid.spacing):
            umax = float(np.max(np.abs(state.u[a])))
            if umax > 0:
                bound = min(bound, cfl * h / umax)
        return bound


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
    scheme: str = "etd2",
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
