"""The shared fluid against exact answers."""

import math

import numpy as np
import pytest

from eulerian_vesicle.model.fluid import (
    FluidModel,
    FluidState,
    NavierStokes,
    NoFlow,
    PrescribedFlow,
    make_fluid,
)
from eulerian_vesicle.numerics import spectral as sp
from eulerian_vesicle.numerics.grid import Grid

from .conftest import random_smooth


def _vec(*parts):
    return np.stack(np.broadcast_arrays(*parts)).astype(float)


def taylor_green_2d(grid):
    x, y, z = grid.coords
    return _vec(np.sin(x) * np.cos(y), -np.cos(x) * np.sin(y), 0 * z)


def test_taylor_green_2d_decays_exactly(transform_factory):
    """(a) u = (sin x cos y, −cos x sin y, 0): u·∇u is a gradient, so u(t) = u0 e^{−2νt}."""
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    nu, dt, steps = 0.05, 0.02, 250
    fluid = NavierStokes(grid, T, nu)
    u0 = taylor_green_2d(grid)
    state = fluid.initial_state(u0)
    for _ in range(steps):
        state, report = fluid.step(state, None, dt)
    decay = math.exp(-2 * nu * dt * steps)
    rel = np.abs(state.u - u0 * decay).max() / decay
    assert rel < 1e-10, rel
    assert state.t == pytest.approx(dt * steps, rel=1e-14)
    # the report of the last step starts at t = (steps-1) dt; Ekin0 = |Ω|/8 per component pair
    ekin_exact = 0.5 * 2 * grid.volume / 4 * math.exp(-2 * nu * dt * (steps - 1)) ** 2
    assert report.kinetic_energy == pytest.approx(ekin_exact, rel=1e-12)
    # Dν = ν ∫|∇u|² = 2ν · 2 Ekin for this mode (|k|² = 2)
    assert report.viscous_dissipation == pytest.approx(4 * nu * ekin_exact, rel=1e-12)


class Manufactured:
    """A divergence-free u(x, t) and the force that makes it an exact solution."""

    def __init__(self, grid, T, nu, advection=True):
        self.grid, self.T, self.nu, self.advection = grid, T, nu, advection
        x, y, z = grid.coords
        self.shape = _vec(np.sin(x) * np.cos(y) * np.cos(2 * z), np.cos(x) * np.sin(y) * np.cos(2 * z),
                          -np.cos(x) * np.cos(y) * np.sin(2 * z))
        self.lap_coef = -6.0  # every component is an eigenfunction with |k|² = 6

    def amplitude(self, t):
        return 1.0 + 0.5 * math.sin(3 * t)

    def velocity(self, t):
        return self.amplitude(t) * self.shape

    def force(self, t):
        a, da = self.amplitude(t), 1.5 * math.cos(3 * t)
        u = a * self.shape
        f = da * self.shape - self.nu * self.lap_coef * u
        if self.advection:
            u_hat = self.T.forward(u)
            grads = np.stack([self.T.backward(sp.gradient(self.grid, u_hat[i])) for i in range(3)])
            f = f + np.einsum("jxyz,ijxyz->ixyz", u, grads)
        return f


@pytest.mark.parametrize("advection", [True, False], ids=["navier-stokes", "stokes"])
def test_temporal_order_on_forced_manufactured_solution(advection, transform_factory):
    """(b) the observed order over three Δt is ≥ 1.9."""
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    nu, t_end = 0.1, 1.0
    ms = Manufactured(grid, T, nu, advection)
    forces = {}
    errs = []
    for dt in (0.02, 0.01, 0.005):
        fluid = NavierStokes(grid, T, nu, advection=advection)
        state = fluid.initial_state(ms.velocity(0.0))
        n = int(round(t_end / dt))
        for i in range(n):
            key = round(i * dt, 12)
            if key not in forces:
                forces[key] = ms.force(i * dt)
            state, _ = fluid.step(state, forces[key], dt)
        errs.append(np.abs(state.u - ms.velocity(t_end)).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print("manufactured solution errors", errs, "rates", rates)
    assert np.all(rates >= 1.9), (errs, rates)


def test_divergence_stays_at_round_off(transform_factory, rng):
    """(c) a random, under-resolved-looking initial field stays divergence-free."""
    grid = Grid.cube(24)
    T = transform_factory(grid.shape)
    u0 = random_smooth(grid, T, rng, kmax=6, batch=(3,))
    fluid = NavierStokes(grid, T, 0.01)
    state = fluid.initial_state(u0)
    force = random_smooth(grid, T, rng, kmax=3, batch=(3,))
    dt = 0.2 * fluid.max_stable_dt(state, 1.0)
    for _ in range(40):
        state, _ = fluid.step(state, force, dt)
    div = np.abs(sp.divergence(grid, state.u_hat)).max()
    scale = max(np.abs(ka).max() for ka in grid.k) * np.abs(state.u_hat).max()
    assert div < 1e-14 * scale, div / scale
    assert np.all(state.u_hat[:, ~grid.dealias_mask] == 0), "dealiased modes must stay empty"


def _budget_residual(dt, grid, T, nu, t_end=0.5):
    """max_n |(E^{n+1} − E^n)/Δt + (D^n + D^{n+1})/2 − (P^n + P^{n+1})/2| over a run.

    The first step is the ETD2RK start with the force held at its level-0 value (for
    this time-dependent force a local error O(Δt²), so its residual is O(Δt)); it is
    reported separately and the rest must be O(Δt²).
    """
    ms = Manufactured(grid, T, nu)
    fluid = NavierStokes(grid, T, nu)
    state = fluid.initial_state(ms.velocity(0.0))
    n = int(round(t_end / dt))
    reports = []
    for i in range(n):
        state, rep = fluid.step(state, ms.force(i * dt), dt)
        reports.append(rep)
    reports.append(fluid.report(state, ms.force(n * dt)))
    e = np.array([r.kinetic_energy for r in reports])
    d = np.array([r.viscous_dissipation for r in reports])
    p = np.array([r.force_power for r in reports])
    res = (e[1:] - e[:-1]) / dt + 0.5 * (d[1:] + d[:-1]) - 0.5 * (p[1:] + p[:-1])
    scale = np.abs(p).max()
    return np.abs(res[1:]).max() / scale, abs(res[0]) / scale


def test_kinetic_energy_budget_closes_at_second_order(transform_factory):
    """(d) the discrete budget residual shrinks at the scheme's order as Δt halves."""
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    out = [_budget_residual(dt, grid, T, 0.1) for dt in (0.05, 0.025, 0.0125)]
    res = np.array([o[0] for o in out])
    start = np.array([o[1] for o in out])
    rates = np.log2(res[:-1] / res[1:])
    start_rates = np.log2(start[:-1] / start[1:])
    print("budget residuals (relative to max power)", res, "rates", rates, "start step", start, start_rates)
    assert np.all(rates > 1.8), (res, rates)
    assert np.all(start_rates > 0.5), (start, start_rates)  # first order, pre-asymptotic
    assert res[-1] < 1e-3


def _mirror(u, axis):
    """Apply the NS symmetry under x_axis → −x_axis: components flip sign on that axis."""
    out = np.flip(u, axis=1 + axis)
    out = np.roll(out, 1, axis=1 + axis)  # node j ↔ node −j on [−L/2, L/2)
    out[axis] *= -1
    return out


def test_taylor_green_3d_keeps_its_symmetries(transform_factory):
    """(e) 3D Taylor–Green: its three mirror symmetries and its rotation-translation symmetry hold.

    3D Taylor–Green at Re = 100 (U = 1, L = 1, ν = 0.01): its three mirror
    symmetries and its rotation-translation symmetry hold to round-off.
    """
    grid = Grid.cube(32)
    T = transform_factory(grid.shape)
    x, y, z = grid.coords
    u0 = _vec(np.sin(x) * np.cos(y) * np.cos(z), -np.cos(x) * np.sin(y) * np.cos(z), 0 * x * y * z)
    fluid = NavierStokes(grid, T, 0.01)
    state = fluid.initial_state(u0)
    e0 = fluid.report(state, None).kinetic_energy
    for _ in range(150):
        state, rep = fluid.step(state, None, 0.02)
    u = state.u
    scale = np.abs(u).max()
    assert np.abs(state.u[2]).max() > 0.05 * scale, "the flow must have become 3D"
    for axis in range(3):
        assert np.abs(_mirror(u, axis) - u).max() < 1e-12 * scale
    # rotation by π/2 about z composed with a shift by π in z: v(x) = R u(R⁻¹x + π e_z)
    n = grid.shape[0]
    rot = np.roll(u, n // 2, axis=3)  # shift by π in z
    # R⁻¹(x, y) = (y, −x): w[i, j] = c[j, −i mod N]
    rot = np.stack([np.roll(np.flip(np.swapaxes(c, 0, 1), axis=0), 1, axis=0) for c in rot])
    v = np.stack([-rot[1], rot[0], rot[2]])
    assert np.abs(v - u).max() < 1e-12 * scale
    # energy decays and the run stayed resolved
    assert rep.kinetic_energy < e0


def test_stokes_mode_decays_each_mode_exactly(transform_factory, rng):
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    nu, t = 0.3, 0.7
    fluid = make_fluid("stokes", grid, T, viscosity=nu)
    assert fluid.model is FluidModel.STOKES
    state0 = fluid.initial_state(random_smooth(grid, T, rng, kmax=4, batch=(3,)))
    state = state0
    for _ in range(7):
        state, _ = fluid.step(state, None, t / 7)
    assert (
        np.abs(state.u_hat - state0.u_hat * np.exp(-nu * grid.k2 * t)).max()
        < 1e-12 * np.abs(state0.u_hat).max()
    )


def test_prescribed_and_none_models(transform_factory):
    grid = Grid.cube(8)
    T = transform_factory(grid.shape)
    u = taylor_green_2d(grid)
    fluid = make_fluid("prescribed", grid, T, viscosity=0.1, velocity_fn=lambda t: u)
    assert isinstance(fluid, PrescribedFlow)
    state = fluid.initial_state()
    f = np.ones((3, *grid.shape))
    new, rep = fluid.step(state, f, 0.1)
    assert np.array_equal(new.u, u) and new.t == pytest.approx(0.1)
    assert rep.kinetic_energy == pytest.approx(grid.volume / 4, rel=1e-13)
    assert rep.viscous_dissipation == pytest.approx(0.1 * 2 * grid.volume / 2, rel=1e-13)
    none = make_fluid("none", grid, T)
    assert isinstance(none, NoFlow)
    s = none.initial_state()
    s2, rep = none.step(s, None, 0.5)
    assert s2.u is None and s2.t == 0.5 and rep.kinetic_energy == 0.0
    with pytest.raises(
        ValueError, match="fluid model 'lbm' is not one of navier-stokes, stokes, prescribed, none"
    ):
        make_fluid("lbm", grid, T)
    with pytest.raises(ValueError, match="viscosity must be >= 0"):
        make_fluid("navier-stokes", grid, T, viscosity=-1.0)


def test_cfl_bound(transform_factory):
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    fluid = NavierStokes(grid, T, 0.0)
    state = fluid.initial_state(3.0 * taylor_green_2d(grid))
    h = grid.spacing[0]
    assert fluid.max_stable_dt(state, 0.5) == pytest.approx(0.5 * h / 3.0, rel=1e-12)


# --- the update pass against the textbook step ---------------------------------------

from eulerian_vesicle.model.fluid import dealias_box, shells_of_box  # noqa: E402
from eulerian_vesicle.numerics.timestepping import ExponentialIntegrator, phi_functions  # noqa: E402


@pytest.mark.parametrize("shape", [(12, 10, 9), (16, 16, 16)], ids=["odd-mixed", "cube"])
def test_dealias_box_is_the_mask(shape):
    """The kernels' box description reproduces the 2/3 mask exactly, odd sizes too."""
    grid = Grid(shape, (2.0, 3.0, 1.5))
    x_slot, y_slot, nz_keep = dealias_box(grid)
    box = (
        (x_slot >= 0)[:, None, None]
        & (y_slot >= 0)[None, :, None]
        & (np.arange(grid.spectral_shape[2]) < nz_keep)
    )
    assert np.array_equal(box, grid.dealias_mask)
    shell, k2, k2_odd = shells_of_box(grid, (x_slot, y_slot, nz_keep))
    sub = np.ix_(np.flatnonzero(x_slot >= 0), np.flatnonzero(y_slot >= 0), np.arange(nz_keep))
    # the lookup reproduces both symbols bit for bit (so do the φ-functions of them)
    assert np.array_equal(k2[shell], grid.k2[sub]) and np.array_equal(k2_odd[shell], grid.k2_odd[sub])
    assert k2.size < shell.size  # shells are shared: the table is smaller than the box


def test_fused_update_equals_the_textbook_etd3_step(transform_factory, rng):
    """The compiled pass (shell table, box-only reads, zero writes outside) gives the step full arrays give.

    The step that full arrays give: ``û⁺ = E û + P(M Σ_j C_j N̂⁻ʲ)`` with the 2/3 mask
    ``M`` and the Leray projector ``P``, here over variable steps on a box with unequal
    sides (so |k|² is not an integer lattice), through the scheme's start: the first
    step is ETD2RK in its textbook two-stage form (Cox & Matthews eq. (22)),
    ``â = E û + P(M h φ₁ N̂⁰)``, ``û¹ = â + P(M h φ₂ (N̂(a) − N̂⁰))`` with the force held
    at level 0, not the fused single pass with ``N̂(a)`` in the history slot.
    """
    grid = Grid((16, 12, 10), (2 * math.pi, 5.0, 4.0))
    T = transform_factory(grid.shape)
    nu = 0.05
    fluid = NavierStokes(grid, T, nu)
    ref = ExponentialIntegrator(-nu * grid.k2, scheme="etd3", explicit_mask=grid.dealias_mask)
    state = fluid.initial_state(random_smooth(grid, T, rng, kmax=5, batch=(3,)))
    u_hat, history = state.u_hat.copy(), ()

    def explicit(v_hat, force):
        """Form the textbook explicit term N̂ = F[u × ω + f] of the coefficients ``v_hat``."""
        return T.forward(np.cross(T.backward(v_hat), T.backward(sp.curl(grid, v_hat)), axis=0) + force)

    for dt in (0.01, 0.013, 0.008, 0.011, 0.009):
        force = random_smooth(grid, T, rng, kmax=7, batch=(3,))  # has modes beyond the 2/3 box
        n_hat = explicit(u_hat, force)
        if not history:
            E, phi1, phi2 = phi_functions(-nu * grid.k2 * dt)
            mask = grid.dealias_mask
            a_hat = E * u_hat + sp.leray_project(grid, mask * dt * phi1 * n_hat)
            u_hat = a_hat + sp.leray_project(grid, mask * dt * phi2 * (explicit(a_hat, force) - n_hat))
        else:
            c = ref.coefficients(dt, *(h for _, h in history))
            v = sum(cj * nj for cj, nj in zip(c.C, (n_hat, *(nj for nj, _ in history))))
            u_hat = c.E * u_hat + sp.leray_project(grid, v)
        history = ref.push(history, n_hat, dt, 2)
        state, _ = fluid.step(state, force, dt)
        scale = np.abs(u_hat).max()
        assert np.abs(state.u_hat - u_hat).max() < 1e-13 * scale
        assert np.abs(state.u - T.backward(u_hat)).max() < 1e-13 * np.abs(state.u).max()
        assert np.all(state.u_hat[:, ~grid.dealias_mask] == 0)


class _CountingTransform:
    """A transform that counts the scalar FFTs it performs (a batch of 3 counts 3)."""

    def __init__(self, inner):
        self.inner, self.count = inner, 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _n(self, a, core):
        return int(np.prod(a.shape[: a.ndim - len(core)]))

    def forward(self, a, out=None):
        self.count += self._n(a, self.inner.real_shape)
        return self.inner.forward(a, out=out)

    def backward(self, a_hat, out=None, overwrite_input=False, normalized=True):
        self.count += self._n(a_hat, self.inner.spectral_shape)
        return self.inner.backward(a_hat, out=out, overwrite_input=overwrite_input, normalized=normalized)


#: FFTs of the ETD2RK first step of Navier–Stokes: an ordinary step's 9 plus the
#: predicted level's explicit term (3 + 3) and the corrected u (3).
ETD2RK_START_FFTS = 18


@pytest.mark.parametrize("advection, force, expected, first", [(True, True, 9, ETD2RK_START_FFTS),
                                                               (True, False, 9, ETD2RK_START_FFTS),
                                                               (False, True, 9, 9), (False, False, 6, 6)])
def test_a_step_performs_the_documented_number_of_ffts(transform_factory, rng, advection, force, expected,
                                                       first):
    """Count the FFTs of the start and of ordinary steps.

    The benchmark's floor is "9 FFTs per step" (3 for ω, 3 for u×ω + f, 3 for the new
    u): count them, with and without a force, for Navier–Stokes and Stokes (unforced
    Stokes has no explicit term and skips its 3 forward transforms).  The first step of
    Navier–Stokes is the ETD2RK start and costs 18, once; Stokes starts at its usual
    count (its explicit term does not depend on u, so ETD2RK is exponential Euler).
    """
    grid = Grid.cube(12)
    T = _CountingTransform(transform_factory(grid.shape))
    fluid = NavierStokes(grid, T, 0.01, advection=advection)
    state = fluid.initial_state(random_smooth(grid, T.inner, rng, kmax=3, batch=(3,)))
    f = random_smooth(grid, T.inner, rng, kmax=2, batch=(3,)) if force else None
    for i in range(4):  # the scheme's start (ETD2RK, ETD2) and full ETD3 steps
        T.count = 0
        state, _ = fluid.step(state, f, 1e-3)
        assert T.count == (first if i == 0 else expected), i


# --- the cold start: third order on the 3D Taylor–Green vortex -------------------------

#: Viscosity of the Taylor–Green checks (Re = 100 for U = L = 1).
TG_VISCOSITY = 0.01
#: Grid of the order checks: at t = 1 its E differs from the converged 64³ value
#: 0.1174809339135 by 9e-12, far below the temporal errors measured, but the
#: reference is computed on the same grid anyway, so only the time step is tested.
TG_N = 32
#: Steps of the RK4 reference to t = 1: its E changes by 1e-13 against 500 steps,
#: 4000 times less than the smallest ETD3 error below.
TG_REFERENCE_STEPS = 160


def taylor_green_3d(grid):
    """Sample the 3D Taylor–Green velocity ``(sin x cos y cos z, −cos x sin y cos z, 0)``."""
    x, y, z = grid.coords
    return _vec(np.sin(x) * np.cos(y) * np.cos(z), -np.cos(x) * np.sin(y) * np.cos(z), 0 * x * y * z)


def _numpy_ns_rhs(grid, u_hat, nu):
    """Evaluate the semi-discrete Navier–Stokes right-hand side with numpy alone.

    ``dû/dt = −ν|k|² û + P M F[u × ω]`` (velocity/time units), with numpy's FFTs and
    none of the solver's code (kernels, integrator, transform).
    """
    axes = (1, 2, 3)
    k = [np.broadcast_to(ka, grid.spectral_shape) for ka in grid.k]
    u = np.fft.irfftn(u_hat, s=grid.shape, axes=axes)
    w_hat = 1j * np.stack([k[1] * u_hat[2] - k[2] * u_hat[1], k[2] * u_hat[0] - k[0] * u_hat[2],
                           k[0] * u_hat[1] - k[1] * u_hat[0]])
    w = np.fft.irfftn(w_hat, s=grid.shape, axes=axes)
    n_hat = np.fft.rfftn(np.cross(u, w, axis=0), axes=axes) * grid.dealias_mask
    k2 = grid.k2
    inv_k2 = np.where(k2 > 0, 1.0 / np.where(k2 > 0, k2, 1.0), 0.0)
    k_dot_n = (k[0] * n_hat[0] + k[1] * n_hat[1] + k[2] * n_hat[2]) * inv_k2
    return n_hat - np.stack([ka * k_dot_n for ka in k]) - nu * k2 * u_hat


def _numpy_rk4(grid, u_hat, nu, t, steps):
    """Integrate :func:`_numpy_ns_rhs` by classical RK4 over ``t`` in ``steps`` steps.

    The viscosity is explicit too: a method with nothing in common with the ETD
    schemes under test.
    """
    h = t / steps
    for _ in range(steps):
        k1 = _numpy_ns_rhs(grid, u_hat, nu)
        k2 = _numpy_ns_rhs(grid, u_hat + 0.5 * h * k1, nu)
        k3 = _numpy_ns_rhs(grid, u_hat + 0.5 * h * k2, nu)
        k4 = _numpy_ns_rhs(grid, u_hat + h * k3, nu)
        u_hat = u_hat + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    return u_hat


def _mean_energy(grid, u_hat):
    """Box mean of ½|u|² (velocity² units) of numpy-normalized coefficients."""
    u = np.fft.irfftn(u_hat, s=grid.shape, axes=(1, 2, 3))
    return 0.5 * float(np.mean(np.sum(u * u, axis=0)))


@pytest.fixture(scope="module")
def taylor_green_reference():
    """``(grid, u0, E(t = 1))`` of the 32³ semi-discrete Taylor–Green flow, by RK4."""
    grid = Grid.cube(TG_N)
    u0 = taylor_green_3d(grid)
    u0_hat = np.fft.rfftn(u0, axes=(1, 2, 3)) * grid.dealias_mask  # TG is divergence-free
    return grid, u0, _mean_energy(grid, _numpy_rk4(grid, u0_hat, TG_VISCOSITY, 1.0, TG_REFERENCE_STEPS))


#: Observed-order bounds over Δt = 0.02, 0.01, 0.005 (measured 2.97, 2.99 and 1.96, 1.98).
ORDER_BOUNDS = {"etd3": (2.8, 3.3), "etd2": (1.9, 2.1)}


@pytest.mark.parametrize("scheme", list(ORDER_BOUNDS))
def test_cold_start_keeps_the_design_order_on_taylor_green(scheme, transform_factory, taylor_green_reference):
    """Check E(t = 1) of the 3D Taylor–Green vortex from a cold start (no history).

    ETD3 is third order with the ETD2RK first step (it was second order with the
    exponential-Euler start: errors 2.9e-6, 7.3e-7, 1.8e-7 at these Δt), ETD2 second.
    """
    grid, u0, e_ref = taylor_green_reference
    T = transform_factory(grid.shape)
    errs = []
    for dt in (0.02, 0.01, 0.005):
        fluid = NavierStokes(grid, T, TG_VISCOSITY, scheme=scheme)
        state = fluid.initial_state(u0)
        for _ in range(int(round(1.0 / dt))):
            state, _ = fluid.step(state, None, dt)
        errs.append(abs(fluid.report(state, None).kinetic_energy / grid.volume - e_ref))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print(scheme, "E(1) errors", errs, "rates", rates)
    low, high = ORDER_BOUNDS[scheme]
    assert np.all((rates >= low) & (rates <= high)), (errs, rates)


def test_first_step_is_locally_third_order(transform_factory, taylor_green_reference):
    """Check one step from the Taylor–Green data against RK4 substeps.

    The ETD2RK start's error scales like h³ (the exponential-Euler start it replaces,
    like h²).
    """
    grid, u0, _ = taylor_green_reference
    T = transform_factory(grid.shape)
    u0_hat = np.fft.rfftn(u0, axes=(1, 2, 3)) * grid.dealias_mask
    substeps = 8  # RK4 error ~ h⁵/8⁴: 1e-6 of the ETD2RK error at the largest h
    errs = {True: [], False: []}
    steps = (0.08, 0.04, 0.02, 0.01)
    for h in steps:
        exact_hat = _numpy_rk4(grid, u0_hat, TG_VISCOSITY, h, substeps)
        exact = np.fft.irfftn(exact_hat, s=grid.shape, axes=(1, 2, 3))
        for rk_start in (True, False):
            fluid = NavierStokes(grid, T, TG_VISCOSITY)
            fluid._runge_kutta_start = rk_start
            state, _ = fluid.step(fluid.initial_state(u0), None, h)
            errs[rk_start].append(np.abs(state.u - exact).max())
    rates = {key: np.log2(np.array(e[:-1]) / np.array(e[1:])) for key, e in errs.items()}
    print("one-step errors", errs, "rates", rates)
    assert np.all(rates[True] > 2.9), (errs[True], rates[True])
    assert np.all(np.abs(rates[False] - 2) < 0.1), (errs[False], rates[False])


def test_cold_start_history_and_resume(transform_factory, rng):
    """Check the history after the ETD2RK step, and resuming from checkpointed arrays.

    After the ETD2RK step the history holds only the real level-0 term with its
    step (so the next step is ordinary ETD2); a state rebuilt from the checkpointed
    arrays (``û``, history, steps: as :mod:`.simulation` stores them) continues the
    run as if uninterrupted, from before the first step and from later ones, also
    when the steps vary (CFL control).
    """
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    fluid = NavierStokes(grid, T, 0.02)
    u0 = random_smooth(grid, T, rng, kmax=4, batch=(3,))
    force = random_smooth(grid, T, rng, kmax=3, batch=(3,))
    steps = (0.011, 0.007, 0.013, 0.009, 0.01)
    state0 = fluid.initial_state(u0)
    n0, _ = fluid._explicit(state0, force)
    n0 = n0.copy()
    states = [state0]
    for dt in steps:
        states.append(fluid.step(states[-1], force, dt)[0])
    (n_hist, h_hist), = states[1].history
    assert h_hist == steps[0] and np.array_equal(n_hist, n0)
    assert [h for _, h in states[3].history] == [steps[2], steps[1]]

    def rebuilt(s):
        u_hat = s.u_hat.copy()
        history = tuple((n.copy(), h) for n, h in s.history)
        state = FluidState(t=s.t, u_hat=u_hat, u=T.backward(u_hat), history=history, dt_prev=s.dt_prev)
        return NavierStokes(grid, T, 0.02), state

    for start in (0, 1, 3):
        other, s = rebuilt(states[start])
        for dt in steps[start:]:
            s, _ = other.step(s, force, dt)
        scale = np.abs(states[-1].u_hat).max()
        assert np.abs(s.u_hat - states[-1].u_hat).max() < 1e-13 * scale, start


# --- ETDRK4: the one-step fourth-order exponential Runge–Kutta scheme --------------------

#: FFTs of one ETDRK4 step: the level's ω and u×ω + f (6), three stages of a stage
#: velocity, its ω and its explicit term (9 each), and the new u (3).
ETDRK4_FFTS = 36


@pytest.mark.parametrize("force", [True, False])
def test_etdrk4_step_performs_the_documented_number_of_ffts(transform_factory, rng, force):
    grid = Grid.cube(12)
    T = _CountingTransform(transform_factory(grid.shape))
    fluid = NavierStokes(grid, T, 0.01, scheme="etdrk4")
    state = fluid.initial_state(random_smooth(grid, T.inner, rng, kmax=3, batch=(3,)))
    f = random_smooth(grid, T.inner, rng, kmax=2, batch=(3,)) if force else None
    for _ in range(3):
        T.count = 0
        state, _ = fluid.step(state, f, 1e-3)
        assert T.count == ETDRK4_FFTS
        assert state.history == ()


def test_etdrk4_is_fourth_order_on_taylor_green(transform_factory, taylor_green_reference):
    """The velocity at t = 1 converges at fourth order against numpy RK4 at h = 1/400.

    The reference uses explicit viscosity, none of the package's code: rates 4.00, 4.00
    over Δt = 0.2, 0.1, 0.05 (measured), and the E(t = 1) error converges at least as
    fast (measured 5.2, 5.7: the energy's leading error term is small).  ETD3 on the same runs: 3.2, 3.0.
    """
    grid, u0, e_ref = taylor_green_reference
    T = transform_factory(grid.shape)
    u0_hat = np.fft.rfftn(u0, axes=(1, 2, 3)) * grid.dealias_mask
    exact = np.fft.irfftn(_numpy_rk4(grid, u0_hat, TG_VISCOSITY, 1.0, 400), s=grid.shape, axes=(1, 2, 3))
    errs, e_errs = [], []
    for dt in (0.2, 0.1, 0.05):
        fluid = NavierStokes(grid, T, TG_VISCOSITY, scheme="etdrk4")
        state = fluid.initial_state(u0)
        for _ in range(int(round(1.0 / dt))):
            state, _ = fluid.step(state, None, dt)
        errs.append(np.sqrt(np.mean((state.u - exact) ** 2)))
        e_errs.append(abs(fluid.report(state, None).kinetic_energy / grid.volume - e_ref))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    e_rates = np.log2(np.array(e_errs[:-1]) / np.array(e_errs[1:]))
    assert np.all(np.abs(rates - 4.0) < 0.1), (errs, rates)
    assert np.all(e_rates >= 3.8), (e_errs, e_rates)


def test_etdrk4_advection_is_stable_to_its_cfl_bound(transform_factory):
    """Explicit advection at the bound: a mode must not grow at θ = 2√2 and must grow at 1.05 × 2√2.

    A uniform flow U carrying a single mode at the
    highest kept wavenumber (a pure imaginary eigenvalue, θ = U k Δt, no viscosity).
    The mode's amplitude (1e-10: linear) must not grow over 60 steps at θ = 2√2 and must grow at
    1.05 × 2√2 (the RK4 interval, :data:`eulerian_vesicle.numerics.timestepping.MAX_CFL`).
    """
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    x, y, z = grid.coords
    k = 5  # kept by the 2/3 rule (|k| < 16/3)
    U = 1.0
    growth = {}
    for factor in (1.0, 1.05):
        dt = factor * 2 * math.sqrt(2) / (U * k)
        fluid = NavierStokes(grid, T, 0.0, scheme="etdrk4")
        # u = (U, 0, a sin(k x))·: the perturbation w = a sin(k x) e_z is advected by U e_x
        u0 = _vec(U + 0 * x * y * z, 0 * x * y * z, 1e-10 * np.sin(k * x) + 0 * y * z)
        state = fluid.initial_state(u0)
        a0 = np.abs(state.u[2]).max()
        for _ in range(60):
            state, _ = fluid.step(state, None, dt)
        growth[factor] = np.abs(state.u[2]).max() / a0  # RK4 at 1.05 x 2√2: |g| = 1.40 a step
    assert growth[1.0] <= 1.0 + 1e-9, growth
    assert growth[1.05] > 1e6, growth  # 1.40⁶⁰ = 6e8
