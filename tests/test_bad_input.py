"""Bad input of every kind: one message naming the culprit, a documented exit code, no traceback.

Each case runs the command line (``eulerian_vesicle.run.cli.main``, in process) on one bad
input and checks four things: the exit code (``cli.EXIT_CODES``), that the message on
stderr names the culprit (the key, value, file, variable or flag), that no traceback
is printed, and that no file that existed before changed (nor was a new one left).

The classes: scene files, scene values and overrides, initial-field files, the command
line, environment variables, output locations (a file, under a file, unwritable, a
full or read-only file system: the atomic writer's ``_write_all`` made to raise
``ENOSPC``/``EROFS``, and, where ``unshare`` allows it without privileges, a real
200 kB tmpfs and a read-only remount), run directories and checkpoints on resume, and
grids too large for memory.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eulerian_vesicle import storage as outputs
from eulerian_vesicle.run import cli
from eulerian_vesicle.run.cli import main

#: A small valid scene: a phase-field sphere relaxing without a fluid, 16³, 2 steps.
BASE = """\
name = "tiny"
[grid]
n = 16
[time]
t_end = 0.02
dt = 0.01
output_interval = 0.01
[fluid]
model = "none"
[membrane.area]
constraint = "multipliers"
[shape]
kind = "sphere"
radius = 1.5
[backend]
name = "phasefield"
[phasefield]
interface_width_cells = 2.5
[output]
ply = false
checkpoint_every = 1
[numerics]
planner = "FFTW_ESTIMATE"
"""

#: The same sphere for an initial-field file (16³ on [-π, π)³).
GRID = 16


def _snapshot(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _scene_file(tmp: Path, text: str = BASE, name: str = "scene.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def _with(text: str, section: str, line: str) -> str:
    """Insert ``line`` at the top of ``[section]`` of ``text`` (replacing a key of the same name)."""
    key = line.split("=")[0].strip()
    out, inside = [], False
    for ln in text.splitlines():
        if ln.startswith("["):
            inside = ln.strip() == f"[{section}]"
            out.append(ln)
            if inside:
                out.append(line)
            continue
        if inside and ln.split("=")[0].strip() == key:
            continue
        out.append(ln)
    if f"[{section}]" not in text:
        out += [f"[{section}]", line]
    return "\n".join(out) + "\n"


def _field_file(tmp: Path, name: str = "field.npz", **arrays) -> Path:
    p = tmp / name
    np.savez(p, **arrays)
    return p


def _sphere(n: int = GRID) -> np.ndarray:
    x = np.linspace(-np.pi, np.pi, n, endpoint=False)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    return 1.5 - np.sqrt(X**2 + Y**2 + Z**2)


def _file_scene(tmp: Path, field_path: str, holds: str = "distance") -> Path:
    text = BASE.replace('kind = "sphere"\nradius = 1.5',
                        f'kind = "file"\npath = "{field_path}"\nfield = "{holds}"'
                        + ('\nwidth = 0.3' if holds == "phase" else ""))
    return _scene_file(tmp, text)


def run_case(capsys, argv, code, *culprits, root: Path):
    """Run the command; check the code, the culprits, no traceback, no file changed or left."""
    before = _snapshot(root)
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert rc == code, f"exit {rc}, expected {code}; stderr:\n{err}"
    assert "Traceback" not in err and "Traceback" not in out, err
    # one message (a parser's own text inside it may say "syntax error: ...")
    assert sum(line.startswith("error:") for line in err.splitlines()) == 1, err
    for c in culprits:
        assert c in err, f"{c!r} not in:\n{err}"
    assert _snapshot(root) == before, "a file changed"
    return err


# --- scene files ------------------------------------------------------------------------------------
def _binary(tmp):
    p = tmp / "binary.toml"
    p.write_bytes(bytes(range(256)) * 4)
    return ["run", p, "--out", tmp / "o"]


def _latin1(tmp):
    p = tmp / "latin1.toml"
    p.write_bytes(BASE.replace('"tiny"', '"caf\xe9"').encode("latin-1"))
    return ["run", p, "--out", tmp / "o"]


def _utf16(tmp):
    p = tmp / "utf16.toml"
    p.write_bytes(BASE.encode("utf-16"))
    return ["run", p, "--out", tmp / "o"]


def _broken_link(tmp):
    p = tmp / "link.toml"
    p.symlink_to(tmp / "nowhere.toml")
    return ["run", p, "--out", tmp / "o"]


def _fifo(tmp):
    p = tmp / "fifo.toml"
    os.mkfifo(p)
    return ["run", p, "--out", tmp / "o"]


def _huge(tmp):
    p = tmp / "huge.toml"
    p.write_text(BASE + "# " + "x" * (5 * 2**20) + "\n")
    return ["run", p, "--out", tmp / "o"]


def _scene_dir(tmp):
    (tmp / "adir").mkdir()
    return ["run", tmp / "adir", "--out", tmp / "o"]


SCENE_FILES = [
    ("missing-file", lambda t: ["run", t / "nope.toml", "--out", t / "o"], 1,
     ["nope.toml", "does not exist"]),
    ("unknown-name", lambda t: ["run", "taylor_gren", "--out", t / "o"], 1,
     ["'taylor_gren'", "did you mean 'taylor_green'"]),
    ("directory", _scene_dir, 1, ["adir", "is a directory"]),
    ("binary", _binary, 1, ["binary.toml", "NUL bytes"]),
    ("latin-1", _latin1, 1, ["latin1.toml", "not UTF-8"]),
    ("utf-16", _utf16, 1, ["utf16.toml"]),
    ("broken-link", _broken_link, 1, ["link.toml", "broken symbolic link"]),
    ("fifo", _fifo, 1, ["fifo.toml", "not a regular file"]),
    ("huge", _huge, 1, ["huge.toml", "larger than"]),
    ("invalid-toml", lambda t: ["run", _scene_file(t, BASE + "[grid\n"), "--out", t / "o"], 1,
     ["scene.toml", "not valid TOML"]),
    ("empty", lambda t: ["run", _scene_file(t, ""), "--out", t / "o"], 1, ["'[grid]' is missing"]),
    ("typo-t_ned", lambda t: ["run", _scene_file(t, BASE.replace("t_end", "t_ned")), "--out", t / "o"], 1,
     ["'time.t_ned'", "did you mean 'time.t_end'"]),
    ("table-as-value", lambda t: ["run", _scene_file(t, "time = 3\n"
                                                     + BASE.replace("[time]\nt_end = 0.02\ndt = 0.01\n"
                                                                    "output_interval = 0.01\n", "")),
                                  "--out", t / "o"], 1, ["'time' must be a table"]),
    ("unknown-table", lambda t: ["run", _scene_file(t, BASE + "[solver]\nx = 1\n"), "--out", t / "o"], 1,
     ["'solver'"]),
    ("name-with-slash", lambda t: ["run", _scene_file(t, BASE.replace('"tiny"', '"../../etc"')),
                                   "--out", t / "o"], 1,
     ["'name' = '../../etc'"]),
]

# --- scene values, through --set -----------------------------------------------------------------------
VALUES = [
    ("grid-n-small", ["grid.n=4"], ["'grid.n' = [4, 4, 4]", ">= 8"]),
    ("grid-n-string", ['grid.n="big"'], ["'grid.n' = 'big'"]),
    ("grid-n-two", ["grid.n=[16, 16]"], ["'grid.n' = [16, 16]", "list of 3 integers"]),
    ("grid-length-negative", ["grid.length=-1"], ["'grid.length' = [-1.0, -1.0, -1.0]", "> 0"]),
    ("grid-length-huge", ["grid.length=1e300"], ["'grid.length'", "1e+12"]),
    ("t_end-negative", ["time.t_end=-1"], ["'time.t_end' = -1.0", "> 0"]),
    ("t_end-nan", ["time.t_end=nan"], ["'time.t_end' = nan", "finite"]),
    ("dt-zero", ["time.dt=0"], ["'time.dt' = 0.0", "> 0"]),
    ("dt-too-many-steps", ["time.dt=1e-12", "time.output_interval=0.01"], ["'time.dt' = 1e-12", "steps"]),
    ("cfl-above-bound", ['fluid.model="navier-stokes"', "time.cfl=1.5"], ["'time.cfl' = 1.5", "0.2303"]),
    ("output-interval-not-multiple", ["time.output_interval=0.015"], ["'time.output_interval' = 0.015",
                                                                       "whole multiple"]),
    ("fluid-model", ['fluid.model="euler"'], ["'fluid.model' = 'euler'", "navier-stokes"]),
    ("viscosity-negative", ['fluid.model="stokes"', "fluid.viscosity=-1"],
     ["'fluid.viscosity' = -1.0", ">= 0"]),
    ("flow-kind", ['fluid.model="stokes"', 'flow.kind="vortex"'], ["'flow.kind' = 'vortex'"]),
    ("area-target-negative", ["membrane.area.target=-1"], ["'membrane.area.target' = -1.0", "> 0"]),
    ("volume-target-zero", ['membrane.volume.constraint="multipliers"', "membrane.volume.target=0"],
     ["'membrane.volume.target' = 0.0"]),
    ("penalty-without-stiffness", ['membrane.area.constraint="penalty"'],
     ["'membrane.area.stiffness' is missing"]),
    ("shape-kind", ['shape.kind="cube"'], ["'shape.kind' = 'cube'"]),
    ("radius-zero", ["shape.radius=0"], ["'shape.radius' = 0.0", "> 0"]),
    ("sphere-too-big", ["shape.radius=3.2"], ["'[shape]'", "does not fit"]),
    ("backend-name", ['backend.name="foo"'], ["'backend.name' = 'foo'"]),
    ("mobility-type", ['phasefield.mobility="fast"'], ["'phasefield.mobility' = 'fast'", "number"]),
    ("mobility-negative", ["phasefield.mobility=-1"], ["'phasefield.mobility' = -1", "> 0"]),
    ("stabilization-below-one", ["phasefield.stabilization=0.5"],
     ["'phasefield.stabilization' = 0.5", ">= 1"]),
    ("phasefield-cfl-sav", ["phasefield.cfl=0.5"], ["'phasefield.cfl' = 0.5", "Adams-Bashforth 3"]),
    ("levelset-cfl", ['backend.name="levelset"', "levelset.cfl=0.5"], ["'levelset.cfl' = 0.5"]),
    ("levelset-filter-order", ['backend.name="levelset"', "levelset.filter_order=1"],
     ["'levelset.filter_order' = 1", ">= 2"]),
    ("levelset-energy-name", ['backend.name="levelset"', 'levelset.energy="global"'],
     ["'levelset.energy' = 'global'"]),
    ("interface-too-thin", ["phasefield.interface_width_cells=0.5"],
     ["'phasefield.interface_width_cells' = 0.5"]),
    ("checkpoint-every-zero", ["output.checkpoint_every=0"], ["'output.checkpoint_every' = 0", ">= 1"]),
    ("mesh-every-float", ["output.mesh_every=1.5"], ["'output.mesh_every' = 1.5"]),
    ("fft-name", ['numerics.fft="mkl"'], ["'numerics.fft' = 'mkl'"]),
    ("threads-zero", ["numerics.threads=0"], ["'numerics.threads' = 0"]),
    ("threads-huge", ["numerics.threads=100000"], ["'numerics.threads' = 100000"]),
    ("spontaneous-curvature", ["membrane.spontaneous_curvature=1e6"], ["'membrane.spontaneous_curvature'",
                                                                       "grid spacing"]),
    ("outflow-axis", ['outflow.axis="w"'], ["'outflow.axis' = 'w'"]),
    ("override-no-equals", ["grid.n"], ["override 'grid.n'", "key.path=value"]),
    ("override-empty-part", ["grid..n=16"], ["override 'grid..n=16'", "empty part"]),
    ("override-into-value", ["grid.n.x=3"], ["override 'grid.n.x=3'", "'n' is not a table"]),
]

# --- initial-field files -------------------------------------------------------------------------------
def _f(tmp, **arrays):
    return ["run", _file_scene(tmp, str(_field_file(tmp, **arrays))), "--out", tmp / "o"]


def _npy(tmp):
    p = tmp / "field.npy"
    np.save(p, _sphere())
    return ["run", _file_scene(tmp, str(p)), "--out", tmp / "o"]


def _pickled(tmp):
    p = tmp / "field.npz"
    np.savez(p, field=np.array([{"a": 1}], dtype=object))
    return ["run", _file_scene(tmp, str(p)), "--out", tmp / "o"]


def _truncated_npz(tmp):
    p = _field_file(tmp, field=_sphere())
    p.write_bytes(p.read_bytes()[:300])
    return ["run", _file_scene(tmp, str(p)), "--out", tmp / "o"]


def _text_npz(tmp):
    p = tmp / "field.npz"
    p.write_text("this is not an archive\n")
    return ["run", _file_scene(tmp, str(p)), "--out", tmp / "o"]


def _field_dir(tmp):
    (tmp / "fields").mkdir()
    return ["run", _file_scene(tmp, str(tmp / "fields")), "--out", tmp / "o"]


def _with_nan(tmp):
    f = _sphere()
    f[3, 4, 5] = np.nan
    return _f(tmp, field=f)


FIELD_FILES = [
    ("field-missing", lambda t: ["run", _file_scene(t, str(t / "none.npz")), "--out", t / "o"], 1,
     ["'shape.path'", "none.npz", "does not exist"]),
    ("field-directory", _field_dir, 1, ["'shape.path'", "not a file"]),
    ("field-npy", _npy, 1, ["'shape.path'", "field.npy"]),
    ("field-pickled", _pickled, 1, ["'shape.path'", "pickle"]),
    ("field-complex", lambda t: _f(t, field=_sphere().astype(complex)), 1, ["'field' has dtype complex128"]),
    ("field-bool", lambda t: _f(t, field=_sphere() > 0), 1, ["'field' has dtype bool"]),
    ("field-strings", lambda t: _f(t, field=np.full((GRID,) * 3, "a")), 1, ["'field' has dtype <U1"]),
    ("field-shape", lambda t: _f(t, field=_sphere(12)), 1,
     ["'field' has shape (12, 12, 12)", "(16, 16, 16)"]),
    ("field-nan", _with_nan, 1, ["must be finite", "(3, 4, 5)"]),
    ("field-no-sign-change", lambda t: _f(t, field=np.ones((GRID,) * 3)), 1, ["must change sign"]),
    ("field-no-array", lambda t: _f(t, phi=_sphere()), 1, ["holds ['phi'], not 'field'"]),
    ("field-truncated", _truncated_npz, 1, ["'shape.path'", "cannot read"]),
    ("field-text", _text_npz, 1, ["'shape.path'", "cannot read"]),
    ("phase-out-of-range", lambda t: ["run", _file_scene(t, str(_field_file(t, field=3 * np.tanh(_sphere()))),
                                                         "phase"), "--out", t / "o"], 1,
     ["must lie in [-1, 1]"]),
]

# --- the command line and the environment ---------------------------------------------------------------
COMMAND_LINE = [
    ("no-scene", lambda t: ["run", "--out", t / "o"], 1, ["give a SCENE"]),
    ("no-command", lambda t: [], 1, ["the following arguments are required"]),
    ("unknown-option", lambda t: ["run", _scene_file(t), "--bogus"], 1, ["unrecognized arguments: --bogus"]),
    ("backend-choice", lambda t: ["run", _scene_file(t), "--backend", "foo"], 1, ["--backend", "'foo'"]),
    ("t-end-not-a-number", lambda t: ["run", _scene_file(t), "--t-end", "soon"], 1, ["--t-end", "'soon'"]),
    ("t-end-negative", lambda t: ["run", _scene_file(t), "--t-end", "-1", "--out", t / "o"], 1,
     ["--t-end -1.0"]),
    ("t-end-infinite", lambda t: ["run", _scene_file(t), "--t-end", "inf", "--out", t / "o"], 1,
     ["--t-end inf"]),
    ("plot-missing", lambda t: ["plot", t / "nothing"], 1, ["nothing", "does not exist"]),
    ("plot-not-a-run", lambda t: (t / "empty").mkdir() or ["plot", t / "empty"], 1, ["no diagnostics.csv"]),
]

ENVIRONMENT = [
    ("fft-threads-word", {"EULERIAN_VESICLE_FFT_THREADS": "many"},
     ["EULERIAN_VESICLE_FFT_THREADS", "'many'"]),
    ("fft-threads-zero", {"EULERIAN_VESICLE_FFT_THREADS": "0"}, ["EULERIAN_VESICLE_FFT_THREADS", "'0'"]),
    ("numba-threads", {"NUMBA_NUM_THREADS": "-2"}, ["NUMBA_NUM_THREADS", "'-2'"]),
    ("memory-variable", {"EULERIAN_VESICLE_MEMORY_AVAILABLE": "lots"}, ["EULERIAN_VESICLE_MEMORY_AVAILABLE"]),
]


@pytest.mark.parametrize("case, setup, code, culprits", SCENE_FILES + FIELD_FILES + COMMAND_LINE,
                         ids=[c[0] for c in SCENE_FILES + FIELD_FILES + COMMAND_LINE])
def test_bad_files_and_command_lines(case, setup, code, culprits, tmp_path, capsys):
    argv = setup(tmp_path)
    run_case(capsys, argv, code, *culprits, root=tmp_path)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("case, overrides, culprits", VALUES, ids=[c[0] for c in VALUES])
def test_bad_values(case, overrides, culprits, tmp_path, capsys):
    scene = _scene_file(tmp_path)
    argv = ["run", scene, "--out", tmp_path / "o", *sum((["--set", o] for o in overrides), [])]
    run_case(capsys, argv, 1, *culprits, root=tmp_path)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("case, env, culprits", ENVIRONMENT, ids=[c[0] for c in ENVIRONMENT])
def test_bad_environment(case, env, culprits, tmp_path, capsys, monkeypatch):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o"], 1, *culprits, root=tmp_path)


def test_numba_cache_dir_that_is_a_file(tmp_path, capsys, monkeypatch):
    f = tmp_path / "cache"
    f.write_text("x")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(f))
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o"], 1, "NUMBA_CACHE_DIR",
             "is a file", root=tmp_path)


# --- output locations ---------------------------------------------------------------------------------------
def test_out_is_a_file(tmp_path, capsys):
    (tmp_path / "o").write_text("keep me")
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o"], 3, str(tmp_path / "o"),
             "is a file", root=tmp_path)


def test_out_under_a_file(tmp_path, capsys):
    (tmp_path / "f").write_text("keep me")
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "f" / "run"], 3, str(tmp_path / "f"),
             "is a file", root=tmp_path)


def test_out_not_empty(tmp_path, capsys):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "thesis.tex").write_text("keep me")
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o"], 3, "not empty", "thesis.tex",
             root=tmp_path)


def test_overwrite_refuses_a_directory_that_is_not_a_run(tmp_path, capsys):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "scene.toml").write_text("a run's file")
    (tmp_path / "o" / "thesis.tex").write_text("not a run's")
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o", "--overwrite"], 3, "--overwrite",
             "thesis.tex", "nothing was removed", root=tmp_path)


def test_out_unwritable(tmp_path, capsys, monkeypatch):
    """A folder that cannot be written (as root every folder can: os.access is made to say no)."""
    real = os.access
    monkeypatch.setattr(cli.os, "access", lambda p, mode: False if Path(p) == tmp_path else real(p, mode))
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o"], 4, str(tmp_path),
             "permission denied", root=tmp_path)


@pytest.mark.parametrize("err, reason", [(errno.EROFS, "read-only"), (errno.ENOSPC, "full"),
                                         (errno.EDQUOT, "quota")])
def test_read_only_or_full_file_system_at_the_start(err, reason, tmp_path, capsys, monkeypatch):
    """Every write fails (the atomic writer's one write function raises)."""
    def fail(fh, chunks):
        raise OSError(err, os.strerror(err))

    monkeypatch.setattr(outputs, "_write_all", fail)
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o", "--quiet"], 4, "cannot write",
             str(tmp_path / "o"), reason, root=tmp_path)


def test_disk_full_in_the_middle_of_a_run_then_resume(tmp_path, capsys, monkeypatch):
    """The disk fills after a few writes: exit 4 naming the file; freed, the run resumes and completes."""
    real = outputs._write_all
    calls = {"n": 0}

    def fill(fh, chunks):
        calls["n"] += 1
        if calls["n"] > 6:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fh, chunks)

    monkeypatch.setattr(outputs, "_write_all", fill)
    out = tmp_path / "o"
    before = _snapshot(tmp_path)
    rc = main(["run", str(_scene_file(tmp_path)), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 4 and "Traceback" not in err and "the file system is full" in err and str(out) in err
    assert all(_snapshot(tmp_path).get(k) == v for k, v in before.items())
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]  # no temporary file left
    monkeypatch.setattr(outputs, "_write_all", real)
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


def _unshare_ok() -> bool:
    if not shutil.which("unshare"):
        return False
    try:
        return subprocess.run(["unshare", "-rm", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


@pytest.mark.skipif(not _unshare_ok(), reason="no unprivileged mount namespace (unshare -rm) here")
@pytest.mark.parametrize("how, code, reason", [("full", 4, "the file system is full"),
                                               ("read-only", 4, "the file system is read-only")])
def test_real_small_or_read_only_file_system(how, code, reason, tmp_path):
    """A real 200 kB tmpfs (a 16³ run's checkpoints do not fit), and the same mounted read-only."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    scene = _scene_file(tmp_path, BASE.replace("n = 16", "n = 24"))
    opts = "size=200k" + (",ro" if how == "read-only" else "")
    script = (f"mount -t tmpfs -o {opts} tmpfs {mnt} && exec {sys.executable} -m eulerian_vesicle "
              f"run {scene} --quiet --out {mnt}/run")
    proc = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr and reason in proc.stderr and str(mnt) in proc.stderr


# --- run directories and checkpoints on resume --------------------------------------------------------------
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """Return the directory of a completed run of BASE (fields written too, so that fields.pvd exists)."""
    d = tmp_path_factory.mktemp("finished")
    scene = _scene_file(d, _with(BASE, "output", "fields_every = 1"))
    assert main(["run", str(scene), "--out", str(d / "run"), "--quiet"]) == 0
    return d / "run"


def _copy(finished_run, tmp):
    d = tmp / "run"
    shutil.copytree(finished_run, d)
    return d


def _damage(name, how):
    def setup(d):
        p = d / name
        if how == "truncate":
            p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
        elif how == "garbage":
            p.write_bytes(os.urandom(2000))
        elif how == "directory":
            p.unlink()
            p.mkdir()
        elif how == "bad-toml":
            p.write_text(p.read_text() + "\n[grid\n")
        elif how == "binary":
            p.write_bytes(b"\x00\xff" * 100)
        return ["run", "--resume", d, "--t-end", "0.04", "--quiet"]
    return setup


def _checkpoint_with(header_change=None, drop_prefix=None):
    def setup(d):
        header, arrays = outputs.load_checkpoint(d / "checkpoint.npz")
        if header_change:
            header = header_change(dict(header))
        if drop_prefix:
            arrays = {k: v for k, v in arrays.items() if not k.startswith(drop_prefix)}
        outputs.save_checkpoint(d / "checkpoint.npz", header, arrays)
        return ["run", "--resume", d, "--t-end", "0.04", "--quiet"]
    return setup


def _edit_scene(section, line):
    def setup(d):
        p = d / "scene.toml"
        p.write_text(_with(p.read_text(), section, line))
        return ["run", "--resume", d, "--t-end", "0.04", "--quiet"]
    return setup


def _bare_header(d):
    p = d / "checkpoint.npz"
    np.savez(p, x=np.ones(3))
    return ["run", "--resume", d, "--quiet"]


RESUMES = [
    ("checkpoint-truncated", _damage("checkpoint.npz", "truncate"), 1,
     ["checkpoint.npz", "truncated or damaged"]),
    ("checkpoint-garbage", _damage("checkpoint.npz", "garbage"), 1, ["checkpoint.npz", "cannot be read"]),
    ("checkpoint-directory", _damage("checkpoint.npz", "directory"), 1, ["checkpoint.npz"]),
    ("checkpoint-no-header", _bare_header, 1, ["checkpoint.npz", "without a checkpoint header"]),
    ("checkpoint-other-format",
     _checkpoint_with(lambda h: {**h, "format": "eulerian-vesicle checkpoint 1"}), 1,
     ["not a checkpoint of this version", "checkpoint 1"]),
    ("checkpoint-header-incomplete",
     _checkpoint_with(lambda h: {k: v for k, v in h.items() if k != "grid"}), 1,
     ["lacks grid"]),
    ("checkpoint-no-fluid", _checkpoint_with(drop_prefix="fluid/"), 1, ["holds no fluid arrays"]),
    ("checkpoint-no-interface", _checkpoint_with(drop_prefix="interface/phi"), 1, ["incomplete or damaged"]),
    ("scene-toml-invalid", _damage("scene.toml", "bad-toml"), 1, ["scene.toml", "not valid TOML"]),
    ("scene-toml-binary", _damage("scene.toml", "binary"), 1, ["scene.toml"]),
    ("scene-toml-grid-changed", _edit_scene("grid", "n = 24"), 1, ["grid", "[16, 16, 16]"]),
    ("scene-toml-mobility-changed", _edit_scene("phasefield", "mobility = 0.5"), 1,
     ["'phasefield.mobility'", "0.5", "may change only"]),
    ("diagnostics-damaged", _damage("diagnostics.csv", "binary"), 1, ["diagnostics.csv"]),
    ("events-damaged", _damage("events.csv", "binary"), 1, ["events.csv"]),
    ("fields-pvd-damaged", _damage("fields.pvd", "garbage"), 1, ["fields.pvd", "damaged"]),
    ("set-physics-on-resume", lambda d: ["run", "--resume", d, "--set", "phasefield.mobility=0.5"], 1,
     ["'phasefield.mobility'", "--resume"]),
    ("backend-on-resume", lambda d: ["run", "--resume", d, "--backend", "levelset"], 1, ["--backend"]),
    ("scene-on-resume", lambda d: ["run", "ellipsoid_relaxation", "--resume", d], 1, ["SCENE"]),
    ("overwrite-on-resume", lambda d: ["run", "--resume", d, "--overwrite"], 1, ["--overwrite"]),
    ("t-end-before-t", lambda d: ["run", "--resume", d, "--t-end", "0.01"], 1, ["--t-end 0.01", "before"]),
    ("t-end-not-a-step", lambda d: ["run", "--resume", d, "--t-end", "0.055"], 0, []),
    ("resume-no-such-dir", lambda d: ["run", "--resume", d / "nope"], 1, ["no such directory"]),
    ("resume-no-checkpoint", lambda d: (d / "checkpoint.npz").unlink() or ["run", "--resume", d], 1,
     ["holds no checkpoint.npz"]),
    ("resume-a-file", lambda d: ["run", "--resume", d / "scene.toml"], 1, ["scene.toml", "cannot be read"]),
    ("new-run-into-a-run", lambda d: ["run", "ellipsoid_relaxation", "--out", d], 3,
     ["already holds a run", "--overwrite", "--resume"]),
]


@pytest.mark.parametrize("case, setup, code, culprits", RESUMES, ids=[c[0] for c in RESUMES])
def test_bad_run_directories_and_checkpoints(case, setup, code, culprits, finished_run, tmp_path, capsys):
    d = _copy(finished_run, tmp_path)
    argv = setup(d)
    if code == 0:  # t-end-not-a-step: a fixed-step run extended to a time off its step grid is fine
        assert main([str(a) for a in argv]) == 0
        return
    run_case(capsys, argv, code, *culprits, root=tmp_path)


def test_finished_run_resumed_without_t_end_says_so_and_changes_nothing(finished_run, tmp_path, capsys):
    d = _copy(finished_run, tmp_path)
    before = _snapshot(tmp_path)
    assert main(["run", "--resume", str(d)]) == 0
    err = capsys.readouterr().err
    assert "nothing to do" in err and "--t-end" in err
    assert _snapshot(tmp_path) == before


# --- memory -------------------------------------------------------------------------------------------------
def test_grid_too_large_for_memory(tmp_path, capsys):
    err = run_case(capsys, ["run", _scene_file(tmp_path), "--set", "grid.n=4096", "--out", tmp_path / "o"], 5,
                   "would need about", "TiB", "--ignore-memory-check", root=tmp_path)
    assert "fields of" in err


def test_memory_available_from_the_environment(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("EULERIAN_VESICLE_MEMORY_AVAILABLE", "1e6")
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o"], 5, "976.6 KiB is available",
             root=tmp_path)


def test_out_of_memory_during_start_up(tmp_path, capsys, monkeypatch):
    from eulerian_vesicle.run import simulation

    def oom(scene):
        raise MemoryError("Unable to allocate 3.2 TiB")

    monkeypatch.setattr(simulation, "assemble", oom)
    run_case(capsys, ["run", _scene_file(tmp_path), "--out", tmp_path / "o", "--ignore-memory-check"], 5,
             "out of memory", "3.2 TiB", root=tmp_path)


# --- start-up cost of bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["scenes"], ["info"], ["run", "nosuch"],
                                  ["run", "ellipsoid_relaxation", "--set", "grid.n=4"],
                                  ["run", "ellipsoid_relaxation", "--set", "phasefield.mobility=-1"]])
def test_quick_answers_import_no_numerics(argv):
    """--help, scenes, info and bad input answer without numba, pyFFTW, scikit-image, trimesh or matplotlib.

    Their imports are what costs seconds; measured in a fresh process.
    """
    code = ("import sys, contextlib, io\nfrom eulerian_vesicle.run.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
            f"    rc = main({argv!r})\n"
            "heavy = [m for m in ('numba', 'pyfftw', 'skimage', 'trimesh', 'matplotlib')"
            " if m in sys.modules]\n"
            "print(rc, heavy)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    rc, heavy = proc.stdout.split(" ", 1)
    assert heavy.strip() == "[]", proc.stdout + proc.stderr
    assert int(rc) == (0 if argv[0] in ("--help", "--version", "scenes", "info") else 1)
