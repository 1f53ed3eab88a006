"""Exponential time differencing for ``y' = c y + N(y, t)`` with a diagonal symbol ``c``.

The stiff linear part (viscosity ``c = −ν|k|²``; the phase field's fourth-order
relaxation) is diagonal in Fourier space and integrated *exactly*; the explicit part
``N`` (advection, interface forces, the remainder of the chemical potential) is
approximated by a polynomial in time.  Exact integration of ``c`` means a decaying
Fourier mode with ``N = 0`` (a Taylor–Green vortex) decays as ``exp(c t)`` to
round-off, and fixed points of ``c y + N(y) = 0`` are fixed points of the scheme
(unlike integrating-factor schemes).

Schemes (a registry by literature name, as Dedalus does):

``etd1``
    Exponential Euler, ``y⁺ = e^{ch} y + h φ₁(ch) N⁰``.  First order; starts ``etd2``.
``etd2``
    The two-step ETD Adams–Bashforth scheme of Cox & Matthews (J. Comput. Phys. 176,
    430, 2002, eq. (7)), here for a variable step ``h`` after a step ``h_p``:
    ``y⁺ = e^{ch} y + h φ₁ N⁰ + (h²/h_p) φ₂ (N⁰ − N⁻¹)``, from interpolating ``N``
    linearly through the two last time levels; second order, one evaluation of ``N``
    per step.

with ``φ₁(z) = (e^z − 1)/z`` and ``φ₂(z) = (e^z − 1 − z)/z²`` (``φ₁(0) = 1``,
``φ₂(0) = 1/2``: the scheme reduces to Adams–Bashforth 2 for ``c = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["phi_functions", "ETDCoefficients", "ExponentialIntegrator", "SCHEMES"]

#: Below this ``|z|`` the φ-functions use their Taylor series: the closed forms lose
#: about ``2·eps/|z|`` relative accuracy to cancellation (2e-14 at the threshold), the
#: 8-term series is exact to round-off there.
PHI_SERIES_THRESHOLD = 1e-2

#: Scheme name → (order, steps of history it uses).
SCHEMES = {"etd1": (1, 0), "etd2": (2, 1)}


def phi_functions(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(e^z, φ₁(z), φ₂(z))`` elementwise for real ``z``, accurate to round-off.

    Parameters
    ----------
    z : array of float
        ``c h``: the symbol times the step (``≤ 0`` for dissipative symbols).
    """
    z = np.asarray(z, dtype=float)
    ez = np.exp(z)
    small = np.abs(z) < PHI_SERIES_THRESHOLD
    zs = np.where(small, 1.0, z)
    em1 = np.expm1(zs)
    phi1 = em1 / zs
    phi2 = (em1 - zs) / zs**2
    if np.any(small):
        zz = z[small]
        # φ_j(z) = Σ_m z^m / (m + j)!
        s1 = np.zeros_like(zz)
        s2 = np.zeros_like(zz)
        term1 = np.ones_like(zz)  # z^m / (m+1)!
        term2 = np.full_like(zz, 0.5)  # z^m / (m+2)!
        for m in range(8):
            s1 += term1
            s2 += term2
            term1 = term1 * zz / (m + 2)
            term2 = term2 * zz / (m + 3)
        phi1 = np.where(small, 0.0, phi1)
        phi2 = np.where(small, 0.0, phi2)
        phi1[small] = s1
        phi2[small] = s2
    return ez, phi1, phi2


@dataclass(frozen=True)
class ETDCoefficients:
    """Precomputed multipliers of one step: ``y⁺ = E y + A N⁰ − B N⁻¹``.

    ``B`` is ``None`` for the first-order (starting) step.  A mask (the 2/3 rule) may
    be folded into ``A`` and ``B`` so that the explicit terms are dealiased for free.
    """

    dt: float
    dt_prev: float | None
    E: np.ndarray
    A: np.ndarray
    B: np.ndarray | None


class ExponentialIntegrator:
    """ETD stepping of ``y' = c y + N`` for a fixed real symbol ``c`` (spectral shape).

    Parameters
    ----------
    symbol : array of float
        The diagonal linear operator ``c(k)`` (broadcasts against ``y``).
    scheme : str
        ``'etd2'`` (default, second order) or ``'etd1'``.
    explicit_mask : array of bool, optional
        Folded into the explicit-term multipliers (dealiasing).

    Notes
    -----
    Coefficients depend on ``(h, h_p)`` only; the last set is cached, so a run at a
    fixed step computes them once.  A variable step (CFL control) recomputes them,
    costing a few array passes, which is cheap next to the FFTs of a step.
    """

    def __init__(self, symbol: np.ndarray, scheme: str = "etd2", explicit_mask: np.ndarray | None = None):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme {scheme!r} is not one of {', '.join(SCHEMES)}")
        self.symbol = np.asarray(symbol, dtype=float)
        self.scheme = scheme
        self.order = SCHEMES[scheme][0]
        self._mask = None if explicit_mask is None else np.asarray(explicit_mask, dtype=float)
        self._cache: ETDCoefficients | None = None

    def coefficients(self, dt: float, dt_prev: float | None) -> ETDCoefficients:
        """Multipliers for a step ``dt`` following a step ``dt_prev`` (``None``: first step)."""
        if self.scheme == "etd1":
            dt_prev = None
        cached = self._cache
        if cached is not None and cached.dt == dt and cached.dt_prev == dt_prev:
            return cached
        E, phi1, phi2 = phi_functions(self.symbol * dt)
        if dt_prev is None:
            A, B = dt * phi1, None
        else:
            B = (dt * dt / dt_prev) * phi2
            A = dt * phi1 + B
        if self._mask is not None:
            A = A * self._mask
            B = None if B is None else B * self._mask
        self._cache = ETDCoefficients(dt, dt_prev, E, A, B)
        return self._cache

    def step(
        self,
        y_hat: np.ndarray,
        explicit_hat: np.ndarray,
        explicit_prev_hat: np.ndarray | None,
        dt: float,
        dt_prev: float | None,
    ) -> np.ndarray:
        """One step; returns the new ``y_hat`` (inputs are not modified).

        ``explicit_prev_hat``/``dt_prev`` are the previous step's explicit term and
        step; ``None`` starts the multistep scheme with exponential Euler.
        """
        if explicit_prev_hat is None:
            dt_prev = None
        c = self.coefficients(dt, dt_prev)
        out = c.E * y_hat
        tmp = c.A * explicit_hat
        out += tmp
        if c.B is not None:
            np.multiply(c.B, explicit_prev_hat, out=tmp)
            out -= tmp
        return out
