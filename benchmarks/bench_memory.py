"""Measured peak memory of runs against :func:`eulerian_vesicle.run.memory.estimate`.

Usage::

    PYTHONPATH=. python benchmarks/bench_memory.py [--sizes 32 64] [--configs tg pf-ns ...] [--json OUT]

Each configuration is a shipped scene with a few overrides (a handful of steps, the
outputs measured), run as a whole process (``python -m eulerian_vesicle run ...``) so
that the peak is a run's own: ``summary.json``'s ``peak_memory_bytes`` (the peak
resident set since the run started, ``VmHWM`` after ``clear_refs``).  A warm-up run at
24³ first makes sure the numba kernels are compiled (a compiling run needs up to
:data:`~eulerian_vesicle.run.memory.COMPILE_BYTES` more).  The table gives the measured
peak, the estimate and the error; the acceptance is ``|error| ≤ 20 %``.

Level-set configurations in a flow run long enough for the reinitialization (whose
working set is part of the estimate) to have run: a shorter run's peak is lower than
the run's eventual one.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

#: name → (scene, overrides); the grid size is added per run.
CONFIGS = {
    "tg": ("taylor_green", ["time.t_end=0.04", "time.output_interval=0.02"]),
    "tg-stokes": ("taylor_green", ["time.t_end=0.04", "time.output_interval=0.02",
                                   'fluid.model="stokes"']),
    "pf-none": ("ellipsoid_relaxation", ["time.t_end=0.04", "time.output_interval=0.02"]),
    "pf-ns": ("sphere_at_rest", ["time.t_end=0.04", "time.output_interval=0.02"]),
    "pf-ns-es": ("sphere_at_rest", ["time.t_end=0.04", "time.output_interval=0.02",
                                    'time.coupling="energy-stable"']),
    "pf-ns-fields": ("sphere_at_rest", ["time.t_end=0.04", "time.output_interval=0.02",
                                        "output.fields_every=1"]),
    "pf-jet-out": ("disc_in_jet_outflow", ["time.t_end=0.0008", "time.output_interval=0.0004"]),
    "pf-prescribed": ("two_spheres_merge", ["time.t_end=0.1", "time.output_interval=0.05"]),
    "ls-none": ("ellipsoid_relaxation", ["time.t_end=0.04", "time.output_interval=0.02",
                                         'backend.name="levelset"']),
    "ls-ns": ("sphere_at_rest", ["time.t_end=0.04", "time.output_interval=0.02", 'backend.name="levelset"']),
    "ls-jet-out": ("disc_in_jet_outflow", ["time.t_end=0.003", "time.output_interval=0.001",
                                           'backend.name="levelset"']),
    "ls-prescribed": ("two_spheres_merge", ["time.t_end=0.1", "time.output_interval=0.05",
                                            'backend.name="levelset"']),
}

#: A representative subset (the default, and what tests/test_run.py checks).
DEFAULT = ("tg", "pf-none", "pf-ns", "pf-jet-out", "ls-ns", "ls-jet-out")


def measure(name: str, n: int, workdir: Path) -> dict:
    """Run configuration ``name`` at ``n³`` in a fresh process; return measured and estimated peaks."""
    from eulerian_vesicle.run.memory import estimate
    from eulerian_vesicle.run.scene import load_scene

    scene_name, overrides = CONFIGS[name]
    sets = sum((["--set", s] for s in overrides), [])
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    for size in (24, n):  # the warm-up compiles what is not compiled yet
        out = workdir / f"{name}-{size}"
        shutil.rmtree(out, ignore_errors=True)
        cmd = [sys.executable, "-m", "eulerian_vesicle", "run", scene_name, "--quiet", "--out", str(out),
               "--set", f"grid.n={size}", *sets]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise RuntimeError(f"{name} at {size}^3 failed ({proc.returncode}): {proc.stderr[-400:]}")
    summary = json.loads((workdir / f"{name}-{n}" / "summary.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = load_scene(scene_name, overrides=[*overrides, f"grid.n={n}"])
    est = estimate(scene)
    peak = summary["peak_memory_bytes"]
    return {"config": name, "n": n, "measured_bytes": peak, "estimated_bytes": est.total_bytes,
            "fields": est.fields, "error": est.total_bytes / peak - 1, "scope": summary["peak_memory_scope"],
            "steps": summary["steps"]}


def main(argv=None) -> int:
    """Print measured against estimated peak memory per configuration and size.

    Returns the exit status: 0 when every error is within the 20 % acceptance, else 1.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 64])
    parser.add_argument("--configs", nargs="+", default=list(DEFAULT), choices=list(CONFIGS))
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        print(f"{'config':16s} {'N':>4s} {'measured':>10s} {'estimated':>10s} {'fields':>7s} {'error':>7s}")
        for n in args.sizes:
            for name in args.configs:
                r = measure(name, n, Path(tmp))
                rows.append(r)
                print(f"{name:16s} {n:4d} {r['measured_bytes'] / 2**20:8.1f}Mi "
                      f"{r['estimated_bytes'] / 2**20:8.1f}Mi "
                      f"{r['fields']:7.1f} {100 * r['error']:+6.1f}%", flush=True)
    worst = max(abs(r["error"]) for r in rows)
    print(f"largest |error|: {100 * worst:.1f} % (acceptance: 20 %)")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0 if worst <= 0.2 else 1


if __name__ == "__main__":
    sys.exit(main())
