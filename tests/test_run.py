"""Runs end to end: the run directory, restarts, Ctrl-C and blow-ups."""

import csv
import json
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from eulerian_vesicle.run import Simulation
from eulerian_vesicle.run.cli import main
from eulerian_vesicle.run.columns import DIAGNOSTIC_COLUMNS
from eulerian_vesicle.run.scene import load_scene
from eulerian_vesicle.storage import load_checkpoint

# every output measured (sphere_at_rest as shipped measures every fifth)
SMALL = ["grid.n=16", "numerics.planner=FFTW_ESTIMATE", "output.mesh_every=1"]


def _rows(run_dir):
    with open(run_dir / "diagnostics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _numeric(rows, drop=("wall_time",)):
    out = []
    for r in rows:
        out.append([float(r[c]) if r[c] != "" else math.nan for c in DIAGNOSTIC_COLUMNS if c not in drop])
    return np.array(out)


def test_phasefield_run_writes_a_well_formed_directory(tmp_path):
    scene = load_scene("ellipsoid_relaxation",
                       overrides=SMALL + ["time.t_end=0.2", "time.output_interval=0.05"])
    result = Simulation(scene, tmp_path / "run", quiet=True).run()
    d = result.run_dir
    assert result.status == "completed"
    rows = _rows(d)
    assert tuple(rows[0].keys()) == DIAGNOSTIC_COLUMNS
    assert [int(r["step"]) for r in rows] == [0, 5, 10, 15, 20]
    assert [float(r["t"]) for r in rows] == pytest.approx([0, 0.05, 0.1, 0.15, 0.2], abs=1e-12)
    assert rows[0]["ledger_residual"] == "" and all(r["ledger_residual"] != "" for r in rows[1:])
    for r in rows:
        assert int(r["euler_characteristic"]) == 2 and int(r["components"]) == 1 and int(r["genus"]) == 0
        assert float(r["mesh_gauss_integral"]) == pytest.approx(4 * math.pi, rel=1e-9)
        assert float(r["kinetic_energy"]) == 0.0  # fluid model "none"
    # a relaxation: the energy decreases, the multipliers hold area and volume
    e = [float(r["interface_energy"]) for r in rows]
    assert all(b < a for a, b in zip(e, e[1:]))
    assert float(rows[-1]["area"]) == pytest.approx(float(rows[0]["area"]), rel=1e-9)
    assert float(rows[-1]["volume"]) == pytest.approx(float(rows[0]["volume"]), rel=1e-9)
    assert sorted(p.name for p in (d / "meshes").iterdir()) == [
        f"mesh_{s:07d}.ply" for s in (0, 5, 10, 15, 20)
    ]
    summary = json.loads((d / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == 20
    assert summary["versions"]["numpy"] == np.__version__
    assert summary["peak_memory_bytes"] > 0 and summary["wall_time_s"] > 0
    # the surface measurements' cost and the mesh files' are reported apart from the
    # stepping's, and the three add up
    assert summary["measurement_time_s"] > 0 and summary["stepping_time_s"] > 0
    assert summary["output_time_s"] > 0  # the PLY meshes
    assert summary["measurement_time_s"] + summary["output_time_s"] + summary["stepping_time_s"] == (
        pytest.approx(summary["wall_time_s"], rel=1e-12))
    resolved = tomllib.loads((d / "scene.toml").read_text())
    assert resolved["grid"]["n"] == 16 and resolved["backend"]["name"] == "phasefield"
    header, arrays = load_checkpoint(d / "checkpoint.npz")
    assert header["step"] == 20 and arrays["interface/phi"].shape == (16, 16, 16)
    assert (d / "events.csv").read_text().splitlines()[0].startswith("t,step,previous_t")


def test_fluid_only_run(tmp_path):
    code = main(["run", "taylor_green", "--out", str(tmp_path / "tg"), "--quiet", "--set", "grid.n=16",
                 "--set", "time.t_end=0.2", "--set", "time.output_interval=0.1"])
    assert code == 0
    rows = _rows(tmp_path / "tg")
    assert len(rows) == 3 and rows[0]["area"] == "" and rows[0]["mesh_bending_energy"] == ""
    # Taylor–Green at t = 0: Ekin = |Ω|/8 for amplitude 1
    assert float(rows[0]["kinetic_energy"]) == pytest.approx((2 * math.pi) ** 3 / 8, rel=1e-12)
    assert not (tmp_path / "tg" / "meshes").exists()


@pytest.mark.parametrize("scene_name, extra", [
    ("sphere_at_rest", ["time.t_end=0.2", "time.output_interval=0.04", "output.checkpoint_every=1",
                        "output.mesh_every=1"]),
    ("taylor_green", ["time.t_end=0.4", "time.output_interval=0.08", "output.checkpoint_every=1"]),
])
def test_resume_equals_uninterrupted(tmp_path, monkeypatch, scene_name, extra):
    scene = load_scene(scene_name, overrides=SMALL + extra)
    full = Simulation(scene, tmp_path / "full", quiet=True).run()
    assert full.status == "completed"

    # Interrupt (Ctrl-C) in the middle of step 13: KeyboardInterrupt from inside the step.
    from eulerian_vesicle.model import coupling

    original = coupling.Coupling.step

    def interrupted(self, state, dt, t_new=None):
        if state.step == 13:
            raise KeyboardInterrupt
        return original(self, state, dt, t_new)

    monkeypatch.setattr(coupling.Coupling, "step", interrupted)
    part = Simulation(scene, tmp_path / "part", quiet=True).run()
    assert part.status == "interrupted" and part.steps == 13
    header, _ = load_checkpoint(tmp_path / "part" / "checkpoint.npz")
    assert header["step"] == 13
    monkeypatch.setattr(coupling.Coupling, "step", original)
    resumed = Simulation.from_checkpoint(tmp_path / "part", quiet=True).run()
    assert resumed.status == "completed"
    a, b = _numeric(_rows(tmp_path / "full")), _numeric(_rows(tmp_path / "part"))
    assert a.shape == b.shape
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12, equal_nan=True)


def test_resume_from_an_output_checkpoint_after_a_crash(tmp_path, monkeypatch):
    """A crash (not Ctrl-C) keeps the last output checkpoint; resuming from it reproduces the lost rows.

    Resuming from the checkpoint drops the rows written after it and reproduces them.
    """
    scene = load_scene("ellipsoid_relaxation",
                       overrides=SMALL + ["time.t_end=0.2", "time.output_interval=0.04",
                                          "output.checkpoint_every=2"])
    full = Simulation(scene, tmp_path / "full", quiet=True).run()
    from eulerian_vesicle.model import coupling

    original = coupling.Coupling.step

    def crash(self, state, dt, t_new=None):
        if state.step == 14:
            raise MemoryError("simulated crash")
        return original(self, state, dt, t_new)

    monkeypatch.setattr(coupling.Coupling, "step", crash)
    with pytest.raises(MemoryError):
        Simulation(scene, tmp_path / "part", quiet=True).run()
    header, _ = load_checkpoint(tmp_path / "part" / "checkpoint.npz")
    assert header["step"] == 8  # outputs at 0, 4, 8, 12: checkpoints at outputs 0, 2 (steps 0, 8)
    assert int(_rows(tmp_path / "part")[-1]["step"]) == 12
    monkeypatch.setattr(coupling.Coupling, "step", original)
    Simulation.from_checkpoint(tmp_path / "part", quiet=True).run()
    np.testing.assert_allclose(_numeric(_rows(tmp_path / "part")), _numeric(_rows(full.run_dir)), rtol=1e-9,
                               atol=1e-12, equal_nan=True)


def test_blow_up_is_caught_and_reported(tmp_path, capsys):
    """A penalty 10^4 times too stiff for ETD2's explicit step blows up, and the run reports it.

    The SAV default takes the penalty implicitly and does not blow up.  The run must stop with
    the step, the quantity and a cause, exit 2, and keep the good outputs.
    """
    out = tmp_path / "boom"
    code = main(["run", "ellipsoid_relaxation", "--out", str(out), "--quiet",
                 *sum((["--set", s] for s in SMALL), []),
                 "--set", 'phasefield.scheme="etd2"',
                 "--set", 'membrane.area.constraint="penalty"', "--set", "membrane.area.stiffness=1e4",
                 "--set", "time.t_end=2.0", "--set", "time.output_interval=0.01"])
    err = capsys.readouterr().err
    assert code == 2
    assert "blow-up at step" in err and "Likely cause" in err and "step bound" in err
    assert "ε/h = " in err  # the phase field's resolution hint
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "blew-up"
    bad_step = summary["blow_up"]["step"]
    rows = _rows(out)
    assert rows and int(rows[-1]["step"]) < bad_step
    assert all(math.isfinite(float(r["interface_energy"])) for r in rows)
    header, arrays = load_checkpoint(out / "checkpoint.npz")
    assert header["step"] < bad_step and np.all(np.isfinite(arrays["interface/phi"]))


def test_cli_bad_input(tmp_path, capsys):
    assert main(["run", "no_such_scene", "--out", str(tmp_path / "x")]) == 1
    assert "neither a file nor a shipped scene" in capsys.readouterr().err
    assert main(["run", "sphere_at_rest", "--set", "grid.n=4", "--out", str(tmp_path / "y")]) == 1
    assert "'grid.n' = [4, 4, 4]: must be >= 8" in capsys.readouterr().err
    assert main(["run", "--resume", str(tmp_path / "nothing")]) == 1
    assert main(["scenes"]) == 0
    assert "disc_in_jet" in capsys.readouterr().out
    assert main(["info"]) == 0
    assert "FFT threads" in capsys.readouterr().out


def test_levelset_run_writes_a_well_formed_directory(tmp_path):
    """The same shipped scene with only the backend switched."""
    code = main(["run", "sphere_at_rest", "--backend", "levelset", "--out", str(tmp_path / "ls"), "--quiet",
                 "--set", "grid.n=24", "--set", "numerics.planner=FFTW_ESTIMATE", "--set", "time.t_end=0.1",
                 "--set", "time.output_interval=0.05", "--set", "output.mesh_every=1"])
    assert code == 0
    d = tmp_path / "ls"
    rows = _rows(d)
    assert [int(r["step"]) for r in rows] == [0, 5, 10]
    assert tomllib.loads((d / "scene.toml").read_text())["backend"]["name"] == "levelset"
    for r in rows:
        assert int(r["euler_characteristic"]) == 2 and int(r["components"]) == 1
        assert float(r["mesh_area"]) == pytest.approx(4 * math.pi * 1.5**2, rel=1e-3)
    # a sphere at rest: the fluid barely moves and the ledger closes against the scale of F
    assert max(float(r["kinetic_energy"]) for r in rows) < 1e-2
    assert all(abs(float(r["ledger_residual"])) < 1e-2 * float(rows[0]["interface_energy"]) for r in rows[1:])
    assert json.loads((d / "summary.json").read_text())["backend"] == "levelset"


def test_step_collapse_stops_names_the_bound_and_checkpoints(tmp_path, capsys):
    """An adaptive run whose step bound is below ``time.dt_min`` stops at once and checkpoints.

    It stops with status "step-collapsed", exit 2, names the limiting bound, and checkpoints
    the (good) state it stopped at; a dt_min below the bound changes nothing.
    """
    common = [*SMALL, 'backend.name="levelset"', 'fluid.model="navier-stokes"', "fluid.viscosity=1.0",
              "time.cfl=0.2", "time.t_end=0.02", "time.output_interval=0.01"]
    scene = load_scene("ellipsoid_relaxation", overrides=common)
    sim = Simulation(scene)  # no run directory: nothing is written
    bounds = sim.assembly.coupling.step_bounds(sim.state, 0.2)
    assert set(bounds) == {"advection", "backend"} and math.isfinite(bounds["backend"])
    assert min(bounds.values()) == bounds["backend"]  # a fluid at rest: the explicit bending force's limit
    out = tmp_path / "collapse"
    args = ["run", "ellipsoid_relaxation", "--out", str(out), "--quiet",
            *sum((["--set", s] for s in common), []),
            "--set", f"time.dt_min={2 * bounds['backend']}"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "step collapse at step 0" in err and "the backend bound set" in err and "time.dt_min" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "step-collapsed" and summary["blow_up"]["quantity"] == "time_step"
    assert float(summary["blow_up"]["value"]) == pytest.approx(bounds["backend"], rel=1e-12)
    header, arrays = load_checkpoint(out / "checkpoint.npz")
    # a good state: no NaN anywhere (an unbounded step bound is a legitimate +inf)
    assert header["step"] == 0 and all(not np.any(np.isnan(a)) for a in arrays.values())
    ok = main([*args[:-1], f"time.dt_min={0.5 * bounds['backend']}", "--out", str(tmp_path / "fine")])
    assert ok == 0 and json.loads((tmp_path / "fine" / "summary.json").read_text())["status"] == "completed"


@pytest.mark.parametrize("overrides, message", [
    (["time.dt_min=1e-4"], "applies to the adaptive step only"),
    (["time.cfl=0.2", "time.dt_max=1e-3", "time.dt_min=1e-3"],
     "'time.dt_min' = 0.001: must be in [0, time.dt_max = 0.001)"),
    (["time.cfl=0.2", "time.dt_min=-1.0"], "'time.dt_min' = -1.0"),
])
def test_dt_min_is_validated(overrides, message):
    from eulerian_vesicle.run.scene import SceneError

    with pytest.raises(SceneError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        load_scene("ellipsoid_relaxation", overrides=[*SMALL, *overrides])


def test_peak_memory_is_the_runs_own(tmp_path):
    """A worker process that held 800 MB before must not report them as the next run's peak.

    The harness reuses worker processes: the run resets the peak resident set.
    """
    def resident() -> int:
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) * 1024 for line in fh if line.startswith("VmRSS:"))

    big = np.ones(100_000_000)  # 800 MB, touched: the process's peak is now above them
    big_bytes = big.nbytes
    del big  # returned to the system (a large allocation is its own mapping)
    before = resident()
    scene = load_scene("ellipsoid_relaxation",
                       overrides=SMALL + ["time.t_end=0.02", "time.output_interval=0.01"])
    summary = Simulation(scene, tmp_path / "run", quiet=True).run().summary
    if summary["peak_memory_scope"] != "run":
        pytest.skip("this system cannot reset the peak resident set")
    # a 16^3 run needs a few MB on top of what the process already holds
    assert 0 < summary["peak_memory_bytes"] < before + 0.5 * big_bytes


@pytest.mark.parametrize("override, culprit", [
    ('phasefield.scheme="rk4"', "'phasefield.scheme' = 'rk4': must be one of sav, etd2, etd1"),
    ('phasefield.volume_functional="foo"',
     "'phasefield.volume_functional' = 'foo': must be one of interface, bulk"),
    ("phasefield.sav_relaxation=2.0", "'phasefield.sav_relaxation' = 2.0: must be >= 0 and <= 1"),
])
def test_backend_range_errors_are_bad_input(override, culprit, tmp_path, capsys):
    """A value the backend refuses is exit 1 with a message naming it, at load time.

    The refusal comes before the numerics are imported; nothing is written.
    """
    out = tmp_path / "bad"
    assert main(["run", "ellipsoid_relaxation", "--out", str(out), "--quiet", "--set", override]) == 1
    err = capsys.readouterr().err
    assert culprit in err and "Traceback" not in err
    assert not out.exists()


# --- the command line's contract ---------------------------------------------------------------------


def test_help_lists_the_exit_codes_and_version_exists(capsys):
    from eulerian_vesicle import __version__
    from eulerian_vesicle.run.cli import EXIT_CODES

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"eulerian-vesicle {__version__}"
    assert main(["run", "--help"]) == 0
    out = capsys.readouterr().out
    for code in EXIT_CODES:
        assert f"\n  {code:3d}  " in out
    for flag in ("--overwrite", "--dry-run", "--t-end", "--ignore-memory-check", "--resume"):
        assert flag in out


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "disc_in_jet_outflow", "--set", "grid.n=32", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "[grid]\nn = 32" in out and "[outflow]" in out  # the resolved scene, overrides applied
    assert "memory estimate:" in out and "fluid.navier-stokes" in out and "memory available:" in out
    assert "step bounds at t = 0: advection" in out and "estimated steps: about" in out
    assert list(tmp_path.iterdir()) == []
    assert main(["run", "ellipsoid_relaxation", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "fixed step time.dt = 0.01: 1200 steps" in out and "21 outputs" in out
    assert list(tmp_path.iterdir()) == []


def test_summary_numbers_schema_residual_and_file_modes(tmp_path, capsys):
    """summary.json holds numbers as numbers and its schema version; the printed residual is the CSV's.

    Files are 0644 under umask 022 and follow the umask (0600 under 077).
    """
    old = os.umask(0o022)
    try:
        d = tmp_path / "run"
        assert main(["run", "sphere_at_rest", "--out", str(d), *sum((["--set", s] for s in SMALL), []),
                     "--set", "time.t_end=0.1", "--set", "time.output_interval=0.05"]) == 0
        out = capsys.readouterr().out
        os.umask(0o077)
        d2 = tmp_path / "private"
        assert main(["run", "sphere_at_rest", "--out", str(d2), "--quiet",
                     *sum((["--set", s] for s in SMALL), []),
                     "--set", "time.t_end=0.02", "--set", "time.output_interval=0.01"]) == 0
    finally:
        os.umask(old)
    s = json.loads((d / "summary.json").read_text())
    assert s["schema_version"] == 3
    assert isinstance(s["final"]["step"], int) and isinstance(s["final"]["kinetic_energy"], float)
    assert isinstance(s["final"]["euler_characteristic"], int) and "wall_time" in s["final"]
    residuals = [abs(float(r["ledger_residual"])) for r in _rows(d) if r["ledger_residual"]]
    assert s["max_abs_ledger_residual_csv"] == max(residuals)
    assert s["max_abs_ledger_residual"] >= s["max_abs_ledger_residual_csv"]
    assert f"max |ledger_residual| over diagnostics.csv = {max(residuals):.3e}" in out
    assert s["memory_estimate_bytes"] > 0
    for p in [*d.iterdir(), *(d / "meshes").iterdir()]:
        if p.is_file():
            assert oct(p.stat().st_mode & 0o777) == "0o644", p
    for p in d2.iterdir():
        if p.is_file():
            assert oct(p.stat().st_mode & 0o777) == "0o600", p


def test_overwrite_clears_the_old_run(tmp_path, capsys):
    d = tmp_path / "run"
    common = ["run", "sphere_at_rest", "--out", str(d), "--quiet", *sum((["--set", s] for s in SMALL), [])]
    assert main([*common, "--set", "time.t_end=0.1", "--set", "time.output_interval=0.02"]) == 0
    assert len(list((d / "meshes").iterdir())) == 6
    assert main([*common, "--set", "time.t_end=0.02", "--set", "time.output_interval=0.02"]) == 3
    assert "--overwrite" in capsys.readouterr().err
    assert main([*common, "--set", "time.t_end=0.02", "--set", "time.output_interval=0.02",
                 "--overwrite"]) == 0
    assert sorted(p.name for p in (d / "meshes").iterdir()) == ["mesh_0000000.ply", "mesh_0000002.ply"]
    assert [r["step"] for r in _rows(d)] == ["0", "2"]


def test_the_api_refuses_or_warns_about_a_used_directory(tmp_path):
    from eulerian_vesicle.run.rundir import RunDirectoryError
    from eulerian_vesicle.run.simulation import RunDirectoryWarning

    scene = load_scene("sphere_at_rest", overrides=SMALL + ["time.t_end=0.02", "time.output_interval=0.01"])
    Simulation(scene, tmp_path / "run", quiet=True).run()
    with pytest.raises(RunDirectoryError, match="already holds a run"):
        Simulation(scene, tmp_path / "run", quiet=True, overwrite=False)
    with pytest.warns(RunDirectoryWarning, match="holds an earlier run's files"):
        Simulation(scene, tmp_path / "run", quiet=True).run()
    assert Simulation(scene, tmp_path / "run", quiet=True, overwrite=True).run().status == "completed"


def _measured_vs_estimated(name, n, tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import bench_memory
    finally:
        sys.path.pop(0)
    return bench_memory.measure(name, n, tmp_path)


@pytest.mark.parametrize("name", ["tg", "pf-ns", "ls-ns"])
def test_memory_estimate_within_20_percent_at_32(name, tmp_path):
    """The estimate against the measured peak of a whole run (a subprocess, so the peak is its own)."""
    r = _measured_vs_estimated(name, 32, tmp_path)
    assert r["scope"] == "run" and abs(r["error"]) <= 0.2, r


@pytest.mark.slow
@pytest.mark.parametrize("name", ["tg", "pf-none", "pf-ns", "pf-jet-out", "ls-ns", "ls-jet-out",
                                  "ls-prescribed"])
def test_memory_estimate_within_20_percent_at_64(name, tmp_path):
    r = _measured_vs_estimated(name, 64, tmp_path)
    assert r["scope"] == "run" and abs(r["error"]) <= 0.2, r


def test_a_run_that_compiles_says_so_once(tmp_path):
    """A first run (an empty numba cache) says it compiles the kernels; the second does not.

    The fluid-only scene compiles only the fluid's kernels (a few seconds).
    """
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache"), "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "eulerian_vesicle", "run", "taylor_green", "--quiet", "--set", "grid.n=16",
           "--set", "time.t_end=0.02", "--set", "time.output_interval=0.01",
           "--set", "numerics.planner=FFTW_ESTIMATE"]
    first = subprocess.run([*cmd, "--out", str(tmp_path / "a")], capture_output=True, text=True, env=env,
                           timeout=600)
    second = subprocess.run([*cmd, "--out", str(tmp_path / "b")], capture_output=True, text=True, env=env,
                            timeout=600)
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    assert first.stderr.count("compiling numerical kernels, once per machine, about 5 s") == 1, first.stderr
    assert "compiling" not in second.stderr, second.stderr
    assert list((tmp_path / "numba-cache").rglob("eulerian-vesicle-fluid_kernels-*.compiled"))


def test_compile_stamps_follow_the_kernel_sources(tmp_path, monkeypatch):
    """A stamp is keyed by the kernel module's source (and numba, Python, the cache folder)."""
    from eulerian_vesicle.run import compilation

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    import numba.core.config

    monkeypatch.setattr(numba.core.config, "CACHE_DIR", str(tmp_path / "cache"))
    assert compilation.pending(["fluid", "levelset.kernels"]) == ["fluid", "levelset.kernels"]
    compilation.mark_compiled(["fluid"])
    assert compilation.pending(["fluid", "levelset.kernels"]) == ["levelset.kernels"]
    path = compilation.stamp_path("fluid")
    assert str(tmp_path / "cache") in str(path) and path.exists()
    assert compilation.notice([]) is None and "about" in compilation.notice(["geometry"])
