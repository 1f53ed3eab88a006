"""The names of the fluid models a scene can ask for (a light module: no numerics).

Kept apart from :mod:`eulerian_vesicle.model.fluid` so that parsing a scene does not load
the fluid's compiled kernels.
"""

from __future__ import annotations

import enum

__all__ = ["FluidModel"]


class FluidModel(str, enum.Enum):
    """Which fluid a scene asks for (``eulerian_vesicle.model.fluid`` implements each)."""

    NAVIER_STOKES = "navier-stokes"
    STOKES = "stokes"
    PRESCRIBED = "prescribed"
    NONE = "none"
