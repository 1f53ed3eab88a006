"""The outflow zone: its window, its energy booking and its effect, checked against what each must be.

The outflow zone is the paper's Dirichlet boundary on a periodic box.
"""

import csv
import importlib.util
import math

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import BACKENDS, MembranePhysics, make_backend
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import make_fluid
from eulerian_vesicle.model.initial import velocity_field
from eulerian_vesicle.model.ledger import EnergyLedger
from eulerian_vesicle.model.outflow import OutflowZone, seam_window, smooth_step
from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.run.scene import SceneError, load_scene

AVAILABLE = [name for name, target in BACKENDS.items() if importlib.util.find_spec(target.split(":")[0])]


def test_smooth_step_and_window():
    s = np.linspace(-0.5, 1.5, 2001)
    f = smooth_step(s)
    assert np.all(f[s <= 0] == 0) and np.all(f[s >= 1] == 1)
    assert np.all(np.diff(f) >= 0)
    # symmetric about s = 1/2 and C^∞ at the ends: every finite difference vanishes there
    assert np.allclose(f + f[::-1], 1.0, atol=1e-14)
    h = s[1] - s[0]
    d3 = np.diff(f, 3) / h**3
    assert np.abs(d3[np.abs(s[:-3]) < 0.02]).max() < 1e-6
    grid = Grid.cube(32)
    w = seam_window(grid, 2, 0.6)
    z = grid.coords[2].ravel()
    wz = w.ravel()
    depth = math.pi - np.abs(z)
    assert np.all(wz[depth >= 0.6] == 0) and wz[np.argmin(depth)] == pytest.approx(1.0, abs=1e-12)
    assert w.shape == (1, 1, 32)


def test_zone_arguments_are_checked():
    grid = Grid.cube(16)
    with pytest.raises(ValueError, match="axis"):
        OutflowZone.build(grid, "w", 0.5, 1.0, 1.0, None)
    with pytest.raises(ValueError, match="width"):
        OutflowZone.build(grid, "z", 2.0, 1.0, 1.0, None)
    with pytest.raises(ValueError, match="rates"):
        OutflowZone.build(grid, "z", 0.5, -1.0, 1.0, None)
    with pytest.raises(SceneError, match="outflow.axis"):
        load_scene("disc_in_jet", ['outflow.axis="w"'])
    with pytest.raises(SceneError, match="outflow.width"):
        load_scene("disc_in_jet", ['outflow.axis="z"', "outflow.width=3.0"])


def _jet_spin_up(transform_factory, dt, steps=40, n=16):
    """Run a fluid at rest, driven by the zone towards a jet: only the zone puts energy in."""
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    jet = velocity_field("jet", {"amplitude": 2.0, "sharpness": 1.0}, grid)
    zone = OutflowZone.build(grid, "z", 1.2, velocity_rate=5.0, interface_rate=0.0, boundary_velocity=jet)
    fluid = make_fluid("navier-stokes", grid, T, viscosity=0.05)
    c = Coupling(fluid, None, zone)
    state = c.initial_state(fluid.initial_state(None), None)
    ledger = EnergyLedger(True, False)
    res = []
    for _ in range(steps):
        state, rec = c.step(state, dt)
        row = ledger.add(rec)
        if row is not None:
            res.append(row)
    last = ledger.add(c.record(state))
    res.append(last)
    return res


def test_zone_power_closes_the_kinetic_energy_budget(transform_factory):
    """dEkin/dt = −ν∫|∇u|² + P_zone: the residual falls at second order as Δt halves.

    The start steps are excluded; pre-asymptotic at the largest step, λ_u Δt = 0.05; and
    the zone did put energy in.
    """
    T_end = 0.8
    worst = []
    for dt in (0.01, 0.005, 0.0025):
        rows = _jet_spin_up(transform_factory, dt, steps=int(round(T_end / dt)) - 1)
        assert rows[-1].kinetic_energy > 0.05  # the jet spun up
        assert all(r.zone_power > 0 for r in rows[2:])
        worst.append(max(abs(r.ledger_residual) for r in rows[3:]) / max(r.zone_power for r in rows))
    rates = [math.log2(a / b) for a, b in zip(worst, worst[1:])]
    # measured: 5.4e-4, 1.6e-4, 4.2e-5 of the zone's peak power, rates 1.79, 1.89 (→ 2)
    assert worst[-1] < 1e-4
    assert min(rates) > 1.7, (worst, rates)


@pytest.mark.parametrize("name", AVAILABLE)
def test_absorb_keeps_the_interior_and_books_the_energy(name, transform_factory):
    """``retain = 1`` changes nothing; a sphere straddling the seam loses the part in the zone.

    The energy it loses is what the coupling books.
    """
    grid = Grid.cube(24)
    T = transform_factory(grid.shape)
    x, y, z = grid.coords
    backend = make_backend(name, grid, T, MembranePhysics())
    state = backend.initialize(shapes.sphere(x, y, z - math.pi, 1.2))  # centred on the seam
    same = backend.absorb(state, np.ones(grid.shape))
    assert np.allclose(backend.indicator(same), backend.indicator(state), atol=1e-13)
    assert sum(backend.energy(same).values()) == pytest.approx(sum(backend.energy(state).values()), rel=1e-12)
    zone = OutflowZone.build(grid, "z", 1.5, velocity_rate=0.0, interface_rate=50.0, boundary_velocity=None)
    fluid = make_fluid("none", grid, T)
    c = Coupling(fluid, backend, zone)
    s = c.initial_state(fluid.initial_state(), state)
    e0 = sum(backend.energy(state).values())
    booked = 0.0
    for _ in range(20):
        s, _ = c.step(s, 0.01)
        booked += s.zone_energy_change
    ind = backend.indicator(s.interface)
    seam = np.abs(np.abs(z) - math.pi) < 0.5 * grid.spacing[2] + 1e-12
    assert np.all(ind[np.broadcast_to(seam, grid.shape)] < 0)  # the seam is exterior now
    e1 = sum(backend.energy(s.interface).values())
    if name == "levelset":  # no relaxation of its own without a flow: all change is the zone's
        assert e1 - e0 == pytest.approx(booked, rel=1e-10, abs=1e-10)
    assert booked != 0.0


@pytest.mark.parametrize("backend, coupling", [("levelset", None), ("phasefield", "energy-stable")])
def test_the_last_level_books_the_zone_as_the_steps_do(tmp_path, backend, coupling):
    """The last row of a run reports the same zone and force power as that level inside a longer run.

    Fixed step, so the step that reached the level is the one that leaves it: the rows
    must agree to round-off.  Before, the end-of-run record used the plain rate
    ``λ_u w`` where the staged and the energy-stable steps relax exactly over the step.
    """
    from eulerian_vesicle.run.scene import parse_scene
    from eulerian_vesicle.run.simulation import Simulation

    doc = load_scene("disc_in_jet_outflow", backend=backend).raw
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in doc.items()}
    doc["grid"]["n"] = 24
    time = {k: v for k, v in doc["time"].items() if k not in ("cfl", "dt_max", "dt_min", backend)}
    time.update(dt=5e-4, output_interval=1e-3)
    if coupling:
        time["coupling"] = coupling
        time.pop("scheme", None)
    doc["time"] = time
    doc["output"] = dict(doc.get("output", {}), mesh_every=0)
    rows = {}
    for t_end in (2e-3, 4e-3):
        doc["time"]["t_end"] = t_end
        Simulation(parse_scene(doc), tmp_path / f"{t_end}", quiet=True).run()
        with open(tmp_path / f"{t_end}" / "diagnostics.csv", newline="") as fh:
            rows[t_end] = {round(float(r["t"]), 9): r for r in csv.DictReader(fh)}
    short, long = rows[2e-3][0.002], rows[4e-3][0.002]
    for key in ("force_power", "zone_power", "kinetic_energy"):
        assert float(short[key]) == pytest.approx(float(long[key]), rel=1e-9, abs=1e-9), key


@pytest.mark.parametrize("with_force", [True, False])
@pytest.mark.parametrize("relax_over", [None, 2e-4])
def test_applied_force_equals_its_numpy_expression_bit_for_bit(with_force, relax_over):
    """The compiled zone force is ``(1 − w) f − rate (u − u_b)`` exactly as numpy evaluates it.

    Checked on random fields along each axis, with the explicit rate ``λ_u w`` and the
    exactly relaxing one; the arrays it hands out are recycled only once dropped.
    """
    from eulerian_vesicle.model.outflow import OutflowZone
    from eulerian_vesicle.numerics.grid import Grid

    g = Grid.cube(16)
    rng = np.random.default_rng(7)
    u, ub, f = rng.standard_normal((3, 3, 16, 16, 16))
    for axis in ("x", "y", "z"):
        z = OutflowZone.build(g, axis, 0.6, 5000.0, 3000.0, ub)
        rate = (z.velocity_rate * z.window if relax_over is None
                else -np.expm1(-z.velocity_rate * relax_over * z.window) / relax_over)
        expected = -rate * (u - ub)
        if with_force:
            expected = (1.0 - z.window) * f + expected
        got = z.applied_force(f if with_force else None, u, relax_over)
        np.testing.assert_array_equal(got, expected)
        kept = got
        again = z.applied_force(f if with_force else None, u, relax_over)
        assert not np.shares_memory(kept, again)  # a held result is never overwritten
        np.testing.assert_array_equal(kept, expected)
