"""Scenes: every shipped scene validates.

Every validation rule fires with a message that names the key, the value and what is
allowed (the semantic rules: tests/test_scene_validation.py).
"""

import math

import numpy as np
import pytest

from eulerian_vesicle.run.scene import (
    SceneError,
    SceneWarning,
    apply_overrides,
    load_scene,
    parse_scene,
    resolve_scene_path,
    shipped_scenes,
)

REQUIRED_SCENES = {"disc_in_jet", "sphere_at_rest", "ellipsoid_relaxation", "torus_relaxation",
                   "two_spheres_merge", "taylor_green"}


def base(**changes):
    """Return a small valid scene with ``changes`` (``a__b`` is ``[a] b``; None deletes)."""
    doc = {
        "grid": {"n": 16},
        "time": {"t_end": 0.1, "dt": 0.01},
        "fluid": {"model": "none"},
        "shape": {"kind": "sphere", "radius": 1.5},
        "backend": {"name": "phasefield"},
    }
    for path, value in changes.items():
        node = doc
        keys = path.split("__")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        if value is None:
            node.pop(keys[-1], None)
        else:
            node[keys[-1]] = value
    return doc


def test_shipped_scenes_load_and_validate():
    """Every shipped scene loads unchanged, with each available backend."""
    names = set(shipped_scenes())
    assert REQUIRED_SCENES <= names
    import importlib.util

    backends = ["phasefield"] + (["levelset"] if importlib.util.find_spec("levelset.backend") else [])
    for name in names:
        for backend in backends if name != "taylor_green" else ("none",):
            scene = load_scene(name, backend=backend)
            assert scene.backend.name == backend
            assert scene.time.t_end > 0


def test_paper_scene_numbers():
    """The paper's scene holds the paper's numbers."""
    s = load_scene("disc_in_jet")
    assert s.grid.shape == (64, 64, 64)
    h = 2 * math.pi / 64
    assert s.backend.params["interface_width_cells"] * h == pytest.approx(0.2454, abs=5e-5)
    assert s.flow.kind == "jet" and s.flow.params["amplitude"] == pytest.approx(50 * math.pi)
    assert s.flow.params["sharpness"] == pytest.approx(48 / math.pi**2)
    assert s.membrane.area.mode == s.membrane.volume.mode == "penalty"
    assert s.membrane.area.target is None and s.membrane.volume.target is None  # initial values: the paper's
    assert s.time.t_end == 0.0257


def test_the_default_scene_and_names():
    """The CLI's default scene is shipped; unknown names and files are named."""
    from eulerian_vesicle.run.cli import DEFAULT_SCENE

    assert DEFAULT_SCENE in shipped_scenes()
    with pytest.raises(SceneError, match="neither a file nor a shipped scene; shipped: .*disc_in_jet"):
        resolve_scene_path("no_such_scene")
    with pytest.raises(SceneError, match="does not exist"):
        resolve_scene_path("missing.toml")


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"grid__n": 4}, r"'grid.n' = \[4, 4, 4\]: must be >= 8 per axis"),
        ({"grid__n": [16, 16]}, r"'grid.n' = \[16, 16\]: must be an integer or a list of 3 integers"),
        ({"grid__length": -1.0}, r"'grid.length' = .*must be > 0"),
        ({"time__dt": 0.0}, r"'time.dt' = 0.0: must be > 0 and finite"),
        ({"time__dt": -1e-3}, r"'time.dt' = -0.001: must be > 0"),
        ({"time__dt": None}, r"needs 'dt' \(a fixed step\) or 'cfl'"),
        ({"time__t_end": None}, r"'time.t_end' is missing"),
        ({"time__dt": 1.0}, r"'time.dt' = 1.0: must be <= time.t_end"),
        ({"time__cfl": 3.0}, r"'time.cfl' = 3.0: must be in \(0, 0.2303\]: the fluid's etd3 scheme"),
        ({"time__output_interval": 5.0}, r"'time.output_interval' = 5.0: must be <= time.t_end"),
        ({"fluid__model": "lbm"},
         r"'fluid.model' = 'lbm': must be one of navier-stokes, stokes, prescribed, none"),
        ({"fluid__viscosity": -0.1}, r"'fluid.viscosity' = -0.1: must be >= 0"),
        ({"flow__kind": "vortex-ring"},
         r"'flow.kind' = 'vortex-ring': must be one of zero, jet, shear, extension, taylor-green"),
        ({"flow__kind": "jet"}, r"fluid.model = \"none\" carries no velocity"),
        ({"backend__name": "vof"}, r"'backend.name' = 'vof': must be one of phasefield, levelset, none"),
        ({"backend": None}, r"'\[backend\]' is missing"),
        ({"shape__kind": "cube"},
         r"'shape.kind' = 'cube': must be one of sphere, spheroid, torus, disc, two-spheres, file"),
        ({"shape__radius": None}, r"'shape.radius' is missing"),
        ({"shape__radius": 3.5}, r"a sphere of extent 7 along axis x does not fit in the box"),
        ({"shape__colour": "red"},
         r"unknown scene key 'shape.colour' in \[shape\]; allowed here: center, kind, radius"),
        ({"shape__kind": "torus", "shape__radius": None, "shape__major": 1.0, "shape__minor": 1.2},
         r"'shape.minor' = 1.2: must be < shape.major"),
        ({"shape__kind": "two-spheres", "shape__separation": 2.0, "shape__radius": 1.2},
         r"'shape.separation' = 2.0: must exceed 2 x radius"),
        ({"shape__kind": "disc", "shape__radius": None, "shape__area": 10.0, "shape__volume": 10.0},
         r"reduced volume .* > 1: no surface"),
        ({"membrane__area__constraint": "soft"},
         r"'membrane.area.constraint' = 'soft': must be one of multipliers, penalty, off"),
        ({"membrane__area__constraint": "penalty"},
         r"'membrane.area.stiffness' is missing: a penalty constraint needs"),
        ({"membrane__volume__stiffness": 10.0},
         r"'membrane.volume.stiffness' is only used with constraint = \"penalty\""),
        ({"phasefield__interface_width_cells": 0.5},
         r"the interface is 0.5 grid spacings wide; it must be at least 1"),
        ({"phasefield__epsilon": 0.2},
         r"unknown scene key 'phasefield.epsilon' in \[phasefield\]; allowed here: .*interface_width"),
        ({"numerics__fft": "cufft"}, r"'numerics.fft' = 'cufft': must be one of pyfftw, scipy"),
        ({"numerics__threads": 0}, r"'numerics.threads' = 0: must be >= 1"),
        ({"output__checkpoint_every": 0}, r"'output.checkpoint_every' = 0: must be >= 1"),
        ({"surprise": 1}, r"unknown scene key 'surprise' in the top level"),
        ({"time__dt": "fast"}, r"'time.dt' = 'fast': must be a float"),
    ],
)
def test_every_validation_error(changes, message):
    """Each rule's message names the key, the value and what is allowed."""
    with pytest.raises(SceneError, match=message):
        parse_scene(base(**changes))


def test_constraints_with_no_membrane_are_rejected():
    """Constraints need a membrane."""
    doc = base(backend__name="none", membrane__area__constraint="multipliers")
    with pytest.raises(SceneError, match="holds constraints but backend.name = \"none\""):
        parse_scene(doc)


def test_warnings_for_usable_but_doubtful_values():
    """Usable but doubtful values load with a SceneWarning."""
    with pytest.warns(SceneWarning, match="only 1.5 grid spacings wide"):
        s = parse_scene(base(phasefield__interface_width_cells=1.5))
    assert any("under-resolved" in w for w in s.warnings)
    with pytest.warns(SceneWarning, match="relaxes in a fluid at rest"):
        parse_scene(base(fluid__model="prescribed"))


def test_overrides_and_backend_switch(tmp_path):
    """``key.path=value`` overrides and the backend switch."""
    doc = apply_overrides(base(), ["grid.n=24", "phasefield.mobility=2e-3", 'backend.name="levelset"',
                                   "fluid.model=stokes"])
    assert doc["grid"]["n"] == 24 and doc["phasefield"]["mobility"] == 2e-3
    assert doc["backend"]["name"] == "levelset" and doc["fluid"]["model"] == "stokes"
    with pytest.raises(SceneError, match="must look like key.path=value"):
        apply_overrides(base(), ["grid.n"])
    s = load_scene("sphere_at_rest", overrides=["grid.n=16"], backend="phasefield")
    assert s.grid.shape == (16, 16, 16)


def test_field_file_shape(tmp_path):
    """A distance file loads by a path relative to the scene; bad files are named."""
    from eulerian_vesicle.numerics.grid import Grid

    grid = Grid.cube(16)
    x, y, z = grid.coords
    field = 1.2 - np.sqrt(x**2 + y**2 + z**2)
    np.savez(tmp_path / "ok.npz", field=field)
    np.savez(tmp_path / "bad.npz", field=field[:8])
    np.savez(tmp_path / "other.npz", phi=field)
    np.savez(tmp_path / "positive.npz", field=np.abs(field) + 1)
    scene = tmp_path / "s.toml"
    for name, message in [("bad", r"'field' has shape \(8, 16, 16\), the grid is \(16, 16, 16\)"),
                          ("other", r"holds \['phi'\], not 'field'"), ("missing", "the file does not exist"),
                          ("positive", "must change sign")]:
        scene.write_text(f'[grid]\nn = 16\n[time]\nt_end = 0.1\ndt = 0.01\n[fluid]\nmodel = "none"\n'
                         f'[shape]\nkind = "file"\nfield = "distance"\npath = "{name}.npz"\n'
                         '[backend]\nname = "phasefield"\n')
        with pytest.raises(SceneError, match=message):
            load_scene(scene)
    scene.write_text(scene.read_text().replace("positive.npz", "ok.npz"))
    s = load_scene(scene)
    assert s.shape.params["path"] == str(tmp_path / "ok.npz")
    with open(tmp_path / "pickled.npz", "wb") as fh:
        np.save(fh, np.array([{"field": 1}], dtype=object))  # np.save pickles object arrays by default
    scene.write_text(scene.read_text().replace("ok.npz", "pickled.npz"))
    with pytest.raises(SceneError, match="cannot read it as .npz without pickle"):
        load_scene(scene)


def test_paper_disc_reproduces_the_papers_functionals():
    """The shipped disc, on the scene's grid with the phase field's ε, has the paper's functionals.

    S_ε = 45.99 and V(φ) = ∫φ = −202.21 (§3, the paper's volume functional, the
    backend's ``volume_functional = "bulk"``).  The default interface functional
    ``∫(3φ − φ³)/2`` of the same φ encloses less (its curvature bias is 2.55× smaller).
    """
    from eulerian_vesicle.model.backend import make_backend
    from eulerian_vesicle.model.initial import initial_distance
    from eulerian_vesicle.numerics.fft import make_transform
    from eulerian_vesicle.numerics.grid import Grid

    s = load_scene("disc_in_jet")
    grid = Grid(s.grid.shape, s.grid.lengths)
    T = make_transform(grid.shape, planner_effort="FFTW_ESTIMATE")
    params = {**s.backend.params, "volume_functional": "bulk"}
    backend = make_backend("phasefield", grid, T, s.membrane, params)
    state = backend.initialize(initial_distance(s.shape.kind, s.shape.params, grid))
    assert state.terms.area == pytest.approx(45.99, abs=1e-6)
    assert state.terms.volume == pytest.approx(-202.21, abs=1e-6)
    default = make_backend("phasefield", grid, T, s.membrane, s.backend.params)
    v_interface = default.initialize(initial_distance(s.shape.kind, s.shape.params, grid)).terms.volume
    # (V + |Ω|)/2 carries 4I_g ε²∫H dS: π²/6 (bulk) against π²/6 − 1 (interface), so the
    # two V differ by 2ε²∫H dS, with ε²∫H dS = 2.54/(π²/6) from the bulk bias of the
    # scene's comment (2.54 of enclosed volume)
    assert -202.21 - v_interface == pytest.approx(2 * 2.54 / (math.pi**2 / 6), rel=0.01)
