"""A study on a dask cluster gives the same runs as the local process pool.

The same two variants run once in the harness's process pool and once on a
``dask.distributed`` ``LocalCluster`` (the cluster path, on one machine); every column
of every ``diagnostics.csv`` but the wall time must be equal, bit for bit, and each
cluster run must have measured its own peak memory (a fresh process per run).
Skipped where the ``cluster`` extra is not installed.
"""

from __future__ import annotations

import csv

import pytest

from eulerian_vesicle.run.harness import LOCAL_CLUSTER, Study, variant_grid

pytest.importorskip("distributed")

FIXED = ["grid.n=16", "time.t_end=0.04", "time.output_interval=0.02", "numerics.planner=FFTW_ESTIMATE",
         "output.ply=false"]


def _diagnostics(row):
    with open(f"{row['run_dir']}/diagnostics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(fh)]


def test_local_cluster_matches_the_process_pool(tmp_path):
    vs = variant_grid("ellipsoid_relaxation", {"phasefield.mobility": [1e-2, 2e-2]}, fixed=FIXED)
    pool = Study(tmp_path / "pool", workers=2, quiet=True).run(vs)
    cluster = Study(tmp_path / "cluster", workers=2, quiet=True, scheduler=LOCAL_CLUSTER).run(vs)
    for a, b in zip(pool, cluster):
        assert a["status"] == b["status"] == "completed", (a, b)
        assert a["steps"] == b["steps"]
        assert _diagnostics(a) == _diagnostics(b)
        assert b["peak_memory_bytes"] > 0 and not b["reused"]
    # the cluster's runs are cached like the pool's: a second study reuses them
    again = Study(tmp_path / "cluster", workers=2, quiet=True, scheduler=LOCAL_CLUSTER).run(vs)
    assert all(r["reused"] for r in again)
