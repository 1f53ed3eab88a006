"""Volume leak study: the zero level's volume under ``∫φ`` and ``∫(3φ − φ³)/2``, against ε and |Ω|.

How the paper's ``V = ∫φ`` and the default ``V = ∫(3φ − φ³)/2`` hold the enclosed
volume of the zero level.  With a volume multiplier ``λ ≠ 0`` the bulk functional
``∫φ`` shifts both bulk phases by ``δ ≈ −λ c0 ε³/4`` (``c0 = 8√2/3``,
``docs/phasefield.md``) while ``∫φ`` itself is held, so the zero level ``φ = 0`` must
give up ``|Ω| δ/2`` of enclosed volume: the *leak*, expected ``∝ ε³ |Ω|`` as long as
``λ`` does not change.  The interface functional's variation vanishes in the bulk, so
its multiplier cannot shift the bulk phases.

Base scene: the shipped ``ellipsoid_relaxation`` (a prolate spheroid, semi-axes 1.3 and
2.0, relaxing with both multipliers, no fluid), run to ``γt =`` :data:`GAMMA_T_END` with
the energy-stable SAV step.  Three scans, each for both functionals:

* **A** ε/h at fixed N (:data:`N_EPS_SCAN`, box 2π): ε and ε/h together;
* **B** N at fixed ε/h = 2.5 (box 2π): ε and h together;
* **C** the box ``L = N h`` at fixed h = 2π/32 and ε = 2.5h: the same vesicle, the same
  discretization, ``|Ω|`` over 8×.

Measured per run (``diagnostics.csv`` and the final ``checkpoint.npz``): the relative
drift, end against start, of the marching-cubes zero level's volume and area (the
ruler) and of the backend's own volume and area (held to round-off); the zero level's
reduced volume ``v = 6√π V/A^{3/2}`` (1 for a sphere: the leak has nowhere to go beyond
it); the far-field bulk value ``δ = φ + 1`` at the box corner (the node farthest from the
vesicle) against ``−λ c0 ε³/4`` from the final multiplier; the leak that far-field shift
accounts for, ``−δ|Ω|/(2V₀)``; and the *linear* leak ``λ* c0 ε³ |Ω|/(8V₀)`` that the
equilibrium multiplier ``λ*`` of the same cell (taken from its interface-functional run,
which reaches the prolate equilibrium) would cost the bulk functional if it did not
saturate.

Run: ``python studies/volume_leak.py --out studies/results/volume_leak [--quick] [--workers 1]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import figure, fitted_exponent, markdown_table, parse_args, save_figure, write_summary  # noqa: E402

from eulerian_vesicle.run.harness import Study, Variant  # noqa: E402
from eulerian_vesicle.storage import load_checkpoint  # noqa: E402
from phasefield.functional import BENDING_NORMALIZATION  # noqa: E402

SCENE = "ellipsoid_relaxation"
FUNCTIONALS = ("bulk", "interface")
#: The scene's box (2π) and its spacing at 32³: scan C keeps this h and varies N = L/h.
BASE_LENGTH = 2.0 * math.pi
BASE_N = 32
BASE_EPS_CELLS = 2.5
#: Scan A's grid (ε/h varies at this N) and its widths.
N_EPS_SCAN = 48
EPS_CELLS = (2.0, 2.5, 3.0, 3.5, 4.0)
#: Scan B's grids (ε = 2.5h) and scan C's (L = N·2π/32, so |Ω| spans (64/32)³ = 8×).
N_SCAN = (32, 40, 48, 64)
BOX_N = (32, 40, 48, 64)
#: The scene's mobility γ = 1e-2 is kept; the relaxation depends on γt only (no fluid).
MOBILITY = 1e-2
#: End time in γt and the step γΔt.  The interface functional's runs settle to round-off
#: well before the end.  The bulk functional's inflation towards a sphere is slow (its
#: drive, the multiplier, vanishes at the sphere) and limited by the number of steps, not
#: by γt: SAV is stable at any step but its first-order error slows the relaxation at
#: large steps.  Measured at 48³, ε/h = 2, bulk: 600 steps of γΔt = 0.025 reach reduced
#: volume 0.9886, 600 of 0.1 reach 0.9924, 500 of 0.3 reach 0.9903 (from 0.9555).
GAMMA_T_END = 60.0
GAMMA_DT = 0.1
OUTPUTS = 20
#: The quick mode: two grids and widths, a short run (the outputs, not the physics).
#: (Scan C starts at 32: a 24³ box of spacing 2π/32 is too small for the vesicle.)
QUICK = dict(n_eps=24, eps_cells=(2.0, 3.0), n_scan=(24, 32), box_n=(32, 40),
             gamma_t=2.0, gamma_dt=0.1, outputs=2)
#: "Settled": relative change of E over the last tenth of the run.
SETTLED_TOL = 1e-3
#: A zero level with v above this is called a sphere (the leak has saturated).
SPHERE_V = 0.995


def reduced_volume(volume: float, area: float) -> float:
    """``6√π V / A^{3/2}``: 1 for a sphere, < 1 for any other closed surface."""
    return 6.0 * math.sqrt(math.pi) * volume / area**1.5


def cells(cfg: dict) -> dict:
    """Collect the unique (N, L, ε/h) cells of the three scans, each with its scans' letters."""
    out: dict[tuple, set] = {}
    h0 = BASE_LENGTH / BASE_N
    for c in cfg["eps_cells"]:
        out.setdefault((cfg["n_eps"], BASE_LENGTH, c), set()).add("A")
    for n in cfg["n_scan"]:
        out.setdefault((n, BASE_LENGTH, BASE_EPS_CELLS), set()).add("B")
    for n in cfg["box_n"]:
        # At N = 32 the box is exactly the scene's 2π: the same cell (and run) as scan B's.
        length = BASE_LENGTH if n == BASE_N else n * h0
        out.setdefault((n, length, BASE_EPS_CELLS), set()).add("C")
    return out


def variants(cfg: dict) -> list[Variant]:
    """Build both functionals' variants of every cell, labelled for the table."""
    t_end = cfg["gamma_t"] / MOBILITY
    dt = cfg["gamma_dt"] / MOBILITY
    steps_per_output = max(1, round(t_end / dt / cfg["outputs"]))
    fixed = ["output.ply=false", f"phasefield.mobility={MOBILITY!r}", f"time.t_end={t_end!r}",
             f"time.dt={dt!r}", f"time.output_interval={steps_per_output * dt!r}"]
    out = []
    for (n, length, c), scans in cells(cfg).items():
        for f in FUNCTIONALS:
            ov = fixed + [f'phasefield.volume_functional="{f}"', f"grid.n={n}", f"grid.length={length!r}",
                          f"phasefield.interface_width_cells={c!r}"]
            label = {"functional": f, "scans": "".join(sorted(scans)), "N": n, "L": length, "eps_over_h": c}
            out.append(Variant(SCENE, tuple(ov), label))
    return out


def measure(row: dict) -> dict:
    """One run's drifts, reduced volumes, multipliers and far-field shift."""
    d = Study.diagnostics(row)
    first, last = d[0], d[-1]

    def drift(key):
        return float(last[key]) / float(first[key]) - 1.0

    n, length, c = row["N"], row["L"], row["eps_over_h"]
    h = length / n
    eps = c * h
    box = length**3
    v0 = float(first["mesh_volume"])
    energy = [float(x["interface_energy"]) for x in d]
    tenth = max(0, len(d) - 1 - max(1, (len(d) - 1) // 10))
    _, arrays = load_checkpoint(Path(row["run_dir"]) / "checkpoint.npz")
    phi = arrays["interface/phi"]
    lam = float(arrays["interface/volume_multiplier"])
    # Node 0 is the corner (−L/2, −L/2, −L/2): the farthest from the centred vesicle.
    far = float(phi[0, 0, 0]) + 1.0
    shift_pred = -lam * BENDING_NORMALIZATION * eps**3 / 4.0
    return {
        "functional": row["functional"], "scans": row["scans"], "N": n, "L": length, "eps_over_h": c,
        "eps": eps, "h": h, "box_volume": box, "box_over_vesicle": box / v0,
        "status": row["status"], "steps": row["steps"], "t_end": float(last["t"]),
        "mesh_volume_drift": drift("mesh_volume"), "mesh_area_drift": drift("mesh_area"),
        "backend_volume_drift": drift("volume"), "backend_area_drift": drift("area"),
        "reduced_volume_start": reduced_volume(v0, float(first["mesh_area"])),
        "reduced_volume_end": reduced_volume(float(last["mesh_volume"]), float(last["mesh_area"])),
        "energy_end": energy[-1], "energy_last_tenth_change": (energy[-1] - energy[tenth]) / energy[-1],
        "volume_multiplier": lam, "area_multiplier": float(arrays["interface/area_multiplier"]),
        "far_field_shift": far, "shift_from_multiplier": shift_pred,
        "far_over_predicted": far / shift_pred if shift_pred != 0 else math.nan,
        "leak_from_far_field": -far * box / (2.0 * v0),
        "wall_time_s": row["wall_time_s"], "run_dir": row["run_dir"],
    }


def add_pairs(table: list[dict]) -> None:
    """Give each bulk row its cell's interface drift, the excess over it, and the linear leak.

    The linear leak uses the interface run's multiplier: that run reaches the prolate
    equilibrium, so its ``λ`` is the one the bulk functional would need to hold there.
    """
    by_cell = {(r["N"], r["L"], r["eps_over_h"]): r for r in table if r["functional"] == "interface"}
    for r in table:
        ref = by_cell.get((r["N"], r["L"], r["eps_over_h"]))
        if r["functional"] != "bulk" or ref is None:
            continue
        r["interface_mesh_volume_drift"] = ref["mesh_volume_drift"]
        r["excess_drift"] = r["mesh_volume_drift"] - ref["mesh_volume_drift"]
        r["linear_leak"] = (ref["volume_multiplier"] * BENDING_NORMALIZATION * r["eps"] ** 3 * r["box_volume"]
                            / (8.0 * (r["box_volume"] / r["box_over_vesicle"])))


def scan(table, functional, letter):
    """Rows of one functional in one scan, ordered by box volume, then ε."""
    rows = [r for r in table if r["functional"] == functional and letter in r["scans"]]
    return sorted(rows, key=lambda r: (r["box_volume"], r["eps"]))


def main() -> None:
    """Run the three scans for both functionals; write the CSV, the figure and the summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/volume_leak")
    cfg = QUICK if args.quick else dict(n_eps=N_EPS_SCAN, eps_cells=EPS_CELLS, n_scan=N_SCAN, box_n=BOX_N,
                                        gamma_t=GAMMA_T_END, gamma_dt=GAMMA_DT, outputs=OUTPUTS)
    study = Study(args.out, workers=args.workers, scheduler=args.scheduler)
    rows = study.run(variants(cfg))
    table = [measure(r) for r in rows]
    add_pairs(table)
    Study.write_table(table, args.out / "volume_leak.csv")

    # Fitted exponents: ε over scans A and B, |Ω| over scan C.
    quantities = [("mesh_volume_drift", "zero-level volume drift"),
                  ("far_field_shift", "far-field shift δ"), ("leak_from_far_field", r"−δ\|Ω\|/(2V₀)"),
                  ("linear_leak", r"linear leak λ*c0ε³\|Ω\|/(8V₀)")]
    fits = []
    for f in FUNCTIONALS:
        for key, name in quantities:
            # The interface runs' far field sits at the tails of the profile (|δ| ≤ 2e-4,
            # no multiplier in it): its exponents would fit noise.
            if f == "interface" and key != "mesh_volume_drift":
                continue
            a, b, c = scan(table, f, "A"), scan(table, f, "B"), scan(table, f, "C")

            def exponent(rows, x):
                return fitted_exponent([r[x] for r in rows], [r.get(key, math.nan) for r in rows])

            fits.append({"functional": f, "quantity": name,
                         "ε exponent, A (ε/h at N fixed)": exponent(a, "eps"),
                         "ε exponent, B (N at ε/h fixed)": exponent(b, "eps"),
                         r"\|Ω\| exponent, C": exponent(c, "box_volume")})

    fig, axes = figure(1, 2, size=(5.4, 4.2))
    ax_e, ax_b = axes[0]
    style = {"bulk": "C3", "interface": "C0"}
    for f in FUNCTIONALS:
        for letter, mk in (("A", "o-"), ("B", "s--")):
            s = scan(table, f, letter)
            s.sort(key=lambda r: r["eps"])
            ax_e.loglog([r["eps"] for r in s], [abs(r["mesh_volume_drift"]) for r in s], mk, color=style[f],
                        label=f"{f}, scan {letter}")
        s = scan(table, f, "C")
        ax_b.loglog([r["box_over_vesicle"] for r in s], [abs(r["mesh_volume_drift"]) for r in s], "o-",
                    color=style[f], label=f"{f}: measured")
    for letter, mk in (("A", "^:"), ("B", "v:")):
        s = sorted(scan(table, "bulk", letter), key=lambda r: r["eps"])
        ax_e.loglog([r["eps"] for r in s], [abs(r.get("linear_leak", math.nan)) for r in s], mk, color="0.4",
                    label=f"bulk linear leak λ*c0ε³|Ω|/8V₀, {letter}")
    s = scan(table, "bulk", "C")
    ax_b.loglog([r["box_over_vesicle"] for r in s], [abs(r.get("linear_leak", math.nan)) for r in s], "^:",
                color="0.4", label="bulk linear leak λ*c0ε³|Ω|/8V₀")
    headroom = [1.0 / r["reduced_volume_start"] - 1.0 for r in table]
    for ax in (ax_e, ax_b):
        # v ∝ V at fixed area: a sphere of the vesicle's area holds 1/v₀ − 1 more volume.
        ax.axhline(float(np.median(headroom)), color="0.7", lw=0.8, ls="-.")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_ylabel("|relative drift of the zero level's volume|")
        ax.legend(fontsize=6)
    ax_e.set_xlabel("ε")
    ax_b.set_xlabel("|Ω| / V_vesicle (ε = 2.5h, h = 2π/32)")
    ax_e.set_title(f"against ε (γt = {cfg['gamma_t']:g}); dash-dot: inflation to a sphere", fontsize=8)
    ax_b.set_title("against the box volume", fontsize=8)
    save_figure(fig, args.out / "volume_leak.png")

    cols = ["functional", "scans", "N", "L", "eps_over_h", "eps", "box_over_vesicle", "mesh_volume_drift",
            "mesh_area_drift", "backend_volume_drift", "backend_area_drift", "reduced_volume_start",
            "reduced_volume_end", "energy_last_tenth_change", "volume_multiplier", "far_field_shift",
            "far_over_predicted", "leak_from_far_field", "linear_leak", "wall_time_s"]
    fmt = {"L": ".3f", "eps": ".3f", "box_over_vesicle": ".1f", "mesh_volume_drift": "+.2e",
           "mesh_area_drift": "+.2e",
           "backend_volume_drift": "+.1e", "backend_area_drift": "+.1e", "reduced_volume_start": ".4f",
           "reduced_volume_end": ".4f", "energy_last_tenth_change": "+.1e", "volume_multiplier": ".3g",
           "far_field_shift": "+.2e", "far_over_predicted": ".3f", "leak_from_far_field": "+.2e",
           "linear_leak": "+.2e", "wall_time_s": ".0f"}
    ordered = sorted(table, key=lambda r: (r["functional"], r["scans"], r["box_volume"], r["eps"]))

    bulk = [r for r in table if r["functional"] == "bulk"]
    inter = [r for r in table if r["functional"] == "interface"]
    n_sphere = sum(r["reduced_volume_end"] > SPHERE_V for r in bulk)
    unsettled = [r for r in table
                 if abs(r["energy_last_tenth_change"]) > SETTLED_TOL or r["status"] != "completed"]
    worst_backend = max(max(abs(r["backend_volume_drift"]), abs(r["backend_area_drift"])) for r in table)
    ratio_over = [r["linear_leak"] / (1.0 / r["reduced_volume_start"] - 1.0)
                  for r in bulk if "linear_leak" in r]
    lam_ratio = [r["volume_multiplier"] / p["volume_multiplier"] for r in bulk for p in inter
                 if (p["N"], p["L"], p["eps_over_h"]) == (r["N"], r["L"], r["eps_over_h"])]
    fp = [r["far_over_predicted"] for r in bulk if math.isfinite(r["far_over_predicted"])]
    res_far = [r["mesh_volume_drift"] - r["leak_from_far_field"] for r in bulk]

    def rng(vals, f=".2e"):
        vals = [v for v in vals if math.isfinite(v)]
        if not vals:
            return "n/a"
        lo, hi = f"{min(vals):{f}}", f"{max(vals):{f}}"
        return lo if lo == hi else f"{lo} … {hi}"

    findings = [
        f"- **Held functionals.** The backend's own volume and area move by at most {worst_backend:.1e} "
        f"(relative) in every run: both functionals hold what they define to round-off.",
        f"- **Bulk `∫φ`.** The zero level's volume grows by "
        f"{rng([r['mesh_volume_drift'] for r in bulk], '+.2%')} "
        f"(interface `∫g(φ)`: {rng([r['mesh_volume_drift'] for r in inter], '+.2%')} in the same cells). "
        f"{n_sphere} of {len(bulk)} bulk runs end with the zero level a sphere (reduced volume > {SPHERE_V}, "
        f"from {rng([r['reduced_volume_start'] for r in bulk], '.3f')} at the start; interface runs end at "
        f"{rng([r['reduced_volume_end'] for r in inter], '.3f')}).",
        f"- **Saturation.** The linear leak the equilibrium multiplier would cost, λ*c0ε³|Ω|/(8V₀), is "
        f"{rng(ratio_over, '.2g')} times the volume the vesicle can gain before it is a sphere at its area "
        f"(1/v₀ − 1 = {float(np.median(headroom)):.2%}). Where that ratio exceeds 1 the leak cannot be "
        f"linear: the vesicle inflates until it is a sphere, where the multiplier falls (λ_bulk/λ* = "
        f"{rng(lam_ratio, '.2f')}) "
        f"and the bulk shift δ absorbs what the constraint leaves over. The drift's exponents below are then "
        f"those of the saturated state, not of the leak law.",
        f"- **Mechanism.** The far-field shift δ at the box corner is {rng(fp, '.3f')} times −λc0ε³/4 "
        f"of the final multiplier (bulk runs; interface runs: |δ| ≤ "
        f"{max(abs(r['far_field_shift']) for r in inter):.1e}). "
        f"The leak it accounts for, −δ|Ω|/(2V₀), leaves {rng(res_far, '+.2%')} of the bulk drift "
        f"(the change of the curvature bias 4I_g ε²∫H dS from the prolate start to the spherical end, "
        f"and the profile's own relaxation).",
        f"- **Settled.** E changes by at most {max(abs(r['energy_last_tenth_change']) for r in table):.1e} "
        f"(relative) over the last tenth of the runs ({len(unsettled)} above {SETTLED_TOL:g}"
        + (": " + ", ".join(f"{r['functional']} N={r['N']} L={r['L']:.2f} ε/h={r['eps_over_h']:g}"
                            for r in unsettled) if unsettled else "") + ").",
    ]
    sections = [
        "## Findings\n\n" + "\n".join(findings),
        f"Scene `{SCENE}` (prolate spheroid 1.3 × 2.0, both multipliers, no fluid), γ = {MOBILITY:g}, "
        f"γt = {cfg['gamma_t']:g} at γΔt = {cfg['gamma_dt']:g} (SAV). Drifts: end against start (t = 0, "
        "the tanh profile of the pseudo-distance). Scans: A = ε/h at N fixed, B = N at ε/h = 2.5 (box 2π), "
        "C = box L = N·2π/32 at ε = 2.5·2π/32. `linear_leak` (bulk rows) uses the multiplier of the "
        "interface run in the same cell.",
        "## Fitted exponents (log-log least squares of |quantity|)\n\n" + markdown_table(
            fits, list(fits[0]), {k: "+.2f" for k in fits[0] if "exponent" in k}),
        "## Every run\n\n" + markdown_table(ordered, cols, fmt),
        f"Figure: `volume_leak.png`; data: `volume_leak.csv`. Total wall time of the runs "
        f"{sum(r['wall_time_s'] for r in table):.0f} s.",
    ]
    write_summary(args.out, "Volume leak of the bulk and interface volume functionals",
                  "python studies/volume_leak.py " + " ".join(sys.argv[1:]), sections)


if __name__ == "__main__":
    main()
