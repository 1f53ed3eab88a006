"""Phase-field energies G_ε, S_ε, V and their variations .

Every expected value comes from a formula, never from the code under test:

* the variations are the exact gradients of the discrete energies, checked by
  centred differences made exact by Richardson extrapolation (``G(φ + sv)`` is a
  polynomial of degree 6 in ``s``, ``S`` of degree 4);
* for ``φ = tanh(d/(√2ε))`` on a sphere of radius ``R`` the continuum values are known
  in closed form at every ε (with ``m₂ = π²/6 − 1 = ⟨d²⟩/ε²`` of the weight ``φ'²``):
  ``G_ε = 2π(1 − √2κR)² + 4π m₂ κ²ε²``, ``S_ε = 4πR² + 4π m₂ ε²``,
  enclosed volume ``4πR³/3 + (2π³/3) R ε²``, up to ``exp(−√2 gap/ε)`` box tails;
* on shapes whose parallel surfaces differ the bias expansion of
  ``studies/calibration/phasefield_epsilon_bias.py`` (coarea over parallel surfaces):
  ``G_ε = E + a₂ε² + a₄ε⁴ + …`` and ``S_ε = A + m₂ ε² ∫K dS`` (no ε² term on a torus).
"""

import math
from functools import lru_cache

import numpy as np
import pytest
from scipy.integrate import quad

from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics import spectral as sp
from eulerian_vesicle.numerics.fft import make_transform
from eulerian_vesicle.numerics.grid import Grid
from phasefield import functional as pf
from studies.calibration import phasefield_epsilon_bias as bias

from .conftest import random_smooth

M2 = math.pi**2 / 6 - 1  # ⟨d²⟩/ε² of w_ε ∝ sech⁴(d/√2ε)


def _transform(n):
    return make_transform((n, n, n), threads=2, planner_effort="FFTW_ESTIMATE")


class CountingTransform:
    """Wraps a transform and counts its FFTs."""

    def __init__(self, inner):
        self.inner = inner
        self.forward_calls = 0
        self.backward_calls = 0

    def forward(self, a, out=None):
        """Count, then forward."""
        self.forward_calls += 1
        return self.inner.forward(a, out)

    def backward(self, a_hat, out=None, overwrite_input=False, normalized=True):
        """Count, then backward."""
        self.backward_calls += 1
        return self.inner.backward(a_hat, out, overwrite_input, normalized)

    def empty_spectral(self, batch=()):
        """Return an aligned spectral array (no FFT)."""
        return self.inner.empty_spectral(batch)

    def empty_real(self, batch=()):
        """Return an aligned real array (no FFT)."""
        return self.inner.empty_real(batch)

    @property
    def calls(self):
        """Forward plus backward transforms so far."""
        return self.forward_calls + self.backward_calls


# --- parameters -----------------------------------------------------------------------


def test_parameters_validate_and_freeze():
    """Bad ε or κ is rejected; a κ field is frozen; the normalizations are 8√2/3, 2√2/3."""
    with pytest.raises(ValueError, match="interface_width"):
        pf.PhaseFieldParameters(0.0)
    with pytest.raises(ValueError, match="interface_width"):
        pf.PhaseFieldParameters(float("nan"))
    with pytest.raises(ValueError, match="spontaneous_curvature"):
        pf.PhaseFieldParameters(0.1, np.array([0.0, np.inf]))
    field = np.zeros((4, 4, 4))
    p = pf.PhaseFieldParameters(0.1, field)
    assert not p.spontaneous_curvature.flags.writeable
    assert not p.has_spontaneous_curvature
    assert pf.PhaseFieldParameters(0.1, 0.2).has_spontaneous_curvature
    assert pf.BENDING_NORMALIZATION == pytest.approx(8 * math.sqrt(2) / 3, rel=1e-15)
    assert pf.AREA_NORMALIZATION == pytest.approx(2 * math.sqrt(2) / 3, rel=1e-15)


# --- (a) the variations are the exact gradients of the discrete energies -------------


def _richardson_derivative(energy, phi, v, s0, degree):
    """``d/ds E(φ + s v)`` at 0 for a polynomial ``E`` of the given degree in ``s``.

    The centred difference ``D(s) = g₁ + g₃s² + g₅s⁴ + …`` is an even polynomial of
    degree ``degree − 1``; solving for its constant term from ``s0/2^j`` is exact.
    """
    m = (degree + 1) // 2  # number of unknowns g1, g3, ...
    s = s0 / 2.0 ** np.arange(m)
    diffs = np.array([(energy(phi + si * v) - energy(phi - si * v)) / (2 * si) for si in s])
    vander = np.stack([s ** (2 * j) for j in range(m)], axis=1)
    return float(np.linalg.solve(vander, diffs)[0]), float(diffs[0])


def _kappa(kind, grid):
    x, y, z = grid.coords
    if kind == "zero":
        return 0.0
    if kind == "constant":
        return 0.4
    return 0.3 * np.sin(x) * np.cos(z) + 0.1 * np.cos(2 * y)  # a prescribed κ(x)


@pytest.mark.parametrize("kappa_kind", ["zero", "constant", "field"])
def test_variations_are_exact_discrete_gradients(kappa_kind, transform_factory, rng):
    """Centred differences of G_ε, S_ε, V along random directions match ∫E'v to ≥ 9 digits.

    φ: tanh profile of the spheroid (1.25, 2.0) at N = 32, ε = 2.5h.  Directions: two
    random smooth fields (modes ≤ 4) and one white-noise field (the identity holds for
    any grid function, since Δ_h is a symmetric matrix).  s0 = 0.1 (|v| ≤ 1): with the
    exact polynomial extrapolation the truncation error is zero, and round-off in
    E(φ ± sv)/s stays ≈ 1e-13 relative.  The raw centred difference at s = 0.1 is
    reported to show that the extrapolation is doing real work.
    """
    grid = Grid.cube(32)
    T = transform_factory(grid.shape)
    eps = 2.5 * grid.spacing[0]
    params = pf.PhaseFieldParameters(eps, _kappa(kappa_kind, grid))
    phi = shapes.tanh_profile(shapes.spheroid(*grid.coords, 1.25, 2.0), eps)
    terms = pf.functional_terms(grid, T, phi, params)
    energies = {
        "G": (lambda f: pf.bending_energy(grid, T, f, params), terms.bending_variation, 6),
        "S": (lambda f: pf.area_functional(grid, T, f, params), terms.area_variation, 4),
        "V": (lambda f: pf.volume_functional(grid, f, "bulk"), pf.volume_variation(grid, kind="bulk"), 1),
        "Vg": (lambda f: pf.volume_functional(grid, f, "interface"), terms.volume_variation, 3),
    }
    directions = [random_smooth(grid, T, rng, kmax=4) for _ in range(2)]
    directions.append(rng.standard_normal(grid.shape))
    for v in directions:
        v = v / np.abs(v).max()
        scale = sp.inner(grid, np.abs(v), np.ones(grid.shape))
        for name, (energy, variation, degree) in energies.items():
            exact = sp.inner(grid, variation, v)
            extrapolated, raw = _richardson_derivative(energy, phi, v, 0.1, degree)
            if name in ("V", "Vg"):  # ∫v may be ≈ 0: compare with ∫|v|
                assert abs(extrapolated - exact) < 1e-12 * scale
                continue
            rel = abs(extrapolated - exact) / abs(exact)
            assert rel < 1e-9, (name, kappa_kind, rel, abs(raw - exact) / abs(exact))


def test_gradient_energy_is_the_spectral_gradient_up_to_nyquist(transform_factory, rng):
    """⟨φ, −Δ_h φ⟩ (used in S_h) vs Σ_h |∇_h φ|² (Nyquist-free gradient).

    Equal to round-off for a field without Nyquist content.  For a smooth periodic tanh
    sphere (R = 1.5, image sum, N = 64) they differ by the Nyquist modes only:
    1.6e-8 relative at ε = 1.5h, 4e-12 at ε = 2.5h (asserted: 1e-7 and 1e-10).
    """
    grid = Grid.cube(64)
    T = transform_factory(grid.shape)

    def relative_gap(phi):
        phi_hat = T.forward(phi)
        grad = T.backward(sp.gradient(grid, phi_hat))
        laplace_form = sp.spectral_inner(grid, phi_hat, grid.k2 * phi_hat)
        return abs(sp.inner(grid, grad, grad) - laplace_form) / laplace_form

    assert relative_gap(random_smooth(grid, T, rng, kmax=6)) < 1e-13
    for ratio, tol in ((1.5, 1e-7), (2.5, 1e-10)):
        eps = ratio * grid.spacing[0]
        phi = bias.periodic_tanh_profile(grid, lambda x, y, z: shapes.sphere(x, y, z, 1.5), eps)
        assert relative_gap(phi) < tol, ratio


def test_functional_terms_share_work_and_count_ffts(transform_factory):
    """functional_terms equals the single functions to round-off, in 4 FFTs (3 with φ̂)."""
    grid = Grid.cube(24)
    inner = transform_factory(grid.shape)
    eps = 2.5 * grid.spacing[0]
    params = pf.PhaseFieldParameters(eps, 0.2)
    phi = shapes.tanh_profile(shapes.torus(*grid.coords, math.sqrt(2), 1.0), eps)
    T = CountingTransform(inner)
    terms = pf.functional_terms(grid, T, phi, params)
    assert (T.forward_calls, T.backward_calls) == (2, 2)
    T = CountingTransform(inner)
    pf.functional_terms(grid, T, phi, params, phi_hat=inner.forward(phi))
    assert T.calls == 3
    for fn, expected_calls in [
        (pf.bending_energy, 2), (pf.curvature_field, 2), (pf.bending_energy_and_variation, 4),
        (pf.area_functional, 1), (pf.area_variation, 2),
    ]:
        T = CountingTransform(inner)
        fn(grid, T, phi, params)
        assert T.calls == expected_calls, fn.__name__

    G, G_var = pf.bending_energy_and_variation(grid, inner, phi, params)
    assert terms.bending_energy == pytest.approx(G, rel=1e-14)
    assert terms.bending_energy == pytest.approx(pf.bending_energy(grid, inner, phi, params), rel=1e-14)
    assert terms.area == pytest.approx(pf.area_functional(grid, inner, phi, params), rel=1e-13)
    assert terms.volume == pytest.approx(pf.volume_functional(grid, phi), rel=1e-14)  # summation order
    np.testing.assert_array_equal(terms.volume_variation, pf.volume_variation(grid, phi))
    np.testing.assert_allclose(terms.bending_variation, G_var, rtol=0, atol=1e-12 * np.abs(G_var).max())
    alone = pf.bending_variation(grid, inner, phi, params)
    np.testing.assert_allclose(terms.bending_variation, alone, rtol=0, atol=1e-12 * np.abs(G_var).max())
    S_var = pf.area_variation(grid, inner, phi, params)
    np.testing.assert_allclose(terms.area_variation, S_var, rtol=0, atol=1e-12 * np.abs(S_var).max())
    np.testing.assert_allclose(terms.curvature, pf.curvature_field(grid, inner, phi, params), rtol=0,
                               atol=1e-12 * np.abs(terms.curvature).max())
    xi = pf.chemical_potential(terms, volume_multiplier=0.7, area_multiplier=-1.3)
    np.testing.assert_allclose(xi, G_var + 0.7 * terms.volume_variation - 1.3 * S_var, rtol=0,
                               atol=1e-12 * np.abs(xi).max())
    assert pf.enclosed_volume(grid, phi) == pytest.approx(0.5 * (terms.volume + grid.volume), rel=1e-15)


# --- (b) normalization on spheres ------------------------------------------------------

#: Allowed |error| / reference per N at ε = 0.15 (ε/h = 1.15, 1.53, 2.29): spectral
#: convergence of the profile's discretization (measured: G 9e-5, 4e-7, 2e-7 at most).
SPHERE_TOL = {48: 2e-4, 64: 2e-6, 96: 1e-6}


@pytest.mark.parametrize("radius", [1.5, 2.0])
def test_sphere_normalization(radius):
    """G_ε → 2π, S_ε → 4πR² + 4πm₂ε², V_encl → 4πR³/3 + (2π³/3)Rε² as N grows at ε = 0.15.

    The continuum values are exact for the tanh profile of a sphere at any ε (every
    parallel sphere has ∫½H² = 2π; Steiner for the area; the odd part of the profile
    for the volume), up to the box tails ≈ 2exp(−√2(π − R)/ε): 4e-7 (R = 1.5) and
    4e-5 (R = 2), which bound the volume error (ulps otherwise).
    """
    eps = 0.15
    g_exact = 2 * math.pi
    s_exact = 4 * math.pi * radius**2 + 4 * math.pi * M2 * eps**2
    v_exact = 4 / 3 * math.pi * radius**3 + 2 * math.pi**3 / 3 * radius * eps**2
    tail = 2 * math.exp(-math.sqrt(2) * (math.pi - radius) / eps)
    for n, tol in SPHERE_TOL.items():
        grid = Grid.cube(n)
        T = _transform(n)
        phi = shapes.tanh_profile(shapes.sphere(*grid.coords, radius), eps)
        terms = pf.functional_terms(grid, T, phi, pf.PhaseFieldParameters(eps))
        assert abs(terms.bending_energy - g_exact) < tol * g_exact, (n, terms.bending_energy - g_exact)
        assert abs(terms.area - s_exact) < tol * s_exact, (n, terms.area - s_exact)
        v_enc = pf.enclosed_volume(grid, phi, "bulk")
        assert abs(v_enc - v_exact) < max(tol, tail) * v_exact, (n, v_enc - v_exact)
    # the diffuse offsets from the sharp values are real and of the predicted size
    assert terms.area - 4 * math.pi * radius**2 == pytest.approx(4 * math.pi * M2 * eps**2, rel=1e-6)
    volume_offset = 2 * math.pi**3 / 3 * radius * eps**2
    assert v_enc - 4 / 3 * math.pi * radius**3 == pytest.approx(volume_offset, rel=1e-3)
    # the interface functional g = (3φ − φ³)/2: bias 4 I_g ε² ∫H dS with
    # 4 I_g = 4∫_0^∞ (1 − g(tanh s)) s ds = π²/6 − 1 = m₂ (quadrature below), i.e.
    # 2.55 times smaller than the bulk functional's π²/6
    four_ig = 4 * quad(lambda s: (1 - (3 * math.tanh(s) - math.tanh(s) ** 3) / 2) * s, 0, 40)[0]
    assert four_ig == pytest.approx(M2, rel=1e-10)
    v_int = pf.enclosed_volume(grid, phi)  # the default: the interface functional
    assert v_int - 4 / 3 * math.pi * radius**3 == pytest.approx(
        four_ig * eps**2 * 4 * math.pi * radius, rel=1e-3
    )


def test_sphere_spontaneous_curvature_enters_as_sqrt2_kappa():
    """With κ ≠ 0 the tanh sphere gives G_ε = 2π(1 − √2κR)² + 4πm₂κ²ε² exactly.

    W = φ'(d)(Δd + 2√2κ) for the tanh profile, so (2.1)'s sharp limit is
    ∫½(H − √2κ)² dS, not ∫½(H − κ)²: the naive 2π(1 − κR)² is off by 30 % here.
    """
    radius, eps, kappa = 1.5, 0.15, 0.3
    n = 96  # ε/h = 2.3: discretization error 4e-10 (3e-6 at N = 64)
    grid = Grid.cube(n)
    phi = shapes.tanh_profile(shapes.sphere(*grid.coords, radius), eps)
    exact = 2 * math.pi * (1 - math.sqrt(2) * kappa * radius) ** 2 + 4 * math.pi * M2 * kappa**2 * eps**2
    naive = 2 * math.pi * (1 - kappa * radius) ** 2
    for k in (kappa, np.full(grid.shape, kappa)):  # constant and as a field
        g = pf.bending_energy(grid, _transform(n), phi, pf.PhaseFieldParameters(eps, k))
        assert g == pytest.approx(exact, rel=1e-8)
        assert abs(g - naive) > 0.25 * naive


# --- (c) the ε bias on shapes whose parallel surfaces differ --------------------------


@lru_cache(maxsize=None)
def _case(name):
    return bias.CASES[name]()


@lru_cache(maxsize=None)
def _measure(name, n, ratio, periodic=True):
    return bias.measure(_case(name), n, ratio * 2 * math.pi / n, periodic=periodic)


def test_bias_coefficients_match_closed_forms():
    """The bias references are right: a₂ of the Clifford torus and the surface quadratures.

    a₂ = 2π²m₂/r² is the closed form of m₂ e''(0)/2 for the parallel tori (R, r − s);
    the quadratures reproduce the sharp E, ∫K dS and A, and e(s) by quadrature the
    torus's closed form.
    """
    torus, spheroid = _case("clifford_torus"), _case("prolate_spheroid")
    a2, _ = bias.bias_coefficients(torus)
    assert a2 == pytest.approx(2 * math.pi**2 * M2, rel=1e-12)
    for case in (torus, spheroid):
        ref = case.reference
        assert case.surface_integral(lambda h, k: 0.5 * h * h) == pytest.approx(ref.bending_energy, rel=1e-11)
        assert case.surface_integral(lambda h, k: k) == pytest.approx(ref.gauss_integral, abs=1e-10)
        assert case.surface_integral(lambda h, k: 1.0 + 0 * h) == pytest.approx(ref.area, rel=1e-11)
    # the quadrature of e(s) agrees with the torus's closed form away from the horn torus
    quad_e = sum(torus.area_weights * 0.5 * (torus.mean_curvature - torus.gauss_curvature * 0.2) ** 2
                 / (1 - 2 * torus.mean_curvature * 0.2 + torus.gauss_curvature * 0.04))
    assert quad_e == pytest.approx(torus.parallel_bending(0.2), rel=1e-10)


def test_area_and_volume_biases_are_steiner_terms():
    """S_ε = A + m₂ε²∫K dS and (V + |Ω|)/2 = Vol + (π²/6)ε²∫H dS, at N = 64, ε = 1.5h.

    Area: no bias on the torus (χ = 0): its genus-0 counterpart 4πm₂ε²/A = 3.3e-3 must
    exceed the measured |S − A|/A a hundredfold; 4πm₂ε² on the spheroid.  Volume: the
    phase field's enclosed volume exceeds the sharp one by 3.6 % (torus) and 5.2 %
    (spheroid) here, and by 10 % and 14.5 % at ε = 2.5h; the formula must hold to 1e-4
    (torus: the axis) and 1e-6 (spheroid), measured 4.5e-5 and 6e-8.
    """
    torus = _measure("clifford_torus", 64, 1.5)
    assert abs(torus["area_rel_error"]) < 3e-5
    assert abs(torus["area_rel_error"]) < 0.01 * 4 * math.pi * M2 * torus["eps"] ** 2 / torus["area_sharp"]
    spheroid = _measure("prolate_spheroid", 64, 1.5)
    assert spheroid["area"] == pytest.approx(spheroid["area_steiner"], rel=1e-6)
    assert spheroid["area_rel_error"] > 5e-3  # the Steiner offset itself (6.3e-3) is visible
    for row, tol in ((torus, 1e-4), (spheroid, 1e-6)):
        assert abs(row["volume_enclosed"] - row["volume_predicted"]) < tol * row["volume_sharp"]
        assert row["volume_enclosed"] - row["volume_sharp"] > 0.03 * row["volume_sharp"]


@pytest.mark.parametrize(
    "name, ratios, ratio_hi, parallel_tol",
    [
        # ε = 0.147, 0.196, 0.245: the spheroid's focal depth a²/c = 0.78 is ≥ 3.2ε
        ("prolate_spheroid", (1.5, 2.0, 2.5), 1.25, (1e-5, 2e-4, 1e-3)),
        # ε = 0.098, 0.123, 0.147: the torus's axis (depth −0.414) is ≥ 2.8ε away
        ("clifford_torus", (1.0, 1.25, 1.5), 1.45, (1e-3, 1.5e-3, 5e-3)),
    ],
)
def test_bending_bias_is_eps_squared_with_the_predicted_coefficient(name, ratios, ratio_hi, parallel_tol):
    """At N = 64, ε/h varied: (G_ε − E)/(a₂ε²) → 1 from above as ε decreases.

    a₂ = m₂∫½(H² − K)(4H² − K) dS is the coarea prediction; the a₄ε⁴ term (a₄/a₂ = 2.1
    spheroid, 7.5 torus) raises the ratio at the larger ε.  Asserted: the ratio lies in
    [1, ratio_hi], decreases with ε, varies by less than a factor 1.5 over the sweep,
    the fitted exponent is in [1.7, 2.6] (2 plus the ε⁴ correction), and the grid value
    agrees with the all-orders parallel-surface integral within ``parallel_tol`` relative
    (what remains is the part of the profile that reaches the medial axis).
    """
    rows = [_measure(name, 64, r) for r in ratios]
    ratio = [r["bias_over_leading"] for r in rows]
    assert all(1.0 < q < ratio_hi for q in ratio), ratio
    assert ratio[0] < ratio[1] < ratio[2], ratio
    assert max(ratio) / min(ratio) < 1.5
    errors = [r["bending"] - r["bending_sharp"] for r in rows]
    exponent = bias.fitted_exponent([r["eps"] for r in rows], errors)
    assert 1.7 < exponent < 2.6, exponent
    for r, tol in zip(rows, parallel_tol):
        gap = abs(r["bending"] - r["bending_parallel"]) / r["bending_sharp"]
        assert gap < tol, (r["eps"], gap)


def test_clifford_torus_bias_at_the_papers_resolution():
    """64³, ε = 2.5h: the issue's ≈ 18 % is what a plain tanh(d) gives (18.4 %).

    Of it, the ε² term explains 7.8 %, all regular parallel tori 9.5 %; the rest comes
    from the profile reaching the torus's axis (the hole radius R − r = 0.41 is only
    1.7ε) and, for the plain profile, 2.2 % from its crease on the box faces, which the
    periodic image sum removes (16.2 %).
    """
    plain = _measure("clifford_torus", 64, 2.5, periodic=False)
    smooth = _measure("clifford_torus", 64, 2.5, periodic=True)
    assert 0.17 < plain["bending_rel_error"] < 0.20, plain["bending_rel_error"]
    assert 0.15 < smooth["bending_rel_error"] < 0.175, smooth["bending_rel_error"]
    leading = smooth["bending_leading"] / smooth["bending_sharp"] - 1
    assert leading == pytest.approx(2 * M2 * smooth["eps"] ** 2, rel=1e-12)  # 7.8 %
    assert smooth["bending_rel_error"] > 2 * leading


def test_study_quick_runs(tmp_path):
    """The study script's --quick mode writes its CSV, figure and summary."""
    assert bias.main(["--out", str(tmp_path), "--quick"]) == 0
    for name in ("epsilon_bias.csv", "epsilon_bias.png", "summary.md"):
        assert (tmp_path / name).stat().st_size > 0
    lines = (tmp_path / "epsilon_bias.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * (len(bias.QUICK_N) + len(bias.QUICK_RATIOS))


# --- slow: the large grids --------------------------------------------------------------


@pytest.mark.slow
def test_fixed_ratio_sweep_reaches_the_asymptotic_regime():
    """ε = 2.5h, N = 64, 96, 128 (ε = 0.245, 0.164, 0.123).

    Spheroid: ratio (G − E)/(a₂ε²) = 1.20, 1.065, 1.034; local exponent 96 → 128 in
    [1.7, 2.3]; grid = parallel-surface integral to 1e-5 at N = 128.  Torus: ratio
    2.08, 1.55, 1.22 and local exponent 2.8 — faster than ε² because the axis term
    falls like exp(−1.17/ε); the area error falls below 1e-6 (no ε² term).
    """
    sph = [_measure("prolate_spheroid", n, 2.5) for n in (64, 96, 128)]
    tor = [_measure("clifford_torus", n, 2.5) for n in (64, 96, 128)]

    def local_exponent(rows):
        a, b = rows[-2], rows[-1]
        return math.log(a["bending_rel_error"] / b["bending_rel_error"]) / math.log(a["eps"] / b["eps"])

    ratios = [r["bias_over_leading"] for r in sph]
    assert ratios == sorted(ratios, reverse=True)
    assert 1.0 < sph[-1]["bias_over_leading"] < 1.06
    assert 1.7 < local_exponent(sph) < 2.3
    assert abs(sph[-1]["bending"] - sph[-1]["bending_parallel"]) < 1e-5 * sph[-1]["bending_sharp"]
    assert 1.0 < tor[-1]["bias_over_leading"] < 1.3
    assert local_exponent(tor) > 2.3
    assert abs(tor[-1]["area_rel_error"]) < 1e-6


@pytest.mark.slow
def test_torus_bending_grows_like_log_n_from_its_axis():
    """At fixed ε = 0.2454 the continuum G_ε of the tanh torus is log-divergent (axis).

    Between N = 96 and 128 the grid value grows by C log(4/3) with C from
    ``axis_log_coefficient`` (0.1455); measured ≈ 0.140.
    """
    eps = 0.2454
    case = _case("clifford_torus")
    g = {n: bias.measure(case, n, eps)["bending"] for n in (96, 128)}
    slope = (g[128] - g[96]) / math.log(128 / 96)
    assert slope == pytest.approx(bias.axis_log_coefficient(eps), rel=0.15)


@pytest.mark.parametrize("kind", ["interface", "bulk"])
@pytest.mark.parametrize("kappa", [0.0, 0.7])
def test_compiled_terms_equal_the_numpy_pieces(kind, kappa):
    """``functional_terms`` equals the numpy formulas of the pieces to round-off.

    ``functional_terms`` (two compiled passes, ``phasefield/_functional_kernels.py``)
    equals the numpy formulas of ``curvature_from_laplacian``, ``area_from_laplacian``,
    ``_bending_from_curvature`` and the volume functional to round-off, on a perturbed
    tanh profile, with and without a spontaneous curvature, for both volume functionals.
    """
    grid = Grid.cube(24)
    T = _transform(24)
    p = pf.PhaseFieldParameters(interface_width=2.5 * grid.spacing[0], spontaneous_curvature=kappa,
                                volume_functional=kind)
    d = np.broadcast_to(shapes.spheroid(*grid.coords, 1.2, 1.8), grid.shape)
    phi = np.ascontiguousarray(np.tanh(d / (math.sqrt(2) * p.interface_width))
                               + 0.01 * random_smooth(grid, T, np.random.default_rng(3), kmax=6))
    phi_hat = T.forward(phi)
    terms = pf.functional_terms(grid, T, phi, p, phi_hat)
    lap = pf.laplacian_on_nodes(grid, T, phi_hat)
    w = pf.curvature_from_laplacian(phi, lap, p)
    area, area_var = pf.area_from_laplacian(grid, phi, lap, p)
    energy, bending_var = pf._bending_from_curvature(grid, T, phi, w, p)
    assert terms.bending_energy == pytest.approx(energy, rel=1e-13)
    assert terms.area == pytest.approx(area, rel=1e-13)
    assert terms.volume == pytest.approx(pf.volume_functional(grid, phi, kind), rel=1e-13, abs=1e-12)
    for got, want in (
        (terms.curvature, w),
        (terms.bending_variation, bending_var),
        (terms.area_variation, area_var),
    ):
        assert np.abs(got - want).max() <= 1e-13 * np.abs(want).max()
    if kind == "interface":
        assert np.abs(terms.volume_variation - pf.volume_variation(grid, phi, kind)).max() <= 1e-15
    else:
        assert terms.volume_variation == 1.0
