"""Compiled passes of the SAV step's linear solve (numba; :mod:`phasefield.sav`).

The solve needs, from the Fourier coefficients of ``φ``, the transport and up to three
constraint directions ``d_c``, a few dozen Parseval sums (the entries of its ≤ 4 × 4
system), and then the new ``φ̂`` with four more sums (the dissipation, the numerical
dissipation, the transport's power, the new ``½⟨φ, Lφ⟩``).  Written with numpy each sum and each
intermediate array (``A⁻¹``, ``q₀``, every ``q_c = γΔt A⁻¹ d_c``, ``μ̂``, ``δ``) is a pass
over the spectrum, about thirty in all, each costing about what an FFT of the same
size costs; these kernels do it in two passes, threaded over the first axis, with no
temporaries: :func:`sums` (every entry of the system) and :func:`update` (``φ̂⁺`` and
the four sums).  Both can form the first direction ``b̂ = (F[E₁'] − Lφ̂)/R`` from
``F[E₁']`` as they read it (``b_scale = 1/R``), which saves the pass that would write it.

Notation of both kernels, per mode: ``s`` the symbol ``L(k)``, ``inv = 1/(1 + γΔt s)``,
``q₀ = inv (φ̂ − T_r)`` (``T_r`` the Jacobi step's transport, if any),
``δ₀ = q₀ − φ̂``, ``q_c = γΔt inv d_c`` for the ``m`` directions and ``q_T = inv T_x``
(the exchange transport of the energy-stable coupled step, if any).  Sums are
``Σ w Re(conj(a) b)`` with the half-spectrum multiplicity ``w`` (1 on the planes
``k_last = 0`` and ``N/2``, 2 elsewhere), unnormalized: the caller multiplies by
``|Ω|/N²`` (``eulerian_vesicle.numerics.spectral.spectral_inner``).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["sums", "update", "SUM_SLOTS", "TRANSPORT_COLUMN", "A_SLOT", "B_SLOT", "E1_SLOT", "E2_SLOT",
           "E3_SLOT"]

_JIT = {"parallel": True, "cache": True, "fastmath": {"reassoc", "contract"}, "nogil": True}

#: Layout of :func:`sums`' accumulators: ``A[r, c] = Σ w Re(conj(d_r) q_c)`` at
#: ``A_SLOT + 4r + c`` (``c`` = :data:`TRANSPORT_COLUMN` is ``q_T``), ``B[r] = Σ w Re(conj(d_r) δ₀)``,
#: ``E1[c] = Σ w Re(conj(T_x) s q_c)`` (``c = 3``: ``q_T``), ``E2[c] = Σ w Re(conj(T_x) d_c)``,
#: ``E3 = Σ w Re(conj(T_x) s q₀)``.
A_SLOT, B_SLOT, E1_SLOT, E2_SLOT, E3_SLOT = 0, 12, 15, 19, 22
SUM_SLOTS = 23
#: The column of ``q_T`` in ``A`` and ``E1``, whatever the number ``m`` of directions.
TRANSPORT_COLUMN = 3


@nb.njit(inline="always")
def _re(a, b):  # pragma: no cover - compiled
    """``Re(conj(a) b)``."""
    return a.real * b.real + a.imag * b.imag


@nb.njit(inline="always")
def _half_spectrum_weights(nz, nyquist_plane):  # pragma: no cover - compiled
    """Return the multiplicity ``w`` of each last-axis plane (1 on ``k_last = 0`` and ``N/2``, else 2)."""
    wz = np.full(nz, 2.0)
    wz[0] = 1.0
    if nyquist_plane:
        wz[nz - 1] = 1.0
    return wz


@nb.njit(**_JIT)
def sums(phi, t_rhs, t_ex, d0, d1, d2, has_rhs, has_ex, s, gdt, b_scale, nyquist_plane,
         acc):  # pragma: no cover
    """Fill ``acc[i, :]`` with plane ``i``'s share of every entry (module docstring).

    Every entry of all three direction slots is summed (an unused slot holds any array
    of the shape; the caller reads the first ``m``): scalar accumulators and no branch on
    ``m`` let the inner loop vectorize.  ``b_scale > 0``: ``d0`` holds ``F[E₁']`` and the
    first direction is ``b̂ = b_scale (d0 − s φ̂)``, formed here (no pass of its own).
    """
    nx, ny, nz = phi.shape
    wz = _half_spectrum_weights(nz, nyquist_plane)
    for i in nb.prange(nx):
        a00 = a01 = a02 = a03 = a10 = a11 = a12 = a13 = a20 = a21 = a22 = a23 = 0.0
        b0 = b1 = b2 = 0.0
        e10 = e11 = e12 = e13 = e20 = e21 = e22 = e3 = 0.0
        for j in range(ny):
            for ell in range(nz):
                w = wz[ell]
                sv = s[i, j, ell]
                inv = 1.0 / (1.0 + gdt * sv)
                ph = phi[i, j, ell]
                q0 = inv * (ph - t_rhs[i, j, ell]) if has_rhs else inv * ph
                dl0 = q0 - ph
                v0, v1, v2 = d0[i, j, ell], d1[i, j, ell], d2[i, j, ell]
                if b_scale > 0.0:
                    v0 = b_scale * (v0 - sv * ph)
                g = gdt * inv
                q1, q2, q3 = g * v0, g * v1, g * v2
                a00 += w * _re(v0, q1)
                a01 += w * _re(v0, q2)
                a02 += w * _re(v0, q3)
                a10 += w * _re(v1, q1)
                a11 += w * _re(v1, q2)
                a12 += w * _re(v1, q3)
                a20 += w * _re(v2, q1)
                a21 += w * _re(v2, q2)
                a22 += w * _re(v2, q3)
                b0 += w * _re(v0, dl0)
                b1 += w * _re(v1, dl0)
                b2 += w * _re(v2, dl0)
                if has_ex:
                    tx = t_ex[i, j, ell]
                    qt = inv * tx
                    a03 += w * _re(v0, qt)
                    a13 += w * _re(v1, qt)
                    a23 += w * _re(v2, qt)
                    ws = w * sv
                    e10 += ws * _re(tx, q1)
                    e11 += ws * _re(tx, q2)
                    e12 += ws * _re(tx, q3)
                    e13 += ws * _re(tx, qt)
                    e20 += w * _re(tx, v0)
                    e21 += w * _re(tx, v1)
                    e22 += w * _re(tx, v2)
                    e3 += ws * _re(tx, q0)
        row = acc[i]
        row[A_SLOT + 0], row[A_SLOT + 1], row[A_SLOT + 2], row[A_SLOT + 3] = a00, a01, a02, a03
        row[A_SLOT + 4], row[A_SLOT + 5], row[A_SLOT + 6], row[A_SLOT + 7] = a10, a11, a12, a13
        row[A_SLOT + 8], row[A_SLOT + 9], row[A_SLOT + 10], row[A_SLOT + 11] = a20, a21, a22, a23
        row[B_SLOT], row[B_SLOT + 1], row[B_SLOT + 2] = b0, b1, b2
        row[E1_SLOT], row[E1_SLOT + 1], row[E1_SLOT + 2], row[E1_SLOT + 3] = e10, e11, e12, e13
        row[E2_SLOT], row[E2_SLOT + 1], row[E2_SLOT + 2] = e20, e21, e22
        row[E3_SLOT] = e3


@nb.njit(**_JIT)
def update(phi, t_rhs, t_ex, d0, d1, d2, m, has_rhs, has_ex, s, gdt, b_scale, x, nyquist_plane, out,
           acc):  # pragma: no cover
    """Write the new coefficients ``φ̂⁺`` to ``out`` and the four sums per plane to ``acc``.

    ``out = φ̂⁺ = q₀ − Σ_c x_c q_c`` (``x_m`` multiplying ``q_T``) and, per plane ``i``,
    ``acc[i] = (Σ w|μ̂|², Σ w s|δ|², Σ w Re(conj(μ̂) T), Σ w s|φ̂⁺|²)`` with
    ``μ̂ = s φ̂⁺ + Σ_{c<m} x_c d_c``, ``δ = φ̂⁺ − φ̂`` and ``T = T_x`` (or ``T_r``; 0 without
    either).  The coefficients of unused direction slots are 0, so every slot is read
    without a branch on ``m``; ``b_scale`` as in :func:`sums`.
    """
    nx, ny, nz = phi.shape
    wz = _half_spectrum_weights(nz, nyquist_plane)
    x0 = x[0] if m > 0 else 0.0
    x1 = x[1] if m > 1 else 0.0
    x2 = x[2] if m > 2 else 0.0
    xt = x[m] if has_ex else 0.0
    for i in nb.prange(nx):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for j in range(ny):
            for ell in range(nz):
                w = wz[ell]
                sv = s[i, j, ell]
                inv = 1.0 / (1.0 + gdt * sv)
                ph = phi[i, j, ell]
                v0, v1, v2 = d0[i, j, ell], d1[i, j, ell], d2[i, j, ell]
                if b_scale > 0.0:
                    v0 = b_scale * (v0 - sv * ph)
                new = inv * (ph - t_rhs[i, j, ell]) if has_rhs else inv * ph
                g = gdt * inv
                new -= x0 * g * v0 + x1 * g * v1 + x2 * g * v2
                if has_ex:
                    new -= xt * inv * t_ex[i, j, ell]
                mu = sv * new + (x0 * v0 + x1 * v1 + x2 * v2)
                dl = new - ph
                out[i, j, ell] = new
                a0 += w * _re(mu, mu)
                a1 += w * sv * _re(dl, dl)
                a3 += w * sv * _re(new, new)
                if has_ex:
                    a2 += w * _re(mu, t_ex[i, j, ell])
                elif has_rhs:
                    a2 += w * _re(mu, t_rhs[i, j, ell])
        acc[i, 0] = a0
        acc[i, 1] = a1
        acc[i, 2] = a2
        acc[i, 3] = a3
