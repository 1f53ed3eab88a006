"""The energy-stable coupled step (``time.coupling = "energy-stable"``, ``docs/coupling.md``).

* The fluid's half is backward Euler in the viscosity with the exchanged terms scaled
  by ``Q``: checked against a textbook IMEX step written here with ``numpy.fft``.
* The modified total energy ``E_kin + Ẽ + (S/2)(Q² − 1)`` is non-increasing at every
  step for steps up to 100× the largest at which the Jacobi coupling keeps the energy
  monotone (``γΔt = 0.03`` at 32³, measured below: it rises at 0.04 and 0.1), with
  multipliers and with penalties, at 32³, 64³ (the oblate Helfrich start) and 128³
  (slow).
* It converges at first order to the Jacobi coupling's small-step solution (a different
  scheme: ETD3 fluid, Adams–Bashforth transport).
"""

from __future__ import annotations

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import BackendConfigError, ConstraintSpec, MembranePhysics
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import FluidModel, make_fluid
from eulerian_vesicle.model.initial import initial_distance, velocity_field
from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.run.scene import SceneError, load_scene, parse_scene
from phasefield.backend import PhaseFieldBackend

#: Largest ``γΔt`` (γ = 1, ν = 0.1) at which the Jacobi coupling keeps the total energy
#: non-increasing over 30 steps of the 32³ prolate relaxing in a fluid at rest, with
#: multipliers: monotone at 0.03, rising at 0.04 (+0.007) and 0.1 (+0.10) — asserted in
#: :func:`test_jacobi_coupling_is_not_energy_stable`.
JACOBI_MONOTONE_LIMIT = 0.03


def _physics(mode):
    spec = ConstraintSpec(mode, stiffness=100.0 if mode == "penalty" else 0.0)
    return MembranePhysics(area=spec, volume=spec)


def _system(n, transform_factory, mode="multipliers", scheme="energy-stable", shape=None, flow=0.0, nu=0.1):
    g = Grid.cube(n)
    T = transform_factory(g.shape)
    b = PhaseFieldBackend(g, T, _physics(mode), mobility=1.0)
    fluid = make_fluid(FluidModel.NAVIER_STOKES, g, T, nu)
    u0 = velocity_field("taylor-green", {"amplitude": flow}, g) if flow else None
    fs = fluid.initial_state(u0)
    d = (
        shape(g)
        if shape is not None
        else np.broadcast_to(shapes.spheroid(*g.coords, 1.2, 1.8), g.shape).copy()
    )
    c = Coupling(fluid, b, None, scheme=scheme)
    return c, c.initial_state(fs, b.initialize(d, 0.0, velocity=fs.u))


def _energies(c, state, dt, steps):
    """Return the modified total energy and ``Q`` at every level.

    The modified total energy is kinetic + every interface term, the auxiliary ones included.
    """
    totals, qs = [], []
    for _ in range(steps):
        state, rec = c.step(state, dt)
        totals.append(rec.kinetic_energy + rec.interface_energy_total)
        qs.append(state.exchange)
    rec = c.record(state)
    totals.append(rec.kinetic_energy + rec.interface_energy_total)
    return np.array(totals), np.array(qs), state


def test_fluid_half_is_the_textbook_imex_step(transform_factory):
    """``exchange_prepare``/``exchange_finish`` at ``Q`` equal the backward-Euler IMEX step.

    The step is ``(1 + νk²Δt)û⁺ = û + QΔt P M F[u×ω + f]``, written here with numpy.fft, and
    ``fixed + Q slope = Δt⟨u⁺, u×ω + f⟩``.
    """
    g = Grid.cube(16)
    T = transform_factory(g.shape)
    nu, dt, q = 0.05, 0.07, 0.8
    fluid = make_fluid(FluidModel.NAVIER_STOKES, g, T, nu)
    x, y, z = g.coords
    u0 = velocity_field("taylor-green", {"amplitude": 1.0}, g) + np.stack(
        [np.sin(y + 2 * z) + 0 * x, 0.5 * np.cos(3 * x) + 0 * y + 0 * z, np.sin(x - y) + 0 * z])
    state = fluid.initial_state(u0)
    force = np.stack([np.cos(x + y) + 0 * z, np.sin(2 * z) + 0 * x * y, np.cos(x) * np.sin(y) + 0 * z])
    prep = fluid.exchange_prepare(state, force, force, dt)
    new = fluid.exchange_finish(state, prep, q, dt)

    # textbook: numpy.fft, explicit arrays
    kx = np.fft.fftfreq(16, 1 / 16)
    kz = np.fft.rfftfreq(16, 1 / 16)
    KX, KY, KZ = np.meshgrid(kx, kx, kz, indexing="ij")
    k = np.stack([KX, KY, KZ])
    k2 = (k**2).sum(0)
    keep = (np.abs(KX) < 16 / 3) & (np.abs(KY) < 16 / 3) & (np.abs(KZ) < 16 / 3)
    u_hat = np.fft.rfftn(state.u, axes=(1, 2, 3))
    w_hat = 1j * np.cross(k, u_hat, axis=0)
    w = np.fft.irfftn(w_hat, s=(16,) * 3, axes=(1, 2, 3))
    n_hat = np.fft.rfftn(np.cross(state.u, w, axis=0) + force, axes=(1, 2, 3)) * keep
    with np.errstate(invalid="ignore", divide="ignore"):
        proj = n_hat - k * np.where(k2 > 0, (k * n_hat).sum(0) / np.where(k2 > 0, k2, 1), 0)
    expect_hat = (u_hat + q * dt * proj) / (1 + nu * dt * k2)
    expect = np.fft.irfftn(expect_hat, s=(16,) * 3, axes=(1, 2, 3))
    assert np.max(np.abs(new.u - expect)) < 1e-12 * np.max(np.abs(expect))
    power = dt * np.sum(new.u * (np.cross(state.u, w, axis=0) + force)) * g.cell_volume
    assert prep.fixed + q * prep.slope == pytest.approx(power, rel=1e-10, abs=1e-12)
    assert prep.slope >= 0


def test_jacobi_coupling_is_not_energy_stable(transform_factory):
    """The Jacobi coupling's total energy is monotone at ``JACOBI_MONOTONE_LIMIT`` and rises at 0.04 and 0.1.

    This is the reference the 100× is counted from.
    """
    rises = {}
    for dt in (JACOBI_MONOTONE_LIMIT, 0.04, 0.1):
        c, s = _system(32, transform_factory, scheme="jacobi")
        totals, _, _ = _energies(c, s, dt, 30)
        rises[dt] = np.diff(totals).max()
    assert rises[JACOBI_MONOTONE_LIMIT] < 0
    assert rises[0.04] > 1e-3 and rises[0.1] > 1e-2, rises


@pytest.mark.parametrize("mode", ["multipliers", "penalty"])
@pytest.mark.parametrize("factor", [1.0, 10.0, 100.0])
@pytest.mark.parametrize("flow", [0.0, 1.0])
def test_modified_energy_never_increases_at_32(mode, factor, flow, transform_factory):
    """Every step lowers the modified energy at 32³.

    32³, 30 steps at 1×, 10×, 100× the Jacobi limit, from rest and from a Taylor–Green flow.
    """
    c, s = _system(32, transform_factory, mode=mode, flow=flow)
    totals, qs, _ = _energies(c, s, factor * JACOBI_MONOTONE_LIMIT, 30)
    assert np.all(np.isfinite(totals))
    assert np.all(np.diff(totals) <= 1e-12 * abs(totals[0])), np.diff(totals).max()
    assert np.all(qs > 0) and np.all(qs <= 1.0 + 1e-12)


def _oblate(g):
    return initial_distance("helfrich", {"branch": "oblate", "reduced_volume": 0.7, "area": 18.0956}, g)


def test_oblate_start_at_64_is_energy_stable(transform_factory):
    """The oblate v = 0.7 Helfrich start at 64³ is monotone at 10× and 100× the 32³ Jacobi limit.

    With multipliers; on this start ETD2 alone blows up at γΔt = 0.02.
    """
    for factor in (10.0, 100.0):
        c, s = _system(64, transform_factory, shape=_oblate, flow=0.5)
        totals, _, _ = _energies(c, s, factor * JACOBI_MONOTONE_LIMIT, 8)
        assert np.all(np.diff(totals) <= 1e-12 * abs(totals[0])), (factor, np.diff(totals).max())


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["multipliers", "penalty"])
def test_modified_energy_never_increases_at_128(mode, transform_factory):
    c, s = _system(128, transform_factory, mode=mode, shape=_oblate, flow=0.5)
    totals, _, _ = _energies(c, s, 100.0 * JACOBI_MONOTONE_LIMIT, 6)
    assert np.all(np.diff(totals) <= 1e-12 * abs(totals[0])), np.diff(totals).max()


def test_first_order_against_the_jacobi_coupling(transform_factory):
    """The energy-stable coupling is first order against the Jacobi coupling.

    To t = 0.16 in a Taylor–Green flow: the error of φ and of the kinetic energy
    against a Jacobi run at Δt = 1.25e-4 halves with Δt (rate ≥ 0.85; measured 0.88–0.95
    over Δt = 0.01 → 0.0025, 0.76–0.86 from 0.02), and at these steps
    the relaxation keeps ``Q`` at 1.
    """
    t_end = 0.16
    c, s = _system(32, transform_factory, scheme="jacobi", flow=1.0)
    ref_dt = 1.25e-4
    for _ in range(round(t_end / ref_dt)):
        s, _ = c.step(s, ref_dt)
    ref_phi, ref_ke = s.interface.phi.copy(), c.record(s).kinetic_energy
    errors, gaps = [], []
    for dt in (0.01, 0.005, 0.0025):
        c, s = _system(32, transform_factory, flow=1.0)
        for _ in range(round(t_end / dt)):
            s, _ = c.step(s, dt)
        errors.append((np.sqrt(np.mean((s.interface.phi - ref_phi) ** 2)),
                       abs(c.record(s).kinetic_energy - ref_ke) / ref_ke))
        gaps.append(1.0 - s.exchange)
    errors = np.array(errors)
    rates = np.log2(errors[:-1] / errors[1:])
    assert np.all(rates >= 0.85), (errors, rates)
    assert all(0 <= gap <= 1e-3 for gap in gaps), gaps  # measured: 0 (the relaxation restores Q = 1)


def _doc(**time):
    return {
        "name": "t", "grid": {"n": 16}, "time": {"t_end": 0.1, "dt": 0.01, **time},
        "fluid": {"model": "navier-stokes", "viscosity": 0.1},
        "shape": {"kind": "sphere", "radius": 1.0}, "backend": {"name": "phasefield"},
    }


def test_scene_key_is_validated():
    """``time.coupling`` takes the named schemes.

    "energy-stable" needs a fluid that the membrane moves and a backend with the
    exchange step; it lifts the ETD3 CFL cap.
    """
    assert parse_scene(_doc(coupling="energy-stable")).time.coupling == "energy-stable"
    assert parse_scene(_doc()).time.coupling == "jacobi"
    with pytest.raises(SceneError, match="time.coupling"):
        parse_scene(_doc(coupling="implicit"))
    doc = _doc(coupling="energy-stable")
    doc["fluid"] = {"model": "none"}
    with pytest.raises(SceneError, match="nothing to exchange"):
        parse_scene(doc)
    doc = _doc(coupling="energy-stable", cfl=1.5)
    del doc["time"]["dt"]
    assert parse_scene(doc).time.cfl == 1.5
    doc = _doc(cfl=1.5)
    del doc["time"]["dt"]
    with pytest.raises(SceneError, match="energy-stable"):
        parse_scene(doc)


def test_level_set_has_no_exchange_step(transform_factory):
    from levelset.backend import LevelSetBackend

    g = Grid.cube(16)
    T = transform_factory(g.shape)
    b = LevelSetBackend(g, T, _physics("off"))
    with pytest.raises(BackendConfigError, match="time.coupling"):
        Coupling(make_fluid(FluidModel.NAVIER_STOKES, g, T, 0.1), b, None, scheme="energy-stable")


def test_exchange_bound_keeps_q_at_one_on_the_jet():
    """Stepped at the coupling's own bounds, ``Q`` stays 1 on the paper's jet at 24³.

    The jet is a thin interface carried fast: the exchanged powers miss
    each other at first order with a large constant.  Stepped at the coupling's own
    bounds (``exchange`` included) ``Q`` stays 1; at a fixed step 4× the exchange bound
    the step is still energy-stable but ``Q`` falls — the bound is where accuracy ends.
    """
    from eulerian_vesicle.run.assembly import assemble

    scene = load_scene(
        "disc_in_jet_outflow", overrides=["grid.n=24", 'time.coupling="energy-stable"', "time.cfl=0.2"]
    )
    a = assemble(scene)
    c, s = a.coupling, a.initial_state()
    while s.t < 0.006:
        bounds = c.step_bounds(s, 0.2)
        s, _ = c.step(s, min(bounds.values()))
    assert s.exchange == 1.0
    limited = bounds["exchange"] < bounds["advection"]
    assert limited, bounds  # by then the exchange, not advection, sets the step
    fixed = 4.0 * bounds["exchange"]
    drifting = s
    for _ in range(40):
        drifting, _ = c.step(drifting, fixed)
    assert drifting.exchange < 1.0 - 1e-3
