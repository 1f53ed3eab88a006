"""The level-set step's compiled path: the same physics as the reference, at its FFT count.

* The compiled level (:mod:`levelset.kernels`) gives the energy, the potential and the
  transport's ``∇ρ`` of :func:`levelset.energy.bending_force` (the reference, whose
  variation ``tests/test_levelset_energy.py`` checks by finite differences) to
  round-off; with penalties folded into its factors, the potential is still the exact
  gradient of the total energy (finite differences here).
* The FFTs a step does, counted on the transform (``docs/levelset.md``, "Cost"): 24 for
  the complete level with the default filter and 20 without it, 1 for the transport,
  none for penalties; 34 for a coupled Navier–Stokes step; a reinitialization 17 more.
* The relaxation's ledger with its default upkeep (both constraints projected every
  step, the reinitialization scheduled) is the ledger without upkeep: the projection is
  booked as its work by the trapezoidal rule, so it adds nothing at the scheme's order.
"""

import math

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import make_fluid
from eulerian_vesicle.model.initial import velocity_field
from eulerian_vesicle.numerics import spectral as sp
from eulerian_vesicle.numerics.grid import Grid
from levelset.backend import LevelSetBackend
from levelset.energy import bending_force

from .conftest import random_smooth


class _Counting:
    """Wraps a transform and counts scalar FFTs (a batch of 3 counts 3)."""

    def __init__(self, inner):
        self.inner, self.count = inner, 0
        self.real_shape, self.spectral_shape, self.threads = (
            inner.real_shape,
            inner.spectral_shape,
            inner.threads,
        )

    def _tally(self, a):
        self.count += int(np.prod(a.shape[: a.ndim - 3]))

    def forward(self, a, out=None):
        self._tally(a)
        return self.inner.forward(a, out)

    def backward(self, a_hat, out=None, overwrite_input=False, normalized=True):
        self._tally(a_hat)
        return self.inner.backward(a_hat, out, overwrite_input, normalized)

    def empty_real(self, batch=()):
        return self.inner.empty_real(batch)

    def empty_spectral(self, batch=()):
        return self.inner.empty_spectral(batch)


@pytest.mark.parametrize("filter_", ["exponential", "none"])
@pytest.mark.parametrize("energy", ["localized", "all-levels"])
def test_compiled_level_is_the_reference_force(filter_, energy, transform_factory):
    """Energy, potential and ``∇ρ`` of a state equal :func:`bending_force`'s to round-off."""
    grid = Grid.cube(32)
    T = transform_factory(grid.shape)
    b = LevelSetBackend(grid, T, MembranePhysics(), filter=filter_, energy=energy)
    x, y, z = grid.coords
    s = b.initialize(shapes.spheroid(x, y, z, 1.3, 1.9))
    ref = bending_force(grid, T, s.rho_hat, b.params)
    assert s.bending_energy == pytest.approx(ref.energy, rel=1e-13)
    scale = np.abs(ref.potential).max()
    assert np.abs(s.potential - ref.potential).max() < 1e-12 * scale
    np.testing.assert_allclose(s.grad_rho, T.backward(sp.gradient(grid, s.rho_hat)), atol=1e-13)
    np.testing.assert_allclose(b.force(s), ref.force, atol=1e-12 * np.abs(ref.force).max())


def test_penalty_potential_is_the_exact_gradient_of_the_total_energy(transform_factory):
    """(E(ρ + s v) − E(ρ − s v))/2s → ⟨μ, v⟩ with both penalties folded into the factors.

    Richardson-extrapolated central differences (s = 1e-3, 5e-4), fixed targets away
    from the state's values so that both penalties push.
    """
    grid = Grid.cube(24)
    T = transform_factory(grid.shape)
    x, y, z = grid.coords
    probe = LevelSetBackend(grid, T, MembranePhysics())
    s0 = probe.initialize(shapes.spheroid(x, y, z, 1.3, 1.9))
    physics = MembranePhysics(
        area=ConstraintSpec("penalty", 0.95 * s0.area, 30.0),
        volume=ConstraintSpec("penalty", 1.05 * s0.volume, 50.0),
    )
    b = LevelSetBackend(grid, T, physics)
    s = b.from_indicator(s0.rho)
    v = random_smooth(grid, T, np.random.default_rng(7), kmax=3)
    v /= np.abs(v).max()

    def central(h):
        return (
            b.total_energy(b.from_indicator(s0.rho + h * v))
            - b.total_energy(b.from_indicator(s0.rho - h * v))
        ) / (2 * h)

    rate_fd = (4 * central(5e-4) - central(1e-3)) / 3
    rate = sp.inner(grid, s.potential, v)
    assert abs(b.energy(s)["area_penalty"]) > 1e-3 and abs(b.energy(s)["volume_penalty"]) > 1e-3
    assert rate_fd == pytest.approx(rate, rel=1e-7), (rate_fd, rate)


@pytest.mark.parametrize(
    "params, physics, expected",
    [
        ({}, MembranePhysics(), 25),
        ({"filter": "none"}, MembranePhysics(), 21),
        (
            {},
            MembranePhysics(
                area=ConstraintSpec("penalty", None, 10.0), volume=ConstraintSpec("penalty", None, 10.0)
            ),
            25,
        ),
    ],
)
def test_fft_count_of_a_step(params, physics, expected, transform_factory):
    """``force`` + ``advance``: the level 24 (20 unfiltered) + the transport 1; penalties 0."""
    grid = Grid.cube(16)
    T = _Counting(transform_factory(grid.shape))
    b = LevelSetBackend(grid, T, physics, reinitialize_every=0, **params)
    x, y, z = grid.coords
    u = velocity_field("extension", {"rate": 1.0}, grid)
    s = b.initialize(shapes.spheroid(x, y, z, 1.3, 1.9))
    for _ in range(3):
        s = b.advance(s, u, 1e-3)
    T.count = 0
    b.force(s)
    b.advance(s, u, 1e-3)
    assert T.count == expected


def test_fft_count_of_a_coupled_step_and_of_a_reinitialization(transform_factory):
    """Count a Navier–Stokes step with the level set: 34 FFTs (the fluid's 9).

    One that reinitializes costs 17 more (the energy before it 10, ``ρ`` and ``ρ̂`` 2,
    the history 5).
    """
    grid = Grid.cube(16)
    T = _Counting(transform_factory(grid.shape))
    b = LevelSetBackend(grid, T, MembranePhysics(), reinitialize_every=4, reinitialization_tolerance=0.0)
    fluid = make_fluid("navier-stokes", grid, T, 0.1)
    c = Coupling(fluid, b)
    x, y, z = grid.coords
    state = c.initial_state(
        fluid.initial_state(velocity_field("extension", {"rate": 1.0}, grid)),
        b.initialize(shapes.spheroid(x, y, z, 1.3, 1.9)),
    )
    counts = []
    for _ in range(4):
        T.count = 0
        state, _ = c.step(state, 1e-3)
        counts.append(T.count)
    assert counts[2] == 34  # the fluid's start (ETD2RK) costs more in step 1
    assert state.interface.reinitialized and counts[3] == 34 + 17


def _relaxation_residuals(dts, t_end, upkeep):
    from eulerian_vesicle.run.assembly import assemble
    from eulerian_vesicle.run.scene import load_scene

    fixed = [
        "grid.n=24",
        'fluid.model="navier-stokes"',
        "fluid.viscosity=1.0",
        'flow.kind="zero"',
        "numerics.planner=FFTW_ESTIMATE",
    ]
    if not upkeep:
        fixed += [
            'membrane.area.constraint="off"',
            'membrane.volume.constraint="off"',
            "levelset.reinitialize_every=0",
        ]
    out = []
    for dt in dts:
        a = assemble(
            load_scene("ellipsoid_relaxation", backend="levelset", overrides=[*fixed, f"time.dt={dt}"])
        )
        s = a.initial_state()
        ledger = a.new_ledger()
        rows = []
        for i in range(int(round(t_end / dt))):
            s, rec = a.coupling.step(s, dt, t_new=(i + 1) * dt)
            rows.append(ledger.add(rec))
        rows.append(ledger.add(a.coupling.record(s)))
        rows = [r for r in rows if r is not None]
        out.append(
            (max(abs(r.ledger_residual) for r in rows[2:]), sum(abs(r.upkeep_energy_change) for r in rows))
        )
    return out


def test_relaxation_ledger_with_its_default_upkeep_is_no_worse_than_without_it():
    """Compare the relaxation's ledger with its default upkeep and without any.

    The ellipsoid relaxation (ν = 1, 24³, to t = 0.04) with both multipliers (the area's
    tension in the force, both projected every step) and the reinitialization
    scheduled, against the same relaxation with no constraint and no upkeep at all.

    Measured, Δt = 4e-3, 2e-3, 1e-3: max|r| (after the start) 2.09e-4, 7.55e-5, 2.60e-5
    with upkeep (orders 1.47, 1.54; the projection booked 5.6e-5 in all: the tension
    keeps the area, so the projection corrects only what the step's lag leaves; it
    booked 1.8e-3 without the tension) against 3.03e-4, 1.05e-4, 3.49e-5 without.
    Booked exactly instead (``E(after) − E(before)``), the projection's residual is first
    order; a closest-point reinitialization every 5 steps (the old default) made it grow
    as Δt fell (9.3e-4, 4.9e-3, 8.6e-2): the tolerance skips those in a relaxation.
    """
    dts = (4e-3, 2e-3, 1e-3)
    on = _relaxation_residuals(dts, 0.04, True)
    off = _relaxation_residuals(dts, 0.04, False)
    for (r_on, booked), (r_off, _) in zip(on, off):
        assert booked > 0
        assert r_on <= 1.1 * r_off, (on, off)
    r = np.array([x for x, _ in on])
    orders = np.log2(r[:-1] / r[1:])
    assert np.all(orders > 1.4), orders
    assert math.isfinite(r[-1])
