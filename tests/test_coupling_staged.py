"""The coupled ETDRK4 step (``time.scheme = "etdrk4"`` with the phase field's ETD scheme).

* Convergence over a refinement: the phase field and the velocity converge at third
  order (measured 2.9–3.0; the fluid alone is fourth order, ``tests/test_fluid.py`` —
  Cox & Matthews' ETDRK4 loses an order on the phase field's stiff remainder, the stiff
  order reduction of Hochbruck & Ostermann, SIAM J. Numer. Anal. 43, 2005), with
  multipliers, penalties and no constraints.
* The staged step agrees with the Jacobi step (ETD3 fluid, ETD2 interface: a different
  scheme) at small steps, and stays bounded at a step where the Jacobi step blows up.
* The force and the transport are evaluated at the stages: the FFT count says so.
"""

from __future__ import annotations

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import FluidModel, make_fluid
from eulerian_vesicle.model.initial import velocity_field
from eulerian_vesicle.numerics.grid import Grid
from phasefield.backend import PhaseFieldBackend

T_END = 0.4


def _system(transform, mode, scheme, n=32):
    g = Grid.cube(n)
    spec = ConstraintSpec(mode, stiffness=10.0 if mode == "penalty" else 0.0)
    b = PhaseFieldBackend(g, transform, MembranePhysics(area=spec, volume=spec), mobility=0.01, scheme="etd2")
    fluid = make_fluid(FluidModel.NAVIER_STOKES, g, transform, 0.1, scheme=scheme)
    fs = fluid.initial_state(velocity_field("taylor-green", {"amplitude": 1.0}, g))
    d = np.broadcast_to(shapes.spheroid(*g.coords, 1.2, 1.8), g.shape).copy()
    c = Coupling(fluid, b, None)
    return c, c.initial_state(fs, b.initialize(d, 0.0, velocity=fs.u))


def _run(transform, mode, scheme, dt):
    c, s = _system(transform, mode, scheme)
    for _ in range(round(T_END / dt)):
        s, _ = c.step(s, dt)
    return c, s


@pytest.mark.parametrize("mode", ["off", "penalty", "multipliers"])
def test_staged_step_is_third_order(mode, transform_factory):
    T = transform_factory((32, 32, 32))
    c, ref = _run(T, mode, "etdrk4", 0.0025)
    assert c._staged
    errs = []
    for dt in (0.02, 0.01, 0.005):
        _, s = _run(T, mode, "etdrk4", dt)
        errs.append((np.sqrt(np.mean((s.interface.phi - ref.interface.phi) ** 2)),
                     np.sqrt(np.mean((s.fluid.u - ref.fluid.u) ** 2))))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 2.6), (errs, rates)


def test_staged_step_agrees_with_the_jacobi_step_and_outlasts_it(transform_factory):
    """At Δt = 0.0025 the two schemes agree to the Jacobi step's own error; at 0.02 only the staged one holds.

    The Jacobi step's φ moves by 4e-5 when its Δt halves, measured; at Δt = 0.02 the Jacobi step
    blows up (φ ~ 1e7 by t = 0.4) and the staged step's φ stays within 1e-4 of its
    small-step solution.
    """
    T = transform_factory((32, 32, 32))
    _, jacobi = _run(T, "penalty", "etd3", 0.0025)
    _, jacobi_fine = _run(T, "penalty", "etd3", 0.00125)
    _, staged = _run(T, "penalty", "etdrk4", 0.0025)
    jacobi_error = np.sqrt(np.mean((jacobi.interface.phi - jacobi_fine.interface.phi) ** 2))
    gap = np.sqrt(np.mean((staged.interface.phi - jacobi_fine.interface.phi) ** 2))
    assert gap < 2.0 * jacobi_error, (gap, jacobi_error)
    with np.errstate(all="ignore"):
        _, blown = _run(T, "penalty", "etd3", 0.02)
    assert not np.all(np.abs(blown.interface.phi) < 10.0)
    _, large = _run(T, "penalty", "etdrk4", 0.02)
    assert np.sqrt(np.mean((large.interface.phi - staged.interface.phi) ** 2)) < 1e-4


def test_force_and_transport_are_evaluated_at_the_stages(transform_factory):
    """Count the FFTs of one staged step with penalties and a flow: 68 in all (the Jacobi step: 9 + 11).

    The fluid's ETDRK4 36; the membrane's rate at each of 4 stages 1 each, each of the
    3 stage states 7 (φ 1, the functionals 3, ∇φ 3), the new level 7: 32.
    """
    from tests.test_phasefield_backend import _CountingTransform

    grid = Grid.cube(16)
    T = _CountingTransform(transform_factory(grid.shape))
    c, s = _system(T, "penalty", "etdrk4", n=16)
    s, _ = c.step(s, 1e-3)
    T.calls = 0
    c.step(s, 1e-3)
    assert T.calls == 68


def test_cfl_limit_of_the_composition_is_enforced():
    """``time.scheme = "etdrk4"`` lifts the CFL cap to RK4's 0.9003 only where the stages advect the membrane.

    Only where the membrane is advected by the same stages; with the phase field's SAV step (its own
    Adams–Bashforth-3 transport) a CFL above 0.2303 is refused at assembly, naming the key.
    """
    from eulerian_vesicle.model.backend import BackendConfigError
    from eulerian_vesicle.run.assembly import assemble
    from eulerian_vesicle.run.scene import load_scene

    base = ["grid.n=24", 'time.scheme="etdrk4"', "time.cfl=0.8"]
    with pytest.raises(BackendConfigError, match="time.cfl"):
        assemble(load_scene("disc_in_jet_outflow", overrides=base))
    a = assemble(load_scene("disc_in_jet_outflow", overrides=[*base, 'phasefield.scheme="etd2"']))
    assert a.coupling.cfl_limit() == pytest.approx(2 * np.sqrt(2) / np.pi)


def test_ledger_closes_at_the_scheme_order(transform_factory):
    """The ledger books a staged step with the stages' own quadrature of the rates.

    The quadrature is ETDRK4's weights (1, 2, 2, 1)/6, the scheme applied to ``E' = −D``: its residual,
    relative to the peak dissipation, falls at the scheme's order (measured 9.5e-3,
    1.3e-3, 1.3e-4 over Δt = 0.01 → 0.0025: rates 2.8, 3.4); the trapezoid of the two
    levels, which the ledger uses for one-stage steps, gives 0.19, 0.075, 0.024 here.
    """
    import dataclasses

    from eulerian_vesicle.model.ledger import EnergyLedger

    T = transform_factory((32, 32, 32))
    worst = {"stages": [], "trapezoid": []}
    for dt in (0.01, 0.005, 0.0025):
        for quadrature in worst:
            c, s = _system(T, "penalty", "etdrk4")
            ledger = EnergyLedger(True, False)
            rows = []
            for _ in range(round(T_END / dt)):
                s, rec = c.step(s, dt)
                if quadrature == "trapezoid":
                    rec = dataclasses.replace(rec, step_rates=None)
                rows.append(ledger.add(rec))
            rows = [r for r in rows if r is not None]
            scale = max(r.viscous_dissipation + r.interface_dissipation for r in rows)
            worst[quadrature].append(max(abs(r.ledger_residual) for r in rows) / scale)
    rates = np.log2(np.array(worst["stages"][:-1]) / np.array(worst["stages"][1:]))
    assert np.all(rates > 2.6), (worst, rates)
    assert worst["stages"][-1] < 0.05 * worst["trapezoid"][-1]
