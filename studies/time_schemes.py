"""The time schemes side by side: the largest stable step and what a step costs in accuracy.

1. **Taylor–Green** (fluid only, 32³, ν = 0.01): the largest stable fixed
   step of each fluid scheme (``etd3``, ``etdrk4``) over :data:`TG_STEPS` steps from the
   flow perturbed at every mode, as a CFL number
   ``Δt max|u_a| / h``, against the imaginary-axis bound of ``timestepping.MAX_CFL``.
2. **The paper's scene** (``disc_in_jet_outflow``, ``--n``, default 32³, to
   ``--t-stable``): the largest fixed step that completes without a blow-up, for each
   composition of the coupled step — the phase field's SAV step with the Jacobi
   coupling (fluid ETD3, the default; fluid ETDRK4), its ETD2 scheme in the coupled
   ETDRK4 step, the energy-stable coupling, and the level set with fluid ETD3 / ETDRK4.
   The jet sets ``max|u| = 50π``.
3. **Cost against accuracy** on the same scene: each composition at 0.8 × its largest
   stable step to the paper's t = 0.0257, every output measured; the bending energy of
   the zero level at ``--t-compare`` and the hole's opening time against the same
   backend's default composition at a quarter of its largest stable step; stepping wall
   time.

Steps are fixed (``time.dt``) so that the limit measured is the scheme's, not the
controller's; ``time.output_interval`` is the run's length in part 2.

Run: ``python studies/time_schemes.py --out studies/results/time_schemes [--quick]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import bisect, figure, floats, markdown_table, parse_args, save_figure, write_summary  # noqa: E402
from topology import hole_opening  # noqa: E402

from eulerian_vesicle.numerics.timestepping import MAX_CFL  # noqa: E402
from eulerian_vesicle.run.harness import Study, Variant  # noqa: E402

#: The compositions of the coupled step compared on the paper's scene: label → overrides.
COMPOSITIONS = {
    "phase field SAV, Jacobi, fluid ETD3 (default)": ['backend.name="phasefield"'],
    "phase field SAV, Jacobi, fluid ETDRK4": ['backend.name="phasefield"', 'time.scheme="etdrk4"'],
    "phase field ETD2, staged ETDRK4": ['backend.name="phasefield"', 'time.scheme="etdrk4"',
                                       'phasefield.scheme="etd2"'],
    "phase field SAV, energy-stable": ['backend.name="phasefield"', 'time.coupling="energy-stable"'],
    "level set, fluid ETD3": ['backend.name="levelset"'],
    "level set, staged ETDRK4": ['backend.name="levelset"', 'time.scheme="etdrk4"'],
}
#: Steps of a Taylor–Green stability probe (an unstable mode grows by |g|^steps).
TG_STEPS = 200
#: A stability probe on the paper's scene takes at least this many steps (the largest
#: step probed is ``t_stable`` over it; a composition stable there is reported as "≥").
MIN_STABILITY_STEPS = 5
#: The jet's speed (the scene's amplitude, 50π): the CFL number of a fixed step.
JET_SPEED = 50 * math.pi
#: A run is taken at this fraction of its composition's largest stable step (part 3).
STEP_FRACTION = 0.8
#: The reference of part 3: the default composition at this fraction of its largest stable step.
REFERENCE_FRACTION = 0.25


def backend_of(label: str) -> str:
    """Return the backend of a composition (``COMPOSITIONS[label]``'s ``backend.name``)."""
    return next(v.split("=", 1)[1].strip('"') for v in COMPOSITIONS[label] if v.startswith("backend.name="))


def fixed_step_scene(name: str, out: Path) -> Path:
    """Write the shipped scene ``name`` without its ``time.cfl`` beside the study's results; return its path.

    A fixed-step scene: the overrides then give ``time.dt``.
    """
    import tomllib

    import tomli_w

    from eulerian_vesicle.run.scene import resolve_scene_path
    from eulerian_vesicle.storage import atomic_write_text

    doc = tomllib.loads(resolve_scene_path(name).read_text())
    doc["time"].pop("cfl", None)
    doc["time"]["dt"] = 1e-4  # replaced by every variant
    doc["name"] = f"{name}_fixed_step"
    path = out / f"{name}_fixed_step.toml"
    atomic_write_text(path, tomli_w.dumps(doc))
    return path


def taylor_green_limit(scheme: str, n: int, quick: bool) -> float:
    """Return the largest stable fixed step (CFL number) of the fluid alone on Taylor–Green."""
    from eulerian_vesicle.model.fluid import NavierStokes
    from eulerian_vesicle.numerics.fft import make_transform
    from eulerian_vesicle.numerics.grid import Grid

    grid = Grid.cube(n)
    T = make_transform(grid.shape, threads=1, planner_effort="FFTW_ESTIMATE")
    x, y, z = grid.coords
    u0 = np.stack(np.broadcast_arrays(np.sin(x) * np.cos(y) * np.cos(z), -np.cos(x) * np.sin(y) * np.cos(z),
                                      0 * z))
    h = grid.spacing[0]
    # a perturbation at every resolved mode (1e-6 of the flow) for an instability to grow from
    noise = 1e-6 * np.random.default_rng(0).standard_normal(u0.shape)
    steps = 60 if quick else TG_STEPS

    def stable(cfl: float) -> bool:
        dt = cfl * h  # max|u_a| = 1
        fluid = NavierStokes(grid, T, 0.01, scheme=scheme)
        state = fluid.initial_state(u0 + noise)
        e0 = fluid.report(state, None).kinetic_energy
        for _ in range(steps):
            state, _ = fluid.step(state, None, dt)
        e = fluid.report(state, None).kinetic_energy
        return math.isfinite(e) and e <= e0

    good, _ = bisect(stable, 0.1, factor=1.5, rel_tol=0.02, stop=4.0)
    return math.nan if good is None else good


def main() -> None:
    """Run the three parts: Taylor–Green, stability and cost against accuracy on the paper's scene.

    Writes the table, the figure and the summary under ``--out``.
    """
    args = parse_args(__doc__.splitlines()[0], "studies/results/time_schemes",
                      extra=[("--n", {"type": int, "default": 32,
                                      "help": "grid of parts 2 and 3 (default 32)"}),
                             ("--t-stable", {"type": float, "default": 0.01,
                                             "help": "length of the stability runs (default 0.01)"}),
                             ("--t-compare", {"type": float, "default": 0.0139,
                                              "help": "time of the bending comparison (default 0.0139)"}),
                             ("--backends", {"nargs": "+", "default": ["phasefield", "levelset"],
                                             "help": "the backends whose compositions run (default both)"})])
    compositions = {k: v for k, v in COMPOSITIONS.items()
                    if any(f'backend.name="{b}"' in v for b in args.backends)}
    n = 24 if args.quick else args.n
    t_stable = 0.002 if args.quick else args.t_stable
    t_end = 0.003 if args.quick else 0.0257
    t_cmp = 0.0025 if args.quick else args.t_compare
    scene = str(fixed_step_scene("disc_in_jet_outflow", args.out))
    h = 2 * math.pi / n
    # 1. Taylor–Green
    tg_rows = []
    for scheme in ("etd3", "etdrk4"):
        cfl = taylor_green_limit(scheme, 16 if args.quick else 32, args.quick)
        tg_rows.append({"scheme": scheme, "largest stable CFL": cfl,
                        "imaginary-axis bound": MAX_CFL[scheme], "ratio": cfl / MAX_CFL[scheme]})
    # 2. the paper's scene: largest stable fixed step per composition
    probe = Study(args.out / "stability", workers=1, quiet=True)
    base = [f"grid.n={n}", f"time.t_end={t_stable!r}", f"time.output_interval={t_stable!r}",
            "output.mesh_every=0", "output.ply=false"]

    def runs(label: str, steps: int) -> dict:
        dt = t_stable / steps
        ov = base + compositions[label] + [f"time.dt={dt!r}"]
        return probe.run([Variant(scene, tuple(ov), {"composition": label, "steps": steps})])[0]

    limits, capped = {}, {}
    for label in compositions:
        # bisect on the step through the number of steps (dt = t_stable/steps, a whole number)
        def stable(dt: float, label=label) -> bool:
            return runs(label, max(1, math.ceil(t_stable / dt)))["status"] == "completed"

        good, bad = bisect(stable, 2e-5, factor=2.0, rel_tol=0.1, stop=t_stable / MIN_STABILITY_STEPS)
        limits[label] = math.nan if good is None else t_stable / max(1, math.ceil(t_stable / good))
        capped[label] = bad is None
    stab_rows = [{"composition": k, "largest stable dt": v, "CFL": v * JET_SPEED / h,
                  "limit": "≥ (stable at every step probed)" if capped[k] else "bisected"}
                 for k, v in limits.items()]
    # 3. cost against accuracy at STEP_FRACTION of each limit
    study = Study(args.out, workers=args.workers, scheduler=args.scheduler)
    out_every = (t_end / 60) if not args.quick else 0.0005

    def variant(label: str, dt: float, tag: str) -> Variant:
        steps = max(1, math.ceil(t_end / dt))
        dt = t_end / steps
        k = max(1, round(out_every / dt))
        ov = [f"grid.n={n}", "output.ply=false", *compositions[label], f"time.t_end={t_end!r}",
              f"time.dt={dt!r}", f"time.output_interval={k * dt!r}"]
        return Variant(scene, tuple(ov), {"composition": label, "tag": tag, "dt": dt})

    # each backend against its own default composition at a fraction of its largest stable
    # step: the two models' energies differ (F = 2E per level, a diffuse against a sharp surface)
    defaults = {backend_of(k): k for k in reversed(list(compositions))}
    vs = [variant(k, STEP_FRACTION * v, "run") for k, v in limits.items() if math.isfinite(v)]
    ref_vs = {b: variant(k, REFERENCE_FRACTION * limits[k], "reference") for b, k in defaults.items()
              if math.isfinite(limits[k])}
    rows = study.run([*vs, *ref_vs.values()])
    refs = {}
    for b, r in zip(ref_vs, rows[len(vs):]):
        d = Study.diagnostics(r)
        e_ref = float(np.interp(t_cmp, floats(d, "t"), floats(d, "mesh_bending_energy")))
        refs[b] = (e_ref, hole_opening(r)[0])
    acc_rows = []
    for r in rows[:len(vs)]:
        ok = r["status"] == "completed"
        e_ref, hole_ref = refs.get(backend_of(r["composition"]), (math.nan, math.nan))
        dd = Study.diagnostics(r)
        e = float(np.interp(t_cmp, floats(dd, "t"), floats(dd, "mesh_bending_energy"))) if ok else math.nan
        hole, _ = hole_opening(r) if ok else (math.nan, 0)
        acc_rows.append({"composition": r["composition"], "dt": r["dt"], "status": r["status"],
                         "steps": r["steps"],
                         "bending error": abs(e - e_ref) / abs(e_ref) if ok else math.inf, "hole t": hole,
                         "hole t error": abs(hole - hole_ref) if ok else math.nan,
                         "stepping_s": r["stepping_time_s"]})
    Study.write_table(tg_rows + stab_rows + acc_rows, args.out / "time_schemes.csv")
    fig, axes = figure(1, 1, size=(6.4, 4.2))
    for k, row in enumerate(acc_rows):
        if math.isfinite(row["bending error"]):
            axes[0][0].loglog([row["stepping_s"]], [max(row["bending error"], 1e-6)], "o", color=f"C{k}",
                              label=row["composition"])
    axes[0][0].set_xlabel("time stepping [s]")
    axes[0][0].set_ylabel(f"bending error at t = {t_cmp:g}")
    axes[0][0].grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=6)
    save_figure(fig, args.out / "time_schemes.png")
    sections = [
        "## Taylor–Green: the fluid's schemes\n\n" + markdown_table(
            tg_rows, ["scheme", "largest stable CFL", "imaginary-axis bound", "ratio"]),
        f"## The paper's scene at {n}³: the largest stable fixed step (runs to t = {t_stable:g})\n\n"
        + markdown_table(stab_rows, ["composition", "largest stable dt", "CFL", "limit"],
                         {"largest stable dt": ".3g", "CFL": ".3g"}),
        f"## Cost against accuracy at {STEP_FRACTION} × each largest stable step (to t = {t_end:g})\n\n"
        f"Reference: each backend's default composition (its first above) at {REFERENCE_FRACTION} × its "
        "largest stable step ("
        + "; ".join(f"{b}: bending {e:.6g} at t = {t_cmp:g}, hole at t = {hole:.6g}"
                    for b, (e, hole) in refs.items())
        + ").\n\n"
        + markdown_table(acc_rows, ["composition", "dt", "status", "steps", "bending error", "hole t",
                                    "hole t error", "stepping_s"],
                         {"dt": ".3g", "bending error": ".3g", "hole t": ".5g",
                          "hole t error": ".3g", "stepping_s": ".1f"}),
        "![bending error against stepping time](time_schemes.png)",
    ]
    write_summary(args.out, "The time schemes: largest stable step and cost against accuracy",
                  "python studies/time_schemes.py --out " + str(args.out)
                  + (" --quick" if args.quick else ""), sections)


if __name__ == "__main__":
    main()
