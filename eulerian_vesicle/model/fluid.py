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
(``u×ω + f``), 3 backward (the new ``u`` from the new ``û``) = 9 (the ETD2RK first
step of an ``etd3`` or ``etd2`` run, :meth:`NavierStokes.step`, does this twice: 18).  ``Dν`` uses
``∫|∇u|² = ∫|ω|²`` (exact for periodic, divergence-free ``u``), so all three
diagnostics are dot products of arrays the step holds anyway.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Protocol

import numpy as np

from ..numerics import spectral
from ..numerics.buffers import RecyclingPool
from ..numerics.fft import Transform
from ..numerics.grid import Grid
from ..numerics.timestepping import (
    RUNGE_KUTTA_SCHEMES,
    SCHEMES,
    ETDCoefficients,
    ExponentialIntegrator,
    RungeKuttaCoefficients,
    advective_bound,
    etdrk4_coefficients,
)
from . import fluid_kernels as kernels
from .fluid_models import FluidModel

__all__ = [
    "FluidModel",
    "FluidState",
    "FluidReport",
    "FluidExchange",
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


@dataclass(frozen=True)
class FluidState:
    """The fluid at one time level.

    Attributes
    ----------
    t : float
        Time.
    u_hat : (d, *spectral_shape) complex array or None
        Velocity coefficients (``None`` for the ``none`` model and prescribed flows),
        zero outside the 2/3 box: :meth:`NavierStokes.initial_state` dealiases them
        and a step keeps them so (its update reads only the box).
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
class FluidExchange:
    """The fluid's half of an energy-stable coupled step (:meth:`NavierStokes.exchange_prepare`).

    Attributes
    ----------
    n_hat : array
        ``N̂_Q = F[u×ω + f]``, unprojected: the terms scaled by ``Q⁺``.
    zone_hat : array or None
        ``N̂_Z``: the rest of the applied force (an outflow zone's), not scaled.
    report : FluidReport
        The level the step starts from (with the applied force's power).
    fixed, slope : float
        ``Δt⟨u_a, N_Q⟩`` and ``Δt⟨u_b, N_Q⟩`` (energy): ``Δt⟨u⁺, N_Q⟩ = fixed + Q⁺ slope``.
    """

    n_hat: np.ndarray
    zone_hat: np.ndarray | None
    report: "FluidReport"
    fixed: float
    slope: float


@dataclass(frozen=True)
class FluidReport:
    """Energetics of the fluid at the time level a step starts from (energy units)."""

    kinetic_energy: float
    viscous_dissipation: float
    force_power: float


class FluidSolver(Protocol):
    """What the coupling driver needs from any fluid model."""

    model: FluidModel

    def initial_state(self, u0: np.ndarray | None, t0: float = 0.0) -> FluidState:
        """Return the state at time ``t0`` from the velocity ``u0`` (``None``: at rest)."""
        ...

    def step(self, state: FluidState, force: np.ndarray | None,
             dt: float) -> tuple[FluidState, FluidReport]:
        """Advance by ``dt`` under ``force``; return the new state and the report at the old level."""
        ...

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        """Return the energetics at ``state``'s time level with the force ``force``."""
        ...

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        """Return the largest stable step at CFL number ``cfl`` (``inf`` if none applies)."""
        ...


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
    The step is ``û⁺ = E û + P(M Σ_j C_j N̂⁻ʲ)`` with ``N̂ = F[u×ω + f]`` (ETD3 by
    default, :mod:`.timestepping`) and the 2/3 mask ``M``.  The Leray projector ``P``
    commutes with the scalar multipliers ``E, C_j``, so it is applied once, to the
    combination, and the history is stored unprojected.  Outside its 9 FFTs a step is
    memory-bound, so its elementwise work is three compiled, threaded passes
    (:mod:`.fluid_kernels`): ``ik×û``; ``u×ω + f`` with the report's three sums; the
    ETD update with the projection and the next FFT's ``1/N``.  Since ``û`` and the
    ``M C_j`` vanish outside the 2/3 box (``(2/3)³ ≈ 30 %`` of the modes), the first and
    last passes read only the box, and the multipliers, functions of ``|k|²``, come from
    a table over the box's shells (:func:`shells_of_box`) rather than from arrays of
    every mode: at 128³ the update reads 61 MB instead of 247 MB and writes 66 MB
    instead of 102 MB (the new ``û`` is written inside the box only).

    Cold start.  A multistep scheme has no history at its first step.  ``etd3`` and
    ``etd2`` start with one ETD2RK step (:mod:`.timestepping`, Cox & Matthews eq.
    (22)) instead of exponential Euler, whose local error ``O(h²)`` would make an
    ``etd3`` run second order::

        â = E û⁰ + P(M h φ₁ N̂⁰),    û¹ = E û⁰ + P(M[(h φ₁ − h φ₂) N̂⁰ + h φ₂ N̂(a)]),

    with ``N̂(a) = F[a×(∇×a) + f⁰]``: the force is held at its level-0 value in both
    stages, because the coupling gives the fluid only ``f⁰``.  The local error is then
    ``O(h³)`` and an unforced (or steadily forced) ``etd3`` run is third order globally;
    with a time-dependent force the start is still limited by holding ``f`` over the
    first step (local ``O(h² ḟ)``), the same limit the force's own extrapolation sets in
    the coupling.  The step after it is the ordinary ``etd2`` from ``N̂⁰`` (the history
    holds only that real level-0 term, with the step ``h``), then ``etd3``.  The start
    costs one more explicit term and one more new ``u``: 18 FFTs instead of 9, once per
    run (every later step keeps 9).  For Stokes ``N = f⁰`` does not depend on ``u``, so
    ``N̂(a) = N̂⁰`` and the corrector adds nothing: the first step is exponential Euler,
    which is then exactly ETD2RK, at 9 (6 unforced) FFTs.

    An ``etd2`` run is second order from either start, but the exponential-Euler step's
    error dominates it: on the 3D Taylor–Green vortex (64³, ν = 0.01, E(t = 1)) the
    ETD2RK start makes it 5.5–5.8 times smaller at every Δt
    (``benchmarks/bench_fluid_order.py``) for 9 more FFTs once per run, so ``etd2``
    starts this way too; ``etd1`` is unchanged.  The history format
    (:class:`FluidState`) is unchanged, so a checkpoint taken before the first step
    restarts with the same ETD2RK step and any later one with the same history.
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
        # The multipliers E, C_j and 1/|k|² depend on |k|² only, and the C_j vanish
        # outside the 2/3 box: the update reads them from a table over the box's shells
        # (a few thousand values at 128³) instead of five arrays of N³/2 values.
        box = dealias_box(grid)
        self._x_slot, self._y_slot, _ = box
        self._shell, k2_shells, k2_odd_shells = shells_of_box(grid, box)
        if scheme not in SCHEMES and scheme not in RUNGE_KUTTA_SCHEMES:
            raise ValueError(
                f"fluid scheme {scheme!r} is not one of {', '.join([*SCHEMES, *RUNGE_KUTTA_SCHEMES])}"
            )
        self.scheme = scheme
        # a one-step Runge–Kutta scheme keeps no history: its integrator (exponential
        # Euler) serves only the unforced Stokes step's decay
        self.integrator = ExponentialIntegrator(-self.viscosity * k2_shells,
                                                scheme="etd1" if scheme in RUNGE_KUTTA_SCHEMES else scheme)
        self._k2_shells = k2_shells
        self._rk_cache: RungeKuttaCoefficients | None = None
        # The ETD2RK cold start (class notes) of the multistep schemes.  Private: a
        # benchmark clears it to measure the former exponential-Euler start.
        self._runge_kutta_start = self.integrator.history_length > 0
        self._inv_k2_shells = np.where(k2_odd_shells > 0,
                                       1.0 / np.where(k2_odd_shells > 0, k2_odd_shells, 1.0), 0.0)
        self._table: tuple[object, np.ndarray] | None = None
        self._k1d = kernels.axis_wavenumbers(grid.k)
        # Work buffers reused by every step (never part of a returned state).
        self._w_hat = transform.empty_spectral((3,))
        self._omega = transform.empty_real((3,))
        self._rhs = transform.empty_real((3,))
        # The arrays of returned states (û, u, N̂) come from pools that reuse an array
        # once no state or view refers to it any more (:mod:`.buffers`): fresh pages
        # cost the kernel's zeroing, ~15 % of a step at 128³.
        self._spectral_pool = RecyclingPool(lambda: transform.empty_spectral((3,)), limit=STATE_POOL_LIMIT)
        # The velocities' own pool: its arrays start zeroed and the update writes them
        # only inside the 2/3 box, so they stay zero outside it without being rewritten
        # (a third of the update pass's writes at 128³).  States' arrays are read-only
        # by contract; one written outside the box would break this, as any in-place
        # change to a state breaks the recycling itself.
        self._velocity_pool = RecyclingPool(self._zero_spectral, limit=STATE_POOL_LIMIT)
        self._real_pool = RecyclingPool(lambda: transform.empty_real((3,)), limit=STATE_POOL_LIMIT)

    def _zero_spectral(self) -> np.ndarray:
        a = self.transform.empty_spectral((3,))
        a[...] = 0.0
        return a

    # -- state ---------------------------------------------------------------
    def initial_state(self, u0: np.ndarray | None, t0: float = 0.0) -> FluidState:
        """Project ``u0`` onto resolved, divergence-free fields.

        ``u0`` is physical, ``(3, *shape)``; ``None`` = rest.
        """
        g = self.grid
        if u0 is None:
            u_hat = self.transform.empty_spectral((g.ndim,))
            u_hat[...] = 0.0
        else:
            u0 = np.asarray(u0, dtype=float)
            if u0.shape != (g.ndim, *g.local_shape):
                raise ValueError(f"initial velocity has shape {u0.shape}, "
                                 f"expected {(g.ndim, *g.local_shape)}")
            u_hat = self.transform.forward(u0)
            spectral.leray_project(g, u_hat, out=u_hat)
            u_hat *= g.dealias_mask
        u = self.transform.backward(u_hat)
        return FluidState(t=float(t0), u_hat=u_hat, u=u)

    def velocity(self, state: FluidState) -> np.ndarray:
        """Return the physical velocity ``(3, *shape)`` at ``state``'s time level."""
        return state.u

    # -- stages of a step ------------------------------------------------------
    def _vorticity(self, u_hat: np.ndarray) -> np.ndarray:
        """ω = ∇×u in physical space, in the solver's work buffer (3 backward FFTs)."""
        # the inverse FFT's 1/N is folded into the kernel's pass
        kernels.vorticity_hat(kernels.as_floats(u_hat), *self._k1d, self._x_slot, self._y_slot,
                              self._shell.shape[2], 1.0 / self.grid.size, kernels.as_floats(self._w_hat))
        return self.transform.backward(self._w_hat, out=self._omega, overwrite_input=True, normalized=False)

    def _level_terms(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        """Fill the work buffer with ``u×ω + f`` (``f`` alone for Stokes) and report the level.

        The report holds ``½∫|u|²``, ``ν∫|ω|² (= ν∫|∇u|²)`` and ``∫f·u``, summed in the
        same pass.
        """
        u = state.u
        omega = self._vorticity(state.u_hat)
        has_force = force is not None
        f = np.asarray(force, dtype=float) if has_force else u
        if has_force and f.shape != u.shape:
            raise ValueError(f"body force has shape {f.shape}, expected {u.shape}")
        sums = kernels.rotational_rhs(u, omega, f, has_force, self.advection, self._rhs)
        uu, ww, fu = self.grid.decomposition.sum(np.array(sums))  # one collective for the three
        dv = self.grid.cell_volume
        return FluidReport(0.5 * uu * dv, self.viscosity * ww * dv, fu * dv)

    def _explicit(self, state: FluidState, force: np.ndarray | None) -> tuple[np.ndarray | None, FluidReport]:
        """Return the unprojected explicit term ``N̂ = F[u×ω + f]`` (3 forward FFTs) and a report.

        The report is that of the time level the term is evaluated at.
        """
        report = self._level_terms(state, force)
        if not self.advection and force is None:
            return None, report
        return self.transform.forward(self._rhs, out=self._spectral_pool.take()), report

    def _coefficient_table(self, c) -> np.ndarray:
        """Return the shells' ``(E, C_0, C_1, C_2, 1/|k|²)`` as one ``(n_shells, 5)`` table.

        Unused ``C_j`` are zero; the table is rebuilt only when the integrator's
        coefficients change.
        """
        if self._table is None or self._table[0] is not c:
            table = np.zeros((self._inv_k2_shells.size, 5))
            table[:, 0] = c.E
            for j, cj in enumerate(c.C):
                table[:, 1 + j] = cj
            table[:, 4] = self._inv_k2_shells
            self._table = (c, table)
        return self._table[1]

    def _update(self, u_hat: np.ndarray, n_hat: np.ndarray | None, history: tuple, dt: float,
                coefficients=None) -> tuple[np.ndarray, np.ndarray]:
        """Compute ``û⁺ = E û + P(Σ_j C_j N̂⁻ʲ)`` in one fused pass; returns ``û⁺`` and ``û⁺/N``.

        ``û⁺/N`` is in the work buffer, for the backward FFT to destroy.

        ``coefficients`` (an :class:`~.timestepping.ETDCoefficients`) replaces the
        integrator's multipliers for ``(dt, history steps)``; its ``C_j`` multiply
        ``n_hat`` and the history's terms in order (the ETD2RK corrector).
        """
        out = self._velocity_pool.take()
        if n_hat is None:
            c = self.integrator.coefficients(dt)
            n = ()
        else:
            c = coefficients
            if c is None:
                history = history[: self.integrator.history_length]
                c = self.integrator.coefficients(dt, *(h for _, h in history))
            else:  # the given multipliers say how many terms there are
                history = history[: len(c.C) - 1]
            n = (n_hat, *(nj for nj, _ in history))
        table = self._coefficient_table(c)
        # unused slots get any array of the right shape (the kernel reads only len(n))
        slots = tuple(n) + (u_hat,) * (3 - len(n))
        kernels.etd_update(u_hat, self._shell, table, *slots, len(n), *self._k1d, self._x_slot,
                           self._y_slot, 1.0 / self.grid.size, out, self._w_hat, True)
        return out, self._w_hat

    def step(self, state: FluidState, force: np.ndarray | None, dt: float) -> tuple[FluidState, FluidReport]:
        """Advance ``dt``: returns the new state and the report at the old time level.

        ``force`` is ``f`` at the old time level, physical ``(3, *shape)`` or ``None``.
        From a state without history (a cold start) Navier–Stokes takes the ETD2RK step
        (class notes: 18 FFTs, ``f`` held at this level); every other step is one ETD
        update (9 FFTs).
        """
        kernels.use_threads(self.transform.threads)
        n_hat, report = self._explicit(state, force)
        if self.scheme in RUNGE_KUTTA_SCHEMES and n_hat is not None:
            u_hat, u = self._etdrk4(state, n_hat, force, dt)
            return FluidState(t=state.t + dt, u_hat=u_hat, u=u, history=(), dt_prev=dt), report
        if n_hat is not None and not state.history and self._runge_kutta_start and self.advection:
            u_hat, u = self._etd2rk_start(state, n_hat, force, dt)
        else:
            u_hat, u = self._new_level(state.u_hat, n_hat, state.history, dt)
        history = () if n_hat is None else self.integrator.push(state.history, n_hat, dt)
        new = FluidState(t=state.t + dt, u_hat=u_hat, u=u, history=history, dt_prev=dt)
        return new, report

    def _new_level(self, u_hat: np.ndarray, n_hat: np.ndarray | None, history: tuple, dt: float,
                   coefficients=None) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``û`` by the ETD update (:meth:`_update`) and transform it back.

        Returns ``(û⁺, u⁺)``; the backward transform costs 3 FFTs.
        """
        u_hat_new, scaled = self._update(u_hat, n_hat, history, dt, coefficients)
        # the c2r transform may destroy `scaled` (a work buffer): no copy, and the
        # 1/N was applied in the update's pass
        u = self.transform.backward(scaled, out=self._real_pool.take(), overwrite_input=True,
                                    normalized=False)
        return u_hat_new, u

    def _etd2rk_start(self, state: FluidState, n_hat: np.ndarray, force: np.ndarray | None,
                      dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Take the first step of a cold start by ETD2RK (class notes): ``(û¹, u¹)``.

        Predictor ``â = E û⁰ + P(M h φ₁ N̂⁰)`` (:meth:`_new_level` with no history, 3
        FFTs), its explicit term ``N̂(a) = F[a×ω(a) + f⁰]`` (:meth:`_explicit`, 6 FFTs;
        its report is discarded), corrector ``û¹ = E û⁰ + P(M[C₀ N̂⁰ + C₁ N̂(a)])`` with
        ``C = (h φ₁ − h φ₂, h φ₂)`` (:meth:`.ExponentialIntegrator.etd2rk_corrector`, 3
        FFTs) — the same fused update pass, with ``N̂(a)`` in the history slot.
        """
        a_hat, a = self._new_level(state.u_hat, n_hat, (), dt)
        # the predicted level: only its explicit term is needed (f held at level 0)
        n_a_hat, _ = self._explicit(FluidState(t=state.t + dt, u_hat=a_hat, u=a), force)
        del a_hat, a  # back to their pools before the corrector takes its arrays
        corrector = self.integrator.etd2rk_corrector(dt)
        return self._new_level(state.u_hat, n_hat, ((n_a_hat, -dt),), dt, coefficients=corrector)

    # -- stages of a coupled Runge–Kutta step (coupling.py) ---------------------
    def stage_rate(self, state: FluidState, force: np.ndarray | None) -> tuple[np.ndarray, FluidReport]:
        """Return ``N̂ = F[u×ω + f]`` at a stage (6 FFTs) and the report of that stage."""
        kernels.use_threads(self.transform.threads)
        n_hat, report = self._explicit(state, force)
        if n_hat is None:
            n_hat = self.transform.empty_spectral((3,))
            n_hat[...] = 0.0
        return n_hat, report

    def stage_combine(self, base_hat: np.ndarray, terms: tuple[np.ndarray, ...],
                      coefficients: ETDCoefficients) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(û, u)`` with ``û = E base + P M Σ_j C_j terms_j`` (one fused pass, 3 FFTs)."""
        return self._new_level(base_hat, terms[0], tuple((t, 0.0) for t in terms[1:]), coefficients.dt,
                               coefficients=coefficients)

    def rk4_tables(self, dt: float) -> tuple[ETDCoefficients, ETDCoefficients, ETDCoefficients]:
        """Return the three update passes of an ETDRK4 step (:meth:`_etdrk4_tables`)."""
        return self._etdrk4_tables(dt)

    def _etdrk4_tables(self, dt: float) -> tuple[ETDCoefficients, ETDCoefficients, ETDCoefficients]:
        """Return the three update passes of an ETDRK4 step as kernel coefficients over the shells.

        The half steps ``E½ y + Q N`` and ``E½ a + 2Q N(b) − Q N(y)``, and the final
        ``E y + F₁ N(y) + F₂ (N(a) + N(b)) + F₃ N(c)`` (cached per ``dt``).
        """
        c = self._rk_cache
        if c is None or c.dt != float(dt):
            c = self._rk_cache = etdrk4_coefficients(-self.viscosity * self._k2_shells, dt)
        half = ETDCoefficients((dt / 2,), c.E_half, (c.Q,))
        third = ETDCoefficients((dt / 2,), c.E_half, (2.0 * c.Q, -c.Q))
        final = ETDCoefficients((dt,), c.E, (c.F1, c.F2, c.F3))
        return half, third, final

    def _etdrk4(self, state: FluidState, n_hat: np.ndarray, force: np.ndarray | None,
                dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One ETDRK4 step (:class:`~.timestepping.RungeKuttaCoefficients`): ``(û⁺, u⁺)``.

        The force is held at its level-``n`` value in every stage (the coupling gives the
        fluid ``fⁿ`` only), so with a time-dependent force the step is first order in the
        force's variation.  FFTs: the level's 6, then per stage ``a, b, c`` the stage
        velocity 3 and its ``ω``, ``u×ω + f`` 6, and the new ``u`` 3: 36.
        """
        half, third, final = self._etdrk4_tables(dt)
        t_half = state.t + 0.5 * dt
        a_hat, a = self._new_level(state.u_hat, n_hat, (), dt, coefficients=half)
        n_a, _ = self._explicit(FluidState(t=t_half, u_hat=a_hat, u=a), force)
        del a
        b_hat, b = self._new_level(state.u_hat, n_a, (), dt, coefficients=half)
        n_b, _ = self._explicit(FluidState(t=t_half, u_hat=b_hat, u=b), force)
        del b, b_hat
        c_hat, c = self._new_level(a_hat, n_b, ((n_hat, dt),), dt, coefficients=third)
        n_c, _ = self._explicit(FluidState(t=state.t + dt, u_hat=c_hat, u=c), force)
        del c, c_hat, a_hat
        n_a += n_b  # N(a) + N(b): the final pass takes three terms
        del n_b
        return self._new_level(state.u_hat, n_hat, ((n_a, dt), (n_c, dt)), dt, coefficients=final)

    # -- the energy-stable coupled step (coupling.py; docs/coupling.md) ---------
    def exchange_prepare(self, state: FluidState, membrane: np.ndarray | None, applied: np.ndarray | None,
                         dt: float) -> FluidExchange:
        """Take the fluid's half of the energy-stable coupled step, before ``Q⁺`` is known.

        The step is backward Euler in the viscosity with the exchanged terms
        ``N_Q = u×ω + f`` (membrane force ``f = membrane``) scaled by ``Q⁺`` and the rest
        of the applied force (an outflow zone's, ``applied − membrane``) not::

            (1 + νk²Δt) û⁺ = û + Q⁺ Δt P M N̂_Q + Δt P M N̂_Z,
            u⁺ = u_a + Q⁺ u_b,   û_b = Δt P M N̂_Q / (1 + νk²Δt).

        Returns the terms and ``Δt⟨u_a, N_Q⟩``, ``Δt⟨u_b, N_Q⟩ ≥ 0`` (energy; Parseval).
        FFTs: the level's 6 (``ω``, ``u×ω + f``), 3 more for ``N̂_Z`` with a zone.
        """
        kernels.use_threads(self.transform.threads)
        g = self.grid
        n_total, report = self._explicit(state, applied)
        if n_total is None:  # Stokes without a force: nothing to exchange
            n_total = self.transform.empty_spectral((3,))
            n_total[...] = 0.0
        n_zone = None
        n_q = n_total
        if applied is not None and applied is not membrane:
            extra = applied if membrane is None else applied - membrane
            n_zone = self.transform.forward(extra)
            n_q = n_total - n_zone
        inv = 1.0 / (1.0 + self.viscosity * dt * g.k2)
        pn = spectral.leray_project(g, n_q * g.dealias_mask)
        u_a = state.u_hat * inv
        if n_zone is not None:
            u_a += dt * inv * spectral.leray_project(g, n_zone * g.dealias_mask)
        fixed, slope = g.decomposition.sum(np.array([  # one collective for both
            sum(spectral.spectral_inner(g, u_a[a], pn[a], collective=False) for a in range(3)),
            sum(spectral.spectral_inner(g, pn[a], inv * pn[a], collective=False) for a in range(3))]))
        fixed, slope = dt * fixed, dt * dt * slope
        return FluidExchange(n_q, n_zone, report, float(fixed), float(slope))

    def exchange_finish(self, state: FluidState, prepared: FluidExchange, q: float, dt: float) -> FluidState:
        """Return the new level of :meth:`exchange_prepare`'s step for the solved ``Q⁺ = q``.

        One fused update pass and the new ``u``'s 3 FFTs.  The step keeps no history.
        """
        e = 1.0 / (1.0 + self.viscosity * dt * self._k2_shells)
        n_hat, history, cs = prepared.n_hat, (), (q * dt * e,)
        if prepared.zone_hat is not None:
            history, cs = ((prepared.zone_hat, dt),), (q * dt * e, dt * e)
        c = ETDCoefficients(steps=(dt,), E=e, C=cs)
        u_hat, u = self._new_level(state.u_hat, n_hat, history, dt, coefficients=c)
        return FluidState(t=state.t + dt, u_hat=u_hat, u=u, history=(), dt_prev=dt)

    def exchange_dissipation(self, old: FluidState, new: FluidState, dt: float) -> tuple[float, float]:
        """Return ``(½‖u⁺ − u‖², νΔt‖∇u⁺‖²)`` (energy) of a backward-Euler step.

        This is what the kinetic-energy identity of :meth:`exchange_prepare`'s step
        removes (the numerical and the viscous part; Parseval, no FFT).
        """
        g = self.grid
        du = new.u_hat - old.u_hat
        jump, grad2 = g.decomposition.sum(np.array([  # one collective for both
            sum(spectral.spectral_inner(g, du[a], du[a], collective=False) for a in range(3)),
            sum(spectral.spectral_inner(g, new.u_hat[a], g.k2 * new.u_hat[a], collective=False)
                for a in range(3))]))
        jump, viscous = 0.5 * jump, self.viscosity * dt * grad2
        return float(jump), float(viscous)

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        """Return the report at ``state``'s time level (costs the vorticity's 3 FFTs)."""
        kernels.use_threads(self.transform.threads)
        return self._level_terms(state, force)

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        """Advective bound ``cfl · h / max|u_a|`` (``inf`` at rest or for Stokes).

        Viscosity is integrated exactly and sets no bound.
        """
        if not self.advection:
            return float("inf")
        return advective_bound(state.u, self.grid.spacing, cfl, decomposition=self.grid.decomposition)


def dealias_box(grid: Grid) -> tuple[np.ndarray, np.ndarray, int]:
    """Return the 2/3 box of a 3D grid's spectral array, as the kernels index it.

    Returns ``(x_slot, y_slot, nz_keep)``: ``x_slot[i]`` is the position of spectral
    plane ``i`` among the kept ones along the first axis (``-1`` where the 2/3 rule
    removes it), ``y_slot`` the same along the second, ``nz_keep`` the number of kept
    modes ``0 … nz_keep − 1`` along the halved last axis.  Their product is exactly
    :attr:`Grid.dealias_mask` (the rule is separable; checked here).
    """
    mask = grid.dealias_mask
    keep = [mask.any(axis=tuple(b for b in range(3) if b != a)) for a in range(3)]
    slots = []
    for a in (0, 1):
        slot = np.full(keep[a].size, -1, dtype=np.int64)
        slot[keep[a]] = np.arange(int(keep[a].sum()))
        slots.append(slot)
    nz_keep = int(keep[2].sum())
    box = keep[0][:, None, None] & keep[1][None, :, None] & keep[2][None, None, :]
    if not (keep[2][:nz_keep].all() and np.array_equal(mask, box)):
        raise AssertionError("the dealiasing mask is not a box with a prefix of the halved axis")
    return slots[0], slots[1], nz_keep


def shells_of_box(grid: Grid,
                  box: tuple[np.ndarray, np.ndarray, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group the box's modes by their pair ``(|k|², |k|²_odd)`` (exact float equality).

    Returns ``shell`` (int32, the box's shape ``(n_kept_x, n_kept_y, nz_keep)``: the
    shell of each kept mode) and each shell's ``|k|²`` and ``|k|²_odd``.  A function of
    ``|k|²`` evaluated on the shells and looked up through ``shell`` equals, bit for bit,
    the same function evaluated mode by mode.
    """
    x_slot, y_slot, nz_keep = box
    sub = np.ix_(np.flatnonzero(x_slot >= 0), np.flatnonzero(y_slot >= 0), np.arange(nz_keep))
    pairs = np.stack([grid.k2[sub].ravel(), grid.k2_odd[sub].ravel()], axis=1)
    values, inverse = np.unique(pairs, axis=0, return_inverse=True)
    shell = inverse.reshape(grid.k2[sub].shape).astype(np.int32)
    return shell, values[:, 0].copy(), values[:, 1].copy()


class PrescribedFlow:
    """A given velocity field ``u(x, t)``: the interface is carried, the flow is not affected.

    ``velocity_fn(t)`` returns ``(d, *shape)``; ``steady`` flows are evaluated once.  The
    report's ``viscous_dissipation`` is that of the given field (for reference; nothing
    balances it).
    """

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
        if u.shape != (g.ndim, *g.local_shape):
            raise ValueError(f"prescribed velocity has shape {u.shape}, expected {(g.ndim, *g.local_shape)}")
        u_hat = self.transform.forward(u)
        grad_sq = 0.0
        for ka in g.k:
            amp = (np.abs(1j * ka * u_hat) ** 2).sum(axis=0)
            grad_sq += float(np.sum(g.rfft_weights * amp))
        diss = self.viscosity * g.decomposition.sum(grad_sq) * g.volume / g.size**2
        self._cache = (u, diss)
        return self._cache

    def initial_state(self, u0: np.ndarray | None = None, t0: float = 0.0) -> FluidState:
        """Return the state at ``t0``: the given field at that time (``u0`` is ignored)."""
        u, _ = self._field(t0)
        return FluidState(t=float(t0), u_hat=None, u=u)

    def velocity(self, state: FluidState) -> np.ndarray:
        """Return the physical velocity ``(d, *shape)`` at ``state``'s time level."""
        return state.u

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        """Return the given field's ``½∫|u|²``, ``ν∫|∇u|²`` and the power ``∫f·u`` of ``force``."""
        u, diss = self._field(state.t)
        dv = self.grid.cell_volume
        uu, fu = self.grid.decomposition.sum(np.array(
            [spectral.dot(u, u), 0.0 if force is None else spectral.dot(force, u)]))  # one collective
        return FluidReport(0.5 * uu * dv, diss, fu * dv)

    def step(self, state: FluidState, force: np.ndarray | None,
             dt: float) -> tuple[FluidState, FluidReport]:
        """Move to the given field at ``t + dt``; return it and the report at the old level."""
        report = self.report(state, force)
        u, _ = self._field(state.t + dt)
        return FluidState(t=state.t + dt, u_hat=None, u=u, dt_prev=dt), report

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        """Return the advective bound ``cfl · h / max|u_a|`` of the given field."""
        return advective_bound(state.u, self.grid.spacing, cfl, decomposition=self.grid.decomposition)


class NoFlow:
    """``u ≡ 0``: no arrays, no FFTs.  The interface relaxes as a pure gradient flow."""

    model = FluidModel.NONE

    def __init__(self, grid: Grid) -> None:
        self.grid = grid

    def initial_state(self, u0: np.ndarray | None = None, t0: float = 0.0) -> FluidState:
        """Return the state at ``t0`` (no arrays); a non-zero ``u0`` raises ``ValueError``."""
        if u0 is not None and np.any(u0):
            raise ValueError("fluid model 'none' cannot carry a non-zero initial velocity")
        return FluidState(t=float(t0), u_hat=None, u=None)

    def velocity(self, state: FluidState) -> None:
        """Return ``None``: there is no velocity field."""
        return None

    def report(self, state: FluidState, force: np.ndarray | None) -> FluidReport:
        """Return a report of zeros (no kinetic energy, dissipation or power)."""
        return FluidReport(0.0, 0.0, 0.0)

    def step(self, state: FluidState, force: np.ndarray | None,
             dt: float) -> tuple[FluidState, FluidReport]:
        """Advance the clock by ``dt``; return the new state and a report of zeros."""
        return replace(state, t=state.t + dt, dt_prev=dt), FluidReport(0.0, 0.0, 0.0)

    def max_stable_dt(self, state: FluidState, cfl: float) -> float:
        """Return ``inf``: no flow sets no bound."""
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
