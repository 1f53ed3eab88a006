"""How large a step the phase-field backend takes: alone (energy decay) and on the paper's scene.

Both parts run scenes through the harness (:class:`eulerian_vesicle.run.harness.Study`), one
run directory per step tried, and read each run's ``diagnostics.csv`` (a row at every
step: the interface energy and its terms, the kinetic energy, the area functional).

1. **No fluid** (scene ``ellipsoid_relaxation``).  A prolate spheroid (semi-axes 1.2,
   1.8; ε = 2.5h) relaxes from its tanh profile with both multipliers, ``γ = 1``.
   Without a fluid the dynamics depend on ``γt`` only, so the step is reported as
   ``γΔt``.  For each stabilization ``σ`` of the implicit symbol
   ``c = −γσ(ε/c0)(|k|² + 2/ε²)²``: the largest ``γΔt`` at which the interface energy
   decreases at *every* one of :data:`STEPS` steps (*monotone*), and the largest at which
   the run stays bounded (*stable*: completed, below :data:`RUNAWAY` times its initial
   energy, the guard ``numerics.runaway_factor``).  Method: :func:`_common.bisect`, a
   geometric scan of ``γΔt`` (factor √2) from 1e-3, then bisection between the last
   good and the first failing value to 0.15 % (8 halvings of the log-interval).  Also
   for penalties (``M_A``, with ``M_V = 1e4`` in the implicit symbol), against the
   backend's bound ``½/(γ M_A ⟨S_ε'²⟩)``.
2. **The paper's scene** (``disc_in_jet`` as shipped: 64³, ε = 2.5h = 0.2454, jet 50π,
   penalties ``M_A = M_V = 1e3``, ``γ = 1e-3``, ``ν = 0.1``, fully periodic), made a
   fixed-step scene (``time.cfl`` dropped).  Runs at CFL numbers (of the jet's 50π) from
   0.1 up.  *Stable* = completed over the whole ``t ∈ [0, 0.0257]`` (an explicit step
   that amplifies grid modes by a few per cent per step needs many steps to show it);
   *accurate* = ``G_ε``, ``Ekin`` and ``S_ε`` at ``T_s = 0.0257/6`` and the time
   integral of ``G_ε`` up to ``T_s`` within :data:`ACCURATE` (1 %) of the run at a
   quarter of the smallest step (every step divides ``T_s``: no interpolation).  The
   advective bound ``h/max|u|`` at CFL 1 is ``6.25e-4``; the paper used ``Δt = 3e-7``.

Usage::

    python studies/calibration/phasefield_stability.py --out DIR [--quick] [--skip-scene]

writes ``stability_no_fluid.csv``, ``stability_paper_scene.csv``, ``stability.png`` and
``summary.md`` into ``DIR`` (default ``studies/results/phasefield_stability``), the runs
under ``DIR/runs/``.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # studies/: _common

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    bisect,
    figure,
    floats,
    load,
    markdown_table,
    parse_args,
    run_csv,
    save_figure,
    scene_file,
    write_summary,
)

from eulerian_vesicle.run import Simulation  # noqa: E402
from eulerian_vesicle.run.harness import Study, Variant  # noqa: E402
from eulerian_vesicle.run.scene import SceneWarning  # noqa: E402

#: Steps of each no-fluid run (γt up to 80 γΔt: the relaxation's knee is at γt ≈ 2).
STEPS = 80
#: Relative tolerance of "accurate" on the paper's scene.
ACCURATE = 0.01
#: Energy allowed above the initial one before a run counts as unbounded.
RUNAWAY = 10.0
#: The scan of the no-fluid part: factor, end, and the bisection's tolerance (8 halvings
#: of a √2 interval: 2^(1/512) − 1 = 0.00135).
SCAN_FACTOR, SCAN_STOP, SCAN_TOLERANCE = math.sqrt(2.0), 30.0, 1.5e-3
#: Overrides of every run: a row at every step, no surface measurement, one checkpoint.
QUIET_OUTPUT = ("output.mesh_every=0", "output.ply=false", "output.checkpoint_every=1000000",
                'numerics.planner="FFTW_ESTIMATE"')


def relaxation_variant(n: int, sigma: float, gamma_dt: float, mode: str, area_stiffness: float) -> Variant:
    """Return the no-fluid relaxation at ``γΔt``: ``ellipsoid_relaxation``, the study's shape, γ = 1."""
    ov = [*QUIET_OUTPUT, f"grid.n={n}", "shape.equatorial=1.2", "shape.polar=1.8", "phasefield.mobility=1.0",
          f"phasefield.stabilization={sigma!r}", f"time.dt={gamma_dt!r}", f"time.t_end={STEPS * gamma_dt!r}",
          f"time.output_interval={gamma_dt!r}", f"numerics.runaway_factor={RUNAWAY!r}"]
    if mode == "penalty":
        ov += ['membrane.area.constraint="penalty"', f"membrane.area.stiffness={area_stiffness!r}",
               'membrane.volume.constraint="penalty"', "membrane.volume.stiffness=1e4"]
    return Variant("ellipsoid_relaxation", tuple(ov), {"sigma": sigma, "gamma_dt": gamma_dt, "mode": mode})


def judge_relaxation(row) -> dict:
    """Stable (completed, finite) and monotone (the energy falls at every step) from the run's rows."""
    if row["status"] == "failed" and not str(row.get("error", "")).startswith(
            ("FloatingPointError", "ValueError", "LinAlgError")):  # a crash (a bug), not an instability
        raise RuntimeError(f"run {row['run_dir']} failed: {row.get('error')}")
    energies = floats(run_csv(row), "interface_energy")
    stable = row["status"] == "completed" and bool(energies) and all(math.isfinite(e) for e in energies)
    inc = np.diff(energies) if len(energies) > 1 else np.zeros(0)
    monotone = stable and bool(np.all(inc <= 1e-12 * abs(energies[0])))
    return {"stable": stable, "monotone": monotone,
            "max_increase": float(np.nanmax(inc)) if inc.size else 0.0}


def no_fluid_study(study: Study, n: int, sigmas, stiffnesses) -> list[dict]:
    """Largest monotone and bounded ``γΔt`` per ``σ`` (multipliers) and per ``M_A`` (penalties)."""
    rows = []
    cases = [("multipliers", s, 0.0, 1e-3) for s in sigmas] + [("penalty", 1.0, m, 1e-6) for m in stiffnesses]
    for mode, sigma, m, start in cases:
        cache: dict[float, dict] = {}

        def run(gdt, key, mode=mode, sigma=sigma, m=m, cache=cache):
            if gdt not in cache:
                cache[gdt] = judge_relaxation(study.run([relaxation_variant(n, sigma, gdt, mode, m)])[0])
            return cache[gdt][key]

        t0 = time.perf_counter()
        mono, mono_fail = bisect(lambda g: run(g, "monotone"), start, SCAN_FACTOR, SCAN_TOLERANCE, SCAN_STOP)
        stab, stab_fail = bisect(lambda g: run(g, "stable"), start, SCAN_FACTOR, SCAN_TOLERANCE, SCAN_STOP)
        bound = float("inf")
        if mode == "penalty":
            v = relaxation_variant(n, sigma, start, mode, m)
            sim = Simulation(load(v.scene, v.overrides))
            bound = sim.assembly.coupling.step_bounds(sim.state, 1.0)["backend"]
        rows.append({"mode": mode, "sigma": sigma, "M_A": m, "monotone_gamma_dt": mono,
                     "first_non_monotone": mono_fail, "stable_gamma_dt": stab, "first_unstable": stab_fail,
                     "bound_gamma_dt": bound, "runs": len(cache), "wall_s": time.perf_counter() - t0})
    return rows


def paper_scene_study(study: Study, out: Path, n: int, cfls, t_short: float, t_full: float,
                      width_cells: float | None) -> tuple[list[dict], dict]:
    """Run each CFL to ``t_full`` with a step that divides ``t_short``, and the reference.

    Accuracy at ``t_short`` against the reference run, at a quarter of the smallest CFL
    and run to ``t_short``.
    """
    ov = [*QUIET_OUTPUT, f"grid.n={n}", 'backend.name="phasefield"']
    if width_cells is not None:
        ov.append(f"phasefield.interface_width_cells={width_cells!r}")
    step = [f"time.dt={t_short!r}", f"time.t_end={t_short!r}", f"time.output_interval={t_short!r}"]
    base = scene_file("disc_in_jet", out / "scenes" / f"disc_in_jet_fixed_step_{n}.toml", [*ov, *step],
                      drop=["time.cfl"])
    scene = load(base)
    h = scene.grid.lengths[0] / n
    amplitude = scene.flow.params["amplitude"]
    sim = Simulation(scene)
    bounds = sim.assembly.coupling.step_bounds(sim.state, 1.0)
    info = {"advective_cfl1": bounds["advection"], "backend_bound": bounds["backend"], "h": h,
            "amplitude": amplitude, "raw": dict(scene.raw)}

    def variant(cfl, t_end):
        m = max(1, math.ceil(t_short / (cfl * h / amplitude) - 1e-9))
        dt = t_short / m
        return m, Variant(base, (f"time.dt={dt!r}", f"time.t_end={t_end!r}", f"time.output_interval={dt!r}"),
                          {"cfl": cfl, "dt": dt, "t_end": t_end})

    ref_cfl = min(cfls) / 4
    plan = [(ref_cfl, t_short, True)] + [(c, t_full, False) for c in sorted(cfls)]
    made = [(variant(c, t), ref) for c, t, ref in plan]
    results = study.run([v for (_, v), _ in made])
    rows = []
    for ((m, v), ref), r in zip(made, results):
        d = run_csv(r)
        t, g = floats(d, "t"), floats(d, "energy_bending")
        upto = [k for k in range(len(d)) if int(d[k]["step"]) <= m]
        at = d[upto[-1]] if upto else {}
        finite = [k for k in range(len(d)) if math.isfinite(g[k])]
        reached = bool(upto) and int(at["step"]) == m
        rows.append({
            "cfl": v.label["cfl"], "dt": v.label["dt"], "steps": r["steps"], "t_end": v.label["t_end"],
            "status": r["status"], "t_reached": t[finite[-1]] if finite else 0.0, "reference": ref,
            "G": float(at["energy_bending"]) if reached else math.nan,
            "Ekin": float(at["kinetic_energy"]) if reached else math.nan,
            "S": float(at["area"]) if reached else math.nan,
            "G_integral": (float(np.trapezoid([g[k] for k in upto], [t[k] for k in upto])) if reached
                           else math.nan),
            "G_end": g[-1] if g else math.nan, "wall_s": r["stepping_time_s"],
        })
    ref = rows[0]
    for row in rows[1:]:
        ok = row["status"] == "completed" and math.isfinite(row["G_end"])
        if math.isfinite(row["G"]):
            errs = {k: abs(row[k] / ref[k] - 1) for k in ("G", "Ekin", "S", "G_integral")}
            row.update({f"err_{k}": e for k, e in errs.items()})
            row["accurate"] = ok and max(errs.values()) <= ACCURATE
        else:
            row["accurate"] = False
    return rows, info


def main() -> None:
    """Run both parts and write the CSVs, the figure and the summary."""
    warnings.simplefilter("ignore", SceneWarning)  # the steps tried exceed the bounds on purpose
    args = parse_args(__doc__.splitlines()[0], "studies/results/phasefield_stability",
                      extra=[("--skip-scene", {"action": "store_true", "help": "only the no-fluid part"})])
    out = args.out
    if args.quick:
        n_nf, sigmas, stiffnesses = 16, (1.0, 2.0), (10.0,)
        n_sc, cfls, t_full, width = 32, (0.1, 0.4, 1.6), 0.0257 / 2, 1.25  # the paper's ε at ε/h = 1.25
    else:
        n_nf, sigmas, stiffnesses = 32, (1.0, 1.5, 2.0, 4.0), (10.0, 100.0)
        n_sc, cfls, t_full, width = 64, (0.1, 0.2, 0.3, 0.5, 0.8, 1.2), 0.0257, None
    t_short = t_full / 6
    study = Study(out / "runs", workers=1, quiet=True)  # bisections: one run at a time
    t0 = time.perf_counter()
    nf = no_fluid_study(study, n_nf, sigmas, stiffnesses)
    nf_s = time.perf_counter() - t0
    Study.write_table(nf, out / "stability_no_fluid.csv")
    sc, info = [], {}
    if not args.skip_scene:
        t0 = time.perf_counter()
        sc, info = paper_scene_study(Study(out / "runs", workers=args.workers, quiet=True), out, n_sc, cfls,
                                     t_short, t_full, width)
        sc_s = time.perf_counter() - t0
        Study.write_table(sc, out / "stability_paper_scene.csv")

    fig, axes = figure(1, 2, size=(5.2, 3.8))
    ax = axes[0][0]
    mult = [r for r in nf if r["mode"] == "multipliers"]
    sig = [r["sigma"] for r in mult]
    ax.plot(sig, [r["monotone_gamma_dt"] or np.nan for r in mult], "o-", label="G_ε monotone")
    ax.plot(sig, [r["stable_gamma_dt"] or np.nan for r in mult], "s--", label="bounded")
    ax.set_xlabel("stabilization σ")
    ax.set_ylabel("largest γΔt")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title(f"no fluid, prolate spheroid, {n_nf}³", fontsize=9)
    ax = axes[0][1]
    if sc:
        rows = [r for r in sc if not r["reference"]]
        errors = (("err_G", "G_ε"), ("err_Ekin", "Ekin"), ("err_S", "S_ε"), ("err_G_integral", "∫G_ε dt"))
        for k, lab in errors:
            ax.plot([r["cfl"] for r in rows], [r.get(k, np.nan) for r in rows], "o-", label=lab)
        ax.axhline(ACCURATE, color="k", lw=0.6)
        for r in rows:
            if r["status"] != "completed":
                ax.axvline(r["cfl"], color="r", lw=0.6)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("CFL (Δt·50π/h)")
        ax.set_ylabel("relative error")
        ax.legend(fontsize=7)
        ax.set_title(f"paper's scene, {n_sc}³, errors at t = {t_short:.3g}", fontsize=9)
    save_figure(fig, out / "stability.png")

    sections = [
        "## 1. No fluid: largest γΔt (prolate spheroid, multipliers or penalties)\n\n"
        f"Scene `ellipsoid_relaxation` at {n_nf}³ (spheroid 1.2 × 1.8, γ = 1), ε = 2.5h, {STEPS} steps from "
        f"the tanh profile ({nf_s:.0f} s).  'first ...' is the bisection's upper end: the smallest step "
        "seen to fail; `runs`: the runs each row took.\n\n"
        + markdown_table(nf, ["mode", "sigma", "M_A", "monotone_gamma_dt", "first_non_monotone",
                              "stable_gamma_dt", "first_unstable", "bound_gamma_dt", "runs"])
    ]
    if sc:
        raw = info["raw"]
        pf, mem = raw.get("phasefield", {}), raw.get("membrane", {})
        good = [r for r in sc if not r["reference"] and r["accurate"]]
        stable = [r for r in sc if not r["reference"] and r["status"] == "completed"]
        sections.append(
            "## 2. The paper's scene: largest stable and accurate Δt\n\n"
            f"Scene `disc_in_jet` at {n_sc}³ with a fixed step (ε/h = {pf.get('interface_width_cells')}, "
            f"γ = {pf.get('mobility')}, ν = {raw['fluid']['viscosity']}, M_A = {mem['area']['stiffness']:g}, "
            f"M_V = {mem['volume']['stiffness']:g}).  Stability: each run to t = {t_full:g}; accuracy at "
            f"t = {t_short:.4g} against the run at CFL {sc[0]['cfl']:g} (Δt = {sc[0]['dt']:.3g}).  Advective "
            f"step at CFL 1: {info['advective_cfl1']:.3g}; the backend's own bound at t = 0: "
            f"{info['backend_bound']:.3g} ({sc_s:.0f} s).\n\n"
            + markdown_table(sc, ["cfl", "dt", "steps", "status", "t_reached", "err_G", "err_Ekin", "err_S",
                                  "err_G_integral", "accurate", "G_end", "wall_s"])
            + f"\n\nLargest stable: CFL {max(r['cfl'] for r in stable) if stable else float('nan'):g}; "
            f"largest accurate (all four within {ACCURATE:.0%}): "
            f"CFL {max(r['cfl'] for r in good) if good else float('nan'):g} "
            f"(Δt = {max(r['dt'] for r in good) if good else float('nan'):.3g})."
        )
    write_summary(out, "Phase-field step limits",
                  "python studies/calibration/phasefield_stability.py --out " + str(out)
                  + (" --quick" if args.quick else ""), sections)
    print((out / "summary.md").read_text())


if __name__ == "__main__":
    main()
