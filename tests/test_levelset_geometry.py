"""Level-set geometry against exact answers.

H and K of spheres, cylinders and tori, the regularized curvatures, Δ_Σ of spherical
harmonics, and Prop. 5.1.

Test indicators are smooth periodic functions whose level sets are the shapes: an erf
profile of an exact signed distance (:mod:`eulerian_vesicle.model.shapes`), flat to round-off
at the distance's kinks (centre, core circle, axis, box faces), so the geometry
converges spectrally.  Errors are measured in a band around the zero level, against
the exact curvature of the level through each node.
"""

import math

import numpy as np
import pytest
from scipy.special import erf

from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics.grid import Grid
from levelset.geometry import (
    LevelSetParameters,
    LocalizationWindow,
    filter_symbol,
    level_set_geometry,
    surface_laplacian,
    weighted_surface_laplacian,
)

from .conftest import random_smooth

#: Torus filling the 2π box evenly: core, axis and box face all π/4 from the surface.
TORUS_MAJOR, TORUS_MINOR = math.pi / 2, math.pi / 4


def _radial_indicator(grid, radius=1.5, width=0.6):
    """Smooth ρ with spheres as level sets: ``λ (√π/2) erf(q/λ)``, ``q = (R² − r²)/(2R)``.

    ``q`` is a polynomial (no kink at the centre), ``≈ R − r`` near ``r = R``; the
    profile makes ρ flat (periodic to ~1e-9) at the box faces.  Slope 1 at ρ = 0.
    """
    x, y, z = grid.coords
    r2 = x * x + y * y + z * z
    q = (radius * radius - r2) / (2 * radius)
    return width * math.sqrt(math.pi) / 2 * erf(q / width), np.sqrt(r2)


def _shape(name, grid):
    """Signed distance and the exact (H, K) of the level set through each node."""
    x, y, z = grid.coords
    with np.errstate(divide="ignore", invalid="ignore"):
        if name == "sphere":
            d = shapes.sphere(x, y, z, 1.5)
            r = 1.5 - d
            return d, 1 / r, 1 / r**2
        if name == "cylinder":
            d = shapes.cylinder(x, y, z, 1.2) + 0 * z
            r = 1.2 - d
            return d, 1 / (2 * r), 0 * r
        d = shapes.torus(x, y, z, TORUS_MAJOR, TORUS_MINOR)
        s = np.sqrt(x * x + y * y) + 0 * z  # distance to the axis
        tube = TORUS_MINOR - d  # tube radius of this level
        cos_t = (s - TORUS_MAJOR) / tube
        # inward normal: k_tube = 1/tube, k_parallel = cos θ / s
        return d, 0.5 * (1 / tube + cos_t / s), cos_t / (tube * s)


def _curvature_errors(name, n, transform_factory, width, band=0.2):
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    d, H_exact, K_exact = _shape(name, grid)
    geo = level_set_geometry(
        grid, T, T.forward(erf(d / width)), LevelSetParameters(gradient_regularization=1e-6)
    )
    near = np.abs(d) < band
    return (
        np.abs(geo.mean_curvature - H_exact)[near].max(),
        np.abs(geo.gaussian_curvature - K_exact)[near].max(),
    )


def test_sign_conventions_on_a_sphere(transform_factory):
    """ρ > 0 inside: ∇ρ and m point inward, H = +1/R, K = 1/R²; ρ → −ρ flips H only."""
    grid = Grid.cube(32)
    T = transform_factory(grid.shape)
    rho, r = _radial_indicator(grid)
    params = LevelSetParameters(gradient_regularization=1e-3)
    geo = level_set_geometry(grid, T, T.forward(rho), params)
    flipped = level_set_geometry(grid, T, T.forward(-rho), params)
    x, y, z = grid.coords
    on = np.abs(r - 1.5) < 0.15
    r = np.where(r > 0, r, 1.0)  # the centre is not on the shell; avoid 1/0
    radial = np.stack(np.broadcast_arrays(x, y, z)) / np.where(r > 0, r, 1.0)
    m_dot_r = np.sum(geo.normal * radial, axis=0)
    assert np.all(rho[r < 1.4] > 0) and np.all(rho[r > 1.6] < 0)
    assert np.abs(m_dot_r[on] + 1).max() < 1e-5
    assert np.abs(geo.mean_curvature - 1 / r)[on].max() < 1e-3
    assert np.abs(geo.gaussian_curvature - 1 / r**2)[on].max() < 1e-3
    assert np.abs(flipped.mean_curvature + geo.mean_curvature)[on].max() < 1e-12
    assert np.abs(flipped.gaussian_curvature - geo.gaussian_curvature)[on].max() < 1e-12


# Measured |error| in the band |d| < 0.2 (max norm), erf profile width 0.25 (0.2 for
# the torus); the cylinder's K vanishes identically (∂_z ≡ 0 kills the adjugate form):
#   sphere   H: 4.6e-3, 2.4e-5, 1.8e-8 (N = 32, 48, 64)   K: 6.5e-3, 2.9e-5, 2.1e-8
#   cylinder H: 4.6e-3, 2.9e-5, 1.6e-8                    K: 0
#   torus    H: 1.5e-2, 1.4e-4 (N = 48, 64); 1.6e-7 (96)  K: 3.0e-2, 3.0e-4; 5.4e-7
CURVATURE_CASES = {
    "sphere": dict(width=0.25, ns=(32, 48, 64), tol=(1e-7, 1e-7)),
    "cylinder": dict(width=0.25, ns=(32, 48, 64), tol=(1e-7, 1e-14)),
    "torus": dict(width=0.2, ns=(48, 64), tol=(5e-4, 1e-3)),
}


@pytest.mark.parametrize("name", list(CURVATURE_CASES))
def test_curvatures_of_exact_shapes_converge_spectrally(name, transform_factory):
    case = CURVATURE_CASES[name]
    errors = [_curvature_errors(name, n, transform_factory, case["width"]) for n in case["ns"]]
    table = ", ".join(f"N={n}: H {eh:.1e} K {ek:.1e}" for n, (eh, ek) in zip(case["ns"], errors))
    eh, ek = errors[-1]
    assert eh < case["tol"][0] and ek < case["tol"][1], table
    for (h0, k0), (h1, k1) in zip(errors, errors[1:]):
        assert h1 < h0 / 30, table  # ≥ 1.5 decades per step: spectral, not algebraic
        assert k1 < max(k0 / 30, 1e-14), table


@pytest.mark.slow
def test_torus_curvature_at_high_resolution(transform_factory):
    eh, ek = _curvature_errors("torus", 96, transform_factory, 0.2)
    assert eh < 1e-6 and ek < 2e-6, (eh, ek)


def test_regularized_curvatures_are_the_stated_ones(transform_factory):
    """For ρ = g(d): H_δ = ψ H − ½ψ'(d), K_δ = ψ⁴ K with ψ = g'/√(g'² + δ²)."""
    grid = Grid.cube(64)
    T = transform_factory(grid.shape)
    d, H, K = _shape("sphere", grid)
    width, delta = 0.3, 0.5
    g1 = 2 / (math.sqrt(math.pi) * width) * np.exp(-((d / width) ** 2))
    g2 = -2 * d / width**2 * g1
    psi = g1 / np.sqrt(g1**2 + delta**2)
    dpsi = delta**2 * g2 / (g1**2 + delta**2) ** 1.5
    geo = level_set_geometry(
        grid, T, T.forward(erf(d / width)), LevelSetParameters(gradient_regularization=delta)
    )
    near = np.abs(d) < 0.3
    # measured 7.2e-11 and 4.0e-11 (2.2e-3 and 1.2e-3 at N = 32)
    assert np.abs(geo.mean_curvature - (psi * H - 0.5 * dpsi))[near].max() < 1e-9
    assert np.abs(geo.gaussian_curvature - psi**4 * K)[near].max() < 1e-9
    # and the bias at the surface is the δ² one: ψ(0) = 1/√(1 + δ²/g'(0)²)
    assert abs(psi[near].max() - 1) > 1e-3


def _sphere_errors(n, transform_factory, filter_name):
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    x, y, z = grid.coords
    d = shapes.periodic_image(x, y, z, grid.lengths, shapes.sphere, 1.5)
    geo = level_set_geometry(
        grid, T, T.forward(d), LevelSetParameters(gradient_regularization=1e-2, filter=filter_name)
    )
    near = np.abs(d) < 0.3
    return np.abs(geo.mean_curvature - 1 / np.maximum(1.5 - d, 1e-3))[near].max()


def test_filter_makes_a_raw_signed_distance_converge(transform_factory):
    """Check that the exponential filter makes H of a kinked distance converge.

    A raw periodic distance (kinks at the centre and the seams) gives O(1) Gibbs
    errors in H; the exponential filter makes them converge, about like N⁻²
    (measured 0.38, 0.13, 0.034 at N = 32, 64, 128; unfiltered 0.80, 0.77, 0.76).
    """
    raw = [_sphere_errors(n, transform_factory, "none") for n in (32, 64)]
    filtered = [_sphere_errors(n, transform_factory, "exponential") for n in (32, 64)]
    assert min(raw) > 0.5, raw
    assert filtered[1] < 0.2 and filtered[0] / filtered[1] > 2.5, filtered


def test_filter_symbol_is_hou_li():
    grid = Grid.cube(16)
    sigma = filter_symbol(grid, LevelSetParameters(filter="exponential"))
    assert sigma[0, 0, 0] == 1.0
    assert sigma[8, 0, 0] == pytest.approx(math.exp(-36.0))
    assert sigma[4, 0, 0] == pytest.approx(math.exp(-36.0 * 0.5**36))
    assert filter_symbol(grid, LevelSetParameters()) is None


def _harmonics(x, y, z):
    """Harmonic homogeneous polynomials ``r^l Y_lm``: (l, P)."""
    r2 = x * x + y * y + z * z
    return [
        (1, z + 0 * x),
        (2, x * y + 0 * z),
        (2, 3 * z * z - r2),
        (3, z * (5 * z * z - 3 * r2)),
        (4, x**4 - 6 * x * x * y * y + y**4 + 0 * z),
    ]


#: Measured at N = 64, δ = 1e-4, relative to max |l(l+1) f/r²| on the shell (l = 1, 2, 2,
#: 3, 4): expanded 3.0e-7 8.7e-8 7.7e-8 7.8e-8 5.2e-8 (1.5e-5 … 1.5e-6 at δ = 1e-3,
#: ≈ the δ²/|∇ρ|² leak of the regularized operator in the normal direction);
#: divergence form 8.8e-4 1.1e-4 9.7e-6 6.7e-6 4.5e-7, limited by the unresolved cone of
#: |∇ρ|_δ P at the centre of the spheres (a critical point of ρ), not by δ.
LAPLACIAN_TOLERANCE = {"expanded": 1e-6, "divergence": 2e-3}


@pytest.mark.parametrize("form", ["divergence", "expanded"])
def test_surface_laplacian_of_spherical_harmonics(form, transform_factory):
    """On spheres, Δ_Σ (χ(r) r^l Y_lm) = −l(l+1)/r² (χ r^l Y_lm); and Δ_Σ χ(r) = 0.

    ``χ(r) = ½ erfc((r − 2)/0.25)`` is a radial cutoff (constant on each sphere) that
    makes the test functions periodic.  Errors relative to ``max |l(l+1) f / r²|`` in the
    shell ``1.2 < r < 1.8``.
    """
    grid = Grid.cube(64)
    T = transform_factory(grid.shape)
    rho, r = _radial_indicator(grid)
    geo = level_set_geometry(grid, T, T.forward(rho), LevelSetParameters(gradient_regularization=1e-4))
    x, y, z = grid.coords
    chi = 0.5 * (1 - erf((r - 2.0) / 0.25))
    shell = (r > 1.2) & (r < 1.8)
    r = np.where(r > 0, r, 1.0)  # the centre is off the shell; avoid 1/0
    radial = surface_laplacian(grid, T, geo, T.forward(chi), form=form)
    assert np.abs(radial[shell]).max() < 1e-6
    errors = []
    for degree, poly in _harmonics(x, y, z):
        f = chi * poly
        exact = -degree * (degree + 1) / r**2 * f
        lap = surface_laplacian(grid, T, geo, T.forward(f), form=form)
        errors.append(np.abs(lap - exact)[shell].max() / np.abs(exact[shell]).max())
    assert max(errors) < LAPLACIAN_TOLERANCE[form], errors
    with pytest.raises(ValueError, match="divergence, expanded"):
        surface_laplacian(grid, T, geo, T.forward(chi), form="nope")


def _symmetry_residuals(n, transform_factory, seed=7):
    rng = np.random.default_rng(seed)
    grid = Grid.cube(n)
    T = transform_factory(grid.shape)
    fields = [random_smooth(grid, T, rng, kmax=3) for _ in range(3)]
    rho, f, g = (u / np.abs(u).max() for u in fields)
    geo = level_set_geometry(grid, T, T.forward(rho), LevelSetParameters(gradient_regularization=0.1))
    f_hat, g_hat = T.forward(f), T.forward(g)
    out = []
    for weighted in (
        lambda h: weighted_surface_laplacian(grid, T, geo, h),
        lambda h: geo.gradient_norm * surface_laplacian(grid, T, geo, h, form="expanded"),
    ):
        lf, lg = weighted(f_hat), weighted(g_hat)
        a, b = np.vdot(g, lf), np.vdot(f, lg)
        out.append(abs(a - b) / max(abs(a), abs(b)))
    return out


def test_weighted_surface_laplacian_is_symmetric(transform_factory):
    """Prop. 5.1, ∫|∇ρ|(Δ_Σ f) g = ∫|∇ρ| f Δ_Σ g, for random smooth ρ, f, g.

    The divergence form is a symmetric matrix: round-off (measured 6e-16 … 3e-15 for
    N = 16 … 64).  The expanded form is symmetric only up to its discretization error,
    which the unresolved critical points of a random ρ keep at the 1e-3 level
    (measured 7.0e-2, 1.0e-1, 1.1e-3, 2.3e-3, 2.1e-3 at N = 16, 24, 32, 48, 64; modes
    |n| ≤ 3, δ = 0.1).
    """
    residuals = {n: _symmetry_residuals(n, transform_factory) for n in (16, 24, 32)}
    for n, (divergence, _) in residuals.items():
        assert divergence < 1e-12, residuals
    assert 1e-5 < residuals[32][1] < 1e-2, residuals


def test_parameters_are_validated():
    with pytest.raises(ValueError, match="gradient_regularization"):
        LevelSetParameters(gradient_regularization=-1.0)
    with pytest.raises(ValueError, match="none, exponential"):
        LevelSetParameters(filter="gaussian")
    with pytest.raises(ValueError, match="filter_order"):
        LevelSetParameters(filter_order=1.5)
    with pytest.raises(ValueError, match="half_width"):
        LocalizationWindow(half_width=0.0)
    with pytest.raises(ValueError, match="power"):
        LocalizationWindow(half_width=0.5, power=0)
    with pytest.raises(TypeError, match="LocalizationWindow"):
        LevelSetParameters(localization=0.5)


def test_zero_regularization_refuses_critical_points(transform_factory):
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    rho_hat = np.zeros(grid.spectral_shape, dtype=complex)
    rho_hat[0, 0, 0] = grid.size  # ρ ≡ 1: ∇ρ = 0 exactly
    with pytest.raises(FloatingPointError, match="choose δ > 0"):
        level_set_geometry(grid, T, rho_hat, LevelSetParameters(gradient_regularization=0.0))


@pytest.mark.parametrize("power", [1, 2, 3, 4])
def test_window_has_unit_mass_and_its_derivative(power):
    window = LocalizationWindow(half_width=0.4, power=power)
    s = np.linspace(-0.5, 0.5, 200001)
    w, dw = window.weight_and_derivative(s)
    assert np.trapezoid(w, s) == pytest.approx(1.0, abs=1e-9)
    assert np.all(w[np.abs(s) >= 0.4] == 0.0)
    fd = np.gradient(w, s)
    smooth = np.abs(np.abs(s) - 0.4) > 1e-3  # w'' jumps at the edges when p = 1
    assert np.abs(fd - dw)[smooth].max() < 1e-6 * np.abs(dw).max()
    if power == 1:  # Peskin's cosine
        assert window.weight(np.array(0.1)) == pytest.approx((1 + math.cos(math.pi * 0.1 / 0.4)) / 0.8)
