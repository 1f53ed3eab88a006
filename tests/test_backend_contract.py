"""One contract, every registered backend: what the driver relies on, checked the same way.

Parametrized over :data:`eulerian_vesicle.model.backend.BACKENDS`, so a new backend is tested by
adding its registry line.
"""

import importlib.util
import math

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import (
    BACKENDS,
    ConstraintSpec,
    InterfaceBackend,
    MembranePhysics,
    make_backend,
)
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import make_fluid
from eulerian_vesicle.model.ledger import EnergyLedger
from eulerian_vesicle.numerics.grid import Grid

AVAILABLE = [name for name, target in BACKENDS.items() if importlib.util.find_spec(target.split(":")[0])]


@pytest.fixture(params=AVAILABLE)
def setup(request, transform_factory):
    grid = Grid.cube(24)
    T = transform_factory(grid.shape)
    x, y, z = grid.coords
    return request.param, grid, T, (x, y, z)


def test_protocol_and_indicator_sign(setup):
    name, grid, T, (x, y, z) = setup
    backend = make_backend(name, grid, T, MembranePhysics())
    assert isinstance(backend, InterfaceBackend)
    assert backend.name == name and backend.indicator_profile in ("tanh", "identity")
    state = backend.initialize(shapes.sphere(x, y, z, 1.5))
    ind = backend.indicator(state)
    centre = tuple(n // 2 for n in grid.shape)
    assert ind[centre] > 0 and ind[0, 0, 0] < 0
    energy = backend.energy(state)
    assert all(v >= 0 for v in energy.values())
    assert backend.dissipation(state) >= 0
    assert backend.upkeep_energy_change(state) == 0.0
    f = backend.force(state)
    assert f.shape == (3, *grid.shape) and np.all(np.isfinite(f))


def test_sphere_measures(setup):
    """Area and volume by the backend's own functionals lie within the diffuse bias of the sharp values.

    The bias is documented per backend; the mesh of its indicator matches the sharp values exactly.
    """
    from eulerian_vesicle.analysis import measure_surface

    name, grid, T, (x, y, z) = setup
    backend = make_backend(name, grid, T, MembranePhysics())
    r = 1.5
    state = backend.initialize(shapes.sphere(x, y, z, r))
    m = backend.measures(state)
    # The phase field's S_ε = A + 4π(π²/6 − 1)ε² and volume (π²/6)ε²∫H dS above the
    # sharp values (phasefield.functional): +12 % and +94 % at ε = 2.5h on 24³.  The
    # diffuse functionals are biased by design; the mesh below is the common ruler.
    assert 1.0 <= m.area / (4 * math.pi * r**2) < 1.15
    assert 1.0 <= m.volume / (4 / 3 * math.pi * r**3) < 2.0
    mesh = measure_surface(
        backend.indicator(state), grid.spacing, grid.origin, profile=backend.indicator_profile
    )
    assert mesh.area == pytest.approx(4 * math.pi * r**2, rel=1e-3)
    assert mesh.bending_energy == pytest.approx(2 * math.pi, rel=1e-2)
    assert mesh.euler_characteristic == 2 and mesh.components == 1


def test_relaxation_ledger_closes(setup):
    """No fluid: a spheroid relaxes, the ledger closes and the energy does not increase.

    The ledger residual is small against the dissipation after the start step.
    """
    name, grid, T, (x, y, z) = setup
    physics = MembranePhysics(area=ConstraintSpec("multipliers"), volume=ConstraintSpec("multipliers"))
    backend = make_backend(name, grid, T, physics)
    fluid = make_fluid("none", grid, T)
    c = Coupling(fluid, backend)
    state = c.initial_state(fluid.initial_state(), backend.initialize(shapes.spheroid(x, y, z, 1.3, 1.9)))
    ledger = EnergyLedger(False, False)
    ledger.add(c.record(state))
    rows = []
    dt = 0.2 * min(0.05, backend.max_stable_dt(state.interface, None))
    for _ in range(12):
        state, rec = c.step(state, dt)
        row = ledger.add(c.record(state))
        rows.append(row)
    energies = [r.total_energy for r in rows]
    assert all(b <= a + 1e-12 * abs(a) for a, b in zip(energies, energies[1:]))
    scale = max(abs(r.interface_dissipation) for r in rows)
    if scale > 0:
        later = max(abs(r.ledger_residual) for r in rows[3:])
        assert later < 0.05 * scale, (later, scale)


def test_checkpoint_round_trip_continues_identically(setup):
    name, grid, T, (x, y, z) = setup
    backend = make_backend(name, grid, T, MembranePhysics())
    s = backend.initialize(shapes.spheroid(x, y, z, 1.3, 1.9))
    u = np.zeros((3, *grid.shape))
    u[0] = 0.3 * np.sin(y) + 0 * x + 0 * z
    dt = 0.2 * min(0.05, backend.max_stable_dt(s, u))
    for _ in range(3):
        s = backend.advance(s, u, dt)
    copy = backend.from_arrays({k: np.array(v) for k, v in backend.to_arrays(s).items()})
    a, b = s, copy
    for _ in range(3):
        a, b = backend.advance(a, u, dt), backend.advance(b, u, dt)
    np.testing.assert_allclose(backend.indicator(b), backend.indicator(a), rtol=0, atol=1e-12)
    assert sum(backend.energy(b).values()) == pytest.approx(sum(backend.energy(a).values()), rel=1e-12)


def test_bending_energy_in_its_declared_units_is_a_spheres_two_pi(transform_factory):
    """``energy()["bending"] / bending_scale`` is ``∫½H² dS``: 2π for any sphere (exact).

    A comparison across backends divides by the declared scale; here each backend's own
    functional of a sphere (R = 1.5, 32³) must give 2π to 2 % (the phase field's ε-bias
    and the level set's window average are of that order at this grid).
    """
    grid = Grid.cube(32)
    T = transform_factory(grid.shape)
    for name in AVAILABLE:
        backend = make_backend(name, grid, T, MembranePhysics())
        state = backend.initialize(shapes.sphere(*grid.coords, 1.5))
        e = backend.energy(state)["bending"] / backend.bending_scale
        assert e == pytest.approx(2 * math.pi, rel=0.02), (name, e)
