"""Cost of one coupled step (Navier–Stokes + phase field) against its floor, the FFTs.

Prints, for N = 32, 64, 128 (or ``--sizes``), for the two constraint modes (multipliers
with the projection, penalties): seconds per coupled step through
:class:`~eulerian_vesicle.model.coupling.Coupling` (median of ``--repeats`` runs of several
steps), its FFT count (the fluid's 9 plus the backend's, counted by a wrapping transform,
not quoted), the time of one FFT *inside the step* (the same wrapper times every FFT the
step does) and the ratio step ÷ (FFT count × in-step s/FFT), i.e. step time ÷ its FFT
time; the same three figures for the fluid step alone, beside it; and the time of one
planned FFT repeated on one pair of arrays ("cached", the older ruler, which no step
reaches: ``benchmarks/README.md``).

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
from _driver import TimingTransform, machine_line, measure_in_subprocess, planned_fft_times  # noqa: E402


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
    """Time both constraint modes at ``n³`` (in this process), their FFTs counted and timed in the step."""
    from eulerian_vesicle.numerics.fft import make_transform

    T = make_transform((n, n, n), threads=threads, planner_effort=effort)
    for batch in ((), (3,)):
        T.backward(T.forward(np.zeros(batch + (n, n, n))))
    timing = TimingTransform(T)
    out = {"N": n, "threads": T.threads}
    steps_per_run = max(2, 128 // n)
    for mode in ("multipliers", "penalty"):
        grid, c, state, dt = _setup(n, mode, timing)
        for _ in range(3):  # warm-up: ETD2/ETD3 histories, coefficient caches
            state, _ = c.step(state, dt)
        coupled, ratio, fluid_t, fluid_ratio, counts, fluid_counts = [], [], [], [], [], []
        for _ in range(repeats):
            timing.reset()
            t0 = time.perf_counter()
            for _ in range(steps_per_run):
                state, _ = c.step(state, dt)
            elapsed = time.perf_counter() - t0
            coupled.append(elapsed / steps_per_run)
            ratio.append(elapsed / timing.seconds)  # step ÷ (FFT count × in-step s/FFT)
            counts.append(timing.count / steps_per_run)
            # the fluid alone, from the same level
            force = c.backend.force(state.interface)
            timing.reset()
            t0 = time.perf_counter()
            c.fluid.step(state.fluid, force, dt)
            elapsed = time.perf_counter() - t0
            fluid_t.append(elapsed)
            fluid_ratio.append(elapsed / timing.seconds)
            fluid_counts.append(timing.count)
        out[mode] = {
            "step_s": float(np.median(coupled)),
            "ratio": float(np.median(ratio)),
            "fft_count": float(np.median(counts)),
            "fluid_s": float(np.median(fluid_t)),
            "fluid_ratio": float(np.median(fluid_ratio)),
            "fluid_fft_count": float(np.median(fluid_counts)),
        }
        out[mode]["fft_in_step_s"] = out[mode]["step_s"] / (out[mode]["ratio"] * out[mode]["fft_count"])
    out["fft_s"] = 0.5 * sum(planned_fft_times(T, repeats))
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
        f"{'N':>5} {'thr':>4} {'mode':>12} {'s/step':>10} {'FFTs':>6} {'s/FFT step':>11} {'ratio':>6} "
        f"{'fluid s':>10} {'FFTs':>5} {'ratio':>6} {'s/FFT cached':>13}"
    )
    for n in args.sizes:
        r = measure_in_subprocess(__file__, n, args.repeats, args.threads, args.effort)
        for mode in ("multipliers", "penalty"):
            m = r[mode]
            print(
                f"{n:>5} {r['threads']:>4} {mode:>12} {m['step_s']:>10.4g} {m['fft_count']:>6.1f} "
                f"{m['fft_in_step_s']:>11.3g} {m['ratio']:>6.2f} {m['fluid_s']:>10.4g} "
                f"{m['fluid_fft_count']:>5.0f} {m['fluid_ratio']:>6.2f} {r['fft_s']:>13.3g}"
            )


if __name__ == "__main__":
    main()
