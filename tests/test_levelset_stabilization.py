"""The bending stabilization (``levelset.bending_stabilization = "smereka"``).

* The filtered exchange is exact: along the filtered transport ``ρ_t = −m(u·∇ρ)``,
  ``dF/dt = −∫ f·u`` for the force ``f = (mμ)∇ρ`` the fluid receives (central
  differences in time), so the ledger needs no term of its own.
* It lifts the bending bound: a prolate spheroid relaxing from rest in a viscous fluid
  (ν = 1, 24³) blows up without it at 3.2 times the unstabilized bound and is stable
  with it up to the bound ``max_stable_dt`` reports (7.9 times the unstabilized one).
* It is the identity at steps below the unstabilized bound (the default runs of the
  other tests are unchanged by it).
"""

import math

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import MembranePhysics
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import make_fluid
from eulerian_vesicle.numerics import spectral as sp
from eulerian_vesicle.numerics.grid import Grid
from levelset.backend import BENDING_STABILITY_CONSTANT, LevelSetBackend
from levelset.energy import averaged_bending_energy

from .conftest import random_smooth


def test_filtered_exchange_is_exact(transform_factory):
    """(F(ρ + sρ_t) − F(ρ − sρ_t))/2s → −∫f·v with ρ_t = −m(v·∇ρ), f = (mμ)∇ρ.

    The level is made by a step above the unstabilized bound, so its filter is active
    (``m ≠ 1`` above ``k_p``); the unfiltered force would miss the rate by the part the
    filter removes (checked: a genuine difference).
    """
    grid = Grid.cube(24)
    T = transform_factory(grid.shape)
    b = LevelSetBackend(grid, T, MembranePhysics(), reinitialize_every=0)
    x, y, z = grid.coords
    s = b.initialize(shapes.spheroid(x, y, z, 1.3, 1.9))
    rng = np.random.default_rng(3)
    v = random_smooth(grid, T, rng, kmax=3, batch=(3,))
    v /= np.abs(v).max()
    _, _, dt0 = b.stabilization(s)
    s = b.advance(s, 0.01 * v, 4 * dt0)
    m = b._coupling_filter(*s.coupling_filter)
    assert m is not None and m.min() < 0.5
    rho_t = T.backward(-m * T.forward(np.einsum("i...,i...->...", v, s.grad_rho)))

    def central(h):
        up = averaged_bending_energy(grid, T, T.forward(s.rho + h * rho_t), b.params)
        down = averaged_bending_energy(grid, T, T.forward(s.rho - h * rho_t), b.params)
        return (up - down) / (2 * h)

    rate_fd = (4 * central(5e-4) - central(1e-3)) / 3
    rate = -sp.inner(grid, b.force(s), v)
    unfiltered = -sp.inner(grid, T.backward(s.potential_hat)[None] * s.grad_rho, v)
    assert rate_fd == pytest.approx(rate, rel=1e-7)
    assert abs(unfiltered - rate) > 1e-4 * abs(rate)


def _relax(n, dt, stabilization, steps, transform_factory, physics=None):
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    b = LevelSetBackend(grid, T, physics or MembranePhysics(), bending_stabilization=stabilization)
    fluid = make_fluid("navier-stokes", grid, T, 1.0)
    c = Coupling(fluid, b)
    x, y, z = grid.coords
    state = c.initial_state(fluid.initial_state(None), b.initialize(shapes.spheroid(x, y, z, 1.3, 2.0)))
    e0 = state.interface.bending_energy
    kinetic = 0.0
    with np.errstate(all="ignore"):
        for _ in range(steps):
            state, rec = c.step(state, dt)
            kinetic = rec.kinetic_energy
            if not (math.isfinite(kinetic) and kinetic < 1.0 and state.interface.bending_energy < 1.1 * e0):
                return False, kinetic, b, state
    return True, kinetic, b, state


def test_stabilization_lifts_the_bending_bound(transform_factory):
    """Spheroid (1.3, 2.0) from rest, ν = 1, 24³, 300 steps.

    Unstabilized bound ``C_b/ω(k_max)`` = 7.7e-3 (measured limit 1.96e-2); at 2.5e-2 the
    run blows up by step 40 without the stabilization and relaxes with it (kinetic
    energy 3.2e-3 at the end, falling); at the stabilized bound ``C_b/ω(k_p)`` = 6.1e-2
    it still relaxes (3.5e-5).
    """
    ok, _, plain, s = _relax(24, 0.025, "none", 300, transform_factory)
    assert not ok
    bound_plain = plain.max_stable_dt(s.interface, np.zeros((3, 24, 24, 24)))
    assert bound_plain == pytest.approx(BENDING_STABILITY_CONSTANT / plain.bending_frequency())
    ok, kinetic, b, s = _relax(24, 0.025, "smereka", 300, transform_factory)
    assert ok and kinetic < 1e-2, kinetic
    bound = b.max_stable_dt(s.interface, np.zeros((3, 24, 24, 24)))
    assert bound > 5 * bound_plain
    ok, kinetic, _, _ = _relax(24, bound, "smereka", 300, transform_factory)
    assert ok and kinetic < 1e-3, kinetic


def test_stabilization_is_the_identity_below_the_unstabilized_bound(transform_factory):
    """Below ``Δt_0 = C_b/ω(k_max)`` both runs are bit-for-bit the same."""
    _, _, b, s1 = _relax(
        16,
        0.5
        * BENDING_STABILITY_CONSTANT
        / LevelSetBackend(
            Grid.cube(16), transform_factory((16, 16, 16)), MembranePhysics()
        ).bending_frequency(),
        "smereka",
        5,
        transform_factory,
    )
    dt = s1.t / 5
    _, _, _, s2 = _relax(16, dt, "none", 5, transform_factory)
    assert np.array_equal(s1.interface.rho_hat, s2.interface.rho_hat)
    assert (
        s1.interface.coupling_filter[0] == 0.0
        or s1.interface.coupling_filter[3] <= s1.interface.coupling_filter[2]
    )


def test_stabilized_bound_holds_with_projected_constraints(transform_factory):
    """With both constraints held the stabilized bound holds: uncapped with the tension, capped without.

    With the area's tension in the force (the default) the bound is the uncapped 0.061 at
    24³ (measured stable to 0.477) and the relaxation is stable there; with the area held
    by the projection alone it is capped at ``SMEREKA_PROJECTED_GAIN`` × the unstabilized
    bound (uncapped it was above the measured limit 0.0275).
    """
    from eulerian_vesicle.model.backend import ConstraintSpec
    from levelset.backend import SMEREKA_PROJECTED_GAIN

    held = MembranePhysics(area=ConstraintSpec("multipliers"), volume=ConstraintSpec("multipliers"))
    _, _, b, s = _relax(24, 1e-3, "smereka", 1, transform_factory, physics=held)
    bound = b.max_stable_dt(s.interface, np.zeros((3, 24, 24, 24)))
    plain = BENDING_STABILITY_CONSTANT / b.bending_frequency()
    assert bound > 1.01 * SMEREKA_PROJECTED_GAIN * plain
    ok, kinetic, _, _ = _relax(24, bound, "smereka", 300, transform_factory, physics=held)
    assert ok, kinetic
    b.area_tension = False
    capped = b.max_stable_dt(s.interface, np.zeros((3, 24, 24, 24)))
    assert capped <= SMEREKA_PROJECTED_GAIN * plain * (1 + 1e-12)
