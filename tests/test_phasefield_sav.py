"""The phase field's default scheme (relaxed SAV) and volume functional (``∫ g(φ)``).

* Energy stability at every step: the modified energy ``Ẽ`` is non-increasing by
  construction (``phasefield/sav.py``), and so is the true ``G_ε`` (+ penalties) at steps
  100× the largest step at which ETD2 keeps ``G_ε`` monotone (``γΔt = 0.06`` at 32³,
  ``phasefield/backend.py``), with multipliers and with penalties, and from the oblate
  start on which ETD2 blows up at ``γΔt = 0.02`` (64³).
* The volume of the zero level: the paper's ``∫φ`` with a multiplier shifts the bulk
  phases by ``δ ≈ −λ c0 ε³/4`` and leaks enclosed volume through the box; ``∫ g(φ)``
  with ``g'(±1) = 0`` leaves the bulk at ``±1``.  Measured on the marching-cubes mesh of
  the zero level (not the backend's own functional).
* Order: SAV is first order in time, against an ETD2 run at a 16× smaller step (a
  different scheme, second order) as the reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from eulerian_vesicle.analysis import measure_surface
from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import make_fluid
from eulerian_vesicle.model.initial import velocity_field
from eulerian_vesicle.numerics.grid import Grid
from phasefield.backend import MULTIPLIER_FEEDBACK_LIMIT_SAV, PhaseFieldBackend

#: Largest ``γΔt`` at which ETD2 (σ = 1) keeps ``G_ε`` non-increasing on the 32³ prolate
#: relaxation (``docs/phasefield.md``, "The phase-field backend's steps").
ETD2_MONOTONE_LIMIT = 0.06


def _physics(mode, stiffness=0.0):
    spec = ConstraintSpec(mode, stiffness=stiffness if mode == "penalty" else 0.0)
    return MembranePhysics(area=spec, volume=spec)


def _spheroid(grid, a, c):
    return np.broadcast_to(shapes.spheroid(*grid.coords, a, c), grid.shape).copy()


@pytest.fixture(scope="module")
def grid32():
    """Return the 32³ grid on [−π, π)³ (ε = 2.5h = 0.49)."""
    return Grid.cube(32)


@pytest.mark.parametrize("mode, stiffness", [("multipliers", 0.0), ("penalty", 100.0), ("penalty", 1e4)])
@pytest.mark.parametrize("factor", [1.0, 10.0, 100.0])
def test_energy_never_increases_at_any_step(mode, stiffness, factor, grid32, transform_factory):
    """Energy falls at every step, at steps up to 100× the ETD2 limit.

    ``Ẽ`` falls at every step for ``γΔt`` up to 100× the ETD2 limit (a prolate spheroid
    relaxing with no fluid, 40 steps), and so does the true ``G_ε + P`` with multipliers
    and with a moderate penalty.  A stiff penalty (``M = 1e4``) is where the guarantee is
    the modified energy's only: the linearized constraint value the scheme carries drifts
    from the true one at second order, and ``(M/2)(X − X0)²`` of the true one can rise
    (measured: +0.14 in the first step at ``γΔt = 0.06``); the difference is the
    ``sav_auxiliary`` energy term, booked in the ledger.
    """
    T = transform_factory(grid32.shape)
    b = PhaseFieldBackend(grid32, T, _physics(mode, stiffness), mobility=1.0)
    s = b.initialize(_spheroid(grid32, 1.2, 1.8))
    assert b.max_stable_dt(s, None) == float("inf")
    dt = factor * ETD2_MONOTONE_LIMIT
    modified, true = [sum(b.energy(s).values())], [s.terms.bending_energy]
    for _ in range(40):
        s = b.advance(s, None, dt)
        e = b.energy(s)
        modified.append(sum(e.values()))
        true.append(sum(v for k, v in e.items() if k != "sav_auxiliary"))
    assert np.all(np.isfinite(modified))
    scale = 1e-12 * modified[0]
    assert np.all(np.diff(modified) <= scale), np.diff(modified).max()
    if stiffness < 1e4:
        assert np.all(np.diff(true) <= scale), np.diff(true).max()
        assert true[-1] < true[0] - 0.1


def test_oblate_start_that_breaks_etd2_relaxes_monotonically(transform_factory):
    """The oblate start that ETD2 loses relaxes monotonically with SAV.

    The oblate start of reduced volume ≈ 0.7 at 64³ (ε = 2.5h), both multipliers: ETD2
    at ``γΔt = 0.02`` loses the surface within 10 steps; SAV decreases ``G_ε`` at every step
    at ``γΔt = 0.02`` and at 100× that, and holds the mesh volume and area (5 steps).
    """
    grid = Grid.cube(64)
    T = transform_factory(grid.shape)
    d = _spheroid(grid, 2.4, 0.75)
    etd = PhaseFieldBackend(grid, T, _physics("multipliers"), mobility=1e-2, scheme="etd2")
    s = etd.initialize(d)
    for _ in range(10):
        s = etd.advance(s, None, 2.0)
    assert not (np.isfinite(s.terms.bending_energy) and s.terms.bending_energy < 31.2)
    b = PhaseFieldBackend(grid, T, _physics("multipliers"), mobility=1e-2)
    for gamma_dt in (0.02, 2.0):
        s = b.initialize(d)
        m0 = measure_surface(s.phi, grid.spacing, grid.origin)
        energies = [s.terms.bending_energy]
        for _ in range(5):
            s = b.advance(s, None, gamma_dt / b.mobility)
            energies.append(s.terms.bending_energy)
        assert np.all(np.diff(energies) < 0), energies
        m = measure_surface(s.phi, grid.spacing, grid.origin)
        assert abs(m.volume / m0.volume - 1) < 5e-3 and abs(m.area / m0.area - 1) < 1e-2


def test_interface_volume_functional_does_not_shift_the_bulk(grid32, transform_factory):
    """The interface volume functional leaves the bulk phases in place.

    With a volume multiplier λ ≠ 0 the bulk functional ``∫φ`` shifts both bulk phases
    by ``δ ≈ −λ c0 ε³/4`` (c0 = 8√2/3), which the box turns into enclosed volume; the
    interface functional leaves the far field at ``−1`` (20× less shift, although its
    multiplier is 15× larger) and the mesh volume leaks
    less (prolate relaxation at 32³, γt = 5).
    """
    T = transform_factory(grid32.shape)
    d = _spheroid(grid32, 1.2, 1.8)
    corner = (0, 0, 0)  # the box corner, 3.6 from the vesicle: bulk
    drift, shift = {}, {}
    for kind in ("bulk", "interface"):
        b = PhaseFieldBackend(grid32, T, _physics("multipliers"), mobility=1.0, volume_functional=kind)
        s = b.initialize(d)
        v0 = measure_surface(s.phi, grid32.spacing, grid32.origin).volume
        for _ in range(50):
            s = b.advance(s, None, 0.1)
        drift[kind] = measure_surface(s.phi, grid32.spacing, grid32.origin).volume / v0 - 1
        shift[kind] = float(s.phi[corner] + 1.0)
        lam = s.volume_multiplier
        if kind == "bulk":
            eps = b.interface_width
            predicted = -lam * (8 * np.sqrt(2) / 3) * eps**3 / 4
            assert shift[kind] == pytest.approx(predicted, rel=0.1)
    print("mesh volume drift", drift, "bulk shift", shift)
    # measured: bulk shift −4.0e-3 (predicted −4.1e-3), interface 8.2e-5
    # measured: mesh volume +4.1 % (bulk), +2.6 % (interface) at this very diffuse 32³
    # (ε = 0.49 against R0 ≈ 1.5): the rest is the profile's own relaxation, O(ε³); at
    # 64³ over γt = 10 the interface functional's drift is 2e-4 against 1.2e-2 (bulk)
    assert abs(drift["interface"]) < 0.7 * abs(drift["bulk"])
    assert abs(shift["interface"]) < 0.05 * abs(shift["bulk"])


def test_sav_is_first_order_against_an_etd2_reference(grid32, transform_factory):
    """SAV is first order in time.

    ``G_ε(γt = 0.4)`` of the prolate relaxation: error against ETD2 at
    ``γΔt = 6.25e-4`` halves with the step (observed order in [0.8, 1.3]; measured 0.77,
    0.86 from 10 steps, pre-asymptotic).
    """
    T = transform_factory(grid32.shape)
    d = _spheroid(grid32, 1.2, 1.8)
    t_end = 0.4
    ref = PhaseFieldBackend(grid32, T, _physics("multipliers"), mobility=1.0, scheme="etd2")
    s = ref.initialize(d)
    for _ in range(640):
        s = ref.advance(s, None, t_end / 640)
    g_ref = s.terms.bending_energy
    errors = []
    for steps in (20, 40, 80):
        b = PhaseFieldBackend(grid32, T, _physics("multipliers"), mobility=1.0)
        s = b.initialize(d)
        for _ in range(steps):
            s = b.advance(s, None, t_end / steps)
        errors.append(abs(s.terms.bending_energy - g_ref))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print("errors", errors, "orders", orders)
    assert np.all((orders > 0.8) & (orders < 1.3)), orders


def test_sav_checkpoint_round_trip_with_a_flow(grid32, transform_factory):
    """A checkpoint keeps ``r``, ``C`` and the transport history.

    ``to_arrays``/``from_arrays`` round-trip them, and the restored run continues as the
    uninterrupted one to round-off.
    """
    T = transform_factory(grid32.shape)
    b = PhaseFieldBackend(grid32, T, _physics("multipliers"), mobility=1e-2)
    fl = make_fluid("navier-stokes", grid32, T, viscosity=0.1)
    fs = fl.initial_state(velocity_field("extension", {"rate": 1.0}, grid32))
    c = Coupling(fl, b)
    state = c.initial_state(fs, b.initialize(_spheroid(grid32, 1.2, 1.8), velocity=fs.u))
    for _ in range(3):
        state, _ = c.step(state, 0.004)
    arrays = {k: np.array(v) for k, v in b.to_arrays(state.interface).items()}
    restored = b.from_arrays(arrays)
    assert len(restored.transport_history) == 2 and restored.sav_r == state.interface.sav_r
    branch = c.initial_state(state.fluid, restored)
    for _ in range(4):
        state, _ = c.step(state, 0.004)
        branch, _ = c.step(branch, 0.004)
    assert np.abs(state.interface.phi - branch.interface.phi).max() < 1e-12
    assert state.interface.sav_r == pytest.approx(branch.interface.sav_r, rel=1e-13)


def test_sav_multiplier_feedback_limit_is_the_root_of_its_recurrence():
    """The quoted limit of the lagged tension–flow feedback for SAV.

    The multiplier of level n solves the constraint for the step's AB3 transport,
    ``m^n = Σ b_j u^{n−1−j}``, and the fluid's AB3 weights act on it:
    ``u^{n+1} = u^n − z Σ_j b_j m^{n−j}`` is stable exactly for ``z < 0.2543``.
    """
    b = np.array([23 / 12, -16 / 12, 5 / 12])

    def max_root(z):
        return max(abs(np.roots(np.concatenate([[1.0, -1.0], z * np.convolve(b, b)]))))

    assert max_root(0.995 * MULTIPLIER_FEEDBACK_LIMIT_SAV) < 1 + 1e-9
    assert max_root(1.01 * MULTIPLIER_FEEDBACK_LIMIT_SAV) > 1 + 1e-5


@pytest.mark.parametrize("factor, stable", [(0.8, True), (1.3, False)])
def test_sav_multiplier_feedback_bound_is_where_the_run_goes_unstable(
    factor, stable, grid32, transform_factory
):
    """A coupled run at 0.8× and 1.3× the predicted feedback limit.

    Stokes (ν = 0.1), γ = 1e-4, both multipliers, the prolate relaxed for γt = 1; ``Λ``
    measured on the state with the interface volume functional's ``V'``.  Bounded over
    300 steps below the limit, unbounded above it (measured threshold between 1.1× and
    1.15×); ``max_stable_dt`` reports 0.8× the limit.
    """
    from eulerian_vesicle.numerics import spectral as sp

    T = transform_factory(grid32.shape)
    pre = PhaseFieldBackend(grid32, T, _physics("multipliers"), mobility=1.0)
    s = pre.initialize(_spheroid(grid32, 1.2, 1.8))
    for _ in range(20):
        s = pre.advance(s, None, 0.05)
    gamma = 1e-4
    b = PhaseFieldBackend(grid32, T, _physics("multipliers"), mobility=gamma)
    s0 = b.from_phase_field(s.phi)
    spv, vp = s0.terms.area_variation, s0.terms.volume_variation
    var = sp.inner(grid32, spv, spv) - sp.inner(grid32, vp, spv) ** 2 / sp.inner(grid32, vp, vp)
    rate = b.tension_coupling(s0) / (gamma * var)
    dt = factor * MULTIPLIER_FEEDBACK_LIMIT_SAV / rate
    fl = make_fluid("stokes", grid32, T, viscosity=0.1)
    fs = fl.initial_state(velocity_field("extension", {"rate": 0.1}, grid32))
    c = Coupling(fl, b)
    s_init = b.from_phase_field(s.phi, velocity=fs.u)
    expected = 0.8 * MULTIPLIER_FEEDBACK_LIMIT_SAV / rate
    assert b.max_stable_dt(s_init, fs.u) == pytest.approx(expected, rel=1e-6)
    from tests.test_phasefield_backend import stays_bounded

    assert stays_bounded(c, c.initial_state(fs, s_init), dt) is stable


@pytest.mark.slow
@pytest.mark.parametrize("n", [96, 128])
def test_energy_never_increases_on_fine_grids(n, transform_factory):
    """The oblate start at 96³ and 128³ (ε = 2.5h), γΔt = 0.02 and 2: ``G_ε`` falls at every step.

    The step bound of ETD2 shrinks with ε (it loses this start at 64³ already at γΔt = 0.02
    and keeps ``G_ε`` monotone only below ≈ 3e-5 there); SAV's does not exist.  8 steps.
    """
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    b = PhaseFieldBackend(grid, T, _physics("multipliers"), mobility=1e-2)
    d = _spheroid(grid, 2.4, 0.75)
    for gamma_dt in (0.02, 2.0):
        s = b.initialize(d)
        energies = [sum(b.energy(s).values())]
        for _ in range(8):
            s = b.advance(s, None, gamma_dt / b.mobility)
            energies.append(sum(b.energy(s).values()))
        assert np.all(np.diff(energies) < 0), energies
        assert abs(s.sav_gap) < 1e-9 * energies[0]


@pytest.mark.parametrize("fluid", ["none", "stokes"])
def test_sav_ledger_residual_is_first_order(fluid, grid32, transform_factory):
    """The energy ledger closes at the SAV scheme's order: max|residual| ∝ Δt.

    The prolate relaxed for γt = 1, both multipliers, γ = 1e-2; with ``fluid = "stokes"``
    in a weak planar strain (rate 1, ν = 0.1); t = 0.064, Δt = 4e-3, 2e-3, 1e-3.  The
    residual is ``(E⁺ − E − U)/Δt + ½(D + D⁺)`` of the modified energy (``sav_auxiliary``
    included), relative to the largest dissipation.  Measured: 1.7e-3, 8.7e-4, 4.4e-4
    (no fluid; orders 1.00, 1.00) and 2.8e-2, 1.4e-2, 7.0e-3 (Stokes; 1.02, 1.01).
    """
    from eulerian_vesicle.model.ledger import EnergyLedger

    T = transform_factory(grid32.shape)
    pre = PhaseFieldBackend(grid32, T, _physics("multipliers"), mobility=1.0)
    s = pre.initialize(_spheroid(grid32, 1.2, 1.8))
    for _ in range(20):
        s = pre.advance(s, None, 0.05)
    phi = s.phi.copy()
    worst = []
    for dt in (0.004, 0.002, 0.001):
        b = PhaseFieldBackend(grid32, T, _physics("multipliers"), mobility=1e-2)
        fl = make_fluid(fluid, grid32, T, viscosity=0.1)
        fs = fl.initial_state(velocity_field("extension", {"rate": 1.0}, grid32) if fluid != "none" else None)
        c = Coupling(fl, b)
        state = c.initial_state(fs, b.from_phase_field(phi, velocity=fs.u))
        ledger = EnergyLedger(fluid == "stokes", False)
        rows = []
        for i in range(int(round(0.064 / dt))):
            state, rec = c.step(state, dt, t_new=(i + 1) * dt)
            rows.append(ledger.add(rec))
        rows.append(ledger.add(c.record(state)))
        rows = [r for r in rows if r is not None]
        scale = max(r.viscous_dissipation + r.interface_dissipation for r in rows)
        worst.append(max(abs(r.ledger_residual) for r in rows) / scale)
    worst = np.array(worst)
    orders = np.log2(worst[:-1] / worst[1:])
    print(fluid, "residual / dissipation", worst, "orders", orders)
    assert np.all((orders > 0.8) & (orders < 1.5)), (worst, orders)
    assert worst[-1] < 0.05


@pytest.mark.parametrize(
    "with_flow, mode, expected", [(False, "penalty", 7), (True, "penalty", 11), (True, "multipliers", 14)]
)
def test_sav_fft_count_per_step(with_flow, mode, expected, transform_factory):
    """The documented FFT counts of an SAV step (``docs/phasefield.md``).

    ``b`` 1 (``F[G'] − Lφ̂``, the quadratic part subtracted in Fourier space), one per
    held constraint (2), ``φ⁺`` 1, the functional at the new level 3 (7); with a flow the
    transport 1 and ``∇φ⁺`` 3 (11); the projection of multiplier-held constraints 3 more
    (``Δφ`` before the correction and the two directions ``F[V']``, ``F[S_ε']``; its
    Newton iterations take none, and its functional at the corrected level replaces the
    plain one) (14; 17 when each Newton iteration cost the functional's 4).  ``∇φ⁺`` is
    computed on its first use (the force, the next transport), so the step is counted
    with the force of its new level.
    """
    from tests.test_phasefield_backend import _CountingTransform

    grid = Grid.cube(16)
    T = _CountingTransform(transform_factory(grid.shape))
    b = PhaseFieldBackend(grid, T, _physics(mode, 1.0), mobility=1e-2)
    u = velocity_field("extension", {"rate": 1.0}, grid) if with_flow else None
    s = b.initialize(_spheroid(grid, 1.2, 1.8), velocity=u)
    s = b.advance(s, u, 1e-3)
    T.calls = 0
    s = b.advance(s, u, 1e-3)
    if with_flow:
        b.force(s)
    assert T.calls == expected


@pytest.mark.parametrize("directions", [1, 2, 3])
@pytest.mark.parametrize("transport", ["none", "jacobi", "exchange"])
def test_compiled_solve_equals_the_numpy_solve(directions, transport):
    """The two compiled passes of the SAV solve give the numpy formulation's step to round-off.

    The passes (``phasefield/_sav_kernels.py``) give the numpy formulation's step to
    round-off, for 1–3 directions (``b`` and up to two constraints, one of them
    compliant) and each kind of transport, on random data.
    """
    from phasefield.sav import ExchangeRow, _solve_compiled, _solve_reference

    grid = Grid.cube(16)
    rng = np.random.default_rng(directions)

    def field(scale=1.0):
        return np.ascontiguousarray(scale * np.fft.rfftn(rng.standard_normal(grid.shape)))

    symbol = np.ascontiguousarray(0.3 * (grid.k2 + 2.0) ** 2, dtype=float)
    phi, b = field(), field(1e-3)
    constraints = tuple(field(1e-3) for _ in range(directions - 1))
    compliances, offsets = (0.0, 0.01)[: directions - 1], (0.0, 0.3)[: directions - 1]
    jacobi = field(1e-2) if transport == "jacobi" else None
    row = ExchangeRow(field(1e-2), 0.3, 0.05, 0.97, 5.0) if transport == "exchange" else None
    args = (grid, phi, jacobi, b, constraints, symbol, 1.3, 0.05, compliances, offsets, row)
    ref, fast = _solve_reference(*args), _solve_compiled(*args)
    # b formed inside the passes from F[E₁'] = R b + L φ̂ (b_scale = 1/R)
    big_r = 2.5
    formed = _solve_compiled(*args[:3], big_r * b + symbol * phi, *args[4:], b_scale=1.0 / big_r)
    for got in (fast, formed):
        assert np.abs(got.phi_hat - ref.phi_hat).max() <= 1e-13 * np.abs(ref.phi_hat).max()
        for name in ("r", "dissipation", "numerical_dissipation", "exchange", "penalty_energy", "exchange_q",
                     "quadratic"):
            assert getattr(got, name) == pytest.approx(getattr(ref, name), rel=1e-12, abs=1e-14), name
        assert np.allclose(got.multipliers, ref.multipliers, rtol=1e-10, atol=0)
    # the quadratic part against ½∫φ Lφ dx on the nodes (numpy's own inverse FFT)
    nodes = np.fft.irfftn(ref.phi_hat, s=grid.shape, axes=(0, 1, 2))
    l_nodes = np.fft.irfftn(symbol * ref.phi_hat, s=grid.shape, axes=(0, 1, 2))
    assert ref.quadratic == pytest.approx(0.5 * np.sum(nodes * l_nodes) * grid.volume / grid.size, rel=1e-12)
