"""The compiled foot points of the closest-point reinitialization (``levelset._reinit_kernels``).

* Against the numpy reference (``levelset.reinit._newton_foot_points``, the same Newton
  on the same interpolant): equal to round-off at every node in the refinement band
  (measured ≤ 1.5e-9 at 32³, and ≤ 1e-15 at 99.99 % of the nodes; the largest
  differences are at the few nodes near a medial point whose three iterations have not
  converged, where rounding is amplified).
* Against the exact distance to a sphere (R = 1.5) from an erf profile: within the
  degree-5 interpolant's error (measured 1.0e-5 at 32³ within 2λ of it, λ = 5h).
"""

from __future__ import annotations

import numpy as np

import levelset.reinit as reinit
from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics.grid import Grid
from levelset.backend import erf_profile


def _field(n):
    g = Grid.cube(n)
    d = np.broadcast_to(shapes.spheroid(*g.coords, 2.45, 0.8), g.shape).copy()
    lam = 3 * g.spacing[0]
    return g, lam, lam * 0.886 * np.tanh(d / lam) + 0.01 * lam * np.sin(3 * g.coords[0])


def test_compiled_foot_points_equal_the_numpy_reference(monkeypatch):
    g, lam, rho = _field(32)
    compiled = reinit.signed_distance(g, rho, reinit.REFINE_WIDTHS * lam, reinit.CAP_WIDTHS * lam)
    monkeypatch.setattr(reinit, "_compiled_foot_points",
                        lambda interp, y, x: reinit._newton_foot_points(interp, y, x)[0])
    reference = reinit.signed_distance(g, rho, reinit.REFINE_WIDTHS * lam, reinit.CAP_WIDTHS * lam)
    diff = np.abs(compiled - reference)
    assert np.percentile(diff, 99.9) < 1e-13
    assert diff.max() < 1e-7


def test_signed_distance_of_a_sphere():
    g = Grid.cube(32)
    r = np.sqrt(sum(c * c for c in np.broadcast_arrays(*g.coords)))
    exact = 1.5 - r
    lam = 5 * g.spacing[0]
    d = reinit.signed_distance(g, erf_profile(exact, lam), reinit.REFINE_WIDTHS * lam,
                               reinit.CAP_WIDTHS * lam)
    band = np.abs(exact) < 2 * lam
    assert np.max(np.abs(d - exact)[band]) < 3e-5


def _ellipsoid_distance(semi_axes, point):
    """Distance from ``point`` to the ellipsoid surface: densest sample, then Nelder–Mead (independent)."""
    from scipy.optimize import minimize

    a = np.asarray(semi_axes)
    th, ph = np.meshgrid(np.linspace(0, np.pi, 400), np.linspace(0, 2 * np.pi, 800), indexing="ij")

    def surface(t, p):
        return a * np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)

    samples = surface(th, ph).reshape(-1, 3)
    i = int(np.argmin(np.sum((samples - point) ** 2, axis=1)))
    start = [th.reshape(-1)[i], ph.reshape(-1)[i]]
    best = minimize(lambda v: np.sum((surface(v[0], v[1]) - point) ** 2), start, method="Nelder-Mead",
                    options={"xatol": 1e-12, "fatol": 1e-16, "maxiter": 4000})
    return float(np.sqrt(best.fun))


def test_a_foot_point_newton_loses_keeps_the_seed_distance():
    """Inside an ellipsoid (2, 1.3, 0.9) at 32³, four nodes near its focal set sent Newton to |d| = 17.9.

    Their seed's distance (an upper bound: the seed lies on Σ) is kept instead: 4.6e-3
    from the exact distance there, and every distance stays within the cap.
    """
    g = Grid.cube(32)
    axes = (2.0, 1.3, 0.9)
    x, y, z = g.coords
    rho = 1.0 - np.sqrt((x / axes[0]) ** 2 + (y / axes[1]) ** 2 + (z / axes[2]) ** 2)
    lam = 3 * g.spacing[0]
    cap = reinit.CAP_WIDTHS * lam
    d = reinit.signed_distance(g, rho, reinit.REFINE_WIDTHS * lam, cap)
    assert np.abs(d).max() <= cap * (1 + 1e-12)
    nodes = np.stack(np.meshgrid(*g.axes, indexing="ij"), axis=-1)
    for i in [(10, 14, 16), (22, 18, 16)]:
        assert abs(abs(d[i]) - _ellipsoid_distance(axes, nodes[i])) < 1e-2
    band = np.argwhere((np.abs(d) < reinit.REFINE_WIDTHS * lam) & (np.abs(rho) > 0.3))
    for i in band[np.random.default_rng(1).choice(len(band), 40, replace=False)]:
        assert abs(abs(d[tuple(i)]) - _ellipsoid_distance(axes, nodes[tuple(i)])) < 1e-4
