"""One time step of fluid and membrane together — the one place they meet.

The step is Jacobi-coupled: both the fluid and the interface advance from time level
``n`` using only level-``n`` data of the other (the force ``f^n`` from the interface,
the velocity ``u^n`` from the fluid), each with its own scheme (the fluid's ETD3; the
phase field's SAV or ETD2, the level set's ETD), extrapolating its explicit terms in
time (Adams–Bashforth), so the two advances could run in either order.  The coupled
order is the lower of the two schemes' (the phase field's default SAV step is first
order).

Stages (named so a profile reads like this list):

1. ``_interface_force``: ``f^n`` from the interface state (nothing if there is no
   fluid to push or no interface);
2. ``_advance_fluid``: the fluid to ``n+1`` with ``f^n``; its report of level ``n``;
3. ``_advance_interface``: the interface to ``n+1`` in ``u^n``;
4. ``_record``: what the ledger needs of level ``n``.

With an outflow zone (:mod:`.outflow`) the fluid receives ``(1 − w) f^n`` plus the
zone's force, and the new interface level is absorbed in the zone; the zone's power and
the energy each absorption removes are recorded beside the physics, never mixed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np

from ..numerics import spectral
from ..numerics.timestepping import COUPLING_SCHEMES, MAX_CFL, RUNGE_KUTTA_SCHEMES
from .backend import BackendConfigError, InterfaceBackend
from .fluid import FluidModel, FluidReport, FluidSolver, FluidState
from .outflow import OutflowZone

__all__ = ["SimState", "LevelRecord", "Coupling", "COUPLING_SCHEMES"]


@dataclass(frozen=True)
class SimState:
    """Everything at one time level: the clock, the fluid and the interface state."""

    step: int
    t: float
    fluid: FluidState
    interface: Any | None
    #: Interface energy the outflow zone's absorption changed in the step that
    #: produced this level (0 without a zone).
    zone_energy_change: float = 0.0
    #: The energy-stable coupling's exchange scalar ``Q`` (1 in the continuous
    #: problem and at the start; unused by the Jacobi coupling).
    exchange: float = 1.0
    #: Its energy scale ``S`` (energy units; ``None`` until the first exchange step
    #: fixes it from the level-0 energy).
    exchange_scale: float | None = None
    #: The step up to which the relaxation keeps ``Q = 1`` (time units; from the step
    #: that produced this level, ``EXCHANGE_STEP_FRACTION`` applied; ``inf`` before
    #: the first exchange step).
    exchange_step_bound: float = math.inf


@dataclass(frozen=True)
class LevelRecord:
    """Energetics of one time level (energies in energy units, rates per unit time).

    ``force_power`` is ``∫ f·u`` of the force the fluid received;
    ``upkeep_energy_change`` is the energy that upkeep (reinitialization, volume
    correction) changed in the step that *produced* this level.  ``area``/``volume``
    are the backend's functionals (NaN without one).  With an outflow zone,
    ``zone_power`` is the power it puts into the system at this level,
    ``∫ (f_applied − f_membrane)·u``, and ``zone_energy_change`` the interface energy
    its absorption changed in the step that produced this level.
    """

    step: int
    t: float
    kinetic_energy: float
    viscous_dissipation: float
    force_power: float
    interface_energy: Mapping[str, float]
    interface_dissipation: float
    upkeep_energy_change: float
    area: float
    volume: float
    zone_power: float = 0.0
    zone_energy_change: float = 0.0
    #: A multi-stage step's quadrature of the rates over the step that *starts* at this
    #: level, ``(viscous_dissipation, interface_dissipation, force_power, zone_power)``
    #: averaged with the scheme's weights over its stages (the coupled ETDRK4 step:
    #: ``(1, 2, 2, 1)/6`` over ``y, a, b, c``): the ledger's quadrature of that step,
    #: at the scheme's order.  ``None``: the trapezoid of the two levels.
    step_rates: tuple[float, float, float, float] | None = None

    @property
    def interface_energy_total(self) -> float:
        """The sum of the named interface energy terms (energy units)."""
        return float(sum(self.interface_energy.values()))


#: ``S = EXCHANGE_SCALE_FACTOR × max(E_total at level 0, EXCHANGE_SCALE_FLOOR)``: the
#: energy scale of the exchange scalar's term ``(S/2)(Q² − 1)``.  Any ``S > 0`` keeps
#: the step energy-stable; a step whose exchanged powers miss each other by ``ΔW``
#: (energy) moves ``Q`` by ``ΔW/S``, so ``S`` of the order of the system's energy
#: keeps ``Q − 1`` of the order of the relative energy error the step makes anyway.
EXCHANGE_SCALE_FACTOR = 1.0
#: Floor of the level-0 energy in that rule (energy units), for a start at rest
#: with no interface energy.
EXCHANGE_SCALE_FLOOR = 1e-12
#: Fraction ``η`` of the step's viscous dissipation that the relaxation of ``Q`` may
#: spend (besides the step's numerical dissipation ``½‖u⁺ − u‖² + (S/2)(Q⁺ − Q)²``) to
#: move ``Q⁺`` back towards 1, as the phase field's relaxation moves its ``r``
#: (``docs/coupling.md``); the energy then still falls by ``(1 − η)`` of the physical
#: dissipation at least.  Without it ``Q`` decays at large steps and the coupling with it.
EXCHANGE_RELAXATION = 0.5
#: The adaptive step's ``exchange`` bound is this fraction of the step at which the
#: relaxation can still bring ``Q`` back to 1 (``docs/coupling.md``).  A step's
#: exchange deficit ``(S/2)(1 − Q⁺²)`` (the exchanged powers missing each other) and
#: the quadratic part of the budget, ``½‖u⁺ − u‖² + (S/2)(Q⁺ − Q)²``, grow like
#: ``Δt²``, the viscous part ``η νΔt‖∇u⁺‖²`` like ``Δt``; measured on the step just
#: taken, the budget covers the deficit up to
#: ``Δt_Q = Δt · η νΔt‖∇u⁺‖² / (deficit − quadratic part)``.  Beyond it the step is
#: still energy-stable but ``Q`` drifts below 1, weakening advection and coupling
#: together (measured on the paper's jet at 32³, CFL 0.2: ``Q`` 1 → 0.07).
EXCHANGE_STEP_FRACTION = 0.5


class Coupling:
    """Composes a fluid model and (optionally) an interface backend.

    ``scheme`` is one of :data:`COUPLING_SCHEMES`.  ``"energy-stable"`` needs a
    backend that declares ``exchange_coupling``; with a fluid that does not move under
    the force (``none``, ``prescribed``) there is nothing to exchange and the step is
    the Jacobi one.
    """

    def __init__(self, fluid: FluidSolver, backend: InterfaceBackend | None, zone: OutflowZone | None = None,
                 scheme: str = "jacobi") -> None:
        if scheme not in COUPLING_SCHEMES:
            raise ValueError(f"time.coupling = {scheme!r} is not one of {', '.join(COUPLING_SCHEMES)}")
        self.fluid = fluid
        self.backend = backend
        self.zone = zone
        self.scheme = scheme
        self._fluid_is_dynamic = fluid.model in (FluidModel.NAVIER_STOKES, FluidModel.STOKES)
        if scheme == "energy-stable" and backend is not None and not backend.exchange_coupling:
            raise BackendConfigError(
                "scene key 'time.coupling' = 'energy-stable' needs a membrane backend with an exchange step; "
                f"the {backend.name} backend as configured has none (the phase field has it with its "
                f"scheme \"sav\"; the level set not); use time.coupling = \"jacobi\"")
        self._exchanges = scheme == "energy-stable" and backend is not None and self._fluid_is_dynamic
        # The coupled ETDRK4 step: the fluid's scheme is etdrk4 and the backend has stages
        self._staged = (not self._exchanges and backend is not None and self._fluid_is_dynamic
                        and getattr(fluid, "scheme", None) in RUNGE_KUTTA_SCHEMES and backend.staged_coupling)

    # -- the stages ------------------------------------------------------------
    def _interface_force(self, state: SimState) -> np.ndarray | None:
        if self.backend is None or self.fluid.model is FluidModel.NONE:
            return None
        return self.backend.force(state.interface)

    def _applied_force(self, state: SimState, membrane: np.ndarray | None,
                       relax_over: float | None = None) -> np.ndarray | None:
        """Return what the fluid receives: the membrane force, masked and joined by the zone's.

        The zone's force relaxes exactly over ``relax_over`` in the energy-stable step.
        """
        if self.zone is None or not self._fluid_is_dynamic:
            return membrane
        return self.zone.applied_force(membrane, state.fluid.u, relax_over)

    def _zone_power(self, state: SimState, membrane: np.ndarray | None, report: FluidReport) -> float:
        """``∫ (f_applied − f_membrane)·u`` (0 without a zone)."""
        if self.zone is None or not self._fluid_is_dynamic:
            return 0.0
        mem = (0.0 if membrane is None
               else spectral.inner(self.fluid.grid, membrane, state.fluid.u))
        return report.force_power - mem

    def _advance_fluid(self, state: SimState, force: np.ndarray | None,
                       dt: float) -> tuple[FluidState, FluidReport]:
        return self.fluid.step(state.fluid, force, dt)

    def _advance_interface(self, state: SimState, velocity: np.ndarray | None,
                           dt: float) -> tuple[Any, float]:
        """Return the new interface level and the energy the zone's absorption changed."""
        if self.backend is None:
            return None, 0.0
        new = self.backend.advance(state.interface, velocity, dt)
        if self.zone is None or self.zone.interface_rate == 0:
            return new, 0.0
        before = sum(self.backend.energy(new).values())
        new = self.backend.absorb(new, self.zone.retention(dt))
        return new, float(sum(self.backend.energy(new).values()) - before)

    def _record(self, state: SimState, report: FluidReport, zone_power: float = 0.0) -> LevelRecord:
        b, s = self.backend, state.interface
        if b is None:
            energy, diss, upkeep, area, volume = {}, 0.0, 0.0, float("nan"), float("nan")
        else:
            m = b.measures(s)
            energy, diss, upkeep, area, volume = (
                dict(b.energy(s)), b.dissipation(s), b.upkeep_energy_change(s), m.area, m.volume
            )
            if self._exchanges:
                energy["exchange_auxiliary"] = self._exchange_energy(state)
        return LevelRecord(
            step=state.step,
            t=state.t,
            kinetic_energy=report.kinetic_energy,
            viscous_dissipation=report.viscous_dissipation,
            force_power=report.force_power,
            interface_energy=energy,
            interface_dissipation=diss,
            upkeep_energy_change=upkeep,
            area=area,
            volume=volume,
            zone_power=zone_power,
            zone_energy_change=state.zone_energy_change,
        )

    # -- public ----------------------------------------------------------------
    def initial_state(self, fluid_state: FluidState, interface_state: Any | None) -> SimState:
        """Return level 0 (step 0, at the fluid state's time) of the fluid and interface states."""
        return SimState(step=0, t=fluid_state.t, fluid=fluid_state, interface=interface_state)

    def step(self, state: SimState, dt: float, t_new: float | None = None) -> tuple[SimState, LevelRecord]:
        """Advance by ``dt``; returns the new state and the record of the old level.

        ``t_new`` (default ``t + dt``) lets the driver compute times as ``t0 + nΔt``
        rather than by repeated addition.
        """
        if self._exchanges:
            return self._exchange_step(state, dt, t_new)
        if self._staged:
            return self._staged_step(state, dt, t_new)
        membrane = self._interface_force(state)
        velocity = getattr(state.fluid, "u", None)
        fluid_new, report = self._advance_fluid(state, self._applied_force(state, membrane), dt)
        interface_new, absorbed = self._advance_interface(state, velocity, dt)
        record = self._record(state, report, self._zone_power(state, membrane, report))
        t = state.t + dt if t_new is None else t_new
        new = SimState(step=state.step + 1, t=t, fluid=fluid_new, interface=interface_new,
                       zone_energy_change=absorbed)
        return new, record

    # -- the coupled ETDRK4 step -----------------------------------------------
    def _stage_rates(self, fluid_state: FluidState, iface, t: float, dt: float):
        """Return ``(N̂_u, N̂_φ, report, membrane force)`` at one stage.

        The stage uses the membrane force of the stage state, the zone's force on the
        stage velocity (relaxing exactly over the step, which the Runge–Kutta stages keep
        stable at any rate), and both rates.
        """
        b = self.backend
        membrane = b.force(iface)
        applied = membrane if self.zone is None else self.zone.applied_force(membrane, fluid_state.u, dt)
        n_u, report = self.fluid.stage_rate(fluid_state, applied)
        zone_power = 0.0
        if self.zone is not None:
            zone_power = report.force_power - spectral.inner(self.fluid.grid, membrane, fluid_state.u)
        n_iface, constraint_power = b.stage_rate(iface, fluid_state.u)
        rates = np.array([report.viscous_dissipation, b.dissipation(iface), report.force_power, zone_power,
                          constraint_power])
        return n_u, n_iface, report, membrane, rates

    def _staged_step(self, state: SimState, dt: float, t_new: float | None) -> tuple[SimState, LevelRecord]:
        """One ETDRK4 step of fluid and membrane together (``docs/coupling.md``).

        Both advance through the same stages of Cox & Matthews' ETDRK4
        (:class:`~.timestepping.RungeKuttaCoefficients`): at each stage the membrane
        force is that of the stage's interface and the transport uses the stage's
        velocity, so the coupling is as accurate as the scheme.  The new level is then
        projected onto the multiplier-held constraints (upkeep) and absorbed in the zone.
        """
        fl, b = self.fluid, self.backend
        half, third, final = fl.rk4_tables(dt)
        c = b.rk4_coefficients(dt)
        t = state.t
        u_hat, s0 = state.fluid.u_hat, state.interface
        y0 = b.spectral_unknown(s0)
        n_u0, n_p0, report, membrane0, rates0 = self._stage_rates(state.fluid, s0, t, dt)
        # stage a
        ua_hat, ua = fl.stage_combine(u_hat, (n_u0,), half)
        pa_hat = c.E_half * y0 + c.Q * n_p0
        fa = FluidState(t=t + 0.5 * dt, u_hat=ua_hat, u=ua)
        n_ua, n_pa, _, _, rates_a = self._stage_rates(fa, b.stage(s0, pa_hat, t + 0.5 * dt, ua), t, dt)
        # stage b
        ub_hat, ub = fl.stage_combine(u_hat, (n_ua,), half)
        pb_hat = c.E_half * y0 + c.Q * n_pa
        fb = FluidState(t=t + 0.5 * dt, u_hat=ub_hat, u=ub)
        n_ub, n_pb, _, _, rates_b = self._stage_rates(fb, b.stage(s0, pb_hat, t + 0.5 * dt, ub), t, dt)
        del fb, ub, ub_hat
        # stage c, from a
        uc_hat, uc = fl.stage_combine(ua_hat, (n_ub, n_u0), third)
        pc_hat = c.E_half * pa_hat + c.Q * (2.0 * n_pb - n_p0)
        fc = FluidState(t=t + dt, u_hat=uc_hat, u=uc)
        n_uc, n_pc, _, _, rates_c = self._stage_rates(fc, b.stage(s0, pc_hat, t + dt, uc), t, dt)
        del fc, uc, uc_hat, fa, ua, ua_hat, pa_hat, pb_hat, pc_hat
        n_ua += n_ub
        del n_ub
        new_hat, new_u = fl.stage_combine(u_hat, (n_u0, n_ua, n_uc), final)
        y_new = c.E * y0 + c.F1 * n_p0 + c.F2 * (n_pa + n_pb) + c.F3 * n_pc
        fluid_new = FluidState(t=t + dt, u_hat=new_hat, u=new_u, history=(), dt_prev=dt)
        # the energy law integrated by the same stages (ETDRK4's weights at a zero symbol);
        # the last entry is the held constraints' work on the fluid, which the backend books
        step_rates = (rates0 + 2.0 * rates_a + 2.0 * rates_b + rates_c) / 6.0
        work = float(step_rates[4]) * dt
        absorbed = 0.0
        if self.zone is not None and self.zone.interface_rate != 0:
            retain = self.zone.retention(dt)
            interface_new, absorbed = b.finish_stages_in_zone(s0, y_new, t + dt, new_u, dt, retain,
                                                              constraint_work=work)
        else:
            interface_new = b.finish_stages(s0, y_new, t + dt, new_u, dt, constraint_work=work)
        record = self._record(state, report, self._zone_power(state, membrane0, report))
        record = replace(record, step_rates=tuple(float(v) for v in step_rates[:4]))
        t_next = t + dt if t_new is None else t_new
        new = SimState(step=state.step + 1, t=t_next, fluid=fluid_new, interface=interface_new,
                       zone_energy_change=absorbed)
        return new, record

    # -- the energy-stable step -------------------------------------------------
    def _exchange_energy(self, state: SimState) -> float:
        """``(S/2)(Q² − 1)``: the exchange scalar's part of the modified energy."""
        scale = state.exchange_scale if state.exchange_scale is not None else 0.0
        return 0.5 * scale * (state.exchange * state.exchange - 1.0)

    def _relaxed_exchange(self, state: SimState, fluid_new, q: float, scale: float, dt: float) -> float:
        """Return ``(Q⁺, Δt_Q)``: the relaxed exchange scalar and the step bound.

        ``Q⁺`` is moved towards 1 as far as ``(S/2)Q⁺²`` may rise by the budget
        ``½‖u⁺ − u‖² + (S/2)(Q⁺ − Q)² + η νΔt‖∇u⁺‖²`` (:data:`EXCHANGE_RELAXATION`), and
        ``Δt_Q`` is the step bound that keeps the budget ahead of the deficit
        (:data:`EXCHANGE_STEP_FRACTION`).
        """
        jump, viscous = self.fluid.exchange_dissipation(state.fluid, fluid_new, dt)
        budget = jump + 0.5 * scale * (q - state.exchange) ** 2 + EXCHANGE_RELAXATION * viscous
        ceiling = q * q + 2.0 * budget / scale
        # the step up to which the budget would cover the deficit (EXCHANGE_STEP_FRACTION)
        excess = 0.5 * scale * (1.0 - q * q) - (budget - EXCHANGE_RELAXATION * viscous)
        bound = (EXCHANGE_STEP_FRACTION * dt * EXCHANGE_RELAXATION * viscous / excess
                 if excess > 0 else math.inf)
        if ceiling >= 1.0:
            return 1.0, bound
        return (math.copysign(math.sqrt(ceiling), q) if q != 0 else math.sqrt(ceiling)), bound

    def _exchange_step(self, state: SimState, dt: float, t_new: float | None) -> tuple[SimState, LevelRecord]:
        """One energy-stable coupled step (``docs/coupling.md``).

        Fluid backward Euler in ``ν`` and the interface's SAV step, with advection,
        membrane force and transport scaled by ``Q⁺``; ``Q⁺`` solves one row beside the
        interface's multipliers.  The zone's force and absorption stay outside the
        exchange (the zone is booked apart, as in the Jacobi step).
        """
        b = self.backend
        scale = state.exchange_scale
        if scale is None:  # fixed once, from the level-0 energy
            e0 = self.fluid.report(state.fluid, None).kinetic_energy + sum(b.energy(state.interface).values())
            scale = EXCHANGE_SCALE_FACTOR * max(abs(e0), EXCHANGE_SCALE_FLOOR)
            state = replace(state, exchange_scale=scale)
        membrane = b.force(state.interface)
        applied = self._applied_force(state, membrane, relax_over=dt)
        prepared = self.fluid.exchange_prepare(state.fluid, membrane, applied, dt)
        interface_new, q, _ = b.advance_exchange(state.interface, state.fluid.u, dt, prepared.fixed,
                                                 prepared.slope, state.exchange, scale)
        fluid_new = self.fluid.exchange_finish(state.fluid, prepared, q, dt)
        q, bound = self._relaxed_exchange(state, fluid_new, q, scale, dt)
        absorbed = 0.0
        if self.zone is not None and self.zone.interface_rate != 0:
            before = sum(b.energy(interface_new).values())
            interface_new = b.absorb(interface_new, self.zone.retention(dt))
            absorbed = float(sum(b.energy(interface_new).values()) - before)
        report = prepared.report
        record = self._record(state, report, self._zone_power(state, membrane, report))
        t = state.t + dt if t_new is None else t_new
        new = SimState(step=state.step + 1, t=t, fluid=fluid_new, interface=interface_new,
                       zone_energy_change=absorbed, exchange=q, exchange_scale=scale,
                       exchange_step_bound=bound)
        return new, record

    def record(self, state: SimState) -> LevelRecord:
        """Return the record of ``state``'s level without stepping (for the last level).

        The zone's force is the one the scheme applies at a level: in the staged and the
        energy-stable steps it relaxes exactly over the step (``(1 − e^{−λ_u w Δt})/Δt``),
        here over the step that reached the level, which the last level has instead of
        a next one (with the plain rate ``λ_u w`` the last row of a staged run with a
        zone reported 8 times the force power of the same level inside a longer run).
        """
        membrane = self._interface_force(state)
        relax_over = state.fluid.dt_prev if (self._staged or self._exchanges) else None
        report = self.fluid.report(state.fluid, self._applied_force(state, membrane, relax_over))
        return self._record(state, report, self._zone_power(state, membrane, report))

    def step_bounds(self, state: SimState, cfl: float) -> dict[str, float]:
        """Return each step bound by name.

        ``advection`` (the fluid's, at CFL number ``cfl``: a stability bound of the
        Jacobi step's ETD3, an accuracy choice of the energy-stable one), ``exchange``
        (the energy-stable step's: where its relaxation still keeps ``Q = 1``,
        :data:`EXCHANGE_STEP_FRACTION`), ``outflow zone`` (λ_u Δt ≤ 0.5 in the ETD3
        step) and ``backend`` (the interface's own limit).
        """
        bounds = {"advection": self.fluid.max_stable_dt(state.fluid, cfl)}
        if self._exchanges:
            bounds["exchange"] = state.exchange_step_bound
        if self.zone is not None and self._fluid_is_dynamic:
            bounds["outflow zone"] = self.zone.max_stable_dt(relaxed=self._exchanges or self._staged)
        if self.backend is not None:
            # the energy-stable step has no transport bound of its own: the backend's
            # bound is its no-flow one (for the SAV scheme, none)
            velocity = None if self._exchanges else getattr(state.fluid, "u", None)
            bound = self.backend.staged_max_stable_dt if self._staged else self.backend.max_stable_dt
            bounds["backend"] = bound(state.interface, velocity)
        return bounds

    def cfl_limit(self) -> float:
        """Return the largest stable advective CFL number of the composed step.

        That is the smallest of the fluid scheme's (``timestepping.MAX_CFL``) and, in the
        Jacobi step, that of the membrane's own Adams–Bashforth-3 transport (0.2303);
        ``inf`` for the energy-stable step.  The coupled ETDRK4 step advects the membrane
        with the fluid's RK4.
        """
        if self._exchanges:
            return math.inf
        limit = (MAX_CFL.get(getattr(self.fluid, "scheme", "etd3"), MAX_CFL["etd3"]) if self._fluid_is_dynamic
                 else math.inf)
        if self.backend is not None and self.fluid.model is not FluidModel.NONE and not self._staged:
            limit = min(limit, MAX_CFL["etd3"])
        return limit

    def max_stable_dt(self, state: SimState, cfl: float) -> float:
        """Return the smallest of :meth:`step_bounds` that are stability bounds.

        These are all but the energy-stable step's ``exchange``, an accuracy bound, and
        its ``advection``: that step is stable at every Δt.
        """
        bounds = self.step_bounds(state, cfl)
        if self._exchanges:
            bounds = {k: v for k, v in bounds.items() if k not in ("exchange", "advection")}
        return min(bounds.values(), default=math.inf)
