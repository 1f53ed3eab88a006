"""The standard figures: a synthetic run directory in, valid PNGs out.

The run directories are written by hand in the formats of ``outputs.py`` and
``run/simulation.py`` (no simulation is run), so the tests are fast and know exactly which
figures to expect.
"""

from __future__ import annotations

import csv
import math

import pytest
import trimesh
from PIL import Image

from eulerian_vesicle.analysis.plotting import plot_run
from eulerian_vesicle.model.energy_terms import ENERGY_COLUMNS
from eulerian_vesicle.run.columns import DIAGNOSTIC_COLUMNS, EVENT_COLUMNS

LENGTH = 2 * math.pi


def _write_csv(path, columns, rows):
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        w.writerows({c: r.get(c, "") for c in columns} for r in rows)


def _membrane_row(step, t, chi, genus, residual=""):
    return {"step": step, "t": t, "dt": 0.1, "kinetic_energy": 0.01 * step,
            "interface_energy": 10.0 - 0.1 * step, "energy_bending": 9.0 - 0.1 * step,
            "energy_area_penalty": 0.5, "energy_volume_penalty": 0.5, "viscous_dissipation": 0.02,
            "interface_dissipation": 0.05 + 0.01 * step, "force_power": "",
            "upkeep_energy_change": 0.0, "ledger_residual": residual, "area": 12.0 + 0.01 * step,
            "volume": 4.0 - 0.002 * step, "mesh_area": 12.1 + 0.012 * step,
            "mesh_volume": 3.95 - 0.001 * step, "mesh_bending_energy": 25.0,
            "mesh_gauss_integral": 2 * math.pi * chi, "euler_characteristic": chi,
            "genus": genus, "components": 1, "wall_time": 0.1 * step}


@pytest.fixture
def membrane_run(tmp_path):
    """Five output steps; a sphere (χ = 2) becomes a torus (χ = 0) at step 20."""
    run = tmp_path / "run"
    (run / "meshes").mkdir(parents=True)
    (run / "scene.toml").write_text(
        f'name = "synthetic"\n[grid]\nn = 32\nlength = {LENGTH}\n[fluid]\nmodel = "navier-stokes"\n'
    )
    rows = [_membrane_row(0, 0.0, 2, 0)]
    rows += [_membrane_row(10 * k, 1.0 * k, 2 if k < 2 else 0, 0 if k < 2 else 1, residual=1e-4 / k)
             for k in (1, 2, 3, 4)]
    rows[3]["mesh_area"] = rows[3]["euler_characteristic"] = ""  # a row without a mesh measurement
    _write_csv(run / "diagnostics.csv", DIAGNOSTIC_COLUMNS, rows)
    _write_csv(run / "events.csv", EVENT_COLUMNS, [
        {"t": 2.0, "step": 20, "previous_t": 1.0, "chi_before": 2, "genus_before": 0, "components_before": 1,
         "chi_after": 0, "genus_after": 1, "components_after": 1}])
    trimesh.creation.icosphere(subdivisions=2, radius=1.5).export(run / "meshes" / "mesh_0000000.ply")
    trimesh.creation.torus(1.6, 0.6, 24, 12).export(run / "meshes" / "mesh_0000040.ply")
    return run


def _assert_png(path):
    assert path.is_file() and path.stat().st_size > 0
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size[0] > 100 and im.size[1] > 100


def test_membrane_run_draws_every_figure(membrane_run):
    """All four kinds of figure, valid PNGs, in ``figures/``, written atomically."""
    written = plot_run(membrane_run)
    names = [p.name for p in written]
    # Four default times over meshes at t = 0 and t = 4: nearest meshes, no duplicates.
    assert names == ["energies.png", "drift.png", "topology.png", "surface_t0.png", "surface_t4.png"]
    for p in written:
        assert p.parent == membrane_run / "figures"
        _assert_png(p)
    assert not list((membrane_run / "figures").glob(".*.tmp"))  # atomic writes left no temporaries


def test_requested_times_pick_the_nearest_mesh(membrane_run):
    """Time 3.1 lies nearer the mesh at t = 4 than the one at t = 0."""
    written = plot_run(membrane_run, times=[3.1])
    assert [p.name for p in written if p.name.startswith("surface")] == ["surface_t4.png"]


def test_energy_terms_get_their_own_panel(membrane_run):
    """Term columns with data add a panel of their curves; without them the figure has two panels."""
    with_terms = plot_run(membrane_run)[0]
    with Image.open(with_terms) as im:
        tall = im.size[1]
    path = membrane_run / "diagnostics.csv"
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for c in ENERGY_COLUMNS:
            r[c] = ""
    _write_csv(path, DIAGNOSTIC_COLUMNS, rows)
    without = plot_run(membrane_run)[0]
    with Image.open(without) as im:
        assert im.size[1] < 0.8 * tall
    # a run directory from before the terms had columns (no such columns at all) plots too
    old = [c for c in DIAGNOSTIC_COLUMNS if c not in ENERGY_COLUMNS]
    _write_csv(path, old, rows)
    assert [p.name for p in plot_run(membrane_run)][:3] == ["energies.png", "drift.png", "topology.png"]


def test_missing_run_dir_or_diagnostics(tmp_path):
    """No run directory, or one without diagnostics.csv: FileNotFoundError."""
    with pytest.raises(FileNotFoundError, match="does not exist"):
        plot_run(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="diagnostics.csv"):
        plot_run(tmp_path)


def test_fluid_only_run_draws_energies_only(tmp_path):
    """No membrane: drift, topology and surfaces have no data and are omitted."""
    (tmp_path / "scene.toml").write_text(
        '[grid]\nn = 32\n[fluid]\nmodel = "navier-stokes"\n[backend]\nname = "none"\n'
    )
    rows = [{"step": 10 * k, "t": 0.1 * k, "dt": 0.01, "kinetic_energy": 0.125 * math.exp(-0.06 * k),
             "interface_energy": 0.0, "viscous_dissipation": 0.0075 * math.exp(-0.06 * k),
             "interface_dissipation": 0.0,
             "force_power": "", "upkeep_energy_change": 0.0, "ledger_residual": 3e-7 * k if k else "",
             "wall_time": 0.01 * k} for k in range(4)]
    _write_csv(tmp_path / "diagnostics.csv", DIAGNOSTIC_COLUMNS, rows)
    written = plot_run(tmp_path)
    assert [p.name for p in written] == ["energies.png"]
    _assert_png(written[0])
    with pytest.warns(UserWarning, match="no meshes"):
        assert [p.name for p in plot_run(tmp_path, times=[0.1])] == ["energies.png"]
