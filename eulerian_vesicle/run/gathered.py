"""An output of a parallel run as the root's observers see it: the fields they read, whole.

The observers (:mod:`.observers`) read an output's indicator (the surface ruler, the
PLY files) and its velocity (the VTK files) as global arrays on one process.  In a
run under MPI each process holds a slab; :func:`gathered_output` assembles on the root
what the due observers read (:attr:`~.observers.Observer.reads`) and returns an
:class:`~.observers.Output` whose backend answers with those global arrays and whose
grid is the serial grid; every other process gets ``None`` and goes on stepping.  The
interface state and the record stay the process's own: the observers ask the backend
only for scalars of them besides the indicator.

Cost on the root: one global array per gathered field (an ``N³`` indicator, and
``3 N³`` for the velocity when the VTK files are due), received slab by slab.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..numerics.grid import Grid
from .collective import gather_field
from .observers import Output

__all__ = ["gathered_output"]


class _GatheredBackend:
    """The run's backend with its indicator replaced by the gathered global one."""

    def __init__(self, backend, indicator: np.ndarray) -> None:
        self._backend = backend
        self._indicator = indicator

    def indicator(self, state) -> np.ndarray:
        """Return the gathered indicator (the level's; ``state`` is this process's slab)."""
        return self._indicator

    def __getattr__(self, name):
        return getattr(self._backend, name)


class _GatheredAssembly:
    """The run's assembly with the serial grid and the gathered backend."""

    def __init__(self, assembly, grid: Grid, backend) -> None:
        self._assembly = assembly
        self.grid = grid
        self.backend = backend

    def __getattr__(self, name):
        return getattr(self._assembly, name)


def gathered_output(out: Output, due) -> Output | None:
    """Gather what the ``due`` observers read of ``out`` to the root; return the root's output.

    Collective: every process calls it at the same output with the same observers.
    """
    a = out.assembly
    grid = a.grid
    reads = set().union(*(ob.reads for ob in due))
    indicator = velocity = None
    if a.backend is not None and "indicator" in reads:
        indicator = gather_field(np.ascontiguousarray(a.backend.indicator(out.state.interface)), grid)
    if out.state.fluid.u is not None and "velocity" in reads:
        velocity = gather_field(np.ascontiguousarray(out.state.fluid.u), grid)
    if not grid.decomposition.is_root:
        return None
    serial = Grid(grid.shape, grid.lengths)
    backend = None if a.backend is None else _GatheredBackend(a.backend, indicator)
    state = out.state
    if velocity is not None:
        state = replace(state, fluid=replace(state.fluid, u=velocity))
    return Output(out.index, state, out.record, out.ledger_row, out.wall_time,
                  _GatheredAssembly(a, serial, backend), out.tracker)
