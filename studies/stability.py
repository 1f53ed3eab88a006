"""Stability maps: stable / inaccurate / unstable, for both backends.

1. Δt × ε/h (fixed steps) on a relaxation in a viscous fluid: the explicit parts of each
   scheme (advection, penalties, the level set's bending force) set a Δt limit;
   *inaccurate* = completed but the final interface energy is off the smallest-Δt run
   by more than :data:`INACCURATE`.
2. ν (down to nearly inviscid) × the jet's speed on the paper's scene, with the
   adaptive (CFL) step: where the coupled scheme stops being stable, and *how the code
   reports it* (the blow-up quantity of ``summary.json``).

Run: ``python studies/stability.py --out studies/results/stability [--quick]``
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

#: Relative departure of the final interface energy from the finest-Δt run above which a
#: completed run counts as inaccurate.
INACCURATE = 0.05
#: Map 1: a completed relaxation whose total energy rises between two outputs by more
#: than this fraction of its initial energy violates the energy law: unstable.
ENERGY_RISE_TOLERANCE = 1e-4
#: Map 2: a run stops as "collapsed" when its adaptive step falls below this fraction of
#: the jet's initial advective step (``time.dt_min``): it would need that many times the
#: planned steps (a level set fragmenting below the grid drives its bending bound down).
COLLAPSE_FRACTION = 0.05
#: Map 2: a completed run is inaccurate when its energy ledger could be off by more than
#: this fraction of the energy: max|residual| × t_end / (Ekin + interface energy).  (The
#: residual is a power; against the dissipation it would flag every nearly inviscid run.)
LEDGER_TOLERANCE = 0.01
CODES = {"stable": 0, "inaccurate": 1, "unstable": 2, "collapsed": 2}


def energy_rise(row) -> float:
    """Return the largest rise of the total energy (kinetic + interface) between outputs.

    Relative to the initial energy: a relaxation in a viscous fluid dissipates, so by the
    energy law (2.18) / (5.4) the total may only fall (upkeep and penalties included).
    """
    d = Study.diagnostics(row)
    e = [a + b for a, b in zip(floats(d, "kinetic_energy"), floats(d, "interface_energy"))]
    rises = [b - a for a, b in zip(e, e[1:]) if math.isfinite(a + b)]
    return max([0.0, *rises]) / abs(e[0]) if e and e[0] else math.nan


def classify(row, ref_energy: float | None, dissipative: bool = False) -> str:
    """Return a run's class: "stable", "inaccurate", "unstable" or "collapsed".

    Unstable when the run did not complete or, with ``dissipative``, its total energy rose
    by more than :data:`ENERGY_RISE_TOLERANCE`; inaccurate when its final interface energy
    is off ``ref_energy`` by more than :data:`INACCURATE` (relative).
    """
    if row["status"] == "step-collapsed":
        return "collapsed"
    if row["status"] != "completed":
        return "unstable"
    if dissipative and not energy_rise(row) <= ENERGY_RISE_TOLERANCE:
        # it completed, but it made energy: an instability the guard has not caught yet
        return "unstable"
    e = float(row.get("final_interface_energy", "nan"))
    if (ref_energy is not None and math.isfinite(ref_energy)
            and abs(e - ref_energy) > INACCURATE * abs(ref_energy)):
        return "inaccurate"
    return "stable"


def draw(ax, grid, xs, ys, xlabel, ylabel, title):
    """Draw a stability map on ``ax``: ``grid[ix][iy]`` holds the class codes of :data:`CODES`."""
    from matplotlib.colors import ListedColormap

    ax.imshow(np.array(grid, dtype=float).T, origin="lower",
              cmap=ListedColormap(["#4caf50", "#ffb300", "#e53935"]),
              vmin=0, vmax=2, aspect="auto")
    ax.set_xticks(range(len(xs)), [f"{x:.3g}" for x in xs], rotation=45, fontsize=7)
    ax.set_yticks(range(len(ys)), [f"{y:.3g}" for y in ys], fontsize=7)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title + "  (green stable, amber inaccurate, red unstable)", fontsize=8)


def jet_variants(backend: str, nus, speeds, fixed):
    """Map 2's variants: ν × jet speed on the paper's scene, each with its ``time.dt_min``."""
    from eulerian_vesicle.run.scene import load_scene

    base = load_scene("disc_in_jet", overrides=fixed)
    h = min(base.grid.lengths[a] / base.grid.shape[a] for a in range(3))
    out = []
    for s in speeds:
        amp = s * 50 * math.pi
        dt_min = COLLAPSE_FRACTION * base.time.cfl * h / amp
        out += variant_grid("disc_in_jet",
                            {"backend.name": [backend], "fluid.viscosity": nus, "flow.amplitude": [amp]},
                            fixed=[*fixed, f"time.dt_min={dt_min!r}"])
    return out


def main() -> None:
    """Run both stability maps for each backend; write the figure, table and summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/stability",
                      extra=[("--backends", {"nargs": "+", "help": "default: every available backend"}),
                             ("--paper-n", {"type": int, "help": "grid of map 2 (default: the scene's 64)"}),
                             ("--coupling", {"choices": ["jacobi", "energy-stable"],
                                             "help": "time.coupling of every run (default: the scenes')"})])
    backends = args.backends or available_backends()
    study = Study(args.out, workers=args.workers, scheduler=args.scheduler)
    if args.quick:
        dts, widths = [0.002, 0.008, 0.032, 0.128], [1.5, 2.5]
        relax_fixed = ["grid.n=16", "time.t_end=0.256", "time.output_interval=0.128", "output.ply=false",
                       "phasefield.mobility=0.01"]
        nus, speeds = [1.0, 1e-3], [0.5, 2.0]
        paper_fixed = ["grid.n=24", "time.t_end=0.002", "time.output_interval=0.001", "output.ply=false",
                       "output.mesh_every=0"]
    else:
        dts, widths = [0.00125, 0.0025, 0.005, 0.01, 0.02, 0.04, 0.08], [1.5, 2.0, 2.5, 3.0, 4.0]
        # the mobility of the recorded map (the shipped scene's own is set for its no-fluid
        # relaxation)
        relax_fixed = ["grid.n=32", "time.t_end=0.64", "time.output_interval=0.16", "output.ply=false",
                       "phasefield.mobility=0.01"]
        nus, speeds = [1.0, 0.1, 0.01, 1e-3, 1e-5], [0.25, 0.5, 1.0, 2.0, 4.0]
        paper_fixed = ["time.t_end=0.01", "time.output_interval=0.001", "output.ply=false",
                       "output.mesh_every=0"]
        if args.paper_n:
            paper_fixed.append(f"grid.n={args.paper_n}")
    relax_fixed += ['fluid.model="navier-stokes"', "fluid.viscosity=1.0"]
    if args.coupling:
        relax_fixed.append(f'time.coupling="{args.coupling}"')
        paper_fixed.append(f'time.coupling="{args.coupling}"')
    sections, table = [], []
    fig, axes = figure(2, len(backends), size=(5.0, 3.8))
    for j, b in enumerate(backends):
        ax_names = {"time.dt": dts}
        if b == "phasefield":
            ax_names["phasefield.interface_width_cells"] = widths
        rows = study.run(variant_grid("ellipsoid_relaxation", {"backend.name": [b], **ax_names},
                                      fixed=relax_fixed))
        ys = widths if b == "phasefield" else [float("nan")]
        grid = [[0] * len(ys) for _ in dts]
        for iy, w in enumerate(ys):
            col = [r for r in rows if b != "phasefield" or r["phasefield.interface_width_cells"] == w]
            ref = next((float(r["final_interface_energy"]) for r in col if r["status"] == "completed"), None)
            for ix, r in enumerate(col):
                c = classify(r, ref, dissipative=True)
                grid[ix][iy] = CODES[c]
                table.append({"map": "dt x eps/h", "backend": b, "dt": r["time.dt"], "eps/h": w,
                              "class": c,
                              "energy rise": energy_rise(r) if r["status"] == "completed" else math.nan,
                              "reported": r.get("blow_up_quantity", ""),
                              "at step": r.get("blow_up_step", "")})
        draw(axes[0][j], grid, dts, ys, "Δt", "ε/h" if b == "phasefield" else "",
             f"{b}: relaxation, fixed Δt")
        prow = study.run(jet_variants(b, nus, speeds, paper_fixed))
        grid2 = [[0] * len(speeds) for _ in nus]
        for r in prow:
            c = classify(r, None)
            energy = (float(r.get("final_kinetic_energy", "nan"))
                      + float(r.get("final_interface_energy", 0) or 0))
            ledger = r["max_abs_ledger_residual"] * r["t"] / abs(energy) if energy else math.nan
            if c == "stable" and not ledger <= LEDGER_TOLERANCE:
                c = "inaccurate"
            ix, iy = (nus.index(r["fluid.viscosity"]),
                      [round(s * 50 * math.pi, 9) for s in speeds].index(round(r["flow.amplitude"], 9)))
            grid2[ix][iy] = CODES[c]
            table.append({"map": "nu x jet", "backend": b, "nu": r["fluid.viscosity"],
                          "jet / 50π": r["flow.amplitude"] / (50 * math.pi),
                          "class": c, "ledger / E": ledger, "reported": r.get("blow_up_quantity", ""),
                          "at step": r.get("blow_up_step", "")})
        draw(axes[1][j], grid2, nus, speeds, "ν", "jet speed / 50π", f"{b}: disc in a jet, CFL step")
    save_figure(fig, args.out / "stability_maps.png")
    Study.write_table(table, args.out / "stability.csv")
    findings = []
    for b in backends:
        m1 = [t for t in table if t["map"] == "dt x eps/h" and t["backend"] == b]
        for w in dict.fromkeys(t["eps/h"] for t in m1):
            col = sorted((t for t in m1 if t["eps/h"] == w or (w != w and t["eps/h"] != t["eps/h"])),
                         key=lambda t: t["dt"])
            ok = [t["dt"] for t in col[: next((k for k, t in enumerate(col) if t["class"] != "stable"),
                                              len(col))]]
            label = f"ε/h = {w:g}" if w == w else "relaxation"
            findings.append(f"- **{b}**, {label}: stable for Δt ≤ {ok[-1]:g}" if ok
                            else f"- **{b}**, {label}: no stable Δt")
        m2 = [t for t in table if t["map"] == "nu x jet" and t["backend"] == b]
        bad = [t for t in m2 if t["class"] != "stable"]
        findings.append(f"- **{b}**, disc in a jet: "
                        + ("stable and accurate at every ν and jet speed of the map" if not bad else
                           f"{len(bad)} of {len(m2)} cells not stable: " + ", ".join(
                               f"ν = {t['nu']:g} jet {t['jet / 50π']:g}×: {t['class']}" for t in bad)))
    sections.append("## Findings\n\n" + "\n".join(findings))
    sections.append(f"Unstable (map 1) also when a completed relaxation's total energy rises between "
                    f"outputs by more than {ENERGY_RISE_TOLERANCE:g} of its initial value (the energy law "
                    "forbids it; the blow-up guard trips later, or, with few steps, never).  "
                    f"Inaccurate: final interface energy more than {INACCURATE:.0%} off the smallest-Δt "
                    f"run (map 1); max|ledger residual| × t_end above {LEDGER_TOLERANCE:.0%} of the "
                    "energy (map 2).  Collapsed (red, map 2): the adaptive step "
                    f"fell below {COLLAPSE_FRACTION:g} of the jet's initial advective step and the run "
                    "stopped "
                    "(`time.dt_min`).  'reported' is what the run's blow-up guard "
                    "named when it stopped the run (see `eulerian_vesicle.run.guards.BlowUp`).")
    sections.append("## Δt × ε/h\n\n" + markdown_table([t for t in table if t["map"] == "dt x eps/h"],
                                                        ["backend", "dt", "eps/h", "class", "energy rise",
                                                         "reported", "at step"], {"energy rise": ".1e"}))
    sections.append("## ν × jet speed\n\n" + markdown_table([t for t in table if t["map"] == "nu x jet"],
                                                             ["backend", "nu", "jet / 50π", "class",
                                                              "ledger / E", "reported", "at step"],
                                                             {"ledger / E": ".2e"}))
    sections.append("Figure: `stability_maps.png`; data: `stability.csv`.")
    write_summary(args.out, "Stability maps", "python studies/stability.py " + " ".join(sys.argv[1:]),
                  sections)


if __name__ == "__main__":
    main()
