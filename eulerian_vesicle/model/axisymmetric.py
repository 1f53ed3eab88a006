"""Sharp-interface reference: axisymmetric minima of the Helfrich energy at fixed A and V.

An independent check for the Eulerian models (it imports nothing from the package):
the minimum of the bending energy

    E = ∫ ½ H² dA,     H = (k1 + k2)/2,

over closed, axisymmetric, genus-0 surfaces of prescribed area ``A`` and enclosed
volume ``V`` (no spontaneous curvature), on the three branches of Seifert, Berndl &
Lipowsky, Phys. Rev. A 44, 1182 (1991) ("SBL"): ``prolate``, ``oblate`` (both
up-down symmetric) and ``stomatocyte`` (not).  Any sphere has ``E = 2π``; results are
reported as ``E/2π``, which equals SBL's ``F/(8πκ)`` with ``F = (κ/2)∮(2H)² dA``.
The reduced volume is ``v = V / ((4π/3) R0³)``, ``R0 = √(A/4π)``.

Method
------
The generating curve runs from the pole on the axis at the bottom to the other pole,
parametrized by arclength ``s ∈ [0, L]`` with tangent angle ``ψ(s)``::

    r' = cos ψ,   z' = sin ψ,   k1 = ψ',   k2 = sin ψ / r,
    E = (π/4) ∫ (ψ' + sin ψ / r)² r ds,
    A = 2π ∫ r ds,   V = π ∫ r² sin ψ ds.

With ``t = s/L ∈ [0, 1]`` the angle is a sine series (a spectral Ritz method)

    ψ(t) = π t + Σ_k a_k sin(k π t),

which builds in both pole conditions ``ψ(0) = 0`` and ``ψ(1) = π``.  A smooth surface
of revolution has ``ψ`` odd about each pole (the meridian continued through the axis),
so the odd periodic extension of ``ψ − πt`` is smooth and the series converges
*exponentially* in the number of modes (a finite-difference scheme on ``ψ(s)`` would be
second order).  Up-down symmetry ``ψ(1 − t) = π − ψ(t)`` keeps only even ``k``; it also
closes the curve (``r(L) = 0``) identically.  The stomatocyte keeps every ``k`` and the
closure ``r(L) = 0`` is an explicit constraint.

``r`` and ``z`` are the Chebyshev-spectral indefinite integrals of ``cos ψ`` and
``sin ψ`` on Chebyshev–Lobatto nodes, and every integral over ``s`` is Clenshaw–Curtis
quadrature on the same nodes (the weights are the last row of the integration matrix),
both exponentially accurate for analytic integrands.  The axis singularity is
harmless in this form: the integrand ``r ψ'² + 2 ψ' sin ψ + sin² ψ / r`` is smooth and
vanishes at a pole (``sin ψ ~ ψ'(0) s``, ``r ~ s``), and the only nodes with ``r = 0``
are the poles themselves, where it is set to its limit ``0``.

The energy is scale invariant, so the optimization runs at ``L = 1`` with the single
shape constraint ``v(a) = v`` (plus ``r(1) = 0`` for the stomatocyte), by SLSQP with
exact gradients; the minimizer is then scaled to the requested area.  The solve
continues in the number of modes (8 modes from a spheroid or sphere-in-sphere guess,
then doubling, each level starting from the coarser minimizer), which makes SLSQP
converge from crude guesses.

Lagrange multipliers
--------------------
At a constrained minimum ``δE = p δV − σ δA``, i.e. ``E + σA − pV`` is stationary:
``p`` is the pressure difference inside minus outside and ``σ`` the membrane tension,
in units of the bending modulus of ``E`` (``κ = 1`` for ``∫½H²dA``): ``p`` per length³
and ``σ`` per length².  SBL's ``ΔP`` and ``Σ`` (their ``κ``) are ``4p`` and ``4σ``.
Scale invariance of ``E`` gives ``2σA = 3pV``; the pair follows from the multiplier
``μ`` of ``v``: ``p = μ v / V``, ``σ = 3 μ v / (2A)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import chebyshev as cheb
from scipy import integrate, optimize, spatial

__all__ = [
    "BRANCHES",
    "AxisymmetricShape",
    "solve_shape",
    "branch_energy",
    "tabulate_branch",
    "branch_crossing",
    "axisymmetric_energy",
    "spheroid_reduced_volume",
    "clenshaw_curtis",
]

#: The branches of the spontaneous-curvature-free model (SBL 1991).
BRANCHES = ("prolate", "oblate", "stomatocyte")

#: Default number of sine modes.  For the symmetric branches the modes are
#: ``k = 2, 4, …, 2n``; for the stomatocyte ``k = 1, …, n``.  At these values the
#: symmetric energies are converged to ≈ 1e-15 over 0.55 ≤ v ≤ 0.95 and the
#: stomatocyte's to < 1e-8 for v ≥ 0.55 (2e-7 at v = 0.5, 3e-6 at 0.45: its neck
#: narrows as v decreases), judged against solves with more modes.
DEFAULT_MODES = {"prolate": 16, "oblate": 16, "stomatocyte": 128}

#: Chebyshev–Lobatto quadrature nodes per unit of the highest sine wavenumber.  The
#: integrands (``cos ψ``, ``r ψ'²`` …) have a spectrum several times wider than ``ψ``'s;
#: 4 nodes per wavenumber (plus :data:`QUADRATURE_EXTRA_NODES`) keeps the quadrature
#: error far below the truncation error of the series.
QUADRATURE_NODES_PER_WAVENUMBER = 4

#: Extra quadrature nodes, so that few-mode solves still resolve the integrands.
QUADRATURE_EXTRA_NODES = 48

#: SLSQP's stopping tolerance on the energy (``ftol``).  The energy is stationary at the
#: minimum, so ``ftol`` near round-off leaves the coefficients converged to ≈ √ftol and
#: the energy to ≈ ftol.
OPTIMIZER_FTOL = 1e-14

#: SLSQP iteration cap; the solves need ≈ 30–300 iterations.
OPTIMIZER_MAXITER = 2000

#: Largest violation of a shape constraint (``v``, and ``r(1)/L``) accepted after the
#: optimizer; a larger one raises.
CONSTRAINT_TOL = 1e-10

#: Reduced volumes this close to 1 return the exact sphere: the sphere is the only
#: closed surface with ``v = 1`` (isoperimetric inequality), and there the constraint
#: gradient vanishes, which SLSQP cannot handle.
SPHERE_V_TOL = 1e-12

#: Profile points per unit of ``L/R0`` of the polyline used by
#: :meth:`AxisymmetricShape.signed_distance`: its chord error is ``≈ h² κ / 8``,
#: ``≈ 1e-8 R0`` for the sphere.
DISTANCE_POINTS_PER_R0 = 4096

#: The signed distance first finds the nearest vertex of a coarse polyline, every
#: ``DISTANCE_COARSENING``-th vertex of the fine one (KD-tree), then the closest point
#: on the ``2 × DISTANCE_COARSENING`` fine segments around it.  A KD-tree over a curve
#: is slow for points far from it (near the centre of a sphere every vertex is nearly
#: as close), so it holds only the coarse vertices.
DISTANCE_COARSENING = 16

#: Points processed per batch by the signed distance (bounds its temporary arrays,
#: about ten of 2^16 × 32 floats, to ≈ 150 MB).
DISTANCE_BATCH = 1 << 16

#: Sphere-in-sphere starting guess of the stomatocyte: neck radius of curvature and
#: throat radius, in units of ``R0``.
STOMATOCYTE_NECK_CURVATURE_RADIUS = 0.15
STOMATOCYTE_NECK_THROAT = 0.2

#: Samples of the spheroid's meridian used to fit the starting sine series.
GUESS_SAMPLES = 2001


# ---------------------------------------------------------------------------------------
# Spectral discretization
# ---------------------------------------------------------------------------------------


def clenshaw_curtis(m):
    """Chebyshev–Lobatto nodes on ``[0, 1]``, the spectral integration matrix and weights.

    Parameters
    ----------
    m : int
        Polynomial degree; there are ``m + 1`` nodes ``t_j = (1 − cos(jπ/m))/2``.

    Returns
    -------
    t : ndarray, shape (m + 1,)
        Nodes, increasing from 0 to 1.
    integ : ndarray, shape (m + 1, m + 1)
        ``(integ @ f)[j] = ∫_0^{t_j} p(t) dt`` for the degree-``m`` interpolant ``p`` of
        the nodal values ``f``.
    weights : ndarray, shape (m + 1,)
        Clenshaw–Curtis weights, ``weights @ f = ∫_0^1 p dt`` (the last row of ``integ``).
    """
    u = -np.cos(np.pi * np.arange(m + 1) / m)  # ascending on [−1, 1]
    vander = cheb.chebvander(u, m)
    # Coefficients → antiderivative coefficients (vanishing at u = −1), column by column.
    eye = np.eye(m + 1)
    anti = np.stack([cheb.chebint(eye[:, k], lbnd=-1.0) for k in range(m + 1)], axis=1)
    vander_int = cheb.chebvander(u, m + 1)
    # dt = du/2.
    integ = 0.5 * vander_int @ anti @ np.linalg.inv(vander)
    integ[0] = 0.0  # exactly: the integral from 0 to 0
    t = 0.5 * (u + 1.0)
    t[0], t[-1] = 0.0, 1.0
    return t, integ, integ[-1].copy()


@dataclass(frozen=True)
class _Discretization:
    """Nodes, quadrature and sine basis of one (branch symmetry, mode count)."""

    symmetric: bool
    n_modes: int
    t: np.ndarray
    integ: np.ndarray
    weights: np.ndarray
    wavenumbers: np.ndarray
    basis: np.ndarray  # sin(kπt) at the nodes, (nodes, modes)
    dbasis: np.ndarray  # d/dt of it

    @classmethod
    def make(cls, symmetric, n_modes):
        k = np.arange(1, n_modes + 1) * (2 if symmetric else 1)
        m = QUADRATURE_NODES_PER_WAVENUMBER * int(k[-1]) + QUADRATURE_EXTRA_NODES
        t, integ, w = clenshaw_curtis(m)
        arg = np.pi * np.outer(t, k)
        basis = np.sin(arg)
        # ψ(1) = π exactly: sin(kπ) is 1e-16, not 0, in floating point.
        basis[0] = basis[-1] = 0.0
        return cls(symmetric, n_modes, t, integ, w, k.astype(float), basis, np.pi * k * np.cos(arg))

    def angle(self, a):
        """``ψ`` and ``dψ/dt`` at the nodes for coefficients ``a``."""
        return np.pi * self.t + self.basis @ a, np.pi + self.dbasis @ a


_CACHE: dict[tuple[bool, int], _Discretization] = {}


def _discretization(symmetric, n_modes):
    key = (bool(symmetric), int(n_modes))
    if key not in _CACHE:
        _CACHE[key] = _Discretization.make(*key)
    return _CACHE[key]


def _safe_ratio(num, den):
    """``num/den`` with ``0`` where ``den == 0`` (the poles, where the limit is used)."""
    out = np.zeros_like(num)
    np.divide(num, den, out=out, where=den != 0.0)
    return out


def axisymmetric_energy(r, psi, dpsi_ds, ds_weights):
    """Quadrature of ``E = ∫ ½ H² dA`` for a meridian given at quadrature nodes.

    Implements ``E = (π/4) Σ_j w_j (r ψ_s² + 2 ψ_s sin ψ + sin² ψ / r)_j``, the
    expansion of ``(π/4)(ψ_s + sin ψ / r)² r`` that stays finite on the axis: at a node
    with ``r = 0`` (a pole, where ``sin ψ = 0`` too) the bracket is its limit ``0``.

    Parameters
    ----------
    r : ndarray
        Distance from the axis at the nodes (length).
    psi : ndarray
        Tangent angle ``ψ`` (radians) from the ``+r`` direction.
    dpsi_ds : ndarray
        Meridian curvature ``k1 = dψ/ds`` (1/length).
    ds_weights : ndarray
        Quadrature weights for ``∫ · ds`` at the nodes (length); for a non-arclength
        parameter ``θ`` pass ``w_θ · ds/dθ``.

    Returns
    -------
    float
        The energy (dimensionless, units of the bending modulus).
    """
    sin = np.sin(psi)
    bracket = r * dpsi_ds**2 + 2.0 * dpsi_ds * sin + _safe_ratio(sin**2, r)
    return 0.25 * np.pi * float(ds_weights @ bracket)


def _measures(disc, a, grad=True):
    """Energy, reduced volume, closure ``r(1)`` at ``L = 1``, with gradients in ``a``."""
    psi, dpsi = disc.angle(a)
    sin, cos = np.sin(psi), np.cos(psi)
    w, q = disc.weights, disc.integ
    r = q @ cos
    k2 = _safe_ratio(sin, r)
    c = 0.25 * np.pi
    energy = c * w @ (r * dpsi**2 + 2.0 * dpsi * sin + sin * k2)
    area = 2.0 * np.pi * w @ r
    volume = np.pi * w @ (r**2 * sin)
    scale = (4.0 * np.pi / 3.0) * (area / (4.0 * np.pi)) ** 1.5
    v = volume / scale
    closure = r[-1]
    if not grad:
        return energy, v, closure, r, psi, dpsi
    # Chain rule through r = Q cos ψ:  ∂r_i/∂ψ_j = −Q_ij sin ψ_j.
    f_dpsi = 2.0 * r * dpsi + 2.0 * sin
    f_psi = 2.0 * dpsi * cos + 2.0 * k2 * cos
    f_r = dpsi**2 - k2**2
    g_psi = c * (w * f_psi - sin * (q.T @ (w * f_r)))
    g_energy = disc.basis.T @ g_psi + disc.dbasis.T @ (c * w * f_dpsi)
    g_area = 2.0 * np.pi * (-sin * (q.T @ w))
    g_volume = np.pi * (w * r**2 * cos - sin * (q.T @ (2.0 * w * r * sin)))
    g_v_psi = v * (g_volume / volume - 1.5 * g_area / area)
    g_v = disc.basis.T @ g_v_psi
    g_closure = disc.basis.T @ (-w * sin)
    return energy, v, closure, g_energy, g_v, g_closure


# ---------------------------------------------------------------------------------------
# Starting guesses
# ---------------------------------------------------------------------------------------


def spheroid_reduced_volume(aspect):
    """Reduced volume of a spheroid of polar/equatorial semi-axis ratio ``aspect = c/a``.

    ``A = 2πa²(1 + c/(a e) arcsin e)``, ``e = √(1 − a²/c²)`` (prolate, ``c > a``) and
    ``A = 2πa²(1 + (1 − e²)/e artanh e)``, ``e = √(1 − c²/a²)`` (oblate, ``c < a``);
    ``V = (4π/3) a² c``, ``v = V / ((4π/3)(A/4π)^{3/2})``.

    Parameters
    ----------
    aspect : float
        ``c/a > 0``.

    Returns
    -------
    float
        ``v ∈ (0, 1]``.
    """
    a, c = 1.0, float(aspect)
    if abs(c - 1.0) < 1e-12:
        return 1.0
    if c > a:
        e = math.sqrt(1.0 - (a / c) ** 2)
        area = 2.0 * math.pi * a * a * (1.0 + c / (a * e) * math.asin(e))
    else:
        e = math.sqrt(1.0 - (c / a) ** 2)
        area = 2.0 * math.pi * a * a * (1.0 + (1.0 - e * e) / e * math.atanh(e))
    return a * a * c / (area / (4.0 * math.pi)) ** 1.5


def _fit_series(disc, t, psi):
    """Least-squares sine coefficients of ``ψ(t) − πt`` sampled at ``t``."""
    basis = np.sin(np.pi * np.outer(t, disc.wavenumbers))
    return np.linalg.lstsq(basis, psi - np.pi * t, rcond=None)[0]


def _spheroid_guess(disc, v, branch):
    """Coefficients of the spheroid of reduced volume ``v`` (prolate or oblate)."""
    if branch == "prolate":
        aspect = optimize.brentq(lambda q: spheroid_reduced_volume(q) - v, 1.0, 1e3)
    else:
        aspect = optimize.brentq(lambda q: spheroid_reduced_volume(q) - v, 1e-3, 1.0)
    # Meridian r = sin θ, z = −c cos θ; ψ = atan2(c sin θ, cos θ); s(θ) by quadrature.
    theta = np.linspace(0.0, np.pi, GUESS_SAMPLES)
    speed = np.hypot(np.cos(theta), aspect * np.sin(theta))
    s = integrate.cumulative_trapezoid(speed, theta, initial=0.0)
    psi = np.arctan2(aspect * np.sin(theta), np.cos(theta))
    return _fit_series(disc, s / s[-1], psi)


def _stomatocyte_guess(disc, v, throat=STOMATOCYTE_NECK_THROAT, rho=STOMATOCYTE_NECK_CURVATURE_RADIUS):
    """Coefficients of a sphere inside a sphere joined by a toroidal neck.

    The outer sphere (radius ``R1``) and the inner one (``R2``, traversed clockwise)
    satisfy ``R1² + R2² = R0²`` and ``R1³ − R2³ = v R0³`` (area and volume of the
    zero-neck limit, ``R0 = 1``); a circular neck of radius
    :data:`STOMATOCYTE_NECK_CURVATURE_RADIUS` joins them tangentially with throat
    radius :data:`STOMATOCYTE_NECK_THROAT`.  ``ψ(s)`` is piecewise linear: ``0 → π − α``
    (outer), ``π − α → 2π − β`` (neck), ``2π − β → π`` (inner).
    """
    r2 = optimize.brentq(lambda x: (1.0 - x * x) ** 1.5 - x**3 - v, 0.0, math.sqrt(0.5))
    r1 = math.sqrt(1.0 - r2 * r2)
    # Neck centre at distance (throat + ρ) from the axis, on the circle of radius R1 − ρ
    # about the outer centre and of radius R2 + ρ about the inner one.
    centre = throat + rho
    alpha = math.asin(min(centre / (r1 - rho), 1.0))
    beta = math.asin(min(centre / (r2 + rho), 1.0))
    lengths = np.array([r1 * (np.pi - alpha), rho * (np.pi + alpha - beta), r2 * (np.pi - beta)])
    knots_s = np.concatenate([[0.0], np.cumsum(lengths)])
    knots_psi = np.array([0.0, np.pi - alpha, 2.0 * np.pi - beta, np.pi])
    t = np.linspace(0.0, 1.0, GUESS_SAMPLES)
    return _fit_series(disc, t, np.interp(t, knots_s / knots_s[-1], knots_psi))


# ---------------------------------------------------------------------------------------
# The minimizer
# ---------------------------------------------------------------------------------------


#: Starts of the mode continuation, tried in turn until one reaches ``n``: the mode
#: count of the first solve (then doubled up to ``n``, each solve starting from the
#: coarser minimizer) and, for the stomatocyte, the guess's neck throat (``R0``).  Few
#: modes keep the first problem small and well conditioned, so SLSQP converges from
#: the crude guess; on a scan of v = 0.30, 0.32, …, 0.64 the first start alone fails
#: only at v = 0.64, and the others cover it.
STARTS = {
    "prolate": ((8, None), (4, None), (12, None)),
    "oblate": ((8, None), (4, None), (12, None)),
    "stomatocyte": ((8, STOMATOCYTE_NECK_THROAT), (12, 0.3), (16, STOMATOCYTE_NECK_THROAT), (8, 0.3)),
}


def _mode_scale(disc):
    """Variable scaling ``b_k = √(π/2) k a_k``.

    Near the sphere ``E ≈ 2π + (π/4) Σ k² a_k²`` (the ``r ψ'²`` term, ``∫ r dt = 2/π²``
    at ``L = 1``), so in ``b`` the Hessian is ≈ the identity, matching SLSQP's initial
    quasi-Newton matrix.  Unscaled, the first steps overshoot the high modes into
    shapes with ``r < 0``.
    """
    return np.sqrt(0.5 * np.pi) * disc.wavenumbers


# Trial shapes far from the minimum may have r < 0 (then A < 0, v = NaN): SLSQP then
# backtracks or fails, and a failure is reported by the checks below, not by warnings.
@np.errstate(invalid="ignore", divide="ignore", over="ignore")
def _minimize(disc, v, a0):
    """SLSQP minimum of ``E`` at reduced volume ``v`` from coefficients ``a0``.

    Returns the coefficients and the multipliers ``(μ, ν)`` of ``v`` and of the
    closure ``r(1) = 0`` (``ν = 0`` for a symmetric branch), from the least-squares
    stationarity ``∇E = μ ∇v + ν ∇r(1)``.
    """
    scale = _mode_scale(disc)
    memo: dict[bytes, tuple] = {}

    def measures(b):
        key = b.tobytes()
        if key not in memo:
            memo.clear()
            memo[key] = _measures(disc, b / scale)
        return memo[key]

    constraints = [
        {"type": "eq", "fun": lambda b: measures(b)[1] - v, "jac": lambda b: measures(b)[4] / scale}
    ]
    if not disc.symmetric:
        constraints.append(
            {"type": "eq", "fun": lambda b: measures(b)[2], "jac": lambda b: measures(b)[5] / scale}
        )
    res = optimize.minimize(
        lambda b: measures(b)[0],
        a0 * scale,
        jac=lambda b: measures(b)[3] / scale,
        constraints=constraints,
        method="SLSQP",
        options={"ftol": OPTIMIZER_FTOL, "maxiter": OPTIMIZER_MAXITER},
    )
    a = res.x / scale
    energy, v_got, closure, r, _, _ = _measures(disc, a, grad=False)
    ok = (
        res.success
        and np.isfinite(energy)
        and abs(v_got - v) < CONSTRAINT_TOL
        and abs(closure) < CONSTRAINT_TOL
        and np.all(r[1:-1] > 0.0)
    )
    if not ok:
        raise RuntimeError(
            f"no minimum found (SLSQP: {res.message!r}; v error {v_got - v:.2e}, "
            f"closure {closure:.2e}, min r {np.min(r[1:-1]):.2e})"
        )
    _, _, _, g_e, g_v, g_c = _measures(disc, a)
    cols = [g_v] if disc.symmetric else [g_v, g_c]
    mult = np.linalg.lstsq(np.stack(cols, axis=1), g_e, rcond=None)[0]
    return a, float(mult[0]), float(mult[1]) if len(mult) > 1 else 0.0


#: Smallest up-down asymmetry (:func:`_asymmetry`) accepted as a stomatocyte.  The
#: stomatocytes found have ≈ 0.5–0.9; an oblate or prolate shape has round-off.
STOMATOCYTE_MIN_ASYMMETRY = 0.1


def _asymmetry(disc, a):
    """Share ``‖a_odd‖ / ‖a‖`` of the odd wavenumbers, zero for an up-down symmetric shape."""
    odd = disc.wavenumbers % 2 == 1
    return float(np.linalg.norm(a[odd]) / max(np.linalg.norm(a), np.finfo(float).tiny))


def _check_branch(branch):
    if branch not in BRANCHES:
        raise ValueError(f"branch must be one of {BRANCHES}, not {branch!r}")


def _default_modes(branch, n):
    return DEFAULT_MODES[branch] if n is None else int(n)


def _solve_coefficients(v, branch, n, initial=None):
    """Coefficients and multipliers by mode continuation (or from ``initial``)."""
    symmetric = branch != "stomatocyte"
    if initial is not None:
        disc = _discretization(symmetric, n)
        a0 = np.zeros(n)
        m = min(n, len(initial))
        a0[:m] = initial[:m]
        a, mu, nu = _minimize(disc, v, a0)
        if not symmetric and _asymmetry(disc, a) < STOMATOCYTE_MIN_ASYMMETRY:
            raise RuntimeError("the continuation converged to an up-down symmetric shape")
        return a, mu, nu
    failure = None
    for start, throat in STARTS[branch]:
        ladder = [min(start, n)]
        while ladder[-1] < n:
            ladder.append(min(2 * ladder[-1], n))
        a = None
        try:
            for m in ladder:
                disc = _discretization(symmetric, m)
                if a is None:
                    a0 = (
                        _spheroid_guess(disc, v, branch) if symmetric else _stomatocyte_guess(disc, v, throat)
                    )
                else:
                    a0 = np.concatenate([a, np.zeros(m - len(a))])
                a, mu, nu = _minimize(disc, v, a0)
                if not symmetric and _asymmetry(disc, a) < STOMATOCYTE_MIN_ASYMMETRY:
                    # The full ansatz also holds the oblate/prolate minima; a start that
                    # slid into one of them has not found the stomatocyte.
                    raise RuntimeError(f"converged to an up-down symmetric shape at {m} modes")
        except RuntimeError as err:
            failure = err
            continue
        return a, mu, nu
    raise RuntimeError(f"{branch} at v = {v}: every start failed; last: {failure}")


# ---------------------------------------------------------------------------------------
# The result
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class AxisymmetricShape:
    """A minimizer of ``E = ∫ ½ H² dA`` on one branch, scaled to area ``A``.

    The meridian runs from the bottom pole (``ψ = 0``) to the other pole (``ψ = π``;
    for the stomatocyte the pole of the invagination), with the interior on its left;
    the enclosed volume's centroid is at ``z = 0``.  All lengths are in the units of
    ``A``.

    Attributes
    ----------
    branch : str
        One of :data:`BRANCHES`.
    v : float
        Reduced volume ``V / ((4π/3) R0³)``.
    area, volume : float
        ``A`` and ``V`` (length², length³).
    energy : float
        ``E = ∫ ½ H² dA`` (units of the bending modulus; ``2π`` for a sphere).
    energy_normalized : float
        ``E/2π`` (= SBL's ``F/8πκ``).
    pressure, tension : float
        Lagrange multipliers ``p`` (length⁻³) and ``σ`` (length⁻²) of
        ``δE = p δV − σ δA`` (module notes); ``p`` is inside minus outside.
    length : float
        Meridian arclength ``L``.
    s, r, z, psi : ndarray
        The meridian at the Chebyshev–Lobatto nodes: arclength, distance from the
        axis, height, tangent angle (radians).
    coefficients : ndarray
        Sine coefficients ``a_k`` of ``ψ(t) − πt``.
    wavenumbers : ndarray
        Their ``k``.
    """

    branch: str
    v: float
    area: float
    volume: float
    energy: float
    energy_normalized: float
    pressure: float
    tension: float
    length: float
    s: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)
    z: np.ndarray = field(repr=False)
    psi: np.ndarray = field(repr=False)
    coefficients: np.ndarray = field(repr=False)
    wavenumbers: np.ndarray = field(repr=False)

    @property
    def radius(self):
        """``R0 = √(A/4π)``."""
        return math.sqrt(self.area / (4.0 * math.pi))

    @property
    def n_modes(self):
        """Number of sine modes of the solution."""
        return len(self.coefficients)

    def angle(self, s):
        """Tangent angle ``ψ(s)`` (radians) at arclengths ``s ∈ [0, L]``."""
        t = np.asarray(s, float) / self.length
        return np.pi * t + np.sin(np.pi * np.multiply.outer(t, self.wavenumbers)) @ self.coefficients

    def curvature(self, s):
        """Meridian curvature ``k1 = dψ/ds`` (1/length) at arclengths ``s``."""
        t = np.asarray(s, float) / self.length
        k = self.wavenumbers
        dpsi_dt = np.pi + np.cos(np.pi * np.multiply.outer(t, k)) @ (np.pi * k * self.coefficients)
        return dpsi_dt / self.length

    def meridian(self, s):
        """``(r(s), z(s))`` at arbitrary arclengths, by Chebyshev interpolation.

        ``r`` and ``z`` are polynomials of the node count's degree in ``t = s/L``
        (they are the spectral integrals), so the interpolation is exact to the
        discretization's accuracy.
        """
        u = 2.0 * np.asarray(s, float) / self.length - 1.0
        return cheb.chebval(u, self._cheb_r), cheb.chebval(u, self._cheb_z)

    def resample(self, n_points):
        """Sample the meridian at ``n_points`` equally spaced arclengths: ``(s, r, z)``."""
        s = np.linspace(0.0, self.length, int(n_points))
        r, z = self.meridian(s)
        r[0], r[-1] = 0.0, 0.0  # the poles, exactly on the axis
        return s, r, z

    def __post_init__(self):
        # Chebyshev coefficients of r and z (in u = 2t − 1), for meridian().
        u = 2.0 * self.s / self.length - 1.0
        vander = cheb.chebvander(u, len(u) - 1)
        coef = np.linalg.solve(vander, np.stack([self.r, self.z], axis=1))
        object.__setattr__(self, "_cheb_r", coef[:, 0])
        object.__setattr__(self, "_cheb_z", coef[:, 1])
        object.__setattr__(self, "_polyline", None)

    def _distance_polyline(self):
        """Fine polyline of the meridian, exact outward vertex normals, coarse KD-tree."""
        if self._polyline is None:
            f = DISTANCE_COARSENING
            n = max(int(math.ceil(DISTANCE_POINTS_PER_R0 * self.length / (self.radius * f))), 4) * f + 1
            s, r, z = self.resample(n)
            psi = self.angle(s)
            pts = np.stack([r, z], axis=1)
            normals = np.stack([np.sin(psi), -np.cos(psi)], axis=1)  # right of the tangent
            object.__setattr__(self, "_polyline", (pts, normals, spatial.cKDTree(pts[::f])))
        return self._polyline

    def signed_distance(self, x, y, z, center=(0.0, 0.0, 0.0), axis=2):
        """Signed distance to the surface, positive inside (length units of ``A``).

        A point's distance to the surface of revolution is the distance, in its own
        meridian half-plane ``(ρ, ζ)`` (``ρ ≥ 0`` from the axis, ``ζ`` along it), to the
        meridian curve.  That curve is replaced by a polyline of
        :data:`DISTANCE_POINTS_PER_R0` vertices per ``R0`` of arclength (chord error
        ``h² κ / 8``, ≈ 1e-8 R0 where ``κ ≈ 1/R0``).  The closest point is searched on
        the fine segments around the nearest vertex of a coarser polyline
        (:data:`DISTANCE_COARSENING`); where two distant parts of the curve are nearly
        equidistant (the medial axis, where the distance has a kink) this can pick the
        farther one by at most about the coarse chord error.  The sign is that of
        ``−(q − c)·n`` with ``c`` the closest point and ``n`` the outward normal
        interpolated from the exact vertex normals ``(sin ψ, −cos ψ)``: at a closest
        point ``q − c`` is parallel to the normal, so the test is unambiguous (it is the
        point-in-polygon test of the meridian closed by its mirror image).

        Parameters
        ----------
        x, y, z : array_like
            Coordinates, broadcast together (any shape, e.g. a ``64³`` grid).
        center : (3,) sequence of float, optional
            Position of the shape's volume centroid.
        axis : {0, 1, 2}, optional
            Coordinate direction of the symmetry axis; the meridian's ``z`` (from the
            bottom pole to the top) runs along ``+axis``.

        Returns
        -------
        ndarray
            Signed distance, shape of the broadcast inputs.
        """
        comps = np.broadcast_arrays(*(np.asarray(c, float) - float(o) for c, o in zip((x, y, z), center)))
        shape = comps[0].shape
        others = [comps[i] for i in range(3) if i != axis]
        rho, zeta = np.hypot(*others).ravel(), comps[axis].ravel()
        out = np.empty(rho.size)
        for lo in range(0, rho.size, DISTANCE_BATCH):
            sl = slice(lo, lo + DISTANCE_BATCH)
            out[sl] = self._meridian_distance(rho[sl], zeta[sl])
        return out.reshape(shape)

    def _meridian_distance(self, rho, zeta):
        """Signed distance of half-plane points ``(ρ, ζ)`` to the meridian polyline."""
        pts, normals, coarse = self._distance_polyline()
        f = DISTANCE_COARSENING
        n_seg = len(pts) - 1
        _, ic = coarse.query(np.stack([rho, zeta], axis=1))
        # Fine segments (i_c − 1)f … (i_c + 1)f − 1 around the nearest coarse vertex.
        seg = np.clip(f * ic[:, None] + np.arange(-f, f)[None, :], 0, n_seg - 1)
        ar, az = pts[seg, 0], pts[seg, 1]
        br, bz = pts[seg + 1, 0] - ar, pts[seg + 1, 1] - az
        qr, qz = rho[:, None] - ar, zeta[:, None] - az
        tau = np.clip((qr * br + qz * bz) / (br * br + bz * bz), 0.0, 1.0)
        dr, dz = qr - tau * br, qz - tau * bz
        dist2 = dr * dr + dz * dz
        best = np.argmin(dist2, axis=1)
        rows = np.arange(len(rho))
        j, tb = seg[rows, best], tau[rows, best]
        normal = (1.0 - tb)[:, None] * normals[j] + tb[:, None] * normals[j + 1]
        outside = dr[rows, best] * normal[:, 0] + dz[rows, best] * normal[:, 1] > 0.0
        dist = np.sqrt(dist2[rows, best])
        return np.where(outside, -dist, dist)


def _sphere_shape(area, branch):
    """Return the exact sphere of area ``area`` (``v = 1``)."""
    radius = math.sqrt(area / (4.0 * math.pi))
    disc = _discretization(branch != "stomatocyte", 1)
    s = np.pi * radius * disc.t
    return AxisymmetricShape(
        branch=branch,
        v=1.0,
        area=area,
        volume=4.0 * math.pi * radius**3 / 3.0,
        energy=2.0 * math.pi,
        energy_normalized=1.0,
        # A sphere is stationary for every (p, σ) with p = 2σ/R: not determined.
        pressure=math.nan,
        tension=math.nan,
        length=math.pi * radius,
        s=s,
        r=radius * np.sin(s / radius),
        z=-radius * np.cos(s / radius),
        psi=s / radius,
        coefficients=np.zeros(1),
        wavenumbers=disc.wavenumbers,
    )


def solve_shape(v, branch, area=4.0 * math.pi, n=None, initial=None):
    """Minimize ``E = ∫ ½ H² dA`` at reduced volume ``v`` on ``branch``, scaled to ``area``.

    Parameters
    ----------
    v : float
        Reduced volume, ``0 < v ≤ 1``.
    branch : {'prolate', 'oblate', 'stomatocyte'}
        Which minimum: selected by the symmetry of the ansatz and the starting guess
        (a spheroid of the same ``v``, or a sphere inside a sphere).
    area : float, optional
        Membrane area ``A`` (length²); the default gives ``R0 = 1``.
    n : int, optional
        Number of sine modes (:data:`DEFAULT_MODES` by default).
    initial : AxisymmetricShape or ndarray, optional
        Start from these coefficients (continuation in ``v``) instead of the guess.

    Returns
    -------
    AxisymmetricShape

    Raises
    ------
    RuntimeError
        If the optimizer does not reach a valid minimum (e.g. the stomatocyte for
        ``v ≳ 0.65``, where the branch is not found from the guess).
    """
    _check_branch(branch)
    if not 0.0 < v <= 1.0:
        raise ValueError(f"reduced volume must lie in (0, 1], not {v}")
    if v >= 1.0 - SPHERE_V_TOL:
        return _sphere_shape(area, branch)
    n = _default_modes(branch, n)
    if isinstance(initial, AxisymmetricShape):
        initial = initial.coefficients
    a, mu, _ = _solve_coefficients(float(v), branch, n, initial)
    disc = _discretization(branch != "stomatocyte", n)
    energy, v_got, _, r1, psi, _ = _measures(disc, a, grad=False)
    z1 = disc.integ @ np.sin(psi)
    area1 = 2.0 * np.pi * disc.weights @ r1
    volume1 = np.pi * disc.weights @ (r1**2 * np.sin(psi))
    centroid1 = np.pi * disc.weights @ (r1**2 * z1 * np.sin(psi)) / volume1
    lam = math.sqrt(area / area1)  # length scale from the L = 1 solution
    volume = volume1 * lam**3
    return AxisymmetricShape(
        branch=branch,
        v=float(v_got),
        area=float(area),
        volume=float(volume),
        energy=float(energy),
        energy_normalized=float(energy / (2.0 * np.pi)),
        pressure=mu * v_got / volume,
        tension=1.5 * mu * v_got / area,
        length=lam,
        s=lam * disc.t,
        r=lam * r1,
        z=lam * (z1 - centroid1),
        psi=psi,
        coefficients=a,
        wavenumbers=disc.wavenumbers,
    )


def branch_energy(v, branch, n=None):
    """``E/2π`` of the minimum on ``branch`` at reduced volume ``v`` (= SBL's ``F/8πκ``)."""
    return solve_shape(v, branch, n=n).energy_normalized


def tabulate_branch(vs, branch, n=None, area=4.0 * math.pi):
    """Solve ``branch`` at each reduced volume of ``vs``, continuing from the previous one.

    Each solve starts from the previous minimizer (a small change of ``v`` moves it
    little); if that fails it starts afresh from the guess.

    Returns
    -------
    list of AxisymmetricShape
        In the order of ``vs``.
    """
    out: list[AxisymmetricShape] = []
    for v in vs:
        prev = out[-1] if out and out[-1].n_modes == _default_modes(branch, n) else None
        try:
            shape = solve_shape(v, branch, area=area, n=n, initial=prev)
        except RuntimeError:
            if prev is None:
                raise
            shape = solve_shape(v, branch, area=area, n=n)
        out.append(shape)
    return out


def branch_crossing(branch_a, branch_b, bracket, n=None, xtol=1e-5):
    """Reduced volume where two branches have equal energy, by Brent's method.

    Parameters
    ----------
    branch_a, branch_b : str
        Branches of :data:`BRANCHES`.
    bracket : (float, float)
        Reduced volumes with energy differences of opposite sign.
    n : int or dict, optional
        Number of modes for both, or ``{branch: n}`` (defaults where ``None`` or
        missing).
    xtol : float, optional
        Absolute tolerance on ``v``.

    Returns
    -------
    float
    """
    # Each branch continues from its previous solve (Brent's iterates move little).
    last: dict[str, AxisymmetricShape] = {}

    modes = n if isinstance(n, dict) else {branch_a: n, branch_b: n}

    def energy(v, branch):
        try:
            shape = solve_shape(v, branch, n=modes.get(branch), initial=last.get(branch))
        except RuntimeError:
            shape = solve_shape(v, branch, n=modes.get(branch))
        last[branch] = shape
        return shape.energy

    def gap(v):
        return (energy(v, branch_a) - energy(v, branch_b)) / (2.0 * math.pi)

    return float(optimize.brentq(gap, *bracket, xtol=xtol))
