"""Energy-law study: both backends, the paper's scene and a relaxation scene.

* Energy components and the ledger residual over time on the paper's disc in a jet
  (``disc_in_jet_outflow`` by default, or ``--scene disc_in_jet``) for each backend —
  the residual is ``ΔE/Δt`` plus the dissipation over the step
  (``eulerian_vesicle.model.ledger``): the discrete energy law (2.18) / (5.4).
* The residual's order in Δt on a relaxation in a viscous fluid (``ellipsoid_relaxation``
  with Navier–Stokes, ν = 1, fixed Δt halved three times): the largest |residual| after the
  start-up steps, against Δt.

Run: ``python studies/energy_law.py --out studies/results/energy_law [--quick]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    available_backends,
    figure,
    floats,
    markdown_table,
    parse_args,
    save_figure,
    write_summary,
)

from eulerian_vesicle.run.harness import Study, variant_grid  # noqa: E402


def main() -> None:
    """Run the paper's scene and the relaxation's Δt series per backend; write figures, tables, summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/energy_law",
                      extra=[("--paper-t-end", {"type": float,
                                                "help": "end time of the paper's scene (default 0.0257)"}),
                             ("--scene", {"default": "disc_in_jet_outflow",
                                          "help": "the paper's scene: disc_in_jet_outflow (default, its z "
                                                  "boundary as an outflow zone, booked in the ledger) or "
                                                  "disc_in_jet (periodic)"})])
    backends = available_backends()
    study = Study(args.out, workers=args.workers, scheduler=args.scheduler)
    if args.quick:
        paper_fixed = ["grid.n=24", "time.t_end=0.003", "time.output_interval=0.0005", "output.ply=false"]
        relax_fixed = ["grid.n=16", "time.t_end=0.08", "time.output_interval=0.02"]
        dts = [0.004, 0.002, 0.001]
    else:
        paper_fixed = ["output.ply=false"] + ([f"time.t_end={args.paper_t_end}"] if args.paper_t_end else [])
        relax_fixed = ["grid.n=32", "time.t_end=0.4", "time.output_interval=0.05"]
        dts = [0.01, 0.005, 0.0025, 0.00125]
    # the mobility the recorded results used (the shipped scene's own is set for its no-fluid
    # relaxation)
    relax_fixed += ['fluid.model="navier-stokes"', "fluid.viscosity=1.0",
                    "numerics.planner=\"FFTW_ESTIMATE\"", "phasefield.mobility=0.01"]
    paper = study.run(variant_grid(args.scene, {"backend.name": backends}, fixed=paper_fixed))
    relax = study.run(variant_grid("ellipsoid_relaxation", {"backend.name": backends, "time.dt": dts},
                                   fixed=relax_fixed))
    if "levelset" in backends:
        # The level set's upkeep (reinitialization, and the projection that holds its
        # "multipliers" constraints) moves ρ without flow; booked exactly, but at the
        # corrected level.  Off, the ledger shows the order of the step alone.
        off = study.run(variant_grid("ellipsoid_relaxation", {"backend.name": ["levelset"], "time.dt": dts},
                                     fixed=[*relax_fixed, "levelset.reinitialize_every=0",
                                            'membrane.area.constraint="off"',
                                            'membrane.volume.constraint="off"']))
        relax += [{**r, "backend.name": "levelset, upkeep off"} for r in off]
        # the coupled ETDRK4 step (docs/levelset.md, section 5): its upkeep booked as exact
        # jumps plus the stages' quadrature of the constraints' work
        staged = study.run(variant_grid("ellipsoid_relaxation",
                                        {"backend.name": ["levelset"], "time.dt": dts},
                                        fixed=[*relax_fixed, 'time.scheme="etdrk4"']))
        relax += [{**r, "backend.name": "levelset, staged ETDRK4"} for r in staged]

    # 1. time series on the paper's scene
    fig, axes = figure(2, len(backends), size=(5.2, 3.4))
    series_rows = []
    for j, (b, row) in enumerate(zip(backends, paper)):
        d = Study.diagnostics(row)
        t = floats(d, "t")
        ax = axes[0][j]
        ek, ei = floats(d, "kinetic_energy"), floats(d, "interface_energy")
        ax.plot(t, ek, label="E_kin")
        ax.plot(t, ei, label="E_interface")
        ax.plot(t, np.add(ek, ei), "k--", label="total")
        ax.set_title(f"{b}: {args.scene} ({row['status']})")
        ax.set_xlabel("t")
        ax.legend(fontsize=7)
        ax = axes[1][j]
        res = np.abs(floats(d, "ledger_residual"))
        diss = np.add(floats(d, "viscous_dissipation"), floats(d, "interface_dissipation"))
        ax.semilogy(t, res, "o-", ms=3, label="|ledger residual|")
        ax.semilogy(t, diss, label="dissipation rate")
        ax.set_xlabel("t")
        ax.legend(fontsize=7)
        finite = res[np.isfinite(res)]
        series_rows.append({"backend": b, "status": row["status"], "steps": row["steps"],
                            "max abs residual": float(finite.max()) if finite.size else math.nan,
                            "max dissipation": float(np.nanmax(diss)),
                            "E0": (ek[0] + ei[0]), "E_end": (ek[-1] + ei[-1]),
                            "max zone power": float(np.nanmax(np.abs(floats(d, "zone_power") + [0.0]))),
                            "wall_s": row["wall_time_s"]})
    save_figure(fig, args.out / "energy_paper_scene.png")

    # 2. residual order in Δt
    order_rows = []
    fig2, axes2 = figure(1, 1)
    for b in dict.fromkeys(r["backend.name"] for r in relax):
        sub = [r for r in relax if r["backend.name"] == b]
        worst = []
        for r in sub:
            d = Study.diagnostics(r)
            res = np.abs(floats(d, "ledger_residual")[2:])  # rows after the start-up steps
            worst.append(float(np.nanmax(res)) if res.size else math.nan)
        rates = [math.log2(a / c) if a > 0 and c > 0 else math.nan for a, c in zip(worst, worst[1:])]
        for r, w in zip(sub, worst):
            order_rows.append({"backend": b, "dt": r["time.dt"], "max abs residual": w,
                               "status": r["status"]})
        for k, rate in enumerate(rates):
            order_rows[-len(sub) + k + 1]["rate"] = rate
        axes2[0][0].loglog([r["time.dt"] for r in sub], worst, "o-", label=b)
    dt_arr = np.array(dts)
    if order_rows and np.isfinite(order_rows[0]["max abs residual"]):
        axes2[0][0].loglog(dt_arr, order_rows[0]["max abs residual"] * (dt_arr / dt_arr[0]) ** 2, "k:",
                           label="Δt²")
    axes2[0][0].set_xlabel("Δt")
    axes2[0][0].set_ylabel("max |ledger residual| after start-up")
    axes2[0][0].legend()
    axes2[0][0].grid(True, which="both", alpha=0.3)
    save_figure(fig2, args.out / "residual_order.png")
    Study.write_table(paper + relax, args.out / "energy_law.csv")
    Study.write_table(order_rows, args.out / "residual_order.csv")
    sections = [
        "## The paper's scene\n\n" + markdown_table(series_rows, list(series_rows[0]),
                                                     {"max abs residual": ".3e", "max dissipation": ".3e",
                                                      "max zone power": ".3e"}),
        "## Ledger residual against Δt (relaxation in a viscous fluid)\n\n" + markdown_table(
            order_rows, ["backend", "dt", "max abs residual", "rate", "status"],
            {"max abs residual": ".3e", "rate": ".2f"}),
        "Orders expected: the phase field's default SAV step is first order; the level set's Jacobi "
        "step (ETD3 fluid, AB3 transport) with the trapezoidal ledger second order, its start-up steps "
        "(exponential Euler, then ETD2) excluded; the coupled ETDRK4 step, whose ledger is the stages' "
        "own quadrature, fourth.  The level set's upkeep: in the Jacobi step a reinitialization is "
        "booked exactly and the projection that holds its 'multipliers' constraints as its work by the "
        "trapezoidal rule (docs/levelset.md, section 3); in the staged step both are exact jumps plus "
        "the constraints' work integrated by the stages (section 5).  'levelset, upkeep off' is the "
        "Jacobi relaxation with no reinitialization and no constraints: the order of the step alone.",
        "Figures: `energy_paper_scene.png`, `residual_order.png`; data: `energy_law.csv`, "
        "`residual_order.csv`.",
    ]
    write_summary(args.out, "Energy laws of both backends",
                  "python studies/energy_law.py " + " ".join(sys.argv[1:]), sections)


if __name__ == "__main__":
    main()
