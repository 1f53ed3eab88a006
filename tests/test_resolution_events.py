"""A run reports when its surface becomes thinner than its backend resolves.

Two spheres pushed together by a straining flow (the shipped ``two_spheres_merge``
scene, at 32³ and to t = 1.6): the gap between them closes, so the thinnest feature
outside falls through the backend's resolved width — 2 grid spacings for the level set,
5.2 ε for the phase field — and the run must write an ``under-resolved`` event before
any change of topology (the phase field merges the two, ``components`` 2 → 1; the
level set at 32³ reconnects on the grid scale into fragments first). While the gap is
wide it is checked against the flow's exact kinematics: the spheres' near points stay on
the y axis by symmetry, where the extension flow is ``u_y = −sin y`` (rate 1, k = 1), so
``y(t) = 2 arctan(tan(y0/2) e^{−t})`` with ``y0 = s/2 − R``.
"""

from __future__ import annotations

import csv
import math

import pytest

from eulerian_vesicle.run import Simulation
from eulerian_vesicle.run.scene import load_scene


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("backend", ["phasefield", "levelset"])
def test_a_closing_gap_writes_an_under_resolved_event_before_the_merger(backend, tmp_path):
    scene = load_scene("two_spheres_merge", backend=backend,
                       overrides=["grid.n=32", "time.t_end=1.6", "time.output_interval=0.1",
                                  "output.mesh_every=1"])
    Simulation(scene, tmp_path / "run", quiet=True).run()
    rows = _rows(tmp_path / "run" / "diagnostics.csv")
    events = _rows(tmp_path / "run" / "events.csv")
    h = scene.grid.lengths[1] / scene.grid.shape[1]
    # the gap while it is wide, against the flow's kinematics (within a third of a cell)
    y0 = 2.2 / 2 - 0.8
    for r in rows[:4]:
        t = float(r["t"])
        exact = 2 * 2 * math.atan(math.tan(y0 / 2) * math.exp(-t)) / h
        got = float(r["thinnest_outside_cells"])
        assert got == pytest.approx(exact, abs=0.35), (t, got, exact)
    kinds = [e["kind"] for e in events]
    assert "under-resolved" in kinds, events
    first_under = next(e for e in events if e["kind"] == "under-resolved")
    assert float(first_under["thinnest_cells"]) < float(first_under["resolved_cells"])
    topology = [e for e in events if e["kind"] == "topology"]
    assert topology, events
    # every change of topology comes while the surface is under-resolved
    assert float(first_under["t"]) <= float(topology[0]["t"])
    assert all(float(e["thinnest_cells"]) < float(e["resolved_cells"]) for e in topology), topology
    if backend == "phasefield":
        assert (topology[0]["components_before"], topology[0]["components_after"]) == ("2", "1")
