"""The study harness: run a product of scene variants, in parallel, once each.

A *variant* is a scene plus ``key.path=value`` overrides (the backend switch is the
override ``backend.name=…``).  :func:`variant_grid` builds the Cartesian product of
axes (backend × N × ε/h × Δt × any scene key); :class:`Study` runs the variants in
worker processes, reuses every variant already computed (its run directory is keyed
by a hash of the *resolved* scene, so a changed default or override is a new run),
shows progress, and collects each run's final diagnostics and cost (wall time, peak
memory, steps) into one table.

Where the runs go: by default a pool of fresh worker processes on this machine; with
``scheduler="local"`` a ``dask.distributed`` ``LocalCluster`` (the same machinery on
one machine, for tests); with ``scheduler="tcp://host:8786"`` the workers of a running
dask cluster (``docs/cluster.md``: the workers must see the study's folder, and each
run is started as a fresh process on its worker, so its peak memory is its own).

Example
-------
>>> study = Study("out/curvature", workers=2)                       # doctest: +SKIP
>>> vs = variant_grid("sphere_at_rest", {"backend.name": ["phasefield", "levelset"],
...                                       "grid.n": [32, 48, 64]})   # doctest: +SKIP
>>> table = study.run(vs)                                           # doctest: +SKIP
>>> study.write_table(table, "results.csv")                         # doctest: +SKIP
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from ..storage import atomic_write_text, read_csv

__all__ = ["Variant", "variant_grid", "Study", "scene_hash", "LOCAL_CLUSTER"]

#: The ``scheduler`` that starts a ``dask.distributed.LocalCluster`` on this machine.
LOCAL_CLUSTER = "local"


@dataclass(frozen=True)
class Variant:
    """A scene (shipped name or path) with overrides; ``label`` names it in tables."""

    scene: str
    overrides: tuple[str, ...] = ()
    label: Mapping[str, Any] = field(default_factory=dict, compare=False, hash=False)


def variant_grid(scene: str, axes: Mapping[str, Sequence[Any]], fixed: Iterable[str] = ()) -> list[Variant]:
    """Return the Cartesian product of ``axes`` (scene key → values), each with ``fixed`` overrides.

    Values are written in TOML syntax (strings quoted).
    """
    keys = list(axes)
    out = []
    for values in itertools.product(*(axes[k] for k in keys)):
        ov = list(fixed) + [f"{k}={_toml_value(v)}" for k, v in zip(keys, values)]
        out.append(Variant(scene, tuple(ov), dict(zip(keys, values))))
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def scene_hash(raw: Mapping[str, Any]) -> str:
    """16 hex digits of the SHA-256 of the resolved scene document (canonical JSON)."""
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _resolve(variant: Variant, extra: Sequence[str]):
    import warnings

    from .scene import SceneWarning, load_scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return load_scene(variant.scene, overrides=[*variant.overrides, *extra])


def _run_one(variant: Variant, run_dir: str, extra: Sequence[str]) -> dict[str, Any]:
    """Worker: run one variant (in its own process) and return its summary.

    An exception inside the run (a bug, not a blow-up: those the run reports itself)
    does not take the study down: the variant's summary says ``"failed"`` with the
    error and its traceback (also in its ``summary.json``), the diagnostics written so
    far stay, the other variants go on, and the next :meth:`Study.run` tries it again.
    """
    import traceback

    from .simulation import Simulation

    scene = _resolve(variant, extra)
    try:
        # the variant's own directory, keyed by its scene: an earlier (failed) try of the
        # same variant is replaced, never mixed with
        result = Simulation(scene, run_dir, quiet=True, overwrite=True).run()
    except Exception as exc:  # noqa: BLE001 — recorded, shown in the table, retried next time
        summary = {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc(),
                   "steps": 0, "t": math.nan, "wall_time_s": math.nan, "seconds_per_step": math.nan,
                   "peak_memory_bytes": math.nan, "max_abs_ledger_residual": math.nan, "final": {},
                   "events": []}
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        atomic_write_text(Path(run_dir) / "summary.json", json.dumps(summary, indent=2, default=float))
        return summary
    return result.summary


class Study:
    """Runs variants into ``out_dir/runs/<hash>/`` and tabulates them.

    Parameters
    ----------
    out_dir : path
    workers : int
        Worker processes (default: the CPU count).  With several workers each run is
        given one FFT thread (``numerics.threads = 1``), so workers do not fight for
        cores; that override is part of the hash.
    quiet : bool
        No progress bar.
    scheduler : str, optional
        ``None``: a process pool here.  :data:`LOCAL_CLUSTER` (``"local"``): a dask
        ``LocalCluster`` of ``workers`` processes.  Any other string: the address of a
        dask scheduler (``tcp://host:8786``), whose workers run the variants.  Needs the
        ``cluster`` extra (``pip install ".[cluster]"``).
    """

    def __init__(self, out_dir: str | Path, workers: int | None = None, quiet: bool = False,
                 scheduler: str | None = None):
        self.out_dir = Path(out_dir)
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.quiet = quiet
        self.scheduler = scheduler

    @property
    def extra_overrides(self) -> tuple[str, ...]:
        """Overrides added to every variant: ``numerics.threads=1`` with several workers."""
        return ("numerics.threads=1",) if self.workers > 1 else ()

    def run_dir(self, variant: Variant) -> Path:
        """Return the variant's run directory, ``out_dir/runs/<scene name>-<scene hash>``."""
        scene = _resolve(variant, self.extra_overrides)
        return self.out_dir / "runs" / f"{scene.name}-{scene_hash(scene.raw)}"

    def _cached(self, run_dir: Path) -> dict[str, Any] | None:
        path = run_dir / "summary.json"
        if path.exists():
            summary = json.loads(path.read_text())
            if summary.get("status") in ("completed", "blew-up", "step-collapsed"):
                return summary
        return None

    def run(self, variants: Sequence[Variant]) -> list[dict[str, Any]]:
        """Run (or reuse) every variant; returns one table row per variant, in order."""
        dirs = [self.run_dir(v) for v in variants]
        summaries: dict[int, dict[str, Any]] = {}
        todo = []
        for i, d in enumerate(dirs):
            cached = self._cached(d)
            if cached is not None:
                summaries[i] = {**cached, "reused": True}
            else:
                todo.append(i)
        bar = None
        if not self.quiet and todo:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), desc=f"{self.out_dir.name}: runs", unit="run")
        if todo and self.scheduler is not None:
            for i, summary in self._run_on_cluster([(variants[i], dirs[i]) for i in todo], todo):
                summaries[i] = {**summary, "reused": False}
                if bar is not None:
                    bar.update()
        elif todo:
            if self.workers == 1 or len(todo) == 1:
                for i in todo:
                    summaries[i] = {**_run_one(variants[i], str(dirs[i]), self.extra_overrides),
                                    "reused": False}
                    if bar is not None:
                        bar.update()
            else:
                # Largest grids first: the pool's tail is then made of the short runs.
                todo.sort(key=lambda i: -math.prod(_resolve(variants[i], self.extra_overrides).grid.shape))
                # One fresh process per run (max_tasks_per_child=1): a reused worker keeps
                # the heap of its earlier, larger runs, and its resident set then says
                # nothing about the next run's memory.  Forked from a server that has the
                # package loaded, so a run costs no re-import.
                ctx = None
                if "forkserver" in multiprocessing.get_all_start_methods():
                    ctx = multiprocessing.get_context("forkserver")
                    ctx.set_forkserver_preload(["eulerian_vesicle.run.simulation",
                                                "eulerian_vesicle.run.harness"])
                with ProcessPoolExecutor(max_workers=min(self.workers, len(todo)), mp_context=ctx,
                                         max_tasks_per_child=1) as pool:
                    futures = {pool.submit(_run_one, variants[i], str(dirs[i]), self.extra_overrides): i
                               for i in todo}
                    for fut in as_completed(futures):
                        i = futures[fut]
                        summaries[i] = {**fut.result(), "reused": False}
                        if bar is not None:
                            bar.update()
        if bar is not None:
            bar.close()
        return [self._row(variants[i], dirs[i], summaries[i]) for i in range(len(variants))]

    def _run_on_cluster(self, jobs, keys):
        """Yield ``(key, summary)`` as the dask workers finish each ``(variant, run_dir)`` job."""
        try:
            from distributed import Client, LocalCluster
            from distributed import as_completed as dask_completed
        except ImportError:
            raise RuntimeError('a study on a cluster needs dask.distributed: '
                               'pip install ".[cluster]"') from None
        cluster = None
        if self.scheduler == LOCAL_CLUSTER:
            cluster = LocalCluster(n_workers=min(self.workers, len(jobs)), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(self.scheduler)
        try:
            extra = list(self.extra_overrides)
            futures = {client.submit(run_in_fresh_process, _variant_json(v), str(d), extra, pure=False): k
                       for (v, d), k in zip(jobs, keys)}
            for fut in dask_completed(futures):
                yield futures[fut], json.loads(fut.result())
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    @staticmethod
    def _row(variant: Variant, run_dir: Path, summary: Mapping[str, Any]) -> dict[str, Any]:
        row: dict[str, Any] = {**{k: v for k, v in variant.label.items()}}
        # topology events (a run directory from before events had kinds holds only those)
        topology = [e for e in summary.get("events", []) if e.get("kind", "topology") == "topology"]
        row.update(
            run_dir=str(run_dir), status=summary["status"], steps=summary["steps"], t=summary["t"],
            wall_time_s=summary["wall_time_s"], seconds_per_step=summary["seconds_per_step"],
            stepping_time_s=summary.get("stepping_time_s", math.nan),
            measurement_time_s=summary.get("measurement_time_s", math.nan),
            output_time_s=summary.get("output_time_s", 0.0),
            peak_memory_bytes=summary["peak_memory_bytes"],
            max_abs_ledger_residual=summary["max_abs_ledger_residual"],
            reused=summary.get("reused", False), events=len(topology),
            under_resolved_events=sum(e.get("kind") == "under-resolved" for e in summary.get("events", [])),
        )
        for k, v in summary.get("final", {}).items():
            row[f"final_{k}"] = v
        if topology:
            first = topology[0]
            row["first_event_t"] = float(first["t"])
            row["first_event_previous_t"] = float(first["previous_t"])
            # a change the grid may have made: the surface was under-resolved when it was seen
            if first.get("thinnest_cells") not in (None, ""):
                row["first_event_under_resolved"] = (float(first["thinnest_cells"])
                                                     < float(first["resolved_cells"]))
        if "error" in summary:
            row["error"] = summary["error"]
        if "blow_up" in summary:
            row["blow_up_step"] = summary["blow_up"]["step"]
            row["blow_up_quantity"] = summary["blow_up"]["quantity"]
        return row

    @staticmethod
    def diagnostics(row: Mapping[str, Any]) -> list[dict[str, str]]:
        """Read the full ``diagnostics.csv`` of a table row's run."""
        return read_csv(Path(row["run_dir"]) / "diagnostics.csv")

    @staticmethod
    def write_table(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
        """Write rows (union of their keys as columns) as CSV, atomically."""
        cols: list[str] = []
        for r in rows:
            cols.extend(k for k in r if k not in cols)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in cols})
        atomic_write_text(Path(path), buf.getvalue())
        return Path(path)


def _variant_json(variant: Variant) -> str:
    """Return the variant as JSON (its scene and overrides; the label stays with the study)."""
    return json.dumps({"scene": variant.scene, "overrides": list(variant.overrides)})


def run_in_fresh_process(variant_json: str, run_dir: str, extra: Sequence[str]) -> str:
    """Run one variant in a new Python process; return its ``summary.json`` text.

    What a cluster worker executes: the run gets a process of its own (its peak memory
    is its own, as in the local pool's one process per run), and only JSON crosses the
    process boundary.  The worker must see ``run_dir`` (a shared file system).
    """
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "eulerian_vesicle.run.harness", variant_json, run_dir,
           json.dumps(list(extra))]
    done = subprocess.run(cmd, capture_output=True, text=True)
    path = Path(run_dir) / "summary.json"
    if done.returncode != 0 or not path.exists():
        tail = (done.stderr or done.stdout)[-2000:]
        return json.dumps({"status": "failed", "error": f"worker process exited {done.returncode}: {tail}",
                           "steps": 0, "t": math.nan, "wall_time_s": math.nan, "seconds_per_step": math.nan,
                           "peak_memory_bytes": math.nan, "max_abs_ledger_residual": math.nan, "final": {},
                           "events": []}, default=float)
    return path.read_text()


def _main(argv: Sequence[str]) -> int:
    """Entry point of :func:`run_in_fresh_process`: ``VARIANT_JSON RUN_DIR EXTRA_JSON``."""
    variant_json, run_dir, extra_json = argv
    v = json.loads(variant_json)
    _run_one(Variant(v["scene"], tuple(v["overrides"])), run_dir, tuple(json.loads(extra_json)))
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(_main(sys.argv[1:]))
