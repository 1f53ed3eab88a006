"""The coupled ETDRK4 step with the level set (``time.scheme = "etdrk4"``).

The level set's transport has the zero symbol, so its stages are the classical RK4's; at
each stage the force is that of the stage's level and the transport uses the stage's
velocity (``Coupling._staged_step``).  What is asserted, on a prolate spheroid (1.2, 1.8)
in the 3D Taylor–Green flow (ν = 0.1, 24³) to t = 0.2:

* without held constraints, ρ and u converge at fourth order (measured 4.1, 3.9 and 4.1,
  4.1 over Δt = 0.02 → 0.005 against Δt = 0.0025) and the ledger residual too (3.6e-6,
  1.9e-7, 1.1e-8 of the peak viscous dissipation);
* with both constraints held and the area's tension in the force, the stages carry the
  constraints' source (``LevelSetBackend.stage_rate``) and ρ, u converge at fourth order
  too (ρ: 7.0e-8, 4.2e-9, 2.4e-10; rates 4.1, 4.1; u 4.0, 4.1).  With the projection
  after the step alone they converged at first order (1.1, 1.5), as the Jacobi step's do
  (1.2, 1.6 at Δt = 0.005 → 0.00125);
* the ledger closes at fourth order there (2.9e-6, 1.6e-7, 9.2e-9): each upkeep is booked
  as an exact jump plus the constraints' work integrated by the stages
  (``LevelSetBackend.finish_stages``); the Jacobi step's trapezoid booking, used here,
  gave 1.8e-2, 1.5e-2, 9.7e-3;
* the FFTs of a step are those derived in docs/levelset.md ("Stages");
* a CFL above the Jacobi step's 0.2303 is accepted with the level set in the staged step.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import FluidModel, make_fluid
from eulerian_vesicle.model.initial import velocity_field
from eulerian_vesicle.model.ledger import EnergyLedger
from eulerian_vesicle.numerics.grid import Grid
from levelset.backend import LevelSetBackend

T_END = 0.2
N = 24


def _system(transform, mode, scheme="etdrk4", n=N):
    g = Grid.cube(n)
    spec = ConstraintSpec(mode)
    b = LevelSetBackend(g, transform, MembranePhysics(area=spec, volume=spec), reinitialize_every=0)
    fluid = make_fluid(FluidModel.NAVIER_STOKES, g, transform, 0.1, scheme=scheme)
    fs = fluid.initial_state(velocity_field("taylor-green", {"amplitude": 1.0}, g))
    d = np.broadcast_to(shapes.spheroid(*g.coords, 1.2, 1.8), g.shape).copy()
    c = Coupling(fluid, b, None)
    return c, c.initial_state(fs, b.initialize(d, 0.0))


def _run(transform, mode, dt):
    """Run to ``T_END``; return the coupling, the last state and max|ledger residual| ÷ peak dissipation."""
    c, s = _system(transform, mode)
    ledger, rows = EnergyLedger(True, False), []
    for _ in range(round(T_END / dt)):
        s, rec = c.step(s, dt)
        row = ledger.add(rec)
        if row is not None:
            rows.append(row)
    scale = max(r.viscous_dissipation for r in rows)
    return c, s, max(abs(r.ledger_residual) for r in rows) / scale


def _refinement(transform, mode):
    """Run Δt = 0.02, 0.01, 0.005 against Δt = 0.0025; return the last run's state and the rates.

    The rates are those of the rms errors of (ρ, u) and of the ledger residual.
    """
    c, ref, _ = _run(transform, mode, 0.0025)
    assert c._staged
    errors, residuals = [], []
    for dt in (0.02, 0.01, 0.005):
        _, s, residual = _run(transform, mode, dt)
        errors.append((np.sqrt(np.mean((s.interface.rho - ref.interface.rho) ** 2)),
                       np.sqrt(np.mean((s.fluid.u - ref.fluid.u) ** 2))))
        residuals.append(residual)
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    ledger_rates = np.log2(np.array(residuals[:-1]) / np.array(residuals[1:]))
    return s, errors, rates, residuals, ledger_rates


def test_staged_level_set_is_fourth_order(transform_factory):
    _, errors, rates, residuals, ledger_rates = _refinement(transform_factory((N, N, N)), "off")
    assert np.all(rates > 3.5), (errors, rates)
    assert np.all(ledger_rates > 3.5), (residuals, ledger_rates)


def test_staged_step_with_held_constraints_is_fourth_order(transform_factory):
    """Both constraints held, the tension in the force: ρ, u and the ledger converge at fourth order."""
    s, errors, rates, residuals, ledger_rates = _refinement(transform_factory((N, N, N)), "multipliers")
    assert s.interface.tension != 0.0  # the tension is in the force
    assert s.interface.projection_energy_change != 0.0  # and the upkeep booked work
    assert np.all(rates > 3.5), (errors, rates)
    assert np.all(ledger_rates > 3.5), (residuals, ledger_rates)
    assert residuals[-1] < 1e-6
    # the area and the volume are held to the projection's tolerance
    assert abs(s.interface.area / s.interface.area_target - 1) < 1e-10
    assert abs(s.interface.volume / s.interface.volume_target - 1) < 1e-10


@pytest.mark.parametrize("mode, expected", [("off", 136), ("multipliers", 198)])
def test_staged_step_fft_count(mode, expected, transform_factory):
    """Count the FFTs of one staged step (docs/levelset.md, "Stages").

    The fluid's ETDRK4 36, the 4 stage rates 1 each, and 4 complete levels (3 stages,
    the new level) 24 each: 136.  Both constraints held with the tension: each level
    adds the tension's 11 and the source's rows 2 (``w``, ``|∇Sρ|_δ``; ``μ̂_A`` is the
    tension's), and the projection's exact booking 10 (``E`` before it; its first
    evaluation reuses that geometry); at this step the stages hold the constraints to
    the projection's tolerance, so it takes no Newton step: 36 + 4 + 4·37 + 10 = 198.
    """
    from tests.test_phasefield_backend import _CountingTransform

    T = _CountingTransform(transform_factory((16, 16, 16)))
    c, s = _system(T, mode, n=16)
    s, _ = c.step(s, 1e-3)
    T.calls = 0
    c.step(s, 1e-3)
    assert T.calls == expected


def test_staged_step_lifts_the_cfl_cap_for_the_level_set():
    """With ``time.scheme = "etdrk4"`` the level set is advected by the stages: CFL up to RK4's 0.9003."""
    from eulerian_vesicle.run.assembly import assemble
    from eulerian_vesicle.run.scene import load_scene

    a = assemble(load_scene("disc_in_jet_outflow", overrides=[
        "grid.n=24", 'backend.name="levelset"', 'time.scheme="etdrk4"', "time.cfl=0.8"]))
    assert a.coupling._staged
    assert a.coupling.cfl_limit() == pytest.approx(2 * np.sqrt(2) / np.pi)


@pytest.mark.parametrize("mode", ["off", "multipliers"])
def test_staged_level_set_resumes_bit_for_bit(mode, transform_factory):
    """A level written and read back (the checkpoint's arrays) steps on exactly as the original.

    Above the unstabilized bound, so that the level's coupling filter (made with the
    staged constant) is not the identity and must come back as it was.
    """
    T = transform_factory((16, 16, 16))
    c, s = _system(T, mode, n=16)
    b = c.backend
    dt = 2.0 * b.staged_max_stable_dt(s.interface, np.zeros((3, 16, 16, 16))) / 3.0
    for _ in range(3):
        s, _ = c.step(s, dt)
    assert s.interface.coupling_filter[0] > 0  # the filter acts
    restored = b.from_arrays({k: np.array(v) for k, v in b.to_arrays(s.interface).items()})
    assert restored.coupling_filter == s.interface.coupling_filter
    a, _ = c.step(s, dt)
    r, _ = c.step(dataclasses.replace(s, interface=restored), dt)
    assert np.array_equal(a.interface.rho_hat, r.interface.rho_hat)
    assert np.array_equal(a.fluid.u_hat, r.fluid.u_hat)


def test_staged_relaxation_is_stable_at_its_bound():
    """The ellipsoid relaxation (Navier–Stokes, ν = 1, both constraints held), 24³, at the staged bound.

    The staged bound there is 0.209, 3.9 times the Jacobi step's uncapped one (measured
    largest stable step 1.53, ``benchmarks/bench_levelset.py --stability --scheme
    etdrk4``): 40 steps (to t = 8.4) stay bounded, the energy falls and the area stays
    on its target.
    """
    from eulerian_vesicle.run.assembly import assemble
    from eulerian_vesicle.run.scene import load_scene

    a = assemble(load_scene("ellipsoid_relaxation", backend="levelset", overrides=[
        "grid.n=24", 'fluid.model="navier-stokes"', "fluid.viscosity=1.0", 'flow.kind="zero"',
        'time.scheme="etdrk4"']))
    assert a.coupling._staged
    s = a.initial_state()
    e0 = a.backend.energy(s.interface)["bending"]
    dt = a.backend.staged_max_stable_dt(s.interface, np.zeros((3, 24, 24, 24)))
    assert 0.1 < dt < 1.53
    energies = []
    for _ in range(40):
        s, rec = a.coupling.step(s, dt)
        assert np.isfinite(rec.kinetic_energy) and rec.kinetic_energy < 1e-2
        energies.append(rec.interface_energy["bending"])
    assert energies[-1] < e0
    assert abs(s.interface.area / s.interface.area_target - 1) < 1e-10


@pytest.mark.parametrize("mode", ["off", "multipliers"])
def test_finishing_in_an_outflow_zone_is_absorb_after_finish_bit_for_bit(transform_factory, mode):
    """``finish_stages_in_zone`` skips the unabsorbed level's potential and changes nothing else.

    Against ``absorb(finish_stages(...))`` and the energy change the coupling used to
    book between them, on a staged step's combined ``ρ̂`` (constraints off, and both held
    by the projection with the tension).
    """
    from eulerian_vesicle.model.outflow import OutflowZone

    c, s = _system(transform_factory((N, N, N)), mode)
    b, g = c.backend, c.fluid.grid
    dt = 0.01
    zone = OutflowZone.build(g, "z", 0.6, 5000.0, 3000.0, None)
    for _ in range(2):
        s, _ = c.step(s, dt)
    y = b.spectral_unknown(s.interface) * (1.0 + 1e-3)  # a combined ρ̂ near the level
    u = s.fluid.u
    for level in (s.interface, dataclasses.replace(s.interface, steps=s.interface.steps + 1)):
        ref = b.finish_stages(level, y, s.t + dt, u, dt, constraint_work=0.25)
        before = b.total_energy(ref)
        ref = b.absorb(ref, zone.retention(dt))
        got, absorbed = b.finish_stages_in_zone(level, y, s.t + dt, u, dt, zone.retention(dt),
                                                constraint_work=0.25)
        assert absorbed == b.total_energy(ref) - before
        np.testing.assert_array_equal(got.rho_hat, ref.rho_hat)
        np.testing.assert_array_equal(got.potential, ref.potential)
        assert (got.upkeep, got.reinitialized, got.tension) == (ref.upkeep, ref.reinitialized, ref.tension)
        assert got.coupling_filter == ref.coupling_filter
