"""Every shipped scene reaches what its description claims by its ``t_end``.

Each test runs its scene as a user would (``eulerian-vesicle run NAME --out DIR
--quiet``, the scene's own settings, no overrides) and checks the claim of its
``description`` on ``diagnostics.csv``, ``events.csv`` and ``summary.json``.  Every
tolerance is derived from physics or measured; the measured values and each scene's wall
time (2 shared cores, FFT planning included) are in the tests' docstrings.  Scenes above
~30 s are marked ``slow``.
"""

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.run.cli import main
from eulerian_vesicle.run.scene import load_scene, shipped_scenes

from .test_fluid import _mean_energy, _numpy_rk4, taylor_green_3d

#: Every shipped scene has a claim test here (checked by the first test).
TESTED = {"ellipsoid_relaxation", "helfrich_relaxation", "torus_relaxation", "sphere_at_rest",
          "two_spheres_merge", "taylor_green", "disc_in_jet", "disc_in_jet_outflow"}


@dataclass
class Outcome:
    """What a run left in its directory."""

    rows: list[dict[str, str]]
    events: list[dict[str, str]]
    summary: dict

    def col(self, name: str) -> np.ndarray:
        """Return one column of ``diagnostics.csv`` as floats, from the outputs that hold it.

        A mesh column is filled at every ``output.mesh_every``-th output only.
        """
        return np.array([float(r[name]) for r in self.rows if r[name] != ""])


def _run(name: str, tmp_path: Path, monkeypatch) -> Outcome:
    """Run the shipped scene ``name`` through the CLI; return what it wrote."""
    monkeypatch.chdir(tmp_path)  # a folder named like the scene in the cwd would shadow it
    out = tmp_path / "out"
    assert main(["run", name, "--out", str(out), "--quiet"]) == 0
    with open(out / "diagnostics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(out / "events.csv", newline="") as fh:
        events = list(csv.DictReader(fh))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    t_end = load_scene(name).time.t_end
    assert float(rows[-1]["t"]) == pytest.approx(t_end, rel=1e-12)
    return Outcome(rows, events, summary)


def _tail_change(t: np.ndarray, e: np.ndarray, fraction: float = 0.2) -> float:
    """Relative change of ``e`` over the last ``fraction`` of the run."""
    start = np.searchsorted(t, (1 - fraction) * t[-1] - 1e-12)
    return abs(e[-1] - e[start]) / abs(e[-1])


def test_every_shipped_scene_has_a_claim_test():
    """Check that a new scene cannot ship without a test of its description."""
    assert set(shipped_scenes()) == TESTED


def test_ellipsoid_relaxation_reaches_a_stationary_state(tmp_path, monkeypatch):
    """Check that the prolate vesicle relaxes to a stationary state by ``t_end``.

    Claim: a relaxation under area and volume constraints (a pure gradient flow).  The
    interface energy ``G_eps`` falls at every output (7.330 -> 6.80990) and changes by
    1.1e-7 (relative) over the last 20 % of the run, against a threshold of 1e-6; the
    mesh's bending energy, which carries the slow relaxation of the diffuse profile,
    by 1.3e-4 (threshold 1e-3).  The multipliers hold the backend's area and volume to
    round-off.  With ``gamma t_end = 0.02`` (the scene before) the energy still fell by
    0.1 % over its last 20 %.  Wall time 10 s.
    """
    run = _run("ellipsoid_relaxation", tmp_path, monkeypatch)
    t, e = run.col("t"), run.col("interface_energy")
    assert np.all(np.diff(e) < 0), e
    assert _tail_change(t, e) < 1e-6
    assert _tail_change(t, run.col("mesh_bending_energy")) < 1e-3
    for q in ("area", "volume"):
        np.testing.assert_allclose(run.col(q), run.col(q)[0], rtol=1e-9)
    assert set(run.col("euler_characteristic")) == {2} and set(run.col("components")) == {1}


def test_helfrich_relaxation_settles_near_its_reference(tmp_path, monkeypatch):
    """Check that the sharp Helfrich prolate (v = 0.75) settles near itself.

    Claim: the diffuse model's own equilibrium, near the sharp reference.  ``G_eps``
    falls at every output (10.024 -> 9.79872) and changes by 4.4e-6 (relative) over the
    last 20 % of the run (threshold 1e-5; it decays by 0.68 per output, so what is left
    to the equilibrium is about as much); the mesh bending energy by 3.3e-5 (threshold
    1e-4), and it ends 0.26 % above that of the initial (reference) mesh (threshold
    1 %).  Area and volume held to round-off.  Wall time 27 s.
    """
    run = _run("helfrich_relaxation", tmp_path, monkeypatch)
    t, e = run.col("t"), run.col("interface_energy")
    assert np.all(np.diff(e) < 0), e
    assert _tail_change(t, e) < 1e-5
    bending = run.col("mesh_bending_energy")
    assert _tail_change(t, bending) < 1e-4
    assert bending[-1] == pytest.approx(bending[0], rel=1e-2)
    for q in ("area", "volume"):
        np.testing.assert_allclose(run.col(q), run.col(q)[0], rtol=1e-9)
    assert set(run.col("euler_characteristic")) == {2} and set(run.col("components")) == {1}


def test_torus_relaxation_keeps_a_torus_that_cannot_be_clifford(tmp_path, monkeypatch):
    """Check the thin torus's relaxation: energy down, hole kept, far from Clifford.

    Claim (reworded): a torus of reduced volume 0.58 relaxing under area and volume
    constraints, whose constraints exclude the Clifford torus (v = 0.712).  Measured:
    ``G_eps`` falls at every output (29.50 -> 13.87), chi = 0 and one component
    throughout, the reduced volume of the initial mesh is 0.5825 (< 0.71, the
    reduced volume of a circular torus being 0.846 (r/R)^(1/2)).  The mesh bending
    energy stays above pi^2 (the Willmore inequality, Marques & Neves 2014), going
    1.198 -> 1.208 pi^2 (rising while ``G_eps`` falls: the diffuse profile relaxes),
    and R/r = A^3/(16 pi^2 V^2) goes 2.11 -> 2.12, away from sqrt(2) (threshold 2.0).
    Run on to gamma t ~ 6, the diffuse torus at 48^3 (eps / r = 0.36) changes
    topology, with or without the volume constraint.  Wall time 13 s.
    """
    run = _run("torus_relaxation", tmp_path, monkeypatch)
    e = run.col("interface_energy")
    assert np.all(np.diff(e) < 0), e
    assert set(run.col("euler_characteristic")) == {0} and set(run.col("components")) == {1}
    for q in ("area", "volume"):
        np.testing.assert_allclose(run.col(q), run.col(q)[0], rtol=1e-9)
    a0, v0 = run.col("mesh_area")[0], run.col("mesh_volume")[0]
    reduced_volume = 6 * math.sqrt(math.pi) * v0 / a0**1.5
    clifford = 3 / (2 * math.sqrt(math.pi)) / 2**0.25
    assert clifford == pytest.approx(0.7117, abs=1e-4)
    assert reduced_volume < clifford - 0.1
    assert np.all(run.col("mesh_bending_energy") > math.pi**2)
    a, v = run.col("mesh_area"), run.col("mesh_volume")
    radii_ratio = a**3 / (16 * math.pi**2 * v**2)  # R/r of a circular torus of this A and V
    print("torus: E_mesh / pi^2", run.col("mesh_bending_energy") / math.pi**2, "R/r", radii_ratio)
    assert radii_ratio[0] == pytest.approx(1.9 / 0.9, rel=1e-2) and radii_ratio[-1] > 2.0


def test_sphere_at_rest_does_not_move(tmp_path, monkeypatch):
    """Check that a constrained sphere in a fluid at rest stays put (spurious currents).

    Claim: nothing moves.  The largest kinetic energy of the run is 3.0e-6, 4.8e-7 of
    the bending energy 2 pi (threshold 1e-5); the mesh's bending energy stays at 2 pi
    to 2e-6 (threshold 1e-5) and its area within 1.3e-4 of the initial one (threshold
    1e-3: the diffuse profile relaxes), one sphere-like component throughout.  Wall
    time 4 s.
    """
    run = _run("sphere_at_rest", tmp_path, monkeypatch)
    bending = 2 * math.pi
    assert np.max(run.col("kinetic_energy")) < 1e-5 * bending
    np.testing.assert_allclose(run.col("mesh_bending_energy"), bending, rtol=1e-5)
    np.testing.assert_allclose(run.col("mesh_area"), run.col("mesh_area")[0], rtol=1e-3)
    assert set(run.col("euler_characteristic")) == {2} and set(run.col("components")) == {1}


def test_two_spheres_merge(tmp_path, monkeypatch):
    """Check that the straining flow merges the two spheres (components 2 -> 1).

    Claim: components 2 -> 1 by ``t_end``.  Measured: one event, at t = 1.6 (chi 4 -> 2,
    components 2 -> 1); the components never rise and end at 1.  Wall time 16 s.
    """
    run = _run("two_spheres_merge", tmp_path, monkeypatch)
    c = run.col("components")
    assert c[0] == 2 and c[-1] == 1 and np.all(np.diff(c) <= 0)
    assert run.events and int(run.events[-1]["components_after"]) == 1
    assert int(run.events[0]["components_before"]) == 2
    assert run.col("euler_characteristic")[-1] == 2


def test_taylor_green_decays_as_an_independent_solver_says(tmp_path, monkeypatch):
    """Check the Taylor-Green vortex at Re = 100 against a plain numpy RK4 solution.

    Claim: the 3D Taylor-Green vortex at Re = 100.  E(0) = |Omega|/8; E falls at every
    output and under the Poincare bound E(0) exp(-2 nu t) (the smallest wavenumber is
    1); at every output it equals the semi-discrete 32^3 solution by classical RK4
    (h = 0.01, numpy FFTs only, ``tests/test_fluid.py``) to 1e-6 relative
    (measured: 4.2e-7, the ETD3 error at dt = 0.02; RK4's is below 1e-11).
    Wall time 1 s, the reference 5 s.
    """
    run = _run("taylor_green", tmp_path, monkeypatch)
    scene = load_scene("taylor_green")
    nu = scene.fluid.viscosity
    t, e = run.col("t"), run.col("kinetic_energy")
    grid = Grid(scene.grid.shape, scene.grid.lengths)
    assert e[0] == pytest.approx(grid.volume / 8, rel=1e-12)
    assert np.all(np.diff(e) < 0)
    assert np.all(e[1:] < e[0] * np.exp(-2 * nu * t[1:]))
    u_hat = np.fft.rfftn(taylor_green_3d(grid), axes=(1, 2, 3)) * grid.dealias_mask
    ref = [_mean_energy(grid, u_hat) * grid.volume]
    for a, b in zip(t, t[1:]):
        u_hat = _numpy_rk4(grid, u_hat, nu, b - a, max(1, round((b - a) / 0.01)))
        ref.append(_mean_energy(grid, u_hat) * grid.volume)
    err = np.max(np.abs(e - np.array(ref)) / np.array(ref))
    print("Taylor-Green: largest relative difference from RK4", err)
    assert err < 1e-6


@pytest.mark.slow
def test_disc_in_jet_stays_sphere_like(tmp_path, monkeypatch):
    """Check that, fully periodic, the jet does not open the disc (chi = 2 to t_end).

    Claim: the disc stays a sphere-like surface (chi = 2, one component) to the paper's
    last snapshot t = 0.0257; the hole needs the z boundary (``disc_in_jet_outflow``).
    Measured: chi = 2 at every measured output, no topology event (the resolution events,
    ``under-resolved`` from t = 0 where the rim is thinner than the phase field's 5.2 eps,
    are not topology).  Wall time 137 s (179 s on a busier machine).
    """
    run = _run("disc_in_jet", tmp_path, monkeypatch)
    assert set(run.col("euler_characteristic")) == {2} and set(run.col("components")) == {1}
    assert not [ev for ev in run.events if ev["kind"] == "topology"]


@pytest.mark.slow
def test_disc_in_jet_outflow_opens_the_hole(tmp_path, monkeypatch):
    """Check that with the outflow zone the jet punches the hole (chi 2 -> 0) by t_end.

    Claim: the disc becomes a torus.  Measured: chi = 2 to t = 0.02528, 0 at the last
    output, t_end = 0.0257 (the paper's last snapshot; the hole opens within the last
    output interval, so the margin is less than that interval), one component.  Wall
    time 154 s (219 s on a busier machine).
    """
    run = _run("disc_in_jet_outflow", tmp_path, monkeypatch)
    chi = run.col("euler_characteristic")
    assert chi[0] == 2 and chi[-1] == 0
    assert run.col("components")[-1] == 1
    assert any(int(ev["chi_before"]) == 2 and int(ev["chi_after"]) == 0 for ev in run.events)
