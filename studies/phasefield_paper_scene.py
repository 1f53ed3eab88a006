"""The paper's scene (Du, Liu, Ryham & Wang 2009, §3, Fig. 3.1) with the phase-field backend.

A flat disc (``S_ε = 45.99``, ``V = ∫φ = −202.21``, i.e. enclosed volume 22.92) in the jet
``u0 = (0, 0, 50π exp(−48(x² + y²)/π²))`` on ``[−π, π)³``, ``ε = 0.2454`` (2.5h at 64³),
penalties for area and volume (the paper's way), fully periodic (the jet is uniform in
z).  Run directly (``Coupling`` + ``NavierStokes`` + ``PhaseFieldBackend``), not through the
scene files, to validate the physics.

The targets are values of the *functionals*: at ``ε = 2.5h`` a tanh profile of a sharp
disc with area 45.99 and volume 22.92 has ``S_ε = 46.47`` and enclosed volume 25.41 (the
ε² biases ``(π²/6 − 1)ε² ∫K dS`` and ``(π²/6)ε² ∫H dS``), so the initial disc is the
oblate spheroid whose *diffuse* functionals are the paper's numbers (two Newton steps
on its sharp area and volume, :func:`matched_disc`).  Starting from the sharp numbers
instead would start the penalties 0.48 and 4.98 away from their targets.

Parameters the paper does not give (``ν``, ``γ``, the penalty moduli) are arguments;
the defaults and the reasons are in ``summary.md`` and in the module constants below.
Records every step: ``Ekin``, ``G_ε``, the penalty energies, ``ν∫|∇u|²``, ``γ∫ξ²`` and
the ledger residual; at the paper's snapshot times and every ``--measure-every``: the
surface's Euler characteristic, genus and components
(:func:`eulerian_vesicle.geometry.measure_surface` on ``φ``), and a mid-plane cut.

Usage::

    python studies/phasefield_paper_scene.py --out DIR [--quick] [--n 64] [--gamma 1e-3]
        [--nu 0.1] [--area-stiffness 1e3] [--volume-stiffness 1e3] [--cfl 0.1] [--t-end 0.0257]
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

from eulerian_vesicle.backend import ConstraintSpec, MembranePhysics  # noqa: E402
from eulerian_vesicle.coupling import Coupling  # noqa: E402
from eulerian_vesicle.energy import EnergyLedger  # noqa: E402
from eulerian_vesicle.fft import make_transform  # noqa: E402
from eulerian_vesicle.fluid import make_fluid  # noqa: E402
from eulerian_vesicle.grid import Grid  # noqa: E402
from eulerian_vesicle.initial import initial_distance, velocity_field  # noqa: E402
from eulerian_vesicle.outflow import OutflowZone  # noqa: E402
from eulerian_vesicle.shapes import tanh_profile  # noqa: E402
from phasefield import functional as pf  # noqa: E402
from phasefield.backend import PhaseFieldBackend  # noqa: E402

#: The paper's numbers (§3; docs/conventions.md).
AREA_TARGET = 45.99
VOLUME_TARGET = -202.21  # V(φ) = ∫φ; enclosed volume (V + 8π³)/2 = 22.92
INTERFACE_WIDTH = 0.2454
JET = {"amplitude": 50 * math.pi, "sharpness": 48 / math.pi**2}
SNAPSHOTS = (0.0, 0.0099, 0.0109, 0.0114, 0.0139, 0.0163, 0.0183, 0.0257)

#: Defaults for what the paper leaves open (reasons in the summary):
#: γ ≪ ε³ = 0.0148 (the asymptotics of §4): the membrane is then carried by the flow
#: (relaxation speed ≪ transport), γ/ε³ = 0.068.
DEFAULT_MOBILITY = 1e-3
#: ν: Re = U σ/ν ≈ 500 with U = 50π and the jet's σ = π/√96 ≈ 0.32; the jet's viscous
#: spreading over the run, 4 s ν t = 0.05, leaves it intact, and the flow stays resolved.
DEFAULT_VISCOSITY = 0.1
#: Penalty moduli: the constraint error is μ*/M (the multiplier the penalty stands for);
#: the area penalty's explicit bound ½/(γ M_A ⟨S'²⟩) ≈ 1.6e-2/⟨S'²⟩·(1e3/M_A) stays far
#: above the advective step; the volume penalty is implicit (no bound).
DEFAULT_AREA_STIFFNESS = 1e3
DEFAULT_VOLUME_STIFFNESS = 1e3


def matched_disc(grid: Grid, eps: float, transform, iterations: int = 3) -> tuple[np.ndarray, dict]:
    """The signed distance of the oblate spheroid whose tanh profile has
    ``S_ε = AREA_TARGET`` and ``V = VOLUME_TARGET`` (Newton on the sharp area and
    enclosed volume with a finite-difference Jacobian; the biases vary slowly).
    """
    params = pf.PhaseFieldParameters(eps)
    omega = grid.volume

    def functionals(area, vol):
        d = initial_distance("disc", {"area": area, "volume": vol, "center": (0.0, 0.0, 0.0)}, grid)
        phi = tanh_profile(d, eps)
        return d, np.array(
            [pf.area_functional(grid, transform, phi, params), pf.volume_functional(grid, phi)]
        )

    target = np.array([AREA_TARGET, VOLUME_TARGET])
    x = np.array([AREA_TARGET, 0.5 * (VOLUME_TARGET + omega)])  # the sharp numbers as a start
    d, f = functionals(*x)
    first = f.copy()
    for _ in range(iterations):
        if np.all(np.abs(f - target) <= 1e-10 * np.abs(target)):
            break
        jac = np.zeros((2, 2))
        for j in range(2):
            dx = np.zeros(2)
            dx[j] = 1e-4 * x[j]
            jac[:, j] = (functionals(*(x + dx))[1] - f) / dx[j]
        x = x + np.linalg.solve(jac, target - f)
        d, f = functionals(*x)
    info = {
        "sharp_area": float(x[0]),
        "sharp_volume": float(x[1]),
        "S_eps_of_sharp_targets": float(first[0]),
        "enclosed_volume_of_sharp_targets": float(0.5 * (first[1] + omega)),
        "S_eps": float(f[0]),
        "V": float(f[1]),
    }
    return d, info


def run_scene(
    n: int,
    gamma: float,
    nu: float,
    area_stiffness: float,
    volume_stiffness: float,
    cfl: float,
    t_end: float,
    measure_every: float | None = None,
    eps: float | None = None,
    dt: float | None = None,
    slices: bool = True,
    measure: bool = True,
    stop_on_blowup: bool = True,
    outflow: dict | None = None,
) -> dict:
    """One run of the scene at fixed ``Δt = cfl·h/(50π)`` (or ``dt``), adjusted to end at
    ``t_end`` exactly.  Returns the time series, the snapshots and the timings.
    """
    grid = Grid.cube(n)
    T = make_transform(grid.shape, planner_effort="FFTW_ESTIMATE")
    eps = INTERFACE_WIDTH if eps is None else eps
    t0 = time.perf_counter()
    d, disc = matched_disc(grid, eps, T)
    physics = MembranePhysics(
        area=ConstraintSpec("penalty", target=AREA_TARGET, stiffness=area_stiffness),
        volume=ConstraintSpec("penalty", target=VOLUME_TARGET, stiffness=volume_stiffness),
    )
    backend = PhaseFieldBackend(grid, T, physics, interface_width=eps, mobility=gamma)
    fluid = make_fluid("navier-stokes", grid, T, viscosity=nu)
    fs = fluid.initial_state(velocity_field("jet", JET, grid))
    state0 = backend.initialize(d, velocity=fs.u)
    zone = None
    if outflow is not None:  # the paper's Dirichlet boundary in z (eulerian_vesicle.outflow)
        zone = OutflowZone.build(grid, "z", outflow["width"], outflow["velocity_rate"], outflow["interface_rate"],
                                 velocity_field("jet", JET, grid))
    coupling = Coupling(fluid, backend, zone)
    state = coupling.initial_state(fs, state0)
    setup_s = time.perf_counter() - t0
    h = min(grid.spacing)
    if dt is None:
        dt = cfl * h / JET["amplitude"]
        if zone is not None:
            dt = min(dt, zone.max_stable_dt())
    steps = max(1, int(math.ceil(t_end / dt - 1e-9)))
    dt = t_end / steps
    bounds = {"advective_cfl1": h / float(np.abs(fs.u).max()), "backend": backend.max_stable_dt(state0, fs.u)}
    ledger = EnergyLedger(True, False)
    series, snaps, topo = [], {}, []
    wanted = sorted(set(SNAPSHOTS) | ({t_end} if t_end not in SNAPSHOTS else set()))
    wanted = [t for t in wanted if t <= t_end + 1e-12]
    measure_times = []
    if measure_every:
        measure_times = list(np.arange(measure_every, t_end + 1e-12, measure_every))

    def surface(st):
        import warnings

        from eulerian_vesicle.geometry import measure_surface

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = measure_surface(st.interface.phi, grid.spacing, grid.origin, profile="tanh")
        return {
            "t": st.t,
            "chi": m.euler_characteristic,
            "genus": m.genus,
            "components": m.components,
            "mesh_area": m.area,
            "mesh_volume": m.volume,
        }

    def level_row(rec, row):
        e = dict(rec.interface_energy)
        return {
            "step": rec.step,
            "t": rec.t,
            "kinetic_energy": rec.kinetic_energy,
            "bending": e.get("bending", 0.0),
            "area_penalty": e.get("area_penalty", 0.0),
            "volume_penalty": e.get("volume_penalty", 0.0),
            "viscous_dissipation": rec.viscous_dissipation,
            "interface_dissipation": rec.interface_dissipation,
            "zone_power": rec.zone_power,
            "zone_energy_change": rec.zone_energy_change,
            "area": rec.area,
            "enclosed_volume": rec.volume,
            "ledger_residual": float("nan") if row is None else row.ledger_residual,
        }

    def snapshot(st):
        if slices:
            snaps[st.t] = st.interface.phi[:, n // 2, :].copy()
        if measure:
            topo.append(surface(st))

    snapshot(state)
    status = "completed"
    t_loop = time.perf_counter()
    measure_s = 0.0
    mi = 0
    for i in range(steps):
        state, rec = coupling.step(state, dt, t_new=(i + 1) * dt)
        series.append(level_row(rec, ledger.add(rec)))
        e = state.interface.terms.bending_energy
        if not math.isfinite(e) or not np.isfinite(state.fluid.u[2, 0, 0, 0]):
            status = "blew-up"
            if stop_on_blowup:
                break
        tm = time.perf_counter()
        hit_snapshot = any(abs(state.t - ts) <= 0.5 * dt + 1e-12 for ts in wanted[1:])
        hit_measure = mi < len(measure_times) and state.t >= measure_times[mi] - 0.5 * dt
        if hit_snapshot:
            snapshot(state)
        elif hit_measure and measure:
            topo.append(surface(state))
        while mi < len(measure_times) and state.t >= measure_times[mi] - 0.5 * dt:
            mi += 1
        measure_s += time.perf_counter() - tm
    if status == "completed":
        rec = coupling.record(state)
        series.append(level_row(rec, ledger.add(rec)))
    loop_s = time.perf_counter() - t_loop
    return {
        "n": n,
        "gamma": gamma,
        "nu": nu,
        "area_stiffness": area_stiffness,
        "volume_stiffness": volume_stiffness,
        "dt": dt,
        "steps": steps,
        "eps": eps,
        "status": status,
        "series": series,
        "snapshots": snaps,
        "topology": sorted(topo, key=lambda r: r["t"]),
        "disc": disc,
        "bounds": bounds,
        "setup_s": setup_s,
        "loop_s": loop_s,
        "measure_s": measure_s,
        "stepping_s": loop_s - measure_s,
        "final_state": state,
        "backend": backend,
    }


def _nearest(series, t):
    return min(series, key=lambda r: abs(r["t"] - t))


def main() -> None:
    """Run the scene once and write its CSVs, figures and summary."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="studies/results/phasefield_paper_scene")
    p.add_argument(
        "--quick", action="store_true", help="32³ at the paper's ε: well under a minute, same outputs"
    )
    p.add_argument("--n", type=int, default=64)
    p.add_argument("--gamma", type=float, default=DEFAULT_MOBILITY)
    p.add_argument("--nu", type=float, default=DEFAULT_VISCOSITY)
    p.add_argument("--area-stiffness", type=float, default=DEFAULT_AREA_STIFFNESS)
    p.add_argument("--volume-stiffness", type=float, default=DEFAULT_VOLUME_STIFFNESS)
    p.add_argument("--cfl", type=float, default=0.1)
    p.add_argument("--t-end", type=float, default=SNAPSHOTS[-1])
    p.add_argument("--measure-every", type=float, default=0.001)
    p.add_argument("--outflow", action="store_true",
                   help="the paper's Dirichlet boundary in z as an outflow zone (scene disc_in_jet_outflow)")
    p.add_argument("--outflow-width", type=float, default=0.6)
    p.add_argument("--outflow-velocity-rate", type=float, default=5000.0)
    p.add_argument("--outflow-interface-rate", type=float, default=3000.0)
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n, eps = args.n, None
    if args.quick:  # the paper's ε on 32³ (ε/h = 1.25): the same biases, a quarter of the cost
        n, args.measure_every = 32, max(args.measure_every, 0.002)
    r = run_scene(
        n,
        args.gamma,
        args.nu,
        args.area_stiffness,
        args.volume_stiffness,
        args.cfl,
        args.t_end,
        measure_every=args.measure_every,
        eps=eps,
        outflow={"width": args.outflow_width, "velocity_rate": args.outflow_velocity_rate,
                 "interface_rate": args.outflow_interface_rate} if args.outflow else None,
    )
    series, topo = r["series"], r["topology"]

    keys = list(series[0])
    with open(out / "paper_scene_series.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(series)
    with open(out / "paper_scene_topology.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(topo[0]))
        w.writeheader()
        w.writerows(topo)

    # energies and topology at the snapshot times
    snap_rows = []
    for ts in SNAPSHOTS:
        if ts > args.t_end + 1e-12:
            continue
        s = _nearest(series, ts)
        tp = min(topo, key=lambda q: abs(q["t"] - ts))
        snap_rows.append(
            {
                "t": ts,
                "Ekin": s["kinetic_energy"],
                "G_eps": s["bending"],
                "area penalty": s["area_penalty"],
                "volume penalty": s["volume_penalty"],
                "S_eps": s["area"],
                "enclosed volume": s["enclosed_volume"],
                "mesh area": tp["mesh_area"],
                "mesh volume": tp["mesh_volume"],
                "chi": tp["chi"],
                "components": tp["components"],
                "genus": tp["genus"],
            }
        )
    changes = [
        (a, b)
        for a, b in zip(topo[:-1], topo[1:])
        if (a["chi"], a["components"]) != (b["chi"], b["components"])
    ]

    # figures: energies, χ, and the mid-plane cuts
    fig, axes = figure(1, 3, size=(5.0, 3.8))
    t = np.array([s["t"] for s in series])
    ax = axes[0][0]
    for k, lab in (
        ("bending", "G_ε"),
        ("area_penalty", "area penalty"),
        ("volume_penalty", "volume penalty"),
    ):
        ax.plot(t, [s[k] for s in series], label=lab)
    ax.set_xlabel("t")
    ax.set_ylabel("energy")
    ax.set_yscale("symlog", linthresh=1e-2)
    ax.legend(fontsize=7)
    ax2 = axes[0][1]
    ax2.plot(t, [s["kinetic_energy"] for s in series], label="Ekin")
    ax2.set_xlabel("t")
    ax2.set_ylabel("Ekin")
    ax2.legend(fontsize=7)
    ax3 = axes[0][2]
    ax3.step([q["t"] for q in topo], [q["chi"] for q in topo], where="post", label="χ")
    ax3.step([q["t"] for q in topo], [q["components"] for q in topo], where="post", label="components")
    for ts in SNAPSHOTS:
        ax3.axvline(ts, color="0.8", lw=0.5)
    ax3.set_xlabel("t")
    ax3.legend(fontsize=7)
    save_figure(fig, out / "paper_scene_energies.png")
    snaps = sorted(r["snapshots"].items())
    fig, axes = figure(2, (len(snaps) + 1) // 2, size=(3.0, 3.0))
    L = math.pi
    for ax, (ts, sl) in zip(axes.flat, snaps):
        ax.imshow(sl.T, origin="lower", extent=[-L, L, -L, L], cmap="RdBu_r", vmin=-1, vmax=1)
        ax.set_title(f"t = {ts:.4f}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    save_figure(fig, out / "paper_scene_cuts.png")

    disc = r["disc"]
    sections = [
        "## Parameters\n\n"
        f"N = {n}, ε = {r['eps']:.4g} (ε/h = {r['eps'] / (2 * math.pi / n):.3g}), γ = {args.gamma:g} (γ/ε³ = "
        f"{args.gamma / r['eps'] ** 3:.3g}), ν = {args.nu:g}, M_A = {args.area_stiffness:g}, M_V = "
        f"{args.volume_stiffness:g}, Δt = {r['dt']:.4g} ({r['steps']} steps; "
        f"CFL {args.cfl:g} of the jet's 50π), "
        f"t_end = {args.t_end:g}; "
        + (f"outflow zone at the z seam (width {args.outflow_width:g}, λ_u = {args.outflow_velocity_rate:g}, "
           f"λ_i = {args.outflow_interface_rate:g}; the paper's Dirichlet boundary in z)" if args.outflow
           else "fully periodic")
        + ".  Step bounds at t = 0: advective (CFL 1) "
        f"{r['bounds']['advective_cfl1']:.3g}, backend {r['bounds']['backend']:.3g}.",
        "## Initial disc matched to the functionals\n\n"
        "The sharp targets (area 45.99, volume 22.92) give "
        f"S_ε = {disc['S_eps_of_sharp_targets']:.4f} and enclosed "
        f"volume {disc['enclosed_volume_of_sharp_targets']:.4f}; the oblate spheroid with sharp area "
        f"{disc['sharp_area']:.4f} and volume {disc['sharp_volume']:.4f} gives S_ε = {disc['S_eps']:.6f}, "
        f"V = {disc['V']:.6f} (targets 45.99, −202.21).",
        "## Cost\n\n"
        f"Status: {r['status']}.  Wall time: setup {r['setup_s']:.1f} s, "
        f"time stepping {r['stepping_s']:.1f} s "
        f"({r['stepping_s'] / max(r['steps'], 1):.3f} s/step), surface measurements {r['measure_s']:.1f} s "
        f"({len(topo)} of them).",
        "## Snapshots (the paper's times)\n\n"
        + markdown_table(
            snap_rows,
            [
                "t",
                "Ekin",
                "G_eps",
                "area penalty",
                "volume penalty",
                "S_eps",
                "enclosed volume",
                "mesh area",
                "mesh volume",
                "chi",
                "components",
                "genus",
            ],
        ),
        "## Topology changes\n\n"
        + (
            "\n".join(
                f"- between t = {a['t']:.4f} and {b['t']:.4f}: χ {a['chi']} → {b['chi']}, components "
                f"{a['components']} → {b['components']}"
                for a, b in changes
            )
            or f"None: χ = {topo[-1]['chi']} with {topo[-1]['components']} component(s) at every measurement "
            f"(every {args.measure_every:g} and at the snapshots)."
        ),
    ]
    write_summary(
        out,
        "The paper's scene (Fig. 3.1) with the phase-field backend",
        "python studies/phasefield_paper_scene.py --out "
        + str(out)
        + (" --quick" if args.quick else "")
        + f" --gamma {args.gamma:g} --nu {args.nu:g} --area-stiffness {args.area_stiffness:g} "
        f"--volume-stiffness {args.volume_stiffness:g} --cfl {args.cfl:g} --t-end {args.t_end:g}"
        + (f" --outflow --outflow-width {args.outflow_width:g} --outflow-velocity-rate {args.outflow_velocity_rate:g}"
           f" --outflow-interface-rate {args.outflow_interface_rate:g}" if args.outflow else ""),
        sections,
    )
    print((out / "summary.md").read_text())


if __name__ == "__main__":
    main()
