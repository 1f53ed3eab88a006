"""ETD schemes on scalar ODEs with closed-form solutions (one symbol per array entry)."""

import numpy as np
import pytest

from eulerian_vesicle.numerics.timestepping import PHI_SERIES_THRESHOLD, ExponentialIntegrator, phi_functions


def test_phi_functions_accurate_on_both_sides_of_the_series_switch():
    z = np.array(
        [-50.0, -1.0, -0.3, -2 * PHI_SERIES_THRESHOLD, -PHI_SERIES_THRESHOLD * 0.999, -1e-5, 0.0, 1e-3]
    )
    e, p1, p2 = phi_functions(z)
    # reference: the defining integrals φ1 = ∫₀¹ e^{z(1-s)} ds, φ2 = ∫₀¹ s e^{z(1-s)} ds
    from scipy.integrate import quad

    for i, zi in enumerate(z):
        ref1 = quad(lambda s: np.exp(zi * (1 - s)), 0, 1, epsabs=0, epsrel=1e-13)[0]
        ref2 = quad(lambda s: s * np.exp(zi * (1 - s)), 0, 1, epsabs=0, epsrel=1e-13)[0]
        assert p1[i] == pytest.approx(ref1, rel=1e-12)
        assert p2[i] == pytest.approx(ref2, rel=1e-12)
    assert p1[z == 0][0] == 1.0 and p2[z == 0][0] == 0.5
    assert np.all(e == np.exp(z))


def _run(integrator, y0, forcing, t_end, dt):
    """Integrate y' = c y + forcing(t) with a fixed step.

    The forcing does not depend on y, so the history of a warm start is exact:
    ``N(−h), N(−2h)``.  (A cold start begins with etd1, whose local O(h²) error caps a
    multistep run at global order 2 — see ``test_cold_start_caps_etd3_at_order_two``.)
    """
    y = np.array(y0, dtype=float)
    history = tuple((forcing(-j * dt) * np.ones_like(y), dt) for j in (1, 2))[: integrator.history_length]
    n = int(round(t_end / dt))
    for i in range(n):
        f = forcing(i * dt) * np.ones_like(y)
        y = integrator.advance(y, f, history, dt)
        history = integrator.push(history, f, dt, integrator.history_length)
    return y


def test_constant_forcing_is_integrated_exactly():
    c = np.array([-100.0, -1.0, 0.0, -1e-9])
    y0 = np.array([1.0, 2.0, 3.0, 4.0])
    exact = np.where(
        c != 0, np.exp(c * 1.0) * y0 + 0.7 * np.expm1(c * 1.0) / np.where(c != 0, c, 1.0), y0 + 0.7
    )
    for scheme in ("etd1", "etd2", "etd3"):
        y = _run(ExponentialIntegrator(c, scheme), y0, lambda t: 0.7, 1.0, 0.1)
        assert np.abs(y - exact).max() < 1e-13


@pytest.mark.parametrize("scheme,order", [("etd1", 1), ("etd2", 2), ("etd3", 3)])
def test_observed_order_on_stiff_oscillatory_forcing(scheme, order):
    """Solve y' = c y + sin t with a stiff, a moderate and a nearly neutral mode."""
    c = np.array([-50.0, -2.0, -0.01])
    y0 = np.array([1.0, -1.0, 0.5])
    t = 2.0
    # ∫₀ᵗ e^{c(t−s)} sin s ds = (e^{ct} − c sin t − cos t)/(1 + c²)
    exact = np.exp(c * t) * y0 + (np.exp(c * t) - c * np.sin(t) - np.cos(t)) / (1 + c**2)
    errs = [
        np.abs(_run(ExponentialIntegrator(c, scheme), y0, np.sin, t, dt) - exact).max()
        for dt in (0.02, 0.01, 0.005)
    ]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print(scheme, "errors", errs, "rates", rates)
    assert np.all(rates > order - 0.1), rates


@pytest.mark.parametrize("scheme,order", [("etd2", 2), ("etd3", 3)])
def test_variable_step_keeps_the_order(scheme, order):
    """Steps cycling h, h/2, 3h/4 (a CFL-controlled run) keep the design order."""
    c = np.array([-5.0, -0.5])
    y0 = np.array([1.0, 1.0])
    t_end = 1.5
    exact = np.exp(c * t_end) * y0 + (np.exp(c * t_end) - c * np.sin(t_end) - np.cos(t_end)) / (1 + c**2)
    errs = []
    for h in (0.04, 0.02, 0.01):
        integ = ExponentialIntegrator(c, scheme)
        # warm start (see _run): levels at −0.75h and −1.25h, as if the cycle had run
        y, t, i = y0.copy(), 0.0, 0
        history = ((np.sin(-0.75 * h) * np.ones(2), 0.75 * h), (np.sin(-1.25 * h) * np.ones(2), 0.5 * h))
        history = history[: integ.history_length]
        while t < t_end - 1e-12:
            dt = min(h * (1.0, 0.5, 0.75)[i % 3], t_end - t)
            f = np.sin(t) * np.ones(2)
            y = integ.advance(y, f, history, dt)
            history = integ.push(history, f, dt, integ.history_length)
            t, i = t + dt, i + 1
        errs.append(np.abs(y - exact).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > order - 0.1), (errs, rates)


def test_cold_start_caps_etd3_at_order_two():
    """From a cold start (etd1, then etd2, then etd3) etd3 is second order globally.

    The start's local O(h²) error makes etd3 second order globally, with a smaller
    constant than etd2 (documented in :mod:`eulerian_vesicle.numerics.timestepping`).
    """
    c = np.array([-50.0, -2.0])
    y0 = np.array([1.0, -1.0])
    t = 2.0
    exact = np.exp(c * t) * y0 + (np.exp(c * t) - c * np.sin(t) - np.cos(t)) / (1 + c**2)

    def cold(scheme, dt):
        integ = ExponentialIntegrator(c, scheme)
        y, hist = y0.copy(), ()
        for i in range(int(round(t / dt))):
            f = np.sin(i * dt) * np.ones(2)
            y = integ.advance(y, f, hist, dt)
            hist = integ.push(hist, f, dt, integ.history_length)
        return np.abs(y - exact).max()

    e3 = [cold("etd3", dt) for dt in (0.02, 0.01, 0.005)]
    rates = np.log2(np.array(e3[:-1]) / np.array(e3[1:]))
    assert np.all(np.abs(rates - 2) < 0.15), rates
    assert e3[-1] < cold("etd2", 0.005)


def imaginary_axis_growth(scheme, theta, steps=400):
    """Per-step growth of ``y' = iθy/Δt`` under a zero-symbol scheme (Adams–Bashforth), Δt = 1."""
    integ = ExponentialIntegrator(np.zeros(1), scheme)
    y, hist = np.array([1.0 + 0j]), ()
    for _ in range(steps):
        n = 1j * theta * y
        y = integ.advance(y, n, hist, 1.0)
        hist = integ.push(hist, n, 1.0, integ.history_length)
    return abs(y[0]) ** (1 / steps)


def test_adams_bashforth_limits_and_imaginary_axis():
    """With c = 0 the schemes are Adams–Bashforth 1–3; AB3 damps on the imaginary axis up to θ ≈ 0.72.

    On the imaginary axis (explicit advection) AB2 amplifies every mode while AB3 damps
    up to θ ≈ 0.72 — the reason etd3 is the default.
    """
    integ = ExponentialIntegrator(np.zeros(1), "etd3")
    c = integ.coefficients(0.1, 0.1, 0.1)
    assert [float(x[0]) for x in c.C] == pytest.approx(
        [0.1 * 23 / 12, -0.1 * 16 / 12, 0.1 * 5 / 12], rel=1e-13
    )
    c2 = ExponentialIntegrator(np.zeros(1), "etd2").coefficients(0.1, 0.1)
    assert [float(x[0]) for x in c2.C] == pytest.approx([0.15, -0.05], rel=1e-13)

    assert imaginary_axis_growth("etd2", 0.5) > 1.02
    assert imaginary_axis_growth("etd3", 0.5) < 1.0
    assert imaginary_axis_growth("etd3", 0.7) < 1.0  # AB3 is stable on the imaginary axis for θ ≤ 0.7236


def test_unknown_scheme():
    with pytest.raises(ValueError, match="scheme 'rk4' is not one of etd1, etd2"):
        ExponentialIntegrator(np.zeros(3), "rk4")


@pytest.mark.parametrize("scheme", ["etd1", "etd2", "etd3"])
def test_coefficients_from_distinct_values_equal_per_entry(scheme):
    """The φ-functions are evaluated on the symbol's distinct values and spread back, bit for bit.

    The multipliers equal those of the closed formulas evaluated entry by entry, bit
    for bit, across the series threshold and for a constant symbol.
    """
    rng = np.random.default_rng(3)
    levels = -np.concatenate([[0.0], np.geomspace(1e-6, 1e3, 40)])
    symbol = rng.choice(levels, size=(6, 7, 5))  # repeated values, in any order
    h, h1, h2 = 0.013, 0.011, 0.017
    for sym in (symbol, np.zeros((4, 3))):
        integ = ExponentialIntegrator(sym, scheme=scheme)
        c = integ.coefficients(h, h1, h2)
        third = scheme == "etd3"
        E, p1, p2, *p3 = phi_functions(sym * h, with_phi3=third)
        assert c.E.shape == sym.shape and np.array_equal(c.E, E)
        if scheme == "etd1":
            assert np.array_equal(c.C[0], h * p1)
        elif scheme == "etd2":
            b = (h * h / h1) * p2
            assert np.array_equal(c.C[0], h * p1 + b) and np.array_equal(c.C[1], -b)
        else:
            q = h * h * h1 * p2 + 2 * h**3 * p3[0]
            assert np.array_equal(c.C[2], q / (h2 * (h1 + h2)))


@pytest.mark.parametrize("scheme", ["etd2", "etd3"])
def test_etd2rk_corrector_is_the_etd2_formula_at_a_negative_step(scheme):
    """Check the ETD2RK corrector against the textbook two-stage form.

    ETD2RK (Cox & Matthews eq. (22)): ``a = E y + h φ₁ N(y)``,
    ``y⁺ = a + h φ₂ (N(a) − N(y))``.  Its corrector is the variable-step ETD2 update with
    ``N(a)`` as the previous term at ``h_p = −h``, ``C = (h φ₁ − h φ₂, h φ₂)``: the
    multipliers, and one step of ``advance`` on a nonlinear ODE, against the textbook
    two-stage form, across the φ-series switch.
    """
    c = -np.concatenate([[0.0], np.geomspace(1e-4, 1e3, 30)])
    h = 0.013
    integ = ExponentialIntegrator(c, scheme)
    corr = integ.etd2rk_corrector(h)
    E, p1, p2 = phi_functions(c * h)
    assert len(corr.C) == 2
    assert np.array_equal(corr.E, E)
    np.testing.assert_allclose(corr.C[0], h * p1 - h * p2, rtol=1e-14, atol=0)
    np.testing.assert_allclose(corr.C[1], h * p2, rtol=1e-14, atol=0)

    def n(y):
        return np.sin(3 * y) - y**2

    y = np.linspace(-1.0, 2.0, c.size)
    a = E * y + h * p1 * n(y)
    textbook = a + h * p2 * (n(a) - n(y))
    predictor = integ.advance(y, n(y), (), h)
    assert np.array_equal(predictor, E * y + integ.coefficients(h).C[0] * n(y))
    np.testing.assert_allclose(predictor, a, rtol=1e-14, atol=1e-15)
    corrected = integ.advance(y, n(y), ((n(predictor), -h),), h)
    np.testing.assert_allclose(corrected, textbook, rtol=1e-13, atol=1e-15)
    with pytest.raises(ValueError, match="ETD2RK needs a scheme with a history slot"):
        ExponentialIntegrator(c, "etd1").etd2rk_corrector(h)


def test_etd2rk_start_makes_a_cold_etd3_run_third_order():
    """Check the order of a cold ``etd3`` run started by ETD2RK on a nonlinear ODE.

    ``y' = c y − y²`` (exact: ``y = c y₀ e^{ct}/(c − y₀ + y₀ e^{ct})``) from a cold
    start: one ETD2RK step, one ETD2, then ETD3 is third order (the exponential-Euler
    start gives second order, ``test_cold_start_caps_etd3_at_order_two``).
    """
    c = np.array([-50.0, -2.0, -0.3])
    y0 = np.array([1.0, -0.5, 0.8])
    t = 2.0
    exact = c * y0 * np.exp(c * t) / (c - y0 + y0 * np.exp(c * t))

    def n(y):
        return -y * y

    errs = []
    for dt in (0.02, 0.01, 0.005):
        integ = ExponentialIntegrator(c, "etd3")
        ny = n(y0)
        a = integ.advance(y0, ny, (), dt)
        y = integ.advance(y0, ny, ((n(a), -dt),), dt)
        hist = integ.push((), ny, dt, integ.history_length)
        for _ in range(int(round(t / dt)) - 1):
            f = n(y)
            y = integ.advance(y, f, hist, dt)
            hist = integ.push(hist, f, dt, integ.history_length)
        errs.append(np.abs(y - exact).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print("ETD2RK-started etd3 errors", errs, "rates", rates)
    assert np.all(rates > 2.85), (errs, rates)
