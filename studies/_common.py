"""Shared plumbing of the study scripts: arguments, runs, summaries, one bisection, one fit.

Arguments and the output folder, the available backends, figures and summaries, and
the two measurements several studies make (:func:`bisect`, :func:`fitted_exponent`).

Every study takes ``--out DIR`` and ``--quick`` (tiny sizes, about a minute, still
writing its CSV, PNG and summary) and ``--workers`` (parallel runs through
:class:`eulerian_vesicle.run.harness.Study`, or :func:`run_snapshots` where a study needs
the exact levels at given times).  Numbers in the summaries are computed, never typed in.

The studies comparing the backends are the scripts in ``studies/``; the per-backend
calibrations (the constants a backend's code cites) are in ``studies/calibration/``.
Both import this module (a calibration script puts ``studies/`` on ``sys.path``).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib.util
import io
import json
import math
import os
import platform
import shutil
import warnings
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from eulerian_vesicle.storage import atomic_write_bytes, atomic_write_text


def parse_args(description: str, default_out: str | Callable[[argparse.Namespace], str], extra=(),
               argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse a study's arguments and create its output folder.

    ``default_out`` may be a function of the parsed arguments (a folder that depends on,
    say, ``--scene``).
    """
    p = argparse.ArgumentParser(description=description)
    for name, kw in extra:
        p.add_argument(name, **kw)
    p.add_argument("--out", default=None, help="output folder (CSV, PNG, summary.md, runs/)")
    p.add_argument("--quick", action="store_true", help="tiny sizes: about a minute, same outputs")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel runs")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the variants on a dask cluster: its scheduler's address (tcp://host:8786), "
                        "or 'local' for a LocalCluster here (docs/cluster.md; needs the 'cluster' extra)")
    args = p.parse_args(argv)
    if args.out is None:
        args.out = default_out(args) if callable(default_out) else default_out
    args.out = Path(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    return args


def available_backends() -> list[str]:
    """Return the registered backends whose modules are importable."""
    from eulerian_vesicle.model.backend import BACKENDS

    return [name for name, target in BACKENDS.items() if importlib.util.find_spec(target.split(":")[0])]


def machine() -> str:
    """Return the machine's description for a summary."""
    return (f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
            f"python {platform.python_version()}")


def figure(nrows: int = 1, ncols: int = 1, size=(6.4, 4.2)):
    """Return a matplotlib Figure on the Agg canvas (no pyplot: headless and side-effect free)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), dpi=110)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _plain_log_ticks(fig) -> None:
    """Label every logarithmic axis at 1, 2, 5 per decade in plain numbers.

    Matplotlib labels the minor ticks of an axis spanning about a decade in scientific
    notation (``3×10⁰ 4×10⁰ 6×10⁰``), where neighbours overlap.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for ax in fig.get_axes():
        for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
            if scale != "log":
                continue
            axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(plain)
            axis.set_minor_formatter(NullFormatter())


def save_figure(fig, path: Path) -> Path:
    """Write ``fig`` as PNG, atomically (log axes labelled by :func:`_plain_log_ticks`)."""
    _plain_log_ticks(fig)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    return path


def markdown_table(rows: Sequence[dict], columns: Sequence[str], fmt: dict | None = None) -> str:
    fmt = fmt or {}
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    body = ""
    for r in rows:
        cells = []
        for c in columns:
            v = r.get(c, "")
            if isinstance(v, float):
                v = format(v, fmt.get(c, ".4g"))
            cells.append(str(v))
        body += "| " + " | ".join(cells) + " |\n"
    return head + body


def write_summary(out: Path, title: str, command: str, sections: Iterable[str]) -> Path:
    written = _dt.datetime.now().isoformat(timespec="seconds")
    text = f"# {title}\n\nMachine: {machine()}. Written {written}.\n\n"
    text += f"Regenerate with:\n\n```bash\n{command}\n```\n\n" + "\n\n".join(sections) + "\n"
    path = out / "summary.md"
    atomic_write_text(path, text)
    return path


def floats(rows, key):
    out = []
    for r in rows:
        v = r.get(key, "")
        out.append(float(v) if v not in ("", None) else float("nan"))
    return out


# --- the shared measurements ---------------------------------------------------------------


def bisect(stable: Callable[[float], bool], start: float, factor: float = 2.0, rel_tol: float = 0.01,
           stop: float = math.inf) -> tuple[float | None, float | None]:
    """Return ``(largest stable, smallest unstable)`` of a step-like quantity.

    Scans ``start, start·factor, start·factor², …`` until the first value at which
    ``stable`` is false (or past ``stop``), then bisects geometrically between the last
    stable and the first unstable value until they are within ``rel_tol`` of each other.
    The limit is the largest value with every scanned value below it stable.  Returns
    ``(None, start)`` when ``start`` is already unstable, ``(last scanned, None)`` when
    nothing up to ``stop`` is.  A ``stable`` that raises a floating-point error (a run
    that overflows: ``FloatingPointError``, ``ValueError``, ``LinAlgError``) counts as
    unstable; its warnings are silenced.  A :class:`~eulerian_vesicle.run.scene.SceneError`
    (a variant the scene format refuses) is no instability: it propagates.
    """
    import numpy as np

    from eulerian_vesicle.run.scene import SceneError

    def ok(x: float) -> bool:
        with np.errstate(all="ignore"):
            try:
                return bool(stable(x))
            except SceneError:
                raise
            except (FloatingPointError, ValueError, np.linalg.LinAlgError):
                return False

    good, bad, x = None, None, start
    while x <= stop:
        if ok(x):
            good = x
        else:
            bad = x
            break
        x *= factor
    if good is None or bad is None:
        return good, bad
    lo, hi = good, bad
    while hi / lo > 1 + rel_tol:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo, hi


def fitted_exponent(x, y) -> float:
    """Return the least-squares slope ``p`` of ``log|y|`` against ``log x`` (``|y| ∝ x^p``).

    Points with a non-finite or zero value are left out; NaN with fewer than two left.
    """
    import numpy as np

    x, y = np.asarray(x, float), np.abs(np.asarray(y, float))
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


# --- scenes, runs and run directories ------------------------------------------------------


def load(scene: str, overrides: Sequence[str] = ()):
    """Load a scene with overrides, its warnings silenced (a study's variants are deliberate)."""
    from eulerian_vesicle.run.scene import SceneWarning, load_scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return load_scene(scene, overrides=list(overrides))


def scene_file(base: str, path: Path, overrides: Sequence[str] = (), drop: Sequence[str] = ()) -> str:
    """Write a scene derived from ``base`` to ``path`` and return the path (for a :class:`Variant`).

    ``overrides`` as for ``load_scene``; ``drop`` lists dotted keys to remove (what an
    override cannot do: a fixed-step variant of an adaptive scene drops ``time.cfl``).
    The written scene is validated once here.
    """
    import tomllib

    import tomli_w

    from eulerian_vesicle.run.scene import apply_overrides, resolve_scene_path

    src = resolve_scene_path(base)
    doc = apply_overrides(tomllib.loads(src.read_text()), list(overrides))
    for key in drop:
        *tables, last = key.split(".")
        t = doc
        for name in tables:
            t = t.get(name, {})
        t.pop(last, None)
    doc.setdefault("name", src.stem)
    path = Path(path)
    atomic_write_text(path, tomli_w.dumps(doc))
    load(str(path))
    return str(path)


def read_vti(path: Path) -> tuple[dict, dict]:
    """Read a ``.vti`` file the run machinery wrote: ``(attributes, {name: array})``.

    The format is ``docs/run_directory.md``'s (raw appended ``Float64``, ``UInt64``
    block sizes, ``x`` fastest); arrays come back indexed ``[i, j, k]``, vectors as
    ``(c, nx, ny, nz)``; the attributes are ``origin``, ``spacing``, ``shape``, ``time``.
    """
    import xml.etree.ElementTree as ET

    import numpy as np

    data = Path(path).read_bytes()
    start = data.index(b"<AppendedData")
    head = ET.fromstring(data[:start] + b"</VTKFile>")
    image = head.find("ImageData")
    extent = [int(v) for v in image.get("WholeExtent").split()]
    shape = tuple(extent[2 * a + 1] - extent[2 * a] + 1 for a in range(3))
    raw = data[data.index(b"_", start) + 1:]
    arrays = {}
    for arr in image.find("Piece").find("PointData").findall("DataArray"):
        offset, comps = int(arr.get("offset")), int(arr.get("NumberOfComponents"))
        nbytes = int(np.frombuffer(raw[offset:offset + 8], dtype="<u8")[0])
        values = np.frombuffer(raw[offset + 8:offset + 8 + nbytes], dtype="<f8")
        values = values.reshape(shape[2], shape[1], shape[0], comps).transpose(3, 2, 1, 0)
        arrays[arr.get("Name")] = values[0] if comps == 1 else values
    time = image.find("FieldData")
    attrs = {"origin": [float(v) for v in image.get("Origin").split()],
             "spacing": [float(v) for v in image.get("Spacing").split()], "shape": shape,
             "time": None if time is None else float(time.find("DataArray").text)}
    return attrs, arrays


def snapshot_columns() -> tuple[str, ...]:
    """Return the columns of a run directory's ``snapshots.csv`` (:func:`run_snapshots`)."""
    from eulerian_vesicle.model.energy_terms import ENERGY_COLUMNS

    return ("index", "t", "step", "kinetic_energy", "interface_energy", *ENERGY_COLUMNS, "area", "volume",
            "mesh_area", "mesh_volume", "mesh_bending_energy", "mesh_gauss_integral", "euler_characteristic",
            "genus", "components", "fields")


_FINISHED = ("completed", "blew-up", "step-collapsed")


def _snapshot_run(raw: Mapping[str, Any], run_dir: str, times: Sequence[float]) -> dict:
    """Worker of :func:`run_snapshots`: one scene, stopped at each of ``times``.

    A crash inside the run (a bug, not a blow-up: those the run reports itself) is
    recorded as status ``"failed"`` with the error in ``summary.json``, as the harness does.
    """
    from eulerian_vesicle.run.scene import SceneWarning, parse_scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        scene = parse_scene(dict(raw), origin="study")
    d = Path(run_dir)
    if d.exists():
        shutil.rmtree(d)  # an unfinished earlier attempt: start over
    try:
        return _snapshots_of(scene, d, times)
    except Exception as exc:  # noqa: BLE001 — a crash (not a blow-up) is recorded, the study goes on
        import traceback

        summary = {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc(), "steps": 0, "t": math.nan, "wall_time_s": math.nan,
                   "stepping_time_s": math.nan,
                   "measurement_time_s": math.nan, "max_abs_ledger_residual": math.nan, "events": []}
        d.mkdir(parents=True, exist_ok=True)
        atomic_write_text(d / "summary.json", json.dumps(summary, indent=2, default=float))
        return summary


def _snapshots_of(scene, d: Path, times: Sequence[float]) -> dict:
    import time as _time

    from eulerian_vesicle.model.energy_terms import term_columns
    from eulerian_vesicle.run import BlowUp, Simulation
    from eulerian_vesicle.run.observers import Output, SurfaceObserver, field_arrays
    from eulerian_vesicle.run.vtk import PvdCollection, write_vti
    from eulerian_vesicle.storage import CsvLog

    sim = Simulation(scene, d, quiet=True)
    a = sim.assembly
    bounds = {k: float(v) for k, v in a.coupling.step_bounds(sim.state, 1.0).items()}
    log = CsvLog(d / "snapshots.csv", snapshot_columns())
    log.rows = []
    pvd = PvdCollection(d / "snapshots.pvd")
    surface = SurfaceObserver()
    spent = 0.0
    for k, ts in enumerate(times):
        try:
            state = sim.advance_to(ts) if ts > sim.state.t else sim.state
        except BlowUp:
            break  # run() below meets the same level again and reports it
        t0 = _time.perf_counter()
        rec = a.coupling.record(state)
        row = {"index": k, "t": state.t, "step": state.step, "kinetic_energy": rec.kinetic_energy}
        if a.backend is not None:
            row.update(interface_energy=rec.interface_energy_total, area=rec.area, volume=rec.volume,
                       **term_columns(rec.interface_energy))
            row.update(surface.observe(Output(k, state, rec, None, 0.0, a, None)))
        arrays = field_arrays(a, state)
        if arrays:
            name = f"snapshots/snapshot_{k:07d}.vti"
            write_vti(d / name, arrays, a.grid.spacing, a.grid.origin, time=state.t)
            pvd.add(k, state.t, name)
            row["fields"] = name
        log.append(row)
        spent += _time.perf_counter() - t0
    result = sim.run()
    info = {"times": list(times), "step_bounds_t0_cfl1": bounds, "snapshot_time_s": spent}
    atomic_write_text(d / "snapshots.json", json.dumps(info, indent=2))
    return result.summary


def run_snapshots(jobs: Sequence[tuple[Mapping[str, Any], Any]], times: Sequence[float], out_dir: Path,
                  workers: int = 1) -> list[dict]:
    """Run scenes through :class:`~eulerian_vesicle.run.Simulation`, each stopped at ``times``.

    Each job is ``(label, scene)`` (a label mapping, a loaded :class:`Scene`).  Every run
    goes into ``out_dir/runs/<name>-<hash>/`` (the hash of the resolved scene and the
    times), a run directory (``docs/run_directory.md``) with, besides, the exact levels
    at ``times`` (:meth:`Simulation.advance_to` lands a step on each; times past the
    scene's ``t_end`` are left out): ``snapshots.csv`` (energies with one column per
    term, the backend's area and volume, the measured surface; :func:`snapshot_columns`),
    ``snapshots/snapshot_<k>.vti`` (the fields, read with :func:`read_vti`), listed in
    ``snapshots.pvd``, and ``snapshots.json`` (the times and the step bounds at ``t = 0``,
    advection at CFL 1).  A finished run is reused.  With several workers each run gets
    one FFT thread (``numerics.threads = 1``, part of the hash).

    Returns
    -------
    list of dict
        Per job, in order: its label, ``run_dir``, and from ``summary.json``
        ``status``, ``steps``, ``t``, ``wall_time_s``, ``stepping_time_s``,
        ``measurement_time_s``, ``max_abs_ledger_residual``, ``events``.
    """
    from concurrent.futures import ProcessPoolExecutor

    from eulerian_vesicle.run.harness import scene_hash

    todo, rows = [], []
    for label, scene in jobs:
        raw = dict(scene.raw)
        if workers > 1:
            raw = {**raw, "numerics": {**raw.get("numerics", {}), "threads": 1}}
        kept = [float(t) for t in times if t <= scene.time.t_end * (1 + 1e-12)]
        run_dir = Path(out_dir) / "runs" / f"{scene.name}-{scene_hash({'scene': raw, 'snapshots': kept})}"
        summary_path = run_dir / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
        if summary.get("status") not in _FINISHED or not (run_dir / "snapshots.json").exists():
            todo.append((len(rows), raw, str(run_dir), kept))
        rows.append({**label, "run_dir": str(run_dir), "_summary": summary})
    if workers > 1 and len(todo) > 1:
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), max_tasks_per_child=1) as pool:
            futures = [(i, pool.submit(_snapshot_run, raw, d, kept)) for i, raw, d, kept in todo]
            for i, fut in futures:
                rows[i]["_summary"] = fut.result()
    else:
        for i, raw, d, kept in todo:
            rows[i]["_summary"] = _snapshot_run(raw, d, kept)
    out = []
    for r in rows:
        s = r.pop("_summary")
        out.append({**r, **{k: s.get(k, math.nan) for k in (
            "status", "steps", "t", "wall_time_s", "stepping_time_s", "measurement_time_s",
            "max_abs_ledger_residual")}, "events": s.get("events", []),
                    **({"error": s["error"]} if "error" in s else {})})
    return out


def run_csv(row: Mapping[str, Any], name: str = "diagnostics.csv") -> list[dict[str, str]]:
    """Return a CSV of a table row's run directory (``diagnostics.csv`` by default)."""
    from eulerian_vesicle.storage import read_csv

    path = Path(row["run_dir"]) / name
    return read_csv(path) if path.exists() else []
