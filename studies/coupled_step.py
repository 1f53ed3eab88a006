"""What the energy-stable coupled step costs in accuracy, against the Jacobi step, on the paper's scene.

The phase field on ``disc_in_jet_outflow`` (one grid, default 48³), both values of
``time.coupling`` over the CFL number (the Jacobi step's fluid is ETD3, capped at
CFL 0.23; the energy-stable step has no cap), against the Jacobi step at CFL 0.05
(the reference, same grid: the error is the time discretization's alone):

* the bending energy of the zero level (the common ruler) at ``--t-compare``;
* the time the hole opens (χ 2 → 0) and its error in output intervals;
* the energy ledger's largest residual against the peak dissipation plus zone power;
* the wall time of the stepping.

Run: ``python studies/coupled_step.py --out studies/results/coupled_step [--quick]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import figure, floats, markdown_table, parse_args, save_figure, write_summary  # noqa: E402
from topology import hole_opening  # noqa: E402

from eulerian_vesicle.run.harness import Study, Variant, variant_grid  # noqa: E402

#: The CFL numbers of each coupling (the Jacobi step's ETD3 is stable to 0.2303).
CFLS = {"jacobi": (0.1, 0.2), "energy-stable": (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 4.0)}
#: The reference: the Jacobi step at this CFL number on the same grid.
REFERENCE_CFL = 0.05


def bending_at(row, t_compare: float) -> float:
    """Return the mesh bending energy at the output nearest ``t_compare``."""
    d = Study.diagnostics(row)
    t, e = floats(d, "t"), floats(d, "mesh_bending_energy")
    k = min(range(len(t)), key=lambda i: abs(t[i] - t_compare))
    return e[k] if abs(t[k] - t_compare) < 1e-9 + 0.51 * (t[1] - t[0]) else math.nan


def ledger_share(row) -> float:
    """Return max |ledger residual| over the peak total dissipation plus zone power.

    A power ratio; the phase field's standard is a few per cent.
    """
    d = Study.diagnostics(row)
    power = [v + i + abs(z) for v, i, z in zip(floats(d, "viscous_dissipation"),
                                               floats(d, "interface_dissipation"),
                                               floats(d, "zone_power"))]
    residual = [abs(r) for r in floats(d, "ledger_residual") if math.isfinite(r)]
    return max(residual, default=math.nan) / max(power)


def main() -> None:
    """Run both couplings over the CFL numbers and the reference; write the table, figure and summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/coupled_step",
                      extra=[("--n", {"type": int, "default": 48, "help": "grid (default 48)"}),
                             ("--t-compare", {"type": float, "default": 0.0139,
                                              "help": "time of the bending comparison (default 0.0139)"})])
    if args.quick:
        n, fixed, t_cmp = 24, ["time.t_end=0.003", "time.output_interval=0.0005", "output.ply=false"], 0.0025
    else:
        n, fixed, t_cmp = args.n, ["output.ply=false"], args.t_compare
    scene = "disc_in_jet_outflow"
    base = [*fixed, 'backend.name="phasefield"', f"grid.n={n}"]
    variants: list[Variant] = []
    for coupling, cfls in CFLS.items():
        variants += variant_grid(scene, {"time.coupling": [coupling], "time.cfl": list(cfls)}, fixed=base)
    ref = Variant(scene, (*base, 'time.coupling="jacobi"', f"time.cfl={REFERENCE_CFL}"),
                  {"time.coupling": "jacobi", "time.cfl": REFERENCE_CFL})
    study = Study(args.out, workers=args.workers, scheduler=args.scheduler)
    rows = study.run([*variants, ref])
    ref_row = rows[-1]
    e_ref = bending_at(ref_row, t_cmp)
    hole_ref, _ = hole_opening(ref_row)
    d = Study.diagnostics(ref_row)
    interval = floats(d, "t")[1] - floats(d, "t")[0]
    table = []
    for r in rows:
        ok = r["status"] == "completed"
        e = bending_at(r, t_cmp) if ok else math.nan
        hole, _ = hole_opening(r) if ok else (math.nan, math.nan)
        table.append({
            "coupling": r["time.coupling"], "cfl": r["time.cfl"], "status": r["status"], "steps": r["steps"],
            "bending error": abs(e - e_ref) / abs(e_ref) if ok else math.inf,
            "hole t": hole, "hole shift [outputs]": (hole - hole_ref) / interval if ok else math.nan,
            "ledger share": ledger_share(r) if ok else math.nan,
            "stepping_s": r["stepping_time_s"], "wall_s": r["wall_time_s"],
        })
    Study.write_table(table, args.out / "coupled_step.csv")
    fig, axes = figure(1, 2, size=(5.2, 4.0))
    for k, coupling in enumerate(CFLS):
        pts = [t for t in table[:-1] if t["coupling"] == coupling and math.isfinite(t["bending error"])]
        pts.sort(key=lambda t: t["cfl"])
        if not pts:
            continue
        axes[0][0].loglog([t["cfl"] for t in pts], [max(t["bending error"], 1e-8) for t in pts], "o-",
                          color=f"C{k}", label=coupling)
        axes[0][1].loglog([t["stepping_s"] for t in pts], [max(t["bending error"], 1e-8) for t in pts], "o-",
                          color=f"C{k}", label=coupling)
    for ax, xl in ((axes[0][0], "CFL number"), (axes[0][1], "time stepping [s]")):
        ax.set_xlabel(xl)
        ax.set_ylabel(f"bending error at t = {t_cmp:g}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, args.out / "coupled_step.png")
    sections = [
        f"The phase field on `{scene}` at {n}³; reference: the Jacobi step at CFL {REFERENCE_CFL} on the "
        f"same grid (bending {e_ref:.6g} at t = {t_cmp:g}, hole at t = {hole_ref:.6g}; one output interval = "
        f"{interval:.4g}). 'ledger share': max |ledger residual| over the peak of viscous + interface "
        "dissipation + |zone power|.",
        markdown_table(table, ["coupling", "cfl", "status", "steps", "bending error", "hole t",
                               "hole shift [outputs]", "ledger share", "stepping_s"],
                       {"bending error": ".3g", "hole t": ".5g", "hole shift [outputs]": ".2f",
                        "ledger share": ".3g", "stepping_s": ".1f"}),
        "![bending error against CFL and stepping time](coupled_step.png)",
    ]
    write_summary(args.out, "The energy-stable coupled step against the Jacobi step",
                  "python studies/coupled_step.py --out " + str(args.out)
                  + (" --quick" if args.quick else ""),
                  sections)


if __name__ == "__main__":
    main()
