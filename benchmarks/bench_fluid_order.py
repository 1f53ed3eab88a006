"""Accuracy against cost of the fluid's time stepping from a cold start.

The 3D Taylor–Green vortex, ``u₀ = (sin x cos y cos z, −cos x sin y cos z, 0)`` on
``[−π, π)³``, ``ν = 0.01`` (Re = 100), run from rest of its history (a cold start) to
``t = 1``; the error is that of the box mean of the kinetic energy,
``E(1) = ½∫|u|²/|Ω|`` (velocity² units), against the converged value
``0.1174809339135`` (64³; the spatial error of 64³ is below 1e-13 and that of 32³ is
9e-12 at this time).  For ``etd2`` and ``etd3`` and each Δt, two starts:

``etd1``
    the former start, one exponential-Euler step (local error ``O(Δt²)``), kept in the
    solver as a private flag (``NavierStokes._runge_kutta_start = False``) for this
    comparison only;
``etd2rk``
    the current start, one ETD2RK step (local error ``O(Δt³)``, 18 FFTs once).

Printed: the error, the observed order between neighbouring Δt, and the wall time of
the whole run (first step included, FFT planning and compilation excluded) as the
median of ``--repeats`` runs with the range; the configurations alternate within each
repeat so that a drifting host speed affects them alike.  Below it, the cost of the
start itself: the first step with either start and an ordinary (ETD3) step, medians of
``START_SAMPLES`` alternating samples.  Usage::

    python benchmarks/bench_fluid_order.py [--n 64] [--repeats 3] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _driver import machine_line  # noqa: E402

#: Converged E(t = 1) of this flow (64³, far smaller steps), velocity² units.
REFERENCE_ENERGY = 0.1174809339135
#: Kinematic viscosity (Re = 100 for U = L = 1).
VISCOSITY = 0.01
#: End time of every run.
T_END = 1.0
#: (scheme, start) pairs compared; ``True`` is the ETD2RK start.
CONFIGS = (("etd2", False), ("etd2", True), ("etd3", False), ("etd3", True))
#: Samples of the first-step timing (each a fresh solver from the same state).
START_SAMPLES = 21


def run(fluid, u0: np.ndarray, dt: float) -> tuple[float, float]:
    """One cold-start run to :data:`T_END`: ``(|E(1) − E_ref|, wall seconds)``."""
    state = fluid.initial_state(u0)
    steps = int(round(T_END / dt))
    t0 = time.perf_counter()
    for _ in range(steps):
        state, _ = fluid.step(state, None, dt)
    wall = time.perf_counter() - t0
    energy = fluid.report(state, None).kinetic_energy / fluid.grid.volume
    return abs(energy - REFERENCE_ENERGY), wall


def main() -> None:
    """Measure every configuration and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=64)
    p.add_argument("--dts", type=float, nargs="+", default=[0.02, 0.01, 0.005, 0.0025])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--effort", default="FFTW_MEASURE")
    args = p.parse_args()

    from eulerian_vesicle.model.fluid import NavierStokes
    from eulerian_vesicle.numerics.fft import default_threads, make_transform
    from eulerian_vesicle.numerics.grid import Grid

    grid = Grid.cube(args.n)
    threads = args.threads or default_threads(args.n**3)
    T = make_transform(grid.shape, threads=threads, planner_effort=args.effort)
    x, y, z = grid.coords
    u0 = np.stack(np.broadcast_arrays(np.sin(x) * np.cos(y) * np.cos(z),
                                      -np.cos(x) * np.sin(y) * np.cos(z), 0 * z))

    def make(scheme: str, rk_start: bool) -> NavierStokes:
        fluid = NavierStokes(grid, T, VISCOSITY, scheme=scheme)
        fluid._runge_kutta_start = rk_start
        return fluid

    # compile the kernels and plan every transform before any timing
    for scheme, rk in CONFIGS:
        fluid = make(scheme, rk)
        state = fluid.initial_state(u0)
        for _ in range(3):
            state, _ = fluid.step(state, None, args.dts[0])

    errors: dict[tuple, float] = {}
    walls: dict[tuple, list[float]] = {}
    for _ in range(args.repeats):
        for dt in args.dts:
            for scheme, rk in CONFIGS:
                err, wall = run(make(scheme, rk), u0, dt)
                key = (scheme, rk, dt)
                errors[key] = err  # deterministic: the same every repeat
                walls.setdefault(key, []).append(wall)

    print(machine_line(threads, args.effort))
    print(f"Taylor-Green {args.n}^3, nu = {VISCOSITY}, E(t = {T_END}) against {REFERENCE_ENERGY}, "
          f"median of {args.repeats} runs")
    print(f"{'scheme':>6} {'start':>7} {'dt':>8} {'steps':>6} {'|E - E_ref|':>12} {'order':>6}"
          f" {'wall s':>8} {'(min-max)':>15}")
    for scheme, rk in CONFIGS:
        previous = None
        for dt in args.dts:
            key = (scheme, rk, dt)
            err, w = errors[key], np.array(walls[key])
            if previous is None:
                order = ""
            else:
                order = f"{np.log2(previous[1] / err) / np.log2(previous[0] / dt):.2f}"
            start = "etd2rk" if rk else "etd1"
            print(f"{scheme:>6} {start:>7} {dt:>8.4g} {int(round(T_END / dt)):>6} {err:>12.3e}"
                  f" {order:>6} {np.median(w):>8.3f} {w.min():>7.3f}-{w.max():<7.3f}")
            previous = (dt, err)

    # the start's own cost: a first step with either start, and an ordinary ETD3 step
    dt = args.dts[0]
    samples: dict[str, list[float]] = {"etd1": [], "etd2rk": [], "ordinary": []}
    for _ in range(START_SAMPLES):
        for rk in (False, True):
            fluid = make("etd3", rk)
            state = fluid.initial_state(u0)
            t0 = time.perf_counter()
            state, _ = fluid.step(state, None, dt)
            samples["etd2rk" if rk else "etd1"].append(time.perf_counter() - t0)
        for _ in range(2):  # to the full ETD3 history
            state, _ = fluid.step(state, None, dt)
        t0 = time.perf_counter()
        fluid.step(state, None, dt)
        samples["ordinary"].append(time.perf_counter() - t0)
    med = {key: float(np.median(v)) for key, v in samples.items()}
    print(f"first step, etd1 start: {med['etd1']:.4g} s; etd2rk start: {med['etd2rk']:.4g} s; "
          f"ordinary etd3 step: {med['ordinary']:.4g} s (medians of {START_SAMPLES}); "
          f"the etd2rk start costs {(med['etd2rk'] - med['etd1']) / med['ordinary']:.2f} ordinary steps more "
          f"(a fresh solver's first step also computes its multipliers and allocates its arrays)")


if __name__ == "__main__":
    main()
