"""The paper's scene (Du, Liu, Ryham & Wang 2009, §3, Fig. 3.1) run from its scene files by both backends.

The scene ships as ``disc_in_jet`` (fully periodic) and ``disc_in_jet_outflow`` (the
paper's Dirichlet boundary in z as an outflow zone, and a soft area penalty): a flat
disc in the jet ``u0 = (0, 0, 50π exp(−48(x² + y²)/π²))`` on ``[−π, π)³``; its
parameters, and why, are in the scene files and ``docs/conventions.md``.  Each
available backend runs the scene as it ships (``--n`` and ``--t-end`` override the grid
and the end) through :class:`eulerian_vesicle.run.Simulation`, which lands a step on
each of the paper's snapshot times (``advance_to``) and keeps there the exact level
in the run directory: the fields (``snapshots/*.vti``) and the energies, one column per
term (``snapshots.csv``); the time series are the run's ``diagnostics.csv`` (a row and a
surface measurement every ``time.output_interval``).  The figures and tables below are
read back from those run directories:

* the mid-plane cut ``y = 0`` of each backend's indicator at the snapshot times (the
  paper's Fig. 3.1), its zero level drawn;
* the energy terms, the kinetic energy, χ and the components over time;
* per snapshot time: the energy terms, the backend's own area and enclosed volume, and
  the measured zero level (area, volume, ``∫½H² dS``, χ, genus, components), the common
  ruler on which the two backends are compared.

Run: ``python studies/paper_scene.py [--scene disc_in_jet_outflow] [--out DIR] [--quick]
[--backends …] [--n N] [--t-end T]``; the default folder is
``studies/results/paper_scene`` (``paper_scene_outflow`` with the outflow scene).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    available_backends,
    figure,
    floats,
    load,
    markdown_table,
    parse_args,
    read_vti,
    run_csv,
    run_snapshots,
    save_figure,
    write_summary,
)

from eulerian_vesicle.model.energy_terms import ENERGY_TERMS  # noqa: E402
from eulerian_vesicle.run.harness import Study  # noqa: E402

#: The paper's snapshot times (Fig. 3.1).
SNAPSHOTS = (0.0, 0.0099, 0.0109, 0.0114, 0.0139, 0.0163, 0.0183, 0.0257)
#: The paper's functionals of the initial disc (§3): ``S_ε`` and ``V(φ) = ∫φ``, i.e. an
#: enclosed volume ``(V + 8π³)/2``; and the sharp disc they belong to at ε = 2.5h, 64³
#: (``docs/conventions.md``).
PAPER_AREA, PAPER_V = 45.99, -202.21
PAPER_ENCLOSED = 0.5 * (PAPER_V + 8 * math.pi**3)
SHARP_AREA, SHARP_VOLUME = 45.53, 20.38
#: Quick mode: a small grid and the first snapshots (the outputs, not the physics).
QUICK = {"n": 24, "t_end": 0.0114}


def _default_out(args) -> str:
    return "studies/results/paper_scene" + ("_outflow" if args.scene.endswith("_outflow") else "")


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _parameters(scene, backend: str) -> str:
    """Return the run's parameters, read from the resolved scene."""
    raw = scene.raw
    n = scene.grid.shape[0]
    h = scene.grid.lengths[0] / n
    mem = raw.get("membrane", {})
    parts = [f"N = {n}"]
    own = raw.get(backend, {})
    if backend == "phasefield":
        eps = own.get("interface_width") or own.get("interface_width_cells", 2.5) * h
        gamma = own.get("mobility", math.nan)
        parts.append(f"ε = {eps:.4g} (ε/h = {eps / h:.3g}), γ = {gamma:g} (γ/ε³ = {gamma / eps ** 3:.3g})")
    elif own:
        parts.append(", ".join(f"{k} = {v}" for k, v in own.items()))
    parts.append(f"ν = {scene.fluid.viscosity:g}")
    for c in ("area", "volume"):
        spec = mem.get(c, {})
        if spec.get("constraint") == "penalty":
            parts.append(f"M_{c[0].upper()} = {spec['stiffness']:g}")
        elif spec.get("constraint"):
            parts.append(f"{c}: {spec['constraint']}")
    t = scene.time
    parts.append(f"Δt adaptive at CFL {t.cfl:g}" if t.cfl else f"Δt = {t.dt:g}")
    parts.append(f"time.coupling = {t.coupling}")
    parts.append(f"t_end = {t.t_end:g}, outputs every {t.output_interval:.4g}")
    if scene.outflow is not None:
        o = scene.outflow
        parts.append(f"outflow zone at the {o.axis} seam (width {o.width:g}, λ_u = {o.velocity_rate:g}, "
                     f"λ_i = {o.interface_rate:g})")
    else:
        parts.append("fully periodic")
    return ", ".join(parts)


def _terms_present(rows) -> list:
    return [t for t in ENERGY_TERMS if any(r.get(t.column, "") != "" for r in rows)]


def _cuts(results, out: Path) -> Path:
    """Draw the mid-plane cut y = 0 of each backend's indicator at the snapshot times, zero level drawn."""
    ncols = max(1, *(len(r["snapshots"]) for r in results))
    fig, axes = figure(len(results), ncols, size=(2.4, 2.5))
    for i, r in enumerate(results):
        scale = None
        for j in range(ncols):
            ax = axes[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            if j >= len(r["snapshots"]) or not r["snapshots"][j].get("fields"):
                ax.set_axis_off()
                continue
            snap = r["snapshots"][j]
            attrs, arrays = read_vti(Path(r["run_dir"]) / snap["fields"])
            ind = arrays["indicator"]
            jy = int(round(-attrs["origin"][1] / attrs["spacing"][1]))  # the node at y = 0
            cut = ind[:, jy, :]
            if scale is None:  # φ in [−1, 1]; the level set's ρ is a length: its first cut's range
                scale = float(np.max(np.abs(cut))) or 1.0
            x0, z0 = attrs["origin"][0], attrs["origin"][2]
            lx, lz = (attrs["spacing"][a] * attrs["shape"][a] for a in (0, 2))
            ext = [x0, x0 + lx, z0, z0 + lz]
            ax.imshow(cut.T, origin="lower", extent=ext, cmap="RdBu_r", vmin=-scale, vmax=scale)
            xs = x0 + attrs["spacing"][0] * np.arange(attrs["shape"][0])
            zs = z0 + attrs["spacing"][2] * np.arange(attrs["shape"][2])
            if cut.min() < 0 < cut.max():
                ax.contour(xs, zs, cut.T, levels=[0.0], colors="k", linewidths=0.6)
            ax.set_title(f"{r['backend']}: t = {float(snap['t']):.4f}", fontsize=7)
    return save_figure(fig, out / "paper_scene_cuts.png")


def _energies(results, out: Path) -> Path:
    """Draw, per backend, the energy terms, the kinetic energy, χ and the components over time."""
    fig, axes = figure(len(results), 3, size=(4.6, 3.4))
    for i, r in enumerate(results):
        d, snaps = r["diagnostics"], r["snapshots"]
        t = np.array(floats(d, "t"))
        ax = axes[i][0]
        for k, term in enumerate(_terms_present(d)):
            ax.plot(t, floats(d, term.column), color=f"C{k}", label=term.label)
            ax.plot(floats(snaps, "t"), floats(snaps, term.column), "o", ms=3, color=f"C{k}")
        ax.set_yscale("symlog", linthresh=1e-2)
        ax.set_xlabel("t")
        ax.set_ylabel("energy")
        ax.set_title(f"{r['backend']} ({r['status']}): interface energy terms", fontsize=8)
        ax.legend(fontsize=6)
        ax = axes[i][1]
        ax.plot(t, floats(d, "kinetic_energy"), label="Ekin")
        ax.plot(floats(snaps, "t"), floats(snaps, "kinetic_energy"), "o", ms=3, color="C0")
        ax.set_xlabel("t")
        ax.set_ylabel("Ekin")
        ax = axes[i][2]
        chi, comp = np.array(floats(d, "euler_characteristic")), np.array(floats(d, "components"))
        ok = np.isfinite(chi)
        ax.step(t[ok], chi[ok], where="post", label="χ")
        ax.step(t[ok], comp[ok], where="post", label="components")
        for ts in SNAPSHOTS:
            ax.axvline(ts, color="0.8", lw=0.5)
        ax.set_xlabel("t")
        ax.legend(fontsize=7)
    return save_figure(fig, out / "paper_scene_energies.png")


def main() -> None:
    """Run the scene with each backend and write the figures, the tables and the summary."""
    args = parse_args(__doc__.splitlines()[0], _default_out,
                      extra=[("--scene", {"default": "disc_in_jet",
                                          "help": "disc_in_jet (default, fully periodic) or "
                                                  "disc_in_jet_outflow"}),
                             ("--backends", {"nargs": "+", "help": "default: every available backend"}),
                             ("--n", {"type": int, "help": "grid (default: the scene's 64)"}),
                             ("--t-end", {"type": float, "help": "end time (default: the scene's 0.0257)"})])
    if args.scheduler:
        # two runs with snapshots (one per backend), stepped here: nothing to spread
        raise SystemExit("paper_scene.py: --scheduler is for the studies of many variants; this one runs "
                         "its two backends on this machine (--workers 2)")
    backends = args.backends or available_backends()
    # every output measured: the snapshot table reads the surface at the paper's times
    fixed = ["output.mesh_every=1"]
    if args.quick:
        fixed += [f"grid.n={QUICK['n']}", f"time.t_end={QUICK['t_end']}", "output.ply=false"]
    else:
        fixed += [f"grid.n={args.n}"] if args.n else []
        fixed += [f"time.t_end={args.t_end}"] if args.t_end else []
    scenes = {b: load(args.scene, [*fixed, f'backend.name="{b}"']) for b in backends}
    t_end = next(iter(scenes.values())).time.t_end
    times = sorted({t for t in (*SNAPSHOTS, t_end) if t <= t_end * (1 + 1e-12)})
    jobs = [({"backend": b}, s) for b, s in scenes.items()]
    rows = run_snapshots(jobs, times, args.out, workers=args.workers)
    results = []
    for r in rows:
        results.append({**r, "diagnostics": run_csv(r), "snapshots": run_csv(r, "snapshots.csv")})
    _cuts(results, args.out)
    _energies(results, args.out)

    # tables: every snapshot of every backend, and the common ruler side by side
    snap_table = []
    for r in results:
        for s in r["snapshots"]:
            snap_table.append({"backend": r["backend"], **s})
    Study.write_table(snap_table, args.out / "paper_scene_snapshots.csv")
    Study.write_table([{k: v for k, v in r.items() if k not in ("diagnostics", "snapshots", "events")}
                       for r in results], args.out / "paper_scene_runs.csv")

    sections = []
    for r in results:
        b, scene, snaps = r["backend"], scenes[r["backend"]], r["snapshots"]
        terms = _terms_present(snaps)
        cols = ["t", "Ekin", *[t.label for t in terms], "area", "enclosed volume", "mesh area", "mesh volume",
                "mesh ∫½H²", "chi", "components", "genus"]
        table = [{"t": _float(s["t"]), "Ekin": _float(s["kinetic_energy"]),
                  **{t.label: _float(s[t.column]) for t in terms}, "area": _float(s["area"]),
                  "enclosed volume": _float(s["volume"]), "mesh area": _float(s["mesh_area"]),
                  "mesh volume": _float(s["mesh_volume"]), "mesh ∫½H²": _float(s["mesh_bending_energy"]),
                  "chi": s["euler_characteristic"], "components": s["components"], "genus": s["genus"]}
                 for s in snaps]
        first = table[0] if table else {}
        steps = r["steps"] if isinstance(r["steps"], (int, float)) else math.nan
        info_path = Path(r["run_dir"]) / "snapshots.json"
        info = json.loads(info_path.read_text()) if info_path.exists() else {}
        bounds = ", ".join(f"{k} {v:.3g}" for k, v in info.get("step_bounds_t0_cfl1", {}).items())
        events = [e for e in r["events"] if e.get("kind", "topology") == "topology"]
        under = [e for e in r["events"] if e.get("kind") == "under-resolved"]
        changes = "\n".join(
            f"- between t = {float(e['previous_t']):.4f} and {float(e['t']):.4f}: χ {e['chi_before']} → "
            f"{e['chi_after']}, components {e['components_before']} → {e['components_after']}"
            + (" (under-resolved: thinnest feature "
               f"{float(e['thinnest_cells']):.2g} cells < {float(e['resolved_cells']):.2g})"
               if e.get("thinnest_cells") and float(e["thinnest_cells"]) < float(e["resolved_cells"]) else "")
            for e in events
        ) or (f"None: χ = {table[-1]['chi']} with {table[-1]['components']} component(s) at every output."
              if table else "None measured.")
        if under:
            u = under[0]
            changes = (f"- under-resolved from t = {float(u['t']):.4f}: thinnest feature "
                       f"{float(u['thinnest_cells']):.2g} cells < {float(u['resolved_cells']):.2g}\n"
                       + changes)
        sections.append(
            f"## {b}\n\n"
            f"{_parameters(scene, b)}.  Step bounds at t = 0 (advection at CFL 1): "
            f"{bounds or 'not recorded'}.\n\n"
            f"Initial functionals: area {first.get('area', math.nan):.4f}, enclosed volume "
            f"{first.get('enclosed volume', math.nan):.4f} (the paper's S_ε = {PAPER_AREA}, "
            f"(V + |Ω|)/2 = {PAPER_ENCLOSED:.2f}); measured zero level: area "
            f"{first.get('mesh area', math.nan):.4f}, volume {first.get('mesh volume', math.nan):.4f} "
            f"(the sharp disc: {SHARP_AREA}, {SHARP_VOLUME}).\n\n"
            f"Status: {r['status']}" + (f" ({r['error']})" if "error" in r else "")
            + f", {r['steps']} steps.  Wall time {r['wall_time_s']:.1f} s: stepping "
            f"{r['stepping_time_s']:.1f} s ({r['stepping_time_s'] / max(steps, 1):.3f} s/step), surface "
            f"measurements {r['measurement_time_s']:.1f} s; the snapshots "
            f"{info.get('snapshot_time_s', math.nan):.1f} s.\n\n"
            "### Snapshots (the paper's times)\n\n" + markdown_table(table, cols)
            + "\n### Topology changes (between outputs)\n\n" + changes
        )
    ruler = []
    for k, ts in enumerate(times):
        row = {"t": ts}
        for r in results:
            s = r["snapshots"][k] if k < len(r["snapshots"]) else {}
            row[f"{r['backend']} mesh ∫½H²"] = _float(s.get("mesh_bending_energy"))
            row[f"{r['backend']} chi"] = s.get("euler_characteristic", "")
            row[f"{r['backend']} mesh area"] = _float(s.get("mesh_area"))
        ruler.append(row)
    sections.insert(0, "## The common ruler: the measured zero level at the snapshot times\n\n"
                    + markdown_table(ruler, list(ruler[0])))
    sections.insert(0, f"Scene `{args.scene}`" + (f" with {', '.join(fixed)}" if fixed else " as shipped")
                    + "; backends " + ", ".join(backends) + ".  Snapshot fields and energies: each run's "
                    "`snapshots/`, `snapshots.csv`; time series: its `diagnostics.csv` (under `runs/`).")
    sections.append("Figures: `paper_scene_cuts.png`, `paper_scene_energies.png`; data: "
                    "`paper_scene_snapshots.csv`, `paper_scene_runs.csv`.")
    write_summary(args.out, f"The paper's scene (Fig. 3.1) with both backends (`{args.scene}`)",
                  "python studies/paper_scene.py " + " ".join(sys.argv[1:]), sections)
    print((args.out / "summary.md").read_text())


if __name__ == "__main__":
    main()
