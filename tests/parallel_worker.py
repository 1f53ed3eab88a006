"""Checks run by ``tests/test_parallel.py`` under ``mpiexec -n P`` (not collected by pytest).

``python tests/parallel_worker.py CHECK OUT.json`` runs one check on every process
and writes, from rank 0, the largest deviation it measured (JSON).

* ``transform``: the slab transform against ``numpy.fft.rfftn``/``irfftn`` of the same
  global field (a random field on an uneven 12×10×8 grid, and 24³).
* ``reductions``: ``spectral.integral``, ``inner``, ``spectral_inner`` and
  ``spectral_integral`` of slabs against numpy on the global arrays.
* ``fail-alone DIR``: a run in which rank 1 alone raises at its third step (the
  command line must end the whole job).
* ``distance``: the reinitialization's signed distance of a slab (with its halo)
  against the serial one on the whole grid, with halos that cover the ring and ones
  that do not.
"""

from __future__ import annotations

import json
import sys

import numpy as np
from mpi4py import MPI

from eulerian_vesicle.numerics import spectral
from eulerian_vesicle.numerics.fft import DistributedTransform
from eulerian_vesicle.numerics.grid import Grid


def _grids(shape):
    transform = DistributedTransform(shape, MPI.COMM_WORLD, planner_effort="FFTW_ESTIMATE")
    lengths = tuple(2 * np.pi * (1 + 0.1 * a) for a in range(len(shape)))
    return transform, Grid(shape, lengths, transform.decomposition), Grid(shape, lengths)


def check_transform() -> dict:
    worst = {}
    for shape in [(12, 10, 8), (24, 24, 24)]:
        transform, grid, _ = _grids(shape)
        d = grid.decomposition
        a = np.random.default_rng(7).standard_normal(shape)  # the same global field on every process
        real, spec = d.real_slices(shape), d.spectral_slices(grid.spectral_shape)
        a_hat = transform.forward(np.ascontiguousarray(a[real]))
        ref = np.fft.rfftn(a)
        worst[f"forward {shape}"] = float(np.abs(a_hat - ref[spec]).max() / np.abs(ref).max())
        back = transform.backward(a_hat)
        worst[f"backward {shape}"] = float(np.abs(back - a[real]).max())
        vec = transform.backward(np.stack([a_hat, 2 * a_hat]))
        worst[f"vector {shape}"] = float(np.abs(vec[1] - 2 * a[real]).max())
    return worst


def check_reductions() -> dict:
    shape = (16, 12, 10)
    transform, grid, serial = _grids(shape)
    d = grid.decomposition
    rng = np.random.default_rng(3)
    f, g = rng.standard_normal(shape), rng.standard_normal(shape)
    real = d.real_slices(shape)
    fl, gl = np.ascontiguousarray(f[real]), np.ascontiguousarray(g[real])
    f_hat, g_hat = transform.forward(fl), transform.forward(gl)
    dv = serial.cell_volume
    return {
        "integral": abs(spectral.integral(grid, fl) - f.sum() * dv) / (np.abs(f).sum() * dv),
        "inner": abs(spectral.inner(grid, fl, gl) - (f * g).sum() * dv) / (np.abs(f * g).sum() * dv),
        "spectral_inner": abs(spectral.spectral_inner(grid, f_hat, g_hat) - (f * g).sum() * dv)
        / (np.abs(f * g).sum() * dv),
        "spectral_integral": abs(spectral.spectral_integral(grid, f_hat) - f.sum() * dv)
        / (np.abs(f).sum() * dv),
    }


def check_distance() -> dict:
    from levelset import reinit

    worst = {}
    for n, widths in [(24, 3.0), (64, 3.0)]:
        transform = DistributedTransform((n, n, n), MPI.COMM_WORLD, planner_effort="FFTW_ESTIMATE")
        grid = Grid((n,) * 3, (2 * np.pi,) * 3, transform.decomposition)
        serial = Grid((n,) * 3, (2 * np.pi,) * 3)

        def field(g):
            x, y, z = g.coords
            return (1.0 - np.sqrt((x / 2.0) ** 2 + (y / 1.3) ** 2 + (z / 0.9) ** 2)
                    + 0.05 * np.sin(3 * x) * np.cos(2 * y))

        lam = widths * serial.spacing[0]
        cut = grid.decomposition.real_slices(grid.shape)
        mine = reinit.signed_distance(grid, field(grid), reinit.REFINE_WIDTHS * lam, reinit.CAP_WIDTHS * lam)
        whole = reinit.signed_distance(serial, field(serial), reinit.REFINE_WIDTHS * lam,
                                       reinit.CAP_WIDTHS * lam)[cut]
        worst[f"distance {n}"] = MPI.COMM_WORLD.allreduce(float(np.abs(mine - whole).max()), op=MPI.MAX)
    return worst


def fail_alone(out_dir: str) -> int:
    """Run a scene with rank 1 failing at its third step (a bug of one process): the job must end."""
    from eulerian_vesicle.model.coupling import Coupling
    from eulerian_vesicle.run import cli

    cli.PARALLEL_END_TIMEOUT = 2.0
    step = Coupling.step

    def failing(self, state, dt, t_new=None):
        if MPI.COMM_WORLD.Get_rank() == 1 and state.step == 2:
            raise RuntimeError("a failure of rank 1 alone")
        return step(self, state, dt, t_new)

    Coupling.step = failing
    return cli.main(["run", "taylor_green", "--set", "grid.n=16", "--set", "time.t_end=0.2",
                     "--out", out_dir, "--quiet"])


CHECKS = {"transform": check_transform, "reductions": check_reductions, "distance": check_distance}


if __name__ == "__main__":
    if sys.argv[1] == "fail-alone":
        sys.exit(fail_alone(sys.argv[2]))
    result = CHECKS[sys.argv[1]]()
    comm = MPI.COMM_WORLD
    result = {k: comm.allreduce(float(v), op=MPI.MAX) for k, v in result.items()}
    if comm.Get_rank() == 0:
        with open(sys.argv[2], "w") as fh:
            json.dump(result, fh)

