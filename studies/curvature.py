"""Curvature study: field-based energy vs mesh-extracted energy vs the exact value.

For the sphere (``2π``), the Clifford torus (``π²``) and a prolate and an oblate spheroid
(1D quadrature), over N and (phase field) ε/h, each backend is initialized from the
exact signed distance and measured twice:

* **field**: the backend's own energy — ``G_ε`` for the phase field; for the level
  set its ``bending`` term (the localized ``F``, which counts ``∫H² = 2E``, is halved
  to the project's ``E = ∫½H²``; see ``levelset.energy``);
* **mesh**: the common ruler, :func:`eulerian_vesicle.analysis.measure_surface` of the
  backend's indicator (marching cubes + field curvature on the curved surface).

The question it answers: which backend's *surface* carries the better curvature at
equal cost (grid size, wall time of one evaluation).

Run: ``python studies/curvature.py --out studies/results/curvature [--quick]``
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    available_backends,
    figure,
    markdown_table,
    parse_args,
    save_figure,
    write_summary,
)

from eulerian_vesicle.analysis import measure_surface  # noqa: E402
from eulerian_vesicle.model import shapes  # noqa: E402
from eulerian_vesicle.model.backend import MembranePhysics, make_backend  # noqa: E402
from eulerian_vesicle.numerics.fft import make_transform  # noqa: E402
from eulerian_vesicle.numerics.grid import Grid  # noqa: E402
from eulerian_vesicle.storage import atomic_write_text  # noqa: E402

SHAPES = {
    "sphere": (lambda x, y, z: shapes.sphere(x, y, z, 1.5), shapes.sphere_reference(1.5)),
    "clifford_torus": (lambda x, y, z: shapes.torus(x, y, z, math.sqrt(2.0), 1.0),
                       shapes.torus_reference(math.sqrt(2.0), 1.0)),
    "prolate": (lambda x, y, z: shapes.spheroid(x, y, z, 1.2, 2.0), shapes.spheroid_reference(1.2, 2.0)),
    "oblate": (lambda x, y, z: shapes.spheroid(x, y, z, 2.0, 1.0), shapes.spheroid_reference(2.0, 1.0)),
}


def field_bending(backend, state) -> float:
    """Return the backend's own bending energy of ``state`` as ``E = ∫½H²`` (its declared scale removed)."""
    return backend.energy(state)["bending"] / backend.bending_scale


def measure(shape: str, n: int, backend_name: str, params: dict) -> dict:
    """Initialize ``backend_name`` on ``shape`` at ``n``³ and measure its field and mesh energies.

    Returns the energies, their relative errors against the exact value, the mesh's area
    and volume errors, its Euler characteristic beside the exact one and the seconds each
    measurement took.
    """
    grid = Grid.cube(n)
    T = make_transform(grid.shape, planner_effort="FFTW_ESTIMATE")
    d = SHAPES[shape][0](*grid.coords)
    ref = SHAPES[shape][1]
    backend = make_backend(backend_name, grid, T, MembranePhysics(), params)
    t0 = time.perf_counter()
    state = backend.initialize(d)
    e_field = field_bending(backend, state)
    t_field = time.perf_counter() - t0
    t0 = time.perf_counter()
    m = measure_surface(backend.indicator(state), grid.spacing, grid.origin,
                        profile=backend.indicator_profile)
    t_mesh = time.perf_counter() - t0
    return {
        "shape": shape, "backend": backend_name, "N": n,
        "eps_over_h": params.get("interface_width_cells", float("nan")),
        "exact": ref.bending_energy, "field_energy": e_field, "mesh_energy": m.bending_energy,
        "field_error": (e_field - ref.bending_energy) / ref.bending_energy,
        "mesh_error": (m.bending_energy - ref.bending_energy) / ref.bending_energy,
        "mesh_area_error": (m.area - ref.area) / ref.area,
        "mesh_volume_error": (m.volume - ref.volume) / ref.volume,
        "chi": m.euler_characteristic, "chi_exact": ref.euler_characteristic,
        "field_seconds": t_field, "mesh_seconds": t_mesh,
    }


def main() -> None:
    """Measure every backend, shape and grid size; write the CSV, figure and summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/curvature")
    sizes = [24, 32] if args.quick else [32, 48, 64, 96]
    widths = [2.5] if args.quick else [1.5, 2.5, 3.5]
    shape_names = ["sphere", "clifford_torus"] if args.quick else list(SHAPES)
    rows = []
    for backend in available_backends():
        variants = [{"interface_width_cells": w} for w in widths] if backend == "phasefield" else [{}]
        for params in variants:
            for shape in shape_names:
                for n in sizes:
                    rows.append(measure(shape, n, backend, params))
                    r = rows[-1]
                    print(f"{backend:10s} {shape:15s} N={n:3d} eps/h={r['eps_over_h']:.3g} "
                          f"field {r['field_error']:+.3e} "
                          f"mesh {r['mesh_error']:+.3e}", flush=True)
    cols = list(rows[0])
    atomic_write_text(args.out / "curvature.csv",
                      ",".join(cols) + "\n"
                      + "\n".join(",".join(repr(r[c]) if isinstance(r[c], float) else str(r[c]) for c in cols)
                                  for r in rows)
                      + "\n")

    fig, axes = figure(1, len(shape_names), size=(4.2, 3.6))
    for ax, shape in zip(axes[0], shape_names):
        for backend in available_backends():
            sub = [r for r in rows if r["shape"] == shape and r["backend"] == backend]
            for w in sorted({r["eps_over_h"] for r in sub}, key=lambda v: (math.isnan(v), v)):
                ss = [r for r in sub
                      if (r["eps_over_h"] == w) or (math.isnan(w) and math.isnan(r["eps_over_h"]))]
                lab = backend if math.isnan(w) else f"{backend} ε/h={w:g}"
                ax.loglog([r["N"] for r in ss], [abs(r["field_error"]) + 1e-16 for r in ss], "o-",
                          label=f"{lab}: field")
                ax.loglog([r["N"] for r in ss], [abs(r["mesh_error"]) + 1e-16 for r in ss], "s--",
                          label=f"{lab}: mesh")
        ax.set_title(shape)
        ax.set_xlabel("N")
        ax.set_ylabel("|relative error of ∫½H²|")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=6)
    save_figure(fig, args.out / "curvature.png")

    n_tab = 64 if 64 in sizes else sizes[-1]
    tab = [r for r in rows if r["N"] == n_tab and (r["backend"] != "phasefield" or r["eps_over_h"] == 2.5)]
    best = []
    for shape in shape_names:
        cands = [r for r in tab if r["shape"] == shape]
        if cands:
            b = min(cands, key=lambda r: abs(r["mesh_error"]))
            best.append({"shape": shape, "backend with the better mesh curvature": b["backend"],
                         "its mesh error (abs)": abs(b["mesh_error"])})
    sections = [
        "Field-based energy (the backend's own functional) against the mesh-extracted energy "
        "(common ruler) against the exact ∫½H².  Relative errors.",
        f"## At N = {n_tab} (phase field at ε/h = 2.5)\n\n" + markdown_table(
            tab, ["shape", "backend", "field_error", "mesh_error", "mesh_area_error", "chi", "field_seconds",
                  "mesh_seconds"],
            {"field_error": "+.3e", "mesh_error": "+.3e", "mesh_area_error": "+.2e", "field_seconds": ".3f",
             "mesh_seconds": ".3f"}),
        "## Equal cost (same N)\n\n" + markdown_table(best, list(best[0]) if best else ["shape"],
                                                       {"its mesh error (abs)": ".2e"}),
        "The phase field's *field* energy carries the diffuse-interface bias O(ε²) by design "
        "(phasefield.functional; the table's field_error column), while its zero level is "
        "the sharp surface to the accuracy of the profile: the mesh energy measures that surface.",
        "Figure: `curvature.png`; data: `curvature.csv`.",
    ]
    write_summary(args.out, "Curvature: field vs mesh vs exact",
                  f"python studies/curvature.py --out {args.out}" + (" --quick" if args.quick else ""),
                  sections)


if __name__ == "__main__":
    main()
