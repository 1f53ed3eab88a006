"""Level-set interface backend (paper §5): geometry, averaged Helfrich energy, force.

The geometry of all level sets of ρ and the averaged Helfrich energy with its force on
the fluid.  ρ is positive inside (docs/conventions.md).

The backend (:class:`LevelSetBackend`) transports ρ spectrally and books its upkeep
(reinitialization, :mod:`levelset.reinit`, imported on use).
"""

from .backend import LevelSetBackend, LevelSetState
from .energy import BendingForce, averaged_bending_energy, bending_force, helfrich_potential
from .geometry import (
    LevelSetGeometry,
    LevelSetParameters,
    LocalizationWindow,
    level_set_geometry,
    surface_laplacian,
    weighted_surface_laplacian,
)

__all__ = [
    "LevelSetBackend",
    "LevelSetState",
    "LevelSetParameters",
    "LocalizationWindow",
    "LevelSetGeometry",
    "level_set_geometry",
    "surface_laplacian",
    "weighted_surface_laplacian",
    "BendingForce",
    "averaged_bending_energy",
    "bending_force",
    "helfrich_potential",
]
