"""Eulerian simulation of lipid vesicles in incompressible flow.

Two interchangeable interface models — the phase field of Du, Liu, Ryham & Wang
(Physica D 238, 2009, §2) and the transported level set with the averaged Helfrich
force (§5 of the same paper) — share one pseudo-spectral Navier–Stokes solver.
"""

from .fft import Transform, make_transform
from .fluid import FluidModel, FluidReport, FluidState, make_fluid
from .grid import Grid

__all__ = [
    "Grid",
    "Transform",
    "make_transform",
    "FluidModel",
    "FluidReport",
    "FluidState",
    "make_fluid",
]

__version__ = "0.1.0"
