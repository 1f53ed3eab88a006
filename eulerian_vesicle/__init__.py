"""Eulerian simulation of lipid vesicles in incompressible flow.

Two interchangeable interface models — the phase field of Du, Liu, Ryham & Wang
(Physica D 238, 2009, §2) and the transported level set with the averaged Helfrich
force (§5 of the same paper) — share one pseudo-spectral Navier–Stokes solver.

The names below are imported on first use (PEP 562), so that importing a light module
(``eulerian_vesicle.numerics.grid``, ``eulerian_vesicle.numerics.spectral``, the scene parser) does not
load numba, scikit-image or trimesh.
"""

from __future__ import annotations

from ._lazy import lazy_exports
from ._version import __version__ as __version__

#: Public name → the module that defines it.
_PUBLIC = {
    "Grid": ".numerics.grid",
    "Transform": ".numerics.fft",
    "make_transform": ".numerics.fft",
    "FluidModel": ".model.fluid",
    "FluidReport": ".model.fluid",
    "FluidState": ".model.fluid",
    "make_fluid": ".model.fluid",
    "load_scene": ".run.scene",
    "Simulation": ".run.simulation",
    "RunResult": ".run.simulation",
    "measure_surface": ".analysis",
    "SceneError": ".errors",
}

__all__ = sorted(_PUBLIC)


__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())
