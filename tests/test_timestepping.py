"""ETD schemes on scalar ODEs with closed-form solutions (one symbol per array entry)."""

import numpy as np
import pytest

from eulerian_vesicle.timestepping import PHI_SERIES_THRESHOLD, ExponentialIntegrator, phi_functions


def test_phi_functions_accurate_on_both_sides_of_the_series_switch():
    z = np.array([-50.0, -1.0, -0.3, -2 * PHI_SERIES_THRESHOLD, -PHI_SERIES_THRESHOLD * 0.999, -1e-5, 0.0, 1e-3])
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
    """Integrate y' = c y + forcing(t) with a fixed step."""
    y = np.array(y0, dtype=float)
    prev = None
    n = int(round(t_end / dt))
    for i in range(n):
        f = forcing(i * dt) * np.ones_like(y)
        y = integrator.step(y, f, prev, dt, dt if prev is not None else None)
        prev = f
    return y


def test_constant_forcing_is_integrated_exactly():
    c = np.array([-100.0, -1.0, 0.0, -1e-9])
    y0 = np.array([1.0, 2.0, 3.0, 4.0])
    exact = np.where(c != 0, np.exp(c * 1.0) * y0 + 0.7 * np.expm1(c * 1.0) / np.where(c != 0, c, 1.0), y0 + 0.7)
    for scheme in ("etd1", "etd2"):
        y = _run(ExponentialIntegrator(c, scheme), y0, lambda t: 0.7, 1.0, 0.1)
        assert np.abs(y - exact).max() < 1e-13


@pytest.mark.parametrize("scheme,order", [("etd1", 1), ("etd2", 2)])
def test_observed_order_on_stiff_oscillatory_forcing(scheme, order):
    """y' = c y + sin t with a stiff, a moderate and a nearly neutral mode."""
    c = np.array([-50.0, -2.0, -0.01])
    y0 = np.array([1.0, -1.0, 0.5])
    t = 2.0
    # ∫₀ᵗ e^{c(t−s)} sin s ds = (e^{ct} − c sin t − cos t)/(1 + c²)
    exact = np.exp(c * t) * y0 + (np.exp(c * t) - c * np.sin(t) - np.cos(t)) / (1 + c**2)
    errs = [np.abs(_run(ExponentialIntegrator(c, scheme), y0, np.sin, t, dt) - exact).max() for dt in (0.02, 0.01, 0.005)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print(scheme, "errors", errs, "rates", rates)
    assert np.all(rates > order - 0.1), rates


def test_variable_step_keeps_second_order():
    """Steps alternating h and h/2 (a CFL-controlled run) stay second order."""
    c = np.array([-5.0, -0.5])
    y0 = np.array([1.0, 1.0])
    t_end = 1.5
    exact = np.exp(c * t_end) * y0 + (np.exp(c * t_end) - c * np.sin(t_end) - np.cos(t_end)) / (1 + c**2)
    errs = []
    for h in (0.03, 0.015, 0.0075):
        integ = ExponentialIntegrator(c, "etd2")
        y, t, prev, hp, i = y0.copy(), 0.0, None, None, 0
        while t < t_end - 1e-12:
            dt = min(h if i % 2 == 0 else h / 2, t_end - t)
            f = np.sin(t) * np.ones(2)
            y = integ.step(y, f, prev, dt, hp)
            prev, hp, t, i = f, dt, t + dt, i + 1
        errs.append(np.abs(y - exact).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 1.9), (errs, rates)


def test_unknown_scheme():
    with pytest.raises(ValueError, match="scheme 'rk4' is not one of etd1, etd2"):
        ExponentialIntegrator(np.zeros(3), "rk4")
