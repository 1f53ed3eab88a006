"""The parallel path (``mpirun -n P eulerian-vesicle run``) against the serial one.

Skipped where the ``mpi`` extra is not installed (``README.md``, "Running on many
cores"); ``.ci/run`` installs it and runs this module.  ``P = 4`` runs oversubscribed
on a 2-core machine.

* The slab transform against ``numpy.fft`` (relative 1e-13), the global sums against
  numpy on the whole arrays (1e-13), and the reinitialization's distance of a slab with
  its halo against the serial one (1e-14 absolute; measured: bit for bit where the halo
  covers the ring, 7e-16 at 64³ on two processes, where the nearest of two equidistant
  seeds may differ).
* Every shipped scene on both backends (every fluid model, the outflow zone, both
  couplings) run serially and with ``P = 1, 2, 4``: every
  column of ``diagnostics.csv`` agrees to :data:`TOLERANCE` relative to its scale
  (:func:`assert_same_diagnostics`).  The energy law's columns are differences of
  energies (a ledger residual is ``ΔE/Δt`` minus rates; an upkeep change ``E⁺ − E``), so
  their round-off is the energy's: they are compared against the run's energy scale
  (energies) and that scale over its shortest step (rates).  Measured: ≤ 1e-13 in
  every column.
* A serial run resumes a parallel one's checkpoint and back, equal to the serial
  run resumed serially (the checkpoint has the serial format).
* A bad scene under ``mpirun`` gives one error, and the exit code of a serial run.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mpi4py")
pytest.importorskip("mpi4py_fft")

BIN = Path(sys.executable).parent
MPIEXEC = shutil.which("mpiexec", path=str(BIN)) or shutil.which("mpiexec")
CLI = shutil.which("eulerian-vesicle", path=str(BIN)) or shutil.which("eulerian-vesicle")
if MPIEXEC is None or CLI is None:
    pytest.skip("no mpiexec (the mpi extra's MPI) or no eulerian-vesicle script",
                allow_module_level=True)

#: Largest difference of a diagnostics column from the serial run's, relative to its scale.
TOLERANCE = 1e-12

#: Columns that are energies, and rates (energy/time), of the energy law.
ENERGY_COLUMNS = ("kinetic_energy", "interface_energy", "upkeep_energy_change", "zone_energy_change")
RATE_COLUMNS = ("viscous_dissipation", "interface_dissipation", "force_power", "zone_power",
                "ledger_residual")

WORKER = Path(__file__).with_name("parallel_worker.py")
CHEAP = ["numerics.planner=FFTW_ESTIMATE", "output.ply=false"]


def _env():
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", EULERIAN_VESICLE_FFT_THREADS="1")
    env.pop("EULERIAN_VESICLE_MPI", None)
    return env


def _mpirun(p: int, *args, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([MPIEXEC, "-n", str(p), *args], capture_output=True, text=True, env=_env(),
                          timeout=timeout)


def _serial(*args, timeout=600) -> subprocess.CompletedProcess:
    env = _env()
    for v in ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE"):
        env.pop(v, None)
    return subprocess.run([CLI, *args], capture_output=True, text=True, env=env, timeout=timeout)


def _rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "diagnostics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _value(row, key) -> float:
    v = row.get(key, "")
    return float(v) if v not in ("", None) else 0.0


def assert_same_diagnostics(serial: Path, parallel: Path, tolerance: float = TOLERANCE) -> float:
    """Assert that two runs' ``diagnostics.csv`` agree column by column; return the largest deviation."""
    a, b = _rows(serial), _rows(parallel)
    assert len(a) == len(b), f"{len(a)} rows serially, {len(b)} in parallel"
    energy = max(abs(_value(r, "kinetic_energy")) + abs(_value(r, "interface_energy")) for r in a) or 1.0
    steps = [_value(r, "dt") for r in a if _value(r, "dt") > 0]
    rate = energy / min(steps) if steps else energy
    worst = 0.0
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for key in ra:
            if key == "wall_time":
                continue
            x, y = ra[key], rb[key]
            if x == "" or y == "":
                assert x == y, (key, ra["step"], x, y)
                continue
            if key in ENERGY_COLUMNS or key.startswith("energy_"):
                scale = energy
            elif key in RATE_COLUMNS:
                scale = rate
            else:
                scale = max(abs(float(r[key])) for r in a if r[key] != "") or 1.0
            dev = abs(float(x) - float(y)) / scale
            assert dev <= tolerance, f"{key} at step {ra['step']}: {x} serially, {y} in parallel ({dev:.3g})"
            worst = max(worst, dev)
    return worst


# -- the pieces, against independent references ---------------------------------------------
@pytest.mark.parametrize("check, limit", [("transform", 1e-13), ("reductions", 1e-13), ("distance", 1e-14)])
@pytest.mark.parametrize("p", [2, 3])
def test_pieces(tmp_path, check, limit, p):
    out = tmp_path / "result.json"
    done = _mpirun(p, sys.executable, str(WORKER), check, str(out))
    assert done.returncode == 0, done.stderr[-2000:]
    worst = json.loads(out.read_text())
    assert all(v <= limit for v in worst.values()), worst


# -- whole runs ------------------------------------------------------------------------------
#: (scene, backend, overrides): every shipped scene on both backends, short and small.
SCENES = [
    ("taylor_green", None, ["grid.n=16", "time.t_end=0.2", "time.output_interval=0.1"]),
    ("sphere_at_rest", "phasefield", ["grid.n=24", "time.t_end=0.04", "time.output_interval=0.02"]),
    ("sphere_at_rest", "levelset", ["grid.n=24", "time.t_end=0.04", "time.output_interval=0.02"]),
    ("sphere_at_rest", "phasefield", ["grid.n=24", "time.t_end=0.04", "time.output_interval=0.02",
                                      "fluid.model=stokes"]),
    ("ellipsoid_relaxation", "phasefield", ["grid.n=24", "time.t_end=0.02", "time.output_interval=0.01"]),
    ("ellipsoid_relaxation", "levelset", ["grid.n=24", "time.t_end=0.02", "time.output_interval=0.01"]),
    ("helfrich_relaxation", "phasefield", ["grid.n=24", "time.t_end=0.4", "time.output_interval=0.2"]),
    ("helfrich_relaxation", "levelset", ["grid.n=24", "time.t_end=0.4", "time.output_interval=0.2"]),
    ("torus_relaxation", "phasefield", ["grid.n=48", "time.t_end=0.04", "time.output_interval=0.02"]),
    ("torus_relaxation", "levelset", ["grid.n=48", "time.t_end=0.04", "time.output_interval=0.02"]),
    ("two_spheres_merge", "phasefield", ["grid.n=24", "time.t_end=0.04", "time.output_interval=0.02"]),
    ("two_spheres_merge", "levelset", ["grid.n=24", "time.t_end=0.04", "time.output_interval=0.02"]),
    ("disc_in_jet", "phasefield", ["grid.n=24", "time.t_end=0.003", "time.output_interval=0.0015"]),
    ("disc_in_jet", "levelset", ["grid.n=24", "time.t_end=0.003", "time.output_interval=0.0015"]),
    ("disc_in_jet_outflow", "phasefield", ["grid.n=24", "time.t_end=0.003", "time.output_interval=0.0015",
                                           "output.fields_every=1"]),
    ("disc_in_jet_outflow", "levelset", ["grid.n=24", "time.t_end=0.006", "time.output_interval=0.0015"]),
    ("disc_in_jet_outflow", "phasefield", ["grid.n=24", "time.t_end=0.003", "time.output_interval=0.0015",
                                           "time.coupling=energy-stable"]),
]



def _args(scene, backend, overrides, out):
    args = ["run", scene, "--out", str(out), "--quiet"]
    if backend:
        args += ["--backend", backend]
    for o in [*overrides, *CHEAP]:
        args += ["--set", o]
    return args


@pytest.mark.parametrize("index", range(len(SCENES)),
                         ids=[f"{s}-{b or 'fluid'}-{'-'.join(o[3:]) or 'default'}" for s, b, o in SCENES])
def test_parallel_run_equals_the_serial_run(tmp_path, index):
    scene, backend, overrides = SCENES[index]
    done = _serial(*_args(scene, backend, overrides, tmp_path / "serial"))
    assert done.returncode == 0, done.stderr[-2000:]
    for p in (1, 2, 4):
        out = tmp_path / f"p{p}"
        done = _mpirun(p, CLI, *_args(scene, backend, overrides, out))
        assert done.returncode == 0, done.stderr[-2000:]
        assert_same_diagnostics(tmp_path / "serial", out)
        assert sorted(os.listdir(out)) == sorted(os.listdir(tmp_path / "serial"))
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["processes"] == p


def test_resume_across_serial_and_parallel(tmp_path):
    """A serial run goes on from a parallel checkpoint and a parallel run from a serial one.

    Each is compared with the serial run resumed serially (the last row of a run's
    first leg is the end-of-run record, which the straight run does not write).
    """
    overrides = ["grid.n=24", "time.output_interval=0.0015", "time.t_end=0.003"]
    legs = {"ss": (_serial, _serial), "ps": (lambda *a: _mpirun(4, CLI, *a), _serial),
            "sp": (_serial, lambda *a: _mpirun(2, CLI, *a))}
    for name, (first, second) in legs.items():
        out = tmp_path / name
        done = first(*_args("disc_in_jet_outflow", "levelset", overrides, out))
        assert done.returncode == 0, done.stderr[-2000:]
        done = second("run", "--resume", str(out), "--t-end", "0.006", "--quiet")
        assert done.returncode == 0, done.stderr[-2000:]
    assert_same_diagnostics(tmp_path / "ss", tmp_path / "ps")
    assert_same_diagnostics(tmp_path / "ss", tmp_path / "sp")


def test_a_bad_scene_gives_one_error(tmp_path):
    done = _mpirun(2, CLI, "run", "sphere_at_rest", "--set", "grid.n=3", "--out", str(tmp_path / "x"))
    serial = _serial("run", "sphere_at_rest", "--set", "grid.n=3", "--out", str(tmp_path / "y"))
    assert done.returncode == serial.returncode != 0
    assert done.stderr.count("error:") == 1, done.stderr
    assert "Traceback" not in done.stderr


def test_a_failure_of_one_process_ends_the_job(tmp_path):
    """Rank 1 raises alone while rank 0 waits in a collective: the job is aborted, not left hanging."""
    import time

    started = time.monotonic()
    done = _mpirun(2, sys.executable, str(WORKER), "fail-alone", str(tmp_path / "run"), timeout=120)
    assert done.returncode != 0
    assert time.monotonic() - started < 60
    assert "rank 1:" in done.stderr and "a failure of rank 1 alone" in done.stderr


def test_more_processes_than_planes_is_refused(tmp_path):
    """Nine processes cannot share an 8³ grid as slabs: one input error naming the limit, no traceback."""
    done = _mpirun(9, CLI, "run", "taylor_green", "--set", "grid.n=8", "--out", str(tmp_path / "x"),
                   timeout=300)
    from eulerian_vesicle.run.cli import EXIT_INPUT

    assert done.returncode == EXIT_INPUT, done.stderr
    assert done.stderr.count("error:") == 1 and "at most 8 processes" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
