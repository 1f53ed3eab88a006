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

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from . import spectral
from .backend import InterfaceBackend
from .fluid import FluidModel, FluidReport, FluidSolver, FluidState
from .outflow import OutflowZone

__all__ = ["SimState", "LevelRecord", "Coupling"]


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

    @property
    def interface_energy_total(self) -> float:
        return float(sum(self.interface_energy.values()))


class Coupling:
    """Composes a fluid model and (optionally) an interface backend."""

    def __init__(self, fluid: FluidSolver, backend: InterfaceBackend | None, zone: OutflowZone | None = None) -> None:
        self.fluid = fluid
        self.backend = backend
        self.zone = zone
        self._fluid_is_dynamic = fluid.model in (FluidModel.NAVIER_STOKES, FluidModel.STOKES)

    # -- the stages ------------------------------------------------------------
    def _interface_force(self, state: SimState) -> np.ndarray | None:
        if self.backend is None or self.fluid.model is FluidModel.NONE:
            return None
        return self.backend.force(state.interface)

    def _applied_force(self, state: SimState, membrane: np.ndarray | None) -> np.ndarray | None:
        """What the fluid receives: the membrane force, masked and joined by the zone's."""
        if self.zone is None or not self._fluid_is_dynamic:
            return membrane
        return self.zone.applied_force(membrane, state.fluid.u)

    def _zone_power(self, state: SimState, membrane: np.ndarray | None, report: FluidReport) -> float:
        """``∫ (f_applied − f_membrane)·u`` (0 without a zone)."""
        if self.zone is None or not self._fluid_is_dynamic:
            return 0.0
        mem = 0.0 if membrane is None else spectral.dot(membrane, state.fluid.u) * self.fluid.grid.cell_volume
        return report.force_power - mem

    def _advance_fluid(self, state: SimState, force: np.ndarray | None, dt: float) -> tuple[FluidState, FluidReport]:
        return self.fluid.step(state.fluid, force, dt)

    def _advance_interface(self, state: SimState, velocity: np.ndarray | None, dt: float) -> tuple[Any, float]:
        """The new interface level and the energy the zone's absorption changed."""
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
            energy, diss, upkeep, area, volume = dict(b.energy(s)), b.dissipation(s), b.upkeep_energy_change(s), m.area, m.volume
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
        return SimState(step=0, t=fluid_state.t, fluid=fluid_state, interface=interface_state)

    def step(self, state: SimState, dt: float, t_new: float | None = None) -> tuple[SimState, LevelRecord]:
        """Advance by ``dt``; returns the new state and the record of the old level.

        ``t_new`` (default ``t + dt``) lets the driver compute times as ``t0 + nΔt``
        rather than by repeated addition.
        """
        membrane = self._interface_force(state)
        velocity = getattr(state.fluid, "u", None)
        fluid_new, report = self._advance_fluid(state, self._applied_force(state, membrane), dt)
        interface_new, absorbed = self._advance_interface(state, velocity, dt)
        record = self._record(state, report, self._zone_power(state, membrane, report))
        t = state.t + dt if t_new is None else t_new
        new = SimState(step=state.step + 1, t=t, fluid=fluid_new, interface=interface_new, zone_energy_change=absorbed)
        return new, record

    def record(self, state: SimState) -> LevelRecord:
        """The record of ``state``'s level without stepping (for the last level)."""
        membrane = self._interface_force(state)
        report = self.fluid.report(state.fluid, self._applied_force(state, membrane))
        return self._record(state, report, self._zone_power(state, membrane, report))

    def step_bounds(self, state: SimState, cfl: float) -> dict[str, float]:
        """Each step bound by name: ``advection`` (the fluid's, at CFL number ``cfl``),
        ``outflow zone`` (λ_u Δt ≤ 0.5) and ``backend`` (the interface's own limit)."""
        bounds = {"advection": self.fluid.max_stable_dt(state.fluid, cfl)}
        if self.zone is not None and self._fluid_is_dynamic:
            bounds["outflow zone"] = self.zone.max_stable_dt()
        if self.backend is not None:
            bounds["backend"] = self.backend.max_stable_dt(state.interface, getattr(state.fluid, "u", None))
        return bounds

    def max_stable_dt(self, state: SimState, cfl: float) -> float:
        """The smallest of :meth:`step_bounds`."""
        return min(self.step_bounds(state, cfl).values())
