"""Time one full :func:`~eulerian_vesicle.geometry.measure_surface` at N = 64 and 128.

Usage::

    PYTHONPATH=. python benchmarks/bench_geometry.py [--repeats 5] [--sizes 64 128]

Prints, per shape (a sphere and the Clifford torus, as signed distances on
``[−π, π)³``) and per ``N``, the median wall time of ``--repeats`` calls, the number of
faces, and the relative errors of area and ``∫½H²`` (so a speed-up that costs
accuracy shows).  The first call per size is a warm-up (imports, allocations) and is
not timed.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from eulerian_vesicle import shapes
from eulerian_vesicle.geometry import measure_surface
from eulerian_vesicle.grid import Grid

CLIFFORD_MINOR = 1.1

CASES = {
    "sphere": (lambda g: shapes.sphere(*g.coords, 1.5), shapes.sphere_reference(1.5)),
    "clifford_torus": (
        lambda g: shapes.torus(*g.coords, math.sqrt(2) * CLIFFORD_MINOR, CLIFFORD_MINOR),
        shapes.torus_reference(math.sqrt(2) * CLIFFORD_MINOR, CLIFFORD_MINOR),
    ),
}


def bench(n: int, name: str, repeats: int) -> dict:
    """Median time of ``repeats`` measurements of one shape at ``N = n``."""
    grid = Grid.cube(n)
    build, ref = CASES[name]
    field = np.broadcast_to(build(grid), grid.shape)
    measure_surface(field, grid.spacing, grid.origin)  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        m = measure_surface(field, grid.spacing, grid.origin)
        times.append(time.perf_counter() - start)
    return dict(
        name=name,
        n=n,
        median=statistics.median(times),
        best=min(times),
        faces=len(m.mesh.faces),
        area_error=m.area / ref.area - 1,
        energy_error=m.bending_energy / ref.bending_energy - 1,
    )


def main(argv=None) -> None:
    """Run the benchmark and print one line per case."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    args = parser.parse_args(argv)
    header = ("shape", "N", "median s", "best s", "faces", "area err", "E err")
    print("{:15s} {:>4s} {:>9s} {:>7s} {:>7s} {:>10s} {:>10s}".format(*header))
    for n in args.sizes:
        for name in CASES:
            r = bench(n, name, args.repeats)
            print(
                f"{r['name']:15s} {r['n']:4d} {r['median']:9.3f} {r['best']:7.3f} {r['faces']:7d} "
                f"{r['area_error']:+10.2e} {r['energy_error']:+10.2e}",
                flush=True,
            )


if __name__ == "__main__":
    main()
