"""Wall time to a given accuracy: the fluid's schemes against a plain RK4 solver.

The 3D Taylor–Green vortex, ``u₀ = (sin x cos y cos z, −cos x sin y cos z, 0)`` on
``[−π, π)³``, ``ν = 0.01``, to ``t = 1``; the error is that of the box mean of the
kinetic energy ``E(1) = ½∫|u|²/|Ω|`` against the plain solver at ``Δt = 1/400``
(:data:`REFERENCE_STEPS`; its own error there is below 1e-13).

The plain solver is written here with pyfftw's numpy interface and numpy only —
rotational form ``u×ω``, the same 2/3 rule, Leray projection, classical RK4 with
explicit viscosity — and shares no code with the package's integrators.  For each
scheme (``etd2``, ``etd3``, ``etdrk4`` and the plain ``rk4``) the runs halve Δt from
``--dt-max`` while the error is above 1e-11; the table gives each run's error and
wall time (median of ``--repeats``, schemes alternating so that a drifting host
affects them alike), and the wall time interpolated (log–log between the bracketing
runs) at which each scheme reaches 1e-4, 1e-6, 1e-8 and 1e-10.  Runs that go unstable
(advective CFL beyond the scheme's interval) are listed as such.  Usage::

    python benchmarks/bench_time_to_accuracy.py [--sizes 64 128] [--repeats 3] [--threads 2]
        [--reference-steps 400] [--max-steps N]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _driver import machine_line  # noqa: E402

#: Kinematic viscosity (Re = 100 for U = L = 1).
VISCOSITY = 0.01
#: End time of every run.
T_END = 1.0
#: Steps of the plain RK4 reference run to T_END.
REFERENCE_STEPS = 400
#: The accuracy levels of the time-to-error table.
LEVELS = (1e-4, 1e-6, 1e-8, 1e-10)
#: Halving stops once a scheme's error is below this.
FLOOR = 1e-11
#: Schemes of the package, then the plain solver.
SCHEMES = ("etd2", "etd3", "etdrk4", "rk4")


class PlainRK4:
    """Pseudo-spectral Navier–Stokes with classical RK4, pyfftw's numpy interface and numpy only.

    ``dû/dt = P M F[u×ω] − ν|k|²û`` (velocity/time units).
    """

    def __init__(self, n: int, threads: int) -> None:
        import pyfftw
        import pyfftw.interfaces.numpy_fft as fft

        pyfftw.interfaces.cache.enable()
        self.fft, self.threads, self.n = fft, threads, n
        k = np.fft.fftfreq(n, 1.0 / n)
        kz = np.fft.rfftfreq(n, 1.0 / n)
        kk = np.meshgrid(k, k, kz, indexing="ij")
        self.k = np.stack(kk)
        self.k2 = sum(c * c for c in kk)
        self.inv_k2 = np.where(self.k2 > 0, 1.0 / np.where(self.k2 > 0, self.k2, 1.0), 0.0)
        self.mask = (np.abs(kk[0]) < n / 3) & (np.abs(kk[1]) < n / 3) & (np.abs(kk[2]) < n / 3)

    def rfft(self, a):
        """Return the real-to-spectral FFT of the three-component field ``a`` (unnormalized)."""
        return self.fft.rfftn(a, axes=(1, 2, 3), threads=self.threads)

    def irfft(self, a):
        """Return the real field of the three-component spectral field ``a`` (inverse of :meth:`rfft`)."""
        return self.fft.irfftn(a, s=(self.n,) * 3, axes=(1, 2, 3), threads=self.threads)

    def rhs(self, u_hat):
        """Return ``dû/dt = P M F[u×ω] − ν|k|²û``: projected, dealiased nonlinear term minus viscosity."""
        k = self.k
        u = self.irfft(u_hat)
        w = self.irfft(1j * np.cross(k, u_hat, axis=0))
        n_hat = self.rfft(np.cross(u, w, axis=0)) * self.mask
        n_hat -= k * ((k * n_hat).sum(axis=0) * self.inv_k2)
        return n_hat - VISCOSITY * self.k2 * u_hat

    def run(self, u0, dt: float) -> float:
        """``E(T_END)`` (box mean) of a run at the step ``dt``."""
        u_hat = self.rfft(u0) * self.mask
        for _ in range(int(round(T_END / dt))):
            k1 = self.rhs(u_hat)
            k2 = self.rhs(u_hat + 0.5 * dt * k1)
            k3 = self.rhs(u_hat + 0.5 * dt * k2)
            k4 = self.rhs(u_hat + dt * k3)
            u_hat = u_hat + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        u = self.irfft(u_hat)
        return 0.5 * float(np.mean(np.sum(u * u, axis=0)))


def time_to(level: float, points: list[tuple[float, float]]) -> float:
    """Return the wall time at which the error reaches ``level``, log–log interpolated.

    Interpolated between the two runs that bracket it (``nan`` if none does); ``points``
    are (error, wall).
    """
    pts = sorted((e, w) for e, w in points if math.isfinite(e) and e > 0)
    for (e_lo, w_lo), (e_hi, w_hi) in zip(pts, pts[1:]):
        if e_lo <= level <= e_hi:
            s = (math.log(level) - math.log(e_hi)) / (math.log(e_lo) - math.log(e_hi))
            return math.exp(math.log(w_hi) + s * (math.log(w_lo) - math.log(w_hi)))
    if pts and pts[-1][0] <= level:  # the coarsest run is already that accurate
        return pts[-1][1]
    return math.nan


def measure(n: int, repeats: int, threads: int | None, effort: str, dt_max: float,
            reference_steps: int = REFERENCE_STEPS, max_steps: int | None = None) -> None:
    """Print each scheme's error and wall time per step on Taylor–Green at ``n``³, and its time to each level.

    The step is halved from ``dt_max`` until the error is below :data:`FLOOR` (or a run
    would take more than ``max_steps`` steps); wall times are medians of ``repeats``
    runs, the first being the run that measured the error.  The reference is the plain
    RK4 at ``Δt = 1/reference_steps``.
    """
    from eulerian_vesicle.model.fluid import NavierStokes
    from eulerian_vesicle.numerics.fft import default_threads, make_transform
    from eulerian_vesicle.numerics.grid import Grid

    grid = Grid.cube(n)
    threads = threads or default_threads(n**3)
    T = make_transform(grid.shape, threads=threads, planner_effort=effort)
    x, y, z = grid.coords
    u0 = np.stack(np.broadcast_arrays(np.sin(x) * np.cos(y) * np.cos(z), -np.cos(x) * np.sin(y) * np.cos(z),
                                      0 * z))
    plain = PlainRK4(n, threads)
    t0 = time.perf_counter()
    e_ref = plain.run(u0, T_END / reference_steps)
    ref_wall = time.perf_counter() - t0

    def run(scheme: str, dt: float) -> tuple[float, float]:
        if scheme == "rk4":
            t_start = time.perf_counter()
            e = plain.run(u0, dt)
            return abs(e - e_ref), time.perf_counter() - t_start
        fluid = NavierStokes(grid, T, VISCOSITY, scheme=scheme)
        state = fluid.initial_state(u0)
        t_start = time.perf_counter()
        with np.errstate(all="ignore"):
            for _ in range(int(round(T_END / dt))):
                state, _ = fluid.step(state, None, dt)
            wall = time.perf_counter() - t_start
            e = fluid.report(state, None).kinetic_energy / grid.volume
        return (abs(e - e_ref) if math.isfinite(e) else math.inf), wall

    for scheme in SCHEMES[:3]:  # compile the kernels, plan the transforms
        run(scheme, T_END / 4)
    # the step sequence of each scheme: halve until the error is below FLOOR
    steps: dict[str, list[float]] = {}
    errors: dict[tuple[str, float], float] = {}
    walls: dict[tuple[str, float], list[float]] = {}
    for scheme in SCHEMES:
        dt, seq = dt_max, []
        while True:
            err, wall = run(scheme, dt)
            seq.append(dt)
            errors[(scheme, dt)] = err
            walls[(scheme, dt)] = [wall]
            if (math.isfinite(err) and err < FLOOR) or dt < 1e-3:
                break
            if max_steps is not None and round(2 * T_END / dt) > max_steps:
                break
            dt /= 2
        steps[scheme] = seq
    for _ in range(repeats - 1):
        for i in range(max(len(s) for s in steps.values())):
            for scheme in SCHEMES:
                if i < len(steps[scheme]):
                    dt = steps[scheme][i]
                    walls.setdefault((scheme, dt), []).append(run(scheme, dt)[1])

    h = 2 * math.pi / n
    print(f"Taylor-Green {n}^3, nu = {VISCOSITY}, E(t = 1) = {e_ref:.13f} by the plain RK4 at dt = "
          f"1/{reference_steps} ({ref_wall:.1f} s); wall times: median of {repeats} runs"
          + (f"; no run beyond {max_steps} steps" if max_steps else ""))
    print(f"{'scheme':>7} {'dt':>9} {'CFL':>6} {'|E - E_ref|':>12} {'order':>6} {'wall s':>9}")
    for scheme in SCHEMES:
        prev = None
        for dt in steps[scheme]:
            err, wall = errors[(scheme, dt)], float(np.median(walls[(scheme, dt)]))
            order = f"{math.log2(prev / err):.2f}" if prev and math.isfinite(err) and err > 0 else ""
            shown = f"{err:12.3e}" if math.isfinite(err) else f"{'unstable':>12}"
            print(f"{scheme:>7} {dt:9.5g} {dt / h:6.3f} {shown} {order:>6} {wall:9.3f}")
            prev = err if math.isfinite(err) else None
    print(f"\nwall time [s] to reach |E - E_ref| (log-log interpolated), {n}^3:")
    print(f"{'scheme':>7} " + " ".join(f"{lv:>9.0e}" for lv in LEVELS))
    for scheme in SCHEMES:
        pts = [(errors[(scheme, dt)], float(np.median(walls[(scheme, dt)]))) for dt in steps[scheme]]
        print(f"{scheme:>7} " + " ".join(f"{time_to(lv, pts):9.3f}" for lv in LEVELS))
    sys.stdout.flush()


def main() -> None:
    """Print the machine line, then the time-to-accuracy tables for each grid size."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--effort", default="FFTW_MEASURE")
    p.add_argument("--dt-max", type=float, default=0.2, help="the largest step tried (default 0.2)")
    p.add_argument("--reference-steps", type=int, default=REFERENCE_STEPS,
                   help=f"steps of the plain RK4 reference to t = 1 (default {REFERENCE_STEPS})")
    p.add_argument("--max-steps", type=int, default=None,
                   help="stop halving a scheme's step before a run of more steps (default: no cap)")
    args = p.parse_args()
    print(machine_line(args.threads, args.effort))
    for n in args.sizes:
        measure(n, args.repeats, args.threads, args.effort, args.dt_max, args.reference_steps, args.max_steps)


if __name__ == "__main__":
    main()
