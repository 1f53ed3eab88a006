"""The level-set backend (paper §5): transport, ledger, upkeep, step bounds, checkpoints.

* The energy law (5.4) as a ledger: with the shared Navier–Stokes fluid the residual
  shrinks at (better than) second order as Δt halves after the exponential-Euler start
  step (first order); with a prescribed flow (``dE/dt = −∫f·u``) likewise; without a
  fluid nothing moves at all and the residual is exactly zero.
* A sphere at rest in a fluid at rest: the spurious currents shrink with N.
* Upkeep is booked exactly: the reinitialization's ledger column is ``ΔE`` of the
  reinitialization, and the residual of that step is the one without it; the volume
  correction holds the volume to round-off.
* Checkpoints continue identically; unsupported physics is refused at construction.
"""

import math

import numpy as np
import pytest

from eulerian_vesicle.model import shapes
from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
from eulerian_vesicle.model.coupling import Coupling
from eulerian_vesicle.model.fluid import make_fluid
from eulerian_vesicle.model.initial import velocity_field
from eulerian_vesicle.model.ledger import EnergyLedger
from eulerian_vesicle.numerics.grid import Grid
from levelset.backend import LevelSetBackend, window_heaviside
from levelset.geometry import LocalizationWindow


def _setup(n, transform_factory, physics=MembranePhysics(), **params):
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    return grid, T, LevelSetBackend(grid, T, physics, **params)


def _run(coupling, state, dt, steps, ledger):
    ledger.add(coupling.record(state))
    rows = []
    for _ in range(steps):
        state, _ = coupling.step(state, dt)
        rows.append(ledger.add(coupling.record(state)))
    return state, rows


def test_window_heaviside_integrates_the_window():
    """W(−a) = 0, W(a) = 1 and W' = w (central differences, error ~1e-9 at s-step 1e-4)."""
    for power in (1, 3):
        window = LocalizationWindow(0.3, power)
        s = np.linspace(-0.35, 0.35, 141)
        W = window_heaviside(window, s)
        assert W[0] == 0.0 and W[-1] == pytest.approx(1.0, abs=1e-14)
        eps = 1e-4
        dW = (window_heaviside(window, s + eps) - window_heaviside(window, s - eps)) / (2 * eps)
        np.testing.assert_allclose(dW, window.weight(s), atol=2e-6 * window.weight(0.0))


def test_without_a_fluid_nothing_moves(transform_factory):
    """Fluid 'none': ρ is bit-for-bit unchanged, the ledger residual is exactly zero."""
    grid, T, backend = _setup(24, transform_factory)  # defaults: the upkeep is on, but there is no flow
    x, y, z = grid.coords
    fluid = make_fluid("none", grid, T)
    c = Coupling(fluid, backend)
    s0 = c.initial_state(fluid.initial_state(), backend.initialize(shapes.spheroid(x, y, z, 1.3, 1.9)))
    assert backend.max_stable_dt(s0.interface, None) == math.inf
    state, rows = _run(c, s0, 0.05, 12, EnergyLedger(False, False))
    assert np.array_equal(backend.indicator(state.interface), backend.indicator(s0.interface))
    assert all(r.ledger_residual == 0.0 and r.upkeep_energy_change == 0.0 for r in rows)


def _ns_residuals(n, viscosity, t_end, dts, transform_factory, **params):
    grid, T, backend = _setup(n, transform_factory, **params)
    x, y, z = grid.coords
    fluid = make_fluid("navier-stokes", grid, T, viscosity)
    c = Coupling(fluid, backend)
    s0 = c.initial_state(fluid.initial_state(None), backend.initialize(shapes.spheroid(x, y, z, 1.3, 1.9)))
    out = []
    for dt in dts:
        _, rows = _run(c, s0, dt, int(round(t_end / dt)), EnergyLedger(True, False))
        out.append(rows)
    return out


def test_navier_stokes_ledger_residual_shrinks_at_second_order(transform_factory):
    """(5.4) with the shared fluid: a prolate spheroid relaxes from rest (ν = 0.1, 24³).

    Upkeep off (no reinitialization).  Measured, Δt = 4e-3, 2e-3, 1e-3 to t = 0.08: the
    exponential-Euler start step r_0 = 1.65e-2, 8.2e-3, 4.1e-3 (first order); later
    steps max|r| = 9.5e-5, 1.37e-5, 3.5e-6 (ratios 6.9, 3.9: the ETD3 exchange is third
    order, the trapezoidal dissipation second) against a viscous dissipation of 0.063.
    (Without the default filter: 1.75e-3, 1.75e-4, 2.5e-5 against 0.18.)  The force
    sign is the one that closes (5.4): the interface's loss is the fluid's gain.
    """
    runs = _ns_residuals(24, 0.1, 0.08, (4e-3, 2e-3, 1e-3), transform_factory, reinitialize_every=0)
    first = [rows[0].ledger_residual for rows in runs]
    later = [max(abs(r.ledger_residual) for r in rows[2:]) for rows in runs]
    assert first[0] / first[1] == pytest.approx(2.0, rel=0.05) and first[1] / first[2] == pytest.approx(
        2.0, rel=0.05
    )
    assert later[0] / later[1] > 3.5 and later[1] / later[2] > 3.5, later
    scale = max(r.viscous_dissipation for r in runs[-1])
    assert later[-1] < 1e-3 * scale, (later, scale)
    # the exchange is real: the fluid gained what the interface lost
    rows = runs[-1]
    assert rows[-1].kinetic_energy > 1e-3 and rows[-1].interface_energy < rows[0].interface_energy


def test_prescribed_flow_ledger_residual_shrinks(transform_factory):
    """dF/dt = −∫f·u along a prescribed planar extension (rate 1) of a prolate spheroid.

    Measured (24³, to t = 0.4, upkeep off): r_0 = −2.5e-2, −1.26e-2, −6.3e-3 at
    Δt = 0.02, 0.01, 0.005; later max|r| = 1.23e-3, 3.03e-4, 7.5e-5 (ratios 4.1, 4.0)
    against max|P| = 13.9.
    """
    grid, T, backend = _setup(24, transform_factory, reinitialize_every=0)
    x, y, z = grid.coords
    u = velocity_field("extension", {"rate": 1.0}, grid)
    fluid = make_fluid("prescribed", grid, T, velocity_fn=lambda t: u)
    c = Coupling(fluid, backend)
    s0 = c.initial_state(fluid.initial_state(None), backend.initialize(shapes.spheroid(x, y, z, 1.3, 1.9)))
    later, power = [], 0.0
    for dt in (0.02, 0.01, 0.005):
        _, rows = _run(c, s0, dt, int(round(0.4 / dt)), EnergyLedger(False, True))
        later.append(max(abs(r.ledger_residual) for r in rows[2:]))
        power = max(abs(r.force_power) for r in rows)
    assert later[0] / later[1] > 3.2 and later[1] / later[2] > 3.2, later
    assert later[-1] < 3e-5 * power, (later, power)


def _spurious_velocity(n, transform_factory, t_end=0.2):
    # Fixed lengths (window half-width 0.6, profile width 0.9): one functional, resolved
    # better as N grows (with widths in cells the discretization error stays put).
    h = 2 * math.pi / n
    grid, T, backend = _setup(
        n,
        transform_factory,
        localization_half_width_cells=0.6 / h,
        profile_width_cells=0.9 / h,
        reinitialize_every=0,
    )
    x, y, z = grid.coords
    fluid = make_fluid("navier-stokes", grid, T, 0.1)
    c = Coupling(fluid, backend)
    state = c.initial_state(fluid.initial_state(None), backend.initialize(shapes.sphere(x, y, z, 1.5)))
    dt = min(0.5 * backend.max_stable_dt(state.interface, np.zeros((3, *grid.shape))), 0.01)
    for _ in range(int(round(t_end / dt))):
        state, _ = c.step(state, dt)
    return float(np.abs(state.fluid.u).max())


def test_sphere_at_rest_spurious_currents_shrink_with_n(transform_factory):
    """A sphere (R = 1.5) in a fluid at rest (ν = 0.1): max|u| at t = 0.2.

    Measured with fixed widths (window half-width 0.6, profile 0.9): 1.57e-1, 1.05e-2,
    9.1e-4 at N = 16, 24, 32, against the bending velocity scale κ/(νR²) ≈ 4.4.  With
    the default widths in cells (3 and 5): 3.9e-2, 2.8e-3, 9.5e-4; without the default
    filter they stall (1.8e-2, 5.3e-3, 3.8e-3 at N = 24, 32, 48), the filter is what
    removes the unresolved part of the force.
    """
    u24, u32 = (_spurious_velocity(n, transform_factory) for n in (24, 32))
    assert u32 < 5e-3 and u24 / u32 > 4, (u24, u32)


def _strained_start(backend, grid):
    """Return a spheroid whose indicator is no distance (levels squeezed by up to 1.4x)."""
    x, y, z = grid.coords
    s = backend.initialize(shapes.spheroid(x, y, z, 1.3, 1.9))
    return backend.from_indicator(s.rho * (1 + 0.4 * np.sin(x + 0.3) * np.cos(y)))


def test_reinitialization_books_its_energy_change_exactly(transform_factory):
    """Two runs from one strained start, with and without a reinitialization at step 3.

    The ledger column of that step equals E(reinitialized) − E(not), the residual of the
    step is the same to round-off, and the reinitialization moved the zero level by
    the interpolation error only (mesh volume change < 1e-4 relative).
    """
    from eulerian_vesicle.analysis import measure_surface

    grid, T, plain = _setup(24, transform_factory, reinitialize_every=0)
    _, _, reinit = _setup(24, transform_factory, reinitialize_every=3)
    fluid = make_fluid("navier-stokes", grid, T, 0.1)
    results = {}
    for name, backend in (("plain", plain), ("reinit", reinit)):
        c = Coupling(fluid, backend)
        s0 = c.initial_state(fluid.initial_state(None), _strained_start(backend, grid))
        results[name] = _run(c, s0, 2e-3, 3, EnergyLedger(True, False))
    (sp, rows_p), (sr, rows_r) = results["plain"], results["reinit"]
    upkeep = rows_r[-1].upkeep_energy_change
    change = rows_r[-1].interface_energy - rows_p[-1].interface_energy
    assert abs(upkeep) > 1e-3 * rows_p[-1].interface_energy  # a genuine change of F
    assert upkeep == pytest.approx(change, rel=1e-12, abs=1e-12)
    assert rows_r[-1].ledger_residual == pytest.approx(rows_p[-1].ledger_residual, rel=1e-9, abs=1e-12)
    assert all(r.upkeep_energy_change == 0.0 for r in rows_r[:-1])
    vp = measure_surface(plain.indicator(sp.interface), grid.spacing, grid.origin).volume
    vr = measure_surface(reinit.indicator(sr.interface), grid.spacing, grid.origin).volume
    assert vr == pytest.approx(vp, rel=1e-4)
    assert len(sr.interface.history) == 2  # the multistep history is carried across it


def test_reinitialization_restores_the_distance_profile(transform_factory):
    """Restore g(d) on the strained indicator to ≈ 1e-3 in the band |d| < 2λ at 32³.

    The seeds and foot points come from a degree-5 local interpolant.
    """
    from levelset.backend import erf_profile
    from levelset.reinit import reinitialize

    grid, T, backend = _setup(32, transform_factory)
    x, y, z = grid.coords
    d = shapes.spheroid(x, y, z, 1.3, 1.9)
    strained = _strained_start(backend, grid)
    rho = reinitialize(grid, T, backend.indicator(strained), backend.profile_width)
    band = np.abs(d) < 2 * backend.profile_width
    error = np.abs(rho - erf_profile(d, backend.profile_width))[band].max()
    assert error < 2e-3, error


def test_volume_correction_holds_the_volume_and_is_booked(transform_factory):
    """Hold the volume along a planar extension (rate 1) for t = 0.4 at 24³, booked.

    The spectral transport lets V drift by 2.9e-4 relative (Δt = 0.01); the correction
    holds it to 1e-12 and its energy (−7.5e-4 in all) goes to the upkeep column.  The
    residual stays that of the transport up to the trapezoid's ``P^{n+1}``, which
    belongs to the corrected level: an O(correction) term (measured max|r| 3.42e-4
    against 3.03e-4 uncorrected).
    """
    results = {}
    for correct in (False, True):
        grid, T, backend = _setup(24, transform_factory, volume_correction=correct, reinitialize_every=0)
        x, y, z = grid.coords
        u = velocity_field("extension", {"rate": 1.0}, grid)
        fluid = make_fluid("prescribed", grid, T, velocity_fn=lambda t: u)
        c = Coupling(fluid, backend)
        s0 = c.initial_state(
            fluid.initial_state(None), backend.initialize(shapes.spheroid(x, y, z, 1.3, 1.9))
        )
        state, rows = _run(c, s0, 0.01, 40, EnergyLedger(False, True))
        results[correct] = (s0.interface.volume, state.interface.volume, rows)
    v0, v1, rows = results[False]
    assert abs(v1 / v0 - 1) > 5e-5
    v0, v1, rows_c = results[True]
    assert v1 == pytest.approx(v0, rel=1e-12)
    assert any(abs(r.upkeep_energy_change) > 0 for r in rows_c)
    res_plain = max(abs(r.ledger_residual) for r in results[False][2][2:])
    res_corr = max(abs(r.ledger_residual) for r in rows_c[2:])
    assert res_corr < 1.3 * res_plain, (res_corr, res_plain)


def test_checkpoint_round_trip_with_history_and_schedule(transform_factory):
    """Continue bit-for-bit after a restart mid-run.

    With the ETD3 history, the reinitialization schedule and the volume projection.
    """
    grid, T, backend = _setup(24, transform_factory, reinitialize_every=4, volume_correction=True)
    x, y, z = grid.coords
    u = velocity_field("extension", {"rate": 1.0}, grid)
    s = backend.initialize(shapes.spheroid(x, y, z, 1.3, 1.9))
    for _ in range(3):
        s = backend.advance(s, u, 0.01)
    copy = backend.from_arrays({k: np.array(v) for k, v in backend.to_arrays(s).items()})
    a, b = s, copy
    for _ in range(3):  # crosses the reinitialization at step 4
        a, b = backend.advance(a, u, 0.01), backend.advance(b, u, 0.01)
    assert np.array_equal(backend.indicator(a), backend.indicator(b))
    assert a.steps == b.steps == 6 and a.history and len(a.history) == len(b.history)
    assert backend.upkeep_energy_change(a) == backend.upkeep_energy_change(b)


def test_step_bound_is_the_smaller_of_advection_and_bending(transform_factory):
    """max_stable_dt = min(cfl / Σ max|u_a|/h_a, C_b/ω(k)); no flow, no bound.

    ``k = k_max`` without the bending stabilization, its cutoff ``k_p`` with it.
    """
    from levelset.backend import BENDING_STABILITY_CONSTANT

    grid, T, backend = _setup(24, transform_factory, bending_stabilization="none")
    x, y, z = grid.coords
    s = backend.initialize(shapes.sphere(x, y, z, 1.5))
    bending = BENDING_STABILITY_CONSTANT / backend.bending_frequency()
    assert backend.max_stable_dt(s, np.zeros((3, *grid.shape))) == pytest.approx(bending)
    fast = np.stack([np.full(grid.shape, 100.0), np.zeros(grid.shape), np.full(grid.shape, 50.0)])
    h = grid.spacing[0]
    assert backend.max_stable_dt(s, fast) == pytest.approx(backend.cfl / (150.0 / h))
    assert backend.max_stable_dt(s, None) == math.inf
    _, _, stabilized = _setup(24, transform_factory)
    s = stabilized.initialize(shapes.sphere(x, y, z, 1.5))
    alpha, kp, _ = stabilized.stabilization(s)
    assert alpha > 0 and kp < grid.max_resolved_wavenumber()
    omega_p = math.sqrt(0.25 * kp**5)
    at_rest = np.zeros((3, *grid.shape))
    assert stabilized.max_stable_dt(s, at_rest) == pytest.approx(BENDING_STABILITY_CONSTANT / omega_p)
    assert stabilized.max_stable_dt(s, fast) == pytest.approx(backend.cfl / (150.0 / h))


@pytest.mark.slow
def test_bending_bound_is_safe_and_not_far_below_the_measured_limit():
    """Check the bending bound against the study's bisection at N = 16, ν = 0.1.

    Measured Δt_max = 0.060 (C_b = 1.68) against the backend's bound 0.0179
    (C_b = 0.5): safe, and within a factor 5 of the limit.
    """
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "studies" / "calibration"))
    import levelset_stability as study

    row = study.measure_bending(16, 0.1, 200)
    assert row["backend_bound"] < row["dt_stable"] < 5 * row["backend_bound"], row


@pytest.mark.parametrize(
    "physics, params, message",
    [
        (MembranePhysics(spontaneous_curvature=0.5), {}, "no spontaneous curvature"),
        (MembranePhysics(volume=ConstraintSpec("penalty", -202.21, 100.0)), {}, "not a level-set volume"),
        (
            MembranePhysics(),
            {"energy": "phase-field"},
            "energy='phase-field' is not one of localized, all-levels",
        ),
        (MembranePhysics(), {"reinitialization": "fast-marching"}, "is not one of closest-point"),
        (MembranePhysics(), {"reinitialize_every": -1}, "reinitialize_every must be an integer >= 0"),
    ],
)
def test_unsupported_choices_are_refused_at_construction(physics, params, message, transform_factory):
    """Physics the backend cannot honour and unknown choices raise, naming the problem."""
    grid = Grid.cube(16)
    with pytest.raises(ValueError, match=message):
        LevelSetBackend(grid, transform_factory(grid.shape), physics, **params)


def test_paper_scene_runs_with_only_the_backend_switched(tmp_path):
    """Run disc_in_jet with backend.name = "levelset" (24³, the first 0.002 of the jet).

    It completes, the disc keeps χ = 2, and the ledger residual is a few percent of the
    power the jet puts into the membrane: measured 742 and 2164 against |P| = 1.08e4 and
    6.87e4 at t = 0.001, 0.002 (6.9 %, 3.2 %; at 24³ the disc's rim is one cell).
    """
    import csv

    from eulerian_vesicle.run import Simulation
    from eulerian_vesicle.run.scene import load_scene

    scene = load_scene(
        "disc_in_jet",
        backend="levelset",
        overrides=[
            "grid.n=24",
            "numerics.planner=FFTW_ESTIMATE",
            "time.t_end=0.002",
            "time.output_interval=0.001",
            "output.ply=false",
            "output.mesh_every=1",
        ],
    )
    result = Simulation(scene, tmp_path / "run", quiet=True).run()
    assert result.status == "completed"
    with open(tmp_path / "run" / "diagnostics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["euler_characteristic"]) for r in rows] == [2, 2, 2]
    for r in rows[1:]:
        assert abs(float(r["ledger_residual"])) < 0.15 * abs(float(r["force_power"]))
