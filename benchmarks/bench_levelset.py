"""Cost of one coupled level-set + Navier–Stokes step against its floor, the FFTs.

The paper's scene at N = 32 and 64 (or ``--sizes``): the oblate disc (area 45.99,
enclosed volume 22.92) in the jet, area and volume penalties, ν = 0.1, CFL 0.2.
Prints, per size: seconds per coupled step (median of ``--repeats`` runs of a few
steps each, after a warm-up), the FFTs one step does (counted by wrapping the
transform, fluid and interface), the time of one planned FFT of that size (median of
forward and backward, scalar), and the ratio step time ÷ (FFT count × FFT time); the
same for the interface alone (``force`` is part of its ``advance``: the state is
complete at its level); the time of one reinitialization (closest points) and the
default step with it amortized (every ``DEFAULT_REINITIALIZE_EVERY`` steps).

Each size runs in a fresh subprocess.  Usage::

    python benchmarks/bench_levelset.py [--sizes 32 64] [--repeats 5] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _driver import machine_line, measure_in_subprocess, planned_fft_times  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


class CountingTransform:
    """Wraps a transform and counts scalar FFTs (a vector of 3 counts 3)."""

    def __init__(self, inner):
        self.inner = inner
        self.count = 0
        self.real_shape, self.spectral_shape, self.threads = (
            inner.real_shape,
            inner.spectral_shape,
            inner.threads,
        )

    def _tally(self, a):
        self.count += int(np.prod(a.shape[: a.ndim - 3]))

    def forward(self, a, out=None):
        """Count, then forward-transform."""
        self._tally(a)
        return self.inner.forward(a, out)

    def backward(self, a_hat, out=None, overwrite_input=False, normalized=True):
        """Count, then backward-transform."""
        self._tally(a_hat)
        return self.inner.backward(a_hat, out, overwrite_input, normalized)

    def empty_real(self, batch=()):
        """Delegate (no FFT)."""
        return self.inner.empty_real(batch)

    def empty_spectral(self, batch=()):
        """Delegate (no FFT)."""
        return self.inner.empty_spectral(batch)


def measure(n: int, repeats: int, threads: int, effort: str) -> dict:
    """Time the coupled step, the interface alone and a reinitialization at ``N = n``."""
    from eulerian_vesicle.backend import ConstraintSpec, MembranePhysics
    from eulerian_vesicle.coupling import Coupling
    from eulerian_vesicle.fft import make_transform
    from eulerian_vesicle.fluid import NavierStokes
    from eulerian_vesicle.grid import Grid
    from eulerian_vesicle.initial import initial_distance, velocity_field
    from levelset.backend import DEFAULT_REINITIALIZE_EVERY, LevelSetBackend
    from levelset.reinit import reinitialize

    grid = Grid.cube(n)
    inner = make_transform(grid.shape, threads=threads, planner_effort=effort)
    T = CountingTransform(inner)
    physics = MembranePhysics(
        area=ConstraintSpec("penalty", None, 100.0), volume=ConstraintSpec("penalty", None, 100.0)
    )
    # The step without its periodic reinitialization (timed on its own below, and
    # amortized over DEFAULT_REINITIALIZE_EVERY steps in ``step_default_s``).
    backend = LevelSetBackend(grid, T, physics, reinitialize_every=0)
    fluid = NavierStokes(grid, T, viscosity=0.1)
    c = Coupling(fluid, backend)
    d = initial_distance("disc", {"area": 45.99, "volume": 22.92, "center": (0, 0, 0)}, grid)
    u0 = velocity_field("jet", {"amplitude": 50 * math.pi, "sharpness": 48 / math.pi**2}, grid)
    state = c.initial_state(fluid.initial_state(u0), backend.initialize(d))
    dt = c.max_stable_dt(state, 0.2)
    for _ in range(3):  # warm-up: plans, ETD coefficients, the full ETD3 history
        state, _ = c.step(state, dt)
    T.count = 0
    state, _ = c.step(state, dt)
    fft_count = T.count
    T.count = 0
    backend.advance(state.interface, state.fluid.u, dt)
    interface_ffts = T.count
    steps_per_run = max(2, 128 // n)
    times, iface = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps_per_run):
            state, _ = c.step(state, dt)
        times.append((time.perf_counter() - t0) / steps_per_run)
        t0 = time.perf_counter()
        backend.advance(state.interface, state.fluid.u, dt)
        iface.append(time.perf_counter() - t0)
    reinit_times = []
    for _ in range(3):
        t0 = time.perf_counter()
        reinitialize(grid, T, backend.indicator(state.interface), backend.profile_width)
        reinit_times.append(time.perf_counter() - t0)
    reinit_s = float(np.median(reinit_times))
    # A reinitialization step also books the energy before it and carries the history:
    # 17 FFTs (counted in tests of the backend's docstring numbers).
    reinit_extra_ffts = 17

    fft_time = 0.5 * sum(planned_fft_times(inner, repeats))
    step = float(np.median(times))
    interface = float(np.median(iface))
    return {
        "N": n,
        "threads": inner.threads,
        "step_s": step,
        "fft_count": fft_count,
        "fft_s": float(fft_time),
        "ratio": step / (fft_count * fft_time),
        "interface_s": interface,
        "interface_fft_count": interface_ffts,
        "interface_ratio": interface / (interface_ffts * fft_time),
        "reinitialization_s": reinit_s,
        "step_default_s": step + (reinit_s + reinit_extra_ffts * fft_time) / DEFAULT_REINITIALIZE_EVERY,
    }


def main() -> None:
    """Run each size in a subprocess and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 64])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--effort", default="FFTW_MEASURE")
    p.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    from eulerian_vesicle.fft import default_threads

    if args.one:
        print(
            json.dumps(
                measure(args.one, args.repeats, args.threads or default_threads(args.one**3), args.effort)
            )
        )
        return
    print(machine_line(args.threads, args.effort))
    print(
        f"{'N':>5} {'thr':>4} {'s/step':>9} {'FFTs':>5} {'s/FFT':>9} {'ratio':>6} "
        f"{'iface s':>9} {'iFFTs':>5} {'iratio':>6} {'reinit s':>9} {'s/step dflt':>11}"
    )
    for n in args.sizes:
        r = measure_in_subprocess(__file__, n, args.repeats, args.threads, args.effort)
        print(
            f"{r['N']:>5} {r['threads']:>4} {r['step_s']:>9.4g} {r['fft_count']:>5} {r['fft_s']:>9.3g} "
            f"{r['ratio']:>6.2f} "
            f"{r['interface_s']:>9.4g} {r['interface_fft_count']:>5} {r['interface_ratio']:>6.2f} "
            f"{r['reinitialization_s']:>9.3g} {r['step_default_s']:>11.4g}"
        )


if __name__ == "__main__":
    main()
