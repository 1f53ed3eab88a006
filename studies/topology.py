"""Topology study: the paper's disc in a jet on both backends, its χ, genus and hole opening over N.

χ and genus over time and the time at which the jet opens the hole (χ: 2 → 0), over N.

The event time is bracketed by two outputs (``previous_t``, ``t``]; the study reports
the bracket's midpoint and half-width, and the differences between successive grids,
to say whether the opening time converges.  (At fixed ε/h the phase field's interface
narrows with h, so its sequence tests the joint limit h, ε → 0.)

The default scene is ``disc_in_jet_outflow`` (the paper's Dirichlet boundary in z as an
outflow zone): fully periodic (``--scene disc_in_jet``) the hole does not open by
t = 0.0257.

Run: ``python studies/topology.py --out studies/results/topology [--quick] [--sizes …]
[--backends …] [--scene …]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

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

from eulerian_vesicle.run.harness import Study, variant_grid  # noqa: E402
from eulerian_vesicle.storage import read_csv  # noqa: E402

#: The table's column of χ changes; ``*`` marks a change seen while the surface was
#: thinner than its backend resolves (``docs/run_directory.md``, ``events.csv``).
CHANGES = "χ changes (t: before→after; * under-resolved)"


def hole_opening(row) -> tuple[float, float]:
    """(midpoint, half-width) of the first χ 2 → 0 event, NaN if none."""
    d = Study.diagnostics(row)
    chi = floats(d, "euler_characteristic")
    t = floats(d, "t")
    for k in range(1, len(chi)):
        if chi[k - 1] == 2 and chi[k] <= 0:
            return 0.5 * (t[k] + t[k - 1]), 0.5 * (t[k] - t[k - 1])
    return math.nan, math.nan


def resolved_cells(row) -> float:
    """Return the backend's resolved width in cells (from ``events.csv``; NaN if never reported)."""
    path = Path(row["run_dir"]) / "events.csv"
    events = read_csv(path) if path.exists() else []
    return next((float(e["resolved_cells"]) for e in events if e.get("resolved_cells")), math.nan)


def chi_changes(row) -> list[tuple[float, int, int, bool]]:
    """Return every change of χ between successive outputs: (t, χ before, χ after, under-resolved).

    A change is *under-resolved* when the thinnest feature (inside or outside) at the
    output that shows it is below the backend's resolved width: a change the grid, not
    the membrane, may have made.
    """
    d = Study.diagnostics(row)
    chi = floats(d, "euler_characteristic")
    t = floats(d, "t")
    thin = [min(a, b) for a, b in zip(floats(d, "thinnest_inside_cells"),
                                      floats(d, "thinnest_outside_cells"))]
    width = resolved_cells(row)
    return [(t[k], int(chi[k - 1]), int(chi[k]), bool(thin[k] < width)) for k in range(1, len(chi))
            if math.isfinite(chi[k - 1] + chi[k]) and chi[k] != chi[k - 1]]


def main() -> None:
    """Run the disc in a jet per backend and grid; write the χ/genus figure, the tables and the summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/topology",
                      extra=[("--sizes", {"type": int, "nargs": "+", "help": "grids (default 64 96 128)"}),
                             ("--t-end", {"type": float, "help": "end time (default the scene's 0.0257)"}),
                             ("--backends", {"nargs": "+", "help": "default: every available backend"}),
                             ("--levelset-sizes", {"type": int, "nargs": "+",
                                                   "help": "grids for the level set (default: --sizes); its "
                                                           "fragmenting runs slow to Δt ~ 1e-5"}),
                             ("--fixed-eps", {"action": "store_true",
                                              "help": "keep the phase field's ε = 0.2454 (ε/h = 2.5 N/64) "
                                                      "instead of ε/h = 2.5: the same diffuse model on every "
                                                      "grid"}),
                             ("--scene", {"default": "disc_in_jet_outflow",
                                          "help": "disc_in_jet_outflow (default: the paper's z boundary, the "
                                                  "hole opens) or disc_in_jet (fully periodic)"})])
    backends = args.backends or available_backends()
    sizes = [24, 32] if args.quick else (args.sizes or [64, 96, 128])
    fixed = ["output.ply=false"] + (["time.t_end=0.004", "time.output_interval=0.0005"] if args.quick else [])
    if args.t_end and not args.quick:
        fixed.append(f"time.t_end={args.t_end}")
    study = Study(args.out, workers=args.workers, scheduler=args.scheduler)
    variants = []
    for b in backends:
        ns = args.levelset_sizes if (b == "levelset" and args.levelset_sizes and not args.quick) else sizes
        if b == "phasefield" and args.fixed_eps:
            for n in ns:  # ε = 2.5 h(64) = 0.2454, the paper's
                variants += variant_grid(args.scene, {"backend.name": [b], "grid.n": [n]},
                                         fixed=fixed + [f"phasefield.interface_width_cells={2.5 * n / 64}"])
        else:
            variants += variant_grid(args.scene, {"backend.name": [b], "grid.n": ns}, fixed=fixed)
    rows = study.run(variants)
    fig, axes = figure(2, 1, size=(7.0, 3.0))
    table = []
    for r in rows:
        d = Study.diagnostics(r)
        lab = f"{r['backend.name']} N={r['grid.n']}"
        axes[0][0].step(floats(d, "t"), floats(d, "euler_characteristic"), where="post", label=lab)
        axes[1][0].step(floats(d, "t"), floats(d, "genus"), where="post", label=lab)
        mid, half = hole_opening(r)
        area = [v for v in floats(d, "mesh_area") if math.isfinite(v)]
        vol = [v for v in floats(d, "mesh_volume") if math.isfinite(v)]
        eps_h = ((2.5 * r["grid.n"] / 64 if args.fixed_eps else 2.5) if r["backend.name"] == "phasefield"
                 else "")
        changes = chi_changes(r)
        table.append({"backend": r["backend.name"], "N": r["grid.n"], "eps/h": eps_h, "status": r["status"],
                      "steps": r["steps"],
                      CHANGES: ("; ".join(f"{t:.4f}: {a}→{b}{'*' if u else ''}" for t, a, b, u in changes[:4])
                                + (f"; … ({len(changes)} in all)" if len(changes) > 4 else "")) or "none",
                      "hole opens at t": mid, "± (output spacing)": half,
                      "under-resolved when it opens": next((u for t, a, b, u in changes
                                                            if a == 2 and b <= 0), ""),
                      "mesh area drift": (area[-1] - area[0]) / area[0] if area else math.nan,
                      "mesh volume drift": (vol[-1] - vol[0]) / vol[0] if vol else math.nan,
                      "wall_s": r["wall_time_s"]})
    for b in backends:
        sub = [x for x in table if x["backend"] == b]
        for prev, cur in zip(sub, sub[1:]):
            cur["change from previous N"] = cur["hole opens at t"] - prev["hole opens at t"]
    axes[0][0].set_ylabel("χ")
    axes[1][0].set_ylabel("genus")
    axes[1][0].set_xlabel("t")
    axes[0][0].legend(fontsize=7)
    for ax in (axes[0][0], axes[1][0]):
        for ts in (0.0099, 0.0109, 0.0114, 0.0139, 0.0163, 0.0183, 0.0257):
            ax.axvline(ts, color="0.85", lw=0.8, zorder=0)
    save_figure(fig, args.out / "topology.png")
    Study.write_table(rows, args.out / "topology_runs.csv")
    Study.write_table(table, args.out / "hole_opening.csv")
    findings = []
    for b in backends:
        sub = [x for x in table if x["backend"] == b]
        if not sub:
            continue
        times = ", ".join(f"N = {x['N']}: " + (f"{x['hole opens at t']:.5f}"
                                                if math.isfinite(x["hole opens at t"])
                                                else "none by the end") for x in sub)
        verdict = ""
        if len(sub) >= 2:
            last, prev = sub[-1], sub[-2]
            if math.isfinite(last["hole opens at t"] + prev["hole opens at t"]):
                spacing = 2 * max(last["± (output spacing)"], prev["± (output spacing)"])
                change = abs(last["hole opens at t"] - prev["hole opens at t"])
                verdict = (f"; the finest two grids differ by {change:.1e}, "
                           + ("within one output spacing: converged to the output resolution"
                              if change <= spacing * 1.001
                              else f"more than the output spacing {spacing:.1e}: not converged"))
            else:
                verdict = "; the finest grids do not both open the hole by the end: no convergence shown"
        findings.append(f"- **{b}**: hole opens at {times}{verdict}.")
    sections = [
        "## Findings\n\n" + "\n".join(findings),
        f"Scene `{args.scene}`; phase field at "
        + ("fixed ε = 0.2454 (ε/h = 2.5 N/64)" if args.fixed_eps else "fixed ε/h = 2.5 (ε shrinks with h)")
        + ".  Grey lines: the paper's snapshot times (Fig. 3.1).  Drifts: relative "
        "change of the mesh-measured area and enclosed volume from t = 0 to the end of the run.",
        "## Hole opening (first χ 2 → 0)\n\n" + markdown_table(
            table, ["backend", "N", "eps/h", "status", "steps", "hole opens at t", "± (output spacing)",
                    "under-resolved when it opens",
                    "change from previous N", "mesh area drift", "mesh volume drift", "wall_s"],
            {"hole opens at t": ".5f", "± (output spacing)": ".1e", "change from previous N": "+.2e",
             "mesh area drift": "+.3f", "mesh volume drift": "+.2e", "wall_s": ".0f"}),
        "## Every change of χ\n\n" + markdown_table(
            table, ["backend", "N", "eps/h", CHANGES]),
        "Figure: `topology.png`; data: `hole_opening.csv`, `topology_runs.csv`.",
    ]
    write_summary(args.out, "Topology of the disc in a jet",
                  "python studies/topology.py " + " ".join(sys.argv[1:]), sections)


if __name__ == "__main__":
    main()
