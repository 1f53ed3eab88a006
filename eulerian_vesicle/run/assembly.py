"""Assembly: a scene's grid, FFT, fluid, backend, outflow zone and coupling.

Pure construction: :func:`assemble` reads nothing but the scene (and, for a
``shape.kind = "file"`` scene, its initial field) and writes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.backend import BackendConfigError, InterfaceBackend, make_backend
from ..model.coupling import Coupling, SimState
from ..model.fluid import FluidModel, FluidSolver, make_fluid
from ..model.initial import initial_distance, velocity_field
from ..model.ledger import EnergyLedger
from ..model.outflow import OutflowZone
from ..numerics.fft import Transform, make_distributed_transform, make_transform
from ..numerics.grid import Grid
from .parallel import world
from .scene import Scene

__all__ = ["Assembly", "assemble"]


@dataclass(frozen=True)
class Assembly:
    """The parts a scene is made of, built once per simulation.

    Attributes
    ----------
    scene : Scene
    grid : Grid
    transform : Transform
        The FFT, shared by the fluid and the backend.
    fluid : FluidSolver
    backend : InterfaceBackend or None
        ``None`` for ``backend.name = "none"`` (a fluid-only scene).
    zone : OutflowZone or None
    coupling : Coupling
        The physics of one step (fluid and interface together).
    initial_velocity : array or None
        The scene's ``[flow]`` at ``t = 0`` for a dynamic fluid (``None`` otherwise).
    """

    scene: Scene
    grid: Grid
    transform: Transform
    fluid: FluidSolver
    backend: InterfaceBackend | None
    zone: OutflowZone | None
    coupling: Coupling
    initial_velocity: np.ndarray | None

    @property
    def fluid_is_dynamic(self) -> bool:
        """The fluid's kinetic energy belongs to the system (Navier–Stokes, Stokes)."""
        return self.fluid.model in (FluidModel.NAVIER_STOKES, FluidModel.STOKES)

    def initial_state(self) -> SimState:
        """Return level 0: the scene's initial flow and shape."""
        fluid_state = self.fluid.initial_state(self.initial_velocity)
        iface = None
        if self.backend is not None:
            shape = self.scene.shape
            d = initial_distance(shape.kind, shape.params, self.grid)
            iface = self.backend.initialize(d, fluid_state.t, velocity=fluid_state.u)
        return self.coupling.initial_state(fluid_state, iface)

    def new_ledger(self) -> EnergyLedger:
        """Return an empty energy ledger for the law this assembly obeys."""
        external = self.fluid.model is FluidModel.PRESCRIBED and self.backend is not None
        return EnergyLedger(self.fluid_is_dynamic, external)


def assemble(scene: Scene) -> Assembly:
    """Build the grid, FFT, fluid, backend, outflow zone and coupling of ``scene``.

    Raises
    ------
    BackendConfigError
        A backend parameter the backend refuses (the message names its table).
    """
    num = scene.numerics
    comm = world()
    if comm is None:
        grid = Grid(scene.grid.shape, scene.grid.lengths)
        kw = {"planner_effort": num.planner} if num.fft == "pyfftw" else {}
        transform = make_transform(grid.shape, backend=num.fft, threads=num.threads, **kw)
    else:  # mpirun: this process holds a slab (docs/parallel.md)
        transform, decomposition = make_distributed_transform(
            scene.grid.shape, comm, threads=num.threads or 1, planner_effort=num.planner)
        grid = Grid(scene.grid.shape, scene.grid.lengths, decomposition)
    model = scene.fluid.model
    flow_u = None
    if model is FluidModel.PRESCRIBED:
        field = velocity_field(scene.flow.kind, scene.flow.params, grid)
        fluid = make_fluid(model, grid, transform, scene.fluid.viscosity, velocity_fn=lambda t: field,
                           steady=True)
    else:
        fluid = make_fluid(model, grid, transform, scene.fluid.viscosity, scheme=scene.time.scheme)
        if model is not FluidModel.NONE:
            flow_u = velocity_field(scene.flow.kind, scene.flow.params, grid)
    backend = None
    if scene.backend.name != "none":
        backend = make_backend(scene.backend.name, grid, transform, scene.membrane, scene.backend.config)
    zone = None
    if scene.outflow is not None:
        z = scene.outflow
        zone = OutflowZone.build(grid, z.axis, z.width, z.velocity_rate, z.interface_rate, flow_u)
    coupling = Coupling(fluid, backend, zone, scheme=scene.time.coupling)
    limit = coupling.cfl_limit()
    if scene.time.cfl is not None and scene.time.cfl > limit:
        raise BackendConfigError(
            f"scene key 'time.cfl' = {scene.time.cfl!r}: must be <= {limit:.4g} here: the fluid's "
            f"{scene.time.scheme} step with the {scene.backend.name} backend's own transport "
            "(Adams-Bashforth 3, stable for CFL <= 0.2303 on the imaginary axis); the coupled ETDRK4 step "
            "advects a backend with stages (the phase field's ETD schemes) by its RK4 (CFL <= 0.9003)")
    return Assembly(scene, grid, transform, fluid, backend, zone, coupling, flow_u)
