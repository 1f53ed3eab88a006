"""Surface diagnostics against exact answers on ``[−π, π)³``.

Every shape is given twice: as its exact signed distance and as the phase field
``φ = tanh(d/(√2 ε))`` with ``ε = 2.5 h`` (measured with ``profile="tanh"``).  Targets at
N = 64: area and volume within :data:`AREA_VOLUME_TOL`, ``∫½H²`` within
:data:`ENERGY_TOL` (and the measured accuracy, :data:`TIGHT_64`), χ and components
exact, ``∫K`` from angle defects equal to ``2πχ`` to round-off; errors falling at order
≥ :data:`MIN_ORDER` from N = 32 to 64 (default run) and 64 to 128 (``-m slow``).  At
N = 32 the issue-18 targets :data:`TARGETS_32`, each (shape, quantity) that does not
reach its target marked as an expected failure with the measured error
(:data:`MISSED_32`), and every case held to its measured level
(:data:`REGRESSION_32`).  The references are closed forms (sphere, torus, spheroid
volume) or adaptive quadrature of the closed-form spheroid curvatures
(:func:`eulerian_vesicle.model.shapes.spheroid_reference`), never the ruler.  Run with ``-s``
to see the tables.
"""

from __future__ import annotations

import functools
import math
import os
import time
import warnings

import numpy as np
import pytest

from eulerian_vesicle.analysis import (
    PROFILES,
    SurfaceMeasures,
    TopologyEvent,
    TopologyState,
    TopologyTracker,
    compare_with_mesh,
    curvature,
    export_ply,
    interpolation,
    measure_surface,
)
from eulerian_vesicle.analysis.mesh import extract_periodic_mesh
from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics.grid import Grid

AREA_VOLUME_TOL = 1e-4
ENERGY_TOL = 1e-3
#: The accuracy the ruler has at N = 64 on every shape of :data:`SHAPES` (largest
#: measured: area 1.3e-7 and ∫½H² 5.1e-4, the paper's oblate vesicle; volume 2.2e-7,
#: the torus), with some margin.
TIGHT_64 = {"area": 2.5e-7, "volume": 4e-7, "energy": 6e-4}
#: The targets at N = 32 (relative errors; docs/ruler.md, "Accuracy at N = 32").
TARGETS_32 = {"area": 6e-6, "volume": 8e-6, "energy": 7e-4}
MIN_ORDER = 2.0
#: Relative errors below this are at the floor set by the closest-point tolerance and
#: by round-off in sums of ~1e5 weights; no convergence rate is asserted below it.
ERROR_FLOOR = 1e-10
#: Interface width of the phase fields, in grid spacings (the paper's 64³ scene).
EPS_CELLS = 2.5
BOX = 2 * math.pi

CLIFFORD_MINOR = 1.1  # hole radius (√2 − 1) r ≈ 0.46 ≈ distance to the box seam
CLIFFORD_MAJOR = math.sqrt(2) * CLIFFORD_MINOR


def _disjoint(*refs):
    return shapes.SurfaceReference(
        area=sum(r.area for r in refs),
        volume=sum(r.volume for r in refs),
        bending_energy=sum(r.bending_energy for r in refs),
        gauss_integral=sum(r.gauss_integral for r in refs),
        euler_characteristic=sum(r.euler_characteristic for r in refs),
        components=sum(r.components for r in refs),
    )


#: name → (signed distance on a grid, exact reference).
SHAPES = {
    "sphere": (
        lambda g: shapes.sphere(*g.coords, 1.5, center=(0.1, -0.05, 0.07)),
        shapes.sphere_reference(1.5),
    ),
    "clifford_torus": (
        lambda g: shapes.torus(*g.coords, CLIFFORD_MAJOR, CLIFFORD_MINOR),
        shapes.torus_reference(CLIFFORD_MAJOR, CLIFFORD_MINOR),
    ),
    "torus": (lambda g: shapes.torus(*g.coords, 1.6, 0.7), shapes.torus_reference(1.6, 0.7)),
    "prolate": (lambda g: shapes.spheroid(*g.coords, 1.0, 2.0), shapes.spheroid_reference(1.0, 2.0)),
    "oblate": (lambda g: shapes.spheroid(*g.coords, 2.0, 1.0), shapes.spheroid_reference(2.0, 1.0)),
    # The paper's section-3 vesicle (docs/conventions.md): rim curvature radius c²/a ≈ 0.37.
    "paper_oblate": (
        lambda g: shapes.spheroid(*g.coords, 2.403, 0.948),
        shapes.spheroid_reference(2.403, 0.948),
    ),
    "two_spheres": (
        lambda g: shapes.union(
            shapes.sphere(*g.coords, 1.0, center=(-1.6, 0.1, 0.0)),
            shapes.sphere(*g.coords, 0.8, center=(1.5, 0.0, 0.2)),
        ),
        _disjoint(shapes.sphere_reference(1.0), shapes.sphere_reference(0.8)),
    ),
    "crossing_sphere": (
        lambda g: shapes.periodic_image(*g.coords, g.lengths, shapes.sphere, 1.3, center=(2.9, -3.0, 0.4)),
        shapes.sphere_reference(1.3),
    ),
}
KINDS = ("distance", "phase_field")


def _field(name, n, kind):
    grid = Grid.cube(n)
    d = np.broadcast_to(SHAPES[name][0](grid), grid.shape)
    if kind == "phase_field":
        return grid, shapes.tanh_profile(d, EPS_CELLS * grid.spacing[0])
    return grid, d


@functools.lru_cache(maxsize=None)
def _measure(name, n, kind):
    grid, f = _field(name, n, kind)
    profile = "tanh" if kind == "phase_field" else "identity"
    start = time.perf_counter()
    with warnings.catch_warnings():
        # Smooth shapes: every quadrature point must reach the surface (no warning).
        warnings.simplefilter("error", RuntimeWarning)
        m = measure_surface(f, grid.spacing, grid.origin, profile=profile)
    return m, time.perf_counter() - start


def _errors(m: SurfaceMeasures, ref):
    return {
        "area": m.area / ref.area - 1,
        "volume": m.volume / ref.volume - 1,
        "energy": m.bending_energy / ref.bending_energy - 1,
    }


def _check_exact_topology(m, ref):
    assert m.euler_characteristic == ref.euler_characteristic
    assert m.components == ref.components
    assert m.genus == ref.genus
    assert m.watertight
    assert m.mesh.is_watertight  # closed in R³ too, after lifting
    # Discrete Gauss–Bonnet: round-off only (≈ 1e-15 per face angle).
    assert m.gauss_integral == pytest.approx(2 * math.pi * m.euler_characteristic, abs=1e-8)


# --- the targets at N = 64 and the 32 → 64 rates ------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", list(SHAPES))
def test_targets_at_64_and_order_from_32(name, kind):
    ref = SHAPES[name][1]
    m32, t32 = _measure(name, 32, kind)
    m64, t64 = _measure(name, 64, kind)
    e32, e64 = _errors(m32, ref), _errors(m64, ref)
    orders = {k: math.log2(abs(e32[k]) / abs(e64[k])) if abs(e64[k]) > 0 else math.inf for k in e64}
    print(
        f"\n{name:16s} {kind:11s} "
        + "  ".join(f"{k} {e32[k]:+.2e}→{e64[k]:+.2e} (p={orders[k]:.1f})" for k in e64)
        + f"  t64={t64:.2f}s"
    )
    for m in (m32, m64):
        _check_exact_topology(m, ref)
    assert abs(e64["area"]) < AREA_VOLUME_TOL
    assert abs(e64["volume"]) < AREA_VOLUME_TOL
    assert abs(e64["energy"]) < ENERGY_TOL
    for k in e64:
        assert abs(e64[k]) < TIGHT_64[k], (k, e64[k])
        # Order ≥ MIN_ORDER from 32 to 64 — or, when the error at 32 happens to be small
        # (it changes sign between the two, as the torus's ∫½H²: -9.2e-6 → +1.2e-5), at
        # least 2^MIN_ORDER below the N = 32 target.
        if abs(e64[k]) > ERROR_FLOOR:
            assert abs(e64[k]) * 2**MIN_ORDER <= max(abs(e32[k]), TARGETS_32[k]), (k, e32[k], e64[k])


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", list(SHAPES))
def test_convergence_32_64_128(name, kind):
    ref = SHAPES[name][1]
    errs = [_errors(_measure(name, n, kind)[0], ref) for n in (32, 64, 128)]
    print(f"\n{name:16s} {kind:11s} t128={_measure(name, 128, kind)[1]:.2f}s")
    for k in errs[0]:
        e = [abs(x[k]) for x in errs]
        p = [math.log2(e[i] / e[i + 1]) if e[i + 1] > 0 else math.inf for i in range(2)]
        print(f"   {k:7s} " + "  ".join(f"{v:.2e}" for v in e) + f"   orders {p[0]:.2f} {p[1]:.2f}")
        for i in range(2):
            if e[i + 1] > ERROR_FLOOR:
                # From 32, against the N = 32 target when the error there is smaller
                # (see test_targets_at_64_and_order_from_32).
                ref_err = max(e[i], TARGETS_32[k]) if i == 0 else e[i]
                assert e[i + 1] * 2**MIN_ORDER <= ref_err, (k, e)
    _check_exact_topology(_measure(name, 128, kind)[0], ref)


# --- N = 32: the issue-18 targets ------------------------------------------------------

#: (shape, quantity) pairs that do not reach :data:`TARGETS_32`, with the relative error
#: measured (signed distance and tanh field alike: ``ψ = artanh φ = d/(√2 ε)``).  At
#: N = 32 the signed distances have singularities (their medial axes) 1.9–3.6 h from the
#: surface — the focal disc of the oblate spheroids' rims, the end of the prolate's
#: focal segment, the torus's core circle, the Clifford torus's axis (2.3 h from the
#: inner equator) and the box seam (2.5 h from its outer equator) — inside the reach of
#: any interpolating stencil of degree 5; the degree-7 stencil, ENO-shifted and
#: curvature-shifted stencils, least-squares ball stencils and quintic splines were
#: tried and are worse on some of these shapes (docs/ruler.md, "Accuracy at N = 32").
MISSED_32 = {
    ("clifford_torus", "energy"): 1.46e-3,
    ("torus", "area"): 6.38e-6,
    ("torus", "volume"): 1.44e-5,
    ("prolate", "volume"): 8.29e-6,
    ("oblate", "energy"): 1.17e-3,
    ("paper_oblate", "energy"): 8.22e-3,
}

#: Every case at N = 32 stays within this factor of its measured error (the larger of
#: the measured error and a floor of 1e-8 relative), so that the accuracy cannot slip
#: unnoticed, whether or not it reaches the target.
REGRESSION_FACTOR_32 = 1.25

#: Measured relative errors at N = 32, identical to three digits for both kinds (see
#: :data:`MISSED_32`).
REGRESSION_32 = {
    "sphere": {"area": 6.8e-9, "volume": 2.6e-9, "energy": 9.8e-7},
    "clifford_torus": {"area": 8.6e-7, "volume": 1.51e-6, "energy": 1.46e-3},
    "torus": {"area": 6.38e-6, "volume": 1.44e-5, "energy": 7.5e-6},
    "prolate": {"area": 2.17e-6, "volume": 8.29e-6, "energy": 5.62e-4},
    "oblate": {"area": 4.93e-6, "volume": 1.56e-6, "energy": 1.17e-3},
    "paper_oblate": {"area": 9.8e-7, "volume": 7.47e-6, "energy": 8.22e-3},
    "two_spheres": {"area": 2.2e-7, "volume": 5.1e-7, "energy": 9.5e-5},
    "crossing_sphere": {"area": 1.0e-8, "volume": 1.9e-8, "energy": 2.5e-6},
}


def _target_cases():
    for name in SHAPES:
        for kind in KINDS:
            for quantity in TARGETS_32:
                marks = ()
                if (name, quantity) in MISSED_32:
                    marks = pytest.mark.xfail(
                        strict=True,
                        reason=f"measured {MISSED_32[name, quantity]:.2e} "
                        f"> target {TARGETS_32[quantity]:.0e}",
                    )
                yield pytest.param(name, kind, quantity, marks=marks, id=f"{name}-{kind}-{quantity}")


@pytest.mark.parametrize("name, kind, quantity", list(_target_cases()))
def test_issue18_targets_at_32(name, kind, quantity):
    """Relative error of area, volume and ∫½H² at N = 32 within :data:`TARGETS_32`."""
    m, _ = _measure(name, 32, kind)
    _check_exact_topology(m, SHAPES[name][1])
    err = _errors(m, SHAPES[name][1])[quantity]
    assert abs(err) <= TARGETS_32[quantity], err


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", list(SHAPES))
def test_accuracy_at_32_does_not_regress(name, kind):
    """Every error at N = 32 within :data:`REGRESSION_FACTOR_32` of its measured value."""
    m, _ = _measure(name, 32, kind)
    err = _errors(m, SHAPES[name][1])
    for k, v in err.items():
        bound = REGRESSION_FACTOR_32 * max(REGRESSION_32[name][k], 1e-8)
        assert abs(v) <= bound, (k, v, bound)


# --- topology-only shapes and special fields ----------------------------------------------


def _genus_two(grid):
    """Two tori whose tubes merge at the origin (a creased union: χ = −2, genus 2).

    The union by ``max`` has a crease where the tubes meet, so its ``∫½H²`` is not
    finite in the limit and no exact area or volume is available: only the topology
    (which is exact) and Gauss–Bonnet are checked.
    """
    x, y, z = grid.coords
    return np.broadcast_to(
        shapes.union(
            shapes.torus(x, y, z, 1.0, 0.4, center=(-1.0, 0, 0)),
            shapes.torus(x, y, z, 1.0, 0.4, center=(1.0, 0, 0)),
        ),
        grid.shape,
    )


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n", [32, 64])
def test_genus_two_surface(n, kind):
    grid = Grid.cube(n)
    d = _genus_two(grid)
    f = shapes.tanh_profile(d, EPS_CELLS * grid.spacing[0]) if kind == "phase_field" else d
    # The crease is a kink of the field on the surface: the closest-point projection
    # cannot converge there, and measure_surface says so.
    with pytest.warns(RuntimeWarning, match="under-resolved"):
        m = measure_surface(
            f, grid.spacing, grid.origin, profile="tanh" if kind == "phase_field" else "identity"
        )
    assert (m.euler_characteristic, m.genus, m.components) == (-2, 2, 1)
    assert m.watertight and m.mesh.is_watertight
    assert m.gauss_integral == pytest.approx(-4 * math.pi, abs=1e-8)
    # Sanity of the metric numbers: less than two separate tori.
    two = shapes.torus_reference(1.0, 0.4)
    assert 0.8 * 2 * two.area < m.area < 2 * two.area
    assert 0.8 * 2 * two.volume < m.volume < 2 * two.volume


def test_zero_level_exactly_through_nodes():
    """A sphere of radius 8h centred on a node has six nodes exactly on the surface."""
    grid = Grid.cube(64)
    h = grid.spacing[0]
    d = np.broadcast_to(shapes.sphere(*grid.coords, 8 * h), grid.shape)
    assert np.count_nonzero(d == 0.0) >= 6
    mesh = extract_periodic_mesh(d, grid.spacing, grid.origin)
    corners = mesh.face_coordinates()
    flat_area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    assert flat_area.min() > 0  # no degenerate triangle
    m = measure_surface(d, grid.spacing, grid.origin)
    ref = shapes.sphere_reference(8 * h)
    _check_exact_topology(m, ref)
    final = m.mesh.triangles
    assert np.min(np.linalg.norm(np.cross(final[:, 1] - final[:, 0], final[:, 2] - final[:, 0]), axis=1)) > 0
    e = _errors(m, ref)
    assert abs(e["area"]) < AREA_VOLUME_TOL and abs(e["volume"]) < AREA_VOLUME_TOL
    assert abs(e["energy"]) < ENERGY_TOL


def test_planes_through_nodes_wrap_the_box():
    """``sin z`` vanishes on two node planes: two flat tori of the 3-torus."""
    grid = Grid.cube(32)
    z = grid.coords[2]
    f = np.broadcast_to(np.sin(z), grid.shape)
    m = measure_surface(f, grid.spacing, grid.origin)
    assert (m.euler_characteristic, m.components, m.genus) == (0, 2, 2)
    assert m.watertight and m.wraps and not m.volume_exact
    assert not m.mesh.is_watertight  # closed on the torus, not in R³: reported, not hidden
    assert m.area == pytest.approx(2 * BOX**2, rel=1e-12)
    assert abs(m.bending_energy) < 1e-12
    assert m.volume == pytest.approx(BOX**3 / 2, rel=1e-3)  # second-order fallback
    assert m.gauss_integral == pytest.approx(0.0, abs=1e-8)


def test_wrapping_cylinder():
    """An infinite cylinder: a torus on the box; ``∫½H² = π L / (4R)``."""
    grid = Grid.cube(64)
    f = np.broadcast_to(shapes.cylinder(*grid.coords, 1.0), grid.shape)
    m = measure_surface(f, grid.spacing, grid.origin)
    assert (m.euler_characteristic, m.components, m.genus) == (0, 1, 1)
    assert m.wraps and not m.volume_exact and m.watertight
    assert m.area == pytest.approx(2 * math.pi * BOX, rel=AREA_VOLUME_TOL)
    assert m.bending_energy == pytest.approx(math.pi * BOX / 4, rel=ENERGY_TOL)
    assert m.volume == pytest.approx(math.pi * BOX, rel=2e-3)  # second-order fallback


def test_empty_field_gives_documented_empty_result():
    grid = Grid.cube(16)
    outside = -np.ones(grid.shape)
    m = measure_surface(outside, grid.spacing, grid.origin)
    assert m.empty and m.components == 0 and m.euler_characteristic == 0 and m.genus == 0
    assert (m.area, m.volume, m.bending_energy, m.gauss_integral) == (0.0, 0.0, 0.0, 0.0)
    assert len(m.mesh.faces) == 0 and not m.watertight
    inside = measure_surface(-outside, grid.spacing, grid.origin)
    assert inside.empty and inside.volume == pytest.approx(BOX**3, rel=1e-14)


def test_bubble_volume_is_the_complement():
    """Field positive outside a sphere: the inside region is the box minus a ball."""
    grid = Grid.cube(32)
    f = np.broadcast_to(-shapes.sphere(*grid.coords, 1.5), grid.shape)
    m = measure_surface(f, grid.spacing, grid.origin)
    ref = shapes.sphere_reference(1.5)
    assert m.volume == pytest.approx(BOX**3 - ref.volume, rel=1e-8)
    assert m.area == pytest.approx(ref.area, rel=1e-7)
    assert m.bending_energy == pytest.approx(2 * math.pi, rel=1e-5)
    assert m.euler_characteristic == 2


def test_nonzero_level():
    grid = Grid.cube(32)
    f = np.broadcast_to(shapes.sphere(*grid.coords, 1.8), grid.shape)
    m = measure_surface(f, grid.spacing, grid.origin, level=0.3)
    ref = shapes.sphere_reference(1.5)
    assert m.area == pytest.approx(ref.area, rel=1e-7)
    assert m.volume == pytest.approx(ref.volume, rel=1e-7)
    assert m.bending_energy == pytest.approx(2 * math.pi, rel=1e-5)


def test_raw_phase_field_energy_stalls_at_fixed_eps_over_h():
    """Why ``profile="tanh"`` exists: on φ itself, at ε = 2.5h, ∫½H² does not converge.

    The interpolant of a profile always 2.5 cells wide has a curvature error that does
    not shrink with h; area and volume still converge (second order).  Measured here,
    not asserted as a virtue: the numbers document the choice.
    """
    ref = SHAPES["sphere"][1]
    errs = {}
    for n in (32, 64):
        grid, phi = _field("sphere", n, "phase_field")
        errs[n] = _errors(measure_surface(phi, grid.spacing, grid.origin), ref)
    print(
        "\nraw tanh (profile='identity'): "
        + "  ".join(f"N={n}: " + ", ".join(f"{k} {v:+.2e}" for k, v in e.items()) for n, e in errs.items())
    )
    assert abs(errs[64]["area"]) < AREA_VOLUME_TOL and abs(errs[64]["volume"]) < AREA_VOLUME_TOL
    assert 1e-3 < abs(errs[64]["energy"]) < 1e-2  # stalls: no better than at N = 32
    assert abs(errs[64]["energy"]) > 0.5 * abs(errs[32]["energy"])


def test_invalid_arguments():
    grid = Grid.cube(16)
    f = np.broadcast_to(shapes.sphere(*grid.coords, 1.0), grid.shape)
    with pytest.raises(ValueError, match="profile"):
        measure_surface(f, grid.spacing, grid.origin, profile="sigmoid")
    with pytest.raises(ValueError, match="level"):
        measure_surface(np.tanh(f), grid.spacing, grid.origin, level=1.0, profile="tanh")
    with pytest.raises(ValueError, match="3D"):
        measure_surface(f[:, :, 0], grid.spacing, grid.origin)
    assert PROFILES == ("identity", "tanh")


# --- the ruler beats the mesh-only curvature ----------------------------------------------


def test_mesh_only_curvature_does_not_converge():
    """Cotangent and ball measures on raw marching-cubes meshes stall at several %."""
    rows = []
    for name in ("sphere", "clifford_torus"):
        ref = SHAPES[name][1]
        for n in (32, 64):
            grid, d = _field(name, n, "distance")
            mesh = extract_periodic_mesh(d, grid.spacing, grid.origin)
            lifted, _ = mesh.lift()
            corners = mesh.face_coordinates(lifted)
            cot = (
                curvature.cotangent_bending_energy(corners, mesh.faces, mesh.n_vertices) / ref.bending_energy
                - 1
            )
            ball = (
                curvature.ball_bending_energy(lifted, mesh.faces, 3 * grid.spacing[0]) / ref.bending_energy
                - 1
            )
            field = _errors(_measure(name, n, "distance")[0], ref)["energy"]
            rows.append((name, n, cot, ball, field))
    print("\n∫½H² relative error   cotangent   ball(r=3h)   field ruler")
    for name, n, cot, ball, field in rows:
        print(f"  {name:15s} N={n:3d}  {cot:+.3e}  {ball:+.3e}  {field:+.3e}")
        assert abs(cot) > 1e-2 and abs(ball) > 1e-2  # mesh-only: several per cent
        if n == 64:
            assert abs(field) < 1e-4 < 1e-2 * min(abs(cot), abs(ball))
    for name in ("sphere", "clifford_torus"):
        cot32, cot64 = (r[2] for r in rows if r[0] == name)
        assert abs(cot64) > 0.5 * abs(cot32)  # no convergence from 32 to 64


# --- building blocks ----------------------------------------------------------------------


def test_interpolator_is_exact_for_local_polynomials():
    """Degree-5 Lagrange interpolation is exact for local polynomials of degree ≤ 5.

    Value, gradient and Hessian, wherever the stencil does not reach the seam (where
    the polynomial field is not periodic).
    """
    grid = Grid((40, 36, 44), (4.0, 3.6, 4.4))
    x, y, z = grid.coords
    f = np.broadcast_to(1 + x - 2 * y + x * y * z + x**5 - 0.3 * y**4 * z + z**3 * x**2, grid.shape)
    interp = interpolation.LocalInterpolator(f, grid.spacing, grid.origin)
    rng = np.random.default_rng(1)
    p = rng.uniform(-1.2, 1.2, (2000, 3))
    value, grad, hess = interp.evaluate(p, 2)
    X, Y, Z = p.T
    np.testing.assert_allclose(
        value, 1 + X - 2 * Y + X * Y * Z + X**5 - 0.3 * Y**4 * Z + Z**3 * X**2, atol=1e-11
    )
    np.testing.assert_allclose(grad[:, 0], 1 + Y * Z + 5 * X**4 + 2 * Z**3 * X, atol=1e-10)
    np.testing.assert_allclose(grad[:, 1], -2 + X * Z - 1.2 * Y**3 * Z, atol=1e-10)
    np.testing.assert_allclose(grad[:, 2], X * Y - 0.3 * Y**4 + 3 * Z**2 * X**2, atol=1e-10)
    np.testing.assert_allclose(hess[:, 0, 0], 20 * X**3 + 2 * Z**3, atol=1e-8)
    np.testing.assert_allclose(hess[:, 1, 2], X - 1.2 * Y**3, atol=1e-8)
    np.testing.assert_allclose(hess[:, 2, 0], Y + 6 * Z**2 * X, atol=1e-8)
    np.testing.assert_allclose(hess[:, 1, 1], -3.6 * Y**2 * Z, atol=1e-8)


@pytest.mark.parametrize("degree", [4, 5, 6])
def test_triangle_rules_are_exact(degree):
    bary, w = curvature.triangle_rule(degree)
    assert w.sum() == pytest.approx(1, abs=1e-14) and np.all(w > 0)
    u, v = bary[:, 1], bary[:, 2]
    for i in range(degree + 1):
        for j in range(degree + 1 - i):
            exact = 2 * math.factorial(i) * math.factorial(j) / math.factorial(i + j + 2)
            assert np.sum(w * u**i * v**j) == pytest.approx(exact, rel=1e-12, abs=1e-15)


def test_field_curvature_formulas_and_signs():
    """Sphere: H = 1/R, K = 1/R²; cylinder: H = 1/(2R), K = 0 (positive-inside fields)."""
    p = np.array([[1.2, 0.5, -0.3], [0.1, -1.4, 0.7]])
    r = np.linalg.norm(p, axis=1)
    n = p / r[:, None]
    grad = -n  # f = R − |x|
    hess = -(np.eye(3) - n[:, :, None] * n[:, None, :]) / r[:, None, None]
    mean, gauss = curvature.field_curvatures(grad, hess)
    np.testing.assert_allclose(mean, 1 / r, rtol=1e-14)
    np.testing.assert_allclose(gauss, 1 / r**2, rtol=1e-14)
    # Cylinder along z: f = R − ρ.
    rho = np.hypot(p[:, 0], p[:, 1])
    e = np.stack([p[:, 0] / rho, p[:, 1] / rho, 0 * rho], axis=1)
    t = np.stack([-e[:, 1], e[:, 0], 0 * rho], axis=1)
    mean, gauss = curvature.field_curvatures(-e, -t[:, :, None] * t[:, None, :] / rho[:, None, None])
    np.testing.assert_allclose(mean, 1 / (2 * rho), rtol=1e-14)
    np.testing.assert_allclose(gauss, 0, atol=1e-14)
    # Scaling the field changes nothing (a level set's curvature is a property of the set).
    mean2, gauss2 = curvature.field_curvatures(
        -3 * e, -3 * t[:, :, None] * t[:, None, :] / rho[:, None, None]
    )
    np.testing.assert_allclose(mean2, mean, rtol=1e-14)


def test_periodic_weld_and_lift():
    """A sphere crossing two seams: welded, closed, one component, lifted into R³."""
    grid = Grid.cube(32)
    d = np.broadcast_to(SHAPES["crossing_sphere"][0](grid), grid.shape)
    mesh = extract_periodic_mesh(d, grid.spacing, grid.origin)
    assert mesh.is_closed_oriented()
    assert mesh.component_labels()[0] == 1
    lifted, wraps = mesh.lift()
    assert not wraps.any()
    centre = lifted.mean(axis=0)
    np.testing.assert_allclose(np.linalg.norm(lifted - centre, axis=1), 1.3, atol=0.02)
    # The unwelded marching-cubes mesh would be open along the seam.
    assert np.any(np.abs(lifted - mesh.vertices) > 1.0)


# --- topology tracking, comparison, export --------------------------------------------------


def test_topology_tracker_reports_every_change():
    tracker = TopologyTracker()
    sphere, torus, two = TopologyState(2, 0, 1), TopologyState(0, 1, 1), TopologyState(4, 0, 2)
    assert tracker.record(0.0, 0, sphere) == []
    assert tracker.record(0.01, 10, sphere) == []
    events = tracker.record(0.02, 20, torus)
    assert events == [TopologyEvent(0.02, 20, sphere, torus, 0.01)]
    tracker.record(0.03, 30, torus)
    tracker.record(0.04, 40, two)
    assert [(e.step, e.before, e.after) for e in tracker.events] == [(20, sphere, torus), (40, torus, two)]
    assert tracker.current == two and len(tracker.history) == 5
    assert "χ=2" in str(tracker.events[0]) and "→" in str(tracker.events[0])
    with pytest.raises(ValueError, match="increase"):
        tracker.record(0.04, 41, two)


def test_topology_tracker_on_measured_surfaces():
    """The paper's event: a disc-like vesicle (χ = 2) punched into a torus (χ = 0)."""
    tracker = TopologyTracker()
    grid = Grid.cube(32)
    disc = np.broadcast_to(shapes.spheroid(*grid.coords, 2.403, 0.948), grid.shape)
    ring = np.broadcast_to(shapes.torus(*grid.coords, 1.6, 0.7), grid.shape)
    for t, step, f in [(0.0, 0, disc), (0.0099, 1, disc), (0.0139, 2, ring)]:
        tracker.record(t, step, measure_surface(f, grid.spacing, grid.origin))
    (event,) = tracker.events
    assert (event.time, event.step) == (0.0139, 2)
    assert event.before == TopologyState(2, 0, 1) and event.after == TopologyState(0, 1, 1)


def test_compare_with_mesh_on_a_synthetic_example():
    m, _ = _measure("sphere", 32, "distance")
    c = compare_with_mesh(
        m, field_energy=1.05 * m.bending_energy, field_area=0.98 * m.area, label="synthetic"
    )
    assert c.energy_relative == pytest.approx(0.05, rel=1e-12)
    assert c.area_relative == pytest.approx(-0.02, rel=1e-12)
    assert c.energy_difference == pytest.approx(0.05 * m.bending_energy, rel=1e-12)
    assert "synthetic" in str(c) and "%" in str(c)
    level_set = compare_with_mesh(m, field_energy=4 * math.pi, label="levelset F")
    assert level_set.field_area is None and level_set.energy_relative == pytest.approx(1.0, rel=1e-5)


def test_compare_with_mesh_phase_field_area():
    """``S_ε`` of a tanh sphere (spectral gradient) against the mesh area: O(ε²) apart."""
    grid = Grid.cube(64)
    eps = EPS_CELLS * grid.spacing[0]
    d = np.broadcast_to(shapes.sphere(*grid.coords, 1.5), grid.shape)
    phi = shapes.tanh_profile(d, eps)
    k = np.fft.fftfreq(64, 1 / 64)
    phi_hat = np.fft.fftn(phi)
    grad2 = sum(
        np.real(np.fft.ifftn(1j * k.reshape([-1 if a == b else 1 for b in range(3)]) * phi_hat)) ** 2
        for a in range(3)
    )
    c1 = 2 * math.sqrt(2) / 3
    s_eps = np.sum(eps / 2 * grad2 + (phi**2 - 1) ** 2 / (4 * eps)) * grid.cell_volume / c1
    m = measure_surface(phi, grid.spacing, grid.origin, profile="tanh")
    c = compare_with_mesh(m, field_energy=0.0, field_area=s_eps, label="phasefield S_eps")
    print(f"\n{c}")
    # The diffuse-interface area bias is O(ε²/R²) ≈ 3 % here; the ruler is 1e-9.
    assert 1e-3 < abs(c.area_relative) < 0.1
    assert m.area == pytest.approx(shapes.sphere_reference(1.5).area, rel=1e-8)


def test_export_ply_is_atomic_and_round_trips(tmp_path):
    import trimesh

    m, _ = _measure("crossing_sphere", 32, "distance")
    path = tmp_path / "step_000010.ply"
    path.write_bytes(b"old contents")
    out = export_ply(m, path)
    assert out == path and os.listdir(tmp_path) == ["step_000010.ply"]  # no temp left
    back = trimesh.load(path, process=False)
    assert back.vertices.shape == m.mesh.vertices.shape and back.faces.shape == m.mesh.faces.shape
    assert back.is_watertight
    np.testing.assert_allclose(back.vertices, m.mesh.vertices, rtol=1e-6)  # PLY stores float32
    assert abs(back.volume) == pytest.approx(shapes.sphere_reference(1.3).volume, rel=2e-2)
    export_ply(m.mesh, tmp_path / "mesh.ply")  # a bare mesh works too
    assert (tmp_path / "mesh.ply").stat().st_size > 0


def test_public_names_have_docstrings():
    import eulerian_vesicle.analysis as geometry

    for module in (geometry, shapes):
        for name in module.__all__:
            obj = getattr(module, name)
            if callable(obj) or isinstance(obj, type):
                assert obj.__doc__ and obj.__doc__.strip(), f"{module.__name__}.{name} lacks a docstring"


@pytest.mark.parametrize("n", [64, 128])
def test_node_just_off_the_level_does_not_collapse_a_triangle(n):
    """A node just off the level next to two nodes at −0.1 must not collapse a triangle.

    A node 6.7e-8 above the level (outside the old relative shift 1e-7 × 0.26) next to
    two nodes at −0.1: its crossing vertices sit 6.7e-7 of an edge from it, below the
    float32 spacing at index 20 (1.9e-6), so scikit-image's float32 vertices used to round
    onto the node and weld into a degenerate face (met in a level-set run at 64³).  The
    cube must mesh closed, one component, χ = 2, with every face of nonzero area.
    """
    f = np.full((n, n, n), -0.1)
    f[20:30, 20:30, 20:30] = 0.26
    f[20, 20, 25] = 6.7e-8
    m = extract_periodic_mesh(f, 2 * np.pi / n, (-np.pi,) * 3)
    assert m.is_closed_oriented()
    assert m.component_labels()[0] == 1
    edges, _ = m.edges()
    assert m.n_vertices - len(edges) + m.n_faces == 2
    c = m.face_coordinates()
    assert np.min(np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)) > 0


# --- the compiled fast path against its references -----------------------------------------


def test_cell_polynomials_equal_the_local_interpolator():
    """Inside its cell, a cell's polynomial is the piecewise interpolant.

    Value, gradient and Hessian; and it is exact for local polynomials of degree ≤ 5.
    """
    grid = Grid((40, 36, 44), (4.0, 3.6, 4.4))
    x, y, z = grid.coords
    f = np.broadcast_to(1 + x - 2 * y + x * y * z + x**5 - 0.3 * y**4 * z + z**3 * x**2, grid.shape)
    rng = np.random.default_rng(2)
    p = rng.uniform(-1.2, 1.2, (3000, 3))
    cell = np.floor((p - grid.origin) / grid.spacing).astype(int)
    keys, rows = np.unique(cell, axis=0, return_inverse=True)
    polys = interpolation.CellPolynomials(f, grid.spacing, grid.origin, keys)
    value, grad, hess = polys.evaluate(p, rows.reshape(-1), 2)
    ref = interpolation.LocalInterpolator(f, grid.spacing, grid.origin).evaluate(p, 2)
    np.testing.assert_allclose(value, ref[0], atol=1e-11)
    np.testing.assert_allclose(grad, ref[1], atol=1e-10)
    np.testing.assert_allclose(hess, ref[2], atol=1e-8)
    X, Y, Z = p.T
    np.testing.assert_allclose(
        value, 1 + X - 2 * Y + X * Y * Z + X**5 - 0.3 * Y**4 * Z + Z**3 * X**2, atol=1e-11
    )
    # The generic kernel (any odd order) agrees with the unrolled degree-5 one.
    generic = interpolation.CellPolynomials(f, grid.spacing, grid.origin, keys, order=5)
    from eulerian_vesicle.analysis import _kernels

    _kernels.cell_coefficients(
        np.ascontiguousarray(f), generic.cells, interpolation._lagrange_coefficients(5), 2, generic.coef
    )
    np.testing.assert_allclose(generic.coef, polys.coef, atol=1e-12)


def test_projection_reaches_the_level_set():
    """The compiled projection lands on the sphere ``f = R² − |x|²`` to round-off.

    ``f`` is reproduced exactly by the interpolant; ``H = 1/R``, ``K = 1/R²``.
    """
    grid = Grid.cube(32)
    r0 = 1.3
    x, y, z = grid.coords
    f = np.broadcast_to(r0**2 - (x * x + y * y + z * z), grid.shape)
    rng = np.random.default_rng(3)
    u = rng.normal(size=(500, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    pts = u * (r0 + rng.uniform(-0.05, 0.05, (500, 1)))  # within a quarter cell
    cell = np.floor((pts - grid.origin) / grid.spacing).astype(int)
    keys, rows = np.unique(cell, axis=0, return_inverse=True)
    polys = interpolation.CellPolynomials(f, grid.spacing, grid.origin, keys)
    foot, normal, mean, gauss, residual = curvature.project_to_level(polys, pts, rows.reshape(-1))
    np.testing.assert_allclose(np.linalg.norm(foot, axis=1), r0, rtol=1e-13)
    np.testing.assert_allclose(foot / r0, u, atol=1e-12)  # the closest point: along the normal
    np.testing.assert_allclose(normal, u, atol=1e-12)
    np.testing.assert_allclose(mean, 1 / r0, rtol=1e-11)
    np.testing.assert_allclose(gauss, 1 / r0**2, rtol=1e-11)
    assert residual.max() < curvature.PASS_TOL * grid.spacing[0]


def _full_box_mesh(field, level=0.0):
    """Mesh by the previous path, for reference.

    Protect the whole grid, pad one wrapped layer, marching cubes on the whole box,
    weld by exact vertex matching.
    """
    from skimage import measure

    from eulerian_vesicle.analysis.mesh import _protect_level

    protected = _protect_level(np.asarray(field, float), level)
    padded = np.pad(protected, [(0, 1)] * 3, mode="wrap")
    verts, faces, _, _ = measure.marching_cubes(padded, level=level, method="lewiner", allow_degenerate=True)
    for a in range(3):
        verts[verts[:, a] == field.shape[a], a] = 0.0
    uniq, inverse = np.unique(verts, axis=0, return_inverse=True)
    return uniq, inverse.reshape(-1)[faces]


@pytest.mark.parametrize("case", ["crossing_sphere", "two_spheres", "small_sphere", "planes"])
def test_cropped_marching_cubes_equals_the_whole_box(case):
    """Meshing only the box of crossing planes gives the mesh of the whole box.

    With its seam wrap where needed: the same vertices, faces, χ and components.
    """
    grid = Grid.cube(32)
    if case == "small_sphere":
        d = np.broadcast_to(shapes.sphere(*grid.coords, 0.5, center=(1.0, -2.0, 0.3)), grid.shape)
    elif case == "planes":
        d = np.broadcast_to(np.sin(grid.coords[2] + 0.1), grid.shape)
    else:
        d = _field(case, 32, "distance")[1]
    mesh = extract_periodic_mesh(d, grid.spacing, grid.origin)
    uniq, faces = _full_box_mesh(d)
    ref_vertices = grid.origin + uniq * grid.spacing
    assert mesh.n_vertices == len(uniq) and mesh.n_faces == len(faces)

    # Same vertex set, to float32 round-off of the index coordinates (marching cubes
    # works in float32, and the cropped box has its own index origin).  Vertices are
    # matched by their edge key: two integral index coordinates and the edge axis.
    def edge_keys(v):
        s = (v - grid.origin) / grid.spacing
        base = np.floor(s + 1e-3)
        axis = np.argmax(np.abs(s - np.round(s)), axis=1)
        base[np.arange(len(s)), axis] = np.floor(s[np.arange(len(s)), axis])
        base %= grid.shape
        return ((base[:, 0] * 32 + base[:, 1]) * 32 + base[:, 2]) * 3 + axis

    order_new = np.argsort(edge_keys(mesh.vertices))
    order_ref = np.argsort(edge_keys(ref_vertices))
    assert np.array_equal(np.sort(edge_keys(mesh.vertices)), np.sort(edge_keys(ref_vertices)))
    atol = 4 * 32 * float(np.finfo(np.float32).eps) * grid.spacing[0]
    np.testing.assert_allclose(mesh.vertices[order_new], ref_vertices[order_ref], atol=atol)
    # Same faces as vertex triples (up to winding and order).
    rank_new = np.empty(mesh.n_vertices, int)
    rank_new[order_new] = np.arange(mesh.n_vertices)
    rank_ref = np.empty(len(uniq), int)
    rank_ref[order_ref] = np.arange(len(uniq))
    tri_new = np.sort(rank_new[mesh.faces], axis=1)
    tri_ref = np.sort(rank_ref[faces], axis=1)
    assert np.array_equal(tri_new[np.lexsort(tri_new.T[::-1])], tri_ref[np.lexsort(tri_ref.T[::-1])])
    assert mesh.is_closed_oriented()
    # Every face lies in its cell, every vertex on an edge of its cell.
    h = grid.spacing
    local = (mesh.face_coordinates() - grid.origin) / h - mesh.face_cells[:, None, :]
    local -= grid.shape * np.round(local / grid.shape)
    assert np.all(local > -1e-9) and np.all(local < 1 + 1e-9)
    vlocal = (mesh.vertices - grid.origin) / h - mesh.vertex_cells
    vlocal -= grid.shape * np.round(vlocal / grid.shape)
    assert np.all(vlocal > -1e-9) and np.all(vlocal < 1 + 1e-9)


def test_edge_table_components_and_lift_against_scipy():
    """The compiled edge table, components and lift equal their numpy/scipy references."""
    from scipy import sparse
    from scipy.sparse import csgraph

    grid = Grid.cube(32)
    d = np.broadcast_to(
        shapes.union(
            SHAPES["two_spheres"][0](grid),
            shapes.periodic_image(*grid.coords, grid.lengths, shapes.sphere, 0.7, center=(3.0, 2.9, -3.0)),
        ),
        grid.shape,
    )
    mesh = extract_periodic_mesh(d, grid.spacing, grid.origin)
    edges, counts = mesh.edges()
    n = mesh.n_vertices
    directed = mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    keys, ref_counts = np.unique(directed.min(1) * n + directed.max(1), return_counts=True)
    assert np.array_equal(edges, np.stack([keys // n, keys % n], axis=1))
    assert np.array_equal(counts, ref_counts)
    ncomp, labels = mesh.component_labels()
    graph = sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    ref_n, ref_labels = csgraph.connected_components(graph, directed=False)
    assert ncomp == ref_n == 3 and np.array_equal(labels, ref_labels)
    lifted, wraps = mesh.lift()
    assert not wraps.any()
    de = lifted[edges[:, 1]] - lifted[edges[:, 0]]
    np.testing.assert_allclose(mesh.minimum_image(de), de, atol=1e-12)  # every edge its own image
    shift = (lifted - mesh.vertices) / mesh.lengths
    np.testing.assert_allclose(shift, np.round(shift), atol=1e-12)  # whole box shifts only


def test_numpy_reference_quadrature_agrees_with_the_compiled_one():
    """The numpy reference path and the compiled ruler integrate the same surface.

    The reference (piecewise interpolant, Newton projection per point) agrees to within
    the interpolation error.
    """
    grid, d = _field("prolate", 32, "distance")
    m = measure_surface(d, grid.spacing, grid.origin)
    mesh = extract_periodic_mesh(d, grid.spacing, grid.origin)
    interp = interpolation.LocalInterpolator(d, grid.spacing, grid.origin)
    projected, _ = curvature.closest_points(interp, mesh.vertices)
    lifted, _ = mesh.lift(projected)
    quad = curvature.curved_triangle_quadrature(interp, mesh.face_coordinates(lifted))
    area = float(np.sum(quad.weights))
    energy = float(np.sum(0.5 * quad.mean_curvature**2 * quad.weights))
    assert area == pytest.approx(m.area, rel=2e-6)
    assert energy == pytest.approx(m.bending_energy, rel=3e-4)
    assert quad.residual.max() < 1e-6 * grid.spacing[0]


def test_cubes_resolved_with_an_interior_vertex_weld_into_a_closed_mesh():
    """Cubes resolved with an interior vertex weld into a closed, consistently oriented mesh.

    Lewiner's marching cubes resolves some ambiguous cubes with a vertex inside the
    cube (not on an edge): the edge-keyed welding must give it a key of its own.  On
    random periodic fields (every one of them has such cubes) the welded mesh is closed
    and consistently oriented: every edge is used exactly once in each direction.  (A
    level-set field of the paper's scene at 24³ once failed here with "degenerate face".)
    """
    from skimage import measure as skm

    from eulerian_vesicle.analysis.mesh import extract_periodic_mesh

    rng = np.random.default_rng(7)
    for _ in range(5):
        f = rng.standard_normal((8, 8, 8))
        v, _, _, _ = skm.marching_cubes(f, 0.0, method="lewiner", allow_degenerate=True)
        assert np.any(np.count_nonzero(v - np.floor(v) > 0, axis=1) > 1)  # the case is present
        mesh = extract_periodic_mesh(f, 1.0, (0.0, 0.0, 0.0))
        directed = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
        keys = directed[:, 0] * (mesh.vertices.shape[0] + 1) + directed[:, 1]
        assert np.unique(keys).size == keys.size  # no directed edge twice
        reverse = directed[:, 1] * (mesh.vertices.shape[0] + 1) + directed[:, 0]
        assert np.array_equal(np.sort(keys), np.sort(reverse))  # each edge once each way
