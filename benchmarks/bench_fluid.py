"""Cost of one Navier–Stokes step against its floor, the FFTs.

Prints, for N = 32, 64, 128 (or ``--sizes``): seconds per step (median of several
runs), the number of FFTs one step performs, the time of one planned FFT of that size
and the ratio step time ÷ (FFT count × FFT time), peak memory above the interpreter's
baseline (in units of one float64 N³ field).

The time of "one planned FFT" depends on where its data is, so it is measured three
ways, each a median of scalar forward and backward transforms with the plans the step
uses (the backward destroying its input and unnormalized, as in the step):

``in step``
    the step's own 9 FFTs on the step's own arrays, back to back with none of its
    elementwise passes, divided by 9: exactly the FFT part of a step.  The headline
    ratio uses it.
``cached``
    one transform repeated on the same pair of arrays (the figure earlier tables
    used): at 128³ a pair is 34 MB, which a large last-level cache keeps, so this is
    faster than any FFT of a step whose working set (~400 MB) has evicted its data.
``from memory``
    cycling through as many array pairs as the step holds fields: the data comes from
    memory, as in the step.

Samples of the step and of the FFTs alternate and every ratio is formed per sample
(median and range printed): on a shared host the speed drifts by tens of per cent
within a minute, which medians of separate blocks do not cancel.  Beside it: the
machine's streaming bandwidth (a threaded triad), the bytes the step's elementwise
passes must move, and the "floor ratio" the step would reach if those passes ran at
that bandwidth and nothing else cost anything.  The last column is the step when
every step has a new Δt, as under CFL control: it includes recomputing the ETD
multipliers.

Each size runs in a fresh subprocess so that peak memory (``ru_maxrss``) belongs to
that size alone.  Usage::

    python benchmarks/bench_fluid.py [--sizes 32 64 128] [--repeats 9] [--threads 2]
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
from _driver import machine_line, measure_in_subprocess  # noqa: E402


def _rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _current_rss() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize()


def measure(n: int, repeats: int, threads: int, effort: str) -> dict:
    """Time and size one Navier–Stokes step on an ``n``³ grid against its FFTs.

    Returns the timings (seconds per step and per FFT, three ways), the ratios of step
    time to FFT time, peak memory in float64 ``n``³ fields, the streaming bandwidth
    (bytes/s), the bytes the elementwise passes move and the floor ratio.
    """
    from eulerian_vesicle.model.fluid import NavierStokes
    from eulerian_vesicle.numerics.fft import make_transform
    from eulerian_vesicle.numerics.grid import Grid

    grid = Grid.cube(n)
    T = make_transform(grid.shape, threads=threads, planner_effort=effort)
    # Plan every shape a step uses before the baseline, so planning buffers are not
    # counted as the step's memory.
    for batch in ((), (3,)):
        T.backward(T.forward(np.zeros(batch + grid.shape)))
    x, y, z = grid.coords
    u0 = np.stack(np.broadcast_arrays(np.sin(x) * np.cos(y) * np.cos(z), -np.cos(x) * np.sin(y) * np.cos(z),
                                      0 * z))
    force_field = 0.1 * np.stack(np.broadcast_arrays(np.cos(2 * y) + 0 * x, np.sin(z) + 0 * x,
                                                     0 * z + np.cos(x)))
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
    fft_count = 9  # see eulerian_vesicle.model.fluid: 3 (ω) + 3 (u×ω+f) + 3 (new u)
    steps_per_run = max(2, 256 // n)
    # peak memory of the step alone, before the FFT timings allocate their buffers
    for _ in range(steps_per_run):
        state, _ = fluid.step(state, force_field, dt)
    peak = _rss_bytes()
    field = 8 * n**3

    # Besides the step's own FFTs (the headline floor), one FFT two ways: "cached"
    # repeats one transform on the same pair of arrays (at 128³ a pair is 34 MB, which a
    # large last-level cache holds); "from memory" cycles through as many pairs as the
    # step holds fields, so each transform finds its data where a step's transform
    # finds it: in memory, evicted by the passes between.
    pairs_in_memory = max(2, int(np.ceil((peak - baseline) / field / 2)))
    rng = np.random.default_rng(0)
    hot = _FFTPairs(T, 1, rng)
    cold = _FFTPairs(T, pairs_in_memory, rng)
    n_fft = max(3, steps_per_run)
    # Samples alternate (steps, FFT from memory, FFT in cache, the step's own 9 FFTs)
    # and ratios are formed per sample: on a shared host the speed drifts by tens of
    # per cent within a minute (the FFT alone gave 6.2-9.2 ms at 128³ in consecutive
    # runs), which medians of separate blocks do not cancel and ratios of neighbours do.
    rows = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps_per_run):
            state, _ = fluid.step(state, force_field, dt)
        step_s = (time.perf_counter() - t0) / steps_per_run
        rows.append((step_s, cold.time(n_fft), hot.time(n_fft), _fft_only_step(fluid, steps_per_run)))
    steps, cold_s, hot_s, fft_only = (np.array(c) for c in zip(*rows))
    # A run under CFL control changes Δt every step, and with it the ETD multipliers
    # (which depend on the last three steps): the same steps with a new Δt each time.
    # After the fixed-step samples, so that their multipliers stay cached.
    adaptive = []
    for r in range(repeats):
        t0 = time.perf_counter()
        for k in range(steps_per_run):
            state, _ = fluid.step(state, force_field, dt * (1.0 + 1e-3 * (r * steps_per_run + k + 1)))
        adaptive.append((time.perf_counter() - t0) / steps_per_run)
    in_step = fft_only / fft_count
    fft_time = float(np.median(in_step))
    bandwidth = _stream_bandwidth(T, repeats)
    moved = elementwise_bytes(grid)
    ratio = steps / fft_only
    return {
        "N": n,
        "threads": T.threads,
        "step_s": float(np.median(steps)),
        "adaptive_step_s": float(np.median(adaptive)),
        "fft_count": fft_count,
        "fft_s": fft_time,
        "fft_cache_s": float(np.median(hot_s)),
        "fft_memory_s": float(np.median(cold_s)),
        "fft_pairs_in_memory": pairs_in_memory,
        "ratio": float(np.median(ratio)),
        "ratio_min": float(np.min(ratio)),
        "ratio_max": float(np.max(ratio)),
        "ratio_cache": float(np.median(steps / (fft_count * hot_s))),
        "ratio_memory": float(np.median(steps / (fft_count * cold_s))),
        "peak_fields": (peak - baseline) / field,
        "bandwidth_Bps": bandwidth,
        "elementwise_bytes": moved,
        # the best a step can do: its FFTs plus its elementwise passes at the
        # machine's streaming bandwidth (no other cost)
        "floor_ratio": 1.0 + moved / bandwidth / (fft_count * fft_time),
    }


class _FFTPairs:
    """``count`` (real, spectral) array pairs to time one planned scalar FFT on, cycling.

    The forward goes into the pair's spectral array, the backward (destroying its input,
    unnormalized, as the step uses it) from a scratch array into a real one.
    """

    def __init__(self, T, count: int, rng) -> None:
        self.T = T
        self.real = [T.empty_real() for _ in range(count)]
        self.spec = [T.empty_spectral() for _ in range(count)]
        self.scratch = [T.empty_spectral() for _ in range(count)]
        for a, a_hat, b_hat in zip(self.real, self.spec, self.scratch):
            a[...] = rng.standard_normal(a.shape)
            T.forward(a, out=a_hat)
            b_hat[...] = a_hat
        self.next = 0

    def time(self, samples: int) -> float:
        """Median over ``samples`` of (forward + backward) / 2, in seconds."""
        T, count, out = self.T, len(self.real), []
        for _ in range(samples):
            k = self.next
            self.next = (k + 1) % count
            m = (k + count // 2) % count  # the backward uses the pair touched longest ago
            t0 = time.perf_counter()
            T.forward(self.real[k], out=self.spec[k])
            T.backward(self.scratch[m], out=self.real[m], overwrite_input=True, normalized=False)
            t2 = time.perf_counter()
            out.append(0.5 * (t2 - t0))
        return float(np.median(out))


def _fft_only_step(fluid, steps: int) -> float:
    """Return the seconds per step of the step's own 9 FFTs on its own arrays, without its passes.

    Without any of its elementwise passes: the floor in the step's conditions.  (The
    backward FFTs read what the previous one destroyed; the values do not change the cost.)
    """
    T, work = fluid.transform, fluid._w_hat
    n_hat, u_new = fluid._spectral_pool.take(), fluid._real_pool.take()
    t0 = time.perf_counter()
    for _ in range(steps):
        T.backward(work, out=fluid._omega, overwrite_input=True, normalized=False)
        T.forward(fluid._rhs, out=n_hat)
        T.backward(work, out=u_new, overwrite_input=True, normalized=False)
    return (time.perf_counter() - t0) / steps


def elementwise_bytes(grid) -> int:
    """Return the bytes that the three compiled passes of one ETD3 step read and write, outside the FFTs.

    The passes are those of :mod:`eulerian_vesicle.model.fluid_kernels`.

    ``ik×û``: reads the 3 complex components of ``û`` inside the 2/3 box (``û`` is
    zero outside it), writes 3 whole ones (the backward FFT reads everything).
    ``u×ω + f`` with the report's sums: reads 9 real components, writes 3.  ETD3 update
    with the Leray projection: reads ``û`` and the three history terms inside the box
    (12 complex components) and the box's shell indices (int32; the coefficient table
    is a few hundred kB and stays in cache), writes the new ``û`` inside the box (its
    array is zero outside and stays so) and the backward FFT's whole input.
    """
    c = 16 * int(np.prod(grid.spectral_shape))
    box = int(np.count_nonzero(grid.dealias_mask))
    r = 8 * int(np.prod(grid.shape))
    return (3 + 3) * c + (3 + 12 + 3) * 16 * box + 4 * box + 12 * r


def _stream_bandwidth(T, repeats: int) -> float:
    """Return the streaming memory bandwidth (bytes/s) of a threaded triad ``a = b + s c``.

    The triad runs over three-component spectral arrays: the kind of pass the step's
    kernels make.
    """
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
    """Print the table of step and FFT costs per grid size (or, with ``--one``, one size's JSON)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128])
    p.add_argument("--repeats", type=int, default=9)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--effort", default="FFTW_MEASURE")
    p.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    from eulerian_vesicle.numerics.fft import default_threads

    threads = args.threads  # None: default_threads(N³) per size
    if args.one:
        print(json.dumps(measure(args.one, args.repeats, threads or default_threads(args.one**3),
                                 args.effort)))
        return
    print(machine_line(threads, args.effort))
    print(f"{'N':>5} {'thr':>4} {'s/step':>10} {'FFTs':>5} {'s/FFT in step':>14} {'ratio':>6}"
          f" {'(min-max)':>11}"
          f" {'s/FFT cached':>13} {'ratio':>6} {'s/FFT memory':>13} {'ratio':>6}"
          f" {'peak [N³ fields]':>17} {'GB/s':>6} {'MB moved':>9} {'floor ratio':>12} {'s/step, new Δt':>15}")
    for n in args.sizes:
        r = measure_in_subprocess(__file__, n, args.repeats, threads, args.effort)
        print(f"{r['N']:>5} {r['threads']:>4} {r['step_s']:>10.4g} {r['fft_count']:>5} {r['fft_s']:>14.4g}"
              f" {r['ratio']:>6.2f} {r['ratio_min']:>5.2f}-{r['ratio_max']:<5.2f}"
              f" {r['fft_cache_s']:>13.4g} {r['ratio_cache']:>6.2f}"
              f" {r['fft_memory_s']:>13.4g} {r['ratio_memory']:>6.2f}"
              f" {r['peak_fields']:>17.1f} {r['bandwidth_Bps'] / 1e9:>6.2f}"
              f" {r['elementwise_bytes'] / 1e6:>9.0f}"
              f" {r['floor_ratio']:>12.2f} {r['adaptive_step_s']:>15.4g}")


if __name__ == "__main__":
    main()
