"""How far the diffuse energies G_ε and S_ε sit from the sharp ones, over ε and ε/h.

Two shapes whose parallel surfaces differ (for a sphere every parallel sphere has the
same ``∫½H² = 2π`` and there is no bias at all): the Clifford torus ``R = √2 r``
(``E = π²``) and a prolate spheroid.  The phase field is the tanh profile of the exact
signed distance, ``φ = tanh(d/(√2ε))``.

Theory (what the tables are compared with).  For that profile ``|∇d| = 1`` and
``φ'' = (φ³ − φ)/ε²`` give ``W = φ'(d) Δd = −2φ'(d) H_d`` exactly, with ``H_d`` the
mean curvature of the level set ``{d = s}``, the parallel surface at depth ``s``.  By
the coarea formula

    G_ε = ∫ w_ε(s) e(s) ds,   S_ε = ∫ w_ε(s) A(s) ds,   w_ε = φ'² / ∫φ'² = 3 sech⁴(s/√2ε) / (4√2 ε),

where ``e(s) = ∫ ½ H_s² dS_s`` and ``A(s)`` are the bending energy and area of the
parallel surface.  With ``k_i(s) = k_i/(1 − k_i s)`` and ``dS_s = (1 − 2Hs + Ks²) dS``,

    e(s) = ∫_Σ ½ (H − K s)² / (1 − 2Hs + Ks²) dS,    A(s) = A − 2s∫H dS + s² ∫K dS  (Steiner).

``w_ε`` is even with moments ``⟨s²⟩ = (π²/6 − 1) ε²`` and ``⟨s⁴⟩ = (7π⁴/60 − π²) ε⁴``, so

    S_ε = A + (π²/6 − 1) ε² · 2πχ                                  (exact, all orders)
    G_ε = E + a₂ ε² + a₄ ε⁴ + …,  a₂ = (π²/6 − 1) ∫ ½(H² − K)(4H² − K) dS,
                                   a₄ = (7π⁴/60 − π²) ∫ ½(H² − K)(16H⁴ − 12H²K + K²) dS.

Every coefficient carries ``H² − K = ¼(k1 − k2)² ≥ 0``: no bias on a sphere, a
positive one elsewhere; the torus (χ = 0) has no ε² area bias at all.  Clifford torus:
``a₂ = 2π²(π²/6 − 1)/r² ≈ 12.73/r²``, i.e. ``+1.29 (ε/r)²`` relative.

What the expansion leaves out is the part of the profile that reaches the medial axis
of ``d``: the torus's z-axis at depth ``r − R = −0.414 r`` (only ``1.7ε`` at the paper's
``64³, ε = 2.5h``), where the level sets are no longer tori and ``(Δd)² ∼ R²/(ρ²D²)``
makes the continuum ``G_ε`` *log-divergent*: on a grid it grows like
``C(ε) log N`` with ``C`` from :func:`axis_log_coefficient`.  The spheroid's focal
points (depth ``a²/c`` at the poles) play the same role much further in.  The box
faces add a crease to a non-periodic ``d``; :func:`periodic_tanh_profile` removes it by
summing the profiles of the periodic copies.

Usage::

    python studies/calibration/phasefield_epsilon_bias.py --out DIR [--quick]

writes ``epsilon_bias.csv``, ``epsilon_bias.png`` and ``summary.md`` into ``DIR``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import integrate

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # studies/: _common

from _common import fitted_exponent  # noqa: E402  (the shared fit: log|error| against log ε)

from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics.fft import make_transform
from eulerian_vesicle.numerics.grid import Grid
from phasefield.functional import PhaseFieldParameters, functional_terms

#: ``⟨s²⟩/ε²`` of the weight ``w_ε ∝ φ'(s)²`` of the tanh profile: ``π²/6 − 1``.
SECOND_MOMENT = math.pi**2 / 6.0 - 1.0

#: ``⟨s⁴⟩/ε⁴`` of the same weight: ``7π⁴/60 − π²``.
FOURTH_MOMENT = 7.0 * math.pi**4 / 60.0 - math.pi**2

#: The paper's resolution: ``ε = 2.5 h`` (``ε = 0.2454`` at ``64³``, docs/conventions.md).
PAPER_RATIO = 2.5

SWEEP_N = (48, 64, 96, 128)
SWEEP_RATIOS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
QUICK_N = (32, 40, 48)
QUICK_RATIOS = (1.5, 2.0, 2.5)


@dataclass(frozen=True)
class BiasCase:
    """A closed surface with everything the bias theory needs.

    Attributes
    ----------
    name : str
        Short identifier (``"clifford_torus"``, ``"prolate_spheroid"``).
    label : str
        Human-readable description with its parameters.
    reference : shapes.SurfaceReference
        Sharp area, volume, ``∫½H² dS``, ``∫K dS``.
    mean_curvature, gauss_curvature, area_weights : (M,) ndarray
        Surface quadrature: nodes' ``H`` (``> 0`` on a sphere), ``K`` and weights
        ``dS`` such that ``Σ f(H, K) dS ≈ ∫_Σ f dS`` (spectral/Gauss accuracy).
    distance : callable
        ``distance(x, y, z)`` → signed distance, positive inside, shape at the origin.
    depth_range : (float, float)
        Depths ``s`` for which the level set ``{d = s}`` is the regular parallel surface.
    closed_form_bending : callable, optional
        ``e(s)`` in closed form, used by :meth:`parallel_bending` instead of the
        quadrature (the torus: its surface quadrature is poor near the horn torus).
    """

    name: str
    label: str
    reference: shapes.SurfaceReference
    mean_curvature: np.ndarray
    gauss_curvature: np.ndarray
    area_weights: np.ndarray
    distance: Callable[..., np.ndarray]
    depth_range: tuple[float, float]
    closed_form_bending: Callable[[float], float] | None = None

    def surface_integral(self, f: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> float:
        """``∫_Σ f(H, K) dS`` by the case's quadrature."""
        return float(np.sum(f(self.mean_curvature, self.gauss_curvature) * self.area_weights))

    def parallel_bending(self, depth: float) -> float:
        """``e(s) = ∫ ½ (H − Ks)² / (1 − 2Hs + Ks²) dS``: ``∫½H²`` of the parallel surface."""
        if self.closed_form_bending is not None:
            return self.closed_form_bending(depth)
        h, k = self.mean_curvature, self.gauss_curvature
        density = 0.5 * (h - k * depth) ** 2 / (1.0 - 2.0 * h * depth + k * depth**2)
        return float(np.sum(density * self.area_weights))


def clifford_torus(minor: float = 1.0, nodes: int = 512) -> BiasCase:
    """Build the Clifford torus ``R = √2 r`` (axis z), sharp ``∫½H² dS = π²``."""
    r = float(minor)
    big = math.sqrt(2.0) * r
    theta = 2.0 * math.pi * np.arange(nodes) / nodes  # trapezoid rule: spectral for periodic f
    k1 = np.full(nodes, 1.0 / r)
    k2 = np.cos(theta) / (big + r * np.cos(theta))
    weights = (2.0 * math.pi / nodes) * 2.0 * math.pi * r * (big + r * np.cos(theta))
    return BiasCase(
        name="clifford_torus",
        label=f"Clifford torus r={r:g}, R=√2 r",
        reference=shapes.torus_reference(big, r),
        mean_curvature=0.5 * (k1 + k2),
        gauss_curvature=k1 * k2,
        area_weights=weights,
        distance=lambda x, y, z: shapes.torus(x, y, z, big, r),
        depth_range=(r - big, r),
        # the parallel surface at depth s is the torus (R, r − s)
        closed_form_bending=lambda s: shapes.torus_reference(big, r - s).bending_energy,
    )


def prolate_spheroid(equatorial: float = 1.25, polar: float = 2.0, nodes: int = 400) -> BiasCase:
    """Build a prolate spheroid (axis z); focal depth ``a²/c`` at the poles (0.78 by default)."""
    a, c = float(equatorial), float(polar)
    x, wx = np.polynomial.legendre.leggauss(nodes)
    beta = 0.25 * math.pi * (x + 1.0)  # upper half β ∈ [0, π/2], doubled below
    km, kp, ds = shapes.spheroid_principal_curvatures(a, c, beta)
    return BiasCase(
        name="prolate_spheroid",
        label=f"prolate spheroid a={a:g}, c={c:g}",
        reference=shapes.spheroid_reference(a, c),
        mean_curvature=0.5 * (km + kp),
        gauss_curvature=km * kp,
        area_weights=2.0 * 0.25 * math.pi * wx * ds,
        distance=lambda x, y, z: shapes.spheroid(x, y, z, a, c),
        depth_range=(-math.inf, min(a * a / c, c * c / a)),
    )


#: The shapes of the study, by name.
CASES: dict[str, Callable[[], BiasCase]] = {
    "clifford_torus": clifford_torus,
    "prolate_spheroid": prolate_spheroid,
}


# --- theory ------------------------------------------------------------------------


def profile_weight(depth: np.ndarray | float, eps: float) -> np.ndarray | float:
    """``w_ε(s) = 3 sech⁴(s/(√2ε)) / (4√2 ε)``, the normalized ``φ'(s)²`` (``∫ w_ε = 1``)."""
    return 0.75 / (math.sqrt(2.0) * eps) / np.cosh(np.asarray(depth) / (math.sqrt(2.0) * eps)) ** 4


def bias_coefficients(case: BiasCase) -> tuple[float, float]:
    """``(a₂, a₄)`` of ``G_ε = E + a₂ε² + a₄ε⁴ + …`` (module docstring)."""
    b2 = case.surface_integral(lambda h, k: 0.5 * (h * h - k) * (4 * h * h - k))
    b4 = case.surface_integral(lambda h, k: 0.5 * (h * h - k) * (16 * h**4 - 12 * h * h * k + k * k))
    return SECOND_MOMENT * b2, FOURTH_MOMENT * b4


def asymptotic_bending(case: BiasCase, eps: float, order: int = 2) -> float:
    """``E + a₂ε²`` (``order=2``) or ``E + a₂ε² + a₄ε⁴`` (``order=4``)."""
    a2, a4 = bias_coefficients(case)
    value = case.reference.bending_energy + a2 * eps**2
    return value + a4 * eps**4 if order >= 4 else value


def steiner_area(case: BiasCase, eps: float) -> float:
    """``S_ε = A + (π²/6 − 1) ε² ∫K dS``: exact for the tanh profile up to medial-axis terms."""
    return case.reference.area + SECOND_MOMENT * eps**2 * case.reference.gauss_integral


def diffuse_enclosed_volume(case: BiasCase, eps: float) -> float:
    """``(V(φ) + |Ω|)/2 = Vol + (π²/6) ε² ∫H dS`` for the tanh profile (up to medial terms).

    ``(1 + φ)/2 − 1_{s>0}`` is odd in ``s`` with first moment ``−π²ε²/12``; against
    ``dS_s = (1 − 2Hs + Ks²) dS`` only the ``−2Hs`` term survives.  For a sphere:
    ``4πR³/3 + (2π³/3) R ε²``.
    """
    return case.reference.volume + math.pi**2 / 6.0 * eps**2 * case.surface_integral(lambda h, k: h)


def parallel_surface_bending(case: BiasCase, eps: float) -> float:
    """``∫ w_ε(s) e(s) ds`` over the regular parallel surfaces (all orders in ε).

    Depths beyond :attr:`BiasCase.depth_range` (the torus's axis and core circle, the
    spheroid's focal set) are left out; the core end of the torus is cut at
    ``0.95 r``, where ``e(s)`` diverges like ``1/(r − s)``.
    """
    lo, hi = case.depth_range
    lo = max(lo, -16.0 * math.sqrt(2.0) * eps)
    hi = 0.95 * hi if case.name == "clifford_torus" else min(hi, 16.0 * math.sqrt(2.0) * eps)
    value, _ = integrate.quad(
        lambda s: profile_weight(s, eps) * case.parallel_bending(s), lo, hi,
        points=[0.0], limit=500, epsabs=1e-12, epsrel=1e-11,
    )
    return value


def axis_log_coefficient(eps: float, minor: float = 1.0) -> float:
    """``dG_h/d(log N)`` from the Clifford torus's axis, at fixed ε.

    Near the axis ``ρ → 0``, ``Δd ≈ R/(ρ D)`` with ``D = √(R² + z²)``, so
    ``(1/c0)(ε/2)∫ φ'² (Δd)² dx`` picks up ``(πε/c0) ∫ φ'(r − D)² R²/D² dz`` per unit of
    ``log(1/ρ_min)``; on the grid ``ρ_min ∝ h``.
    """
    r = float(minor)
    big = math.sqrt(2.0) * r
    c0 = 8.0 * math.sqrt(2.0) / 3.0

    def integrand(z):
        dist = math.sqrt(big * big + z * z)
        dphi = 1.0 / (math.sqrt(2.0) * eps) / math.cosh((r - dist) / (math.sqrt(2.0) * eps)) ** 2
        return dphi * dphi * big * big / dist**2

    value, _ = integrate.quad(integrand, -20.0 * r, 20.0 * r, points=[0.0], limit=200)
    return math.pi * eps / c0 * value


# --- measurement -------------------------------------------------------------------

_TRANSFORMS: dict[int, object] = {}


def _transform(n: int):
    if n not in _TRANSFORMS:
        transform = make_transform((n, n, n), threads=2, planner_effort="FFTW_ESTIMATE")
        transform.backward(transform.forward(np.zeros((n, n, n))))  # plan outside the timings
        _TRANSFORMS[n] = transform
    return _TRANSFORMS[n]


def periodic_tanh_profile(grid: Grid, distance: Callable[..., np.ndarray], eps: float) -> np.ndarray:
    """``φ = −1 + Σ_copies (1 + tanh(d_c/(√2ε)))`` over the shape and its 6 face neighbours.

    A plain ``tanh(d/(√2ε))`` of one copy's distance is periodic but creased on the box
    faces (its normal derivative flips), which adds to ``G_h`` an amount growing like
    ``N``.  Summing the copies' profiles gives a smooth periodic field that equals the
    tanh profile near the shape up to the neighbours' tails ``≈ 2 exp(−√2 gap/ε)``.
    """
    x, y, z = grid.coords
    phi = shapes.tanh_profile(distance(x, y, z), eps)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            shifted = [x, y, z]
            shifted[axis] = shifted[axis] + sign * grid.lengths[axis]
            phi = phi + 1.0 + shapes.tanh_profile(distance(*shifted), eps)
    return phi


def measure(case: BiasCase, n: int, eps: float, periodic: bool = True) -> dict:
    """One grid evaluation of ``G_ε`` and ``S_ε`` with all references, as a table row."""
    grid = Grid.cube(n)
    h = grid.spacing[0]
    if periodic:
        phi = periodic_tanh_profile(grid, case.distance, eps)
    else:
        phi = shapes.tanh_profile(case.distance(*grid.coords), eps)
    start = time.perf_counter()
    terms = functional_terms(grid, _transform(n), phi, PhaseFieldParameters(eps, volume_functional="bulk"))
    seconds = time.perf_counter() - start
    ref = case.reference
    a2, _ = bias_coefficients(case)
    return {
        "shape": case.name,
        "n": n,
        "eps": eps,
        "eps_over_h": eps / h,
        "bending": terms.bending_energy,
        "area": terms.area,
        "bending_sharp": ref.bending_energy,
        "area_sharp": ref.area,
        "bending_rel_error": (terms.bending_energy - ref.bending_energy) / ref.bending_energy,
        "area_rel_error": (terms.area - ref.area) / ref.area,
        "bending_leading": asymptotic_bending(case, eps, 2),
        "bending_two_term": asymptotic_bending(case, eps, 4),
        "bending_parallel": parallel_surface_bending(case, eps),
        "area_steiner": steiner_area(case, eps),
        "bias_over_leading": (terms.bending_energy - ref.bending_energy) / (a2 * eps**2),
        "volume_enclosed": 0.5 * (terms.volume + grid.volume),
        "volume_sharp": ref.volume,
        "volume_predicted": diffuse_enclosed_volume(case, eps),
        "seconds": seconds,
    }


def sweep_fixed_ratio(case: BiasCase, ns=SWEEP_N, ratio: float = PAPER_RATIO) -> list[dict]:
    """Sweep (i): ``ε = ratio · h`` while ``N`` grows (ε → 0 with the grid)."""
    return [measure(case, n, ratio * 2.0 * math.pi / n) for n in ns]


def sweep_fixed_grid(case: BiasCase, n: int = 64, ratios=SWEEP_RATIOS) -> list[dict]:
    """Sweep (ii): fixed ``N``, ``ε/h`` varied."""
    return [measure(case, n, r * 2.0 * math.pi / n) for r in ratios]


# --- the script --------------------------------------------------------------------


def _write_csv(path: Path, rows: list[dict]) -> None:
    keys = ["sweep"] + [k for k in rows[0] if k != "sweep"]
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.12g}" if isinstance(v, float) else v) for k, v in row.items()})


def _plot(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, sweep in zip(axes, ("fixed_ratio", "fixed_grid")):
        for shape, marker in (("clifford_torus", "o"), ("prolate_spheroid", "s")):
            sel = [r for r in rows if r["sweep"] == sweep and r["shape"] == shape]
            if not sel:
                continue
            eps = np.array([r["eps"] for r in sel])
            ax.loglog(eps, [abs(r["bending_rel_error"]) for r in sel], marker + "-", label=f"{shape}: G_ε")
            ax.loglog(eps, [abs(r["area_rel_error"]) for r in sel], marker + ":", label=f"{shape}: S_ε")
            lead = [(r["bending_leading"] - r["bending_sharp"]) / r["bending_sharp"] for r in sel]
            ax.loglog(eps, lead, marker, mfc="none", color="gray", label=f"{shape}: a₂ε² theory")
        e = np.array(sorted({r["eps"] for r in rows if r["sweep"] == sweep}))
        ax.loglog(e, 0.5 * (e / e[-1]) ** 2, "k--", lw=0.8, label="slope 2")
        n_or_ratio = sorted({r["n"] for r in rows if r["sweep"] == sweep})
        ax.set_title("ε = 2.5h, N = " + ",".join(map(str, n_or_ratio)) if sweep == "fixed_ratio"
                     else f"N = {n_or_ratio[0]}, ε/h varied")
        ax.set_xlabel("ε")
        ax.set_ylabel("relative error vs sharp value")
        ax.grid(True, which="both", lw=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _table(rows: list[dict]) -> str:
    head = (
        "| shape | N | ε/h | ε | G_ε rel. err | a₂ε²/E | two-term/E−1 | parallel/E−1 | (G−E)/(a₂ε²) "
        "| S_ε rel. err | S Steiner rel | V_encl rel. err | V predicted rel |\n"
    )
    head += "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    lines = []
    for r in rows:
        e = r["bending_sharp"]
        lines.append(
            f"| {r['shape']} | {r['n']} | {r['eps_over_h']:.2f} | {r['eps']:.4f} | "
            f"{r['bending_rel_error']:.4e} | "
            f"{r['bending_leading'] / e - 1:.4e} | {r['bending_two_term'] / e - 1:.4e} | "
            f"{r['bending_parallel'] / e - 1:.4e} | {r['bias_over_leading']:.3f} | "
            f"{r['area_rel_error']:.3e} | "
            f"{r['area_steiner'] / r['area_sharp'] - 1:.3e} | "
            f"{r['volume_enclosed'] / r['volume_sharp'] - 1:.3e} | "
            f"{r['volume_predicted'] / r['volume_sharp'] - 1:.3e} |"
        )
    return head + "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run both sweeps on both shapes and write CSV, PNG and ``summary.md`` to ``--out``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--quick", action="store_true", help=f"small grids only (N ≤ {max(QUICK_N)}), < 1 min"
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    ns = QUICK_N if args.quick else SWEEP_N
    n_fixed = max(QUICK_N) if args.quick else 64
    ratios = QUICK_RATIOS if args.quick else SWEEP_RATIOS

    rows: list[dict] = []
    for name, make in CASES.items():
        case = make()
        for row in sweep_fixed_ratio(case, ns):
            rows.append({"sweep": "fixed_ratio", **row})
        for row in sweep_fixed_grid(case, n_fixed, ratios):
            rows.append({"sweep": "fixed_grid", **row})
    _write_csv(args.out / "epsilon_bias.csv", rows)
    _plot(args.out / "epsilon_bias.png", rows)

    lines = ["# Phase-field ε-bias of G_ε and S_ε", "", __doc__.split("Usage::")[0].strip(), ""]
    sweeps = (("fixed_ratio", "(i) ε = 2.5h, N varied"), ("fixed_grid", f"(ii) N = {n_fixed}, ε/h varied"))
    for sweep, title in sweeps:
        sel = [r for r in rows if r["sweep"] == sweep]
        lines += [f"## {title}", "", _table(sel)]
        for shape in CASES:
            part = [r for r in sel if r["shape"] == shape]
            p = fitted_exponent([r["eps"] for r in part], [r["bending_rel_error"] for r in part])
            lines.append(f"- {shape}: fitted exponent of the G_ε error over this sweep: {p:.2f}")
        lines.append("")
    torus = clifford_torus()
    n_paper = 48 if args.quick else 64
    eps_paper = PAPER_RATIO * 2 * math.pi / n_paper
    creased = measure(torus, n_paper, eps_paper, periodic=False)
    smooth = measure(torus, n_paper, eps_paper, periodic=True)
    lines += [
        f"## Budget of the Clifford-torus bias at N = {n_paper}, ε = 2.5h = {eps_paper:.4f}",
        "",
        f"- leading a₂ε²: {creased['bending_leading'] / math.pi**2 - 1:+.4f}",
        f"- two-term a₂ε² + a₄ε⁴: {creased['bending_two_term'] / math.pi**2 - 1:+.4f}",
        f"- all regular parallel tori: {creased['bending_parallel'] / math.pi**2 - 1:+.4f}",
        f"- grid, periodic image sum: {smooth['bending_rel_error']:+.4f}",
        f"- grid, plain tanh(d) (creased at the box faces): {creased['bending_rel_error']:+.4f}",
        f"- predicted axis log-slope dG/dlog N: {axis_log_coefficient(eps_paper):.4f}",
        "",
        "Timing of one `functional_terms` call (G, S, V, W, G', S'; 4 FFTs): "
        + ", ".join(f"N={r['n']}: {r['seconds'] * 1e3:.0f} ms" for r in rows if r["sweep"] == "fixed_ratio"
                    and r["shape"] == "clifford_torus"),
        "",
    ]
    import platform

    from eulerian_vesicle.storage import atomic_write_text

    command = (f"python studies/calibration/phasefield_epsilon_bias.py --out {args.out}"
               + (" --quick" if args.quick else ""))
    machine = f"{platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}"
    lines[1:1] = ["", f"Machine: {machine}.", "",
                  "Regenerate with:", "", "```bash", command, "```"]
    atomic_write_text(args.out / "summary.md", "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
