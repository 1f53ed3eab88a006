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

Both run scenes through the harness (:class:`eulerian_vesicle.run.harness.Study`), one run
directory per step tried: the noisy sphere is a ``shape.kind = "file"`` signed distance
(the sphere's plus seeded noise, :data:`NOISE`) that the study writes; the uniform flow
is the prescribed ``jet`` with a vanishing ``sharpness`` (``u = (0, 0, 1)`` to 1e-8),
the transport's ``max|ρ|`` is read from the fields the run writes at each of its 10
outputs (``output.fields_every``), the kinetic energy from ``diagnostics.csv`` (a row at
every step).  The backend runs with its defaults (window 3 cells, profile 5 cells,
exponential filter of order 8) except the reinitialization, which a sphere at rest or a
translating one does not need, and the bending stabilization, off by default here
(``--bending-stabilization``): the constants are those of the explicit step.  Both
limits come from :func:`_common.bisect` (a scan up by a factor 2, then bisection), the
exponents from :func:`_common.fitted_exponent`.

Run: ``python studies/calibration/levelset_stability.py --out DIR [--quick]``
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # studies/: _common

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    bisect,
    figure,
    fitted_exponent,
    floats,
    load,
    markdown_table,
    parse_args,
    read_vti,
    run_csv,
    save_figure,
    write_summary,
)

from eulerian_vesicle.model import shapes  # noqa: E402
from eulerian_vesicle.numerics.grid import Grid  # noqa: E402
from eulerian_vesicle.run import Simulation  # noqa: E402
from eulerian_vesicle.run.harness import Study, Variant  # noqa: E402
from eulerian_vesicle.run.scene import SceneWarning  # noqa: E402
from eulerian_vesicle.storage import atomic_write_text  # noqa: E402

#: AB3's reach on the imaginary axis: the root of ``|g(iθ)| = 1`` (Hairer–Wanner).
AB3_IMAGINARY_LIMIT = 0.7236
TRANSPORT_STEPS = 400
BENDING_STEPS = 400
NOISE = 1e-4
RADIUS = 1.5
#: The uniform flow: the prescribed jet ``u_z = A exp(−s(x² + y²))`` with ``s`` this small.
UNIFORM_SPEED, UNIFORM_SHARPNESS = 1.0, 1e-9
#: The bending stabilization of the runs (``levelset.bending_stabilization``; ``--bending-stabilization``).
STABILIZATION = "none"


def _noisy_sphere_file(n: int, folder: Path, seed: int = 3) -> Path:
    """Write the signed distance of the sphere plus seeded noise (``shape.kind = "file"``)."""
    path = folder / f"noisy_sphere_{n}.npz"
    if not path.exists():
        grid = Grid.cube(n)
        x, y, z = grid.coords
        d = np.broadcast_to(shapes.sphere(x, y, z, RADIUS), grid.shape)
        d = d + NOISE * np.random.default_rng(seed).standard_normal(grid.shape)
        folder.mkdir(parents=True, exist_ok=True)
        np.savez(path, field=d)  # the array a file shape holds is named 'field'
    return path


def _scene(folder: Path, name: str, n: int, fluid: dict, flow: dict, output: dict) -> str:
    """Write a fixed-step scene of the noisy sphere with the level set; return its path."""
    import tomli_w

    doc = {
        "name": name,
        "description": "levelset_stability: a noisy sphere (studies/calibration/levelset_stability.py)",
        "grid": {"n": n},
        "time": {"t_end": 1.0, "dt": 1.0},  # each variant overrides them
        "fluid": fluid, "flow": flow,
        "shape": {"kind": "file", "path": str(_noisy_sphere_file(n, folder).resolve()), "field": "distance"},
        "backend": {"name": "levelset"},
        "levelset": {"reinitialize_every": 0, "bending_stabilization": STABILIZATION},
        "output": {"mesh_every": 0, "ply": False, "checkpoint_every": 1000000, **output},
        "numerics": {"planner": "FFTW_ESTIMATE", "threads": 1},
    }
    path = folder / f"{name}_{n}_{STABILIZATION}.toml"
    atomic_write_text(path, tomli_w.dumps(doc))
    return str(path)


def _clock(dt: float, steps: int, every: int) -> tuple[str, ...]:
    return (f"time.dt={dt!r}", f"time.t_end={steps * dt!r}", f"time.output_interval={every * dt!r}")


def _work(out: Path | None) -> Path:
    return Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="levelset_stability-"))


#: Errors inside a run that mean it went unstable (NaN geometry, non-finite fields).
UNSTABLE_ERRORS = ("FloatingPointError", "ValueError", "LinAlgError")


def _checked(row: dict) -> dict:
    """Return ``row``; stop the study at a run that crashed for another reason than an instability.

    A run that raised one of :data:`UNSTABLE_ERRORS` inside a step (status "failed") counts
    as unstable, as a blow-up does.
    """
    if row["status"] == "failed" and not str(row.get("error", "")).startswith(UNSTABLE_ERRORS):
        raise RuntimeError(f"run {row['run_dir']} failed: {row.get('error')}")
    return row


def transport_is_stable(study: Study, scene: str, n: int, cfl: float, steps: int = TRANSPORT_STEPS) -> bool:
    """Translate a noisy sphere at ``cfl`` for ``steps`` steps.

    False if ``max|ρ|`` doubles (at any of the 10 outputs) or the run does not complete.
    """
    h = 2 * math.pi / n
    dt = cfl * h / UNIFORM_SPEED
    every = max(1, steps // 10)
    row = _checked(study.run([Variant(scene, _clock(dt, steps, every), {"cfl": cfl})])[0])
    if row["status"] != "completed":
        return False
    fields = sorted((Path(row["run_dir"]) / "fields").glob("fields_*.vti"))
    peaks = [float(np.max(np.abs(read_vti(f)[1]["indicator"]))) for f in fields]
    return bool(peaks) and all(math.isfinite(p) and p <= 2 * peaks[0] for p in peaks)


def measure_cfl(n: int, steps: int, out: Path | None = None) -> dict:
    """Bisect the largest stable transport CFL at ``N = n`` (1 % apart)."""
    work = _work(out)
    scene = _scene(work / "scenes", "levelset_transport", n, {"model": "prescribed"},
                   {"kind": "jet", "amplitude": UNIFORM_SPEED, "sharpness": UNIFORM_SHARPNESS},
                   {"fields_every": 1})
    study = Study(work / "runs", workers=1, quiet=True)
    t0 = time.perf_counter()
    lo, hi = bisect(lambda c: transport_is_stable(study, scene, n, c, steps), 0.1, 2.0, rel_tol=0.01)
    predicted = AB3_IMAGINARY_LIMIT / (math.pi * (1 - 2 / n))
    return {"n": n, "cfl_stable": lo, "cfl_unstable": hi, "cfl_predicted": predicted,
            "seconds": time.perf_counter() - t0}


def bending_is_stable(study: Study, scene: str, dt: float, steps: int = BENDING_STEPS) -> bool:
    """Run a noisy sphere in a fluid at rest.

    False if ``Ekin`` grows 10x past the transient (its maximum over the first tenth of
    the steps) or the run does not complete.
    """
    row = _checked(study.run([Variant(scene, _clock(dt, steps, 1), {"dt": dt})])[0])
    if row["status"] != "completed":
        return False
    d = run_csv(row)
    step, e = floats(d, "step"), floats(d, "kinetic_energy")
    if not all(math.isfinite(v) for v in e):
        return False
    early = max((v for s, v in zip(step, e) if s < steps // 10), default=0.0)
    return not any(v > 10 * early and v > 1e-300 for s, v in zip(step, e) if s >= steps // 10)


def measure_bending(n: int, viscosity: float, steps: int, out: Path | None = None) -> dict:
    """Bisect the largest stable ``Δt`` of the coupled bending force at ``N = n`` (3 % apart)."""
    work = _work(out)
    scene = _scene(work / "scenes", f"levelset_bending_nu{viscosity:g}", n,
                   {"model": "navier-stokes", "viscosity": viscosity}, {"kind": "zero"}, {})
    sim = Simulation(load(scene))
    omega = sim.assembly.backend.bending_frequency()
    bound = sim.assembly.coupling.step_bounds(sim.state, 1.0)["backend"]
    study = Study(work / "runs", workers=1, quiet=True)
    t0 = time.perf_counter()
    lo, hi = bisect(lambda dt: bending_is_stable(study, scene, dt, steps), 0.5 * bound, 2.0, rel_tol=0.03)
    k = sim.assembly.grid.max_resolved_wavenumber()
    return {
        "n": n,
        "viscosity": viscosity,
        "h": sim.assembly.grid.spacing[0],
        "k_max": k,
        "dt_stable": lo,
        "dt_unstable": hi,
        "backend_bound": bound,
        "C_b": lo * omega if lo is not None else math.nan,
        "nu_k2_over_omega": viscosity * k * k / omega,
        "seconds": time.perf_counter() - t0,
    }


def main() -> int:
    """Measure both limits, write the CSV, the figure and ``summary.md``."""
    warnings.simplefilter("ignore", SceneWarning)  # the steps tried exceed the bounds on purpose
    global STABILIZATION
    args = parse_args(__doc__.splitlines()[0], "studies/results/levelset_stability",
                      extra=[("--bending-stabilization",
                              {"default": STABILIZATION,
                               "help": "levelset.bending_stabilization of the runs "
                                       f"(default {STABILIZATION!r})"})])
    STABILIZATION = args.bending_stabilization
    quick = args.quick
    cfl_ns = (16, 24) if quick else (16, 24, 32)
    bend = {0.1: (16, 24) if quick else (16, 24, 32, 48), 10.0: (16, 24) if quick else (16, 24, 32)}
    transport_steps = 150 if quick else TRANSPORT_STEPS
    bending_steps = 150 if quick else BENDING_STEPS

    cfl_rows = [measure_cfl(n, transport_steps, args.out) for n in cfl_ns]
    bend_rows = []
    for nu, ns in bend.items():
        for n in ns:
            bend_rows.append(measure_bending(n, nu, bending_steps, args.out))
            print(bend_rows[-1], flush=True)

    table = [{"kind": "transport", **r} for r in cfl_rows] + [{"kind": "bending", **r} for r in bend_rows]
    Study.write_table(table, args.out / "levelset_stability.csv")

    fig, axes = figure(1, 2)
    ax = axes[0, 0]
    ax.plot([r["n"] for r in cfl_rows], [r["cfl_stable"] or math.nan for r in cfl_rows], "o-",
            label="measured (stable)")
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
        dt = np.array([r["dt_stable"] or math.nan for r in sel])
        exponents[nu] = fitted_exponent(h, dt)
        k_exponents[nu] = -fitted_exponent(np.array([r["k_max"] for r in sel]), dt)
        ax.loglog(h, dt, "o-", label=f"ν = {nu:g}: Δt ∝ h^{exponents[nu]:.2f}")
        ax.loglog(h, [r["backend_bound"] for r in sel], "k:", lw=1)
    ax.set_xlabel("h")
    ax.set_ylabel("largest stable Δt (bending)")
    ax.legend()
    save_figure(fig, args.out / "levelset_stability.png")

    command = (f"python studies/calibration/levelset_stability.py --out {args.out}"
               + (" --quick" if quick else "")
               + (f" --bending-stabilization {STABILIZATION}" if STABILIZATION != "none" else ""))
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
        "Smallest measured C_b = Δt_max ω(k_max): " + f"{min(r['C_b'] for r in bend_rows):.3f}"
        + f" (bending stabilization: {STABILIZATION}).",
    ]
    write_summary(args.out, "Level-set step limits", command, sections)
    print("\n\n".join(sections[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
