"""Resume is bit-identical to the uninterrupted run, and a finished run can be extended.

"Bit-identical": every cell of ``diagnostics.csv`` but ``wall_time`` is the same text,
``events.csv`` is the same file, the same meshes exist, and every array of the final
``checkpoint.npz`` is equal (``array_equal``) but the loop's wall and observer times.
Configurations: with and without a fluid, fixed and adaptive Δt, both backends, an
outflow zone.  The default run has one of each kind; the matrix (more interruption
points, more configurations) is marked ``slow``.
"""

from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np
import pytest

from eulerian_vesicle.model import coupling
from eulerian_vesicle.run import Simulation
from eulerian_vesicle.run.cli import main
from eulerian_vesicle.run.scene import load_scene
from eulerian_vesicle.storage import load_checkpoint

FAST = ["numerics.planner=FFTW_ESTIMATE", "output.checkpoint_every=2", "output.mesh_every=1"]

#: name → (scene, overrides, the step to interrupt at, extension (t1, t2) or None)
CONFIGS = {
    # phase field, Navier–Stokes, fixed step
    "pf-ns-fixed": (
        "sphere_at_rest", ["grid.n=16", "time.t_end=0.2", "time.output_interval=0.02"], 7, (0.1, 0.2)
    ),
    # level set, Navier–Stokes, adaptive step (the backend's bending bound sets it)
    "ls-ns-adaptive": (
        "ellipsoid_relaxation",
        ["grid.n=16", 'backend.name="levelset"', 'fluid.model="navier-stokes"', "fluid.viscosity=1.0",
         "time.cfl=0.2", "time.t_end=0.06", "time.output_interval=0.01"],
        3,
        (0.03, 0.06),
    ),
    # phase field in the jet with the outflow zone, adaptive step
    "pf-jet-outflow": (
        "disc_in_jet_outflow",
        ["grid.n=24", "time.t_end=0.003", "time.output_interval=0.0006"],
        9,
        (0.0012, 0.003),
    ),
    # the rest: slow
    "pf-none-fixed": (
        "ellipsoid_relaxation", ["grid.n=16", "time.t_end=0.2", "time.output_interval=0.04"], 11, (0.08, 0.2)
    ),
    "fluid-only-adaptive": (
        "taylor_green", ["grid.n=24", "time.t_end=0.4", "time.output_interval=0.08"], 9, (0.16, 0.4)
    ),
    "ls-jet-outflow": (  # the staged ETDRK4 step of [time.levelset]: 5 steps to t_end, stopped at 3
        "disc_in_jet_outflow",
        ["grid.n=24", 'backend.name="levelset"', "time.t_end=0.002", "time.output_interval=0.0004"],
        3,
        (0.0008, 0.002),
    ),
    "ls-ns-fixed": (
        "sphere_at_rest",
        ["grid.n=16", 'backend.name="levelset"', "time.t_end=0.1", "time.output_interval=0.02"],
        6,
        (0.04, 0.1),
    ),
    "pf-prescribed-adaptive": (
        "two_spheres_merge", ["grid.n=24", "time.t_end=0.4", "time.output_interval=0.05"], 5, (0.2, 0.4)
    ),
    "pf-energy-stable": (
        "sphere_at_rest",
        ["grid.n=16", 'time.coupling="energy-stable"', "time.t_end=0.1", "time.output_interval=0.02"],
        5,
        (0.04, 0.1),
    ),
    # phase field with area and volume multipliers in a shear flow, adaptive step: the
    # multiplier-feedback bound sets Δt
    "pf-multipliers-shear-adaptive": (
        "sphere_at_rest",
        ["grid.n=16", "time.cfl=0.2", "time.t_end=1.0", "time.output_interval=0.25", 'flow.kind="shear"',
         "flow.rate=1.0"],
        5,
        (0.5, 1.0),
    ),
}
DEFAULT = ("pf-ns-fixed", "ls-ns-adaptive", "pf-jet-outflow")
SLOW = tuple(c for c in CONFIGS if c not in DEFAULT)

#: Configurations that are not bit-identical yet, and why (strict: the day they are, the
#: mark must go).  The phase field's ``from_arrays`` recomputes ``φ̂ = F[φ]`` instead of
#: storing the ``φ̂`` the step left (``phasefield/backend.py``; the fix: ``to_arrays``
#: adds ``"phi_hat": state.phi_hat``, ``from_arrays`` uses it when present), which differs
#: in the last bits where the step updates φ̂ in Fourier space and transports it (a
#: prescribed flow): relative 1e-15 on the next level's energies.
#:
#: The phase field's multiplier-feedback step bound (``max_stable_dt``) caches
#: ``‖P(S'∇φ)‖²`` in the backend object and refreshes it every
#: ``TENSION_REFRESH_CALLS`` calls (``_tension_cache``): neither checkpointed nor rolled
#: back with an interrupted step, so a resumed adaptive run refreshes it at other steps
#: and takes other Δt (0.088 instead of 0.017 after a resume at step 5).  The fix
#: (phasefield/backend.py): keep the cache in the level (a ``PhaseFieldState`` field,
#: written by ``to_arrays``), or refresh it as a function of the level (every
#: ``TENSION_REFRESH_CALLS`` steps of the state) rather than of the number of calls.
#: Configurations that did not resume bit-identically, with the reason (none left: the
#: phase field now checkpoints its stepped φ̂ and carries the step bounds' tension norm
#: in the level instead of a per-call cache on the backend).
NOT_YET: dict[str, str] = {}


def _scene(name, *extra):
    scene, overrides, _, _ = CONFIGS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scene(scene, overrides=[*overrides, *FAST, *extra])


def _rows(d: Path) -> list[dict]:
    with open(d / "diagnostics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def assert_same_run(a: Path, b: Path) -> None:
    """Every CSV cell (wall time aside), the events, the meshes and every checkpoint array are equal."""
    ra, rb = _rows(a), _rows(b)
    assert [r["step"] for r in ra] == [r["step"] for r in rb]
    for x, y in zip(ra, rb):
        diff = {k: (x[k], y[k]) for k in x if k != "wall_time" and x[k] != y[k]}
        assert not diff, f"step {x['step']}: {diff}"
    assert (a / "events.csv").read_text() == (b / "events.csv").read_text()
    meshes = [
        sorted(p.name for p in (d / "meshes").glob("*.ply")) if (d / "meshes").exists() else []
        for d in (a, b)
    ]
    assert meshes[0] == meshes[1]
    ha, xa = load_checkpoint(a / "checkpoint.npz")
    hb, xb = load_checkpoint(b / "checkpoint.npz")
    assert ha == hb
    assert sorted(xa) == sorted(xb)
    for k in xa:
        if k in ("loop/wall_time", "loop/observer_time", "loop/output_time"):
            continue
        assert xa[k].dtype == xb[k].dtype and np.array_equal(xa[k], xb[k], equal_nan=True), k


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    """Return the uninterrupted run of each configuration (computed once, on demand)."""
    cache = {}

    def get(name):
        if name not in cache:
            d = tmp_path_factory.mktemp(name) / "run"
            assert Simulation(_scene(name), d, quiet=True, overwrite=False).run().status == "completed"
            cache[name] = d
        return cache[name]

    return get


def _interrupted_then_resumed(name, step, d, monkeypatch):
    original = coupling.Coupling.step

    def interrupted(self, state, dt, t_new=None):
        if state.step == step:
            raise KeyboardInterrupt
        return original(self, state, dt, t_new)

    monkeypatch.setattr(coupling.Coupling, "step", interrupted)
    part = Simulation(_scene(name), d, quiet=True).run()
    assert part.status == "interrupted" and part.steps == step
    monkeypatch.setattr(coupling.Coupling, "step", original)
    resumed = Simulation.from_checkpoint(d, quiet=True).run()
    assert resumed.status == "completed"


def _case(names, slow=False, strict=True):
    out = []
    for n in names:
        marks = [pytest.mark.slow] if slow else []
        if n in NOT_YET:
            marks.append(pytest.mark.xfail(reason=NOT_YET[n], strict=strict))
        out.append(pytest.param(n, marks=marks, id=n))
    return out


@pytest.mark.parametrize("name", _case(DEFAULT) + _case(SLOW, slow=True))
def test_resume_is_bit_identical(name, references, tmp_path, monkeypatch):
    """Ctrl-C inside a step, then --resume: the same run to the last bit."""
    _interrupted_then_resumed(name, CONFIGS[name][2], tmp_path / "run", monkeypatch)
    assert_same_run(references(name), tmp_path / "run")


@pytest.mark.slow
# some points may escape the known faults
@pytest.mark.parametrize("name", _case(list(CONFIGS), strict=False))
@pytest.mark.parametrize("where", [1, 2, "last"])
def test_resume_is_bit_identical_from_any_step(name, where, references, tmp_path, monkeypatch):
    """The first steps (the multistep schemes' cold start) and the last one."""
    n = int(load_checkpoint(references(name) / "checkpoint.npz")[0]["step"])
    step = n - 1 if where == "last" else where
    _interrupted_then_resumed(name, step, tmp_path / "run", monkeypatch)
    assert_same_run(references(name), tmp_path / "run")


def _extend(name, tmp_path):
    scene, overrides, _, (t1, t2) = CONFIGS[name]
    sets = sum((["--set", o] for o in [*overrides, *FAST]), [])
    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["run", scene, "--quiet", "--out", str(full), *sets, "--t-end", repr(t2)]) == 0
    assert main(["run", scene, "--quiet", "--out", str(part), *sets, "--t-end", repr(t1)]) == 0
    assert main(["run", "--resume", str(part), "--quiet", "--t-end", repr(t2)]) == 0
    assert_same_run(full, part)


@pytest.mark.parametrize("name", _case(["pf-ns-fixed", "ls-ns-adaptive"]) + _case(
    [n for n in CONFIGS if n not in ("pf-ns-fixed", "ls-ns-adaptive")], slow=True))
def test_a_finished_run_extended_with_t_end_is_the_longer_run(name, tmp_path):
    """``run --resume DIR --t-end T2`` on a run finished at T1 (an output time) equals a run to T2."""
    _extend(name, tmp_path)


def test_only_the_end_time_and_the_output_cadence_change_on_resume(tmp_path, capsys):
    """A resume may change time.t_end, time.output_interval and [output], and nothing else.

    The new values are the run's from then on (scene.toml is rewritten), and every other
    key is refused (test_bad_input).
    """
    scene, overrides, _, _ = CONFIGS["pf-ns-fixed"]
    sets = sum((["--set", o] for o in [*overrides, *FAST]), [])
    d = tmp_path / "run"
    assert main(["run", scene, "--quiet", "--out", str(d), *sets, "--t-end", "0.1"]) == 0
    assert main(["run", "--resume", str(d), "--quiet", "--t-end", "0.2", "--set", "time.output_interval=0.05",
                 "--set", "output.mesh_every=2"]) == 0
    steps = [int(r["step"]) for r in _rows(d)]
    assert steps == [0, 2, 4, 6, 8, 10, 15, 20]
    meshed = [r["step"] for r in _rows(d) if r["mesh_area"]]
    assert meshed == ["0", "2", "4", "6", "8", "10", "15"]  # output indices 0-5, then 6 (t = 0.15): every 2nd
    text = (d / "scene.toml").read_text()
    assert "t_end = 0.2" in text and "output_interval = 0.05" in text and "mesh_every = 2" in text


def test_a_step_collapse_resumes_with_a_smaller_dt_min(tmp_path, capsys):
    """time.dt_min may change on resume: the remedy the step-collapse message names."""
    base = ["grid.n=16", 'numerics.planner="FFTW_ESTIMATE"', 'backend.name="levelset"',
            'fluid.model="navier-stokes"', "fluid.viscosity=1.0", "time.cfl=0.2", "time.t_end=0.02",
            "time.output_interval=0.01"]
    sim = Simulation(load_scene("ellipsoid_relaxation", overrides=base))
    bound = sim.assembly.coupling.step_bounds(sim.state, 0.2)["backend"]
    d = tmp_path / "run"
    sets = sum((["--set", o] for o in base), [])
    assert main(["run", "ellipsoid_relaxation", "--quiet", "--out", str(d), *sets,
                 "--set", f"time.dt_min={2 * bound}"]) == 2
    assert main(["run", "--resume", str(d), "--quiet", "--set", f"time.dt_min={0.5 * bound}"]) == 0
