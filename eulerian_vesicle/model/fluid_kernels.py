"""Compiled elementwise kernels of the Navier–Stokes step (numba).

Outside its 9 FFTs a pseudo-spectral step is memory-bound: every pass over a
``128³`` vector field moves ~50 MB.  numexpr fuses one expression per pass, but the
step needs more than one output per pass (the divergence of the ETD combination
*and* the update with its gradient removed; the cross product *and* the three dot
products of the energy report), so with numexpr each of those is two or three
passes plus temporaries.  These kernels do each stage in a single pass over the
arrays, threaded over the first axis (``numba.prange``), with no temporaries.  That
is why numba is a dependency: it is the well-kept way to write such loops without a
C extension and a compiler in the install.

Every kernel is a pure function of its inputs except for the ``out`` arrays it
fills; the wavenumbers are passed as 1D arrays (``k_x[i], k_y[j], k_z[l]``) rather
than broadcast 3D arrays so that they cost no memory traffic.  Compiled code is
cached on disk (``cache=True``) so that only the first import on a machine pays for
compilation (a few seconds).  Importing this module sets ``OMP_WAIT_POLICY=PASSIVE``
unless it is set (see below).
"""

from __future__ import annotations

import os

# numba's OpenMP threads spin after each kernel by default, and the spinning steals the
# cores from the FFTW threads that run next: measured at 128³ on 2 cores, a step took
# 157 ms with spinning and 128 ms without (the update pass alone 32.6 → 25.6 ms when it
# follows an FFT).  Passive waiting must be chosen before the OpenMP runtime starts; a
# value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba as nb  # noqa: E402
import numpy as np

__all__ = ["vorticity_hat", "rotational_rhs", "etd_update", "zone_force", "as_floats", "use_threads",
           "axis_wavenumbers"]

_JIT = {"parallel": True, "cache": True, "fastmath": False, "nogil": True}


@nb.njit(**_JIT)
def vorticity_hat(u_hat, kx, ky, kz, x_slot, y_slot, nz_keep, scale, out):  # pragma: no cover - compiled
    """``out = scale · i k × û`` (the coefficients of ``ω = ∇×u``, times ``scale``).

    ``scale`` folds the inverse FFT's ``1/N`` into the pass.  ``u_hat`` and ``out`` are
    the float64 views ``(3, n_x, n_y, 2(n_z//2 + 1))`` of the complex coefficients
    (real and imaginary parts interleaved: plain real arithmetic, which the compiler
    vectorizes); ``kx, ky, kz`` the wavenumbers of the three axes (Nyquist zeroed).

    ``û`` is dealiased (zero outside the 2/3 box, which the solver's states keep), so
    only the box is read: ``x_slot[i] < 0`` or ``y_slot[j] < 0`` marks a plane or row
    outside it, ``nz_keep`` the modes kept along the halved axis; everything outside is
    written as zero (the backward FFT reads the whole array).
    """
    nx, ny, nz = u_hat.shape[1], u_hat.shape[2], u_hat.shape[3] // 2
    for i in nb.prange(nx):
        if x_slot[i] < 0:
            for m in range(3):
                for j in range(ny):
                    for ell in range(2 * nz):
                        out[m, i, j, ell] = 0.0
            continue
        a = kx[i] * scale
        for j in range(ny):
            if y_slot[j] < 0:
                for m in range(3):
                    for ell in range(2 * nz):
                        out[m, i, j, ell] = 0.0
                continue
            b = ky[j] * scale
            for ell in range(nz_keep):
                c = kz[ell] * scale
                re = 2 * ell
                im = re + 1
                # i (k × û): (p_re, p_im) -> (-p_im, p_re)
                out[0, i, j, re] = c * u_hat[1, i, j, im] - b * u_hat[2, i, j, im]
                out[0, i, j, im] = b * u_hat[2, i, j, re] - c * u_hat[1, i, j, re]
                out[1, i, j, re] = a * u_hat[2, i, j, im] - c * u_hat[0, i, j, im]
                out[1, i, j, im] = c * u_hat[0, i, j, re] - a * u_hat[2, i, j, re]
                out[2, i, j, re] = b * u_hat[0, i, j, im] - a * u_hat[1, i, j, im]
                out[2, i, j, im] = a * u_hat[1, i, j, re] - b * u_hat[0, i, j, re]
            for m in range(3):
                for ell in range(2 * nz_keep, 2 * nz):
                    out[m, i, j, ell] = 0.0


@nb.njit(parallel=True, cache=True, nogil=True, fastmath={"reassoc", "contract"})
def rotational_rhs(u, w, f, has_force, advect, out):  # pragma: no cover - compiled
    """``out = u × ω + f`` on the nodes, and the three sums the energy report needs.

    Returns ``(Σ u·u, Σ ω·ω, Σ f·u)`` over the nodes (multiply by the cell volume for
    the integrals).  ``has_force = False`` ignores ``f`` (pass any array of the right
    shape); ``advect = False`` drops ``u × ω`` (Stokes) but still forms the sums.
    The sums may be reassociated (``fastmath`` reassoc/contract only, so that they
    vectorize; NaN and infinity still propagate, which the blow-up checks rely on).
    """
    nx, ny, nz = u.shape[1], u.shape[2], u.shape[3]
    sa = 1.0 if advect else 0.0
    uu = 0.0
    ww = 0.0
    fu = 0.0
    for i in nb.prange(nx):
        for j in range(ny):
            if has_force:
                for ell in range(nz):
                    u0, u1, u2 = u[0, i, j, ell], u[1, i, j, ell], u[2, i, j, ell]
                    w0, w1, w2 = w[0, i, j, ell], w[1, i, j, ell], w[2, i, j, ell]
                    f0, f1, f2 = f[0, i, j, ell], f[1, i, j, ell], f[2, i, j, ell]
                    uu += u0 * u0 + u1 * u1 + u2 * u2
                    ww += w0 * w0 + w1 * w1 + w2 * w2
                    fu += f0 * u0 + f1 * u1 + f2 * u2
                    out[0, i, j, ell] = sa * (u1 * w2 - u2 * w1) + f0
                    out[1, i, j, ell] = sa * (u2 * w0 - u0 * w2) + f1
                    out[2, i, j, ell] = sa * (u0 * w1 - u1 * w0) + f2
            else:
                for ell in range(nz):
                    u0, u1, u2 = u[0, i, j, ell], u[1, i, j, ell], u[2, i, j, ell]
                    w0, w1, w2 = w[0, i, j, ell], w[1, i, j, ell], w[2, i, j, ell]
                    uu += u0 * u0 + u1 * u1 + u2 * u2
                    ww += w0 * w0 + w1 * w1 + w2 * w2
                    out[0, i, j, ell] = sa * (u1 * w2 - u2 * w1)
                    out[1, i, j, ell] = sa * (u2 * w0 - u0 * w2)
                    out[2, i, j, ell] = sa * (u0 * w1 - u1 * w0)
    return uu, ww, fu


@nb.njit(**_JIT)
def etd_update(u_hat, shell, table, n0, n1, n2, terms, kx, ky, kz, x_slot, y_slot, inv_n, out, scaled,
               out_boxed):  # pragma: no cover
    """``û⁺ = E û + P(Σ_j C_j N̂⁻ʲ)`` and ``scaled = û⁺/N``, in one pass.

    ``P`` is the Leray projector ``v − k (k·v)/|k|²``; it commutes with the scalar
    multipliers, so it acts once, on the combination.  ``terms`` (0–3) is how many
    of ``(c_j, n_j)`` are used (the scheme's start; unused ones may be any array of
    the right shape).  ``scaled`` is the input of the backward FFT that gives the
    new ``u`` with its ``1/N`` folded in.

    The multipliers depend on ``|k|²`` only, and the ``C_j`` vanish outside the 2/3
    box, where ``û`` is zero too (the solver's states are dealiased): so only the box
    is read, and ``E, C_0, C_1, C_2, 1/|k|²`` come from a small table indexed by the
    mode's shell, ``table[shell[x_slot[i], y_slot[j], l], :]`` (``x_slot, y_slot < 0``:
    outside the box; ``shell.shape[2]`` modes kept along the halved axis).  Outside the
    box ``scaled = 0`` is written (the FFT destroyed it), and ``û⁺ = 0`` unless
    ``out_boxed`` says that ``out`` is zero there already (an array only ever written
    inside the box).  At 128³ the pass reads 61 MB where full coefficient arrays and
    history terms are 247 MB (the box is ``(2/3)³`` of the modes).
    """
    nx, ny, nz = u_hat.shape[1], u_hat.shape[2], u_hat.shape[3]
    nz_keep = shell.shape[2]
    for i in nb.prange(nx):
        si = x_slot[i]
        if si < 0:
            for m in range(3):
                for j in range(ny):
                    for ell in range(nz):
                        scaled[m, i, j, ell] = 0j
                if not out_boxed:
                    for j in range(ny):
                        for ell in range(nz):
                            out[m, i, j, ell] = 0j
            continue
        a = kx[i]
        for j in range(ny):
            sj = y_slot[j]
            if sj < 0:
                for m in range(3):
                    for ell in range(nz):
                        scaled[m, i, j, ell] = 0j
                    if not out_boxed:
                        for ell in range(nz):
                            out[m, i, j, ell] = 0j
                continue
            b = ky[j]
            for ell in range(nz_keep):
                c = kz[ell]
                t = shell[si, sj, ell]
                v0 = 0j
                v1 = 0j
                v2 = 0j
                if terms >= 1:
                    q = table[t, 1]
                    v0 += q * n0[0, i, j, ell]
                    v1 += q * n0[1, i, j, ell]
                    v2 += q * n0[2, i, j, ell]
                if terms >= 2:
                    q = table[t, 2]
                    v0 += q * n1[0, i, j, ell]
                    v1 += q * n1[1, i, j, ell]
                    v2 += q * n1[2, i, j, ell]
                if terms >= 3:
                    q = table[t, 3]
                    v0 += q * n2[0, i, j, ell]
                    v1 += q * n2[1, i, j, ell]
                    v2 += q * n2[2, i, j, ell]
                s = (a * v0 + b * v1 + c * v2) * table[t, 4]
                e = table[t, 0]
                r0 = e * u_hat[0, i, j, ell] + v0 - a * s
                r1 = e * u_hat[1, i, j, ell] + v1 - b * s
                r2 = e * u_hat[2, i, j, ell] + v2 - c * s
                out[0, i, j, ell] = r0
                out[1, i, j, ell] = r1
                out[2, i, j, ell] = r2
                scaled[0, i, j, ell] = r0 * inv_n
                scaled[1, i, j, ell] = r1 * inv_n
                scaled[2, i, j, ell] = r2 * inv_n
            for m in range(3):
                for ell in range(nz_keep, nz):
                    scaled[m, i, j, ell] = 0j
                if not out_boxed:
                    for ell in range(nz_keep, nz):
                        out[m, i, j, ell] = 0j


def as_floats(a: np.ndarray) -> np.ndarray:
    """Return the float64 view of complex coefficients (last axis doubled, parts interleaved)."""
    return a.view(np.float64)


@nb.njit(**_JIT)
def zone_force(f, has_f, u, ub, has_ub, keep, rate, out):  # pragma: no cover - compiled
    """``out = keep·f − rate·(u − u_b)``: the outflow zone's applied force, in one pass.

    ``keep = 1 − w`` and ``rate`` (``λ_u w``, or the exactly relaxing
    ``(1 − e^{−λ_u w Δt})/Δt``) are the window's scalar fields broadcast to the grid
    (read through zero strides: the window varies along one axis only).  ``has_f =
    False`` drops the membrane force (pass any array of the right shape), ``has_ub =
    False`` takes ``u_b = 0``.  The same operations in the same order as the numpy
    expression (no contraction): the same bits.  See :mod:`..model.outflow`.
    """
    nx, ny, nz = u.shape[1], u.shape[2], u.shape[3]
    for i in nb.prange(nx):
        for j in range(ny):
            for ell in range(nz):
                kp = keep[i, j, ell]
                r = rate[i, j, ell]
                for m in range(3):
                    du = u[m, i, j, ell] - ub[m, i, j, ell] if has_ub else u[m, i, j, ell]
                    zone = -(r * du)
                    out[m, i, j, ell] = kp * f[m, i, j, ell] + zone if has_f else zone


def use_threads(n: int) -> None:
    """Run the kernels that follow (from this thread) on ``n`` threads.

    ``n`` is capped at numba's pool (``NUMBA_NUM_THREADS``); the solver passes its FFT's
    thread count, so one setting (``[numerics] threads``) governs both.
    """
    nb.set_num_threads(max(1, min(int(n), nb.config.NUMBA_NUM_THREADS)))


def axis_wavenumbers(k: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """Return the broadcast wavenumber arrays of :attr:`Grid.k` as contiguous 1D arrays."""
    return tuple(np.ascontiguousarray(np.asarray(ka, dtype=float).ravel()) for ka in k)
