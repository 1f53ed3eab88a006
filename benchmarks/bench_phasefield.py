"""Cost of one coupled step (Navier–Stokes + phase field) against its floor, the FFTs.

Prints, for N = 32, 64, 128 (or ``--sizes``), for the two constraint modes (multipliers
with the Newton projection, penalties): seconds per coupled step through
:class:`~eulerian_vesicle.model.coupling.Coupling` (median of ``--repeats`` runs of several
steps), the fluid step and the interface advance timed alone, the FFT count per coupled
step (the fluid's 9 plus the backend's, counted by a wrapping transform, not quoted),
the time of one planned FFT of that size, and the ratio step ÷ (FFT count × FFT time).

The scene is a prolate spheroid (semi-axes 1.2, 1.8) with ``ε = 2.5h`` in a planar strain
of rate 1, ``ν = 0.1``, ``γ = 0.01``, ``Δt`` half the smaller of the fluid's CFL-0.2 step and the
backend's own bound (the area penalty's, for ``M = 100``).  Each size runs in a fresh
subprocess.  Usage::

    python benchmarks/bench_phasefield.py [--sizes 32 64 128] [--repeats 5] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _driver import machine_line, measure_in_subprocess, planned_fft_times  # noqa: E402


class _Counting:
    """Wraps a transform and counts scalar FFTs (a batch of 3 counts 3)."""

    def __init__(self, inner):
        self.inner, self.calls = inner, 0
        self.real_shape, self.spectral_shape, self.threads = (
            inner.real_shape,
            inner.spectral_shape,
            inner.threads,
        )

    def forward(self, a, out=None):
        self.calls += 1 if a.ndim == len(self.real_shape) else a.shape[0]
        return self.inner.forward(a, out)

    def backward(self, a_hat, out=None, overwrite_input=False, **kw):
        self.calls += 1 if a_hat.ndim == len(self.real_shape) else a_hat.shape[0]
        return self.inner.backward(a_hat, out, overwrite_input, **kw)

    def empty_real(self, batch=()):
        return self.inner.empty_real(batch)

    def empty_spectral(self, batch=()):
        return self.inner.empty_spectral(batch)


def _setup(n, mode, transform):
    from eulerian_vesicle.model import shapes
    from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
    from eulerian_vesicle.model.coupling import Coupling
    from eulerian_vesicle.model.fluid import make_fluid
    from eulerian_vesicle.model.initial import velocity_field
    from eulerian_vesicle.numerics.grid import Grid
    from phasefield.backend import PhaseFieldBackend

    grid = Grid.cube(n)
    x, y, z = grid.coords
    d = np.broadcast_to(shapes.spheroid(x, y, z, 1.2, 1.8), grid.shape).copy()
    stiff = 100.0 if mode == "penalty" else 0.0
    physics = MembranePhysics(
        area=ConstraintSpec(mode, stiffness=stiff), volume=ConstraintSpec(mode, stiffness=stiff)
    )
    backend = PhaseFieldBackend(grid, transform, physics, mobility=1e-2)
    fluid = make_fluid("navier-stokes", grid, transform, viscosity=0.1)
    fs = fluid.initial_state(velocity_field("extension", {"rate": 1.0}, grid))
    coupling = Coupling(fluid, backend)
    state = coupling.initial_state(fs, backend.initialize(d, velocity=fs.u))
    dt = 0.5 * coupling.max_stable_dt(state, 0.2)  # half the fluid's CFL 0.2 and the backend's bounds
    return grid, coupling, state, dt


def measure(n: int, repeats: int, threads: int | None, effort: str) -> dict:
    """Time both constraint modes at ``n³`` (in this process) and count their FFTs."""
    from eulerian_vesicle.numerics.fft import make_transform

    T = make_transform((n, n, n), threads=threads, planner_effort=effort)
    for batch in ((), (3,)):
        T.backward(T.forward(np.zeros(batch + (n, n, n))))
    out = {"N": n, "threads": T.threads}
    steps_per_run = max(2, 128 // n)
    for mode in ("multipliers", "penalty"):
        grid, c, state, dt = _setup(n, mode, T)
        for _ in range(3):  # warm-up: ETD2/ETD3 histories, coefficient caches
            state, _ = c.step(state, dt)
        coupled, fluid_t, iface_t = [], [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(steps_per_run):
                state, _ = c.step(state, dt)
            coupled.append((time.perf_counter() - t0) / steps_per_run)
            # the two halves alone, from the same level
            force = c.backend.force(state.interface)
            t0 = time.perf_counter()
            c.fluid.step(state.fluid, force, dt)
            fluid_t.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            c.backend.advance(state.interface, state.fluid.u, dt)
            iface_t.append(time.perf_counter() - t0)
        # FFT count of one coupled step, by a counting wrapper around the same plans
        counting = _Counting(T)
        _, c2, s2, _ = _setup(n, mode, counting)
        for _ in range(3):
            s2, _ = c2.step(s2, dt)
        counting.calls = 0
        c2.step(s2, dt)
        out[mode] = {
            "step_s": float(np.median(coupled)),
            "fluid_s": float(np.median(fluid_t)),
            "interface_s": float(np.median(iface_t)),
            "fft_count": counting.calls,
        }
    out["fft_s"] = 0.5 * sum(planned_fft_times(T, repeats))
    for mode in ("multipliers", "penalty"):
        out[mode]["ratio"] = out[mode]["step_s"] / (out[mode]["fft_count"] * out["fft_s"])
    return out


def main() -> None:
    """Run each size in a fresh subprocess and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--effort", default="FFTW_MEASURE")
    p.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(measure(args.one, args.repeats, args.threads, args.effort)))
        return
    print(machine_line(args.threads, args.effort))
    print(
        f"{'N':>5} {'thr':>4} {'mode':>12} {'s/step':>10} {'fluid':>10} {'interface':>10} {'FFTs':>5} "
        f"{'s/FFT':>10} {'ratio':>6}"
    )
    for n in args.sizes:
        r = measure_in_subprocess(__file__, n, args.repeats, args.threads, args.effort)
        for mode in ("multipliers", "penalty"):
            m = r[mode]
            print(
                f"{n:>5} {r['threads']:>4} {mode:>12} {m['step_s']:>10.4g} {m['fluid_s']:>10.4g} "
                f"{m['interface_s']:>10.4g} {m['fft_count']:>5} {r['fft_s']:>10.3g} {m['ratio']:>6.2f}"
            )


if __name__ == "__main__":
    main()
