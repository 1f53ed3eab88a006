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
