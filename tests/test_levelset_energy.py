"""The averaged (and localized) Helfrich energy of the level sets and its force.

* The force is the exact gradient of the discrete energy, with the sign that closes the
  energy law: along ``ρ_t = −v·∇ρ``, ``dF/dt = −∫ f·v`` to round-off (central
  differences in time, any smooth v).
* Its continuum limit is the paper's ``−w(ρ)(Δ_Σ H + 2H(H² − K))∇ρ``: the gap closes
  like ``δ²``, and at fixed ``δ`` the discrete force converges spectrally in ``N``.
* The localized energy of nested spheres (spheroids) is ``2E = 4π`` (``2E(spheroid)``),
  and a sphere feels a pure gradient force (the Leray projection vanishes with ``N``).
"""

import math

import numpy as np
import pytest
from scipy.special import erf

from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics import spectral as sp
from eulerian_vesicle.numerics.grid import Grid
from levelset.energy import averaged_bending_energy, bending_force, helfrich_potential
from levelset.geometry import LevelSetParameters, LocalizationWindow

from .conftest import random_smooth


def _trig_indicator(grid, amplitude=0.5):
    """Return a trigonometric ρ with a closed, ellipsoid-like zero level.

    Modes ``|n| ≤ 1``: exactly periodic and resolved.  Its critical values are ``±0.6``
    (centre and nearest saddles) and beyond, so a window ``|ρ| < 0.5`` never reaches them.
    """
    x, y, z = grid.coords
    return amplitude * (1.2 - 1.2 * (1 - np.cos(x)) - 1.5 * (1 - np.cos(y)) - 1.8 * (1 - np.cos(z)))


def _quadric_indicator(grid, equatorial, polar, width=0.6):
    """Return ``λ(√π/2) erf(q/λ)`` with ``q = ℓ(1 − (x² + y²)/a² − z²/c²)``.

    Every level set is a spheroid with the aspect of ``(a, c)`` (a sphere for ``a = c``;
    ``ℓ`` makes ``q ≈`` distance for a sphere), periodic to round-off by the profile.
    """
    x, y, z = grid.coords
    ell = 0.5 * (equatorial + polar) / 2
    q = ell * (1 - (x * x + y * y) / equatorial**2 - z * z / polar**2)
    return width * math.sqrt(math.pi) / 2 * erf(q / width)


FD_CASES = {
    "all-levels": LevelSetParameters(gradient_regularization=0.1),
    "localized": LevelSetParameters(gradient_regularization=1e-2, localization=LocalizationWindow(0.4)),
    "all-levels-filtered": LevelSetParameters(gradient_regularization=0.1, filter="exponential"),
    "localized-peskin-filtered": LevelSetParameters(
        gradient_regularization=1e-2, localization=LocalizationWindow(0.4, power=1), filter="exponential"
    ),
}


@pytest.mark.parametrize("name", list(FD_CASES))
def test_force_is_the_exact_discrete_gradient_with_the_closing_sign(name, transform_factory):
    """(F(ρ + s ρ_t) − F(ρ − s ρ_t))/2s → −∫ f·v for ρ_t = −v·∇ρ (the discrete (5.3)).

    The central difference has an O(s²) error (measured 2e-5, 2e-6, 2e-7, 2e-8 relative
    at s = 1e-3, 3e-4, 1e-4, 3e-5 for the all-level energy); Richardson extrapolation
    of s = 1e-3 and 5e-4 removes it, leaving 4.0e-10, 9.9e-13, 4.4e-10, 5.1e-12 for the
    four cases: the force is the exact discrete gradient, to 9–12 digits.  The text's
    sign, f = +(…)∇ρ, would give the opposite rate.
    """
    params = FD_CASES[name]
    rng = np.random.default_rng(5)
    grid = Grid.cube(32)
    T = transform_factory(grid.shape)
    bump = random_smooth(grid, T, rng, kmax=3)
    rho = _trig_indicator(grid) + 0.05 * bump / np.abs(bump).max()
    v = random_smooth(grid, T, rng, kmax=2, batch=(3,))
    v /= np.abs(v).max()
    rho_hat = T.forward(rho)
    result = bending_force(grid, T, rho_hat, params)
    grad_rho = T.backward(sp.gradient(grid, rho_hat))
    rho_t = -np.einsum("i...,i...->...", v, grad_rho)

    def central(s):
        f_plus = averaged_bending_energy(grid, T, T.forward(rho + s * rho_t), params)
        f_minus = averaged_bending_energy(grid, T, T.forward(rho - s * rho_t), params)
        return (f_plus - f_minus) / (2 * s)

    rate_fd = (4 * central(5e-4) - central(1e-3)) / 3
    rate = -sp.inner(grid, result.force, v)
    assert result.energy == pytest.approx(averaged_bending_energy(grid, T, rho_hat, params), rel=1e-14)
    assert abs(rate) > 5e-3 * abs(result.energy)  # a genuine deformation, not a null test
    assert rate_fd == pytest.approx(rate, rel=1e-8), (rate_fd, rate, abs(rate_fd / rate - 1))


def test_force_costs_twenty_ffts(transform_factory):
    """Count FFTs: 10 for the geometry (ρ, ∇ρ, ∇²ρ), 3 + 6 for V and T, 1 for μ."""

    class Counting:
        def __init__(self, inner):
            self.inner, self.count = inner, 0

        def _tally(self, a, core):
            self.count += int(np.prod(a.shape[: a.ndim - core]))

        def forward(self, a, out=None):
            self._tally(a, 3)
            return self.inner.forward(a, out)

        def backward(self, a_hat, out=None, overwrite_input=False, normalized=True):
            self._tally(a_hat, 3)
            return self.inner.backward(a_hat, out, overwrite_input, normalized)

    grid = Grid.cube(16)
    rho_hat = transform_factory(grid.shape).forward(_trig_indicator(grid))
    for params, expected in [
        (LevelSetParameters(), 20),
        (LevelSetParameters(localization=LocalizationWindow(0.4)), 20),
        (LevelSetParameters(filter="exponential"), 23),
        (LevelSetParameters(filter="exponential", localization=LocalizationWindow(0.4)), 24),
    ]:
        counting = Counting(transform_factory(grid.shape))
        bending_force(grid, counting, rho_hat, params)
        assert counting.count == expected, (params, counting.count)


@pytest.mark.parametrize(
    "equatorial, polar",
    [(1.5, 1.5), (1.2, 1.2), (1.6, 1.0)],
    ids=["sphere-1.5", "sphere-1.2", "oblate-1.6-1.0"],
)
def test_localized_energy_is_twice_the_bending_energy_of_each_level(equatorial, polar, transform_factory):
    """Check ``F = 2E`` of each level for nested similar spheroids.

    All levels of the quadric indicator are similar spheroids, so ``∫w = 1`` gives
    ``F = 2E`` exactly in the continuum (``4π`` for spheres).  Measured relative errors
    (δ = 1e-3, half-width 0.3) for the three cases: N = 32: 6e-3; N = 48: 7e-5, 4e-5,
    3e-4; N = 64: 7.8e-7, 1.2e-6, 1.5e-6.  (δ = 1e-2 adds the δ² bias, 5e-5.)
    """
    grid = Grid.cube(64)
    T = transform_factory(grid.shape)
    rho = _quadric_indicator(grid, equatorial, polar)
    params = LevelSetParameters(gradient_regularization=1e-3, localization=LocalizationWindow(0.3))
    energy = averaged_bending_energy(grid, T, T.forward(rho), params)
    reference = 2 * shapes.spheroid_reference(equatorial, polar).bending_energy
    assert energy == pytest.approx(reference, rel=1e-5)


def _potential_gaps(n, deltas, window, transform_factory):
    """Return max over |ρ| < 0.3 of |μ − μ_paper| / max |μ_paper| for each δ."""
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    rho = _trig_indicator(grid)
    rho_hat = T.forward(rho)
    band = np.abs(rho) < 0.3
    gaps = []
    for delta in deltas:
        params = LevelSetParameters(gradient_regularization=delta, localization=window)
        result = bending_force(grid, T, rho_hat, params)
        paper = helfrich_potential(grid, T, rho_hat, params, geometry=result.geometry)
        gaps.append(np.abs(result.potential - paper)[band].max() / np.abs(paper[band]).max())
    return gaps


def test_force_tends_to_the_papers_form_like_delta_squared(transform_factory):
    """μ_δ = −w(ρ)(Δ_Σ H + 2H(H² − K)) + O(δ²) on the membrane.

    Measured gaps (N = 64, |ρ| < 0.3): localized (half-width 0.5) 1.53 at δ = 0.4, 0.361
    at δ = 0.2 (ratio 4.24; at N = 96 also 0.092 at δ = 0.1, ratio 4.0); all levels
    0.279 at δ = 0.4, 0.171 at δ = 0.3 (ratio 1.63 for (4/3)² = 1.78; at N = 96, 0.084
    at δ = 0.2).  Smaller δ needs finer grids: the paper's form differentiates the peaks
    of H_δ at the critical points of ρ.
    """
    localized = _potential_gaps(64, (0.4, 0.2), LocalizationWindow(0.5), transform_factory)
    assert localized[0] / localized[1] == pytest.approx(4.0, rel=0.15), localized
    all_levels = _potential_gaps(64, (0.4, 0.3), None, transform_factory)
    assert all_levels[0] / all_levels[1] == pytest.approx((4 / 3) ** 2, rel=0.15), all_levels


@pytest.mark.slow
def test_force_tends_to_the_papers_form_at_high_resolution(transform_factory):
    localized = _potential_gaps(96, (0.2, 0.1), LocalizationWindow(0.5), transform_factory)
    assert localized[1] < 0.1 and localized[0] / localized[1] == pytest.approx(4.0, rel=0.15), localized
    all_levels = _potential_gaps(96, (0.3, 0.2), None, transform_factory)
    assert all_levels[1] < 0.1 and all_levels[0] / all_levels[1] == pytest.approx(2.25, rel=0.15), all_levels


def test_localized_force_converges_spectrally(transform_factory):
    """Check that at fixed δ the discrete μ converges to its continuum limit.

    Errors against N = 96 at the common nodes, relative to max |μ| (δ = 0.1, half-width 0.5): measured 3.9e-1,
    9.4e-2, 5.5e-3 at N = 24, 32, 48 (faster than any power: ×4 then ×17).
    """
    params = LevelSetParameters(gradient_regularization=0.1, localization=LocalizationWindow(0.5))
    potentials = {}
    for n in (24, 48, 96):
        grid = Grid.cube(n)
        T = transform_factory(grid.shape)
        potentials[n] = bending_force(grid, T, T.forward(_trig_indicator(grid)), params).potential
    fine = potentials[96]
    scale = np.abs(fine).max()
    # 32 does not nest in 96: compare 24 → 48, a factor 2 in N
    errors = [np.abs(potentials[n] - fine[:: 96 // n, :: 96 // n, :: 96 // n]).max() / scale
              for n in (24, 48)]
    assert errors[1] < 1e-2 and errors[0] / errors[1] > 30, errors


def _sphere_leray_residual(n, params, transform_factory):
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    sphere = bending_force(grid, T, T.forward(_quadric_indicator(grid, 1.5, 1.5, width=0.7)), params)
    oblate = bending_force(grid, T, T.forward(_quadric_indicator(grid, 1.6, 1.0, width=0.7)), params)
    f_hat = T.forward(sphere.force)
    p_f = sp.leray_project(grid, f_hat)
    scale_hat = T.forward(oblate.force)
    return math.sqrt(sp.spectral_inner(grid, p_f, p_f) / sp.spectral_inner(grid, scale_hat, scale_hat))


def test_a_sphere_feels_a_pure_gradient_force(transform_factory):
    """Check that the Leray projection of a sphere's force vanishes with N.

    Every level of a radial ρ is a sphere, so the bending force is radial: a gradient
    that the pressure absorbs, and a fluid at rest stays at rest.  ‖P f_sphere‖ relative
    to the force on an oblate spheroid of similar size (localized, δ = 1e-2, half-width
    0.45): measured 8.4e-1, 2.2e-1, 1.1e-2, 1.6e-4 at N = 32, 48, 64, 96 — set by how
    well the window w(ρ) is resolved.  The all-level energy does worse (δ = 0.2: 2.5e-1,
    1.1e-1, 3.8e-2, 2.7e-3; δ = 0.1: 3.0e-1 … 1.7e-2 at N = 96): its force also carries
    the critical regions of ρ.
    """
    params = LevelSetParameters(gradient_regularization=1e-2, localization=LocalizationWindow(0.45))
    residuals = [_sphere_leray_residual(n, params, transform_factory) for n in (48, 64)]
    assert residuals[1] < 2e-2 and residuals[0] / residuals[1] > 10, residuals


@pytest.mark.slow
def test_a_sphere_feels_a_pure_gradient_force_at_high_resolution(transform_factory):
    params = LevelSetParameters(gradient_regularization=1e-2, localization=LocalizationWindow(0.45))
    assert _sphere_leray_residual(96, params, transform_factory) < 1e-3
