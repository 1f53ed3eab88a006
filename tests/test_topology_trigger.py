"""The topology trigger: a surface measured between cadence outputs when its topology changes.

The trigger's indicator is the Euler characteristic of the field's digital set, checked
here against the textbook values of solids (a ball 1, two balls 2, a solid torus 0, a
solid double torus −1, a hollow shell 2 — ``S² × I`` —, a slab and a cylinder across the
periodic box 0), and a decomposed box's shares must sum to the whole.  A run that
measures only every 8th output must date a merger to the same output as one that
measures every output.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from eulerian_vesicle.analysis.topology import digital_euler_characteristic
from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.run import Simulation
from eulerian_vesicle.run.scene import load_scene


def _solids(n):
    g = Grid.cube(n)
    x, y, z = g.coords
    full = g.shape
    double_torus = np.maximum(shapes.torus(x - 1.05, y, z, 1.0, 0.4), shapes.torus(x + 1.05, y, z, 1.0, 0.4))
    return {
        "ball": (shapes.sphere(x, y, z, 1.0), 1),
        "two balls": (np.maximum(shapes.sphere(x, y - 1.1, z, 0.8), shapes.sphere(x, y + 1.1, z, 0.8)), 2),
        "solid torus": (shapes.torus(x, y, z, 1.9, 0.9), 0),
        "solid double torus": (double_torus, -1),
        "hollow shell": (np.minimum(shapes.sphere(x, y, z, 2.0), -shapes.sphere(x, y, z, 1.0)), 2),
        "slab across the box": (0.5 - np.abs(x) + 0 * y * z, 0),
        "cylinder across the box": (0.7 - np.sqrt(x**2 + y**2) + 0 * z, 0),
    }, full


@pytest.mark.parametrize("n", [32, 48])
def test_digital_euler_characteristic_of_textbook_solids(n):
    solids, full = _solids(n)
    for name, (d, chi) in solids.items():
        field = np.broadcast_to(d, full).copy()
        assert digital_euler_characteristic(field) == chi, name
        assert digital_euler_characteristic(np.tanh(field / 0.3)) == chi, name  # a phase-field profile
        # a box cut into slabs along the first axis (as processes hold it): the shares sum
        cuts = [0, 7, n // 2, n - 3, n]
        shares = [digital_euler_characteristic(field[a:b], after=field[b % n:b % n + 1])
                  for a, b in zip(cuts[:-1], cuts[1:])]
        assert sum(shares) == chi, name


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _merger(tmp_path, name, *overrides):
    scene = load_scene("two_spheres_merge", overrides=["grid.n=32", "time.t_end=1.6", *overrides])
    Simulation(scene, tmp_path / name, quiet=True).run()
    events = [e for e in _rows(tmp_path / name / "events.csv") if e["kind"] == "topology"]
    return events, _rows(tmp_path / name / "diagnostics.csv")


def test_a_sparse_cadence_dates_the_merger_as_measuring_every_output(tmp_path):
    every, _ = _merger(tmp_path, "every", "output.mesh_every=1")
    sparse, rows = _merger(tmp_path, "sparse", "output.mesh_every=8")
    blind, _ = _merger(tmp_path, "blind", "output.mesh_every=8", "output.measure_on_change=false")
    assert every and sparse and blind
    merge = every[0]
    assert (merge["components_before"], merge["components_after"]) == ("2", "1")
    assert sparse[0]["t"] == merge["t"] and sparse[0]["step"] == merge["step"]
    assert sparse[0]["components_after"] == "1" and sparse[0]["chi_after"] == merge["chi_after"]
    # the triggered output's row holds its mesh columns; the outputs around it do not
    row = next(r for r in rows if r["step"] == merge["step"])
    assert row["mesh_area"] != "" and row["components"] == "1"
    measured = [i for i, r in enumerate(rows) if r["mesh_area"] != ""]
    assert len(measured) < len(rows) // 3
    # without the trigger the merger is seen at the next cadence output only, later
    assert float(blind[0]["t"]) > float(merge["t"])
    assert int(blind[0]["step"]) in {int(rows[i]["step"]) for i in range(0, len(rows), 8)}


def test_the_trigger_remembers_through_the_checkpointed_tracker():
    """The last output's digital χ is saved and restored with the topology tracker (resume, rollback)."""
    from eulerian_vesicle.analysis import TopologyTracker

    tracker = TopologyTracker()
    assert "digital_chi" not in tracker.to_arrays()
    tracker.digital_euler_characteristic = 2
    back = TopologyTracker.from_arrays(tracker.to_arrays())
    assert back.digital_euler_characteristic == 2
