"""The sharp-interface axisymmetric reference (:mod:`eulerian_vesicle.model.axisymmetric`).

Checks: exact gradients; the sphere and the quasi-spherical limit (small-deformation
theory); spectral convergence in the number of modes; area and volume recomputed
independently (polyline of a resampled meridian; a revolved ``trimesh`` mesh); the
energy quadrature on an exact spheroid against adaptive quadrature; the published
branch crossings of Seifert, Berndl & Lipowsky, Phys. Rev. A 44, 1182 (1991); the
multipliers against a finite difference of ``E(v)``; the signed distance.
"""

import dataclasses
import math
import time

import numpy as np
import pytest
import trimesh
from scipy import integrate

from eulerian_vesicle.model import axisymmetric as ax
from eulerian_vesicle.model.shapes import spheroid_reference

#: Published crossings (SBL 1991, spontaneous-curvature model at c0 = 0):
#: prolate = oblate at v = 0.652, oblate = stomatocyte at v = 0.591.
SBL_PROLATE_OBLATE = 0.652
SBL_OBLATE_STOMATOCYTE = 0.591
#: Tolerance asked of our crossings against the published ones.
CROSSING_TOL = 0.01

#: Converged E/2π measured with this module (n = 16 symmetric, 128 stomatocyte);
#: they are regression values, each agreeing to < 1e-9 with a solve at more modes.
CONVERGED = {
    ("prolate", 0.9): 1.1896440328,
    ("oblate", 0.7): 1.6991110500,
    ("stomatocyte", 0.591): 1.9787480977,
}

#: Resampling of the meridian for the independent area/volume check; the polyline's
#: error is ``O((L/n)²) ≈ 1e-8`` relative.
RESAMPLE_POINTS = 20001
MEASURE_RTOL = 1e-6


@pytest.fixture(scope="module")
def shapes():
    """One solution per branch (R0 = 1 except the stomatocyte, A = 2)."""
    return {
        "prolate": ax.solve_shape(0.8, "prolate"),
        "oblate": ax.solve_shape(0.65, "oblate"),
        "stomatocyte": ax.solve_shape(0.58, "stomatocyte", area=2.0),
    }


# --- discretization ------------------------------------------------------------------


@pytest.mark.parametrize("symmetric", [True, False])
def test_gradients_match_central_differences(symmetric):
    """The exact gradients of E, v and r(1) agree with central differences."""
    disc = ax._discretization(symmetric, 10)
    rng = np.random.default_rng(7)
    a = 0.05 * rng.standard_normal(10) / disc.wavenumbers
    _, _, _, g_e, g_v, g_c = ax._measures(disc, a)
    h = 1e-6
    fd = np.empty((10, 3))
    for k in range(10):
        e = np.zeros(10)
        e[k] = h
        plus = np.array(ax._measures(disc, a + e, grad=False)[:3])
        minus = np.array(ax._measures(disc, a - e, grad=False)[:3])
        fd[k] = (plus - minus) / (2 * h)
    for got, col in ((g_e, 0), (g_v, 1), (g_c, 2)):
        np.testing.assert_allclose(got, fd[:, col], rtol=1e-6, atol=1e-8)


def test_clenshaw_curtis_integrates_polynomials_exactly():
    """The spectral integration matrix is exact on polynomials of the node degree."""
    t, integ, w = ax.clenshaw_curtis(20)
    for p in range(21):
        np.testing.assert_allclose(integ @ t**p, t ** (p + 1) / (p + 1), atol=1e-14)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)


def test_sphere_quadrature_is_exact():
    """``a = 0`` is the sphere: E = 2π and v = 1 to round-off on both ansätze."""
    # a = 0 is the sphere; E = 2π, v = 1 to round-off, on both ansätze.
    for symmetric in (True, False):
        energy, v, closure, *_ = ax._measures(ax._discretization(symmetric, 4), np.zeros(4), grad=False)
        assert energy / (2 * math.pi) == pytest.approx(1.0, abs=1e-13)
        assert v == pytest.approx(1.0, abs=1e-13)
        assert abs(closure) < 1e-14


# --- the sphere limit ------------------------------------------------------------------


@pytest.mark.parametrize("branch", ax.BRANCHES)
def test_v_equal_one_is_the_sphere(branch):
    """At v = 1 every branch returns the sphere of the requested area."""
    shape = ax.solve_shape(1.0, branch, area=3.0)
    assert shape.energy_normalized == pytest.approx(1.0, abs=1e-6)
    radius = math.sqrt(3.0 / (4 * math.pi))
    np.testing.assert_allclose(np.hypot(shape.r, shape.z), radius, rtol=1e-13)


@pytest.mark.parametrize("branch", ["prolate", "oblate"])
def test_quasi_spherical_limit(branch):
    """Small deformations: ``E/2π ≈ 1 + 2(1 − v)``, ``σ R0² → −3/2``, ``p R0³ → −3``.

    For ``F = (κ/2)∮(2H)²`` a mode ``u Y_2m`` costs ``12 κ u²`` and adds ``2 u² R²`` of
    area at fixed volume (Milner & Safran, Phys. Rev. A 36, 4371 (1987)), while
    ``1 − v ≈ 3 ΔA / (8π R²)``: ``F/8πκ − 1 ≈ 2 (1 − v)``.  The l = 2 instability of the
    sphere sits at ``Σ R²/κ = −6``, i.e. ``σ R0² = −6/4`` in our normalization, and
    ``p = 2σ/R`` (Laplace).  Prolate and oblate differ at order ``(1 − v)^{3/2}``.
    """
    for dv in (1e-3, 1e-4):
        shape = ax.solve_shape(1.0 - dv, branch)
        slope = (shape.energy_normalized - 1.0) / dv
        assert slope == pytest.approx(2.0, rel=3 * math.sqrt(dv))
        assert shape.tension == pytest.approx(-1.5, rel=3 * math.sqrt(dv))
        assert shape.pressure == pytest.approx(-3.0, rel=3 * math.sqrt(dv))
    assert abs(shape.energy_normalized - 1.0) < 3e-4  # v = 0.9999


# --- convergence -----------------------------------------------------------------------


@pytest.mark.parametrize("branch, v", [("prolate", 0.9), ("oblate", 0.7)])
def test_symmetric_branches_converge_spectrally(branch, v):
    """Error vs modes ``n = 3, 4, 5`` (wavenumbers up to ``2n``): at least a decade per mode.

    A finite-difference scheme would gain a constant factor per doubling (order 2);
    the observed algebraic rate ``log(e3/e5)/log(5/3)`` is asserted ≥ 8.
    """
    ref = ax.branch_energy(v, branch)
    err = [abs(ax.branch_energy(v, branch, n=n) - ref) for n in (3, 4, 5)]
    assert err[0] / err[1] > 10 and err[1] / err[2] > 10
    assert math.log(err[0] / err[2]) / math.log(5 / 3) > 8.0
    assert abs(ax.branch_energy(v, branch, n=12) - ref) < 1e-10
    assert ref == pytest.approx(CONVERGED[(branch, v)], abs=1e-9)


def test_stomatocyte_converges_spectrally():
    """The neck (throat ≈ 0.03 R0) needs more modes; the error still falls geometrically."""
    v = 0.591
    ref = ax.branch_energy(v, "stomatocyte")
    err = [abs(ax.branch_energy(v, "stomatocyte", n=n) - ref) for n in (32, 64, 96)]
    assert err[0] / err[1] > 30 and err[1] / err[2] > 30
    assert err[2] < 1e-7
    assert ref == pytest.approx(CONVERGED[("stomatocyte", v)], abs=1e-9)


# --- independent geometry checks -------------------------------------------------------


@pytest.mark.parametrize("branch", ax.BRANCHES)
def test_area_and_volume_of_the_returned_profile(shapes, branch):
    """Frustum sums on a fine resampled polyline reproduce A, V and the centroid."""
    shape = shapes[branch]
    _, r, z = shape.resample(RESAMPLE_POINTS)
    dr, dz = np.diff(r), np.diff(z)
    # Frustums of the polyline: lateral area π (r_i + r_{i+1}) |Δ|, volume by Pappus–Guldin.
    area = np.sum(np.pi * (r[:-1] + r[1:]) * np.hypot(dr, dz))
    volume = np.sum(np.pi * (r[:-1] ** 2 + r[:-1] * r[1:] + r[1:] ** 2) * dz / 3.0)
    assert area == pytest.approx(shape.area, rel=MEASURE_RTOL)
    assert volume == pytest.approx(shape.volume, rel=MEASURE_RTOL)
    assert shape.volume / ((4 * math.pi / 3) * shape.radius**3) == pytest.approx(shape.v, rel=1e-12)
    # The centroid is at z = 0.
    centroid = np.sum(np.pi * (r[:-1] ** 2 + r[1:] ** 2) / 2 * 0.5 * (z[:-1] + z[1:]) * dz) / volume
    assert abs(centroid) < 1e-6 * shape.radius


def _revolved_mesh(shape, n_meridian, n_azimuth):
    """Triangulated surface of revolution of the resampled meridian (poles as single vertices)."""
    _, r, z = shape.resample(n_meridian)
    phi = 2 * np.pi * np.arange(n_azimuth) / n_azimuth
    ring = np.stack(
        [
            np.outer(r[1:-1], np.cos(phi)),
            np.outer(r[1:-1], np.sin(phi)),
            np.repeat(z[1:-1, None], n_azimuth, 1),
        ],
        axis=-1,
    ).reshape(-1, 3)
    verts = np.vstack([[0, 0, z[0]], ring, [0, 0, z[-1]]])
    nr = n_meridian - 2
    faces = []
    j = np.arange(n_azimuth)
    jn = (j + 1) % n_azimuth
    faces += list(np.stack([np.zeros(n_azimuth, int), 1 + jn, 1 + j], 1))
    for i in range(nr - 1):
        a, b = 1 + i * n_azimuth, 1 + (i + 1) * n_azimuth
        faces += list(np.stack([a + j, a + jn, b + jn], 1)) + list(np.stack([a + j, b + jn, b + j], 1))
    top, last = len(verts) - 1, 1 + (nr - 1) * n_azimuth
    faces += list(np.stack([np.full(n_azimuth, top), last + j, last + jn], 1))
    return trimesh.Trimesh(verts, np.array(faces), process=False)


@pytest.mark.parametrize("branch", ax.BRANCHES)
def test_trimesh_of_the_revolved_profile(shapes, branch):
    """A revolved triangle mesh is closed, outward oriented, and has area A and volume V."""
    shape = shapes[branch]
    n_azimuth = 512
    mesh = _revolved_mesh(shape, 800, n_azimuth)
    assert mesh.is_watertight and mesh.is_winding_consistent
    # The mesh's parallels are regular polygons inscribed in the circles: its volume is
    # the polyline's times M sin(2π/M)/(2π); its area is low by ≈ (2π/M)²/6 as well.
    polygon = n_azimuth * math.sin(2 * math.pi / n_azimuth) / (2 * math.pi)
    assert mesh.volume / polygon == pytest.approx(shape.volume, rel=1e-4)
    assert mesh.area == pytest.approx(shape.area, rel=1e-4)
    assert mesh.volume > 0  # outward orientation: the interior is on the meridian's left


def test_energy_quadrature_on_an_exact_spheroid():
    """``axisymmetric_energy`` on the exact prolate spheroid ``a = 1, c = 2`` (not a minimum).

    Nodes in the polar angle θ (``r = a sin θ``, ``z = −c cos θ``) with closed-form
    ``ψ`` and ``k1``; reference: adaptive quadrature of ``½ H² dA`` here and the
    package's :func:`~eulerian_vesicle.model.shapes.spheroid_reference`.
    """
    a, c = 1.0, 2.0
    t, _, w = ax.clenshaw_curtis(160)
    theta = np.pi * t
    speed = np.hypot(a * np.cos(theta), c * np.sin(theta))
    r = a * np.sin(theta)
    psi = np.arctan2(c * np.sin(theta), a * np.cos(theta))
    k1 = a * c / speed**3
    energy = ax.axisymmetric_energy(r, psi, k1, np.pi * w * speed)

    def density(th):
        sp = math.hypot(a * math.cos(th), c * math.sin(th))
        h = 0.5 * (a * c / sp**3 + c / (a * sp))
        return 0.5 * h * h * 2 * math.pi * a * math.sin(th) * sp

    quad = integrate.quad(density, 0.0, math.pi, epsabs=0.0, epsrel=1e-13, limit=200)[0]
    assert energy == pytest.approx(quad, rel=1e-8)
    assert energy == pytest.approx(spheroid_reference(a, c).bending_energy, rel=1e-8)
    # Exponential convergence in the node count (measured: 8e-4, 4e-8, 1e-12 at 8, 16, 32).
    err = []
    for m in (8, 16, 32):
        t, _, w = ax.clenshaw_curtis(m)
        th = np.pi * t
        sp = np.hypot(a * np.cos(th), c * np.sin(th))
        e = ax.axisymmetric_energy(
            a * np.sin(th), np.arctan2(c * np.sin(th), a * np.cos(th)), a * c / sp**3, np.pi * w * sp
        )
        err.append(abs(e - quad) / quad)
    assert err[0] / err[1] > 1e3 and err[1] / err[2] > 1e3 and err[2] < 1e-10


def _finite_difference_energy(shape, n):
    """``E`` from the resampled ``(r, z)`` alone: turning angles of an ``n``-vertex polyline.

    Segment angles ``θ_j``; at interior vertices ``ψ = (θ_{i−1} + θ_i)/2``,
    ``k1 = (θ_i − θ_{i−1})/h``, ``k2 = sin ψ / r``; trapezoid rule (the integrand
    vanishes at the poles).  Second order in ``h``.
    """
    s, r, z = shape.resample(n)
    h = s[1] - s[0]
    theta = np.unwrap(np.arctan2(np.diff(z), np.diff(r)))
    psi, k1, ri = 0.5 * (theta[:-1] + theta[1:]), np.diff(theta) / h, r[1:-1]
    return h * np.sum(0.25 * np.pi * ri * (k1 + np.sin(psi) / ri) ** 2)


@pytest.mark.parametrize("branch", ax.BRANCHES)
def test_energy_recomputed_by_finite_differences(shapes, branch):
    """A second-order scheme on the returned profile converges, at order 2, to ``E``."""
    shape = shapes[branch]
    e1, e2 = (_finite_difference_energy(shape, n) for n in (2001, 4001))
    order = math.log2((e1 - shape.energy) / (e2 - shape.energy))
    assert order == pytest.approx(2.0, abs=0.05)
    richardson = (4 * e2 - e1) / 3
    assert richardson == pytest.approx(shape.energy, rel=1e-9)


# --- published values ------------------------------------------------------------------


def test_prolate_oblate_crossing_matches_sbl():
    """Prolate and oblate energies cross at SBL's v = 0.652 (prolate lower above)."""
    v = ax.branch_crossing("prolate", "oblate", (0.62, 0.68), xtol=1e-3)
    assert abs(v - SBL_PROLATE_OBLATE) < CROSSING_TOL
    # Prolate lower above the crossing, oblate below.
    assert ax.branch_energy(0.7, "prolate") < ax.branch_energy(0.7, "oblate")
    assert ax.branch_energy(0.62, "oblate") < ax.branch_energy(0.62, "prolate")


def test_oblate_stomatocyte_crossing_matches_sbl():
    """Oblate and stomatocyte energies cross at SBL's v = 0.591 (stomatocyte lower below)."""
    v = ax.branch_crossing("oblate", "stomatocyte", (0.57, 0.61), xtol=1e-3)
    assert abs(v - SBL_OBLATE_STOMATOCYTE) < CROSSING_TOL
    assert ax.branch_energy(0.57, "stomatocyte") < ax.branch_energy(0.57, "oblate")
    assert ax.branch_energy(0.61, "oblate") < ax.branch_energy(0.61, "stomatocyte")


def test_stomatocyte_approaches_two_nested_spheres():
    """As ``v → 0`` the stomatocyte tends to two nested spheres: ``E/2π → 2`` from below.

    The limit is a sphere inside a sphere joined by an infinitesimal, catenoidal neck of
    zero energy; each sphere contributes ``2π``.
    """
    table = ax.tabulate_branch([0.62, 0.55, 0.45], "stomatocyte")
    energies = [s.energy_normalized for s in table]
    assert energies[0] < energies[1] < energies[2] < 2.0
    assert 2.0 - energies[2] < 0.01
    # The neck narrows as v decreases.
    necks = [np.min(s.r[(s.s > 0.3 * s.length) & (s.s < 0.9 * s.length)]) for s in table]
    assert necks[0] > necks[1] > necks[2] > 0


def test_multipliers_are_the_derivative_of_the_energy():
    """Envelope theorem: ``dE/dV|_A = p`` and ``dE/dA|_V = −σ``, here via ``dE/dv``."""
    for branch, v in (("prolate", 0.75), ("oblate", 0.65), ("stomatocyte", 0.6)):
        shape = ax.solve_shape(v, branch)
        h = 1e-4
        plus, minus = (ax.solve_shape(v + dv, branch, initial=shape) for dv in (h, -h))
        de_dv = (plus.energy - minus.energy) / (2 * h)
        assert shape.pressure == pytest.approx(de_dv * v / shape.volume, rel=1e-5)
        # dv/dA at fixed V is −(3/2) v / A.
        assert shape.tension == pytest.approx(1.5 * de_dv * v / shape.area, rel=1e-5)
        assert 2 * shape.tension * shape.area == pytest.approx(3 * shape.pressure * shape.volume)


# --- signed distance -------------------------------------------------------------------


def test_signed_distance_of_the_sphere():
    """On the exact sphere the signed distance is ``R0 − |x|`` to the polyline's accuracy."""
    shape = ax.solve_shape(1.0, "prolate", area=4 * math.pi * 0.7**2)
    rng = np.random.default_rng(3)
    p = rng.uniform(-1.2, 1.2, size=(3, 5000))
    d = shape.signed_distance(*p, center=(0, 0, 0))
    np.testing.assert_allclose(d, 0.7 - np.linalg.norm(p, axis=0), atol=1e-7)


def test_signed_distance_of_a_near_sphere():
    """At v = 0.9999 the distance is ``R0 − |x|`` up to the shape's own asphericity."""
    shape = ax.solve_shape(0.9999, "prolate")
    rng = np.random.default_rng(4)
    center = (0.1, -0.2, 0.3)
    p = rng.uniform(-1.5, 1.5, size=(3, 5000)) + np.array(center)[:, None]
    d = shape.signed_distance(*p, center=center)
    deviation = np.max(np.abs(np.hypot(shape.r, shape.z) - 1.0))  # the shape's own asphericity
    assert deviation < 0.05
    radial = np.linalg.norm(p - np.array(center)[:, None], axis=0)
    np.testing.assert_array_less(np.abs(d - (1.0 - radial)), deviation + 1e-7)
    assert np.all(
        np.sign(d[np.abs(1.0 - radial) > 2 * deviation])
        == np.sign(1.0 - radial)[np.abs(1.0 - radial) > 2 * deviation]
    )


@pytest.mark.parametrize("branch, offset", [("prolate", 0.2), ("oblate", 0.1), ("stomatocyte", 0.005)])
def test_signed_distance_along_normals(shapes, branch, offset):
    """Points ``c + d n`` off meridian points ``c`` lie at signed distance ``−d``.

    ``|d|`` stays below the local radius of curvature; any azimuth, and the symmetry
    axis along each coordinate.
    """
    shape = shapes[branch]
    rng = np.random.default_rng(5)
    s = rng.uniform(0.02, 0.98, 400) * shape.length
    r, z = shape.meridian(s)
    psi = shape.angle(s)
    d = rng.uniform(-offset, offset, s.size) * shape.radius
    rho, zeta = r + d * np.sin(psi), z - d * np.cos(psi)
    keep = rho > 0
    phi = rng.uniform(0, 2 * np.pi, s.size)
    for axis in (0, 1, 2):
        coords = [rho * np.cos(phi), rho * np.sin(phi)]
        coords.insert(axis, zeta)
        got = shape.signed_distance(*coords, axis=axis)
        np.testing.assert_allclose(got[keep], -d[keep], atol=1e-7 * shape.radius)


@pytest.mark.parametrize("branch", ax.BRANCHES)
def test_signed_distance_grid_volume(shapes, branch):
    """On a 64³ grid the positive set has volume V, and the evaluation is fast."""
    shape = shapes[branch]
    n = 64
    half = 1.1 * max(np.max(shape.r), np.max(np.abs(shape.z)))
    x = np.linspace(-half, half, n, endpoint=False) + half / n
    h = x[1] - x[0]
    start = time.perf_counter()
    d = shape.signed_distance(*np.meshgrid(x, x, x, indexing="ij"))
    elapsed = time.perf_counter() - start
    assert elapsed < 10.0  # a few seconds at most on the 2-core machine
    assert d.shape == (n, n, n)
    assert np.sum(d > 0) * h**3 == pytest.approx(shape.volume, rel=0.02)
    # A linear ramp across one cell integrates the zero set to second order.
    assert np.sum(np.clip(d / h + 0.5, 0.0, 1.0)) * h**3 == pytest.approx(shape.volume, rel=2e-3)
    assert np.max(d) > 0 and d[0, 0, 0] < 0


# --- API -------------------------------------------------------------------------------


def test_result_is_frozen_and_validates_input(shapes):
    """The result is immutable; bad branches and volumes raise; tabulation continues."""
    with pytest.raises(dataclasses.FrozenInstanceError):
        shapes["prolate"].energy = 0.0
    with pytest.raises(ValueError):
        ax.solve_shape(0.8, "discocyte")
    with pytest.raises(ValueError):
        ax.solve_shape(1.2, "prolate")
    table = ax.tabulate_branch([0.9, 0.8], "oblate")
    assert [s.branch for s in table] == ["oblate", "oblate"]
    assert table[1].energy_normalized == pytest.approx(ax.branch_energy(0.8, "oblate"), abs=1e-10)
