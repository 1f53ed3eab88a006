"""The public run API: step, advance_to, checkpoints, observers, and Ctrl-C at every stage."""

import csv
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from eulerian_vesicle.analysis import TopologyState, TopologyTracker
from eulerian_vesicle.model.ledger import EnergyLedger
from eulerian_vesicle.run import Simulation, default_observers
from eulerian_vesicle.run.checkpoint import RunCounters, read_checkpoint
from eulerian_vesicle.run.cli import main
from eulerian_vesicle.run.columns import DIAGNOSTIC_COLUMNS
from eulerian_vesicle.run.observers import Observer
from eulerian_vesicle.run.scene import load_scene
from eulerian_vesicle.storage import CheckpointError, load_checkpoint, save_checkpoint

#: A coupled scene (Navier–Stokes, phase field) on 16³: 20 steps, an output every 2
#: (11 outputs), a checkpoint every 3 outputs, fields every 2, meshes at every output.
OVERRIDES = ["grid.n=16", 'numerics.planner="FFTW_ESTIMATE"', "time.t_end=0.2", "time.output_interval=0.02",
             "output.checkpoint_every=3", "output.fields_every=2", "output.mesh_every=1"]


def _scene(*extra):
    return load_scene("sphere_at_rest", overrides=[*OVERRIDES, *extra])


def _rows(d):
    with open(d / "diagnostics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _numeric(rows):
    return np.array([[float(r[c]) if r[c] != "" else math.nan for c in DIAGNOSTIC_COLUMNS if c != "wall_time"]
                     for r in rows])


def _pvd(d):
    root = ET.parse(d / "fields.pvd").getroot()
    return [(float(ds.get("timestep")), ds.get("file")) for ds in root.iter("DataSet")]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Run the scene uninterrupted."""
    d = tmp_path_factory.mktemp("reference") / "run"
    result = Simulation(_scene(), d, quiet=True).run()
    assert result.status == "completed" and result.steps == 20
    return d


def _raise_on_call(monkeypatch, owner, name, n):
    """Make the ``n``-th call of ``owner.name`` raise KeyboardInterrupt (once)."""
    original = getattr(owner, name)
    calls = {"n": 0}

    def wrapper(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == n:
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapper)
    return calls


def _stage(name):
    """``(owner, attribute, n)``: where Ctrl-C strikes, at its ``n``-th call."""
    from eulerian_vesicle import analysis as geometry
    from eulerian_vesicle import storage as outputs
    from eulerian_vesicle.model import coupling
    from eulerian_vesicle.run import checkpoint, guards, vtk

    return {
        "coupling step": (coupling.Coupling, "step", 10),
        "guards": (guards.Guards, "check", 10),
        "ledger": (EnergyLedger, "add", 10),
        "surface measurement": (geometry, "measure_surface", 5),  # the output at step 8
        "topology": (TopologyTracker, "record", 5),
        "ply export": (geometry, "export_ply", 5),
        "fields": (vtk, "write_vti", 3),
        "diagnostics row": (outputs.CsvLog, "append", 5),
        "checkpoint": (checkpoint, "save_checkpoint", 2),  # the one before the step from step 6
        "commit": (EnergyLedger, "to_arrays", 10),
    }[name]


STAGES = ["coupling step", "guards", "ledger", "surface measurement", "topology", "ply export", "fields",
          "diagnostics row", "checkpoint", "commit"]


@pytest.mark.parametrize("stage", STAGES)
def test_ctrl_c_at_any_stage_resumes_to_the_same_run(stage, reference, tmp_path, monkeypatch):
    """Ctrl-C anywhere in a step leaves a checkpoint whose bookkeeping is complete.

    The checkpoint's ledger has booked exactly the levels before its state (a Ctrl-C
    while a surface was measured once left a flag saying otherwise, and the resumed
    run booked that level twice and died in the ledger); the resumed run reproduces
    the uninterrupted one: diagnostics, events, meshes and fields.
    """
    owner, attr, n = _stage(stage)
    calls = _raise_on_call(monkeypatch, owner, attr, n)
    part = tmp_path / "part"
    result = Simulation(_scene(), part, quiet=True).run()
    assert calls["n"] >= n and result.status == "interrupted"
    header, parts = read_checkpoint(part / "checkpoint.npz")
    assert header["step"] == result.steps and 0 < result.steps < 20
    ledger = EnergyLedger.from_arrays(parts["ledger"])
    assert ledger.last_step == header["step"] - 1 and ledger.steps == header["step"] - 1
    assert int(_rows(part)[-1]["step"]) < header["step"]
    monkeypatch.undo()
    resumed = Simulation.from_checkpoint(part, quiet=True).run()
    assert resumed.status == "completed" and resumed.steps == 20
    a, b = _numeric(_rows(reference)), _numeric(_rows(part))
    assert a.shape == b.shape
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12, equal_nan=True)
    assert (part / "events.csv").read_text() == (reference / "events.csv").read_text()
    meshes = [sorted(p.name for p in (d / "meshes").iterdir()) for d in (part, reference)]
    assert meshes[0] == meshes[1]
    assert _pvd(part) == _pvd(reference)
    expected = json.loads((reference / "summary.json").read_text())["max_abs_ledger_residual"]
    assert resumed.summary["max_abs_ledger_residual"] == pytest.approx(expected, rel=1e-9)


def test_an_interrupted_step_rolls_back(reference, tmp_path, monkeypatch):
    """Check that an exception inside ``step()`` rolls the simulation back.

    It stays at the level it started from, its ledger, tracker and files as they were;
    stepping on gives the same run.
    """
    sim = Simulation(_scene(), tmp_path / "run", quiet=True)
    from eulerian_vesicle import analysis as geometry

    _raise_on_call(monkeypatch, geometry, "measure_surface", 4)  # the output at step 6
    with pytest.raises(KeyboardInterrupt):
        sim.advance_to(0.2)
    assert sim.state.step == 6 and sim.ledger.last_step == 5
    assert [int(r["step"]) for r in _rows(tmp_path / "run")] == [0, 2, 4]
    assert [s for _, s, _ in sim.tracker.history] == [0, 2, 4]
    monkeypatch.undo()
    assert sim.run().status == "completed"
    np.testing.assert_allclose(_numeric(_rows(tmp_path / "run")), _numeric(_rows(reference)), rtol=1e-9,
                               atol=1e-12, equal_nan=True)


def test_step_and_advance_to(reference, tmp_path, monkeypatch):
    """Check ``step()`` and ``advance_to`` against the run.

    ``step()`` returns the record of the level it leaves; ``advance_to`` stops at the
    level asked for; a simulation without a run directory writes nothing and books the
    same numbers as the run.
    """
    monkeypatch.chdir(tmp_path)
    sim = Simulation(_scene())
    assert sim.state.step == 0 and sim.state.t == 0.0 and sim.ledger.last_step is None
    rec = sim.step()
    assert rec.step == 0 and sim.state.step == 1 and sim.ledger.last_step == 0
    state = sim.advance_to(0.1)
    assert state is sim.state and state.step == 10 and state.t == pytest.approx(0.1, rel=1e-12)
    rec = sim.step()
    row = next(r for r in _rows(reference) if int(r["step"]) == 10)
    assert rec.step == 10 and rec.interface_energy_total == float(row["interface_energy"])
    assert rec.kinetic_energy == float(row["kinetic_energy"])
    assert sim.ledger.steps == 10 and sim.ledger.last_step == 10
    assert list(tmp_path.iterdir()) == []
    sim.advance_to(0.2)
    assert sim.state.step == 20
    with pytest.raises(RuntimeError, match="time.t_end"):
        sim.step()
    with pytest.raises(ValueError, match="past time.t_end"):
        sim.advance_to(0.3)
    with pytest.raises(ValueError, match="needs a path"):
        sim.checkpoint()


def test_advance_to_lands_on_t_with_an_adaptive_step(tmp_path):
    """An adaptive step lands on the time asked for and on every output after it."""
    scene = load_scene("ellipsoid_relaxation", overrides=[
        "grid.n=16", 'numerics.planner="FFTW_ESTIMATE"', 'backend.name="levelset"',
        'fluid.model="navier-stokes"',
        "fluid.viscosity=1.0", "time.cfl=0.2", "time.t_end=0.02", "time.output_interval=0.01"])
    sim = Simulation(scene, tmp_path / "run", quiet=True)
    assert sim.advance_to(0.0137).t == pytest.approx(0.0137, rel=1e-12)
    assert sim.run().status == "completed"
    assert [float(r["t"]) for r in _rows(tmp_path / "run")] == pytest.approx([0.0, 0.01, 0.02], rel=1e-12)


def test_checkpoint_and_from_checkpoint_continue_exactly(tmp_path):
    """A checkpoint written mid-run, read into a new simulation, continues the run."""
    a = Simulation(_scene())
    a.advance_to(0.06)
    path = a.checkpoint(tmp_path / "mid.npz")
    header, parts = read_checkpoint(path)
    assert header["step"] == 6 and header["grid"] == [16, 16, 16] and "[grid]" in header["scene"]
    assert EnergyLedger.from_arrays(parts["ledger"]).last_step == 5
    counters = RunCounters.from_arrays(parts["loop"])
    assert counters.outputs == 3 and counters.energy_scale > 0
    b = Simulation.from_checkpoint(path, run_dir=None)
    assert b.run_dir is None and b.state.step == 6 and b.state.t == a.state.t
    assert len(b.state.fluid.history) == len(a.state.fluid.history) > 0
    a.advance_to(0.12)
    b.advance_to(0.12)
    assert np.abs(b.state.interface.phi - a.state.interface.phi).max() <= 1e-12
    scale = np.abs(a.state.fluid.u_hat).max()
    assert np.abs(b.state.fluid.u_hat - a.state.fluid.u_hat).max() <= 1e-12 * scale
    assert b.ledger.max_abs_residual == pytest.approx(a.ledger.max_abs_residual, rel=1e-9)
    last_a, last_b = a.ledger.last, b.ledger.last
    assert last_b.interface_energy_total == pytest.approx(last_a.interface_energy_total, rel=1e-12)


class _Recorder(Observer):
    name = "recorder"

    def __init__(self, every):
        super().__init__(every)
        self.seen, self.opened, self.closed, self.steps = [], 0, 0, 0

    def open(self, ctx):
        self.opened += 1

    def observe(self, out):
        self.seen.append((out.index, out.state.step, out.record.step))
        return {"mesh_area": 123.0}

    def stepped(self, state, dt):
        self.steps += 1

    def close(self):
        self.closed += 1


def test_observers_have_their_own_cadence_and_switch_off(tmp_path):
    """Observers switched off write nothing; one with ``every = 3`` sees outputs 0, 3, 6, 9."""
    scene = _scene("output.fields_every=0")
    rec = _Recorder(3)
    observers = [*default_observers(scene, quiet=True, off=("surface", "ply")), rec]
    result = Simulation(scene, tmp_path / "run", observers=observers).run()
    assert result.status == "completed"
    d = tmp_path / "run"
    assert not (d / "meshes").exists() and not (d / "fields.pvd").exists()
    assert (d / "events.csv").exists()  # the topology observer is on
    rows = _rows(d)
    assert all(r["mesh_bending_energy"] == "" for r in rows)
    assert [r["mesh_area"] for r in rows] == ["123.0" if i % 3 == 0 else "" for i in range(11)]
    assert rec.seen == [(i, 2 * i, 2 * i) for i in (0, 3, 6, 9)]
    assert rec.opened == 1 and rec.closed == 1 and rec.steps == 20
    with pytest.raises(ValueError, match="no observer named"):
        default_observers(scene, off=("plyy",))
    with pytest.raises(ValueError, match="run_dir"):
        Simulation(scene, observers=[rec])


def test_ledger_state_round_trip():
    """The ledger's public state continues the ledger exactly."""
    from eulerian_vesicle.model.coupling import LevelRecord

    def rec(n):
        return LevelRecord(step=n, t=0.1 * n, kinetic_energy=1.0 / (n + 1), viscous_dissipation=0.3,
                           force_power=0.01 * n,
                           interface_energy={"bending": 2.0 - 0.1 * n, "area_penalty": 0.05},
                           interface_dissipation=0.2, upkeep_energy_change=0.0, area=4.0, volume=math.nan)

    a = EnergyLedger(True, False)
    assert EnergyLedger.from_arrays(a.to_arrays()).last is None
    for n in range(3):
        a.add(rec(n))
    b = EnergyLedger.from_arrays(a.to_arrays())
    assert (b.fluid_is_dynamic, b.flow_is_external, b.steps, b.last_step) == (True, False, 2, 2)
    assert list(b.last.interface_energy) == ["bending", "area_penalty"] and math.isnan(b.last.volume)
    assert b.add(rec(3)) == a.add(rec(3)) and b.max_abs_residual == a.max_abs_residual


def test_topology_tracker_state_round_trip():
    """The tracker's public state holds its history; the events follow from it."""
    a = TopologyTracker()
    for t, s, st in [(0.0, 0, TopologyState(2, 0, 1)), (0.1, 5, TopologyState(4, 0, 2)),
                     (0.2, 10, TopologyState(4, 0, 2))]:
        a.record(t, s, st)
    b = TopologyTracker.from_arrays(a.to_arrays())
    assert b.history == a.history and b.events == a.events and len(b.events) == 1
    assert TopologyTracker.from_arrays(TopologyTracker().to_arrays()).history == ()


def test_other_checkpoints_are_refused(tmp_path, capsys):
    """A checkpoint of the former format, or of another grid, is bad input (exit 1)."""
    d = tmp_path / "old"
    d.mkdir()
    save_checkpoint(d / "checkpoint.npz", {"step": 3, "record_of_current_level_added": False}, {})
    with pytest.raises(CheckpointError, match="not a checkpoint of this version"):
        Simulation.from_checkpoint(d)
    assert main(["run", "--resume", str(d)]) == 1
    assert "not a checkpoint of this version" in capsys.readouterr().err
    sim = Simulation(_scene("time.t_end=0.02"), tmp_path / "run", quiet=True)
    sim.run()
    with pytest.raises(CheckpointError, match="grid"):
        other = load_scene("sphere_at_rest", overrides=["grid.n=24"])
        Simulation.from_checkpoint(tmp_path / "run", scene=other)
    header, arrays = load_checkpoint(tmp_path / "run" / "checkpoint.npz")
    # numbers only (names are encoded), and no NaN stands for "none" (an unbounded step
    # bound is a legitimate +inf)
    assert all(not np.any(np.isnan(a)) for k, a in arrays.items() if not k.startswith("interface/"))


def test_every_field_of_a_level_is_checkpointed(tmp_path):
    """Check that the level's codec keeps every scalar field of ``SimState``.

    Whatever the coupling keeps there (``None`` included), and the fluid's and the
    interface's arrays.
    """
    from dataclasses import fields, replace

    from eulerian_vesicle.model.coupling import SimState
    from eulerian_vesicle.run.checkpoint import FluidStateCodec, SimStateCodec

    sim = Simulation(_scene())
    sim.advance_to(0.04)
    a = sim.assembly
    codec = SimStateCodec(FluidStateCodec(a.fluid, a.transform), a.backend)
    scalars = [f.name for f in fields(SimState) if f.name not in ("step", "t", "fluid", "interface")]
    for values in ([0.25 + j for j in range(len(scalars))], [None] * len(scalars)):
        state = replace(sim.state, **dict(zip(scalars, values)))
        back = codec.from_arrays(codec.to_arrays(state))
        assert [getattr(back, n) for n in scalars] == [getattr(state, n) for n in scalars]
        assert (back.step, back.t) == (state.step, state.t) == (4, sim.state.t)
        assert np.array_equal(back.interface.phi, state.interface.phi)
        assert [h for _, h in back.fluid.history] == [h for _, h in state.fluid.history]
        np.testing.assert_allclose(back.fluid.u, state.fluid.u, rtol=0, atol=1e-13)


def test_ruler_warnings_are_shown_once_and_summed_up(recwarn):
    """An under-resolved surface warns at its first output; later ones are counted, summed up at the end."""
    import warnings

    from eulerian_vesicle.run.observers import SurfaceObserver

    obs = SurfaceObserver(1)

    def message(n, t):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.warn(f"measure_surface: the surface is under-resolved on {n} faces (h = 0.1)",
                          RuntimeWarning)
        obs._digest(caught[0], t)

    warnings.simplefilter("always")
    for i, t in enumerate((0.1, 0.2, 0.3)):
        message(4 + i, t)
    shown = [str(w.message) for w in recwarn]
    assert shown == ["measure_surface: the surface is under-resolved on 4 faces (h = 0.1)"]
    obs.close()
    last = str(recwarn[-1].message)
    assert "again at 2 later outputs (t = 0.2 to 0.3)" in last
