"""The columns of a run's tables: ``diagnostics.csv`` and ``events.csv``.

``docs/run_directory.md`` gives every column's meaning and unit.
"""

from __future__ import annotations

from ..model.energy_terms import ENERGY_COLUMNS

__all__ = ["DIAGNOSTIC_COLUMNS", "EVENT_COLUMNS", "EVENT_KINDS"]

#: Columns of ``diagnostics.csv`` : one row per output step (``docs/run_directory.md``
#: has each column's meaning and unit).  Energies in energy units; ``viscous_dissipation``,
#: ``interface_dissipation``, ``force_power`` and ``ledger_residual`` are rates (energy per
#: unit time); ``ledger_residual`` is the residual of the step that reached the row's level
#: (``eulerian_vesicle.model.ledger``);
#: ``zone_power`` (a rate) and ``zone_energy_change`` are the outflow zone's columns
#: (empty without one).  ``interface_energy`` is the total of the named terms whose
#: columns follow it (:data:`eulerian_vesicle.model.energy_terms.ENERGY_COLUMNS`, declared
#: there once; a term the run does not have is an empty cell).
DIAGNOSTIC_COLUMNS = (
    "step", "t", "dt", "kinetic_energy", "interface_energy", *ENERGY_COLUMNS, "viscous_dissipation",
    "interface_dissipation", "force_power", "upkeep_energy_change", "zone_power", "zone_energy_change",
    "ledger_residual", "area", "volume", "mesh_area", "mesh_volume", "mesh_bending_energy",
    "mesh_gauss_integral", "euler_characteristic", "genus", "components", "thinnest_inside_cells",
    "thinnest_outside_cells", "wall_time",
)
#: Columns of ``events.csv``: one row per event.  ``kind`` is ``topology`` (a change of
#: χ, genus or components between two measurements), ``under-resolved`` (the thinnest
#: feature fell below the backend's resolved width) or ``resolved`` (it is back above);
#: ``thinnest_cells`` and ``resolved_cells`` are the thinnest feature and the resolved
#: width at ``t``, in grid spacings.
EVENT_COLUMNS = ("t", "step", "previous_t", "kind", "chi_before", "genus_before", "components_before",
                 "chi_after", "genus_after", "components_after", "thinnest_cells", "resolved_cells")

#: The values of ``events.csv``'s ``kind``.
EVENT_KINDS = ("topology", "under-resolved", "resolved")
