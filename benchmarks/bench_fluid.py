"""Cost of one Navier–Stokes step against its floor, the FFTs.

Prints, for N = 32, 64, 128 (or ``--sizes``): seconds per step (median of several
runs), peak memory above the interpreter's baseline (in units of one float64 N³
field), FFTs per step, the time of one planned FFT of that size (median of forward
and backward, scalar), and the ratio step time ÷ (FFT count × FFT time).  Beside it: the machine's streaming
bandwidth (a threaded triad), the bytes the step's elementwise passes must move, and
the "floor ratio" a step would reach if those passes ran at that bandwidth and
nothing else cost anything — the best this memory system allows.

Each size runs in a fresh subprocess so that peak memory (``ru_maxrss``) belongs to
that size alone.  Usage::

    python benchmarks/bench_fluid.py [--sizes 32 64 128] [--repeats 7] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _driver import machine_line, measure_in_subprocess, planned_fft_times  # noqa: E402


def _rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _current_rss() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize()


def measure(n: int, repeats: int, threads: int, effort: str) -> dict:
    from eulerian_vesicle.fft import make_transform
    from eulerian_vesicle.fluid import NavierStokes
    from eulerian_vesicle.grid import Grid

    grid = Grid.cube(n)
    T = make_transform(grid.shape, threads=threads, planner_effort=effort)
    # Plan every shape a step uses before the baseline, so planning buffers are not
    # counted as the step's memory.
    for batch in ((), (3,)):
        T.backward(T.forward(np.zeros(batch + grid.shape)))
    x, y, z = grid.coords
    u0 = np.stack(np.broadcast_arrays(np.sin(x) * np.cos(y) * np.cos(z), -np.cos(x) * np.sin(y) * np.cos(z), 0 * z))
    force_field = 0.1 * np.stack(np.broadcast_arrays(np.cos(2 * y) + 0 * x, np.sin(z) + 0 * x, 0 * z + np.cos(x)))
    fluid = NavierStokes(grid, T, viscosity=0.01)
    _ = grid.k2, grid.k2_odd, grid.dealias_mask, grid.rfft_weights
    # Load the compiled kernels (code, not fields) before the baseline, as the plans.
    small = Grid.cube(8)
    warm = NavierStokes(small, make_transform(small.shape, threads=1, planner_effort="FFTW_ESTIMATE"), 0.01)
    warm.step(warm.initial_state(None), np.zeros((3, *small.shape)), 1e-3)
    del warm
    import gc

    gc.collect()
    baseline = _current_rss()
    state = fluid.initial_state(u0)
    del u0
    dt = 0.2 * fluid.max_stable_dt(state, 1.0)
    state, _ = fluid.step(state, force_field, dt)  # warm-up; builds coefficient cache
    times = []
    steps_per_run = max(2, 256 // n)
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps_per_run):
            state, _ = fluid.step(state, force_field, dt)
        times.append((time.perf_counter() - t0) / steps_per_run)
    peak = _rss_bytes()
    field = 8 * n**3

    # One planned FFT: scalar forward and backward, aligned arrays, medians.
    t_fwd, t_bwd = planned_fft_times(T, repeats)
    fft_time = 0.5 * (t_fwd + t_bwd)
    fft_count = 9  # see eulerian_vesicle.fluid: 3 (ω) + 3 (u×ω+f) + 3 (new u)
    step = float(np.median(times))
    bandwidth = _stream_bandwidth(T, repeats)
    moved = elementwise_bytes(grid)
    return {
        "N": n,
        "threads": T.threads,
        "step_s": step,
        "fft_count": fft_count,
        "fft_s": float(fft_time),
        "fft_forward_s": t_fwd,
        "fft_backward_s": t_bwd,
        "ratio": step / (fft_count * fft_time),
        "peak_fields": (peak - baseline) / field,
        "bandwidth_Bps": bandwidth,
        "elementwise_bytes": moved,
        # the best a step can do: its FFTs plus its elementwise passes at the
        # machine's streaming bandwidth (no other cost)
        "floor_ratio": 1.0 + moved / bandwidth / (fft_count * fft_time),
    }


def elementwise_bytes(grid) -> int:
    """Bytes that the three compiled passes of one ETD3 step read and write
    (:mod:`eulerian_vesicle.fluid_kernels`), outside the FFTs.

    ``ik×û``: reads 3 complex spectral components, writes 3.  ``u×ω + f`` with the
    report's sums: reads 9 real components, writes 3.  ETD3 update with the Leray
    projection: reads ``û`` and three history terms (12 complex components), the
    coefficients ``E, C0, C1, C2`` and ``1/|k|²`` (5 real spectral arrays), writes the
    new ``û`` and the backward FFT's input (6 complex components).
    """
    c = 16 * int(np.prod(grid.spectral_shape))
    r = 8 * int(np.prod(grid.shape))
    return (6 + 12 + 6) * c + 5 * (c // 2) + 12 * r


def _stream_bandwidth(T, repeats: int) -> float:
    """Streaming memory bandwidth (bytes/s) of a threaded triad ``a = b + s c`` over
    three-component spectral arrays: the kind of pass the step's kernels make."""
    import numba as nb

    @nb.njit(parallel=True)
    def triad(a, b, c, s):
        flat_a, flat_b, flat_c = a.reshape(-1), b.reshape(-1), c.reshape(-1)
        for i in nb.prange(flat_a.size):
            flat_a[i] = flat_b[i] + s * flat_c[i]

    a, b, c = (T.empty_spectral((3,)) for _ in range(3))
    b[...] = 1.0
    c[...] = 2.0
    triad(a, b, c, 0.5)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        triad(a, b, c, 0.5)
        times.append(time.perf_counter() - t0)
    return 3 * a.nbytes / float(np.median(times))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--effort", default="FFTW_MEASURE")
    p.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    from eulerian_vesicle.fft import default_threads

    threads = args.threads  # None: default_threads(N³) per size
    if args.one:
        print(json.dumps(measure(args.one, args.repeats, threads or default_threads(args.one**3), args.effort)))
        return
    print(machine_line(threads, args.effort))
    print(f"{'N':>5} {'thr':>4} {'s/step':>10} {'FFTs':>5} {'s/FFT':>10} {'ratio':>6} {'peak mem [N³ fields]':>21}"
          f" {'GB/s':>6} {'MB moved':>9} {'floor ratio':>12}")
    for n in args.sizes:
        r = measure_in_subprocess(__file__, n, args.repeats, threads, args.effort)
        print(f"{r['N']:>5} {r['threads']:>4} {r['step_s']:>10.4g} {r['fft_count']:>5} {r['fft_s']:>10.4g} {r['ratio']:>6.2f} {r['peak_fields']:>21.1f}"
              f" {r['bandwidth_Bps'] / 1e9:>6.2f} {r['elementwise_bytes'] / 1e6:>9.0f} {r['floor_ratio']:>12.2f}")


if __name__ == "__main__":
    main()
