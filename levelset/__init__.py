"""Level-set interface backend (paper §5): geometry, averaged Helfrich energy, force.

The geometry of all level sets of ρ and the averaged Helfrich energy with its force on
the fluid.  ρ is positive inside (docs/conventions.md).

The backend (:class:`LevelSetBackend`) transports ρ spectrally and books its upkeep
(reinitialization, :mod:`levelset.reinit`, imported on use).

The names below are imported on first use, so that importing the light
:mod:`levelset.config` (a scene's validation) loads none of the numerics (the
backend's compiled kernels in particular).
"""

from __future__ import annotations

from eulerian_vesicle._lazy import lazy_exports

#: Public name → the submodule that defines it.
_PUBLIC = {
    "LevelSetBackend": ".backend",
    "LevelSetState": ".backend",
    "BendingForce": ".energy",
    "averaged_bending_energy": ".energy",
    "bending_force": ".energy",
    "helfrich_potential": ".energy",
    "LevelSetGeometry": ".geometry",
    "LevelSetParameters": ".geometry",
    "LocalizationWindow": ".geometry",
    "level_set_geometry": ".geometry",
    "surface_laplacian": ".geometry",
    "weighted_surface_laplacian": ".geometry",
}

__all__ = sorted(_PUBLIC)


__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())
