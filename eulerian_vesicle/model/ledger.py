"""The energy ledger: named energy terms, dissipation rates and the residual of the energy law, step by step.

The law being checked depends on what the scene models:

* a dynamic fluid (Navier–Stokes or Stokes) exchanges energy with the interface, and
  ``d/dt (Ekin + E_Γ) = −ν∫|∇u|² − D_Γ`` (paper (2.18) for the phase field with
  ``D_Γ = γ∫ξ²``, (5.4) for the level set with ``D_Γ = 0``);
* a prescribed flow does work on the interface: ``dE_Γ/dt = −D_Γ − ∫ f·u``;
* no flow: ``dE_Γ/dt = −D_Γ`` (a pure gradient flow).

Discretely, over the step ``n → n+1`` of length ``Δt``,

``r_n = (E^{n+1} − E^n − U_n)/Δt + ½(D^n + D^{n+1}) [+ ½(P^n + P^{n+1})]``

with ``U_n`` the energy that upkeep changed in that step (its own column) and ``P`` the
power of a prescribed flow.  An outflow zone (:mod:`.outflow`) adds its power ``P_z``
(``− ½(P_z^n + P_z^{n+1})``) and the energy ``Z_n`` its absorption changed (subtracted
with ``U_n``), each in a column of its own.  The trapezoidal average makes
``r_n = O(Δt^p)`` for a scheme of order ``p``: ``O(Δt²)`` with the phase field's ETD2 or
the level set, ``O(Δt)`` with the phase field's first-order SAV step (whose energy
includes the ``sav_auxiliary`` term, so that the ledger checks the energy it decreases).
The first step of a coupled run is ``O(Δt)`` too: the fluid's ETD2RK start holds the
force at its level-0 value.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Mapping

import numpy as np

from ..storage import array_to_names, names_to_array
from .coupling import LevelRecord

__all__ = ["LedgerRow", "EnergyLedger"]


@dataclass(frozen=True)
class LedgerRow:
    """The ledger at level ``n+1`` with the residual of the step that reached it."""

    step: int
    t: float
    dt: float
    kinetic_energy: float
    interface_energy: float
    total_energy: float
    viscous_dissipation: float
    interface_dissipation: float
    force_power: float
    upkeep_energy_change: float
    ledger_residual: float
    zone_power: float = 0.0
    zone_energy_change: float = 0.0


class EnergyLedger:
    """Accumulates :class:`LevelRecord` s and reports the residual of each step.

    Parameters
    ----------
    fluid_is_dynamic : bool
        The fluid's kinetic energy belongs to the system (Navier–Stokes, Stokes).
    flow_is_external : bool
        A prescribed flow does work ``∫ f·u`` on the interface.

    Notes
    -----
    Its state (the last level, the counters) is public through :attr:`last`,
    :attr:`last_step` and :meth:`to_arrays` / :meth:`from_arrays`, the checkpoint's
    protocol (:mod:`eulerian_vesicle.run.checkpoint`).
    """

    def __init__(self, fluid_is_dynamic: bool, flow_is_external: bool) -> None:
        self.fluid_is_dynamic = bool(fluid_is_dynamic)
        self.flow_is_external = bool(flow_is_external)
        self._last: LevelRecord | None = None
        self.max_abs_residual = 0.0
        self.steps = 0

    @property
    def last(self) -> LevelRecord | None:
        """The last level added (``None`` before the first)."""
        return self._last

    @property
    def last_step(self) -> int | None:
        """Step number of the last level added (``None`` before the first).

        The ledger has booked every level up to it.
        """
        return None if self._last is None else self._last.step

    def total_energy(self, rec: LevelRecord) -> float:
        """Return the energy the law conserves at ``rec``'s level.

        The interface energy, plus the kinetic energy when the fluid is dynamic.
        """
        e = rec.interface_energy_total
        return e + rec.kinetic_energy if self.fluid_is_dynamic else e

    def dissipation(self, rec: LevelRecord) -> float:
        """Return the rate at which the energy of ``rec``'s level decreases (energy per time).

        ``D_Γ``, plus ``ν∫|∇u|²`` for a dynamic fluid and ``∫ f·u`` for a prescribed
        flow, minus the outflow zone's power.
        """
        d = rec.interface_dissipation
        if self.fluid_is_dynamic:
            d += rec.viscous_dissipation
        if self.flow_is_external:
            d += rec.force_power
        return d - rec.zone_power

    def add(self, rec: LevelRecord) -> LedgerRow | None:
        """Add the next level and return the row of the step that reached it.

        Returns ``None`` for the first level.
        """
        prev, self._last = self._last, rec
        if prev is None:
            return None
        dt = rec.t - prev.t
        e0, e1 = self.total_energy(prev), self.total_energy(rec)
        if prev.step_rates is not None:  # the step's own quadrature (its stages)
            viscous, interface, force, zone = prev.step_rates
            mean = replace(prev, viscous_dissipation=viscous, interface_dissipation=interface,
                           force_power=force, zone_power=zone)
            sources = self.dissipation(mean)
        else:  # the trapezoid of the two levels
            sources = 0.5 * (self.dissipation(prev) + self.dissipation(rec))
        residual = (e1 - e0 - rec.upkeep_energy_change - rec.zone_energy_change) / dt + sources
        self.max_abs_residual = max(self.max_abs_residual, abs(residual))
        self.steps += 1
        return LedgerRow(
            step=rec.step,
            t=rec.t,
            dt=dt,
            kinetic_energy=rec.kinetic_energy,
            interface_energy=rec.interface_energy_total,
            total_energy=e1,
            viscous_dissipation=rec.viscous_dissipation,
            interface_dissipation=rec.interface_dissipation,
            force_power=rec.force_power,
            upkeep_energy_change=rec.upkeep_energy_change,
            ledger_residual=residual,
            zone_power=rec.zone_power,
            zone_energy_change=rec.zone_energy_change,
        )

    def amend_last(self, rec: LevelRecord) -> None:
        """Take the step's own quadrature from ``rec``, the level booked last seen again.

        A finished run's last level is booked without a step from it; extended
        (``--resume --t-end``), the run steps from that level and its record then
        carries the stages' quadrature of that step (``step_rates``), which the next
        row must use, as the uninterrupted run does.
        """
        if self._last is not None and rec.step == self._last.step and rec.step_rates is not None:
            self._last = replace(self._last, step_rates=rec.step_rates)

    # -- state, for checkpoints --------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Return the ledger's whole state as named arrays (scalars as 0-d arrays).

        Holds the law (``fluid_is_dynamic``, ``flow_is_external``), the counters and
        the last level's record, its energy terms by name and in order; inverse of
        :meth:`from_arrays`.
        """
        out = {
            "fluid_is_dynamic": np.array(self.fluid_is_dynamic),
            "flow_is_external": np.array(self.flow_is_external),
            "max_abs_residual": np.array(self.max_abs_residual),
            "steps": np.array(self.steps),
        }
        last = self._last
        if last is not None:
            for f in fields(LevelRecord):
                if f.name == "step_rates":  # a tuple of 4, or none (an empty array)
                    out["last.step_rates"] = np.array(
                        last.step_rates if last.step_rates is not None else [], float
                    )
                elif f.name != "interface_energy":
                    out[f"last.{f.name}"] = np.array(getattr(last, f.name))
            out["last.interface_energy.names"] = names_to_array(last.interface_energy)
            out["last.interface_energy.values"] = np.array(list(last.interface_energy.values()), dtype=float)
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> "EnergyLedger":
        """Build a ledger in the state that :meth:`to_arrays` saved."""
        ledger = cls(bool(arrays["fluid_is_dynamic"]), bool(arrays["flow_is_external"]))
        ledger.max_abs_residual = float(arrays["max_abs_residual"])
        ledger.steps = int(arrays["steps"])
        if "last.step" in arrays:
            names = array_to_names(arrays["last.interface_energy.names"])
            values = [float(v) for v in np.atleast_1d(arrays["last.interface_energy.values"])]
            kw = {}
            for f in fields(LevelRecord):
                if f.name == "interface_energy":
                    kw[f.name] = dict(zip(names, values))
                elif f.name == "step_rates":
                    rates = np.atleast_1d(arrays.get("last.step_rates", np.zeros(0)))
                    kw[f.name] = tuple(float(v) for v in rates) if rates.size else None
                else:
                    kw[f.name] = np.asarray(arrays[f"last.{f.name}"]).item()
            kw["step"] = int(kw["step"])
            ledger._last = LevelRecord(**kw)
        return ledger
