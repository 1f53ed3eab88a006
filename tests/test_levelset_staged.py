"""The coupled ETDRK4 step with the level set (``time.scheme = "etdrk4"``).

The level set's transport has the zero symbol, so its stages are the classical RK4's; at
each stage the force is that of the stage's level and the transport uses the stage's
velocity (``Coupling._staged_step``).  What is asserted, on a prolate spheroid (1.2, 1.8)
in the 3D Taylor–Green flow (ν = 0.1, 24³) to t = 0.2:

* without held constraints, ρ and u converge at fourth order (measured 4.1, 3.9 and 4.1,
  4.1 over Δt = 0.02 → 0.005 against Δt = 0.0025) and the ledger residual too (3.6e-6,
  1.9e-7, 1.1e-8 of the peak viscous dissipation);
* with both constraints held (projected after the step) and the area's tension in the
  force, the ledger still closes at fourth order (5.0e-5, 2.8e-6, 1.6e-7: rates 4.2, 4.1)
  because each upkeep is booked as an exact jump plus the tension's work integrated by
  the stages (``LevelSetBackend.finish_stages``); the trapezoid booking of the Jacobi
  step gave 1.8e-2, 1.5e-2, 9.7e-3 here;
* the FFTs of a step are those derived in docs/levelset.md ("Stages");
* a CFL above the Jacobi step's 0.2303 is accepted with the level set in the staged step.
"""

from __future__ import annotations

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


def test_staged_level_set_is_fourth_order(transform_factory):
    T = transform_factory((N, N, N))
    c, ref, _ = _run(T, "off", 0.0025)
    assert c._staged
    errors, residuals = [], []
    for dt in (0.02, 0.01, 0.005):
        _, s, residual = _run(T, "off", dt)
        errors.append((np.sqrt(np.mean((s.interface.rho - ref.interface.rho) ** 2)),
                       np.sqrt(np.mean((s.fluid.u - ref.fluid.u) ** 2))))
        residuals.append(residual)
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > 3.5), (errors, rates)
    ledger_rates = np.log2(np.array(residuals[:-1]) / np.array(residuals[1:]))
    assert np.all(ledger_rates > 3.5), (residuals, ledger_rates)


def test_staged_ledger_closes_at_fourth_order_with_held_constraints(transform_factory):
    T = transform_factory((N, N, N))
    residuals = []
    for dt in (0.02, 0.01, 0.005):
        _, s, residual = _run(T, "multipliers", dt)
        residuals.append(residual)
    assert s.interface.tension != 0.0  # the tension is in the force
    assert s.interface.projection_energy_change != 0.0  # and the projection acted
    rates = np.log2(np.array(residuals[:-1]) / np.array(residuals[1:]))
    assert np.all(rates > 3.5), (residuals, rates)
    assert residuals[-1] < 1e-6


@pytest.mark.parametrize("mode, expected", [("off", 136), ("multipliers", 200)])
def test_staged_step_fft_count(mode, expected, transform_factory):
    """Count the FFTs of one staged step (docs/levelset.md, "Stages")."""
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
