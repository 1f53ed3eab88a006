"""Exact signed distances of test shapes, and their exact surface measures.

Every shape function takes broadcastable coordinate arrays ``x, y, z`` (for example
``grid.coords`` of a :class:`~eulerian_vesicle.numerics.grid.Grid`) and returns the **signed
distance to the surface, positive inside** — the sign of the phase field
(``φ ≈ +1`` inside) and of the level-set indicator (docs/conventions.md).
:func:`tanh_profile` turns a distance into the equilibrium phase field
``φ = tanh(d / (√2 ε))``.

The references (:class:`SurfaceReference`) use the project's conventions:
``H = (k1 + k2)/2``, ``K = k1 k2``, ``bending_energy = ∫ ½ H² dS`` (``2π`` for every
sphere, ``½ π² R² / (r √(R² − r²))`` for a torus, ``π²`` for the Clifford torus
``R/r = √2``), ``gauss_integral = ∫ K dS = 2π χ``.

Notes
-----
The distances are exact to round-off (the spheroid's to about ``1e-13`` relative, see
:func:`spheroid`).  On a periodic box they are the distance to one copy of the shape;
:func:`periodic_image` evaluates a shape with minimum-image coordinates so that it may
cross the box boundary.  A signed distance has kinks where its closest point is not
unique (the medial axis: a sphere's centre, a torus's core circle and axis, and the
seam half-way between a shape and its periodic image); tests and meshing code should
keep their stencils off those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate

__all__ = [
    "sphere",
    "torus",
    "spheroid",
    "cylinder",
    "union",
    "periodic_image",
    "tanh_profile",
    "SurfaceReference",
    "sphere_reference",
    "torus_reference",
    "spheroid_reference",
    "spheroid_principal_curvatures",
]

#: Newton iterations allowed for the spheroid's closest-point parameter.  The iteration
#: is monotone and quadratically convergent from its starting bound; 60 is far more
#: than the ≈ 6–10 it needs, and a point that has not converged raises.
SPHEROID_MAX_NEWTON = 60

#: Relative tolerance on the spheroid's closest-point parameter ``u``.
SPHEROID_RTOL = 4.0 * np.finfo(float).eps

#: Relative tolerance asked of ``scipy.integrate.quad`` for the spheroid references.
QUADRATURE_RTOL = 1e-13


def _offsets(x, y, z, center):
    cx, cy, cz = (float(c) for c in center)
    return np.asarray(x, float) - cx, np.asarray(y, float) - cy, np.asarray(z, float) - cz


def sphere(x, y, z, radius, center=(0.0, 0.0, 0.0)):
    """Signed distance to the sphere ``|p − center| = radius``, positive inside.

    Parameters
    ----------
    x, y, z : array_like
        Broadcastable coordinates.
    radius : float
        Sphere radius ``R > 0``.
    center : (3,) sequence of float, optional
        Centre of the sphere.

    Returns
    -------
    d : ndarray
        ``R − |p − center|``, with the broadcast shape of ``x, y, z``.
    """
    dx, dy, dz = _offsets(x, y, z, center)
    return float(radius) - np.sqrt(dx * dx + dy * dy + dz * dz)


def torus(x, y, z, major, minor, center=(0.0, 0.0, 0.0)):
    """Signed distance to a torus with axis along ``z``, positive inside the tube.

    Parameters
    ----------
    x, y, z : array_like
        Broadcastable coordinates.
    major : float
        Radius ``R`` of the core circle (in the plane ``z = center_z``).
    minor : float
        Tube radius ``r``; ``0 < r < R`` gives a ring torus (genus 1).
    center : (3,) sequence of float, optional
        Centre of the torus.

    Returns
    -------
    d : ndarray
        ``r − √((ρ − R)² + z²)`` with ``ρ = √(x² + y²)`` relative to the centre.
    """
    dx, dy, dz = _offsets(x, y, z, center)
    rho = np.sqrt(dx * dx + dy * dy)
    return float(minor) - np.sqrt((rho - float(major)) ** 2 + dz * dz)


def cylinder(x, y, z, radius, axis=2, center=(0.0, 0.0, 0.0)):
    """Signed distance to an infinite circular cylinder, positive inside.

    Parameters
    ----------
    x, y, z : array_like
        Broadcastable coordinates.
    radius : float
        Cylinder radius.
    axis : {0, 1, 2}, optional
        Coordinate axis the cylinder runs along (default ``z``).
    center : (3,) sequence of float, optional
        A point on the cylinder's axis (its component along ``axis`` is ignored).

    Returns
    -------
    d : ndarray
        ``radius −`` (distance to the axis).
    """
    if axis not in (0, 1, 2):
        raise ValueError(f"cylinder axis must be 0, 1 or 2, got {axis!r}")
    offsets = _offsets(x, y, z, center)
    a, b = (offsets[i] for i in range(3) if i != axis)
    return float(radius) - np.sqrt(a * a + b * b)


def _ellipse_distance(p0, p1, e0, e1):
    """Distance from ``(p0, p1) ≥ 0`` to the ellipse ``(q0/e0)² + (q1/e1)² = 1``, ``e0 > e1``.

    The closest point is ``q_i = e_i² p_i / (t + e_i²)`` with ``t`` the largest root of
    ``Σ (e_i p_i / (t + e_i²))² = 1`` (Eberly, "Distance from a point to an ellipse").
    We solve for ``u = t + e1² > 0`` — which keeps ``q1 = e1² p1 / u`` accurate when
    ``u`` is small — with Newton's method on the convex, decreasing
    ``F(u) = (e0 p0 / (u + δ))² + (e1 p1 / u)² − 1``, ``δ = e0² − e1²``.  Starting from
    the lower bound ``u0 = max(e1 p1, e0 p0 − δ)`` (where each term alone is ≤ 1, so
    ``F(u0) ≥ 0``), convexity makes every Newton iterate stay left of the root: the
    iteration is monotone, needs no bracketing safeguard and converges quadratically.
    ``p1 = 0`` (the major axis) is the one case where ``u0`` may be zero; it is solved in
    closed form (inside the evolute the closest point is off the axis).
    """
    delta = e0 * e0 - e1 * e1
    a0 = e0 * p0
    a1 = e1 * p1
    on_axis = p1 == 0.0
    u = np.maximum(a1, a0 - delta)
    u = np.where(on_axis, 1.0, u)  # placeholder, overwritten below
    active = ~on_axis
    for _ in range(SPHEROID_MAX_NEWTON):
        if not active.any():
            break
        ua = u[active]
        s0 = a0[active] / (ua + delta)
        s1 = a1[active] / ua
        f = s0 * s0 + s1 * s1 - 1.0
        df = -2.0 * (s0 * s0 / (ua + delta) + s1 * s1 / ua)
        step = -f / df
        unew = ua + np.maximum(step, 0.0)  # F(u) >= 0 on the left of the root
        u[active] = unew
        # Converged when the step is below tolerance, or when rounding puts ``F`` at
        # or below zero (the root is reached to working precision).
        done = step <= SPHEROID_RTOL * unew
        idx = np.flatnonzero(active)
        active[idx[done]] = False
    else:
        if active.any():
            raise RuntimeError("spheroid distance: Newton iteration did not converge")
    q0 = e0 * e0 * p0 / (u + delta)
    q1 = e1 * e1 * p1 / u
    # Closed form on the major axis: inside the evolute (e0 p0 < δ) the closest point
    # has q0 = e0² p0 / δ; outside it is the vertex (e0, 0).
    inner = on_axis & (a0 < delta)
    q0_axis = np.where(inner, e0 * e0 * p0 / delta, e0)
    q1_axis = np.where(inner, e1 * np.sqrt(np.clip(1.0 - (q0_axis / e0) ** 2, 0.0, None)), 0.0)
    q0 = np.where(on_axis, q0_axis, q0)
    q1 = np.where(on_axis, q1_axis, q1)
    return np.hypot(q0 - p0, q1 - p1)


def spheroid(x, y, z, equatorial, polar, center=(0.0, 0.0, 0.0)):
    """Exact signed distance to the spheroid ``(x² + y²)/a² + z²/c² = 1``, positive inside.

    Parameters
    ----------
    x, y, z : array_like
        Broadcastable coordinates.
    equatorial : float
        Equatorial semi-axis ``a`` (in the ``x, y`` plane).
    polar : float
        Polar semi-axis ``c`` (along ``z``); ``c > a`` is prolate, ``c < a`` oblate.
    center : (3,) sequence of float, optional
        Centre of the spheroid.

    Returns
    -------
    d : ndarray
        Signed Euclidean distance to the surface.

    Notes
    -----
    By symmetry the distance is that from ``(ρ, |z|)`` to the generating ellipse in the
    meridian plane, solved by a monotone Newton iteration on Eberly's quartic parameter
    (see ``_ellipse_distance``); the result is accurate to a few ulps of the box size
    (checked to ``1e-12`` against brute force in ``tests/test_shapes.py``).  The sign
    is that of ``1 − ρ²/a² − z²/c²``.
    """
    a = float(equatorial)
    c = float(polar)
    if not (a > 0 and c > 0):
        raise ValueError(f"spheroid semi-axes must be positive, got a={a!r}, c={c!r}")
    if a == c:
        return sphere(x, y, z, a, center)
    dx, dy, dz = _offsets(x, y, z, center)
    dx, dy, dz = np.broadcast_arrays(dx, dy, dz)
    rho = np.sqrt(dx * dx + dy * dy).ravel()
    zz = np.abs(dz).ravel()
    if c > a:  # prolate: the major axis is z
        dist = _ellipse_distance(zz, rho, c, a)
    else:  # oblate: the major axis is ρ
        dist = _ellipse_distance(rho, zz, a, c)
    inside = (rho / a) ** 2 + (zz / c) ** 2 < 1.0
    return np.where(inside, dist, -dist).reshape(dx.shape)


def union(*distances):
    """Union of shapes given as positive-inside signed distances: elementwise maximum.

    Parameters
    ----------
    *distances : array_like
        Signed distances (positive inside) of the pieces, broadcastable.

    Returns
    -------
    d : ndarray
        ``max_i d_i``.  It is the exact signed distance of the union outside all pieces
        and inside a single piece away from the others; where pieces overlap it is an
        indicator (correct sign and zero level), not a distance, and the surface has a
        crease along the curves where the pieces meet.
    """
    if not distances:
        raise ValueError("union needs at least one distance")
    out = np.asarray(distances[0], float)
    for d in distances[1:]:
        out = np.maximum(out, d)
    return out


def periodic_image(x, y, z, lengths, fn, *args, center=(0.0, 0.0, 0.0), neighbours=False, **kw):
    """Evaluate a shape on a periodic box with minimum-image coordinates.

    The coordinates relative to ``center`` are wrapped into ``[−L/2, L/2)`` per axis,
    and ``fn(dx, dy, dz, *args, **kw)`` is evaluated with the shape centred at the
    origin, so that a shape may cross the box boundary and its signed distance is
    periodic.

    Parameters
    ----------
    x, y, z : array_like
        Broadcastable coordinates.
    lengths : float or (3,) sequence of float
        Box lengths ``L`` per axis (one number for a cube).
    fn : callable
        A shape of this module, ``fn(x, y, z, *args, **kw)`` with its default centre at
        the origin (do not pass ``center`` in ``kw``; pass it here).
    *args
        Positional shape parameters (radius, …).
    center : (3,) sequence of float, optional
        Centre of the shape; any point, it is wrapped too.
    neighbours : bool, optional
        If true, also evaluate the 26 neighbouring images of the minimum image and take
        the maximum (the union of the periodic copies).  The minimum image alone is the
        exact periodic distance for a sphere; for a non-spherical shape the closest
        copy's surface may belong to a neighbouring image near the seam, which
        ``neighbours=True`` accounts for at 27 times the cost.
    **kw
        Keyword shape parameters.

    Returns
    -------
    d : ndarray
        Signed distance (positive inside) to the periodic array of copies.
    """
    lengths = np.broadcast_to(np.asarray(lengths, float), (3,))
    rel = _offsets(x, y, z, center)
    wrapped = [r - length * np.floor(r / length + 0.5) for r, length in zip(rel, lengths)]
    if not neighbours:
        return fn(*wrapped, *args, **kw)
    out = None
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            for sz in (-1, 0, 1):
                d = fn(
                    wrapped[0] + sx * lengths[0],
                    wrapped[1] + sy * lengths[1],
                    wrapped[2] + sz * lengths[2],
                    *args,
                    **kw,
                )
                out = d if out is None else np.maximum(out, d)
    return out


def tanh_profile(d, eps):
    """Equilibrium phase-field profile ``φ = tanh(d / (√2 ε))`` (docs/conventions.md).

    Parameters
    ----------
    d : array_like
        Signed distance, positive inside (so ``φ → +1`` inside).
    eps : float
        Interface width ``ε``.

    Returns
    -------
    phi : ndarray
    """
    return np.tanh(np.asarray(d, float) / (math.sqrt(2.0) * float(eps)))


# --- exact references ---------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceReference:
    """Exact measures of a closed surface, in the project's conventions.

    Attributes
    ----------
    area : float
        Surface area ``∫ dS``.
    volume : float
        Enclosed volume.
    bending_energy : float
        ``∫ ½ H² dS`` with ``H = (k1 + k2)/2`` (``2π`` per sphere).
    gauss_integral : float
        ``∫ K dS = 2π χ`` (Gauss–Bonnet).
    euler_characteristic : int
        ``χ = Σ (2 − 2 g_i)`` over the components.
    components : int
        Number of connected components.
    """

    area: float
    volume: float
    bending_energy: float
    gauss_integral: float
    euler_characteristic: int
    components: int

    @property
    def genus(self) -> int:
        """Total genus ``Σ g_i = components − χ/2``."""
        return self.components - self.euler_characteristic // 2


def sphere_reference(radius):
    """Exact measures of a sphere of radius ``R``: ``4πR²``, ``4πR³/3``, ``2π``, ``4π``.

    Parameters
    ----------
    radius : float

    Returns
    -------
    SurfaceReference
    """
    r = float(radius)
    return SurfaceReference(
        area=4.0 * math.pi * r * r,
        volume=4.0 / 3.0 * math.pi * r**3,
        bending_energy=2.0 * math.pi,
        gauss_integral=4.0 * math.pi,
        euler_characteristic=2,
        components=1,
    )


def torus_reference(major, minor):
    """Exact measures of a ring torus ``R > r``.

    Area ``4π² R r``, volume ``2π² R r²``, ``∫½H² dS = ½ π² R² / (r √(R² − r²))``
    (``π²`` for the Clifford torus ``R = √2 r``), ``∫K dS = 0``, ``χ = 0``.

    Parameters
    ----------
    major, minor : float
        ``R`` and ``r``, with ``R > r > 0``.

    Returns
    -------
    SurfaceReference
    """
    big, small = float(major), float(minor)
    if not (big > small > 0):
        raise ValueError(f"torus_reference needs major > minor > 0, got {big!r}, {small!r}")
    return SurfaceReference(
        area=4.0 * math.pi**2 * big * small,
        volume=2.0 * math.pi**2 * big * small * small,
        bending_energy=0.5 * math.pi**2 * big * big / (small * math.sqrt(big * big - small * small)),
        gauss_integral=0.0,
        euler_characteristic=0,
        components=1,
    )


def spheroid_principal_curvatures(equatorial, polar, beta):
    """Principal curvatures and area density of a spheroid at parametric latitude ``β``.

    The generating ellipse is ``ρ = a cos β``, ``z = c sin β``.  With
    ``W = √(a² sin² β + c² cos² β)``: meridian curvature ``k_m = a c / W³``, parallel
    curvature ``k_p = c / (a W)``, and ``dS = 2π a cos β · W dβ``.

    Parameters
    ----------
    equatorial, polar : float
        Semi-axes ``a`` and ``c``.
    beta : array_like
        Parametric latitude in ``[−π/2, π/2]``.

    Returns
    -------
    k_m, k_p, dS_dbeta : ndarray
    """
    a, c = float(equatorial), float(polar)
    beta = np.asarray(beta, float)
    w = np.sqrt((a * np.sin(beta)) ** 2 + (c * np.cos(beta)) ** 2)
    return a * c / w**3, c / (a * w), 2.0 * math.pi * a * np.cos(beta) * w


def spheroid_reference(equatorial, polar):
    """Exact measures of the spheroid ``(x² + y²)/a² + z²/c² = 1``.

    Volume ``4π a² c / 3``; area and ``∫ ½ H² dS`` by adaptive quadrature
    (``scipy.integrate.quad``, relative tolerance :data:`QUADRATURE_RTOL`) of the
    closed-form principal curvatures of :func:`spheroid_principal_curvatures` over the
    upper half ``β ∈ [0, π/2]``, doubled; ``∫K dS = 4π``, ``χ = 2``.

    Parameters
    ----------
    equatorial, polar : float
        Semi-axes ``a`` and ``c``.

    Returns
    -------
    SurfaceReference
    """
    a, c = float(equatorial), float(polar)

    def area_density(beta):
        return spheroid_principal_curvatures(a, c, beta)[2]

    def bending_density(beta):
        km, kp, ds = spheroid_principal_curvatures(a, c, beta)
        return 0.5 * (0.5 * (km + kp)) ** 2 * ds

    opts = dict(epsabs=0.0, epsrel=QUADRATURE_RTOL, limit=200)
    area = 2.0 * integrate.quad(area_density, 0.0, 0.5 * math.pi, **opts)[0]
    bending = 2.0 * integrate.quad(bending_density, 0.0, 0.5 * math.pi, **opts)[0]
    return SurfaceReference(
        area=area,
        volume=4.0 / 3.0 * math.pi * a * a * c,
        bending_energy=bending,
        gauss_integral=4.0 * math.pi,
        euler_characteristic=2,
        components=1,
    )
