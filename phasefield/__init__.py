"""Phase-field membrane backend (Du, Liu, Ryham & Wang 2009, §2).

``φ ≈ +1`` inside the vesicle, ``−1`` outside; the membrane is the transition layer of
width ``ε``.  :mod:`phasefield.functional` holds the energies ``G_ε``, ``S_ε``, ``V``
and their first variations.
"""

from .functional import (
    AREA_NORMALIZATION,
    BENDING_NORMALIZATION,
    FunctionalTerms,
    PhaseFieldParameters,
    area_functional,
    area_variation,
    bending_energy,
    bending_energy_and_variation,
    bending_variation,
    chemical_potential,
    curvature_field,
    enclosed_volume,
    functional_terms,
    volume_functional,
    volume_variation,
)

__all__ = [
    "AREA_NORMALIZATION",
    "BENDING_NORMALIZATION",
    "FunctionalTerms",
    "PhaseFieldParameters",
    "area_functional",
    "area_variation",
    "bending_energy",
    "bending_energy_and_variation",
    "bending_variation",
    "chemical_potential",
    "curvature_field",
    "enclosed_volume",
    "functional_terms",
    "volume_functional",
    "volume_variation",
]
