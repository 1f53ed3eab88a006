"""Phase-field membrane backend (Du, Liu, Ryham & Wang 2009, §2).

``φ ≈ +1`` inside the vesicle, ``−1`` outside; the membrane is the transition layer of
width ``ε``.  :mod:`phasefield.functional` holds the energies ``G_ε``, ``S_ε``, ``V``
and their first variations.

The names below are imported on first use, so that importing the light
:mod:`phasefield.config` (a scene's validation) loads none of the numerics.
"""

from __future__ import annotations

from eulerian_vesicle._lazy import lazy_exports

#: Public name → the submodule that defines it.
_PUBLIC = {
    "AREA_NORMALIZATION": ".functional",
    "BENDING_NORMALIZATION": ".functional",
    "FunctionalTerms": ".functional",
    "PhaseFieldParameters": ".functional",
    "area_functional": ".functional",
    "area_variation": ".functional",
    "bending_energy": ".functional",
    "bending_energy_and_variation": ".functional",
    "bending_variation": ".functional",
    "chemical_potential": ".functional",
    "curvature_field": ".functional",
    "enclosed_volume": ".functional",
    "functional_terms": ".functional",
    "volume_functional": ".functional",
    "volume_variation": ".functional",
}

__all__ = sorted(_PUBLIC)


__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())
