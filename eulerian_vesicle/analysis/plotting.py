"""The standard figures of a run directory, as PNG (``eulerian-vesicle plot DIR``).

:func:`plot_run` reads what :class:`~eulerian_vesicle.run.Simulation` wrote and draws,
into ``DIR/figures``::

    energies.png        kinetic, interface and total energy; the interface energy's
                        named terms (one curve per ``energy_<term>`` column with data,
                        labelled from :mod:`eulerian_vesicle.model.energy_terms`); |ledger
                        residual| and the dissipation rates on a log scale
    drift.png           relative drift (X - X0)/X0 of area and volume, backend
                        functionals and marching-cubes mesh
    topology.png        chi, genus and components as step plots, events marked
    surface_t<t>.png    the PLY mesh nearest to each requested time, shaded, in the box

A figure whose data are all empty is **not drawn** and is left out of the returned
list: a fluid-only run (no membrane) yields ``energies.png`` alone.  Empty cells
inside a column are plotted as gaps.

matplotlib is imported here only, and figures are built on
:class:`matplotlib.figure.Figure` with the Agg renderer, never through pyplot: plotting
works headless and leaves the caller's pyplot backend alone.  Every PNG is rendered to
memory and written atomically.
"""

from __future__ import annotations

import io
import math
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np

from ..model.energy_terms import ENERGY_TERMS
from ..storage import atomic_write_bytes, read_csv

__all__ = ["plot_run", "DEFAULT_SURFACE_COUNT"]

#: Surface renderings drawn when no times are given, spread evenly over the meshes.
DEFAULT_SURFACE_COUNT = 4
#: Fluid models whose kinetic energy belongs to the energy law (``energy.EnergyLedger``).
DYNAMIC_FLUIDS = ("navier-stokes", "stokes")
DPI = 120

_MESH_NAME = re.compile(r"mesh_(\d{7})\.ply$")


def plot_run(run_dir: Path, times: list[float] | None = None) -> list[Path]:
    """Draw the standard figures of a run directory.

    Parameters
    ----------
    run_dir : Path
        A directory written by :class:`~eulerian_vesicle.run.Simulation`.  Only
        ``diagnostics.csv`` is required; ``scene.toml`` (fluid model, box length),
        ``events.csv`` and ``meshes/`` are used when present.
    times : list of float, optional
        Times of the surface renderings; each is drawn from the mesh nearest in
        time.  Default: :data:`DEFAULT_SURFACE_COUNT` times spread over the meshes.

    Returns
    -------
    list of Path
        The PNGs written into ``run_dir / "figures"``, in the order energies, drift,
        topology, surfaces (by time).  Figures without data are omitted.

    Raises
    ------
    FileNotFoundError
        If ``run_dir`` or its ``diagnostics.csv`` does not exist.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run directory {run_dir} does not exist")
    diag_path = run_dir / "diagnostics.csv"
    if not diag_path.is_file():
        raise FileNotFoundError(f"{run_dir} holds no diagnostics.csv: is it a run directory?")
    rows = read_csv(diag_path)
    if not rows:
        raise FileNotFoundError(f"{diag_path} holds no rows")
    diag = {name: _column(rows, name) for name in rows[0]}
    scene = _read_scene(run_dir / "scene.toml")
    events = read_csv(run_dir / "events.csv") if (run_dir / "events.csv").is_file() else []
    out = run_dir / "figures"

    written = [_energies(diag, scene, out / "energies.png"),
               _drift(diag, scene, out / "drift.png"),
               _topology(diag, events, scene, out / "topology.png")]
    written = [p for p in written if p is not None]
    written += _surfaces(run_dir / "meshes", diag, scene, times, out)
    return written


# --- reading ----------------------------------------------------------------------------


def _column(rows: list[dict[str, str]], name: str) -> np.ndarray:
    """One diagnostics column as floats, NaN for empty or missing cells."""
    return np.array([float(r[name]) if r.get(name) else math.nan for r in rows])


def _has_data(x: np.ndarray | None) -> bool:
    return x is not None and bool(np.any(np.isfinite(x)))


def _read_scene(path: Path) -> dict:
    """Read the few scene keys the figures need, with the scene format's defaults."""
    doc = tomllib.loads(path.read_text()) if path.is_file() else {}
    length = doc.get("grid", {}).get("length", 2 * math.pi)
    lengths = [float(length)] * 3 if isinstance(length, (int, float)) else [float(c) for c in length]
    return {
        "name": doc.get("name", path.parent.name),
        "fluid": doc.get("fluid", {}).get("model", "navier-stokes"),
        "lengths": lengths,
    }


# --- figures ----------------------------------------------------------------------------


def _new_figure(nrows: int, height: float, sharex: bool = True):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, height), layout="constrained")
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, axes


def _save(fig, path: Path) -> Path:
    """Render ``fig`` to PNG in memory and write it atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    atomic_write_bytes(path, buf.getvalue())
    return path


def _positive(x: np.ndarray) -> np.ndarray:
    """``|x|`` with zeros masked, for a log axis."""
    a = np.abs(x)
    return np.where(a > 0, a, np.nan)


def _energies(diag: dict, scene: dict, path: Path) -> Path:
    """Energies vs t; the interface energy's terms; |ledger residual| and dissipation rates (log) below.

    The panel of the terms is drawn only when a term column has data (a run directory
    written before the terms had columns, or a fluid-only run, has none).
    """
    t = diag["t"]
    kinetic, interface = diag.get("kinetic_energy"), diag.get("interface_energy")
    terms = [(term, diag[term.column]) for term in ENERGY_TERMS if _has_data(diag.get(term.column))]
    if terms:
        fig, (top, middle, bottom) = _new_figure(3, 9.0)
        _terms(middle, t, terms)
    else:
        fig, (top, bottom) = _new_figure(2, 6.5)
    if _has_data(kinetic) and scene["fluid"] != "none":  # no fluid: the column holds zeros
        top.plot(t, kinetic, color="C0", label="kinetic")
    if _has_data(interface):
        top.plot(t, interface, color="C1", label="interface")
    dynamic = scene["fluid"] in DYNAMIC_FLUIDS
    zero = np.zeros_like(t)
    if dynamic:
        total = (kinetic if _has_data(kinetic) else zero) + (interface if _has_data(interface) else zero)
        label = "total = kinetic + interface"
    else:
        total = interface if _has_data(interface) else None
        label = f"total = interface (fluid: {scene['fluid']})"
    if _has_data(total):
        top.plot(t, total, "k--", label=label)
    top.set_ylabel("energy")
    top.set_title(f"{scene['name']}: energies ({scene['fluid']})")
    top.legend(loc="best", fontsize="small")

    series = (("ledger_residual", "|ledger residual|", {"color": "k", "marker": ".", "lw": 1.2}),
              ("viscous_dissipation", "viscous dissipation", {"color": "C0", "alpha": 0.7}),
              ("interface_dissipation", "interface dissipation", {"color": "C1", "alpha": 0.7}))
    drawn = 0
    for name, label, style in series:
        y = _positive(diag[name]) if name in diag else None
        if _has_data(y):
            bottom.plot(t, y, label=label, **style)
            drawn += 1
    if drawn:
        bottom.set_yscale("log")
        bottom.legend(loc="best", fontsize="small")
    else:
        _note(bottom, "no ledger residual or dissipation recorded")
    bottom.set_ylabel("rate (energy / time)")
    bottom.set_xlabel("t")
    return _save(fig, path)


def _terms(ax, t: np.ndarray, terms: list) -> None:
    """One curve per term of the interface energy, on a symmetric log scale (terms span decades)."""
    peak = 0.0
    for k, (term, y) in enumerate(terms):
        ok = np.isfinite(y)
        ax.plot(t[ok], y[ok], color=f"C{k + 2}", marker=".", ms=3, label=term.label)
        peak = max(peak, float(np.max(np.abs(y[ok]))))
    if peak > 0:
        ax.set_yscale("symlog", linthresh=max(peak * 1e-6, 1e-300))
    ax.set_ylabel("interface energy terms")
    ax.legend(loc="best", fontsize="small")


def _drift(diag: dict, scene: dict, path: Path) -> Path | None:
    """Relative drift of area and volume; ``None`` when no column has data."""
    series = (("area", "area (functional)", "C0", "-"), ("volume", "volume (functional)", "C1", "-"),
              ("mesh_area", "area (mesh)", "C0", "--"), ("mesh_volume", "volume (mesh)", "C1", "--"))
    curves = []
    for name, label, color, ls in series:
        x = diag.get(name)
        if not _has_data(x):
            continue
        ok = np.isfinite(x)
        x0 = x[ok][0]
        if x0 == 0:
            continue
        curves.append((diag["t"][ok], (x[ok] - x0) / x0, label, color, ls))
    if not curves:
        return None
    fig, (ax,) = _new_figure(1, 4.0)
    for t, y, label, color, ls in curves:
        ax.plot(t, y, color=color, ls=ls, marker=".", label=label)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("t")
    ax.set_ylabel("(X - X0) / X0")
    ax.set_title(f"{scene['name']}: area and volume drift")
    ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def _topology(diag: dict, events: list[dict], scene: dict, path: Path) -> Path | None:
    """chi, genus and components as step plots; ``None`` when none was measured."""
    from matplotlib.ticker import MaxNLocator

    series = (("euler_characteristic", "χ"), ("genus", "genus"), ("components", "components"))
    if not any(_has_data(diag.get(name)) for name, _ in series):
        return None
    fig, axes = _new_figure(3, 6.0)
    for ax, (name, label) in zip(axes, series):
        y = diag.get(name)
        if _has_data(y):
            ok = np.isfinite(y)
            ax.plot(diag["t"][ok], y[ok], drawstyle="steps-post", marker=".", color="C0")
            ax.set_ylim(np.min(y[ok]) - 0.5, np.max(y[ok]) + 0.5)  # integer ticks even when constant
        for ev in events:
            # The change happened somewhere in (previous_t, t]: shade it, line at t.
            ax.axvline(float(ev["t"]), color="C3", lw=1.0, ls="--")
            if ev.get("previous_t"):
                ax.axvspan(float(ev["previous_t"]), float(ev["t"]), color="C3", alpha=0.12, lw=0)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))
        ax.set_ylabel(label)
    axes[0].set_title(f"{scene['name']}: topology ({len(events)} event{'s' if len(events) != 1 else ''})")
    axes[-1].set_xlabel("t")
    return _save(fig, path)


def _surfaces(mesh_dir: Path, diag: dict, scene: dict, times: list[float] | None, out: Path) -> list[Path]:
    """One rendering per requested time, of the mesh nearest in time."""
    row_of_step = {int(s): i for i, s in enumerate(diag["step"]) if np.isfinite(s)}
    meshes = []  # (t, step, path), mesh steps mapped to time through diagnostics.csv
    for p in sorted(mesh_dir.glob("mesh_*.ply")) if mesh_dir.is_dir() else ():
        m = _MESH_NAME.search(p.name)
        if m and int(m.group(1)) in row_of_step:
            meshes.append((diag["t"][row_of_step[int(m.group(1))]], int(m.group(1)), p))
    if not meshes:
        if times:
            warnings.warn(f"{mesh_dir} holds no meshes: no surface renderings drawn", stacklevel=3)
        return []
    mesh_t = np.array([m[0] for m in meshes])
    if times is None:
        times = np.linspace(mesh_t[0], mesh_t[-1], DEFAULT_SURFACE_COUNT)
    chosen = sorted({int(np.argmin(np.abs(mesh_t - tt))) for tt in times})
    written = []
    for k in chosen:
        t, step, ply = meshes[k]
        i = row_of_step[step]
        chi, genus = (diag[c][i] if c in diag else math.nan for c in ("euler_characteristic", "genus"))
        written.append(_render_surface(ply, t, chi, genus, scene, out / f"surface_t{t:.6g}.png"))
    return written


def _render_surface(ply: Path, t: float, chi: float, genus: float, scene: dict, path: Path) -> Path:
    """Render a PLY mesh as a Lambert-shaded Poly3DCollection in the periodic box."""
    import trimesh
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    mesh = trimesh.load(ply, force="mesh", process=False)
    light = np.array([0.4, -0.5, 0.77]) / np.linalg.norm([0.4, -0.5, 0.77])
    # Two-sided shading: the look does not depend on the triangles' orientation.
    shade = 0.25 + 0.75 * np.abs(mesh.face_normals @ light)
    base = np.array([0.35, 0.55, 0.85])
    colors = np.column_stack([np.outer(shade, base), np.ones_like(shade)])

    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 6.0), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(mesh.triangles, facecolors=colors, edgecolors="none"))
    lx, ly, lz = scene["lengths"]
    ax.set(xlim=(-lx / 2, lx / 2), ylim=(-ly / 2, ly / 2), zlim=(-lz / 2, lz / 2))
    ax.set(xlabel="x", ylabel="y", zlabel="z")
    ax.set_box_aspect((lx, ly, lz))
    ax.view_init(elev=25, azim=-60)
    fmt = lambda v: "?" if not np.isfinite(v) else f"{v:.0f}"  # noqa: E731
    ax.set_title(f"{scene['name']}: t = {t:.6g}, χ = {fmt(chi)}, genus = {fmt(genus)}")
    return _save(fig, path)


def _note(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4")
