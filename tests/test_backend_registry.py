"""The backend registry: each backend declares its table, and the core asks the declaration.

A toy third backend, defined here (a sharp indicator that never moves), is registered
from the test and run through a scene: its table is validated from its configuration
class with the standard messages, and a short :class:`Simulation` runs it into a run
directory.  The real backends' declarations are checked field by field, against
``docs/scenes.md`` too.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import subprocess
import sys
import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
import tomli_w

from eulerian_vesicle.errors import SceneError, SceneWarning
from eulerian_vesicle.model import config as cfg
from eulerian_vesicle.model.backend import (
    BACKENDS,
    InterfaceBackend,
    InterfaceMeasures,
    MembranePhysics,
    backend_spec,
    make_backend,
    register_backend,
)
from eulerian_vesicle.model.config import BackendContext, BackendSpec, param
from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.run.scene import load_scene, parse_scene, shipped_scenes

ROOT = Path(__file__).resolve().parents[1]

# --- the toy backend ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ToyConfig:
    """The ``[toy]`` table."""

    sharpness: float = param(1.0, low=0.0, low_inclusive=False, unit="1/length",
                             doc="how sharp the (never used) indicator is")


@dataclass(frozen=True, eq=False)
class ToyState:
    t: float
    field: np.ndarray  # the signed distance it started from (positive inside)


class ToyBackend:
    """A membrane that never moves: zero force, zero energy, measures read from its field."""

    name: ClassVar[str] = "toy"
    indicator_profile: ClassVar[str] = "identity"
    bending_scale: ClassVar[float] = 1.0
    exchange_coupling: ClassVar[bool] = False
    staged_coupling: ClassVar[bool] = False

    def __init__(self, grid: Grid, transform, physics: MembranePhysics, sharpness: float = 1.0) -> None:
        if not sharpness > 0:
            raise ValueError(f"sharpness must be > 0, got {sharpness!r}")
        self.grid = grid
        self.transform = transform
        self.physics = physics
        self.sharpness = sharpness

    def initialize(self, distance, t0=0.0, velocity=None) -> ToyState:
        return ToyState(float(t0), np.array(distance, dtype=float))

    def force(self, state):
        return np.zeros((3, *self.grid.shape))

    def advance(self, state, velocity, dt):
        return ToyState(state.t + dt, state.field)

    def absorb(self, state, retain):
        outside = float(state.field.min())
        return ToyState(state.t, outside + (state.field - outside) * retain)

    def energy(self, state):
        return {"bending": 0.0}

    def dissipation(self, state):
        return 0.0

    def upkeep_energy_change(self, state):
        return 0.0

    def indicator(self, state):
        return state.field

    def measures(self, state):
        # a smoothed delta of the distance, a cell wide: area = ∫δ(d)|∇d|, |∇d| = 1
        h = min(self.grid.spacing)
        d = state.field
        delta = np.where(np.abs(d) < h, (1 + np.cos(np.pi * d / h)) / (2 * h), 0.0)
        dv = self.grid.cell_volume
        return InterfaceMeasures(float(delta.sum() * dv), float((d > 0).sum() * dv))

    def max_stable_dt(self, state, velocity):
        return math.inf

    def resolution_hint(self, state):
        return None

    def resolved_width(self, state):
        return 2 * min(self.grid.spacing)  # a sharp distance: two cells resolve a feature

    def to_arrays(self, state):
        return {"t": np.array(state.t), "field": state.field}

    def from_arrays(self, arrays):
        return ToyState(float(arrays["t"]), np.array(arrays["field"], dtype=float))


#: Above this sharpness the toy warns (a rule of its own, reading nothing of the scene).
TOY_WARN = 5.0


def _toy_check(config: ToyConfig, ctx: BackendContext) -> list[str]:
    if config.sharpness > TOY_WARN:
        return [f"scene key '{ctx.key('sharpness')}' = {config.sharpness!r}: sharper than {TOY_WARN:g}"]
    return []


TOY_SPEC = BackendSpec(name="toy", config=ToyConfig, target=f"{__name__}:ToyBackend", check=_toy_check)


@pytest.fixture
def toy(monkeypatch):
    """Register the toy for one test (monkeypatch restores the registry after it)."""
    monkeypatch.setitem(BACKENDS, "toy", f"{__name__}:TOY_SPEC")
    return TOY_SPEC


def _toy_scene(table: str = "sharpness = 2.0", extra: str = "") -> str:
    return f"""
name = "toy_sphere"
[grid]
n = 16
[time]
t_end = 0.04
dt = 0.01
output_interval = 0.02
[fluid]
model = "navier-stokes"
viscosity = 1.0
[shape]
kind = "sphere"
radius = 1.5
[backend]
name = "toy"
[toy]
{table}
[output]
checkpoint_every = 1
[numerics]
planner = "FFTW_ESTIMATE"
{extra}
"""


def _parse(text: str):
    return parse_scene(tomllib.loads(text))


# --- a third backend, registered from the test ----------------------------------------------------


def test_a_toy_scene_loads_with_its_filled_in_table(toy):
    scene = _parse(_toy_scene())
    assert scene.backend.name == "toy"
    assert scene.backend.config == ToyConfig(sharpness=2.0)
    assert dict(scene.backend.params) == {"sharpness": 2.0}
    default = _parse(_toy_scene(table=""))
    assert default.backend.config == ToyConfig() and default.raw["toy"] == {"sharpness": 1.0}
    assert isinstance(make_backend("toy", Grid.cube(8), None, MembranePhysics(), scene.backend.config),
                      InterfaceBackend)


@pytest.mark.parametrize("table, fragments", [
    ("sharpness = -1", ["scene key 'toy.sharpness' = -1: must be > 0"]),
    ("sharpness = 0.0", ["scene key 'toy.sharpness' = 0.0: must be > 0"]),
    ('sharpness = "very"', ["scene key 'toy.sharpness' = 'very': must be a number"]),
    ("sharpness = true", ["scene key 'toy.sharpness' = True: must be a number"]),
    ("sharpness = inf", ["scene key 'toy.sharpness' = inf: must be finite"]),
    ("sharpnes = 1.0", ["unknown scene key 'toy.sharpnes' (did you mean 'toy.sharpness'?) in [toy]; "
                        "allowed here: sharpness"]),
])
def test_a_toy_table_is_checked_with_the_standard_messages(toy, table, fragments):
    with pytest.raises(SceneError) as info:
        _parse(_toy_scene(table=table))
    for fragment in fragments:
        assert fragment in str(info.value)


def test_a_toy_rule_warns_and_a_table_of_a_backend_not_run_is_checked(toy):
    with pytest.warns(SceneWarning, match="'toy.sharpness' = 9.0: sharper than 5"):
        _parse(_toy_scene(table="sharpness = 9.0"))
    other = _toy_scene(table="sharpness = -1").replace('name = "toy"', 'name = "phasefield"')
    with pytest.raises(SceneError, match="'toy.sharpness' = -1: must be > 0"):
        _parse(other)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SceneWarning)  # the warnings of a table not run are not raised
        scene = _parse(_toy_scene(table="sharpness = 9.0").replace('name = "toy"', 'name = "phasefield"'))
    assert scene.backend.name == "phasefield" and scene.raw["toy"] == {"sharpness": 9.0}


def test_the_membrane_rules_are_the_chosen_backends():
    """Check that a volume target follows the chosen backend's functional only.

    Another backend's table does not impose its convention (the phase field's ``V = ∫φ`` is
    negative, the level set's enclosed volume positive).
    """
    doc = {"grid": {"n": 16}, "time": {"t_end": 0.1, "dt": 0.01}, "fluid": {"model": "none"},
           "shape": {"kind": "sphere", "radius": 1.5}, "backend": {"name": "levelset"},
           "membrane": {"volume": {"constraint": "multipliers", "target": 14.0}},
           "phasefield": {"mobility": 0.01}, "levelset": {}}
    assert parse_scene(doc).membrane.volume.target == 14.0
    doc["backend"]["name"] = "phasefield"
    with pytest.raises(SceneError, match=r"'membrane.volume.target' = 14.0: must be in \(-\|Omega\|, 0\)"):
        parse_scene(doc)


def test_an_unregistered_backend_is_refused_by_name():
    with pytest.raises(SceneError, match="unknown scene key 'toy' in the top level"):
        _parse(_toy_scene())
    with pytest.raises(SceneError, match="'backend.name' = 'toy': must be one of phasefield, levelset, none"):
        _parse(_toy_scene().replace("[toy]\nsharpness = 2.0", ""))


def test_the_run_machinery_asks_the_toys_declaration(toy):
    from eulerian_vesicle.run import compilation, memory
    from eulerian_vesicle.run.cli import _parser

    scene = _parse(_toy_scene())
    # its surface is measured: the ruler and the thinnest-feature figure
    assert compilation.modules_of(scene) == ["fluid", "geometry", "thickness"]
    parts = memory.components(scene)
    assert not any(k.startswith(("backend.", "coupled.")) for k in parts) and not memory.reinitializes(scene)
    assert _parser().parse_args(["run", "x", "--backend", "toy"]).backend == "toy"


def test_a_toy_simulation_runs_and_resumes(toy, tmp_path):
    from eulerian_vesicle.run import Simulation
    from eulerian_vesicle.run.simulation import read_scene_file

    path = tmp_path / "toy.toml"
    path.write_text(_toy_scene())
    scene = load_scene(path)
    result = Simulation(scene, tmp_path / "run", quiet=True).run()
    assert result.status == "completed" and result.steps == 4
    with open(tmp_path / "run" / "diagnostics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 and float(rows[-1]["t"]) == pytest.approx(0.04)
    assert float(rows[-1]["interface_energy"]) == 0.0
    assert float(rows[0]["mesh_area"]) == pytest.approx(4 * math.pi * 1.5**2, rel=2e-2)
    # the resolved scene holds the filled-in table and reads back as the same scene
    resolved = read_scene_file(tmp_path / "run" / "scene.toml")
    assert resolved == scene and resolved.raw["toy"] == {"sharpness": 2.0}
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["status"] == "completed"
    extended = load_scene(path, overrides=["time.t_end=0.06"])
    longer = Simulation.from_checkpoint(tmp_path / "run", scene=extended, quiet=True).run()
    assert longer.status == "completed" and longer.steps == 6


def test_register_backend_checks_its_arguments(monkeypatch):
    monkeypatch.setattr("eulerian_vesicle.model.backend.BACKENDS", dict(BACKENDS))
    from eulerian_vesicle.model import backend as registry

    register_backend("toy", f"{__name__}:TOY_SPEC")
    assert registry.BACKENDS["toy"] == f"{__name__}:TOY_SPEC"
    assert registry.backend_spec("toy") is TOY_SPEC
    for name, target in (("none", "a:B"), ("2d", "a:B"), ("toy", "no_colon")):
        with pytest.raises(ValueError):
            register_backend(name, target)
    registry.BACKENDS["alias"] = f"{__name__}:TOY_SPEC"
    with pytest.raises(TypeError, match="declares the backend 'toy'"):
        registry.backend_spec("alias")
    registry.BACKENDS["broken"] = f"{__name__}:ToyConfig"
    with pytest.raises(TypeError, match="not a BackendSpec"):
        registry.backend_spec("broken")


def test_a_declaration_is_checked_when_it_is_made():
    @dataclass(frozen=True)
    class NoDoc:
        x: float = 1.0

    @dataclass(frozen=True)
    class OutOfRange:
        x: float = param(-1.0, low=0.0, doc="a number")

    @dataclass
    class Mutable:
        x: float = param(1.0, doc="a number")

    for bad in (NoDoc, OutOfRange, Mutable):
        with pytest.raises(TypeError):
            BackendSpec(name="bad", config=bad, target="a:B")
    with pytest.raises(ValueError):
        param(1.0, doc="")


# --- the real backends' declarations --------------------------------------------------------------


def _specs():
    return [backend_spec(name) for name in BACKENDS]


@pytest.mark.parametrize("name", list(BACKENDS))
def test_every_field_is_declared_with_a_doc_and_a_default_of_its_type(name):
    spec = backend_spec(name)
    assert spec.name == name
    cfg.check_declaration(spec.config)
    kinds = {"boolean": bool, "integer": int, "number": float, "string": str}
    for f, row in zip(dataclasses.fields(spec.config), cfg.describe(spec.config)):
        meta = f.metadata[cfg.PARAM_KEY]
        assert meta.doc and "\n" not in meta.doc, f.name
        kind = kinds[row[1]]
        assert f.default is None and kind in (int, float) or type(f.default) is kind, f.name
    cfg.validate_table(spec.config, {}, name)  # every default passes the table's own checks


def test_docs_list_every_field_of_every_backend():
    text = (ROOT / "docs" / "scenes.md").read_text(encoding="utf-8")
    assert cfg.docs_block() in text, "run `python -m eulerian_vesicle.model.config` to regenerate the tables"
    for spec in _specs():
        for f in dataclasses.fields(spec.config):
            assert f"`{spec.name}.{f.name}`" in text


def test_update_docs_rewrites_a_stale_block(tmp_path):
    path = tmp_path / "scenes.md"
    path.write_text(f"intro\n{cfg.DOCS_BEGIN}\nstale\n{cfg.DOCS_END}\noutro\n")
    assert cfg.update_docs(path) is True
    assert path.read_text() == f"intro\n{cfg.docs_block()}\noutro\n"
    assert cfg.update_docs(path) is False
    path.write_text("no block")
    with pytest.raises(ValueError):
        cfg.update_docs(path)


@pytest.mark.parametrize("scene_name", sorted(shipped_scenes()))
def test_resolved_scenes_read_back_equal(scene_name):
    """The resolved TOML a run writes (the backend's table filled in) parses to an equal scene."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        scene = load_scene(scene_name)
        again = parse_scene(tomllib.loads(tomli_w.dumps(dict(scene.raw))), origin=scene_name)
    assert again == scene
    if scene.backend.name != "none":
        given = {k for k, v in scene.backend.params.items() if v is not None}
        assert set(again.raw[scene.backend.name]) == given


def test_validating_a_scene_imports_no_backend_numerics():
    """A scene's tables are checked from the light declarations: no backend module, no numba."""
    code = ("import sys, warnings\nwarnings.simplefilter('ignore')\n"
            "from eulerian_vesicle.run.scene import load_scene\n"
            "for b in ('phasefield', 'levelset'):\n    load_scene('disc_in_jet', backend=b)\n"
            "print([m for m in ('numba', 'pyfftw', 'skimage', 'trimesh', 'phasefield.backend', "
            "'phasefield.functional', 'levelset.backend', 'levelset.geometry') if m in sys.modules])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.stdout.strip() == "[]", proc.stdout + proc.stderr
