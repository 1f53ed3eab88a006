"""Compiled passes of the level-set step (numba): the pointwise algebra between its FFTs.

Outside its FFTs a level-set step is a handful of pointwise passes over fields that
each FFT produces or consumes.  Written with numpy, the geometry and the force of
:mod:`levelset.energy` take about 150 array operations (each a pass over memory and a
temporary); at 64³ they cost 2–3 times the step's FFTs.  Here every stage is one
threaded pass (``numba.prange`` over the first axis) with no temporaries, as the
fluid's kernels do (:mod:`eulerian_vesicle.model.fluid_kernels`, whose thread setting and
passive OpenMP waiting this module shares by importing it):

* :func:`spectral_derivatives`: from ``ρ̂`` the 13 inputs of the level's backward
  FFTs — the filtered ``Sρ̂``, ``i k_a Sρ̂`` (3), ``−k_a k_b Sρ̂`` (6) and the unfiltered
  ``i k_a ρ̂`` (3) — with the inverse FFT's ``1/N`` folded in;
* :func:`functionals`: the window's area ``A = Σ w(ρ)|∇ρ|_δ h³``, the enclosed volume
  ``V = Σ W(ρ) h³`` and the profile's distortion in the window (``max |s − 1|`` with
  ``s = |∇ρ| / g'(g⁻¹(ρ))`` the level spacing against the erf profile's);
* :func:`force_fields`: the pointwise factors of the exact discrete variation
  ``μ = s − D V − Σ_ab G_a G_b T_ab`` (:mod:`levelset.energy`), penalties folded in,
  and the energy ``F = Σ w a H² h³``;
* :func:`assemble_potential`: ``μ̂ = σ(ŝ − i k·V̂ + Σ_ab k_a k_b T̂_ab)`` in one pass,
  written twice (the coefficients the state keeps, and the destroyable, ``1/N``-scaled
  input of the backward FFT).

The physics is that of :mod:`levelset.energy` and :mod:`levelset.geometry`, term by
term; ``tests/test_levelset_cost.py`` checks the compiled step against those
reference functions to round-off.  Wavenumbers and filter factors are passed per axis
(1D arrays), so they cost no memory traffic.  Compiled code is cached on disk.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from eulerian_vesicle.model import fluid_kernels  # noqa: F401  (sets OMP_WAIT_POLICY before numba's runtime starts)

__all__ = [
    "spectral_derivatives",
    "functionals",
    "force_fields",
    "assemble_potential",
    "dot3",
    "scale_vector",
    "profile_slope_table",
    "binomials",
]

_JIT = {"parallel": True, "cache": True, "nogil": True}


def binomials(p: int) -> np.ndarray:
    """``C(2p, p − j)`` for ``j = 0..p`` (the window Heaviside's Fourier coefficients)."""
    return np.array([math.comb(2 * p, p - j) for j in range(p + 1)], dtype=float)


@nb.njit(**_JIT)
def spectral_derivatives(rho_hat, kx, ky, kz, sx, sy, sz, scale, filtered, out_s, out_u):  # pragma: no cover
    """Fill ``out_s`` (10 comps) and ``out_u`` (3) from ``ρ̂``, times ``scale``.

    ``out_s = (Sρ̂, i k_a Sρ̂, −k_a k_b Sρ̂ for ab = 00, 01, 02, 11, 12, 22)`` with the
    filter ``S = sx[i] sy[j] sz[q]`` (ignored unless ``filtered``); ``out_u = i k_a ρ̂``
    (unfiltered; written only when ``filtered``, else ``out_s[1:4]`` are the same).
    """
    nx, ny, nz = rho_hat.shape
    for i in nb.prange(nx):
        a = kx[i]
        for j in range(ny):
            b = ky[j]
            for q in range(nz):
                c = kz[q]
                r = rho_hat[i, j, q] * scale
                if filtered:
                    rs = r * (sx[i] * sy[j] * sz[q])
                    out_u[0, i, j, q] = 1j * a * r
                    out_u[1, i, j, q] = 1j * b * r
                    out_u[2, i, j, q] = 1j * c * r
                else:
                    rs = r
                out_s[0, i, j, q] = rs
                out_s[1, i, j, q] = 1j * a * rs
                out_s[2, i, j, q] = 1j * b * rs
                out_s[3, i, j, q] = 1j * c * rs
                out_s[4, i, j, q] = -(a * a) * rs
                out_s[5, i, j, q] = -(a * b) * rs
                out_s[6, i, j, q] = -(a * c) * rs
                out_s[7, i, j, q] = -(b * b) * rs
                out_s[8, i, j, q] = -(b * c) * rs
                out_s[9, i, j, q] = -(c * c) * rs


@nb.njit(inline="always")
def _window(s, half, power, norm):  # pragma: no cover - compiled
    """``(w, w')`` of the ``cos^{2p}`` window of half-width ``half`` (0 outside)."""
    if abs(s) >= half:
        return 0.0, 0.0
    theta = 0.5 * math.pi * s / half
    cs = math.cos(theta)
    odd = cs
    sq = cs * cs
    for _ in range(power - 1):
        odd *= sq
    c = norm / half
    return c * odd * cs, -c * (math.pi * power / half) * odd * math.sin(theta)


@nb.njit(inline="always")
def _heaviside(s, half, power, norm, binom):  # pragma: no cover - compiled
    """``W(s) = ∫_{−∞}^s w`` (:func:`levelset.backend.window_heaviside`)."""
    if s <= -half:
        return 0.0
    if s >= half:
        return 1.0
    theta = 0.5 * math.pi * s / half
    total = binom[0] * (theta + 0.5 * math.pi)
    for j in range(1, power + 1):
        total += binom[j] * math.sin(2 * j * theta) / j
    return (2.0 * norm / math.pi) * 4.0 ** (-power) * total


@nb.njit(inline="always")
def _table(x, lo, inv_step, values):  # pragma: no cover - compiled
    """Linear interpolation of a uniform table (``values[k]`` at ``lo + k/inv_step``)."""
    t = (x - lo) * inv_step
    k = int(t)
    if k < 0:
        k = 0
    if k > values.size - 2:
        k = values.size - 2
    f = t - k
    return values[k] + f * (values[k + 1] - values[k])


def profile_slope_table(lam: float, band: float, size: int = 4097) -> tuple[float, float, np.ndarray]:
    """``(lo, 1/step, P)`` with ``P(ρ) = g'(g⁻¹(ρ))`` tabulated on ``[−band, band]``.

    ``P`` is the level spacing ``|∇ρ|`` of the exact profile ``ρ = g(d)`` as a function of
    the value ``ρ`` (``g`` the erf profile of width ``lam``); ``band < g(∞)``.  Linear
    interpolation on 4097 points is exact to ``(Δρ)² max|P''|/8 < 1e-7`` for
    ``band ≤ g(λ)``.
    """
    from scipy.special import erfinv

    rho = np.linspace(-band, band, size)
    d = lam * erfinv(rho / (0.5 * math.sqrt(math.pi) * lam))
    return -band, (size - 1) / (2.0 * band), np.exp(-((d / lam) ** 2))


@nb.njit(parallel=True, cache=True, nogil=True, fastmath={"reassoc", "contract"})
def functionals(rho, g, delta, half, power, norm, binom, band, lo, inv_step, slope):  # pragma: no cover
    """``(Σ w a, Σ W, max |s − 1|, max s)`` over the nodes (times ``h³`` for integrals).

    ``a = |∇ρ|_δ``; ``s = |∇ρ|/P(ρ)`` is the level spacing of ``ρ`` against the erf
    profile's (``P(ρ) = g'(g⁻¹(ρ))``, tabulated: :func:`profile_slope_table`; ``s = 1``
    for ``ρ = g(d)`` of a distance ``d``), evaluated where ``|ρ| < band`` (``≤ g(λ)``,
    where ``P ≥ 1/e``) inside the window ``|ρ| < half``.
    """
    nx, ny, nz = rho.shape
    area = 0.0
    vol = 0.0
    dist = np.zeros(nx)
    smax = np.zeros(nx)
    d2 = delta * delta
    for i in nb.prange(nx):
        dmax = 0.0
        sm = 0.0
        for j in range(ny):
            for q in range(nz):
                r = rho[i, j, q]
                if r >= half:
                    vol += 1.0
                elif r > -half:
                    vol += _heaviside(r, half, power, norm, binom)
                    gx, gy, gz = g[0, i, j, q], g[1, i, j, q], g[2, i, j, q]
                    gg = gx * gx + gy * gy + gz * gz
                    w, _ = _window(r, half, power, norm)
                    area += w * math.sqrt(gg + d2)
                    if abs(r) < band:
                        s = math.sqrt(gg) / _table(r, lo, inv_step, slope)
                        if abs(s - 1.0) > dmax:
                            dmax = abs(s - 1.0)
                        if s > sm:
                            sm = s
        dist[i] = dmax
        smax[i] = sm
    return area, vol, dist.max(), smax.max()


@nb.njit(parallel=True, cache=True, nogil=True, fastmath={"reassoc", "contract"})
def force_fields(
    rho, g, hs, delta, half, power, norm, localized, ca, cv, out_v, out_t, out_s
):  # pragma: no cover
    """Fill the pointwise factors of ``μ = s − D V − Σ_ab G_a G_b T_ab``; return ``Σ w a H²``.

    With ``a = |∇ρ|_δ``, ``m = ∇ρ/a``, ``P = I − m⊗m``, ``H = −tr(P∇²ρ)/(2a)`` and the
    bending weight ``w_b`` (the window if ``localized``, else 1)::

        V = w_b H (−H m + (2/a) P ∇²ρ m) + c_A w m,    T = w_b H P,
        s = w_b' a H² + c_A w' a + c_V w,

    where ``w`` is the window (the area and volume functionals') and ``c_A, c_V`` the
    penalty coefficients ``M (X − X0)`` (0 without penalties).  ``hs`` holds the Hessian
    as ``(00, 01, 02, 11, 12, 22)``; ``out_t`` likewise.  Returns ``Σ w_b a H²``.
    """
    nx, ny, nz = rho.shape
    energy = 0.0
    d2 = delta * delta
    penal = ca != 0.0 or cv != 0.0
    for i in nb.prange(nx):
        for j in range(ny):
            for q in range(nz):
                r = rho[i, j, q]
                inside = abs(r) < half
                if localized and not inside:
                    for c in range(3):
                        out_v[c, i, j, q] = 0.0
                    for c in range(6):
                        out_t[c, i, j, q] = 0.0
                    out_s[i, j, q] = 0.0
                    continue
                gx, gy, gz = g[0, i, j, q], g[1, i, j, q], g[2, i, j, q]
                a = math.sqrt(gx * gx + gy * gy + gz * gz + d2)
                ia = 1.0 / a
                mx, my, mz = gx * ia, gy * ia, gz * ia
                h00, h01, h02 = hs[0, i, j, q], hs[1, i, j, q], hs[2, i, j, q]
                h11, h12, h22 = hs[3, i, j, q], hs[4, i, j, q], hs[5, i, j, q]
                hmx = h00 * mx + h01 * my + h02 * mz
                hmy = h01 * mx + h11 * my + h12 * mz
                hmz = h02 * mx + h12 * my + h22 * mz
                mhm = mx * hmx + my * hmy + mz * hmz
                H = -0.5 * (h00 + h11 + h22 - mhm) * ia
                w, dw = 0.0, 0.0
                if inside:
                    w, dw = _window(r, half, power, norm)
                if localized:
                    wb, dwb = w, dw
                else:
                    wb, dwb = 1.0, 0.0
                wH = wb * H
                energy += wb * a * H * H
                two_ia = 2.0 * ia
                vx = wH * (-H * mx + two_ia * (hmx - mx * mhm))
                vy = wH * (-H * my + two_ia * (hmy - my * mhm))
                vz = wH * (-H * mz + two_ia * (hmz - mz * mhm))
                s = dwb * a * H * H
                if penal:
                    vx += ca * w * mx
                    vy += ca * w * my
                    vz += ca * w * mz
                    s += ca * dw * a + cv * w
                out_v[0, i, j, q] = vx
                out_v[1, i, j, q] = vy
                out_v[2, i, j, q] = vz
                out_t[0, i, j, q] = wH * (1.0 - mx * mx)
                out_t[1, i, j, q] = -wH * mx * my
                out_t[2, i, j, q] = -wH * mx * mz
                out_t[3, i, j, q] = wH * (1.0 - my * my)
                out_t[4, i, j, q] = -wH * my * mz
                out_t[5, i, j, q] = wH * (1.0 - mz * mz)
                out_s[i, j, q] = s
    return energy


@nb.njit(**_JIT)
def assemble_potential(
    v_hat, t_hat, s_hat, with_s, kx, ky, kz, sx, sy, sz, filtered, scale, out, out_scaled
):  # pragma: no cover
    """``μ̂ = σ(ŝ − i k·V̂ + Σ_ab k_a k_b T̂_ab)`` into ``out`` and ``scale·μ̂`` into ``out_scaled``.

    (``G_a ↔ i k_a``: ``−D V ↔ −i k·V̂``, ``−G_a G_b ↔ +k_a k_b``; off-diagonal ``T``
    twice.)  ``ŝ`` is skipped unless ``with_s``; ``σ`` unless ``filtered``.
    """
    nx, ny, nz = v_hat.shape[1], v_hat.shape[2], v_hat.shape[3]
    for i in nb.prange(nx):
        a = kx[i]
        for j in range(ny):
            b = ky[j]
            for q in range(nz):
                c = kz[q]
                m = -1j * (a * v_hat[0, i, j, q] + b * v_hat[1, i, j, q] + c * v_hat[2, i, j, q])
                m += a * a * t_hat[0, i, j, q] + b * b * t_hat[3, i, j, q] + c * c * t_hat[5, i, j, q]
                m += 2.0 * (a * b * t_hat[1, i, j, q] + a * c * t_hat[2, i, j, q] + b * c * t_hat[4, i, j, q])
                if with_s:
                    m += s_hat[i, j, q]
                if filtered:
                    m *= sx[i] * sy[j] * sz[q]
                out[i, j, q] = m
                out_scaled[i, j, q] = m * scale


@nb.njit(**_JIT)
def dot3(u, g, out):  # pragma: no cover - compiled
    """``out = u·g`` for two vector fields ``(3, *shape)``."""
    nx, ny, nz = out.shape
    for i in nb.prange(nx):
        for j in range(ny):
            for q in range(nz):
                out[i, j, q] = (
                    u[0, i, j, q] * g[0, i, j, q]
                    + u[1, i, j, q] * g[1, i, j, q]
                    + u[2, i, j, q] * g[2, i, j, q]
                )


@nb.njit(**_JIT)
def scale_vector(mu, g, out):  # pragma: no cover - compiled
    """``out = μ g`` for a scalar ``μ`` and a vector field ``g`` ``(3, *shape)``."""
    nx, ny, nz = mu.shape
    for i in nb.prange(nx):
        for j in range(ny):
            for q in range(nz):
                m = mu[i, j, q]
                out[0, i, j, q] = m * g[0, i, j, q]
                out[1, i, j, q] = m * g[1, i, j, q]
                out[2, i, j, q] = m * g[2, i, j, q]
