"""The phase-field backend against numbers that come from physics .

* Constraints: multipliers hold ``S_ε`` and ``V`` (to round-off with the projection;
  without it the drift is the scheme's truncation error, second order); a penalty's
  constraint error is the equilibrium multiplier over the stiffness, ``μ*/M``.
* Energy law (2.18): ``G_ε`` (+ penalties) never increases without a fluid; with a
  fluid the ledger residual is the scheme's truncation error, ``O(Δt²)``.
* Equilibria: a prolate spheroid relaxes until ``ξ`` is constant across the
  interface; a sphere relaxes to the discrete equilibrium of its tanh profile, which
  is then a fixed point of ETD at any ``Δt``, with the fluid at rest to round-off
  (the force ``ξ∇φ`` is then a gradient).

Scaled units: with no fluid the dynamics depend on ``γt`` only, so ``γ = 1`` and the
steps are values of ``γΔt``.  Grids 24³–32³, ``ε = 2.5h``.
"""

import functools

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import make_fluid
from eulerian_vesicle.model.initial import velocity_field
from eulerian_vesicle.model.ledger import EnergyLedger
from eulerian_vesicle.numerics import spectral as sp
from eulerian_vesicle.numerics.grid import Grid
from phasefield import functional as pf
from phasefield.backend import MULTIPLIER_FEEDBACK_LIMIT, PhaseFieldBackend

#: The tests in this file measure the ETD2 scheme with the paper's volume functional
#: ``∫φ`` (their numbers are that scheme's); the default SAV scheme and the interface
#: volume functional are tested in ``tests/test_phasefield_sav.py``.
_etd2_backend = functools.partial(PhaseFieldBackend, scheme="etd2", volume_functional="bulk")

PROLATE = (1.2, 1.8)  # equatorial, polar semi-axes: reduced volume 0.96


def _physics(mode, area_stiffness=0.0, volume_stiffness=0.0):
    area = ConstraintSpec(mode, stiffness=area_stiffness if mode == "penalty" else 0.0)
    volume = ConstraintSpec(mode, stiffness=volume_stiffness if mode == "penalty" else 0.0)
    return MembranePhysics(area=area, volume=volume)


def _distance(grid, kind="prolate"):
    x, y, z = grid.coords
    d = shapes.spheroid(x, y, z, *PROLATE) if kind == "prolate" else shapes.sphere(x, y, z, 1.5)
    return np.broadcast_to(d, grid.shape).copy()


def _total_energy(backend, state):
    return sum(backend.energy(state).values())


@pytest.fixture(scope="module")
def grid32():
    """Return the 32³ grid on [−π, π)³ (ε = 2.5h = 0.49)."""
    return Grid.cube(32)


@pytest.fixture(scope="module")
def relaxed_prolate(grid32, transform_factory):
    """Return φ of the prolate spheroid after ``γt = 1`` of relaxation with both multipliers.

    This is off the fast initial layer of the tanh profile, so that short runs start on the
    slow dynamics.
    """
    T = transform_factory(grid32.shape)
    b = _etd2_backend(grid32, T, _physics("multipliers"), mobility=1.0)
    s = b.initialize(_distance(grid32))
    for _ in range(20):
        s = b.advance(s, None, 0.05)
    return s.phi.copy()


# --- (a) multipliers ------------------------------------------------------------------


def _weak_flow_run(
    grid, T, phi, mode, fluid, dt, t_end, projection=True, mobility=1e-2, stiffness=100.0, record=True
):
    """Run ``phi`` in the weak planar strain (rate 1, ν = 0.1) through :class:`Coupling`."""
    b = _etd2_backend(
        grid, T, _physics(mode, stiffness, stiffness), mobility=mobility, constraint_projection=projection
    )
    fl = make_fluid(fluid, grid, T, viscosity=0.1)
    fs = fl.initial_state(velocity_field("extension", {"rate": 1.0}, grid) if fluid != "none" else None)
    s = b.from_phase_field(phi, velocity=fs.u)
    c = Coupling(fl, b)
    state = c.initial_state(fs, s)
    ledger = EnergyLedger(fluid in ("navier-stokes", "stokes"), False)
    rows, levels = [], [s]
    for i in range(int(round(t_end / dt))):
        state, rec = c.step(state, dt, t_new=(i + 1) * dt)
        rows.append(ledger.add(rec))
        levels.append(state.interface)
    rows.append(ledger.add(c.record(state)))
    return b, state, [r for r in rows if r is not None], levels


@pytest.mark.parametrize("fluid", ["none", "navier-stokes"])
def test_multipliers_hold_area_and_volume(fluid, grid32, transform_factory, relaxed_prolate):
    """With the projection, S_ε and V hold to 1e-6 relative at every step, while the run changes the shape.

    Measured: ≤ 2e-15, the Newton tolerance is 1e-13; the run changes the shape (the
    bending energy moves by more than 1e-3 relative).
    """
    T = transform_factory(grid32.shape)
    b, state, rows, levels = _weak_flow_run(grid32, T, relaxed_prolate, "multipliers", fluid, 0.004, 0.128)
    a0, v0 = levels[0].terms.area, levels[0].terms.volume
    area_err = max(abs(s.terms.area / a0 - 1) for s in levels)
    vol_err = max(abs(s.terms.volume / v0 - 1) for s in levels)
    print(fluid, "max relative error of S_eps", area_err, "of V", vol_err)
    assert area_err < 1e-6 and vol_err < 1e-6
    assert area_err < 1e-12 and vol_err < 1e-12  # what the projection actually achieves
    if fluid != "none":
        g0, g1 = levels[0].terms.bending_energy, levels[-1].terms.bending_energy
        assert abs(g1 / g0 - 1) > 1e-3, (g0, g1)


def test_multiplier_drift_without_projection_is_second_order(grid32, transform_factory, relaxed_prolate):
    """Without the projection the multipliers hold dS_ε/dt = 0 only at each level: the drift is second order.

    The area drifts by the ETD2 truncation error, so halving Δt must divide the drift by 4
    (order 2: the velocity in the multipliers is extrapolated to the new level; using
    the old level's velocity would make it first order).  V is held to round-off: the
    mean mode of ETD2 is exact when ⟨ξ⟩ = 0 and ⟨u·∇φ⟩ = 0.

    Measured (NS, strain rate 1, γ = 0.01, t = 0.128): drift 3.82e-5, 9.56e-6, 2.39e-6 at
    Δt = 8e-3, 4e-3, 2e-3 (orders 2.00, 2.00).  With the one-step-lagged velocity of the
    previous version of the backend: 1.8e-4, 1.0e-4, 5.3e-5, 2.7e-5 at Δt = 8e-3 … 1e-3
    (orders 0.85, 0.93, 0.97).
    """
    T = transform_factory(grid32.shape)
    drift = []
    for dt in (0.008, 0.004, 0.002):
        b, state, rows, levels = _weak_flow_run(
            grid32, T, relaxed_prolate, "multipliers", "navier-stokes", dt, 0.128, projection=False
        )
        a0, v0 = levels[0].terms.area, levels[0].terms.volume
        drift.append(max(abs(s.terms.area / a0 - 1) for s in levels))
        assert max(abs(s.terms.volume / v0 - 1) for s in levels) < 1e-12
    drift = np.array(drift)
    orders = np.log2(drift[:-1] / drift[1:])
    print("area drift without projection", drift, "orders", orders)
    assert np.all(orders > 1.8), (drift, orders)
    assert drift[-1] < 1e-5


# --- (b) penalties --------------------------------------------------------------------


def test_penalty_error_is_multiplier_over_stiffness(grid32, transform_factory, relaxed_prolate):
    """Quasi-statically a penalty's slope is the multiplier it replaces, so the error falls like ``1/M``.

    ``M_A (S_ε − A0) → μ(t)`` and ``M_V (V − V0) → λ(t)`` of a multiplier run from the
    same φ, with an ``O(1/M)`` correction, so the constraint error falls like ``1/M``.

    Measured at γt = 0.02 (no fluid, M_A = M_V = M = 10, 40, 160; μ = −0.0624,
    λ = 0.0357): ``|S − A0|`` = 6.1e-3, 1.55e-3, 3.9e-4 and ``|V − V0|`` = 3.5e-3, 8.9e-4,
    2.2e-4 (slope −1 in log–log); ``|M (S − A0)/μ − 1|`` = 2.6e-2, 3.5e-3, 8.7e-4.
    """
    T = transform_factory(grid32.shape)
    dt, n = 1e-4, 200
    bm = _etd2_backend(grid32, T, _physics("multipliers"), mobility=1.0)
    sm = bm.from_phase_field(relaxed_prolate)
    for _ in range(n):
        sm = bm.advance(sm, None, dt)
    lam, mu = sm.volume_multiplier, sm.area_multiplier
    area_err, vol_err, slope_err_a, slope_err_v = [], [], [], []
    stiffnesses = (10.0, 40.0, 160.0)
    for m in stiffnesses:
        b = _etd2_backend(grid32, T, _physics("penalty", m, m), mobility=1.0)
        s = b.from_phase_field(relaxed_prolate)
        assert dt < b.max_stable_dt(s, None)
        for _ in range(n):
            s = b.advance(s, None, dt)
        # the constraint errors from the functionals of φ itself, not from the backend
        da = pf.area_functional(grid32, T, s.phi, b.params) - s.area_target
        dv = pf.volume_functional(grid32, s.phi, "bulk") - s.volume_target
        area_err.append(abs(da))
        vol_err.append(abs(dv))
        slope_err_a.append(abs(m * da / mu - 1))
        slope_err_v.append(abs(m * dv / lam - 1))
    area_err, vol_err = np.array(area_err), np.array(vol_err)
    print(
        "mu, lambda",
        mu,
        lam,
        "area errors",
        area_err,
        "volume errors",
        vol_err,
        "slope errors",
        slope_err_a,
        slope_err_v,
    )
    for errs in (area_err, vol_err):
        slopes = np.log(errs[:-1] / errs[1:]) / np.log(4.0)
        assert np.all(np.abs(slopes - 1) < 0.1), slopes
    assert slope_err_a[-1] < 0.05 and slope_err_v[-1] < 0.05
    assert slope_err_a[-1] < slope_err_a[0] / 8 and slope_err_v[-1] < slope_err_v[0] / 8


def test_penalty_energy_enters_the_ledger(grid32, transform_factory, relaxed_prolate):
    """The penalty energy ``(M/2)(X − X0)²`` is part of the ledger's energy, which closes only with it.

    The penalty energy is ``(M/2)(X − X0)²`` of the functionals of φ, it is part of
    the ledger's energy, and the ledger closes only with it: without a fluid
    ``dE/dt = −γ∫ξ²`` with ``E = G_ε + penalties``; the residual with the penalty
    energy left out is the penalty's power, orders of magnitude larger (measured:
    max residual 1.9e-4 with, 4.9e-2 without, dissipation 0.44; the residual is
    largest in the first steps, where the stiff modes of the large-step relaxed start
    adjust to the small step).
    """
    T = transform_factory(grid32.shape)
    m, dt = 10.0, 2.5e-5  # the penalty builds up over 1/(γ M ⟨S'²⟩) ≈ 3e-3: resolved
    b, state, rows, levels = _weak_flow_run(
        grid32, T, relaxed_prolate, "penalty", "none", dt, 0.005, mobility=1.0, stiffness=m
    )
    s = levels[-1]
    e = b.energy(s)
    area = pf.area_functional(grid32, T, s.phi, b.params)
    volume = pf.volume_functional(grid32, s.phi, "bulk")
    assert e["area_penalty"] == pytest.approx(0.5 * m * (area - s.area_target) ** 2, rel=1e-9)
    assert e["volume_penalty"] == pytest.approx(0.5 * m * (volume - s.volume_target) ** 2, rel=1e-9)
    assert rows[-1].interface_energy == pytest.approx(sum(e.values()), rel=1e-14)
    res = np.array([r.ledger_residual for r in rows[1:]])
    penalty = np.array([sum(v for k, v in b.energy(x).items() if k != "bending") for x in levels])
    res_without = res - np.diff(penalty)[1:] / dt  # the residual if the penalties were left out
    diss = max(r.interface_dissipation for r in rows)
    print(
        "max |residual| with penalties",
        np.abs(res).max(),
        "without",
        np.abs(res_without).max(),
        "dissipation",
        diss,
    )
    assert np.abs(res).max() < 1e-3 * diss
    assert np.abs(res_without).max() > 50 * np.abs(res).max()


# --- (c) energy decay without a fluid -------------------------------------------------

#: Largest ``γΔt`` at which G_ε decreases at every step from the tanh profile of the
#: prolate spheroid at 32³, ε = 2.5h (measured: monotone at 0.06, not at 0.07; the
#: first ETD2 step overshoots after the stiff initial layer).
LARGEST_MONOTONE_GAMMA_DT = 0.05


@pytest.mark.parametrize("gamma_dt", [0.001, 0.01, 0.03, LARGEST_MONOTONE_GAMMA_DT])
def test_bending_energy_decreases_at_every_step_with_multipliers(gamma_dt, grid32, transform_factory):
    """dG_ε/dt = −γ∫ξ² ≤ 0 (2.18 without a fluid): G_ε must not increase at any step.

    Up to the largest step claimed.  80 steps (γt up to 4: past the knee of the relaxation).
    """
    T = transform_factory(grid32.shape)
    b = _etd2_backend(grid32, T, _physics("multipliers"), mobility=1.0)
    s = b.initialize(_distance(grid32))
    energies = [s.terms.bending_energy]
    for _ in range(80):
        s = b.advance(s, None, gamma_dt)
        energies.append(s.terms.bending_energy)
    inc = np.diff(energies)
    print(gamma_dt, "largest increase", inc.max(), "decrease", energies[0] - energies[-1])
    assert np.all(inc <= 1e-12 * energies[0]), inc.max()
    assert energies[-1] < energies[0] - 0.1


@pytest.mark.parametrize("fraction", [0.1, 0.5, 1.0])
def test_energy_with_penalties_decreases_at_every_step(fraction, grid32, transform_factory):
    """G_ε + penalties never increases, at steps up to the backend's own bound ``½/(γ M_A ⟨S'²⟩)``.

    M_V = 1e4 would need ``Δt < 1/(γ M_V |Ω|) = 4e-7`` if the
    volume penalty were explicit; it is in the implicit symbol, so it sets no bound.
    """
    T = transform_factory(grid32.shape)
    b = _etd2_backend(grid32, T, _physics("penalty", 10.0, 1e4), mobility=1.0)
    s = b.initialize(_distance(grid32))
    dt = fraction * b.max_stable_dt(s, None)
    assert dt > 100 / (1.0 * 1e4 * grid32.volume)
    energies = [_total_energy(b, s)]
    for _ in range(80):
        s = b.advance(s, None, dt)
        energies.append(_total_energy(b, s))
    inc = np.diff(energies)
    print(fraction, dt, "largest increase", inc.max())
    assert np.all(inc <= 1e-12 * energies[0]), inc.max()
    assert energies[-1] < energies[0]


# --- (d) the ledger with a fluid ------------------------------------------------------


@pytest.mark.parametrize("mode", ["multipliers", "penalty"])
@pytest.mark.parametrize("fluid", ["navier-stokes", "stokes"])
def test_ledger_residual_is_second_order(fluid, mode, grid32, transform_factory, relaxed_prolate):
    """The ledger residual of d/dt (Ekin + G_ε [+ penalties]) = −ν∫|∇u|² − γ∫ξ² (2.18) is O(Δt²).

    The balance holds for the semi-discrete system exactly (G_h' is the exact gradient,
    ⟨ξ∇φ·u⟩ is the same sum for the fluid and the interface), so the ledger residual is the time-stepping
    error: O(Δt²) for the coupled ETD2/ETD3 step.  The ETD start step (exponential
    Euler, local error O(Δt²), residual O(Δt)) is reported separately.

    Scene: the relaxed prolate spheroid in a planar strain of rate 1, ν = 0.1,
    γ = 0.01, M = 100 (penalty), t = 0.064, Δt = 4e-3, 2e-3, 1e-3.  Measured (NS,
    multipliers): max|residual|/max dissipation = 7.6e-4, 1.9e-4, 4.7e-5 (orders 2.00,
    2.01); start step 2.0e-3, 9.2e-4, 4.4e-4 (orders 1.14, 1.08).  Penalty: 1.55e-4,
    3.8e-5, 9.3e-6.  Stokes: the same to three digits (the strain is weak).
    """
    T = transform_factory(grid32.shape)
    rest, start = [], []
    for dt in (0.004, 0.002, 0.001):
        b, state, rows, levels = _weak_flow_run(grid32, T, relaxed_prolate, mode, fluid, dt, 0.064)
        res = np.array([r.ledger_residual for r in rows])
        scale = max(r.viscous_dissipation + r.interface_dissipation for r in rows)
        start.append(abs(res[0]) / scale)
        rest.append(np.abs(res[1:]).max() / scale)
    rest, start = np.array(rest), np.array(start)
    orders = np.log2(rest[:-1] / rest[1:])
    start_orders = np.log2(start[:-1] / start[1:])
    print(fluid, mode, "residual / dissipation", rest, "orders", orders, "start step", start, start_orders)
    assert np.all(orders > 1.8), (rest, orders)
    assert np.all(start_orders > 0.8), (start, start_orders)
    assert rest[-1] < 1e-4


# --- (e) equilibria -------------------------------------------------------------------


def test_prolate_spheroid_relaxes_to_constant_chemical_potential(grid32, transform_factory):
    """With both multipliers and no fluid, the prolate spheroid relaxes to a stationary shape.

    ξ = G_ε' + λ + μS_ε' becomes constant across the interface.

    Measure (:meth:`PhaseFieldBackend.chemical_potential_spread`): the standard
    deviation of ξ weighted by |∇φ|² (the interface), divided by the same weighted size
    of G_ε' alone.  It starts at O(1) and must fall below 1e-4 (measured: 2.3e-5 after
    300 steps of γΔt = 0.05; it converges geometrically to the round-off floor ≈ 1e-12
    by γt = 35).  The energy ends below its initial value (7.144 → 6.2859), with area and
    volume held.
    """
    T = transform_factory(grid32.shape)
    b = _etd2_backend(grid32, T, _physics("multipliers"), mobility=1.0)
    s0 = b.initialize(_distance(grid32))
    spread0, scale0 = b.chemical_potential_spread(s0)
    s = s0
    for _ in range(300):
        s = b.advance(s, None, 0.05)
    spread, scale = b.chemical_potential_spread(s)
    print(
        "spread/scale initial",
        spread0 / scale0,
        "final",
        spread / scale,
        "G",
        s0.terms.bending_energy,
        "->",
        s.terms.bending_energy,
    )
    assert spread0 / scale0 > 0.1
    assert spread / scale < 1e-4
    assert s.terms.bending_energy < s0.terms.bending_energy - 0.5
    assert abs(s.terms.area / s0.terms.area - 1) < 1e-12
    assert abs(s.terms.volume / s0.terms.volume - 1) < 1e-12


def _zero_crossing_radius(grid, phi):
    """Return where φ = 0 on the positive x axis through the centre.

    Found from the exact Fourier interpolant of the line (band-limited in x).
    """
    n = grid.shape[0]
    line = phi[:, n // 2, n // 2]
    coef = np.fft.rfft(line)
    k = np.fft.rfftfreq(n, grid.spacing[0] / (2 * np.pi))
    x0 = grid.origin[0]

    def value(x):
        ph = np.exp(1j * k * (x - x0))
        w = np.full(k.size, 2.0)
        w[0] = 1.0
        w[-1] = 1.0
        return float(np.real(np.sum(w * coef * ph)) / n)

    a, b = 1.0, 2.0
    for _ in range(60):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if value(mid) > 0 else (a, mid)
    return 0.5 * (a + b)


def _relax_sphere(grid, T, fluid, dt, steps):
    """Relax the tanh sphere (R = 1.5) under both multipliers, γ = 1, in a fluid at rest.

    ``fluid = 'none'``: no fluid.  Returns the first and last states, max|u| over the
    run and the per-step changes of φ.
    """
    b = _etd2_backend(grid, T, _physics("multipliers"), mobility=1.0)
    fl = make_fluid(fluid, grid, T, viscosity=1.0)
    fs = fl.initial_state(None)
    s = b.initialize(_distance(grid, "sphere"), velocity=fs.u)
    c = Coupling(fl, b)
    state = c.initial_state(fs, s)
    umax, changes = 0.0, []
    for _ in range(steps):
        new, _rec = c.step(state, dt)
        changes.append(float(np.abs(new.interface.phi - state.interface.phi).max()))
        if new.fluid.u is not None:
            umax = max(umax, float(np.abs(new.fluid.u).max()))
        state = new
    return b, s, state, umax, changes


def test_sphere_relaxes_to_a_fixed_point_of_etd(grid32, transform_factory):
    """A sphere under both multipliers relaxes to a fixed point of ETD at a large step.

    The step is γΔt = 0.05: ``|c|Δt ≈ 4e3`` at the largest wavenumber.

    The tanh profile is not the discrete equilibrium: it relaxes to it, by
    max|Δφ| = 0.027 at 32³, ε = 2.5h (a profile correction of relative size
    ``O((ε/R)²)``), while the zero level stays put: it moves by 0.0014 = 0.007h
    (asserted: < 0.02h; the zero crossing on the x axis from the Fourier interpolant,
    which itself reads 1.49976 for the exact R = 1.5 because the periodic tanh has a
    seam at the box faces).  The equilibrium has ξ constant (spread < 1e-9), so it is a
    fixed point of ETD at *every* Δt (``c y + N(y) = 0`` makes ``y⁺ = y``): the states
    reached with γΔt = 0.05 and 0.02 agree to 1e-9 (measured 3e-14), and once there φ
    changes by round-off per step.
    """
    T = transform_factory(grid32.shape)
    b, s0, state, _, changes = _relax_sphere(grid32, T, "none", 0.05, 240)
    _, _, state_fine, _, _ = _relax_sphere(grid32, T, "none", 0.02, 600)
    phi0, phi = s0.phi, state.interface.phi
    r0, r1 = _zero_crossing_radius(grid32, phi0), _zero_crossing_radius(grid32, phi)
    spread, scale = b.chemical_potential_spread(state.interface)
    print(
        "max|phi - phi0|",
        np.abs(phi - phi0).max(),
        "radius",
        r0,
        "->",
        r1,
        "last change",
        changes[-1],
        "fixed point at two steps",
        np.abs(phi - state_fine.interface.phi).max(),
        "spread",
        spread / scale,
    )
    assert abs(r0 - 1.5) < 1e-3
    assert abs(r1 - r0) < 0.02 * grid32.spacing[0]
    assert np.abs(phi - phi0).max() < 0.05
    assert spread / scale < 1e-9
    assert max(changes[-20:]) < 1e-13
    assert np.abs(phi - state_fine.interface.phi).max() < 1e-9


@pytest.mark.parametrize("fluid", ["stokes", "navier-stokes"])
def test_sphere_keeps_the_fluid_at_rest(fluid, grid32, transform_factory):
    """The same relaxation in a fluid at rest keeps the fluid at rest.

    At the equilibrium the force
    ξ∇φ = ∇(ξφ) is a gradient, which the Leray projection removes: max|u| ends at
    round-off (asserted < 1e-12; measured 8e-16).  During the relaxation the transient ξ
    is radial except for the box seams, so the force is a gradient up to them: the
    spurious velocity stays below 1e-2 (measured 1.5e-3 at 32³; it does not shrink with
    N at fixed ε/h, since the seam is in the initial field, not in the discretization),
    and the fluid does not disturb the fixed point.
    """
    T = transform_factory(grid32.shape)
    b, s0, state, umax, changes = _relax_sphere(grid32, T, fluid, 0.05, 240)
    u_end = float(np.abs(state.fluid.u).max())
    print(fluid, "umax over the run", umax, "u at the end", u_end, "last change", changes[-1])
    assert u_end < 1e-12
    assert umax < 1e-2
    assert max(changes[-20:]) < 1e-13


# --- (f) checkpoints ------------------------------------------------------------------


def test_checkpoint_round_trip_continues_identically(grid32, transform_factory, relaxed_prolate):
    """``from_arrays(to_arrays(s))`` mid-run continues as the uninterrupted run to round-off.

    The round trip carries the ETD2 history, multiplier velocity history and all
    (φ̂ is recomputed from φ).
    """
    T = transform_factory(grid32.shape)
    b = _etd2_backend(grid32, T, _physics("multipliers"), mobility=1e-2)
    fl = make_fluid("navier-stokes", grid32, T, viscosity=0.1)
    fs = fl.initial_state(velocity_field("extension", {"rate": 1.0}, grid32))
    c = Coupling(fl, b)
    state = c.initial_state(fs, b.from_phase_field(relaxed_prolate, velocity=fs.u))
    for _ in range(3):
        state, _ = c.step(state, 0.004)
    arrays = {k: np.array(v) for k, v in b.to_arrays(state.interface).items()}
    restored = b.from_arrays(arrays)
    assert restored.velocity_prev is not None and restored.history
    branch = c.initial_state(state.fluid, restored)
    for _ in range(4):
        state, rec_a = c.step(state, 0.004)
        branch, rec_b = c.step(branch, 0.004)
    diff = np.abs(state.interface.phi - branch.interface.phi).max()
    udiff = np.abs(state.fluid.u - branch.fluid.u).max() / np.abs(state.fluid.u).max()
    print("phi difference after 4 steps", diff, "u", udiff)
    assert diff < 1e-12 and udiff < 1e-12
    assert rec_a.interface_energy_total == pytest.approx(rec_b.interface_energy_total, rel=1e-12)
    assert state.interface.area_multiplier == pytest.approx(
        branch.interface.area_multiplier, rel=1e-9, abs=1e-12
    )


# --- FFT counts and the multiplier–flow bound -----------------------------------------


def stays_bounded(coupling, state, dt, steps=300, growth=100.0):
    """Whether ``max|u|`` stays below ``growth`` times its initial value for ``steps`` steps."""
    u0 = float(np.abs(state.fluid.u).max())
    with np.errstate(all="ignore"):
        for _ in range(steps):
            state, _ = coupling.step(state, dt)
            if not np.abs(state.fluid.u).max() < growth * u0:
                return False
    return True


class _CountingTransform:
    def __init__(self, inner):
        self.inner, self.calls = inner, 0
        self.real_shape, self.spectral_shape, self.threads = (
            inner.real_shape,
            inner.spectral_shape,
            inner.threads,
        )

    def forward(self, a, out=None):
        self.calls += 1 if a.ndim == 3 else a.shape[0]
        return self.inner.forward(a, out)

    def backward(self, a_hat, out=None, overwrite_input=False, **kw):
        self.calls += 1 if a_hat.ndim == 3 else a_hat.shape[0]
        return self.inner.backward(a_hat, out, overwrite_input, **kw)

    def empty_real(self, batch=()):
        return self.inner.empty_real(batch)

    def empty_spectral(self, batch=()):
        return self.inner.empty_spectral(batch)


@pytest.mark.parametrize(
    "with_flow, mode, expected", [(False, "penalty", 5), (True, "penalty", 8), (True, "multipliers", 11)]
)
def test_fft_count_per_step(with_flow, mode, expected, transform_factory):
    """The documented FFT counts per step hold.

    1 (explicit term) + 1 (new φ) + 3 (functional) + 3 (∇φ,
    with a flow) + 3 (projection: ``Δφ`` and the directions ``F[V']``, ``F[S_ε']``; the
    Newton iterations take none, however many the step needs).
    """
    grid = Grid.cube(16)
    T = _CountingTransform(transform_factory(grid.shape))
    b = _etd2_backend(grid, T, _physics(mode, 1.0, 1.0), mobility=1e-2)
    u = velocity_field("extension", {"rate": 1.0}, grid) if with_flow else None
    s = b.initialize(_distance(grid), velocity=u)
    s = b.advance(s, u, 1e-3)
    T.calls = 0
    s = b.advance(s, u, 1e-3)
    assert T.calls == expected


def test_lagged_multiplier_feedback_bound():
    """The stability limit quoted for the extrapolated multiplier–flow feedback is ``ΛΔt < 0.2755``.

    The fluid's ETD3 (AB3 weights) on ``u' = −Λ m`` with ``m^n = 2u^{n−1} − u^{n−2}`` is
    stable for ``ΛΔt < 0.2755`` (ETD2's AB2 weights: 0.40).
    """

    def max_root(z, weights):
        c = np.zeros(2 + len(weights) + 1)
        c[0], c[1] = 1.0, -1.0
        for j, b in enumerate(weights):  # z b_j (2 ζ^{-1-j} − ζ^{-2-j}) after ζ^{n+1} normalization
            c[2 + j] += 2 * z * b
            c[3 + j] -= z * b
        return max(abs(np.roots(np.trim_zeros(c, "b"))))

    ab3, ab2 = (23 / 12, -16 / 12, 5 / 12), (1.5, -0.5)
    assert max_root(0.995 * MULTIPLIER_FEEDBACK_LIMIT, ab3) < 1 + 1e-9
    assert max_root(1.01 * MULTIPLIER_FEEDBACK_LIMIT, ab3) > 1 + 1e-5
    assert max_root(0.995 * 0.40, ab2) < 1 + 1e-9 < max_root(1.01 * 0.40, ab2)


@pytest.mark.parametrize("factor, stable", [(0.8, True), (1.3, False)])
def test_multiplier_feedback_threshold_is_where_the_run_goes_unstable(
    factor, stable, grid32, transform_factory, relaxed_prolate
):
    """A coupled run at 0.8 and 1.3 times the predicted limit is bounded below it, unbounded above it.

    A coupled run (Stokes, ETD3, γ = 1e-4, both multipliers) at ΛΔt = 0.8 and 1.3 times
    the predicted limit, Λ = ‖P(S'∇φ)‖²/(γ(⟨S'²⟩ − ⟨S'⟩²/|Ω|)) measured on the state:
    bounded over 300 steps below it, unbounded within 300 steps above it (measured: at
    ΛΔt = 0.25 bounded, at 0.30 blown up at step 280, at 0.35 at step 95).
    """
    T = transform_factory(grid32.shape)
    gamma = 1e-4
    b = _etd2_backend(grid32, T, _physics("multipliers"), mobility=gamma)
    s0 = b.from_phase_field(relaxed_prolate)
    sp_ = s0.terms.area_variation
    var = sp.inner(grid32, sp_, sp_) - float(sp.integral(grid32, sp_)) ** 2 / grid32.volume
    rate = b.tension_coupling(s0) / (gamma * var)
    dt = factor * MULTIPLIER_FEEDBACK_LIMIT / rate
    fl = make_fluid("stokes", grid32, T, viscosity=0.1)
    fs = fl.initial_state(velocity_field("extension", {"rate": 0.1}, grid32))
    c = Coupling(fl, b)
    s_init = b.from_phase_field(relaxed_prolate, velocity=fs.u)
    # the backend's own bound is 0.8 of the same limit (the advective one is far larger)
    assert b.max_stable_dt(s_init, fs.u) == pytest.approx(0.8 * MULTIPLIER_FEEDBACK_LIMIT / rate, rel=1e-6)
    bounded = stays_bounded(c, c.initial_state(fs, s_init), dt)
    print("Lambda", rate, "dt", dt, "bounded", bounded)
    assert bounded is stable
