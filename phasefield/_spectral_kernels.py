"""Compiled passes of the phase-field step over the spectrum and the nodes (numba).

Each replaces numpy expressions that made temporaries of the grid's size (a product, a
stack, a mask) by one threaded pass that writes its result once:

* :func:`gradient_hat`: ``i k_a φ̂`` for the three axes into one ``(3, …)`` array
  (``k`` with the Nyquist mode zeroed, :attr:`Grid.k`), ready for one batched backward FFT;
  it and :func:`laplacian_hat` apply the backward FFT's ``1/N`` as they write (the FFT
  then runs with ``normalized=False``: no pass of its own for the scaling);
* :func:`quadratic`: ``Σ w L |φ̂|²`` (the SAV split's ``⟨φ, Lφ⟩`` before Parseval's factor);
* :func:`projected_norm`: ``Σ w (|ŵ|² − |k·ŵ|²/|k|²)``, the Leray-projected ``‖P w‖²``
  of a vector field without projecting it (``k`` Nyquist-free, the mean mode kept);
* :func:`force`: ``f_a = ξ ∂_a φ`` on the nodes (the membrane force of (2.2));
* :func:`laplacian_hat`: ``−|k|² f̂`` into a given array;
* :func:`flow_rates`: the constraints' rates ``⟨V' u·∇φ⟩``, ``⟨S' u·∇φ⟩`` for ``u`` and
  ``u_prev`` in one pass over the nodes (no ``S'∇φ`` temporaries);
* :func:`gram`: the Gram matrix ``⟨V'V'⟩, ⟨V'S'⟩, ⟨S'S'⟩`` of the constraint directions;
* :func:`stiffness_sums`: the ``|k|²``-weighted Parseval sums of ``φ̂`` and two directions
  that the constraint projection needs to evaluate ``S_ε`` without an FFT;
* :func:`potential`: ``ξ = G_ε' + λ V' + μ S_ε'`` on the nodes;
* :func:`transport`: ``u·∇φ`` on the nodes;
* :func:`weighted_sum`: ``Σ_j c_j a_j`` with constant ``c_j``: the Adams–Bashforth
  extrapolation of the transport over a step.

The sums may be reassociated (``fastmath`` limited to ``reassoc`` and ``contract``, so
that the inner loops vectorize while NaN and infinities still propagate to the blow-up
checks); a sum then differs from the sequential one in the last bits.

``w`` is the half-spectrum multiplicity (1 on the planes ``k_last = 0`` and, for even
``N``, ``N/2``; 2 elsewhere); sums are unnormalized: the caller applies ``|Ω|/N²``
(:func:`eulerian_vesicle.numerics.spectral.spectral_inner`).  The per-plane partial
sums are added by numpy in plane order, so a total does not depend on the thread count.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["gradient_hat", "quadratic", "projected_norm", "force", "laplacian_hat", "flow_rates",
           "gram", "stiffness_sums", "potential", "transport", "weighted_sum"]

_JIT = {"parallel": True, "cache": True, "fastmath": {"reassoc", "contract"}, "nogil": True}


@nb.njit(**_JIT)
def gradient_hat(f_hat, kx, ky, kz, scale, out):  # pragma: no cover - compiled
    """``out[a] = i k_a scale f̂`` (``kx, ky, kz`` 1D, Nyquist zeroed; ``scale``: e.g. the FFT's ``1/N``)."""
    nx, ny, nz = f_hat.shape
    for i in nb.prange(nx):
        ax = kx[i]
        for j in range(ny):
            ay = ky[j]
            for ell in range(nz):
                v = scale * f_hat[i, j, ell]
                iv = complex(-v.imag, v.real)  # i v
                out[0, i, j, ell] = ax * iv
                out[1, i, j, ell] = ay * iv
                out[2, i, j, ell] = kz[ell] * iv


@nb.njit(**_JIT)
def quadratic(f_hat, symbol, nyquist_plane):  # pragma: no cover - compiled
    """Per-plane ``Σ w s |f̂|²`` (``s`` the symbol on the half spectrum)."""
    nx, ny, nz = f_hat.shape
    acc = np.zeros(nx)
    for i in nb.prange(nx):
        total = 0.0
        for j in range(ny):
            for ell in range(nz):
                w = 1.0 if (ell == 0 or (nyquist_plane and ell == nz - 1)) else 2.0
                v = f_hat[i, j, ell]
                total += w * symbol[i, j, ell] * (v.real * v.real + v.imag * v.imag)
        acc[i] = total
    return acc


@nb.njit(**_JIT)
def projected_norm(w_hat, kx, ky, kz, nyquist_plane):  # pragma: no cover - compiled
    """Per-plane ``Σ w (|ŵ|² − |k·ŵ|²/|k|²)`` of a ``(3, …)`` spectrum (``k`` Nyquist-free)."""
    nx, ny, nz = w_hat.shape[1:]
    acc = np.zeros(nx)
    for i in nb.prange(nx):
        total = 0.0
        ax = kx[i]
        for j in range(ny):
            ay = ky[j]
            for ell in range(nz):
                w = 1.0 if (ell == 0 or (nyquist_plane and ell == nz - 1)) else 2.0
                az = kz[ell]
                v0, v1, v2 = w_hat[0, i, j, ell], w_hat[1, i, j, ell], w_hat[2, i, j, ell]
                norm = (v0.real * v0.real + v0.imag * v0.imag + v1.real * v1.real + v1.imag * v1.imag
                        + v2.real * v2.real + v2.imag * v2.imag)
                k2 = ax * ax + ay * ay + az * az
                if k2 > 0.0:
                    kv = ax * v0 + ay * v1 + az * v2
                    norm -= (kv.real * kv.real + kv.imag * kv.imag) / k2
                total += w * norm
        acc[i] = total
    return acc


@nb.njit(**_JIT)
def force(xi, grad, out):  # pragma: no cover - compiled
    """``out[a] = ξ grad[a]`` on the nodes."""
    nx, ny, nz = xi.shape
    for i in nb.prange(nx):
        for j in range(ny):
            for ell in range(nz):
                x = xi[i, j, ell]
                out[0, i, j, ell] = x * grad[0, i, j, ell]
                out[1, i, j, ell] = x * grad[1, i, j, ell]
                out[2, i, j, ell] = x * grad[2, i, j, ell]


@nb.njit(**_JIT)
def laplacian_hat(f_hat, k2, scale, out):  # pragma: no cover - compiled
    """``out = −scale |k|² f̂`` (``k2`` the full symbol, Nyquist kept: :attr:`Grid.k2`; ``scale``: ``1/N``)."""
    nx, ny, nz = f_hat.shape
    for i in nb.prange(nx):
        for j in range(ny):
            for ell in range(nz):
                out[i, j, ell] = -scale * k2[i, j, ell] * f_hat[i, j, ell]


@nb.njit(**_JIT)
def flow_rates(vp, sp, grad, u, u_prev, has_prev, bulk):  # pragma: no cover - compiled
    """Per-plane ``Σ V' ∇φ·u``, ``Σ S' ∇φ·u`` and the same with ``u_prev`` (zeros without it).

    ``bulk``: ``V' = 1`` (``vp`` is not read).
    """
    nx, ny, nz = sp.shape
    acc = np.zeros((nx, 4))
    for i in nb.prange(nx):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for j in range(ny):
            for ell in range(nz):
                g0, g1, g2 = grad[0, i, j, ell], grad[1, i, j, ell], grad[2, i, j, ell]
                v = 1.0 if bulk else vp[i, j, ell]
                s = sp[i, j, ell]
                gu = g0 * u[0, i, j, ell] + g1 * u[1, i, j, ell] + g2 * u[2, i, j, ell]
                a0 += v * gu
                a1 += s * gu
                if has_prev:
                    gp = g0 * u_prev[0, i, j, ell] + g1 * u_prev[1, i, j, ell] + g2 * u_prev[2, i, j, ell]
                    a2 += v * gp
                    a3 += s * gp
        acc[i, 0] = a0
        acc[i, 1] = a1
        acc[i, 2] = a2
        acc[i, 3] = a3
    return acc


@nb.njit(**_JIT)
def gram(vp, sp, bulk):  # pragma: no cover - compiled
    """Per-plane ``Σ V'V'``, ``Σ V'S'``, ``Σ S'S'`` (``bulk``: ``V' = 1``, ``vp`` not read)."""
    nx, ny, nz = sp.shape
    acc = np.zeros((nx, 3))
    for i in nb.prange(nx):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        for j in range(ny):
            for ell in range(nz):
                v = 1.0 if bulk else vp[i, j, ell]
                s = sp[i, j, ell]
                a0 += v * v
                a1 += v * s
                a2 += s * s
        acc[i, 0] = a0
        acc[i, 1] = a1
        acc[i, 2] = a2
    return acc


@nb.njit(**_JIT)
def stiffness_sums(p, a_v, a_s, k2, nyquist_plane):  # pragma: no cover - compiled
    """Per-plane ``Σ w |k|² Re(conj(x) y)`` of six pairs of ``p, a_V, a_S``.

    The pairs, in order: ``(p, p), (p, a_V), (p, a_S), (a_V, a_V), (a_V, a_S), (a_S, a_S)``.

    With ``φ_c = φ + c_V a_V + c_S a_S`` these give ``⟨φ_c, −Δφ_c⟩`` and ``⟨−Δφ_c, a_j⟩``
    as quadratic and linear functions of ``(c_V, c_S)`` (the constraint projection).
    """
    nx, ny, nz = p.shape
    acc = np.zeros((nx, 6))
    for i in nb.prange(nx):
        r = np.zeros(6)
        for j in range(ny):
            for ell in range(nz):
                w = 1.0 if (ell == 0 or (nyquist_plane and ell == nz - 1)) else 2.0
                kk = w * k2[i, j, ell]
                x, v, s = p[i, j, ell], a_v[i, j, ell], a_s[i, j, ell]
                r[0] += kk * (x.real * x.real + x.imag * x.imag)
                r[1] += kk * (x.real * v.real + x.imag * v.imag)
                r[2] += kk * (x.real * s.real + x.imag * s.imag)
                r[3] += kk * (v.real * v.real + v.imag * v.imag)
                r[4] += kk * (v.real * s.real + v.imag * s.imag)
                r[5] += kk * (s.real * s.real + s.imag * s.imag)
        for c in range(6):
            acc[i, c] = r[c]
    return acc


@nb.njit(**_JIT)
def potential(gp, vp, sp, lam, mu, bulk, out):  # pragma: no cover - compiled
    """``out = G' + λ V' + μ S'`` on the nodes: ``ξ`` of (2.2) (``bulk``: ``V' = 1``, ``vp`` not read)."""
    nx, ny, nz = gp.shape
    for i in nb.prange(nx):
        for j in range(ny):
            for ell in range(nz):
                v = 1.0 if bulk else vp[i, j, ell]
                out[i, j, ell] = gp[i, j, ell] + lam * v + mu * sp[i, j, ell]


@nb.njit(**_JIT)
def transport(u, grad, out):  # pragma: no cover - compiled
    """``out = u·∇φ`` on the nodes (``u``, ``grad``: ``(3, …)``)."""
    nx, ny, nz = out.shape
    for i in nb.prange(nx):
        for j in range(ny):
            for ell in range(nz):
                out[i, j, ell] = (u[0, i, j, ell] * grad[0, i, j, ell] + u[1, i, j, ell] * grad[1, i, j, ell]
                                  + u[2, i, j, ell] * grad[2, i, j, ell])


@nb.njit(**_JIT)
def weighted_sum(weights, a0, a1, a2, count, out):  # pragma: no cover - compiled
    """``out = Σ_{j < count} weights[j] a_j`` (constant weights; unused ``a_j`` are not read)."""
    nx, ny, nz = out.shape
    c0 = weights[0]
    c1 = weights[1] if count > 1 else 0.0
    c2 = weights[2] if count > 2 else 0.0
    for i in nb.prange(nx):
        for j in range(ny):
            for ell in range(nz):
                v = c0 * a0[i, j, ell]
                if count > 1:
                    v += c1 * a1[i, j, ell]
                if count > 2:
                    v += c2 * a2[i, j, ell]
                out[i, j, ell] = v
