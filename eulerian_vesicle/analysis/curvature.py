"""Curvature from the field, integrated over curved triangles; and mesh-only baselines.

Field curvature (conventions of docs/conventions.md)
-----------------------------------------
The field ``f`` is positive inside, so ``∇f`` points **inward**.  With
``n = −∇f/|∇f|`` the outward unit normal,

* mean curvature ``H = −½ ∇·(∇f/|∇f|) = ½ ∇·n
  = −(|∇f|² tr ∇²f − ∇fᵀ ∇²f ∇f) / (2 |∇f|³)`` — a sphere of radius ``R`` has
  ``H = +1/R`` (the sign is that of the package's ``H = −½∇·n`` with its inward
  ``n = ∇ρ/|∇ρ|``);
* Gaussian curvature ``K = ∇fᵀ adj(∇²f) ∇f / |∇f|⁴`` (Goldman, "Curvature formulas for
  implicit curves and surfaces", CAGD 2005); ``K = 1/R²`` on a sphere, independent of
  the sign of ``f``.

``f``, ``∇f`` and ``∇²f`` come from the local interpolant
(:class:`.interpolation.CellPolynomials` on the ruler's fast path,
:class:`.interpolation.LocalInterpolator` in the numpy reference functions
:func:`closest_points` and :func:`curved_triangle_quadrature`).

Integration over curved triangles
---------------------------------
Each flat triangle ``T`` of the mesh (corners already on the level set) is mapped onto
the surface Σ by the closest-point projection ``Π``: ``y = Π(y) + t n(Π(y))``.  Along a
normal line the area element of the parallel surfaces grows as
``(1 + t k1)(1 + t k2) = 1 + 2tH + t²K``, so

    ∫_Σ g dS = Σ_T ∫_T g(Π(y)) (n(Π(y)) · N_T) / (1 + 2tH + t²K) dA_y

exactly (``N_T`` the triangle's unit normal; the signed factor ``n · N_T`` makes folds
of the projection cancel instead of double counting).  The only discretisation
errors are then the quadrature rule on flat triangles (degree :data:`QUADRATURE_DEGREE`,
error ``O(h^5)`` or better; the integrand is smooth on each triangle whatever its shape,
so sliver triangles cost nothing) and the interpolant (``O(h^6)`` in position,
``O(h^4)`` in curvature at the default order).  Volume uses the same quadrature on the
divergence theorem ``V = ⅓ ∫_Σ (x − c) · n dS`` on each component lifted to ``R^3``.

The ruler's fast path (:func:`face_quadrature`, :func:`project_to_level`)
---------------------------------------------------------------------------
Marching cubes keeps every triangle inside one grid cube; all points of a triangle are
measured on that cube's interpolation polynomial (:class:`.interpolation.CellPolynomials`),
so the integrand is smooth on the whole triangle (the piecewise interpolant's
derivatives jump across cube faces).  Each point is projected by *passes*: one
evaluation of ``f, ∇f, ∇²f`` at the current point, then the exact closest point on the
quadratic model there (cheap fixed-point steps, no field evaluation).  The model's
error is third order in the distance moved, so from a point of a flat inscribed
triangle (``t ≲ h²κ/8``) the first pass lands within ``κ² t³`` (≈ 2e-8 h at 64³) and
the second settles it; :data:`PASS_TOL` ends the passes, :data:`PROJECTION_PASSES`
bounds them.  ``H`` and ``K`` come from the last evaluation, within ``PASS_TOL`` of
the foot point.  One compiled loop per face does the six points, their weights and
the per-face sums; its cost is two evaluations (≈ 2 × 924 multiply-adds) per point.

Mesh-only baselines, and why they are not the ruler
---------------------------------------------------
:func:`cotangent_bending_energy` (Meyer et al. 2003: cotangent Laplacian of the
vertex positions, mixed Voronoi areas) and :func:`ball_bending_energy` (trimesh's
``discrete_mean_curvature_measure``, Cohen-Steiner–Morvan normal cycle on balls)
compute ``∫½H²`` from the triangles alone.  On marching-cubes meshes they do not
converge.  Relative errors of ``∫½H²`` measured on raw marching-cubes meshes of signed
distances (``tests/test_geometry.py::test_mesh_only_curvature_does_not_converge``
prints them; N = 128 from a one-off run with the same code)::

    shape                     N=32       N=64       N=128
    sphere R=1.5, cotangent   +2.5e-2    +2.7e-2    +2.8e-2
    sphere R=1.5, ball r=3h   -5.6e-2    -5.3e-2
    Clifford r=1.1, cotangent +5.9e-2    +7.8e-2    +7.2e-2
    Clifford r=1.1, ball r=3h -7.0e-2    -5.2e-2
    field ruler (this module) sphere +1.3e-6 / -4.3e-9 / -6.4e-11,
                              Clifford +1.5e-3 / +7.2e-6 / +4.0e-7

Projecting the vertices exactly onto the surface makes the cotangent measure worse
(+16 % … +35 %): the error comes from the marching-cubes triangle shapes, not from
the vertex positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .interpolation import LocalInterpolator

__all__ = [
    "field_curvatures",
    "closest_points",
    "CurvedQuadrature",
    "curved_triangle_quadrature",
    "triangle_rule",
    "cotangent_bending_energy",
    "ball_bending_energy",
    "QUADRATURE_DEGREE",
    "PROJECTION_TOL",
    "PROJECTION_MAX_ITER",
    "PROJECTION_PASSES",
    "PASS_TOL",
    "MODEL_ITERATIONS",
    "MODEL_TOL",
    "FaceQuadrature",
    "project_to_level",
    "face_quadrature",
]

#: Polynomial degree integrated exactly by the rule on each flat triangle: 4, the
#: 6-point rule.  The integrand ``g(Π(y)) (n·N_T)/(1 + 2tH + t²K)`` is smooth on each
#: triangle, and the rule's error is below the interpolant's on every test shape: the
#: 7-point degree-5 rule changes no relative error by more than 2e-9 at N = 64 (of
#: errors 1e-10 … 5e-4) and 2e-6 at N = 32 (the torus's ∫½H², -7.5e-6 against
#: -9.2e-6; area and volume by ≤ 2e-7), at 7/6 of the cost.  Degree-3 rules are not
#: enough (area errors up to 7e-5 at N = 32).
QUADRATURE_DEGREE = 4

#: Closest-point iteration stops when a point moves less than this, in grid spacings.
#: The next move would be ≲ 1 % of the last (the contraction factor is ~``h²κ``), so
#: the foot points are accurate to ~``1e-11 h``.  Much smaller tolerances are not
#: reachable everywhere: a marching-cubes vertex lies on a cell face, where the
#: piecewise interpolant's gradient jumps by ``O(h^p)``, and the iteration can settle
#: into a limit cycle of amplitude ~``1e-12 h`` there.
PROJECTION_TOL = 1e-9

#: Most closest-point iterations.  Each one divides the tangential error by about
#: ``|t| κ ≲ h² κ`` and squares the normal one, so three to four suffice from a
#: marching-cubes vertex or a point of an inscribed triangle.
PROJECTION_MAX_ITER = 12

#: Most passes of the compiled projection (:func:`project_to_level`), each one field
#: evaluation with the Hessian.  Two suffice from a point of a flat triangle inscribed
#: in the surface (the second lands to round-off); the bound only stops a point that
#: cannot converge (a kink of the field on the surface), whose last move is then
#: reported as the residual.
PROJECTION_PASSES = 8

#: A pass that moves the point less than this many grid spacings is the last.  The
#: curvature is then taken at most ``1e-7 h`` from the foot point: a relative error
#: ``≲ 1e-7 hκ`` in ``H``.
PASS_TOL = 1e-7

#: Most fixed-point steps on the quadratic model per pass.  Each divides the
#: tangential error by about ``|t|κ ≲ h²κ²/8`` (≤ 0.03 at ``hκ = 0.5``) and squares
#: the normal one: from the first pass's starting distance ``t ≲ 0.05 h`` eight reach
#: round-off even at that curvature; typically three do.
MODEL_ITERATIONS = 8

#: A model step that moves less than this fraction of :data:`PASS_TOL` ends the pass's
#: model iteration: the foot point of the model is then known to ``1e-10 h``.
MODEL_TOL = 1e-3


def triangle_rule(degree: int = QUADRATURE_DEGREE) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric quadrature on the reference triangle.

    Parameters
    ----------
    degree : {4, 5, 6}
        Degree of exactness: 4 → the 6-point rule of Strang & Fix (Dunavant's degree-4
        rule; points and weights in closed form), 5 → Radon's 7-point rule,
        6 → Dunavant's 12-point rule.  All have positive weights and interior points.

    Returns
    -------
    barycentric : (Q, 3) array
        Barycentric coordinates of the points.
    weights : (Q,) array
        Weights summing to 1 (multiply by the triangle area).
    """
    if degree == 4:
        root = math.sqrt(38.0 - 44.0 * math.sqrt(0.4))
        s10 = math.sqrt(10.0)
        a1, a2 = (8.0 - s10 + root) / 18.0, (8.0 - s10 - root) / 18.0
        disc = math.sqrt(213125.0 - 53320.0 * s10)
        w1, w2 = (620.0 + disc) / 3720.0, (620.0 - disc) / 3720.0
        pts = [(1 - 2 * a1, a1, a1), (a1, 1 - 2 * a1, a1), (a1, a1, 1 - 2 * a1)]
        pts += [(1 - 2 * a2, a2, a2), (a2, 1 - 2 * a2, a2), (a2, a2, 1 - 2 * a2)]
        return np.array(pts), np.array([w1] * 3 + [w2] * 3)
    if degree == 5:
        s15 = math.sqrt(15.0)
        a1, b1 = (6 - s15) / 21, (9 + 2 * s15) / 21
        a2, b2 = (6 + s15) / 21, (9 - 2 * s15) / 21
        pts = [(1 / 3, 1 / 3, 1 / 3)]
        pts += [(b1, a1, a1), (a1, b1, a1), (a1, a1, b1)]
        pts += [(b2, a2, a2), (a2, b2, a2), (a2, a2, b2)]
        w = [9 / 40] + [(155 - s15) / 1200] * 3 + [(155 + s15) / 1200] * 3
        return np.array(pts), np.array(w)
    if degree == 6:
        orbit3 = [
            (0.501426509658179, 0.249286745170910, 0.116786275726379),
            (0.873821971016996, 0.063089014491502, 0.050844906370207),
        ]
        pts, w = [], []
        for a, b, weight in orbit3:
            pts += [(a, b, b), (b, a, b), (b, b, a)]
            w += [weight] * 3
        a, b, c, weight = 0.053145049844817, 0.310352451033784, 0.636502499121399, 0.082851075618374
        pts += [(a, b, c), (a, c, b), (b, a, c), (b, c, a), (c, a, b), (c, b, a)]
        w += [weight] * 6
        w = np.array(w)
        return np.array(pts), w / w.sum()
    raise ValueError(f"triangle_rule: degree must be 4, 5 or 6, got {degree!r}")


def field_curvatures(grad: np.ndarray, hess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and Gaussian curvature of the level sets of a positive-inside field.

    Parameters
    ----------
    grad : (M, 3) array
        ``∇f``.
    hess : (M, 3, 3) array
        ``∇²f``.

    Returns
    -------
    H : (M,) array
        ``(k1 + k2)/2``, positive on a sphere (see the module docstring).
    K : (M,) array
        ``k1 k2``.
    """
    g2 = np.einsum("mi,mi->m", grad, grad)
    gn = np.sqrt(g2)
    trace = np.trace(hess, axis1=1, axis2=2)
    ghg = np.einsum("mi,mij,mj->m", grad, hess, grad)
    mean = -(g2 * trace - ghg) / (2.0 * gn**3)
    h = hess
    adj = np.empty_like(h)
    adj[:, 0, 0] = h[:, 1, 1] * h[:, 2, 2] - h[:, 1, 2] * h[:, 2, 1]
    adj[:, 1, 1] = h[:, 0, 0] * h[:, 2, 2] - h[:, 0, 2] * h[:, 2, 0]
    adj[:, 2, 2] = h[:, 0, 0] * h[:, 1, 1] - h[:, 0, 1] * h[:, 1, 0]
    adj[:, 0, 1] = adj[:, 1, 0] = h[:, 0, 2] * h[:, 1, 2] - h[:, 0, 1] * h[:, 2, 2]
    adj[:, 0, 2] = adj[:, 2, 0] = h[:, 0, 1] * h[:, 1, 2] - h[:, 0, 2] * h[:, 1, 1]
    adj[:, 1, 2] = adj[:, 2, 1] = h[:, 0, 1] * h[:, 0, 2] - h[:, 0, 0] * h[:, 1, 2]
    gauss = np.einsum("mi,mij,mj->m", grad, adj, grad) / (g2 * g2)
    return mean, gauss


def closest_points(
    interp: LocalInterpolator,
    y: np.ndarray,
    level: float = 0.0,
    tol: float = PROJECTION_TOL,
    max_iter: int = PROJECTION_MAX_ITER,
):
    """Closest points on ``f = level`` of points ``y`` near it.

    Iteration: linearise ``f`` at the current ``x_k``, and solve for the point of the
    line ``y + s n̂_k`` (``n̂_k = ∇f(x_k)/|∇f(x_k)|``) on the linearised level:
    ``x_{k+1} = y + s n̂_k``, ``s = (level − f_k − ∇f_k · (y − x_k)) / |∇f_k|``.  Its fixed
    point has ``f = level`` and ``y − x ∥ ∇f(x)``: the orthogonal foot point.

    Parameters
    ----------
    interp : LocalInterpolator
    y : (M, 3) array
        Points within a fraction of a cell of the level set.
    level : float
    tol : float
        Stop when no point moves more than ``tol`` grid spacings.
    max_iter : int

    Returns
    -------
    x : (M, 3) array
        Foot points.
    iterations : int
        Iterations used (``max_iter`` if not converged to ``tol``).
    """
    y = np.asarray(y, float)
    x = y.copy()
    active = np.ones(len(y), dtype=bool)
    step_tol = tol * float(np.min(interp.spacing))
    for it in range(1, max_iter + 1):
        xa, ya = x[active], y[active]
        f, g = interp.evaluate(xa, 1)
        gn = np.sqrt(np.einsum("mi,mi->m", g, g))
        nh = g / gn[:, None]
        s = (level - f - np.einsum("mi,mi->m", g, ya - xa)) / gn
        xn = ya + s[:, None] * nh
        moved = np.sqrt(np.einsum("mi,mi->m", xn - xa, xn - xa))
        x[active] = xn
        idx = np.flatnonzero(active)
        active[idx[moved < step_tol]] = False
        if not active.any():
            return x, it
    return x, max_iter


@dataclass(frozen=True)
class CurvedQuadrature:
    """Quadrature points on Σ with their weights and field geometry.

    Attributes
    ----------
    points : (M, 3) array
        Foot points on the level set (lifted coordinates of their face).
    weights : (M,) array
        ``dS`` weights: rule weight × flat area × ``(n·N_T)/(1 + 2tH + t²K)``.
    normals : (M, 3) array
        Outward unit normals ``−∇f/|∇f|``.
    mean_curvature, gauss_curvature : (M,) arrays
    residual : (M,) array
        ``|f − level| / |∇f|`` at the foot points (a distance).
    face : (M,) int array
        Face of each point.
    iterations : int
        Closest-point iterations used.
    """

    points: np.ndarray
    weights: np.ndarray
    normals: np.ndarray
    mean_curvature: np.ndarray
    gauss_curvature: np.ndarray
    residual: np.ndarray
    face: np.ndarray
    iterations: int


def curved_triangle_quadrature(
    interp: LocalInterpolator, corners: np.ndarray, level: float = 0.0, degree: int = QUADRATURE_DEGREE
) -> CurvedQuadrature:
    """Quadrature over the surface through the closest-point map of flat triangles.

    Parameters
    ----------
    interp : LocalInterpolator
    corners : (F, 3, 3) array
        Triangle corners (unwrapped per face), oriented outward, ideally on Σ.
    level : float
    degree : int
        Degree of the flat-triangle rule (:func:`triangle_rule`).

    Returns
    -------
    CurvedQuadrature
    """
    bary, w = triangle_rule(degree)
    nq = len(w)
    y = np.einsum("qk,fkd->fqd", bary, corners).reshape(-1, 3)
    face = np.repeat(np.arange(len(corners)), nq)
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])  # 2 A_T N_T
    x, iterations = closest_points(interp, y, level)
    f, g, hess = interp.evaluate(x, 2)
    gn = np.sqrt(np.einsum("mi,mi->m", g, g))
    normal = -g / gn[:, None]
    mean, gauss = field_curvatures(g, hess)
    t = np.einsum("mi,mi->m", y - x, normal)
    jac = np.einsum("mi,mi->m", normal, np.repeat(cross, nq, axis=0)) * 0.5
    weights = np.tile(w, len(corners)) * jac / (1.0 + 2.0 * t * mean + t * t * gauss)
    return CurvedQuadrature(
        points=x,
        weights=weights,
        normals=normal,
        mean_curvature=mean,
        gauss_curvature=gauss,
        residual=np.abs(f - level) / gn,
        face=face,
        iterations=iterations,
    )


# --- the ruler's fast path: per-cell polynomials, compiled ---------------------------


@dataclass(frozen=True)
class FaceQuadrature:
    """Per-face sums of the curved-triangle quadrature (:func:`face_quadrature`).

    Attributes
    ----------
    area, bending, gauss, volume : (F,) arrays
        ``Σ w``, ``Σ ½H² w``, ``Σ K w`` and ``Σ (x − c)·n w / 3`` over the face's points.
    residual : (F,) array
        Largest last move of the closest-point passes (a distance; below
        ``PASS_TOL h`` when converged).
    max_curvature : (F,) array
        Largest principal curvature magnitude ``|H| + √(H² − K)`` at the face's points.
    flat_area : (F,) array
        Area of the flat triangle.
    angle_sum : (F,) array
        Sum of its three corner angles (for the angle-defect sum).
    """

    area: np.ndarray
    bending: np.ndarray
    gauss: np.ndarray
    volume: np.ndarray
    residual: np.ndarray
    max_curvature: np.ndarray
    flat_area: np.ndarray
    angle_sum: np.ndarray


def project_to_level(polys, points, rows, level: float = 0.0):
    """Closest points on the level set of cell polynomials (compiled; see Notes).

    Parameters
    ----------
    polys : CellPolynomials
    points : (M, 3) array
        Points near the level set.
    rows : (M,) int array
        Cell (row of ``polys.cells``) whose polynomial measures each point.
    level : float

    Returns
    -------
    foot : (M, 3) array
    normal : (M, 3) array
        Outward unit normal ``−∇f/|∇f|`` at the foot point.
    mean, gauss : (M,) arrays
        ``H`` and ``K`` there.
    residual : (M,) array
        Length of the last move.

    Notes
    -----
    Each of at most :data:`PROJECTION_PASSES` passes evaluates ``f, ∇f, ∇²f`` at the
    current point ``x_k`` and solves the closest-point problem for the quadratic model
    ``q(x) = f + ∇f·d + ½ dᵀ∇²f d``, ``d = x − x_k``, by at most
    :data:`MODEL_ITERATIONS` steps of the iteration of :func:`closest_points` applied to
    ``q`` (no field evaluation).  The model's error is ``O(|d|³)``, so from a point at
    distance ``t ~ h²κ`` of the surface the first pass lands within ``~κ² t³`` of the
    foot point and the second to round-off; passes stop once one moves less than
    :data:`PASS_TOL` grid spacings.  ``H`` and ``K`` are those of the last evaluation
    (within that last move of the foot point), the normal that of the model at the
    foot point.
    """
    from . import _kernels

    points = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 3))
    rows = np.ascontiguousarray(np.asarray(rows, dtype=np.int64).reshape(-1))
    out = np.empty((len(points), 8))
    residual = np.empty(len(points))
    tol = PASS_TOL * float(np.min(polys.spacing))
    _kernels.project_points(
        polys.coef, polys.cells, polys.origin, polys.spacing, polys.lengths, rows, points, float(level),
        PROJECTION_PASSES, tol, MODEL_ITERATIONS, MODEL_TOL * tol, out, residual,
    )  # fmt: skip
    return out[:, :3], out[:, 3:6], out[:, 6], out[:, 7], residual


def face_quadrature(
    polys, vertices, faces, rows, centre, face_label, level: float = 0.0, degree: int = QUADRATURE_DEGREE
) -> FaceQuadrature:
    """Curved-triangle quadrature of every face on its cell's polynomial (compiled).

    The rule is that of :func:`curved_triangle_quadrature`,

        ``∫_Σ g dS = Σ_T ∫_T g(Π(y)) (n·N_T) / (1 + 2tH + t²K) dA_y``,

    with the points of face ``T`` projected (:func:`project_to_level`) onto the level
    set of the polynomial of the cell that contains ``T``; the volume integrand is
    ``⅓ (x − c)·n`` (divergence theorem about the point ``c``).

    Parameters
    ----------
    polys : CellPolynomials
    vertices : (V, 3) array
        Vertex positions (on the surface); each face is unwrapped around its corner 0
        by the minimum-image convention.
    faces : (F, 3) int array
        Oriented outward.
    rows : (F,) int array
        Cell (row of ``polys.cells``) of each face.
    centre : (C, 3) array
        Point ``c`` per component, in the unwrapping of ``vertices``.
    face_label : (F,) int array
        Component of each face.
    level : float
    degree : int
        Degree of the flat-triangle rule (:func:`triangle_rule`).

    Returns
    -------
    FaceQuadrature
    """
    from . import _kernels

    bary, w = triangle_rule(degree)
    out = np.empty((len(faces), 8))
    tol = PASS_TOL * float(np.min(polys.spacing))
    _kernels.face_quadrature(
        polys.coef, polys.cells, polys.origin, polys.spacing, polys.lengths,
        np.ascontiguousarray(np.asarray(rows, dtype=np.int64).reshape(-1)),
        np.ascontiguousarray(vertices, dtype=float), np.ascontiguousarray(faces, dtype=np.int64),
        np.ascontiguousarray(centre, dtype=float), np.ascontiguousarray(face_label, dtype=np.int64),
        np.ascontiguousarray(bary), np.ascontiguousarray(w), float(level),
        PROJECTION_PASSES, tol, MODEL_ITERATIONS, MODEL_TOL * tol, out,
    )  # fmt: skip
    return FaceQuadrature(*(out[:, k] for k in range(8)))


# --- mesh-only baselines --------------------------------------------------------------


def _corner_angles(corners):
    """Angles ``(F, 3)`` at each corner and the face areas ``(F,)``."""
    angles = np.empty(corners.shape[:2])
    for k in range(3):
        a = corners[:, (k + 1) % 3] - corners[:, k]
        b = corners[:, (k + 2) % 3] - corners[:, k]
        angles[:, k] = np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))
    area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    return angles, area


def cotangent_bending_energy(corners: np.ndarray, faces: np.ndarray, n_vertices: int) -> float:
    """``∫½H²`` from the cotangent Laplacian of the mesh alone (Meyer et al. 2003).

    ``Δx_i = (1/2A_i) Σ_j (cot α_ij + cot β_ij)(x_j − x_i) = −2H_i n_i`` with the
    mixed Voronoi area ``A_i``; the energy is ``Σ_i ½ H_i² A_i``.

    Parameters
    ----------
    corners : (F, 3, 3) array
        Unwrapped corner coordinates per face.
    faces : (F, 3) int array
    n_vertices : int

    Returns
    -------
    float
    """
    angles, area = _corner_angles(corners)
    lap = np.zeros((n_vertices, 3))
    mixed = np.zeros(n_vertices)
    cot = 1.0 / np.tan(angles)
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3  # edge opposite corner k
        e = corners[:, j] - corners[:, i]
        contrib = cot[:, k, None] * e
        np.add.at(lap, faces[:, i], contrib)
        np.add.at(lap, faces[:, j], -contrib)
    obtuse = angles > 0.5 * np.pi
    any_obtuse = obtuse.any(axis=1)
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        # Voronoi part at corner k: (|e_ki|² cot θ_j + |e_kj|² cot θ_i) / 8.
        eki = np.sum((corners[:, i] - corners[:, k]) ** 2, axis=1)
        ekj = np.sum((corners[:, j] - corners[:, k]) ** 2, axis=1)
        voronoi = (eki * cot[:, j] + ekj * cot[:, i]) / 8.0
        a_k = np.where(any_obtuse, np.where(obtuse[:, k], area / 2, area / 4), voronoi)
        np.add.at(mixed, faces[:, k], a_k)
    mean = np.linalg.norm(lap, axis=1) / (4.0 * mixed)
    return float(np.sum(0.5 * mean**2 * mixed))


def ball_bending_energy(vertices: np.ndarray, faces: np.ndarray, radius: float) -> float:
    """``∫½H²`` from trimesh's normal-cycle mean-curvature measure on balls.

    ``trimesh.curvature.discrete_mean_curvature_measure`` returns ``∫_{B(v,r)} H dS``
    over a ball of radius ``r`` at each vertex; ``H_v`` is that over the ball's surface
    area ``π r²``, and the energy ``Σ_v ½ H_v² A_v`` with barycentric vertex areas.

    Parameters
    ----------
    vertices : (V, 3) array
        Vertices of a mesh closed in ``R^3`` (lifted).
    faces : (F, 3) int array
    radius : float
        Ball radius (a few grid spacings).

    Returns
    -------
    float
    """
    import trimesh
    from trimesh.curvature import discrete_mean_curvature_measure

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    measure = discrete_mean_curvature_measure(mesh, mesh.vertices, radius)
    mean = measure / (np.pi * radius**2)
    vertex_area = np.zeros(len(vertices))
    np.add.at(vertex_area, faces.ravel(), np.repeat(mesh.area_faces / 3.0, 3))
    return float(np.sum(0.5 * mean**2 * vertex_area))
