"""The phase field's compiled spectral and nodal passes against the numpy formulas they replace.

Each pass of ``phasefield/_spectral_kernels.py`` is compared with the numpy expression it
stands for (``numerics/spectral.py``'s gradient, Leray projection and Parseval sums), on
random fields of an odd and an even grid, so that the Nyquist planes and the mean mode
are exercised; and the backend's results through them (the force, the SAV quadratic
form, the tension norm) with the numpy paths the backend keeps for other layouts.
"""

from __future__ import annotations

import numpy as np
import pytest

from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
from eulerian_vesicle.model.shapes import spheroid
from eulerian_vesicle.numerics import spectral
from eulerian_vesicle.numerics.fft import make_transform
from eulerian_vesicle.numerics.grid import Grid
from phasefield import _spectral_kernels as k
from phasefield.backend import PhaseFieldBackend


def _k1d(g):
    return tuple(np.ascontiguousarray(ka.reshape(-1)) for ka in g.k)


def _random_hat(g, T, rng, batch=()):
    return T.forward(rng.standard_normal(batch + g.shape))


@pytest.mark.parametrize("n", [(12, 10, 8), (9, 11, 7)])
def test_spectral_passes_equal_the_numpy_expressions(n):
    g = Grid(n, (2.0, 2.5, 3.0))
    T = make_transform(g.shape, threads=1)
    rng = np.random.default_rng(1)
    f_hat = _random_hat(g, T, rng)
    nyq = g.shape[-1] % 2 == 0
    # gradient
    out = np.empty((3, *f_hat.shape), complex)
    k.gradient_hat(f_hat, *_k1d(g), 1.0, out)
    np.testing.assert_allclose(out, spectral.gradient(g, f_hat), rtol=0, atol=1e-13 * np.abs(f_hat).max())
    k.gradient_hat(f_hat, *_k1d(g), 0.3, out)  # the backward FFT's 1/N, folded in
    np.testing.assert_allclose(out, 0.3 * spectral.gradient(g, f_hat), rtol=0,
                               atol=1e-13 * np.abs(f_hat).max())
    # quadratic form
    symbol = (g.k2 + 3.0) ** 2
    total = np.sum(k.quadratic(f_hat, symbol, nyq)) * g.volume / g.size**2
    assert total == pytest.approx(spectral.spectral_inner(g, f_hat, symbol * f_hat), rel=1e-13)
    # the Leray-projected norm of a vector field, projection not applied
    w_hat = _random_hat(g, T, rng, (3,))
    proj = spectral.leray_project(g, w_hat)
    norm = spectral.spectral_inner(g, proj, proj)
    got = np.sum(k.projected_norm(w_hat, *_k1d(g), nyq)) * g.volume / g.size**2
    assert got == pytest.approx(norm, rel=1e-12)
    assert got < spectral.spectral_inner(g, w_hat, w_hat)  # a projection shortens
    # the Laplacian
    lap = np.empty_like(f_hat)
    k.laplacian_hat(f_hat, g.k2, 1.0, lap)
    np.testing.assert_allclose(lap, spectral.laplacian(g, f_hat), rtol=1e-15, atol=0)
    k.laplacian_hat(f_hat, g.k2, 0.3, lap)
    np.testing.assert_allclose(lap, 0.3 * spectral.laplacian(g, f_hat), rtol=1e-15, atol=0)
    # the Adams-Bashforth sum of 1, 2 and 3 levels with constant weights
    levels = [_random_hat(g, T, rng) for _ in range(3)]
    weights = np.array([1.9, -1.1, 0.25])
    for count in (1, 2, 3):
        got = np.empty_like(f_hat)
        k.weighted_sum(weights, *levels[:count], *levels[:1] * (3 - count), count, got)
        expected = sum(c * a for c, a in zip(weights[:count], levels[:count]))
        np.testing.assert_allclose(got, expected, rtol=1e-14, atol=1e-14 * np.abs(expected).max())


@pytest.mark.parametrize("bulk", [False, True])
def test_nodal_passes_equal_the_numpy_expressions(bulk):
    """``ξ = G' + λV' + μS'`` and ``u·∇φ`` from their passes equal numpy's expressions."""
    rng = np.random.default_rng(3)
    shape = (7, 6, 5)
    gp, vp, sp = (rng.standard_normal(shape) for _ in range(3))
    u, grad = rng.standard_normal((3, *shape)), rng.standard_normal((3, *shape))
    xi = np.empty(shape)
    k.potential(gp, sp if bulk else vp, sp, 0.7, -1.3, bulk, xi)
    np.testing.assert_allclose(xi, gp + 0.7 * (1.0 if bulk else vp) - 1.3 * sp, rtol=1e-15, atol=1e-15)
    adv = np.empty(shape)
    k.transport(u, grad, adv)
    np.testing.assert_allclose(adv, np.einsum("a...,a...->...", u, grad), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("bulk", [False, True])
def test_nodal_sums_equal_numpy_dot_products(bulk):
    rng = np.random.default_rng(2)
    shape = (7, 6, 5)
    vp, sp = rng.standard_normal(shape), rng.standard_normal(shape)
    grad, u, u_prev = (rng.standard_normal((3, *shape)) for _ in range(3))
    v = np.ones(shape) if bulk else vp
    acc = k.flow_rates(sp if bulk else vp, sp, grad, u, u_prev, True, bulk).sum(axis=0)
    gu, gp = np.einsum("a...,a...->...", grad, u), np.einsum("a...,a...->...", grad, u_prev)
    np.testing.assert_allclose(acc, [np.sum(v * gu), np.sum(sp * gu), np.sum(v * gp), np.sum(sp * gp)],
                               rtol=1e-12)
    gram = k.gram(sp if bulk else vp, sp, bulk).sum(axis=0)
    np.testing.assert_allclose(gram, [np.sum(v * v), np.sum(v * sp), np.sum(sp * sp)], rtol=1e-12)


def test_backend_results_through_the_passes_equal_its_numpy_path(monkeypatch):
    """Force, quadratic form and tension norm: compiled and numpy paths of the same backend."""
    g = Grid.cube(24)
    T = make_transform(g.shape, threads=1)
    physics = MembranePhysics(area=ConstraintSpec("multipliers"), volume=ConstraintSpec("multipliers"))
    b = PhaseFieldBackend(g, T, physics)
    x, y, z = g.coords
    state = b.initialize(np.broadcast_to(spheroid(x, y, z, 1.2, 1.7), g.shape).copy())
    compiled = (b.force(state), b._quadratic_form(state.phi_hat), b.tension_coupling(state))
    monkeypatch.setattr(PhaseFieldBackend, "_compiled", lambda self, *a: False)
    fresh = b.initialize(np.broadcast_to(spheroid(x, y, z, 1.2, 1.7), g.shape).copy())
    reference = (b.force(fresh), b._quadratic_form(fresh.phi_hat), b.tension_coupling(fresh))
    np.testing.assert_allclose(compiled[0], reference[0], rtol=1e-13, atol=1e-13 * np.abs(reference[0]).max())
    assert compiled[1] == pytest.approx(reference[1], rel=1e-13)
    assert compiled[2] == pytest.approx(reference[2], rel=1e-12)


@pytest.mark.parametrize("volume_functional", ["interface", "bulk"])
def test_projection_lands_on_the_constraints_as_the_functional_measures_them(volume_functional):
    """The FFT-free Newton iterations put the functionals of ``functional_terms`` on target.

    A spheroid's phase field displaced off both targets (a 2 % swelling of the distance
    and a random ripple, which makes the projection start again from new directions) is
    projected; the area and volume that the full functional
    (a separate code path: ``Δφ`` by FFT, sums on the nodes) measures at the result
    must equal the targets to 1e-12 relative, and the booked energy change must be the
    difference of the energies the functional gives before and after.
    """
    from phasefield.functional import functional_terms

    g = Grid.cube(24)
    T = make_transform(g.shape, threads=1)
    physics = MembranePhysics(area=ConstraintSpec("multipliers"), volume=ConstraintSpec("multipliers"))
    b = PhaseFieldBackend(g, T, physics, volume_functional=volume_functional)
    x, y, z = g.coords
    s0 = b.initialize(np.broadcast_to(spheroid(x, y, z, 1.3, 1.6), g.shape).copy())
    rng = np.random.default_rng(3)
    ripple = 0.01 * rng.standard_normal(g.shape)  # on the grid scale: the plane of the first directions
    d = np.broadcast_to(spheroid(x, y, z, 1.3 * 1.02, 1.6 * 1.02), g.shape) + ripple  # holds no root
    phi = np.tanh(d / (np.sqrt(2.0) * b.interface_width))
    phi_hat = T.forward(phi)
    before = functional_terms(g, T, phi, b.params, phi_hat)
    assert abs(before.area / s0.area_target - 1) > 1e-3  # off target to begin with
    phi_c, phi_c_hat, terms, upkeep = b._project(phi, phi_hat, s0.area_target, s0.volume_target)
    after = functional_terms(g, T, phi_c, b.params, T.forward(phi_c))
    assert after.area == pytest.approx(s0.area_target, rel=1e-12)
    assert after.volume == pytest.approx(s0.volume_target, rel=1e-12, abs=1e-12 * g.volume)
    np.testing.assert_allclose(T.backward(phi_c_hat), phi_c, atol=1e-12)
    assert upkeep == pytest.approx(after.bending_energy - before.bending_energy, rel=1e-10)
