"""The ``eulerian-vesicle`` command.

Until scenes land (TOML files, issue 6), ``run`` knows one built-in fluid-only scene,
``taylor_green``: the 3D Taylor–Green vortex at Re = 100, which prints its energy
budget as it goes.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

__all__ = ["main"]


def _info(args: argparse.Namespace) -> int:
    import numpy
    import scipy

    from . import __version__
    from .fft import default_threads

    print(f"eulerian-vesicle {__version__}")
    print(f"python {sys.version.split()[0]}, numpy {numpy.__version__}, scipy {scipy.__version__}")
    try:
        import pyfftw

        print(f"pyfftw {pyfftw.__version__} (default FFT backend)")
    except ImportError:
        print("pyfftw: not installed (use fft backend 'scipy')")
    print(f"FFT threads: {default_threads()} (set EULERIAN_VESICLE_FFT_THREADS to change)")
    return 0


def _run_taylor_green(args: argparse.Namespace) -> int:
    import numpy as np

    from .fft import make_transform
    from .fluid import NavierStokes
    from .grid import Grid

    grid = Grid.cube(args.n)
    T = make_transform(grid.shape, planner_effort="FFTW_ESTIMATE")
    x, y, z = grid.coords
    u0 = np.stack(np.broadcast_arrays(np.sin(x) * np.cos(y) * np.cos(z), -np.cos(x) * np.sin(y) * np.cos(z), 0 * z))
    nu = 0.01
    fluid = NavierStokes(grid, T, nu)
    state = fluid.initial_state(u0)
    dt = min(0.02, fluid.max_stable_dt(state, 0.5))
    steps = int(math.ceil(args.t_end / dt))
    dt = args.t_end / steps
    print(f"3D Taylor-Green vortex, Re = 100 (nu = {nu}), N = {args.n}, dt = {dt:.4g}, {steps} steps")
    print(f"{'t':>8} {'E_kin':>12} {'D_nu':>12} {'budget residual':>16}")
    t0 = time.perf_counter()
    prev = None
    every = max(1, steps // 10)
    for n in range(steps + 1):
        if n < steps:
            new, rep = fluid.step(state, None, dt)
        else:
            rep = fluid.report(state, None)
        if prev is not None and (n % every == 0 or n == steps):
            res = (rep.kinetic_energy - prev.kinetic_energy) / dt + 0.5 * (rep.viscous_dissipation + prev.viscous_dissipation)
            print(f"{n * dt:8.3f} {rep.kinetic_energy:12.6e} {rep.viscous_dissipation:12.6e} {res:16.3e}")
        prev = rep
        if n < steps:
            state = new
    print(f"wall time {time.perf_counter() - t0:.2f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``eulerian-vesicle`` console script."""
    parser = argparse.ArgumentParser(prog="eulerian-vesicle", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_info = sub.add_parser("info", help="versions and FFT configuration")
    p_info.set_defaults(func=_info)
    p_run = sub.add_parser("run", help="run a scene")
    p_run.add_argument("scene", choices=["taylor_green"])
    p_run.add_argument("--n", type=int, default=32, help="grid nodes per axis")
    p_run.add_argument("--t-end", type=float, default=2.0)
    p_run.set_defaults(func=_run_taylor_green)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
