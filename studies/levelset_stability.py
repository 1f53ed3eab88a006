"""Step limits of the level-set backend: the advective CFL and the explicit bending force.

1. **Transport.**  The spectral transport ``ρ_t = −u·∇ρ`` is stepped by ETD3 with the
   zero symbol, i.e. Adams–Bashforth 3, whose stability region reaches the imaginary
   axis up to ``θ = 0.7236``; with spectral derivatives ``θ = Δt Σ_a |u_a| k_max,a`` and
   ``k_max = (N/2 − 1) 2π/L`` (Nyquist zeroed), so the predicted limit is
   ``cfl = Δt Σ_a max|u_a|/h_a = 0.7236/(π(1 − 2/N))``.  Measured by bisection on a
   uniform flow ``u = (1, 0.6, 0.3)`` (which excites the worst mode ``k_a = ±k_max``
   exactly; a straining flow would steepen ρ until it is unresolved whatever the
   step) carrying a sphere with seeded grid-scale noise: a run is unstable when
   ``max|ρ|`` doubles within :data:`TRANSPORT_STEPS` steps.
2. **Bending.**  The bending force is explicit in the fluid (the Jacobi-coupled ETD3
   step).  A sphere with seeded noise in a fluid at rest, ``ν`` fixed; a run is unstable
   when the kinetic energy at the end of :data:`BENDING_STEPS` steps exceeds 10× its
   maximum over the first tenth (the seeded transient decays in a stable run).  The
   largest stable ``Δt`` is fitted to ``C h^p``.  Theory (:mod:`levelset.backend`): a
   bending wave ``ω² = κk⁵/2`` (``κ = 1/2``) gives ``p = 5/2`` where inertia dominates
   (``νk² ≪ ω``); an overdamped one relaxes at ``κk³/(4ν)``, ``p = 3``.  The constant
   ``C_b = Δt_max ω(k_max)`` calibrates :data:`levelset.backend.BENDING_STABILITY_CONSTANT`.

The backend runs with its defaults (window 3 cells, profile 5 cells, exponential filter
of order 8) except the reinitialization, which a sphere at rest or a translating one
does not need.

Run: ``python studies/levelset_stability.py --out DIR [--quick]``
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
from _common import figure, markdown_table, parse_args, save_figure, write_summary  # noqa: E402

from eulerian_vesicle import shapes  # noqa: E402
from eulerian_vesicle.backend import MembranePhysics  # noqa: E402
from eulerian_vesicle.coupling import Coupling  # noqa: E402
from eulerian_vesicle.fft import make_transform  # noqa: E402
from eulerian_vesicle.fluid import make_fluid  # noqa: E402
from eulerian_vesicle.grid import Grid  # noqa: E402
from levelset.backend import LevelSetBackend  # noqa: E402

#: AB3's reach on the imaginary axis: the root of ``|g(iθ)| = 1`` (Hairer–Wanner).
AB3_IMAGINARY_LIMIT = 0.7236
TRANSPORT_STEPS = 400
BENDING_STEPS = 400
NOISE = 1e-4
RADIUS = 1.5
UNIFORM_FLOW = (1.0, 0.6, 0.3)


def _transform(n: int):
    return make_transform((n, n, n), threads=1, planner_effort="FFTW_ESTIMATE")


def _noisy_sphere(backend: LevelSetBackend, grid: Grid, seed: int = 3):
    x, y, z = grid.coords
    rng = np.random.default_rng(seed)
    state = backend.initialize(shapes.sphere(x, y, z, RADIUS))
    return backend.from_indicator(state.rho + NOISE * rng.standard_normal(grid.shape))


def _guarded(stable):
    """Wrap ``stable(x)``: a run that overflows counts as unstable.

    NaN geometry or non-finite fields raise inside the step; the floating-point
    warnings of a blow-up are silenced.
    """

    def run(x):
        with np.errstate(all="ignore"):
            try:
                return bool(stable(x))
            except (FloatingPointError, ValueError, np.linalg.LinAlgError):
                return False

    return run


def bisect(stable, lo: float, hi: float, rel_tol: float = 0.03) -> tuple[float, float]:
    """Return ``(largest stable, smallest unstable)`` in ``[lo, hi]``.

    ``stable(lo)`` is assumed; ``hi`` is doubled until unstable.
    """
    stable = _guarded(stable)
    while stable(hi):
        lo, hi = hi, 2 * hi
    while hi / lo > 1 + rel_tol:
        mid = math.sqrt(lo * hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def transport_is_stable(n: int, cfl: float, steps: int = TRANSPORT_STEPS) -> bool:
    """Translate a noisy sphere at ``cfl`` for ``steps`` steps; False if ``max|ρ|`` doubles."""
    grid = Grid.cube(n)
    T = _transform(n)
    backend = LevelSetBackend(grid, T, MembranePhysics(), reinitialize_every=0)
    u = np.stack([np.full(grid.shape, c) for c in UNIFORM_FLOW])
    rate = sum(float(np.max(np.abs(u[a]))) / h for a, h in enumerate(grid.spacing))
    dt = cfl / rate
    state = _noisy_sphere(backend, grid)
    top = float(np.max(np.abs(state.rho)))
    for _ in range(steps):
        state = backend.advance(state, u, dt)
        peak = float(np.max(np.abs(state.rho)))
        if not math.isfinite(peak) or peak > 2 * top:
            return False
    return True


def measure_cfl(n: int, steps: int) -> dict:
    """Bisect the largest stable transport CFL at ``N = n`` (1 % apart)."""
    t0 = time.perf_counter()
    lo, hi = bisect(lambda c: transport_is_stable(n, c, steps), 0.1, 0.3, rel_tol=0.01)
    predicted = AB3_IMAGINARY_LIMIT / (math.pi * (1 - 2 / n))
    return {
        "n": n,
        "cfl_stable": lo,
        "cfl_unstable": hi,
        "cfl_predicted": predicted,
        "seconds": time.perf_counter() - t0,
    }


def bending_is_stable(n: int, viscosity: float, dt: float, steps: int = BENDING_STEPS) -> bool:
    """Run a noisy sphere in a fluid at rest; False if ``Ekin`` grows 10x past the transient."""
    grid = Grid.cube(n)
    T = _transform(n)
    backend = LevelSetBackend(grid, T, MembranePhysics(), reinitialize_every=0)
    fluid = make_fluid("navier-stokes", grid, T, viscosity)
    coupling = Coupling(fluid, backend)
    state = coupling.initial_state(fluid.initial_state(None), _noisy_sphere(backend, grid))
    early = 0.0
    for k in range(steps):
        state, record = coupling.step(state, dt)
        e = record.kinetic_energy
        if not math.isfinite(e):
            return False
        if k < steps // 10:
            early = max(early, e)
        elif e > 10 * early and e > 1e-300:
            return False
    return True


def measure_bending(n: int, viscosity: float, steps: int) -> dict:
    """Bisect the largest stable ``Δt`` of the coupled bending force at ``N = n`` (3 % apart)."""
    grid = Grid.cube(n)
    backend = LevelSetBackend(grid, _transform(n), MembranePhysics(), reinitialize_every=0)
    omega = backend.bending_frequency()
    bound = backend.max_stable_dt(_noisy_sphere(backend, grid), np.zeros((3, *grid.shape)))
    t0 = time.perf_counter()
    lo, hi = bisect(lambda dt: bending_is_stable(n, viscosity, dt, steps), 0.5 * bound, 2 * bound)
    k = grid.max_resolved_wavenumber()
    return {
        "n": n,
        "viscosity": viscosity,
        "h": grid.spacing[0],
        "k_max": k,
        "dt_stable": lo,
        "dt_unstable": hi,
        "backend_bound": bound,
        "C_b": lo * omega,
        "nu_k2_over_omega": viscosity * k * k / omega,
        "seconds": time.perf_counter() - t0,
    }


def fitted_exponent(h, dt) -> float:
    """Return the least-squares slope of ``log dt`` against ``log h``."""
    return float(np.polyfit(np.log(h), np.log(dt), 1)[0])


def main() -> int:
    """Measure both limits, write the CSV, the figure and ``summary.md``."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/levelset_stability")
    quick = args.quick
    cfl_ns = (16, 24) if quick else (16, 24, 32)
    bend = {0.1: (16, 24) if quick else (16, 24, 32, 48), 10.0: (16, 24) if quick else (16, 24, 32)}
    transport_steps = 150 if quick else TRANSPORT_STEPS
    bending_steps = 150 if quick else BENDING_STEPS

    cfl_rows = [measure_cfl(n, transport_steps) for n in cfl_ns]
    bend_rows = []
    for nu, ns in bend.items():
        for n in ns:
            bend_rows.append(measure_bending(n, nu, bending_steps))
            print(bend_rows[-1], flush=True)

    import csv

    with open(args.out / "levelset_stability.csv", "w", newline="") as fh:
        cols = sorted({k for r in bend_rows for k in r} | {"kind"})
        w = csv.DictWriter(
            fh,
            fieldnames=["kind", *[c for c in cols if c != "kind"]]
            + ["cfl_stable", "cfl_unstable", "cfl_predicted"],
        )
        for r in cfl_rows:
            w.writerow({"kind": "transport", **r})
        for r in bend_rows:
            w.writerow({"kind": "bending", **r})

    fig, axes = figure(1, 2)
    ax = axes[0, 0]
    ax.plot([r["n"] for r in cfl_rows], [r["cfl_stable"] for r in cfl_rows], "o-", label="measured (stable)")
    ax.plot(
        [r["n"] for r in cfl_rows],
        [r["cfl_predicted"] for r in cfl_rows],
        "k--",
        label="AB3: 0.7236/(π(1−2/N))",
    )
    ax.set_xlabel("N")
    ax.set_ylabel("largest stable CFL")
    ax.legend()
    ax = axes[0, 1]
    exponents, k_exponents = {}, {}
    for nu in bend:
        sel = [r for r in bend_rows if r["viscosity"] == nu]
        h = np.array([r["h"] for r in sel])
        dt = np.array([r["dt_stable"] for r in sel])
        exponents[nu] = fitted_exponent(h, dt)
        k_exponents[nu] = -fitted_exponent(np.array([r["k_max"] for r in sel]), dt)
        ax.loglog(h, dt, "o-", label=f"ν = {nu:g}: Δt ∝ h^{exponents[nu]:.2f}")
        ax.loglog(h, [r["backend_bound"] for r in sel], "k:", lw=1)
    ax.set_xlabel("h")
    ax.set_ylabel("largest stable Δt (bending)")
    ax.legend()
    save_figure(fig, args.out / "levelset_stability.png")

    command = f"python studies/levelset_stability.py --out {args.out}" + (" --quick" if quick else "")
    sections = [
        __doc__.split("Run:")[0].strip(),
        "## Transport CFL\n\n"
        + markdown_table(cfl_rows, ["n", "cfl_stable", "cfl_unstable", "cfl_predicted", "seconds"]),
        "## Bending\n\n"
        + markdown_table(
            bend_rows,
            [
                "n",
                "viscosity",
                "h",
                "k_max",
                "dt_stable",
                "dt_unstable",
                "backend_bound",
                "C_b",
                "nu_k2_over_omega",
                "seconds",
            ],
        ),
        "Fitted exponents p of Δt_max ∝ h^p: "
        + ", ".join(f"ν = {nu:g}: p = {p:.2f}" for nu, p in exponents.items())
        + ".  Against the largest dealiased wavenumber, Δt_max ∝ k_max^−q: "
        + ", ".join(f"ν = {nu:g}: q = {q:.2f}" for nu, q in k_exponents.items())
        + " (k_max = ⌈(2/3)(N/2) − 1⌉ steps unevenly with N; theory q = 5/2 inertial, 3 overdamped).",
        "Smallest measured C_b = Δt_max ω(k_max): " + f"{min(r['C_b'] for r in bend_rows):.3f}",
    ]
    write_summary(args.out, "Level-set step limits", command, sections)
    print("\n\n".join(sections[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
