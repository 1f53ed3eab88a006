"""Equilibria study: both models relaxed to rest against the sharp Helfrich minima.

Each run relaxes the phase field with no fluid (``fluid.model = "none"``), area and
volume held by multipliers and the default SAV scheme, which decreases its modified
energy at any step (``docs/phasefield.md``), from one of two starts of the same reduced
volume ``v = V/((4π/3)R0³)``, ``R0 = √(A/4π)``, and area ``A``:

* **minimum**: the sharp-interface minimum itself (``[shape] kind = "helfrich"``,
  :mod:`eulerian_vesicle.model.axisymmetric`), so that the run measures how far the diffuse
  model's own equilibrium sits from it;
* **spheroid**: the prolate or oblate spheroid of that ``v`` and ``A`` (not a minimum),
  which tests whether the relaxation finds the minimum, and which one.

Everything is measured by the package's ruler (:func:`eulerian_vesicle.analysis.measure_surface`
of ``φ``, the run's ``mesh_*`` diagnostics): the bending energy ``E = ∫½H² dS``,
``H = (k1 + k2)/2`` (``2π`` per sphere; reported as ``E/2π``), the area and the enclosed
volume.  The reference is the sharp minimum at the run's *final mesh* ``v`` on every
branch (:func:`eulerian_vesicle.model.axisymmetric.solve_shape`), so a small volume drift is
not counted as an energy error.  A run "ends on" the branch its final shape has:
prolate or oblate from the principal moments of inertia of the enclosed volume
(``I1 ≤ I2 ≤ I3``: prolate when ``I2 − I1 > I3 − I2``), stomatocyte (among the oblate
ones) when the surface is not symmetric about its equatorial plane.

At 64³ the minimum starts are repeated at several ``ε/h``; the relative error against
the reference is fitted as ``err(ε) = err₀ + a ε²`` (least squares), the leading
ε-bias of the diffuse bending energy (``studies/calibration/phasefield_epsilon_bias.py``), and
``err₀`` is the ε → 0 estimate at that grid.

The level set relaxes only by moving the fluid: its runs (:data:`LEVELSET_CASE`, from
the minimum and from its spheroid, :data:`LEVELSET_SIZES`) are in a Stokes fluid, with
the area held by the tension in its force (``docs/levelset.md``), measured by the same
ruler against the same reference.

Run: ``python studies/equilibria.py --out studies/results/equilibria [--quick]
[--workers 1] [--levelset-sizes 32 48 64]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import figure, floats, markdown_table, parse_args, save_figure, write_summary  # noqa: E402
from scipy import optimize  # noqa: E402

from eulerian_vesicle.analysis import measure_surface  # noqa: E402
from eulerian_vesicle.model import axisymmetric  # noqa: E402
from eulerian_vesicle.model.initial import disc_semi_axes  # noqa: E402
from eulerian_vesicle.run.harness import Study, Variant  # noqa: E402

SCENE = "helfrich_relaxation"

#: Equivalent radius R0 = √(A/4π) per branch, in box units (the box is 2π).  Prolate:
#: the v = 0.75 minimum then spans 4.22 of the box along its axis, leaving 2.06 (8
#: interface widths at 64³) to its periodic copy.  Oblate: larger (the v = 0.6 disc spans
#: 3.97 across, leaving 2.3 to its copy) because its dimple is thin: 0.25 R0 at the axis at v = 0.6 (0.40
#: at R0 = 1.6, 1.6 interface widths at 64³, 3.3 at 128³).
R0 = {"prolate": 1.2, "oblate": 1.6, "stomatocyte": 1.2}
#: Reduced volumes per branch (full study).  The stomatocyte is started from its
#: minimum only (no spheroid is near it), at the coarsest grid only: its neck (radius
#: 0.1 R0 at v = 0.55) is narrower than the interface width at every grid of the study.
VOLUMES = {"prolate": (0.9, 0.75), "oblate": (0.7, 0.6), "stomatocyte": (0.55,)}
SIZES = (64, 96, 128)
#: ε/h of the ε → 0 extrapolation at 64³ (the scene allows ≥ 1, warns below 2).
EPS_CELLS = (2.5, 2.0, 1.5)
EPS_GRID = 64
#: The backend's default ε/h (phasefield.backend.DEFAULT_INTERFACE_WIDTH_CELLS).
DEFAULT_EPS_CELLS = 2.5
#: Relaxation clock.  Without a fluid only γt matters; the scene's mobility is γ = 1.
#: The SAV step is stable at any γΔt, but its progress per step saturates above γΔt ≈ 0.1
#: (measured on a 64³ spheroid start: 40 steps reach the same energy at γΔt = 0.25 and
#: 0.5), so 0.1 with 150 steps; the last output interval shows whether E has stopped.
DT = 0.1
T_END = 15.0
OUTPUT_INTERVAL = 2.5
#: The spheroid starts have far to go, and the steps they need grow with N (at γt = 15
#: the mesh E still changed by 1e-3 (64³) and 4e-3 (96³) over the last 25 steps): 500
#: steps of γΔt = 0.2 (slightly more progress per step than 0.1).
SPHEROID_DT = 0.2
SPHEROID_T_END = 100.0
#: The level set: it relaxes only by moving the fluid, so its runs are in a Stokes fluid
#: (ν = 1) with the area held by the tension in the force and the volume by its
#: multiplier (docs/levelset.md), from the prolate v = 0.9 minimum and its spheroid.
#: Adaptive steps (the bending bound sets them: ≈ 1.5e-3 at 64³), to t = 2, by which a
#: 64³ spheroid start has settled (docs/levelset.md, "Off the minimum").
LEVELSET_CASE = ("prolate", 0.9)
LEVELSET_SIZES = (32, 48, 64)
LEVELSET_TIME = ("time.cfl=0.2", "time.dt=1e-3", "time.dt_max=0.02", "time.t_end=2.0",
                 "time.output_interval=0.25")
LEVELSET_FLUID = ('backend.name="levelset"', 'fluid.model="stokes"', "fluid.viscosity=1.0")
SPHEROID_OUTPUT_INTERVAL = 10.0
#: --quick: 32³, one v, short.
QUICK = {"sizes": (32,), "volumes": {"prolate": (0.9,)}, "t_end": 2.0, "output_interval": 1.0,
         "eps_cells": (2.5, 2.0)}
#: A surface is up-down asymmetric (a stomatocyte) when the area-weighted third moment of
#: its height along the symmetry axis exceeds this fraction of (second moment)^{3/2}; a
#: symmetric shape gives round-off, the v = 0.55 stomatocyte 0.9.
ASYMMETRY_THRESHOLD = 0.1
#: A run is at rest when its mesh E changes by at most this (relative) over its last
#: output interval: 100x below the 1 % energy target, and above the ~1e-5 the measurement
#: itself moves by on a relaxed 64³ run (prolate minimum starts).
STALL_TOL = 1e-4
#: Target of the study: volume and area held to this relative drift over a relaxation at 64³.
DRIFT_TARGET = 1e-3
#: Target of the study: phase-field energy within this relative error of the reference.
ENERGY_TARGET = 0.01
#: Reference curves of the figure: v range and points per branch.
CURVE_V = {"prolate": (0.6, 1.0), "oblate": (0.55, 1.0), "stomatocyte": (0.45, 0.64)}
CURVE_POINTS = {"prolate": 41, "oblate": 46, "stomatocyte": 12}


def area_of(branch: str) -> float:
    """Membrane area ``A = 4π R0²`` (length²) used for ``branch``."""
    return 4.0 * math.pi * R0[branch] ** 2


def spheroid_semi_axes(v: float, area: float, branch: str) -> tuple[float, float]:
    """Semi-axes ``(equatorial a, polar c)`` of the spheroid with reduced volume ``v`` and area ``A``.

    Oblate (``c < a``): :func:`eulerian_vesicle.model.initial.disc_semi_axes` with
    ``V = v (4π/3) R0³``.  Prolate (``c > a``): the aspect ``c/a`` solves
    ``spheroid_reduced_volume(c/a) = v`` (Brent), and ``a`` follows from
    ``A = 2πa²(1 + (c/(a e)) arcsin e)``, ``e = √(1 − a²/c²)``, as ``a = √(A / A(1, c/a))``
    (the area scales as length²).
    """
    r0 = math.sqrt(area / (4.0 * math.pi))
    if branch == "oblate":
        return disc_semi_axes(area, v * 4.0 * math.pi / 3.0 * r0**3)
    # v(aspect) falls monotonically from 1 at aspect 1; 1e3 bounds v ≈ 0.01.
    aspect = optimize.brentq(lambda q: axisymmetric.spheroid_reduced_volume(q) - v, 1.0 + 1e-12, 1e3,
                             xtol=1e-14, rtol=1e-14)
    # At a = 1: V = (4π/3) c = v (4π/3) R0³, so A(1, c) = 4π R0² = 4π (c/v)^(2/3).
    unit_area = 4.0 * math.pi * (aspect / axisymmetric.spheroid_reduced_volume(aspect)) ** (2.0 / 3.0)
    a = math.sqrt(area / unit_area)
    return a, aspect * a


def reference_energies(v: float) -> dict[str, float]:
    """``E/2π`` of the sharp minimum on every branch at ``v`` (NaN where none is found)."""
    out = {}
    for branch in axisymmetric.BRANCHES:
        try:
            out[branch] = axisymmetric.solve_shape(v, branch).energy_normalized
        except (RuntimeError, ValueError):
            out[branch] = math.nan  # e.g. the stomatocyte for v ≳ 0.65: no such minimum
    return out


def variants(sizes, volumes, eps_cells, spheroid_sizes, fixed, fixed_spheroid) -> list[Variant]:
    """Build the runs: minimum starts on every grid (every ε/h on the first), spheroid starts.

    Each is the base scene with the shape replaced by an inline table (``shape={…}``), the
    grid and ``ε/h`` as overrides, so every run is cached by the hash of its scene.
    """
    out = []
    for branch, vs in volumes.items():
        area = area_of(branch)
        for v in vs:
            helfrich = (f'shape={{kind="helfrich", branch="{branch}", reduced_volume={v!r}, area={area!r}, '
                        'axis="z"}')
            ns = sizes[:1] if branch == "stomatocyte" else sizes
            for n in ns:
                cells = eps_cells if n == sizes[0] and branch != "stomatocyte" else (DEFAULT_EPS_CELLS,)
                for c in cells:
                    ov = (*fixed, helfrich, f"grid.n={n}", f"phasefield.interface_width_cells={c}")
                    out.append(Variant(SCENE, ov, {"backend": "phasefield", "branch": branch, "v0": v,
                                                   "start": "minimum", "N": n, "eps/h": c}))
            if branch == "stomatocyte":
                continue
            a, c = spheroid_semi_axes(v, area, branch)
            spheroid = f'shape={{kind="spheroid", equatorial={a!r}, polar={c!r}}}'
            for n in spheroid_sizes:
                out.append(Variant(SCENE, (*fixed_spheroid, spheroid, f"grid.n={n}",
                                           f"phasefield.interface_width_cells={DEFAULT_EPS_CELLS}"),
                                   {"backend": "phasefield", "branch": branch, "v0": v,
                                    "start": f"{branch} spheroid", "N": n, "eps/h": DEFAULT_EPS_CELLS}))
    return out


def levelset_variants(sizes) -> list[Variant]:
    """Build the level set's runs: the minimum and the spheroid of :data:`LEVELSET_CASE`, per grid."""
    branch, v = LEVELSET_CASE
    area = area_of(branch)
    a, c = spheroid_semi_axes(v, area, branch)
    starts = {"minimum": f'shape={{kind="helfrich", branch="{branch}", reduced_volume={v!r}, '
                         f'area={area!r}, axis="z"}}',
              f"{branch} spheroid": f'shape={{kind="spheroid", equatorial={a!r}, polar={c!r}}}'}
    return [Variant(SCENE, (*LEVELSET_FLUID, *LEVELSET_TIME, "output.ply=false", shape, f"grid.n={n}"),
                    {"backend": "levelset", "branch": branch, "v0": v, "start": start, "N": n,
                     "eps/h": math.nan})
            for n in sizes for start, shape in starts.items()]


def final_shape(row) -> dict:
    """Shape class of the run's last field (its checkpoint): prolate/oblate/stomatocyte.

    The field is the backend's own indicator (``φ`` or ``ρ``), read back through the
    run's checkpoint, so either backend's run is classified the same way.
    """
    from eulerian_vesicle.run import Simulation

    sim = Simulation.from_checkpoint(Path(row["run_dir"]) / "checkpoint.npz", run_dir=None, quiet=True)
    b, g = sim.assembly.backend, sim.assembly.grid
    t = float(sim.state.t)
    m = measure_surface(b.indicator(sim.state.interface), g.spacing, g.origin, profile=b.indicator_profile)
    mesh = m.mesh
    moments, axes = mesh.principal_inertia_components, mesh.principal_inertia_vectors
    order = np.argsort(moments)
    i1, i2, i3 = moments[order]
    prolate = (i2 - i1) > (i3 - i2)
    axis = axes[order[0]] if prolate else axes[order[2]]  # the unique principal axis
    verts = mesh.vertices - mesh.center_mass
    # Area-weighted moments of the height along the axis (face centroids).
    tri = verts[mesh.faces]
    h = tri.mean(axis=1) @ axis
    w = mesh.area_faces
    m2 = float(np.sum(w * h**2) / np.sum(w))
    m3 = float(np.sum(w * h**3) / np.sum(w))
    skew = abs(m3) / m2**1.5
    shape = "prolate" if prolate else ("stomatocyte" if skew > ASYMMETRY_THRESHOLD else "oblate")
    if m.genus != 0 or m.components != 1:  # no branch of the reference: say what it is
        shape = f"genus {m.genus}, {m.components} component(s)"
    return {"checkpoint_t": t, "I1/I3": float(i1 / i3), "I2/I3": float(i2 / i3), "asymmetry": skew,
            "shape": shape, "genus": m.genus}


def analyse(row) -> dict:
    """One table row: final mesh E/2π, v, A, references at the final v, end branch, drifts."""
    d = Study.diagnostics(row)
    e = floats(d, "mesh_bending_energy")
    area, vol = floats(d, "mesh_area"), floats(d, "mesh_volume")
    g = floats(d, "interface_energy")

    def reduced(a, vv):
        return vv / (4.0 * math.pi / 3.0 * (a / (4.0 * math.pi)) ** 1.5)

    v_end = reduced(area[-1], vol[-1])
    refs = reference_energies(v_end)
    shape = final_shape(row)
    e_end = e[-1] / (2.0 * math.pi)
    # A run whose topology changed is on no branch: its error is then against the branch
    # it started on (and the table says what it became).
    ref_end = refs.get(shape["shape"], refs[row["branch"]])
    finite = {b: r for b, r in refs.items() if math.isfinite(r)}
    glob = min(finite, key=finite.get)
    nearest = min(finite, key=lambda b: abs(finite[b] - e_end))
    out = {
        **{k: row[k] for k in ("backend", "branch", "v0", "start", "N", "eps/h")},
        "eps": float(row["eps/h"]) * 2.0 * math.pi / int(row["N"]),
        "status": row["status"], "steps": row["steps"], "t": row["t"],
        "E/2pi": e_end, "v": v_end, "A": area[-1],
        "A target": area_of(row["branch"]),
        **{f"ref {b}": refs[b] for b in axisymmetric.BRANCHES},
        "ends on": shape["shape"], "energy-nearest branch": nearest, "global minimum": glob,
        "rel err": e_end / ref_end - 1.0,  # against the end branch (the start's if none)
        "v drift": v_end / reduced(area[0], vol[0]) - 1.0,
        "A drift": area[-1] / area[0] - 1.0,
        "V drift": vol[-1] / vol[0] - 1.0,
        "v vs target": v_end / float(row["v0"]) - 1.0,
        "A vs target": area[-1] / area_of(row["branch"]) - 1.0,
        "last dE/E": (e[-1] - e[-2]) / e[-1],
        "stopped": abs(e[-1] - e[-2]) <= STALL_TOL * abs(e[-1]),
        "last dG/G": (g[-1] - g[-2]) / g[-1],
        "E0/2pi": e[0] / (2.0 * math.pi),
        "checkpoint_t": shape["checkpoint_t"], "I1/I3": shape["I1/I3"], "I2/I3": shape["I2/I3"],
        "asymmetry": shape["asymmetry"], "genus": shape["genus"],
        "wall_s": row["wall_time_s"],
        # kinetic energy at the end and its largest value, per bending energy (mesh)
        "KE/E end": floats(d, "kinetic_energy")[-1] / e[-1] if row["backend"] == "levelset" else math.nan,
        "KE/E max": max(floats(d, "kinetic_energy")) / e[-1] if row["backend"] == "levelset" else math.nan,
    }
    return out


def levelset_findings(ls_table) -> list[str]:
    """Write the level set's findings: the error at the end, how far from rest, the cost."""
    out = []
    for start in sorted({r["start"] for r in ls_table}):
        rs = sorted((r for r in ls_table if r["start"] == start), key=lambda r: r["N"])
        parts = [f"N = {r['N']}: {r['rel err']:+.2%} (from {r['E0/2pi'] / r['ref prolate'] - 1:+.2%}; "
                 f"KE/E {r['KE/E max']:.1e} at most, {r['KE/E end']:.1e} at the end; "
                 f"{'at rest' if r['stopped'] else 'still moving'}; {r['wall_s']:.0f} s)" for r in rs]
        finest = rs[-1]
        verdict = (f"within the {ENERGY_TARGET:.0%} target at {finest['N']}³" if abs(finest["rel err"])
                   <= ENERGY_TARGET else f"outside the {ENERGY_TARGET:.0%} target at {finest['N']}³")
        out.append(f"- **Level set, {start}, v = {rs[0]['v0']}** (Stokes, mesh `∫½H²` at t = 2 against the "
                   "sharp minimum at the final v): " + "; ".join(parts) + f": {verdict}.")
    return out


def levelset_section(ls_table) -> str:
    """Return the summary's section of the level set's runs: how they were run, and the table."""
    fmt = {"E0/2pi": ".5f", "E/2pi": ".5f", "ref prolate": ".5f", "rel err": "+.3%", "v drift": "+.1e",
           "A drift": "+.1e", "V drift": "+.1e", "last dE/E": "+.0e", "KE/E max": ".1e", "KE/E end": ".1e",
           "wall_s": ".0f"}
    return ("## Level set\n\n" + f"Scene `{SCENE}` with `" + "`, `".join((*LEVELSET_FLUID, *LEVELSET_TIME))
            + "`: a Stokes fluid, both multipliers (the area's a tension in the force), adaptive steps "
            "(the bending bound).  `KE/E`: kinetic energy per mesh `∫½H²`, at the end and its largest over "
            "the outputs; drifts: mesh, end against start; `ref prolate`: the sharp minimum at the final "
            "mesh v.\n\n"
            + markdown_table(ls_table, ["start", "N", "status", "steps", "E0/2pi", "E/2pi", "ref prolate",
                                        "rel err", "A drift", "V drift", "v drift", "last dE/E", "KE/E max",
                                        "KE/E end", "ends on", "wall_s"], fmt))


def eps_fit(table, branch, v0, n) -> dict:
    """Least-squares ``err(ε) = err₀ + a ε²`` over the minimum starts at grid ``n``."""
    runs = [r for r in table
            if r["branch"] == branch and r["v0"] == v0 and r["N"] == n and r["start"] == "minimum"]
    pts = sorted((r["eps"], r["rel err"]) for r in runs)
    if len(pts) < 2:
        return {}
    eps = np.array([p[0] for p in pts])
    err = np.array([p[1] for p in pts])
    design = np.stack([np.ones_like(eps), eps**2], axis=1)
    (err0, a), *_ = np.linalg.lstsq(design, err, rcond=None)
    resid = err - design @ np.array([err0, a])
    eps_default = DEFAULT_EPS_CELLS * 2.0 * math.pi / n
    return {"branch": branch, "v0": v0, "N": n, "points": len(pts),
            "at rest": sum(bool(r["stopped"]) for r in runs),
            "eps range": f"{eps.min():.4f}–{eps.max():.4f}",
            "err at eps/h=2.5": next((e for x, e in pts if math.isclose(x, eps_default)), math.nan),
            "err0 (eps->0)": float(err0), "a": float(a), "max |residual|": float(np.max(np.abs(resid)))}


def main() -> None:
    """Run (or reuse) the variants, then write the CSVs, the figure and the summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/equilibria",
                      extra=[("--sizes", {"type": int, "nargs": "+", "help": "grids (default 64 96 128)"}),
                             ("--spheroid-sizes", {"type": int, "nargs": "+",
                                                   "help": "grids of the spheroid starts (default: --sizes)"}
                              ),
                             ("--levelset-sizes", {"type": int, "nargs": "*",
                                                   "help": "grids of the level set's runs (default 32 48 64; "
                                                           "none: no level set)"}),
                             ("--backends", {"nargs": "+", "choices": ["phasefield", "levelset"],
                                             "help": "the models to run (default both)"})])
    if args.quick:
        sizes, volumes, eps_cells = QUICK["sizes"], QUICK["volumes"], QUICK["eps_cells"]
        t_end, out_int = QUICK["t_end"], QUICK["output_interval"]
        spheroid_sizes = sizes
    else:
        sizes, volumes, eps_cells = tuple(args.sizes or SIZES), VOLUMES, EPS_CELLS
        t_end, out_int = T_END, OUTPUT_INTERVAL
        spheroid_sizes = tuple(args.spheroid_sizes or sizes)
    fixed = (f"time.dt={DT!r}", f"time.t_end={t_end!r}", f"time.output_interval={out_int!r}",
             "output.ply=false")
    study = Study(args.out, workers=args.workers, scheduler=args.scheduler)
    if args.quick:
        fixed_spheroid = fixed
    else:
        fixed_spheroid = (f"time.dt={SPHEROID_DT!r}", f"time.t_end={SPHEROID_T_END!r}",
                          f"time.output_interval={SPHEROID_OUTPUT_INTERVAL!r}", "output.ply=false")
    ls_sizes = args.levelset_sizes
    if ls_sizes is None:
        ls_sizes = (32,) if args.quick else LEVELSET_SIZES
    backends = args.backends or ["phasefield", "levelset"]
    pf_variants = variants(sizes, volumes, eps_cells, spheroid_sizes, fixed, fixed_spheroid)
    rows = study.run((pf_variants if "phasefield" in backends else [])
                     + (levelset_variants(ls_sizes) if "levelset" in backends else []))
    everything = [analyse(r) for r in rows]
    table = [r for r in everything if r["backend"] == "phasefield"]
    ls_table = [r for r in everything if r["backend"] == "levelset"]
    if not table:  # the level set alone
        Study.write_table(rows, args.out / "equilibria_runs.csv")
        Study.write_table(everything, args.out / "equilibria.csv")
        write_summary(args.out, "Level-set equilibria against the sharp Helfrich minimum",
                      "python studies/equilibria.py " + " ".join(sys.argv[1:]),
                      ["## Findings\n\n" + "\n".join(levelset_findings(ls_table)),
                       levelset_section(ls_table),
                       "Data: `equilibria.csv`, `equilibria_runs.csv`."])
        return
    fits = [f for b, vs in volumes.items() if b != "stomatocyte" for v in vs
            if (f := eps_fit(table, b, v, sizes[0]))]
    Study.write_table(rows, args.out / "equilibria_runs.csv")
    Study.write_table(everything, args.out / "equilibria.csv")
    if fits:
        Study.write_table(fits, args.out / "eps_extrapolation.csv")

    # Figure: E/2π against v, the reference branches as curves, the runs as markers.
    fig, axes = figure(1, 3, size=(5.2, 4.4))
    ax = axes[0][0]
    colors = {"prolate": "tab:blue", "oblate": "tab:orange", "stomatocyte": "tab:green"}
    for b in axisymmetric.BRANCHES:
        shapes = axisymmetric.tabulate_branch(np.linspace(*CURVE_V[b], CURVE_POINTS[b])[::-1], b)
        ax.plot([s.v for s in shapes], [s.energy_normalized for s in shapes], color=colors[b], lw=1.2,
                label=f"{b} (sharp)")
    size_marker = {n: m for n, m in zip(sorted({r["N"] for r in table}), ("o", "s", "D", "^", "v"))}
    for r in table:
        if r["eps/h"] != DEFAULT_EPS_CELLS:
            continue
        filled = r["start"] == "minimum"
        color = colors.get(r["ends on"], "k")  # black: no branch (the topology changed)
        ax.plot(r["v"], r["E/2pi"], size_marker[r["N"]], ms=5, color=color, mfc=color if filled else "none")
    for n, mk in size_marker.items():
        ax.plot([], [], mk, color="k", mfc="none", label=f"N = {n}")
    ax.plot([], [], "o", color="k", label="from the minimum (filled)")
    ax.plot([], [], "o", color="k", mfc="none", label="from a spheroid (open)")
    ax.set_xlabel("reduced volume v (mesh)")
    ax.set_ylabel("E / 2π (mesh)")
    ax.set_title("phase field at rest (ε/h = 2.5) vs sharp minima", fontsize=9)
    ax.legend(fontsize=6)
    ax = axes[0][1]
    for f in fits:
        pts = sorted((r["eps"], r["rel err"]) for r in table
                     if r["branch"] == f["branch"] and r["v0"] == f["v0"] and r["N"] == f["N"]
                     and r["start"] == "minimum")
        eps = np.array([p[0] for p in pts])
        line = ax.plot(eps**2, [p[1] for p in pts], "o", label=f"{f['branch']} v={f['v0']}")[0]
        grid_e2 = np.linspace(0.0, eps.max() ** 2, 20)
        ax.plot(grid_e2, f["err0 (eps->0)"] + f["a"] * grid_e2, "--", color=line.get_color(), lw=0.8)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel(f"ε² (N = {sizes[0]})")
    ax.set_ylabel("E/E_ref − 1")
    ax.set_title("ε → 0: err = err₀ + a ε²", fontsize=9)
    ax.legend(fontsize=6)
    # The errors are far below the left panel's resolution: against N, per case.
    ax = axes[0][2]
    cases = sorted({(r["branch"], r["v0"], r["start"]) for r in table})
    for branch, v0, start in cases:
        pts = sorted((r["N"], r["rel err"]) for r in table
                     if (r["branch"], r["v0"], r["start"]) == (branch, v0, start)
                     and r["eps/h"] == DEFAULT_EPS_CELLS)
        filled = start == "minimum"
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "-o" if filled else "--s", ms=4,
                mfc=None if filled else "none",
                label=f"{branch} v={v0}, {'minimum' if filled else 'spheroid'}")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("N (ε/h = 2.5)")
    ax.set_ylabel("E/E_ref − 1 (branch it ends on)")
    ax.set_title("error against the reference", fontsize=9)
    ax.legend(fontsize=5)
    save_figure(fig, args.out / "equilibria.png")

    # Summary: computed numbers only.
    base = [r for r in table if r["eps/h"] == DEFAULT_EPS_CELLS]
    finest = max(sizes)
    findings = []
    at_finest = [r for r in base
                 if r["N"] == finest and r["start"] == "minimum" and r["branch"] != "stomatocyte"]
    if at_finest:
        worst = max(at_finest, key=lambda r: abs(r["rel err"]))
        findings.append(
            f"- **Error at {finest}³ (ε/h = 2.5), from the minimum**: "
            + ", ".join(f"{r['branch']} v={r['v0']}: {r['rel err']:+.2%}"
                        + ("" if r["genus"] == 0 else f" (ended as {r['ends on']})")
                        + ("" if r["stopped"]
                           else f" (still moving: {r['last dE/E']:+.1e} over the last interval)")
                        for r in at_finest)
            + f"; largest |error| {abs(worst['rel err']):.2%} "
            + ("(within" if abs(worst["rel err"]) <= ENERGY_TARGET else "(outside")
            + f" the {ENERGY_TARGET:.0%} target"
            + ("" if all(r["stopped"] and r["genus"] == 0 for r in at_finest)
               else "; a run still moving or with a changed topology is no equilibrium of the reference")
            + ").")
    if fits:
        worst = max(fits, key=lambda f: abs(f["err0 (eps->0)"]))
        findings.append(
            f"- **ε → 0 at {sizes[0]}³** (fit err = err₀ + a ε² over ε/h = "
            + ", ".join(f"{c:g}" for c in eps_cells) + "): "
            + ", ".join(f"{f['branch']} v={f['v0']}: err₀ = {f['err0 (eps->0)']:+.2%} (a = {f['a']:+.3g}, "
                        f"max residual {f['max |residual|']:.1e}, {f['at rest']} of {f['points']} points "
                        "at rest)" for f in fits)
            + f"; largest |err₀| {abs(worst['err0 (eps->0)']):.2%} "
            + ("(within" if abs(worst["err0 (eps->0)"]) <= ENERGY_TARGET else "(outside")
            + f" the {ENERGY_TARGET:.0%} target).")
    for r in [r for r in base if r["start"] != "minimum"]:
        if r["ends on"] not in axisymmetric.BRANCHES:
            findings.append(f"- **{r['start']}, v = {r['v0']}, N = {r['N']}**: ends with {r['ends on']} "
                            f"(E/2π = {r['E/2pi']:.4f}): on no branch of the reference "
                            "(the topology changed).")
            continue
        verdict = ("reached the global minimum" if r["ends on"] == r["global minimum"]
                   else f"stayed metastable (global minimum at this v: {r['global minimum']}, "
                        f"{r['ref ' + r['global minimum']]:.4f} against {r['ref ' + r['ends on']]:.4f})")
        findings.append(f"- **{r['start']}, v = {r['v0']}, N = {r['N']}**: ends {r['ends on']} "
                        f"(E/2π = {r['E/2pi']:.4f}, error {r['rel err']:+.2%} against that branch; "
                        f"energy-nearest branch {r['energy-nearest branch']}): {verdict}.")
    for b in volumes:
        sub = [r for r in base if r["branch"] == b]
        if not sub:
            continue
        parts = []
        for n in sorted({r["N"] for r in sub}):
            rs = [r for r in sub if r["N"] == n]
            parts.append(f"N = {n}: |v| ≤ {max(abs(r['v drift']) for r in rs):.1e}, "
                         f"|A| ≤ {max(abs(r['A drift']) for r in rs):.1e}, "
                         f"|V| ≤ {max(abs(r['V drift']) for r in rs):.1e}")
        findings.append(f"- **Drifts, {b}** (ε/h = 2.5, both starts, mesh, end against start): "
                        + "; ".join(parts) + ".")
    at_first = [r for r in base if r["N"] == sizes[0]]
    if at_first:
        wv = max(at_first, key=lambda r: abs(r["v drift"]))
        wa = max(at_first, key=lambda r: abs(r["A drift"]))
        worst_v = max(abs(r["V drift"]) for r in at_first)
        ok = max(abs(wv["v drift"]), abs(wa["A drift"]), worst_v) <= DRIFT_TARGET
        findings.append(
            f"- **Drifts at {sizes[0]}³, all runs** (mesh, end against start): "
            f"largest |v drift| {abs(wv['v drift']):.1e} "
            f"({wv['start']}, {wv['branch']} v={wv['v0']}), largest |A drift| {abs(wa['A drift']):.1e} "
            f"({wa['start']}, {wa['branch']} v={wa['v0']}), largest |V drift| "
            f"{worst_v:.1e}: "
            + ("within" if ok else "outside") + f" the {DRIFT_TARGET:g} target.")
    outside = [r for r in table if not abs(r["rel err"]) <= ENERGY_TARGET or r["genus"] != 0]
    if outside:
        findings.append(
            f"- **Outside the {ENERGY_TARGET:.0%} target or changed topology** "
            f"({len(outside)} of {len(table)} runs): "
            + "; ".join(f"{r['start']} {r['branch']} v={r['v0']} N={r['N']} ε/h={r['eps/h']:g}: "
                        f"{r['rel err']:+.2%} (A drift {r['A drift']:+.1e}, v drift {r['v drift']:+.1e}, "
                        + ("at rest" if r["stopped"] else "still moving")
                        + ("" if r["genus"] == 0 else f", ended as {r['ends on']}") + ")"
                        for r in outside) + ".")
    moving = [r for r in table if not r["stopped"]]
    findings.append(
        f"- **Stopped?** A run counts as at rest when its mesh E changed by at most {STALL_TOL:g} "
        "(relative) over its last output interval.  "
        + (f"{len(moving)} of {len(table)} runs had not: "
           + "; ".join(f"{r['start']} {r['branch']} v={r['v0']} N={r['N']} ε/h={r['eps/h']:g}: "
                       f"{r['last dE/E']:+.1e}" for r in moving)
           + ".  Their errors are those of an unfinished relaxation, not of the equilibrium."
           if moving else f"all {len(table)} had."))
    stoma = [r for r in table if r["branch"] == "stomatocyte"]
    for r in stoma:
        findings.append(
            f"- **Stomatocyte v = {r['v0']}, N = {r['N']}** (not resolvable: neck radius "
            f"{stomatocyte_neck(r['v0']):.3f} against ε = {r['eps']:.3f}): ends as {r['ends on']}, "
            f"E/2π = {r['E/2pi']:.4f}, v = {r['v']:.4f}, against {r['ref stomatocyte']:.4f} on the "
            f"stomatocyte branch.")
    findings += levelset_findings(ls_table)
    cols = ["branch", "v0", "start", "N", "eps/h", "status", "steps", "E0/2pi", "E/2pi", "v", "A", "A target",
            "ref prolate", "ref oblate", "ref stomatocyte", "ends on", "global minimum", "rel err",
            "v drift", "A drift", "V drift", "last dE/E", "stopped", "genus", "I1/I3", "I2/I3", "asymmetry",
            "wall_s"]
    fmt = {"E0/2pi": ".5f", "E/2pi": ".5f", "v": ".5f", "A": ".5f", "A target": ".5f", "ref prolate": ".5f",
           "ref oblate": ".5f", "ref stomatocyte": ".5f", "rel err": "+.3%", "v drift": "+.1e",
           "A drift": "+.1e", "V drift": "+.1e", "last dE/E": "+.0e", "I1/I3": ".3f", "I2/I3": ".3f",
           "asymmetry": ".2f", "wall_s": ".0f"}
    sections = [
        "## Findings\n\n" + "\n".join(findings),
        f"Scene `{SCENE}` with overrides: no fluid, both multipliers, SAV, γ = 1; minimum starts "
        f"γΔt = {DT:g} to γt = {t_end:g}, spheroid starts "
        + (f"γΔt = {SPHEROID_DT:g} to γt = {SPHEROID_T_END:g}" if not args.quick else "the same")
        + ".  R0 per branch: " + ", ".join(f"{b} {R0[b]:g}" for b in volumes) + " (box 2π).  "
        "Minimum starts at N = " + ", ".join(map(str, sizes)) + " (the stomatocyte at "
        f"{sizes[0]} only); spheroid starts at N = " + ", ".join(map(str, spheroid_sizes)) + ".  "
        "`E/2pi`, `v`, `A`: mesh values at the end (`mesh_bending_energy/2π`, from `mesh_area` and "
        "`mesh_volume`); `E0/2pi`: at t = 0; `ref …`: the sharp minimum at the final mesh v; `rel err`: "
        "against the branch the run ends on; drifts: end against start of the run, mesh-measured; "
        "`rel err` of a run whose topology changed (`ends on` genus …): against the branch it started on; "
        "`I1/I3`, `I2/I3`: principal moments of inertia of the final enclosed volume; `asymmetry`: "
        "|third|/second^1.5 moment of the height along the axis (stomatocyte above "
        f"{ASYMMETRY_THRESHOLD:g}).",
        "## Runs\n\n" + markdown_table(table, cols, fmt),
    ]
    if ls_table:
        sections.append(levelset_section(ls_table))
    if fits:
        sections.append("## ε → 0 extrapolation (minimum starts)\n\n" + markdown_table(
            fits, ["branch", "v0", "N", "points", "at rest", "eps range", "err at eps/h=2.5", "err0 (eps->0)",
                   "a", "max |residual|"],
            {"err at eps/h=2.5": "+.3%", "err0 (eps->0)": "+.3%", "a": "+.4g", "max |residual|": ".1e"}))
    sections.append("Figure: `equilibria.png`; data: `equilibria.csv`, `eps_extrapolation.csv`, "
                    "`equilibria_runs.csv`.")
    write_summary(args.out, "Phase-field equilibria against the sharp Helfrich minima",
                  "python studies/equilibria.py " + " ".join(sys.argv[1:]), sections)


def stomatocyte_neck(v: float) -> float:
    """Neck radius of the stomatocyte at ``v`` (length, at the study's area for that branch).

    The smallest distance of the meridian from the axis away from the poles.
    """
    r = axisymmetric.solve_shape(v, "stomatocyte", area=area_of("stomatocyte")).r
    # The neck is the interior local minimum of r(s) (r vanishes only at the poles).
    interior = np.flatnonzero((r[1:-1] < r[:-2]) & (r[1:-1] < r[2:])) + 1
    return float(r[interior].min()) if interior.size else math.nan


if __name__ == "__main__":
    main()
