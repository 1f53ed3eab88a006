"""Compiled passes of the SAV step's linear solve (numba; :mod:`phasefield.sav`).

The solve needs, from the Fourier coefficients of ``φ``, the transport and up to three
constraint directions ``d_c``, a few dozen Parseval sums (the entries of its ≤ 4 × 4
system), and then the new ``φ̂`` with three more sums (the dissipation, the numerical
dissipation, the transport's power).  Written with numpy each sum and each
intermediate array (``A⁻¹``, ``q₀``, every ``q_c = γΔt A⁻¹ d_c``, ``μ̂``, ``δ``) is a pass
over the spectrum, about thirty in all, each costing about what an FFT of the same
size costs; these kernels do it in two passes, threaded over the first axis, with no
temporaries: :func:`sums` (every entry of the system) and :func:`update` (``φ̂⁺`` and
the three sums).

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

__all__ = ["sums", "update", "SUM_SLOTS", "A_SLOT", "B_SLOT", "E1_SLOT", "E2_SLOT", "E3_SLOT"]

_JIT = {"parallel": True, "cache": True, "fastmath": False, "nogil": True}

#: Layout of :func:`sums`' accumulators: ``A[r, c] = Σ w Re(conj(d_r) q_c)`` at
#: ``A_SLOT + 4r + c`` (``c = m`` is ``q_T``), ``B[r] = Σ w Re(conj(d_r) δ₀)``,
#: ``E1[c] = Σ w Re(conj(T_x) s q_c)`` (``c = m``: ``q_T``), ``E2[c] = Σ w Re(conj(T_x) d_c)``,
#: ``E3 = Σ w Re(conj(T_x) s q₀)``.
A_SLOT, B_SLOT, E1_SLOT, E2_SLOT, E3_SLOT = 0, 12, 15, 19, 22
SUM_SLOTS = 23


@nb.njit(**_JIT)
def sums(phi, t_rhs, t_ex, d0, d1, d2, m, has_rhs, has_ex, s, gdt, nyquist_plane, acc):  # pragma: no cover
    """Fill ``acc[i, :]`` with plane ``i``'s share of every entry (module docstring)."""
    nx, ny, nz = phi.shape
    for i in nb.prange(nx):
        row = np.zeros(SUM_SLOTS)
        dv = np.empty(4, np.complex128)
        qv = np.empty(4, np.complex128)
        tx = 0j
        for j in range(ny):
            for ell in range(nz):
                w = 1.0 if (ell == 0 or (nyquist_plane and ell == nz - 1)) else 2.0
                sv = s[i, j, ell]
                inv = 1.0 / (1.0 + gdt * sv)
                ph = phi[i, j, ell]
                q0 = inv * (ph - t_rhs[i, j, ell]) if has_rhs else inv * ph
                dl0 = q0 - ph
                dv[0] = d0[i, j, ell]
                dv[1] = d1[i, j, ell]
                dv[2] = d2[i, j, ell]
                for c in range(m):
                    qv[c] = gdt * inv * dv[c]
                cols = m
                if has_ex:
                    tx = t_ex[i, j, ell]
                    qv[m] = inv * tx
                    cols = m + 1
                for r in range(m):
                    dr = dv[r]
                    for c in range(cols):
                        row[A_SLOT + 4 * r + c] += w * (dr.real * qv[c].real + dr.imag * qv[c].imag)
                    row[B_SLOT + r] += w * (dr.real * dl0.real + dr.imag * dl0.imag)
                if has_ex:
                    for c in range(cols):
                        row[E1_SLOT + c] += w * sv * (tx.real * qv[c].real + tx.imag * qv[c].imag)
                    for c in range(m):
                        row[E2_SLOT + c] += w * (tx.real * dv[c].real + tx.imag * dv[c].imag)
                    row[E3_SLOT] += w * sv * (tx.real * q0.real + tx.imag * q0.imag)
        for k in range(SUM_SLOTS):
            acc[i, k] = row[k]


@nb.njit(**_JIT)
def update(phi, t_rhs, t_ex, d0, d1, d2, m, has_rhs, has_ex, s, gdt, x, nyquist_plane, out,
           acc):  # pragma: no cover
    """Write the new coefficients ``φ̂⁺`` to ``out`` and the three sums per plane to ``acc``.

    ``out = φ̂⁺ = q₀ − Σ_c x_c q_c`` (``x_m`` multiplying ``q_T``) and, per plane ``i``,
    ``acc[i] = (Σ w|μ̂|², Σ w s|δ|², Σ w Re(conj(μ̂) T))`` with ``μ̂ = s φ̂⁺ + Σ_{c<m} x_c d_c``,
    ``δ = φ̂⁺ − φ̂`` and ``T = T_x`` (or ``T_r``; 0 without either).
    """
    nx, ny, nz = phi.shape
    for i in nb.prange(nx):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        dv = np.empty(4, np.complex128)
        t = 0j
        for j in range(ny):
            for ell in range(nz):
                w = 1.0 if (ell == 0 or (nyquist_plane and ell == nz - 1)) else 2.0
                sv = s[i, j, ell]
                inv = 1.0 / (1.0 + gdt * sv)
                ph = phi[i, j, ell]
                new = inv * (ph - t_rhs[i, j, ell]) if has_rhs else inv * ph
                dv[0] = d0[i, j, ell]
                dv[1] = d1[i, j, ell]
                dv[2] = d2[i, j, ell]
                for c in range(m):
                    new -= x[c] * gdt * inv * dv[c]
                if has_ex:
                    new -= x[m] * inv * t_ex[i, j, ell]
                mu = sv * new
                for c in range(m):
                    mu += x[c] * dv[c]
                dl = new - ph
                out[i, j, ell] = new
                a0 += w * (mu.real * mu.real + mu.imag * mu.imag)
                a1 += w * sv * (dl.real * dl.real + dl.imag * dl.imag)
                if has_ex:
                    t = t_ex[i, j, ell]
                    a2 += w * (mu.real * t.real + mu.imag * t.imag)
                elif has_rhs:
                    t = t_rhs[i, j, ell]
                    a2 += w * (mu.real * t.real + mu.imag * t.imag)
        acc[i, 0] = a0
        acc[i, 1] = a1
        acc[i, 2] = a2
