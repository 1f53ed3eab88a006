"""How large a step the phase-field backend takes: alone (energy decay) and on the paper's scene.

1. **No fluid.**  A prolate spheroid (semi-axes 1.2, 1.8; ε = 2.5h) relaxes from its tanh
   profile with both multipliers.  Without a fluid the dynamics depend on ``γt`` only, so
   the step is reported as ``γΔt``.  For each stabilization ``σ`` of the implicit symbol
   ``c = −γσ(ε/c0)(|k|² + 2/ε²)²``: the largest ``γΔt`` at which ``G_ε`` decreases at
   *every* one of :data:`STEPS` steps (*monotone*), and the largest at which the run stays
   bounded (*stable*).  Method: a geometric scan of ``γΔt`` (factor √2) from 1e-3; the
   limit is the largest scanned value below the first failure, refined by bisection
   between the two (8 halvings of the log-interval).  Also for penalties (``M_A``, with
   ``M_V = 1e4`` in the implicit symbol), against the backend's bound
   ``½/(γ M_A ⟨S_ε'²⟩)``.
2. **The paper's scene** (64³, ε = 0.2454, jet 50π, penalties, fully periodic; γ, ν, M
   from ``studies/phasefield_paper_scene.py``).  Fixed-step runs at CFL numbers (of the
   jet's 50π) from 0.1 up.  *Stable* = bounded over the whole ``t ∈ [0, 0.0257]`` (an
   explicit step that amplifies grid modes by a few per cent per step needs many steps
   to show it); *accurate* = ``G_ε``, ``Ekin`` and ``S_ε`` at ``T_s = 0.0257/6`` and the
   time integral of ``G_ε`` up to ``T_s`` within :data:`ACCURATE` (1 %) of the run at a
   quarter of the smallest step (every step divides ``T_s``: no interpolation).  The
   advective bound ``h/max|u|`` at CFL 1 is ``6.25e-4``; the paper used ``Δt = 3e-7``.

Usage::

    python studies/phasefield_stability.py --out DIR [--quick]

writes ``stability_no_fluid.csv``, ``stability_paper_scene.csv``, ``stability.png`` and
``summary.md`` into ``DIR``.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _common import figure, markdown_table, save_figure, write_summary  # noqa: E402

from eulerian_vesicle import shapes  # noqa: E402
from eulerian_vesicle.backend import ConstraintSpec, MembranePhysics  # noqa: E402
from eulerian_vesicle.fft import make_transform  # noqa: E402
from eulerian_vesicle.grid import Grid  # noqa: E402
from phasefield.backend import PhaseFieldBackend  # noqa: E402

#: Steps of each no-fluid run (γt up to 80 γΔt: the relaxation's knee is at γt ≈ 2).
STEPS = 80
#: Relative tolerance of "accurate" on the paper's scene.
ACCURATE = 0.01
#: Energy allowed above the initial one before a run counts as unbounded.
RUNAWAY = 10.0


def _relaxation(n: int, sigma: float, gamma_dt: float, mode: str, area_stiffness: float, T) -> dict:
    grid = Grid.cube(n)
    x, y, z = grid.coords
    d = np.broadcast_to(shapes.spheroid(x, y, z, 1.2, 1.8), grid.shape).copy()
    if mode == "multipliers":
        physics = MembranePhysics(area=ConstraintSpec("multipliers"), volume=ConstraintSpec("multipliers"))
    else:
        physics = MembranePhysics(
            area=ConstraintSpec("penalty", stiffness=area_stiffness),
            volume=ConstraintSpec("penalty", stiffness=1e4),
        )
    b = PhaseFieldBackend(grid, T, physics, mobility=1.0, stabilization=sigma)
    s = b.initialize(d)
    bound = b.max_stable_dt(s, None)
    energies = [sum(b.energy(s).values())]
    stable = True
    with np.errstate(all="ignore"):
        for _ in range(STEPS):
            s = b.advance(s, None, gamma_dt)
            e = sum(b.energy(s).values())
            energies.append(e)
            if not math.isfinite(e) or e > RUNAWAY * energies[0]:
                stable = False
                break
    inc = np.diff(energies)
    monotone = stable and bool(np.all(inc <= 1e-12 * abs(energies[0])))
    return {
        "stable": stable,
        "monotone": monotone,
        "max_increase": float(np.nanmax(inc)) if inc.size else 0.0,
        "final_energy": energies[-1],
        "bound": bound,
    }


def _limit(
    predicate, start: float = 1e-3, stop: float = 30.0, factor: float = math.sqrt(2.0), halvings: int = 8
):
    """Largest x (scan from ``start`` by ``factor``, then bisection in log) with
    ``predicate(x)`` true for every scanned value up to it; ``(limit, first_failure)``.
    """
    x, good, bad = start, None, None
    while x <= stop:
        if predicate(x):
            good = x
        else:
            bad = x
            break
        x *= factor
    if good is None or bad is None:
        return good, bad
    lo, hi = good, bad
    for _ in range(halvings):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if predicate(mid) else (lo, mid)
    return lo, hi


def no_fluid_study(n: int, sigmas, stiffnesses, T) -> list[dict]:
    """Largest monotone and bounded ``γΔt`` per ``σ`` (multipliers) and per ``M_A`` (penalties)."""
    rows = []
    for sigma in sigmas:
        cache = {}

        def run(gdt, key):
            if gdt not in cache:
                cache[gdt] = _relaxation(n, sigma, gdt, "multipliers", 0.0, T)
            return cache[gdt][key]

        t0 = time.perf_counter()
        mono, mono_fail = _limit(lambda g: run(g, "monotone"))
        stab, stab_fail = _limit(lambda g: run(g, "stable"))
        rows.append(
            {
                "mode": "multipliers",
                "sigma": sigma,
                "M_A": 0.0,
                "monotone_gamma_dt": mono,
                "first_non_monotone": mono_fail,
                "stable_gamma_dt": stab,
                "first_unstable": stab_fail,
                "bound_gamma_dt": float("inf"),
                "wall_s": time.perf_counter() - t0,
            }
        )
    for m in stiffnesses:
        cache = {}

        def run_penalty(gdt, key):
            if gdt not in cache:
                cache[gdt] = _relaxation(n, 1.0, gdt, "penalty", m, T)
            return cache[gdt][key]

        t0 = time.perf_counter()
        mono, mono_fail = _limit(lambda g: run_penalty(g, "monotone"), start=1e-6)
        stab, stab_fail = _limit(lambda g: run_penalty(g, "stable"), start=1e-6)
        bound = next(iter(cache.values()))["bound"]
        rows.append(
            {
                "mode": "penalty",
                "sigma": 1.0,
                "M_A": m,
                "monotone_gamma_dt": mono,
                "first_non_monotone": mono_fail,
                "stable_gamma_dt": stab,
                "first_unstable": stab_fail,
                "bound_gamma_dt": bound,
                "wall_s": time.perf_counter() - t0,
            }
        )
    return rows


def paper_scene_study(n: int, cfls, t_short: float, t_full: float, eps: float | None) -> list[dict]:
    """Each CFL: one run to ``t_full`` (stability: an explicit step that amplifies the
    grid modes by a few per cent needs many steps to show it) with a step that divides
    ``t_short`` (accuracy at ``t_short`` against the reference run).
    """
    from phasefield_paper_scene import (
        DEFAULT_AREA_STIFFNESS,
        DEFAULT_MOBILITY,
        DEFAULT_VISCOSITY,
        DEFAULT_VOLUME_STIFFNESS,
        JET,
        run_scene,
    )

    h = 2 * math.pi / n

    def one(cfl, t_end):
        m = max(1, math.ceil(t_short / (cfl * h / JET["amplitude"]) - 1e-9))
        dt = t_short / m
        with np.errstate(all="ignore"):
            r = run_scene(
                n,
                DEFAULT_MOBILITY,
                DEFAULT_VISCOSITY,
                DEFAULT_AREA_STIFFNESS,
                DEFAULT_VOLUME_STIFFNESS,
                cfl,
                t_end,
                eps=eps,
                dt=dt,
                slices=False,
                measure=False,
            )
        s = r["series"]
        at = s[m] if len(s) > m else s[-1]
        assert len(s) <= m or abs(at["t"] - t_short) < 1e-9 * t_short
        g = np.array([q["bending"] for q in s[: m + 1]])
        t = np.array([q["t"] for q in s[: m + 1]])
        finite = [q for q in s if math.isfinite(q["bending"])]
        return {
            "cfl": cfl,
            "dt": dt,
            "steps": r["steps"],
            "t_end": t_end,
            "status": r["status"],
            "t_reached": finite[-1]["t"] if finite else 0.0,
            "G": at["bending"],
            "Ekin": at["kinetic_energy"],
            "S": at["area"],
            "G_integral": float(np.trapezoid(g, t)),
            "G_end": s[-1]["bending"],
            "wall_s": r["stepping_s"],
            "backend_bound": r["bounds"]["backend"],
            "advective_cfl1": r["bounds"]["advective_cfl1"],
        }

    ref = one(min(cfls) / 4, t_short)
    rows = [dict(ref, reference=True)]
    for cfl in sorted(cfls):
        row = one(cfl, t_full)
        row["reference"] = False
        ok = row["status"] == "completed" and math.isfinite(row["G_end"])
        if math.isfinite(row["G"]):
            errs = {k: abs(row[k] / ref[k] - 1) for k in ("G", "Ekin", "S", "G_integral")}
            row.update({f"err_{k}": v for k, v in errs.items()})
            row["accurate"] = ok and max(errs.values()) <= ACCURATE
        else:
            row["accurate"] = False
        rows.append(row)
    return rows


def main() -> None:
    """Run both parts and write the CSVs, the figure and the summary."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="studies/results/phasefield_stability")
    p.add_argument("--quick", action="store_true", help="tiny sizes, under a minute, same outputs")
    p.add_argument("--skip-scene", action="store_true", help="only the no-fluid part")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.quick:
        n_nf, sigmas, stiffnesses = 16, (1.0, 2.0), (10.0,)
        n_sc, cfls, t_full, eps = 32, (0.1, 0.4, 1.6), 0.0257 / 2, None  # the paper's ε at ε/h = 1.25
    else:
        n_nf, sigmas, stiffnesses = 32, (1.0, 1.5, 2.0, 4.0), (10.0, 100.0)
        n_sc, cfls, t_full, eps = 64, (0.1, 0.2, 0.3, 0.5, 0.8, 1.2), 0.0257, None
    t_short = t_full / 6
    T = make_transform((n_nf,) * 3, planner_effort="FFTW_ESTIMATE")
    t0 = time.perf_counter()
    nf = no_fluid_study(n_nf, sigmas, stiffnesses, T)
    nf_s = time.perf_counter() - t0
    with open(out / "stability_no_fluid.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(nf[0]))
        w.writeheader()
        w.writerows(nf)
    sc = []
    if not args.skip_scene:
        t0 = time.perf_counter()
        sc = paper_scene_study(n_sc, cfls, t_short, t_full, eps)
        sc_s = time.perf_counter() - t0
        keys = sorted({k for r in sc for k in r})
        with open(out / "stability_paper_scene.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(sc)

    fig, axes = figure(1, 2, size=(5.2, 3.8))
    ax = axes[0][0]
    mult = [r for r in nf if r["mode"] == "multipliers"]
    ax.plot(
        [r["sigma"] for r in mult],
        [r["monotone_gamma_dt"] or np.nan for r in mult],
        "o-",
        label="G_ε monotone",
    )
    ax.plot(
        [r["sigma"] for r in mult], [r["stable_gamma_dt"] or np.nan for r in mult], "s--", label="bounded"
    )
    ax.set_xlabel("stabilization σ")
    ax.set_ylabel("largest γΔt")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title(f"no fluid, prolate spheroid, {n_nf}³", fontsize=9)
    ax = axes[0][1]
    if sc:
        rows = [r for r in sc if not r["reference"]]
        for k, lab in (
            ("err_G", "G_ε"),
            ("err_Ekin", "Ekin"),
            ("err_S", "S_ε"),
            ("err_G_integral", "∫G_ε dt"),
        ):
            ax.plot([r["cfl"] for r in rows], [r.get(k, np.nan) for r in rows], "o-", label=lab)
        ax.axhline(ACCURATE, color="k", lw=0.6)
        for r in rows:
            if r["status"] != "completed":
                ax.axvline(r["cfl"], color="r", lw=0.6)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("CFL (Δt·50π/h)")
        ax.set_ylabel("relative error")
        ax.legend(fontsize=7)
        ax.set_title(f"paper's scene, {n_sc}³, errors at t = {t_short:.3g}", fontsize=9)
    save_figure(fig, out / "stability.png")

    sections = [
        "## 1. No fluid: largest γΔt (prolate spheroid, multipliers or penalties)\n\n"
        f"{n_nf}³, ε = 2.5h, {STEPS} steps from the tanh profile ({nf_s:.0f} s).  "
        "'first ...' is the bisection's "
        "upper end: the smallest step seen to fail.\n\n"
        + markdown_table(
            nf,
            [
                "mode",
                "sigma",
                "M_A",
                "monotone_gamma_dt",
                "first_non_monotone",
                "stable_gamma_dt",
                "first_unstable",
                "bound_gamma_dt",
            ],
        )
    ]
    if sc:
        from phasefield_paper_scene import (
            DEFAULT_AREA_STIFFNESS,
            DEFAULT_MOBILITY,
            DEFAULT_VISCOSITY,
            DEFAULT_VOLUME_STIFFNESS,
        )

        good = [r for r in sc if not r["reference"] and r["accurate"]]
        stable = [r for r in sc if not r["reference"] and r["status"] == "completed"]
        sections.append(
            "## 2. The paper's scene: largest stable and accurate Δt\n\n"
            f"{n_sc}³, γ = {DEFAULT_MOBILITY:g}, ν = {DEFAULT_VISCOSITY:g}, "
            f"M_A = {DEFAULT_AREA_STIFFNESS:g}, "
            f"M_V = {DEFAULT_VOLUME_STIFFNESS:g}.  Stability: each run to t = {t_full:g}; accuracy at "
            f"t = {t_short:.4g} against the run at CFL {sc[0]['cfl']:g} "
            f"(Δt = {sc[0]['dt']:.3g}).  Advective step at CFL 1: {sc[0]['advective_cfl1']:.3g}; "
            "the backend's own "
            f"bound at t = 0: {sc[0]['backend_bound']:.3g} ({sc_s:.0f} s).\n\n"
            + markdown_table(
                sc,
                [
                    "cfl",
                    "dt",
                    "steps",
                    "status",
                    "t_reached",
                    "err_G",
                    "err_Ekin",
                    "err_S",
                    "err_G_integral",
                    "accurate",
                    "G_end",
                    "wall_s",
                ],
            )
            + f"\n\nLargest stable: CFL {max(r['cfl'] for r in stable) if stable else float('nan'):g}; "
            "largest "
            f"accurate (all four within {ACCURATE:.0%}): "
            f"CFL {max(r['cfl'] for r in good) if good else float('nan'):g} "
            f"(Δt = {max(r['dt'] for r in good) if good else float('nan'):.3g})."
        )
    write_summary(
        out,
        "Phase-field step limits",
        "python studies/phasefield_stability.py --out " + str(out) + (" --quick" if args.quick else ""),
        sections,
    )
    print((out / "summary.md").read_text())


if __name__ == "__main__":
    main()
