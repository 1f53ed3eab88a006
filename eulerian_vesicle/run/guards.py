"""Blow-up guards: every booked level is finite and below a runaway bound.

A level whose energies, dissipation rates or (with an interface) area and volume are
not finite, or whose total energy exceeds ``numerics.runaway_factor`` times the first
level's, stops the run with a :class:`BlowUp` that names the step, the quantity and
a likely cause (the hint: the backend's own resolution hint, its step bound, the
advective CFL number of the step).  An adaptive step below ``time.dt_min`` stops it
with a :class:`StepCollapse` (raised by the clock, before the step is taken).
"""

from __future__ import annotations

import math

import numpy as np

from ..model.backend import InterfaceBackend
from ..model.coupling import LevelRecord, SimState
from ..model.ledger import EnergyLedger
from ..numerics.grid import Grid
from ..numerics.timestepping import advective_rate

__all__ = ["BlowUp", "StepCollapse", "Guards"]


class BlowUp(RuntimeError):
    """A run went unstable: names the step, the quantity and a likely cause."""

    def __init__(self, step: int, t: float, quantity: str, value: float, hint: str):
        self.step, self.t, self.quantity, self.value, self.hint = step, t, quantity, value, hint
        super().__init__(f"blow-up at step {step} (t = {t:.6g}): {quantity} = {value!r}. "
                         f"Likely cause: {hint}")


class StepCollapse(BlowUp):
    """The adaptive step fell below ``time.dt_min``.

    The run stops (its state is still good and is checkpointed) and names the bound
    that set the step.
    """

    def __init__(self, step: int, t: float, dt: float, dt_min: float, bounds: dict[str, float]):
        limiting = min(bounds, key=bounds.get) if bounds else "time.dt_max"
        listed = ", ".join(f"{k} {v:.3g}" for k, v in bounds.items())
        super().__init__(step, t, "time_step", dt,
                         f"the {limiting} bound set Δt = {dt:.3g} < time.dt_min = {dt_min:.3g} "
                         f"(bounds: {listed})")
        self.limiting, self.bounds = limiting, dict(bounds)
        self.args = (f"step collapse at step {step} (t = {t:.6g}): {self.hint}. The state is checkpointed; "
                     "resume with a smaller time.dt_min to go on",)


class Guards:
    """The blow-up checks of a run.

    Parameters
    ----------
    grid : Grid
    backend : InterfaceBackend or None
    runaway_factor : float
        ``numerics.runaway_factor``: the total energy may not exceed this many times
        the first level's.
    """

    def __init__(self, grid: Grid, backend: InterfaceBackend | None, runaway_factor: float) -> None:
        self.grid = grid
        self.backend = backend
        self.runaway_factor = float(runaway_factor)

    def guarded_energy(self, rec: LevelRecord, ledger: EnergyLedger) -> float:
        """Return the energy the runaway check watches: the ledger's total, or ``Ekin`` without interface."""
        return ledger.total_energy(rec) if self.backend is not None else rec.kinetic_energy

    def hint(self, state: SimState, dt: float) -> str:
        """Return the likely causes of a blow-up at ``state`` after a step ``dt``."""
        parts = []
        u = state.fluid.u
        if self.backend is not None:
            said = self.backend.resolution_hint(state.interface)
            if said:
                parts.append(said)
            bound = self.backend.max_stable_dt(state.interface, u)
            if math.isfinite(bound):
                parts.append(f"the backend's step bound was {bound:.3g}")
        if u is not None:
            rate = advective_rate(u, self.grid.spacing, decomposition=self.grid.decomposition)
            if rate > 0:
                umax = self.grid.decomposition.max(max(float(np.max(np.abs(c))) for c in u))
                parts.append(f"the advective CFL number was {rate * dt:.3g} (max|u| = {umax:.3g})")
        if not parts:
            parts.append("Δt too large for the scheme")
        return "; ".join(parts)

    def check(self, rec: LevelRecord, state: SimState, dt: float, energy_scale: float,
              ledger: EnergyLedger) -> None:
        """Raise :class:`BlowUp` if ``rec`` (the level of ``state``) is not sound.

        ``dt`` is the step just taken from it (for the hint), ``energy_scale`` the
        first level's guarded energy.
        """
        values = {
            "kinetic_energy": rec.kinetic_energy,
            "viscous_dissipation": rec.viscous_dissipation,
            "interface_dissipation": rec.interface_dissipation,
            **({"area": rec.area, "volume": rec.volume} if self.backend is not None else {}),
            **{f"interface_energy.{k}": v for k, v in rec.interface_energy.items()},
        }
        for name, v in values.items():
            if not math.isfinite(v):
                raise BlowUp(rec.step, rec.t, name, v, self.hint(state, dt))
        total = self.guarded_energy(rec, ledger)
        limit = self.runaway_factor * max(energy_scale, 1e-300)
        if total > limit:
            raise BlowUp(rec.step, rec.t, "total energy", total,
                         f"runaway: above {self.runaway_factor:g} x the initial energy; "
                         + self.hint(state, dt))
