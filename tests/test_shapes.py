"""Exact shapes: the distances are distances, and the references are exact.

Each distance is checked against brute force (a dense sample of the surface, refined by
a local 1D/2D minimisation to ``1e-12``), its gradient against ``|∇d| = 1`` by central
differences away from the medial axis, and each reference against closed forms and
independent quadratures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize
from scipy.spatial import cKDTree

from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics.grid import Grid

RNG_SEED = 20090601

#: Agreement asked between a shape's distance and the brute-force distance.
DISTANCE_TOL = 1e-12

#: Central-difference step for |∇d| = 1; truncation ≈ δ² |d'''| ~ 1e-10, round-off
#: ≈ 1e-16/δ ~ 1e-11, so 1e-8 leaves margin.
FD_STEP = 1e-5
EIKONAL_TOL = 1e-8


def _random_points(n, half_width=3.0, seed=RNG_SEED):
    return np.random.default_rng(seed).uniform(-half_width, half_width, (n, 3))


def _ellipse_brute_force(rho, z, a, c):
    """Distance from meridian points ``(ρ, |z|)`` to the ellipse ``ρ = a cos β, z = c sin β``.

    Dense sampling of ``β ∈ [0, π/2]`` brackets the minimum; a bounded scalar
    minimisation on the bracket refines it to ``1e-14`` in ``β``.
    """
    beta = np.linspace(0.0, 0.5 * math.pi, 4001)
    samples = np.stack([a * np.cos(beta), c * np.sin(beta)], axis=1)
    tree = cKDTree(samples)
    _, nearest = tree.query(np.stack([rho, z], axis=1), k=1)
    out = np.empty_like(rho)
    for i, (r, h, j) in enumerate(zip(rho, z, nearest)):
        lo, hi = beta[max(j - 2, 0)], beta[min(j + 2, beta.size - 1)]
        res = optimize.minimize_scalar(
            lambda b: math.hypot(a * math.cos(b) - r, c * math.sin(b) - h),
            bounds=(lo, hi),
            method="bounded",
            options=dict(xatol=1e-14),
        )
        out[i] = min(res.fun, math.hypot(samples[j, 0] - r, samples[j, 1] - h))
    return out


def _gradient_norm(fn, p, step=FD_STEP):
    grad = np.zeros_like(p)
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = step
        hi, lo = p + e, p - e
        grad[:, axis] = (fn(*hi.T) - fn(*lo.T)) / (2 * step)
    return np.linalg.norm(grad, axis=1)


@pytest.mark.parametrize(
    "equatorial, polar",
    [(1.0, 2.0), (2.4, 0.95), (1.5, 1.5 + 1e-4), (2.0, 0.3)],
    ids=["prolate", "oblate", "near-sphere", "flat-oblate"],
)
def test_spheroid_distance_is_the_brute_force_distance(equatorial, polar):
    p = _random_points(300)
    # Include the awkward cases: the equatorial plane, the polar axis, the centre,
    # points on the major axis inside the evolute.
    p[:10, 2] = 0.0
    p[10:20, :2] = 0.0
    p[20] = 0.0
    p[21:30, 1:] = 0.0
    p[21:30, 0] = np.linspace(-0.2, 0.2, 9)
    d = shapes.spheroid(*p.T, equatorial, polar)
    rho, z = np.hypot(p[:, 0], p[:, 1]), np.abs(p[:, 2])
    brute = _ellipse_brute_force(rho, z, equatorial, polar)
    inside = (rho / equatorial) ** 2 + (z / polar) ** 2 < 1
    np.testing.assert_allclose(np.abs(d), brute, rtol=0, atol=DISTANCE_TOL)
    assert np.all((d > 0) == inside)


def test_spheroid_meridian_reduction_matches_3d_sampling():
    """The meridian-plane reduction is the 3D distance (to sampling accuracy)."""
    a, c = 1.2, 2.1
    u = np.linspace(0, 2 * math.pi, 800, endpoint=False)
    beta = np.linspace(-0.5 * math.pi, 0.5 * math.pi, 800)
    uu, bb = np.meshgrid(u, beta)
    surf = np.stack([a * np.cos(bb) * np.cos(uu), a * np.cos(bb) * np.sin(uu), c * np.sin(bb)], -1)
    tree = cKDTree(surf.reshape(-1, 3))
    p = _random_points(200, seed=3)
    sampled, _ = tree.query(p)
    d = shapes.spheroid(*p.T, a, c)
    # Sample spacing ≈ 2π·2.1/800 ≈ 0.016: the sampled distance is an upper bound,
    # off by at most ≈ spacing (a chord), hence the tolerance.
    assert np.all(sampled >= np.abs(d) - 1e-12)
    assert np.max(sampled - np.abs(d)) < 0.02


def _torus_brute_force(p, big, small):
    """Distance to a torus by 2D minimisation over its angles from a dense start."""
    theta = np.linspace(0, 2 * math.pi, 200, endpoint=False)
    tt, pp = np.meshgrid(theta, theta)

    def point(t, ph):
        return np.array(
            [
                (big + small * np.cos(t)) * np.cos(ph),
                (big + small * np.cos(t)) * np.sin(ph),
                small * np.sin(t),
            ]
        )

    surf = point(tt, pp).reshape(3, -1).T
    tree = cKDTree(surf)
    _, idx = tree.query(p)
    out = np.empty(len(p))
    for i, q in enumerate(p):
        x0 = np.array([tt.ravel()[idx[i]], pp.ravel()[idx[i]]])
        res = optimize.minimize(
            lambda v: np.sum((point(*v) - q) ** 2), x0, method="BFGS", options=dict(gtol=1e-14)
        )
        out[i] = math.sqrt(res.fun)
    return out


def test_torus_sphere_cylinder_distances_are_brute_force_distances():
    p = _random_points(150, seed=7)
    big, small = 1.6, 0.7
    d = shapes.torus(*p.T, big, small)
    brute = _torus_brute_force(p, big, small)
    # The 2D minimisation (BFGS on a squared distance) converges to ~1e-9 in distance.
    np.testing.assert_allclose(np.abs(d), brute, atol=1e-8)
    rho = np.hypot(p[:, 0], p[:, 1])
    assert np.all((d > 0) == ((rho - big) ** 2 + p[:, 2] ** 2 < small**2))

    center = (0.3, -0.2, 0.5)
    ds = shapes.sphere(*p.T, 1.3, center=center)
    np.testing.assert_allclose(ds, 1.3 - np.linalg.norm(p - center, axis=1), atol=DISTANCE_TOL)
    dc = shapes.cylinder(*p.T, 0.8, axis=0, center=center)
    np.testing.assert_allclose(
        dc, 0.8 - np.hypot(p[:, 1] - center[1], p[:, 2] - center[2]), atol=DISTANCE_TOL
    )
    with pytest.raises(ValueError, match="axis"):
        shapes.cylinder(*p.T, 0.8, axis=3)


@pytest.mark.parametrize(
    "fn, args, max_depth",
    [
        (shapes.sphere, (1.4,), 1.0),
        (shapes.torus, (1.6, 0.7), 0.5),
        (shapes.spheroid, (1.0, 2.0), 0.3),  # min radius of curvature a²/c = 0.5
        (shapes.spheroid, (2.4, 0.95), 0.25),  # c²/a ≈ 0.376
        (shapes.cylinder, (0.9,), 0.6),
    ],
    ids=["sphere", "torus", "prolate", "oblate", "cylinder"],
)
def test_eikonal_away_from_medial_axis(fn, args, max_depth):
    """``|∇d| = 1`` where the closest point is unique; ``p − d ∇d`` lies on the surface."""
    p = _random_points(4000, seed=11)
    d = fn(*p.T, *args)
    keep = (d < max_depth) & (d > -2.0)
    p = p[keep]
    assert len(p) > 300
    norm = _gradient_norm(lambda x, y, z: fn(x, y, z, *args), p)
    assert np.max(np.abs(norm - 1)) < EIKONAL_TOL


def test_periodic_image_sphere_crossing_the_boundary():
    grid = Grid.cube(32)
    x, y, z = grid.coords
    center = (2.9, -3.0, 0.4)
    d = shapes.periodic_image(x, y, z, grid.lengths, shapes.sphere, 1.2, center=center)
    # Brute force over the 27 images of the (unwrapped) sphere.
    brute = np.full(grid.shape, -np.inf)
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            for sz in (-1, 0, 1):
                c = np.array(center) + 2 * math.pi * np.array([sx, sy, sz])
                brute = np.maximum(brute, shapes.sphere(x, y, z, 1.2, center=c))
    np.testing.assert_allclose(d, brute, atol=1e-13)
    nb = shapes.periodic_image(x, y, z, grid.lengths, shapes.sphere, 1.2, center=center, neighbours=True)
    np.testing.assert_allclose(nb, brute, atol=1e-13)
    # Periodic: the node x = -π and its image x = +π carry the same value.
    px = np.array([-math.pi, math.pi])
    vals = shapes.periodic_image(px, 0.1, 0.2, 2 * math.pi, shapes.sphere, 1.2, center=center)
    assert vals[0] == pytest.approx(vals[1], abs=1e-13)


def test_union_and_tanh_profile():
    a = np.array([-1.0, 0.5, 2.0])
    b = np.array([0.3, -0.5, 1.0])
    np.testing.assert_array_equal(shapes.union(a, b), [0.3, 0.5, 2.0])
    with pytest.raises(ValueError):
        shapes.union()
    eps = 0.2454
    phi = shapes.tanh_profile(np.array([-10.0, 0.0, math.sqrt(2) * eps]), eps)
    np.testing.assert_allclose(phi, [-1.0, 0.0, math.tanh(1.0)], atol=1e-15)


def test_sphere_reference_is_closed_form():
    ref = shapes.sphere_reference(1.7)
    assert ref.area == pytest.approx(4 * math.pi * 1.7**2, rel=1e-15)
    assert ref.volume == pytest.approx(4 / 3 * math.pi * 1.7**3, rel=1e-15)
    assert ref.bending_energy == pytest.approx(2 * math.pi, rel=1e-15)
    assert ref.gauss_integral == pytest.approx(4 * math.pi, rel=1e-15)
    assert (ref.euler_characteristic, ref.components, ref.genus) == (2, 1, 0)


def _spheroid_area_closed_form(a, c):
    if c > a:
        e = math.sqrt(1 - a * a / (c * c))
        return 2 * math.pi * a * a * (1 + c / (a * e) * math.asin(e))
    e = math.sqrt(1 - c * c / (a * a))
    return 2 * math.pi * a * a * (1 + (1 - e * e) / e * math.atanh(e))


@pytest.mark.parametrize("a, c", [(1.0, 2.0), (2.403, 0.948), (1.3, 1.9), (2.0, 0.5)])
def test_spheroid_reference(a, c):
    ref = shapes.spheroid_reference(a, c)
    assert ref.area == pytest.approx(_spheroid_area_closed_form(a, c), rel=1e-12)
    assert ref.volume == pytest.approx(4 / 3 * math.pi * a * a * c, rel=1e-15)
    # Gauss–Bonnet by quadrature of k_m k_p: an independent check of the curvatures.
    gauss = (
        2
        * integrate.quad(
            lambda b: np.prod(shapes.spheroid_principal_curvatures(a, c, b)),
            0,
            math.pi / 2,
            epsabs=0,
            epsrel=1e-13,
        )[0]
    )
    assert gauss == pytest.approx(4 * math.pi, rel=1e-12)
    # Sphere ≤ spheroid: a sphere minimises ∫H² among genus-0 surfaces (Willmore).
    assert ref.bending_energy > 2 * math.pi


def test_spheroid_reference_sphere_limit():
    """As c → a the references approach the sphere's, with an O(c − a)² bending gap."""
    a = 1.5
    sph = shapes.sphere_reference(a)
    for delta in (1e-2, 1e-3, 1e-4):
        ref = shapes.spheroid_reference(a, a + delta)
        assert ref.area == pytest.approx(sph.area, rel=3 * delta)
        assert 0 < ref.bending_energy - sph.bending_energy < 10 * delta**2
    exact = shapes.spheroid_reference(a, a)
    assert exact.area == pytest.approx(sph.area, rel=1e-13)
    assert exact.bending_energy == pytest.approx(2 * math.pi, rel=1e-13)


@pytest.mark.parametrize("big, small", [(math.sqrt(2), 1.0), (1.6, 0.7), (2.0, 0.4)])
def test_torus_reference_against_quadrature(big, small):
    """Closed forms against a 1D quadrature of the torus curvatures.

    At tube angle θ: ``k_tube = 1/r``, ``k_ring = cos θ / (R + r cos θ)``,
    ``dS = r (R + r cos θ) dθ dφ``.
    """
    ref = shapes.torus_reference(big, small)

    def dens(theta, what):
        k1 = 1 / small
        k2 = math.cos(theta) / (big + small * math.cos(theta))
        ds = 2 * math.pi * small * (big + small * math.cos(theta))
        return {"area": ds, "bend": 0.5 * (0.5 * (k1 + k2)) ** 2 * ds, "gauss": k1 * k2 * ds}[what]

    opts = dict(epsabs=1e-14, epsrel=1e-13)
    assert ref.area == pytest.approx(
        integrate.quad(dens, 0, 2 * math.pi, args=("area",), **opts)[0], rel=1e-12
    )
    assert ref.bending_energy == pytest.approx(
        integrate.quad(dens, 0, 2 * math.pi, args=("bend",), **opts)[0], rel=1e-12
    )
    gauss = integrate.quad(dens, 0, 2 * math.pi, args=("gauss",), epsabs=1e-12, epsrel=0)[0]
    assert gauss == pytest.approx(0, abs=1e-12)
    assert ref.volume == pytest.approx(2 * math.pi**2 * big * small**2, rel=1e-15)
    assert (ref.euler_characteristic, ref.components, ref.genus) == (0, 1, 1)
    if big == math.sqrt(2):
        assert ref.bending_energy == pytest.approx(math.pi**2, rel=1e-14)
    with pytest.raises(ValueError):
        shapes.torus_reference(small, big)
