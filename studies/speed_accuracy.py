"""Speed against accuracy: what each backend's error costs, on the paper's scene.

For each backend, over N, ε/h (phase field), the time scheme (``--schemes``: the Jacobi
step's ETD3, the coupled ETDRK4 step; :data:`SCHEMES`) and the CFL number up to each
scheme's largest stable one, the errors against the finest run of the same backend (the
default scheme at CFL 0.1):

* bending energy of the zero level (the common ruler, ``mesh_bending_energy``) at the
  comparison time ``--t-compare`` (default 0.0139, a snapshot of the paper's: from
  t ≈ 0.017 on, the finger's tip is sharper than the grids can measure — the 96³
  reference's mesh energy jumps 25 → 143 → 101 between outputs, a 64³ run's goes
  negative — and after the hole it jumps with the topology; the opening time has its
  own error below);
* drift of the membrane area and enclosed volume from t = 0 to the comparison time
  (mesh, relative);
* the time at which the hole opens (χ 2 → 0), when both runs open it;

against wall time and peak memory.  Outputs the Pareto front of each backend (error
vs wall time) in one figure and the cheapest setting that reaches 1 %, 5 % and 10 %.

With ``--stabilization`` the study measures instead what the level set's bending
stabilization costs in accuracy at the steps it makes stable (:func:`stabilization_cost`).
On the paper's scene it costs nothing: advection, not bending, sets every step there
(``benchmarks/README.md``, ``bench_levelset.py --bounds``), and below the unstabilized
bound the stabilization is the identity.  So the cost is measured where bending sets
the step: the ellipsoid relaxation in a viscous fluid.

Run: ``python studies/speed_accuracy.py --out studies/results/speed_accuracy [--quick]``,
``python studies/speed_accuracy.py --stabilization --out studies/results/speed_accuracy_stabilization``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    available_backends,
    figure,
    floats,
    markdown_table,
    parse_args,
    save_figure,
    write_summary,
)
from topology import hole_opening  # noqa: E402

from eulerian_vesicle.run.harness import Study, Variant, variant_grid  # noqa: E402
from eulerian_vesicle.run.scene import load_scene  # noqa: E402

LEVELS = (0.01, 0.05, 0.10)
#: The time schemes compared (``time.scheme``), each at CFL numbers up to its largest
#: stable one, and the keys a backend needs with it: ``etd3`` is every backend's default
#: (the Jacobi step; CFL ≤ 0.2303), ``etdrk4`` the coupled ETDRK4 step (CFL ≤ 0.9003),
#: which the phase field takes with its ETD2 scheme (its SAV step keeps an
#: Adams–Bashforth-3 transport, ``docs/coupling.md``).
SCHEMES = {
    "etd3": {"cfl": [0.1, 0.2], "quick_cfl": [0.2], "with": {}},
    "etdrk4": {"cfl": [0.4, 0.8], "quick_cfl": [0.8],
               "with": {"phasefield": {"phasefield.scheme": ["etd2"]}}},
}
#: Outputs of the short run that measures a variant's peak memory in a fresh process.
MEMORY_PROBE_OUTPUTS = 3


def at_time(t, values, t_compare: float) -> float:
    """Return ``values`` interpolated linearly to ``t_compare`` over its finite samples.

    NaN when the run did not reach it.
    """
    pts = [(a, b) for a, b in zip(t, values) if math.isfinite(a) and math.isfinite(b)]
    if not pts or pts[-1][0] < t_compare - 1e-12 or pts[0][0] > t_compare:
        return math.nan
    ts, vs = zip(*pts)
    return float(np.interp(t_compare, ts, vs))


def end_metrics(row, t_compare: float) -> dict:
    """Return a run's mesh bending energy at ``t_compare``, its area and volume drifts, its hole time.

    The drifts are relative, from t = 0 to ``t_compare``; the hole time is that of
    :func:`topology.hole_opening`.
    """
    d = Study.diagnostics(row)
    t = floats(d, "t")
    eb = at_time(t, floats(d, "mesh_bending_energy"), t_compare)
    area = [at_time(t, floats(d, "mesh_area"), tc) for tc in (0.0, t_compare)]
    vol = [at_time(t, floats(d, "mesh_volume"), tc) for tc in (0.0, t_compare)]
    return {
        "bending_end": eb,
        "area_drift": (area[1] - area[0]) / area[0],
        "volume_drift": (vol[1] - vol[0]) / vol[0],
        "hole_t": hole_opening(row)[0],
    }


def hole_time_error(t_run: float, t_ref: float) -> float:
    """Return the relative error of the opening time (∞ or NaN when a run does not open the hole).

    ∞ when only one of the two runs opens the hole (the run got the topology wrong), NaN
    when neither does (nothing to compare).
    """
    if math.isfinite(t_run) and math.isfinite(t_ref):
        return abs(t_run - t_ref) / t_ref
    return math.inf if math.isfinite(t_run) or math.isfinite(t_ref) else math.nan


def cheapest_per_level(table, backend: str, key: str, scheme: str | None = None) -> list[dict]:
    """Return, for each of :data:`LEVELS`, the cheapest run of ``backend`` that reaches it.

    The cheapest is the run with the least stepping time whose ``key`` error is at most
    that level ("not reached" when none is); among the runs of ``scheme`` only, if given.
    """
    out = []
    for level in LEVELS:
        ok = [t for t in table if t["backend"] == backend and t[key] <= level
              and (scheme is None or t["scheme"] == scheme)]
        c = min(ok, key=lambda t: t["stepping_s"]) if ok else None
        out.append({"backend": backend, "error ≤": f"{level:.0%}", **(
            {"scheme": c["scheme"], "N": c["N"], "eps/h": c["eps/h"], "cfl": c["cfl"],
             "stepping_s": c["stepping_s"], "wall_s": c["wall_s"], "error": c[key]}
            if c else {"scheme": scheme or "", "N": "not reached"})})
    return out


def verdict(cheapest: list[dict], label: str) -> str:
    """Return, per error level, which backend reaches it for less stepping time (and with which scheme)."""
    lines = []
    for level in LEVELS:
        tag = f"{level:.0%}"
        rows = [r for r in cheapest if r["error ≤"] == tag and r["N"] != "not reached"]
        if not rows:
            lines.append(f"- {label} ≤ {tag}: neither backend reaches it.")
            continue
        rows.sort(key=lambda r: r["stepping_s"])
        best = rows[0]
        what = f"{best['backend']} ({best['scheme']}, N = {best['N']}, {best['stepping_s']:.1f} s)"
        if len(rows) == 1:
            lines.append(f"- {label} ≤ {tag}: only the {what} reaches it.")
        else:
            other = rows[1]
            lines.append(f"- {label} ≤ {tag}: the {what} is cheaper than the {other['backend']} "
                         f"({other['scheme']}, N = {other['N']}, {other['stepping_s']:.1f} s), "
                         f"{other['stepping_s'] / best['stepping_s']:.1f}×.")
    return "\n".join(lines)


def pareto(points):
    """Points (cost, error, row) not dominated in both."""
    front, best = [], math.inf
    for c, e, r in sorted(points, key=lambda p: (p[0], p[1])):
        if e < best:
            front.append((c, e, r))
            best = e
    return front


#: The relaxation of :func:`stabilization_cost`: the prolate ellipsoid (``ellipsoid_relaxation``)
#: in a Navier–Stokes fluid of viscosity 1 from rest, both constraints held by multipliers
#: (the area's tension in the force), the level set's Jacobi step at a fixed Δt; the same
#: fluid as ``bench_levelset.py --stability``, whose largest stable steps at 32³ are
#: 0.0096 without and 0.182 with the stabilization.
STABILIZATION_SCENE = ("ellipsoid_relaxation",
                       ['fluid.model="navier-stokes"', "fluid.viscosity=1.0", 'flow.kind="zero"',
                        'backend.name="levelset"', "time.output_interval=0.24", "output.ply=false"])
#: Fixed steps of :func:`stabilization_cost` (all divide the output interval): without the
#: stabilization up to just below its stable step; with it up to two thirds of its own.
STABILIZATION_STEPS = {"none": (0.0024, 0.0048, 0.008), "smereka": (0.008, 0.016, 0.024, 0.048, 0.08, 0.12)}


def stabilization_cost(args) -> None:
    """Measure the stabilized level set's shape error at the larger steps it allows, against a small step.

    Each run relaxes to ``t = 0.96`` (``--quick``: 0.24 at 24³); the reference is the
    unstabilized run at the smallest step (four times below its stable step, where the
    stabilization would be the identity anyway).  Errors at the end, from the common
    ruler: the mesh bending energy relative to how far the reference relaxed,
    ``|E − E_ref| / |E_ref(0) − E_ref|``, and relative to ``E_ref``; the mesh area and
    volume relative to the reference's.  Cost: the stepping time.
    """
    n, t_end = (24, 0.24) if args.quick else (args.stabilization_n, 0.96)
    scene, base = STABILIZATION_SCENE
    fixed = [*base, f"grid.n={n}", f"time.t_end={t_end}"]
    variants = [Variant(scene, (*fixed, f'levelset.bending_stabilization="{stab}"', f"time.dt={dt!r}"),
                        {"stabilization": stab, "dt": dt})
                for stab, steps in STABILIZATION_STEPS.items() for dt in steps]
    rows = Study(args.out, workers=args.workers, scheduler=args.scheduler).run(variants)
    ref = next(r for r, v in zip(rows, variants) if v.label == {"stabilization": "none", "dt": 0.0024})

    def ends(row):
        d = Study.diagnostics(row)
        t = floats(d, "t")
        return {k: (at_time(t, floats(d, k), 0.0), at_time(t, floats(d, k), t_end))
                for k in ("mesh_bending_energy", "mesh_area", "mesh_volume")}

    r_ends = ends(ref)
    e0, e_ref = r_ends["mesh_bending_energy"]
    table = []
    for row, v in zip(rows, variants):
        ok = row["status"] == "completed"
        m = ends(row) if ok else None
        e = m["mesh_bending_energy"][1] if ok else math.nan
        table.append({"stabilization": v.label["stabilization"], "dt": v.label["dt"], "status": row["status"],
                      "steps": row.get("steps", ""),
                      "bending error / relaxation": abs(e - e_ref) / abs(e0 - e_ref) if ok else math.inf,
                      "bending error": abs(e - e_ref) / abs(e_ref) if ok else math.inf,
                      "area error": abs(m["mesh_area"][1] / r_ends["mesh_area"][1] - 1) if ok else math.inf,
                      "volume error": (abs(m["mesh_volume"][1] / r_ends["mesh_volume"][1] - 1)
                                       if ok else math.inf),
                      "stepping_s": row["stepping_time_s"]})
    Study.write_table(table, args.out / "stabilization.csv")
    fig, axes = figure(1, 1, size=(5.2, 4.0))
    ax = axes[0][0]
    for k, stab in enumerate(STABILIZATION_STEPS):
        key = "bending error / relaxation"
        mine = [t for t in table
                if t["stabilization"] == stab and math.isfinite(t[key]) and t["dt"] != 0.0024]
        ax.loglog([t["stepping_s"] for t in mine], [max(t[key], 1e-12) for t in mine],
                  "o-", color=f"C{k}", label=f"bending stabilization: {stab}")
        for t in mine:
            ax.annotate(f"Δt={t['dt']:g}", (t["stepping_s"], max(t["bending error / relaxation"], 1e-12)),
                        fontsize=6)
    ax.set_xlabel("time stepping [s]")
    ax.set_ylabel("|E - E_ref| / |E_ref(0) - E_ref| at the end")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, args.out / "stabilization.png")
    fastest = {stab: min((t for t in table if t["stabilization"] == stab and t["status"] == "completed"),
                         key=lambda t: t["stepping_s"]) for stab in STABILIZATION_STEPS}
    none, smer = fastest["none"], fastest["smereka"]
    sections = [
        f"The level set's ellipsoid relaxation at {n}³ (ν = 1, both constraints held, the Jacobi step, "
        f"fixed Δt) to t = {t_end:g}; reference: no stabilization at Δt = 0.0024. The bending energy "
        f"relaxes from {e0:.6g} to {e_ref:.6g} in the reference.",
        "## Verdict (computed from the table below)\n\n"
        f"- The largest step run without the stabilization, Δt = {none['dt']:g}: "
        f"{none['stepping_s']:.1f} s, bending error {none['bending error / relaxation']:.2e} "
        "of the relaxation.\n"
        f"- The largest step run with it, Δt = {smer['dt']:g}: {smer['stepping_s']:.1f} s "
        f"({none['stepping_s'] / smer['stepping_s']:.1f}× less), bending error "
        f"{smer['bending error / relaxation']:.2e} of the relaxation.",
        "## All runs\n\n" + markdown_table(table, ["stabilization", "dt", "status", "steps",
                                                    "bending error / relaxation", "bending error",
                                                    "area error", "volume error", "stepping_s"],
                                           {"bending error / relaxation": ".2e", "bending error": ".2e",
                                            "area error": ".2e", "volume error": ".2e", "stepping_s": ".1f"}),
        "Figure: `stabilization.png`; data: `stabilization.csv`.",
    ]
    write_summary(args.out, "The accuracy cost of the level set's bending stabilization",
                  "python studies/speed_accuracy.py " + " ".join(sys.argv[1:]), sections)


def main() -> None:
    """Run every backend's variants, references and memory probes; write the table, figure, summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/speed_accuracy",
                      extra=[("--backends", {"nargs": "+", "help": "default: every available backend"}),
                             ("--t-compare", {"type": float, "default": 0.0139,
                                              "help": "time of the energy and drift comparison "
                                                      "(default 0.0139)"}),
                             ("--t-end", {"type": float, "help": "end time (default the scene's 0.0257)"}),
                             ("--sizes", {"type": int, "nargs": "+", "help": "grids (default 32 48 64)"}),
                             ("--levelset-sizes", {"type": int, "nargs": "+",
                                                   "help": "the level set's grids (default --sizes)"}),
                             ("--finest", {"type": int, "help": "the reference grid (default 96)"}),
                             ("--levelset-finest", {"type": int,
                                                    "help": "the level set's reference grid "
                                                            "(default --finest)"}),
                             ("--scene", {"default": "disc_in_jet_outflow",
                                          "help": "the scene (default: the paper's, with its z boundary)"}),
                             ("--schemes", {"nargs": "+", "choices": list(SCHEMES), "default": list(SCHEMES),
                                            "help": "the time schemes (default: all)"}),
                             ("--stabilization", {"action": "store_true",
                                                  "help": "the accuracy cost of the level set's bending "
                                                          "stabilization instead (a relaxation)"}),
                             ("--stabilization-n", {"type": int, "default": 32,
                                                    "help": "its grid (default 32)"})])
    if args.stabilization:
        stabilization_cost(args)
        return
    backends = args.backends or available_backends()
    if args.quick:
        sizes, finest, widths = [24], 32, [2.5]  # the files and every column, not a front
        fixed = ["time.t_end=0.003", "time.output_interval=0.0005", "output.ply=false"]
        t_cmp = 0.0025
    else:
        sizes, finest, widths = args.sizes or [32, 48, 64], args.finest or 96, [2.0, 2.5, 3.0]
        fixed = ["output.ply=false"] + ([f"time.t_end={args.t_end}"] if args.t_end else [])
        t_cmp = args.t_compare
    study = Study(args.out, workers=args.workers, scheduler=args.scheduler)
    variants: list[Variant] = []
    for b in backends:
        ns = args.levelset_sizes if (b == "levelset" and args.levelset_sizes and not args.quick) else sizes
        for scheme in args.schemes:
            spec = SCHEMES[scheme]
            axes = {"backend.name": [b], "grid.n": ns, "time.scheme": [scheme],
                    "time.cfl": spec["quick_cfl" if args.quick else "cfl"], **spec["with"].get(b, {})}
            if b == "phasefield":
                axes["phasefield.interface_width_cells"] = widths
            variants += variant_grid(args.scene, axes, fixed=fixed)
    finest_of = {b: (args.levelset_finest if b == "levelset" and args.levelset_finest and not args.quick
                     else finest)
                 for b in backends}
    refs = {b: Variant(args.scene,
                       tuple(fixed) + (f'backend.name="{b}"', f"grid.n={finest_of[b]}", 'time.scheme="etd3"',
                                       "time.cfl=0.1"),
                       {"backend.name": b, "grid.n": finest_of[b], "time.cfl": 0.1}) for b in backends}
    rows = study.run(variants + list(refs.values()))
    ref_rows = {b: rows[len(variants) + k] for k, b in enumerate(backends)}
    # Memory: each variant again for its first MEMORY_PROBE_OUTPUTS outputs (surface
    # measurements included), each in a fresh process, so that its peak resident set is
    # its own (a long run's figure can carry the heap an earlier run left in its worker).
    probe = Study(args.out / "memory_probe", workers=args.workers, quiet=True)
    probe_t = MEMORY_PROBE_OUTPUTS * load_scene(args.scene, overrides=list(fixed)).time.output_interval
    probe_rows = probe.run([Variant(v.scene, (*v.overrides, f"time.t_end={probe_t!r}"), v.label)
                            for v in variants])
    table = []
    for r, pr in zip(rows[: len(variants)], probe_rows):
        b = r["backend.name"]
        m, ref = end_metrics(r, t_cmp), end_metrics(ref_rows[b], t_cmp)
        err_e = (abs(m["bending_end"] - ref["bending_end"]) / abs(ref["bending_end"])
                 if r["status"] == "completed" else math.inf)
        err_t = hole_time_error(m["hole_t"], ref["hole_t"])
        err_shape = max(err_e, abs(m["area_drift"] - ref["area_drift"]),
                        abs(m["volume_drift"] - ref["volume_drift"]))
        err = max(err_shape, 0.0 if math.isnan(err_t) else err_t)
        table.append({"backend": b, "scheme": r["time.scheme"], "N": r["grid.n"],
                      "eps/h": r.get("phasefield.interface_width_cells", ""),
                      "cfl": r["time.cfl"], "status": r["status"], "bending error": err_e,
                      "area drift": m["area_drift"], "volume drift": m["volume_drift"], "hole t": m["hole_t"],
                      "hole t error": err_t,
                      "error": err if r["status"] == "completed" else math.inf,
                      "shape error": err_shape if r["status"] == "completed" else math.inf,
                      "wall_s": r["wall_time_s"],
                      "stepping_s": r["stepping_time_s"],
                      "peak MiB": pr["peak_memory_bytes"] / 2**20})
    Study.write_table(table, args.out / "speed_accuracy.csv")
    fig, axes = figure(1, 2, size=(5.2, 4.0))
    cheapest, cheapest_shape = [], []
    per_scheme = []
    for b in backends:
        cheapest += cheapest_per_level(table, b, "error")
        cheapest_shape += cheapest_per_level(table, b, "shape error")
        for scheme in args.schemes:
            per_scheme += cheapest_per_level(table, b, "error", scheme)
        pts = [(t["stepping_s"], t["error"], t) for t in table
               if t["backend"] == b and math.isfinite(t["error"])]
        if not pts:
            continue
        color = f"C{backends.index(b)}"
        for scheme, marker in zip(args.schemes, "os^v"):
            mine = [p for p in pts if p[2]["scheme"] == scheme]
            axes[0][0].loglog([p[0] for p in mine], [max(p[1], 1e-12) for p in mine], marker, alpha=0.4,
                              color=color, label=f"{b}, {scheme}")
        front = pareto(pts)
        axes[0][0].loglog([p[0] for p in front], [max(p[1], 1e-12) for p in front], "-", lw=2, color=color,
                          label=f"{b}: Pareto front")
        axes[0][1].loglog([p[2]["peak MiB"] for p in pts], [max(p[1], 1e-12) for p in pts], "o", color=color,
                          label=b)
    for ax, xl in ((axes[0][0], "time stepping [s]"), (axes[0][1], "peak memory [MiB]")):
        ax.set_xlabel(xl)
        ax.set_ylabel("error against the finest run")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, args.out / "pareto.png")
    sections = [
        "Reference: the finest run of each backend ("
        + ", ".join(f"{b} N = {n}" for b, n in finest_of.items())
        + f", CFL 0.1).  Error = the largest of the bending-energy error and the area and volume drift "
        f"differences at t = {t_cmp:g}, and the hole-time error.  Cost: the wall time of the time stepping "
        "(`stepping_s`; the surface measurements, the same ruler for both backends, are in `wall_s` "
        "only), "
        + (f"{args.workers} runs side by side, one FFT thread each." if args.workers > 1
           else "one run at a time.")
        + "  Peak memory: the peak resident set of the same variant run for its first "
        f"{MEMORY_PROBE_OUTPUTS} outputs (surface measurements included) in a fresh process, "
        "interpreter and libraries included.",
        "## Verdict (computed from the tables below)\n\n" + verdict(cheapest, "error")
        + "\n" + verdict(cheapest_shape, "shape error") + "\n\nBoth backends' Pareto fronts are on one "
        "figure (`pareto.png`, one marker per time scheme).",
        "## Cheapest setting per error level\n\n"
        + markdown_table(cheapest, ["backend", "error ≤", "scheme", "N", "eps/h", "cfl", "stepping_s",
                                    "wall_s", "error"],
                         {"stepping_s": ".1f", "wall_s": ".1f", "error": ".2e"}),
        "## Cheapest setting per error level and time scheme (`time.scheme`; etdrk4 = the coupled "
        "ETDRK4 step)\n\n"
        + markdown_table(per_scheme, ["backend", "scheme", "error ≤", "N", "eps/h", "cfl", "stepping_s",
                                      "wall_s", "error"],
                         {"stepping_s": ".1f", "wall_s": ".1f", "error": ".2e"}),
        "## Cheapest setting per error level, shape only (bending energy, area and volume drift; no hole "
        "time)\n\n"
        + markdown_table(cheapest_shape, ["backend", "error ≤", "scheme", "N", "eps/h", "cfl", "stepping_s",
                                          "wall_s", "error"],
                         {"stepping_s": ".1f", "wall_s": ".1f", "error": ".2e"}),
        "## All runs\n\n" + markdown_table(table, ["backend", "scheme", "N", "eps/h", "cfl", "status",
                                                    "bending error",
                                                    "area drift", "volume drift", "hole t", "hole t error",
                                                    "stepping_s", "wall_s", "peak MiB"],
                                           {"bending error": ".2e", "area drift": "+.2e",
                                            "volume drift": "+.2e", "hole t": ".5f", "hole t error": ".2e",
                                            "stepping_s": ".1f", "wall_s": ".1f", "peak MiB": ".0f"}),
        "Figure: `pareto.png`; data: `speed_accuracy.csv`.",
    ]
    write_summary(args.out, "Speed against accuracy",
                  "python studies/speed_accuracy.py " + " ".join(sys.argv[1:]), sections)


if __name__ == "__main__":
    main()
