"""Time one full :func:`~eulerian_vesicle.analysis.measure_surface`, stage by stage.

Usage::

    PYTHONPATH=. python benchmarks/bench_geometry.py [--repeats 7] [--sizes 64 128] [--threads 2]
        [--baseline DIR]

Cases (all on ``[−π, π)³``):

* ``sphere`` — signed distance of a sphere of radius 1.5;
* ``clifford_torus`` — signed distance of the Clifford torus ``R = √2 r``, ``r = 1.1``;
* ``paper_disc`` — the paper's scene: the oblate disc of ``disc_in_jet_outflow``
  (semi-axes 2.453, 2.453, 0.809, aspect 0.33, rim radius ``c²/a = 0.27``) as the phase
  field ``tanh(d/(√2 ε))``, ``ε = 2.5 h``, measured with ``profile="tanh"`` exactly as the
  run loop measures the phase-field backend.

For each case and ``N`` the script prints the median wall time of ``--repeats`` calls
and the median time of each stage (:data:`~eulerian_vesicle.analysis.measure.STAGES`:
field transform, marching cubes, mesh combinatorics, cell polynomials, vertex
projection, curved-triangle quadrature, sums), the number of faces, and the relative
errors of area, volume and ``∫½H²`` against the exact values (so that a speed-up that
costs accuracy shows).  The first call per case and size is a warm-up and is not timed;
the very first call of the process is reported separately (``cold``: it loads the
compiled kernels from numba's on-disk cache, or compiles them on a first run).  The
machine's load average is printed before and after: on a shared machine compare ratios
measured in one run, not absolute seconds.

``--baseline DIR`` times another version of the ruler in the same run: ``DIR`` holds a
copy of an ``eulerian_vesicle/analysis`` package (for example the previous commit's,
``git archive <commit> eulerian_vesicle/analysis | tar -x -C /tmp/old``, then
``--baseline /tmp/old/eulerian_vesicle/analysis``).  It is imported as a sibling
subpackage of ``eulerian_vesicle`` and called alternately with the current one, and the
script prints its median and the median of the per-call time ratios.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time

import numpy as np

from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics.grid import Grid

CLIFFORD_MINOR = 1.1
#: The paper scene's initial disc (``eulerian_vesicle/scenes/disc_in_jet_outflow.toml``).
DISC_AXES = (2.453, 0.809)
#: Interface width of the phase field, in grid spacings (the scene's ε = 2.5 h).
EPS_CELLS = 2.5


def _disc_field(grid):
    d = np.broadcast_to(shapes.spheroid(*grid.coords, *DISC_AXES), grid.shape)
    return shapes.tanh_profile(d, EPS_CELLS * grid.spacing[0])


#: name → (field on a grid, exact reference, profile)
CASES = {
    "sphere": (lambda g: shapes.sphere(*g.coords, 1.5), shapes.sphere_reference(1.5), "identity"),
    "clifford_torus": (
        lambda g: shapes.torus(*g.coords, math.sqrt(2) * CLIFFORD_MINOR, CLIFFORD_MINOR),
        shapes.torus_reference(math.sqrt(2) * CLIFFORD_MINOR, CLIFFORD_MINOR),
        "identity",
    ),
    "paper_disc": (_disc_field, shapes.spheroid_reference(*DISC_AXES), "tanh"),
}


def load_baseline(path):
    """Import the ruler package in directory ``path`` as ``eulerian_vesicle._baseline_geometry``."""
    import importlib.util
    import sys
    from pathlib import Path

    init = Path(path) / "__init__.py"
    # a ruler from before the core was layered imports its file writer as ``..outputs``
    import eulerian_vesicle.storage

    sys.modules.setdefault("eulerian_vesicle.outputs", eulerian_vesicle.storage)
    spec = importlib.util.spec_from_file_location(
        "eulerian_vesicle._baseline_geometry", init, submodule_search_locations=[str(Path(path))]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module.measure_surface


def bench(n: int, name: str, repeats: int, baseline=None) -> dict:
    """Median total and per-stage times of ``repeats`` measurements of one case at ``N = n``.

    With ``baseline`` (another ``measure_surface``), each timed call of the current
    ruler follows one of the baseline, and the baseline's median and the median of the
    per-pair ratios are returned too.
    """
    import warnings

    from eulerian_vesicle.analysis import measure_surface
    from eulerian_vesicle.analysis.measure import STAGES

    grid = Grid.cube(n)
    build, ref, profile = CASES[name]
    field = np.ascontiguousarray(np.broadcast_to(build(grid), grid.shape))
    start = time.perf_counter()
    measure_surface(field, grid.spacing, grid.origin, profile=profile)  # warm-up
    first = time.perf_counter() - start
    if baseline is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            baseline(field, grid.spacing, grid.origin, profile=profile)
    totals, base, stages = [], [], {s: [] for s in STAGES}
    for _ in range(repeats):
        if baseline is not None:
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                baseline(field, grid.spacing, grid.origin, profile=profile)
            base.append(time.perf_counter() - start)
        timings: dict = {}
        start = time.perf_counter()
        m = measure_surface(field, grid.spacing, grid.origin, profile=profile, timings=timings)
        totals.append(time.perf_counter() - start)
        for s in STAGES:
            stages[s].append(timings.get(s, 0.0))
    extra = {}
    if base:
        extra = dict(
            baseline=statistics.median(base),
            ratio=statistics.median(b / t for b, t in zip(base, totals)),
        )
    return dict(
        **extra,
        name=name,
        n=n,
        first=first,
        median=statistics.median(totals),
        best=min(totals),
        stages={s: statistics.median(v) for s, v in stages.items()},
        faces=len(m.mesh.faces),
        area_error=m.area / ref.area - 1,
        volume_error=m.volume / ref.volume - 1,
        energy_error=m.bending_energy / ref.bending_energy - 1,
    )


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical CPUs, Python {platform.python_version()}"


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def main(argv=None) -> None:
    """Run the benchmark and print one line per case."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    parser.add_argument("--baseline", default=None, help="directory of another geometry package to compare")
    args = parser.parse_args(argv)
    baseline = load_baseline(args.baseline) if args.baseline else None
    start = time.perf_counter()
    import numba

    from eulerian_vesicle.analysis import measure_surface
    from eulerian_vesicle.analysis.measure import STAGES

    if args.threads:
        numba.set_num_threads(args.threads)
    imported = time.perf_counter() - start
    # Cold call: the first measurement of the process (loads or compiles the kernels).
    grid = Grid.cube(32)
    field = np.ascontiguousarray(np.broadcast_to(shapes.sphere(*grid.coords, 1.5), grid.shape))
    t0 = time.perf_counter()
    measure_surface(field, grid.spacing, grid.origin)
    cold = time.perf_counter() - t0
    print(f"machine: {_machine()}; numba threads {numba.get_num_threads()}; load average {_load()}")
    print(f"import {imported:.2f} s; cold first call (32³ sphere) {cold:.2f} s; medians of {args.repeats}")
    cols = ("case", "N", "median s", "best s") + STAGES + ("faces", "area err", "vol err", "E err")
    if baseline is not None:
        cols += ("baseline s", "ratio")
    print(" ".join(f"{c:>14s}" if i == 0 else f"{c:>10s}" for i, c in enumerate(cols)))
    for n in args.sizes:
        for name in CASES:
            r = bench(n, name, args.repeats, baseline)
            stage = " ".join(f"{r['stages'][s]:10.4f}" for s in STAGES)
            print(
                f"{r['name']:>14s} {r['n']:10d} {r['median']:10.4f} {r['best']:10.4f} {stage} "
                f"{r['faces']:10d} {r['area_error']:+10.2e} {r['volume_error']:+10.2e} "
                f"{r['energy_error']:+10.2e}"
                + (f" {r['baseline']:10.4f} {r['ratio']:10.1f}" if baseline else ""),
                flush=True,
            )
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
