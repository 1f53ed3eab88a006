"""What a large step costs the phase field: SAV against ETD2 on a relaxation, step by step.

The relaxed SAV scheme (the default, ``docs/phasefield.md``) decreases a modified
energy at every ``Δt``; ETD2 is second order but bounded.  On the shipped
``ellipsoid_relaxation`` (both multipliers, no fluid; here with ``γ = 1`` so that time
is ``γt``) from a prolate and from an oblate spheroid, each scheme runs a sweep of
steps to ``γt = 5``.  Per run: whether it completed, whether its interface energy ever
rose between outputs (the energy law forbids it), and the errors of the mesh-measured
bending energy ``∫½H² dS`` of the zero level at ``γt = 1`` (mid-relaxation, where the
step's error shows) and at the end, against the ETD2 run at the smallest step (a
second-order scheme at a 20–200 times smaller step than the runs it judges).

Run: ``python studies/calibration/phasefield_step_cost.py [--out studies/results/phasefield_step_cost]
[--quick]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # studies/: _common

from _common import figure, floats, markdown_table, parse_args, save_figure, write_summary  # noqa: E402

from eulerian_vesicle.run.harness import Study, Variant  # noqa: E402

#: Mobility of the sweep: with no fluid the dynamics depend on ``γt`` alone, so ``γ = 1``
#: makes the steps values of ``γΔt``.
MOBILITY = 1.0
#: End of the relaxation (``γt``): past the knee of the prolate's relaxation.
T_END = 5.0
#: Output spacing (a whole multiple of every step of the sweep).
OUTPUT_INTERVAL = 1.0
#: The time at which the mid-relaxation error is read.
T_MID = 1.0
#: Steps of the sweep (``γΔt``); the first is the reference (ETD2).
STEPS = (0.001, 0.005, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0)
QUICK_STEPS = (0.005, 0.05, 0.5)
#: Semi-axes (equatorial, polar) of the two starts; reduced volumes 0.96 and ≈ 0.7.
SHAPES = {"prolate": (1.2, 1.8), "oblate": (2.4, 0.75)}
#: An energy rise between outputs above this fraction of the initial energy counts as a
#: violation of the energy law (round-off is 1e-13).
RISE_TOLERANCE = 1e-9


def _variant(shape: str, scheme: str, dt: float, n: int) -> Variant:
    a, c = SHAPES[shape]
    ov = (
        f"grid.n={n}",
        f"phasefield.mobility={MOBILITY!r}",
        f'phasefield.scheme="{scheme}"',
        f"time.t_end={T_END!r}",
        f"time.dt={dt!r}",
        f"time.output_interval={OUTPUT_INTERVAL!r}",
        f"shape.equatorial={a!r}",
        f"shape.polar={c!r}",
    )
    return Variant("ellipsoid_relaxation", ov, {"shape": shape, "scheme": scheme, "gamma_dt": dt, "N": n})


def _at(rows, key, t):
    ts = floats(rows, "t")
    vals = floats(rows, key)
    k = min(range(len(ts)), key=lambda i: abs(ts[i] - t)) if ts else None
    return vals[k] if k is not None and abs(ts[k] - t) < 1e-9 + 1e-6 * t else math.nan


def main() -> None:
    """Run the sweep, tabulate it against the reference and write the summary."""
    args = parse_args(__doc__.splitlines()[0], "studies/results/phasefield_step_cost")
    n = 24 if args.quick else 32
    steps = QUICK_STEPS if args.quick else STEPS
    shapes = ["prolate"] if args.quick else list(SHAPES)
    variants = [_variant(s, sch, dt, n) for s in shapes for sch in ("sav", "etd2") for dt in steps]
    study = Study(args.out / "runs", workers=args.workers)
    table = study.run(variants)
    rows = []
    for shape in shapes:
        ref_row = next(
            r for r in table if r["shape"] == shape and r["scheme"] == "etd2" and r["gamma_dt"] == steps[0]
        )
        ref = Study.diagnostics(ref_row)
        e_mid_ref, e_end_ref = _at(ref, "mesh_bending_energy", T_MID), _at(ref, "mesh_bending_energy", T_END)
        for r in table:
            if r["shape"] != shape:
                continue
            d = Study.diagnostics(r)
            energy = floats(d, "interface_energy")
            rises = [b - a for a, b in zip(energy, energy[1:])]
            worst = max(rises) if rises else math.nan
            completed = r.get("status") == "completed" and len(energy) > 0 and math.isfinite(energy[-1])
            v0, v1 = (floats(d, "mesh_volume") or [math.nan])[0], (floats(d, "mesh_volume") or [math.nan])[-1]
            rows.append(
                {
                    "shape": shape,
                    "scheme": r["scheme"],
                    "gamma_dt": r["gamma_dt"],
                    "status": r.get("status", "?"),
                    "energy_rises": bool(completed and worst > RISE_TOLERANCE * energy[0]),
                    "mid_error": (_at(d, "mesh_bending_energy", T_MID) / e_mid_ref - 1)
                    if completed
                    else math.nan,
                    "end_error": (_at(d, "mesh_bending_energy", T_END) / e_end_ref - 1)
                    if completed
                    else math.nan,
                    "mesh_volume_drift": (v1 / v0 - 1) if completed else math.nan,
                    "steps": r.get("steps", math.nan),
                    "stepping_s": r.get("stepping_time_s", r.get("wall_time_s", math.nan)),
                }
            )
    cols = list(rows[0])
    csv = ",".join(cols) + "\n" + "\n".join(",".join(str(r[c]) for c in cols) for r in rows) + "\n"
    from eulerian_vesicle.storage import atomic_write_text

    atomic_write_text(args.out / "step_cost.csv", csv)

    fig, axes = figure(1, len(shapes), size=(4.6, 3.6))
    for ax, shape in zip(axes[0], shapes):
        for scheme, style in (("sav", "o-"), ("etd2", "s--")):
            sub = [
                r for r in rows if r["shape"] == shape and r["scheme"] == scheme and r["gamma_dt"] != steps[0]
            ]
            ok = [r for r in sub if math.isfinite(r["mid_error"])]
            ax.loglog(
                [r["gamma_dt"] for r in ok], [abs(r["mid_error"]) + 1e-16 for r in ok], style, label=scheme
            )
            bad = [r for r in sub if not math.isfinite(r["mid_error"]) or r["energy_rises"]]
            if bad:
                ax.plot(
                    [r["gamma_dt"] for r in bad],
                    [1.0] * len(bad),
                    "x",
                    color="red",
                    label=f"{scheme}: failed or energy rose",
                )
        ax.set_title(f"{shape}, {n}³")
        ax.set_xlabel("γΔt")
        ax.set_ylabel(f"|error of mesh ∫½H² at γt = {T_MID:g}|")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, args.out / "step_cost.png")

    findings = []
    for shape in shapes:
        for scheme in ("sav", "etd2"):
            sub = [r for r in rows if r["shape"] == shape and r["scheme"] == scheme]
            good = (
                ", ".join(
                    f"{r['gamma_dt']:g}"
                    for r in sub
                    if math.isfinite(r["mid_error"]) and not r["energy_rises"]
                )
                or "none"
            )
            tried = ", ".join(f"{r['gamma_dt']:g}" for r in sub)
            findings.append(
                f"- **{shape}, {scheme}**: energy law kept and run completed at γΔt = {good} (of {tried})."
            )
    sections = [
        "## Findings\n\n" + "\n".join(findings),
        f"## Every run ({n}³, ε/h = 2.5, both multipliers, no fluid; "
        f"reference: ETD2 at γΔt = {steps[0]:g})\n\n"
        + markdown_table(
            rows,
            cols,
            {"mid_error": "+.2e", "end_error": "+.2e", "mesh_volume_drift": "+.2e", "stepping_s": ".1f"},
        ),
        "Figure: `step_cost.png`; data: `step_cost.csv`.",
    ]
    write_summary(
        args.out,
        "Phase field: the accuracy cost of a large step (SAV against ETD2)",
        f"python studies/calibration/phasefield_step_cost.py --out {args.out}"
        + (" --quick" if args.quick else ""),
        sections,
    )


if __name__ == "__main__":
    main()
