"""Pure spectral operators on a :class:`~eulerian_vesicle.numerics.grid.Grid`.

Every function takes Fourier coefficients (arrays ending in ``_hat``, real-FFT layout,
``numpy.fft.rfftn`` normalization) and returns new ones; none of them transforms.
Vector fields carry their components on a leading axis of length ``grid.ndim``.

Symbols: ``∂_a ↔ i k_a`` (Nyquist zeroed, see :class:`Grid`), ``Δ ↔ -|k|^2``.

On a distributed grid every array is this process's part (:mod:`.decomposition`);
the operators are local, and the integrals and inner products are global: each is
one collective sum (:meth:`~.decomposition.Decomposition.sum`), so every process
must call them together.
"""

from __future__ import annotations

import numpy as np

from .grid import Grid

__all__ = [
    "gradient",
    "divergence",
    "curl",
    "laplacian",
    "inverse_laplacian",
    "leray_project",
    "dealias",
    "integral",
    "inner",
    "dot",
    "spectral_integral",
    "spectral_inner",
    "mean_mode_index",
]


def mean_mode_index(grid: Grid) -> tuple[int, ...]:
    """Index of the ``k = 0`` coefficient."""
    return (0,) * grid.ndim


def gradient(grid: Grid, f_hat: np.ndarray) -> np.ndarray:
    """``∇f``: ``(ndim, *spectral_shape)`` from a scalar ``f_hat``.

    Each component is written once into the result (no per-component temporaries and
    no stacking copy).
    """
    out = np.empty((grid.ndim, *f_hat.shape), dtype=np.result_type(f_hat, 1j))
    for a, ka in enumerate(grid.k):
        np.multiply(1j * ka, f_hat, out=out[a])
    return out


def divergence(grid: Grid, v_hat: np.ndarray) -> np.ndarray:
    """``∇·v`` from a vector ``v_hat`` of shape ``(ndim, *spectral_shape)``."""
    out = 1j * grid.k[0] * v_hat[0]
    for a in range(1, grid.ndim):
        out += 1j * grid.k[a] * v_hat[a]
    return out


def curl(grid: Grid, v_hat: np.ndarray) -> np.ndarray:
    """``∇×v``: a vector in 3D, the scalar ``∂_x v_y − ∂_y v_x`` in 2D."""
    k = grid.k
    if grid.ndim == 2:
        return 1j * (k[0] * v_hat[1] - k[1] * v_hat[0])
    return np.stack(
        [
            1j * (k[1] * v_hat[2] - k[2] * v_hat[1]),
            1j * (k[2] * v_hat[0] - k[0] * v_hat[2]),
            1j * (k[0] * v_hat[1] - k[1] * v_hat[0]),
        ]
    )


def laplacian(grid: Grid, f_hat: np.ndarray) -> np.ndarray:
    """``Δf`` (scalar or, with a leading component axis, vector)."""
    return -grid.k2 * f_hat


def inverse_laplacian(grid: Grid, f_hat: np.ndarray) -> np.ndarray:
    """Return the zero-mean solution ``g`` of ``Δg = f − ⟨f⟩`` (the mean mode is set to 0)."""
    k2 = grid.k2.copy()
    if grid.holds_mean_mode:
        k2[mean_mode_index(grid)] = 1.0
    out = -f_hat / k2
    if grid.holds_mean_mode:
        out[(..., *mean_mode_index(grid))] = 0.0
    return out


def leray_project(grid: Grid, v_hat: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Leray projection ``P v = v − ∇Δ⁻¹(∇·v)``, i.e. ``v̂ − k (k·v̂)/|k|²``.

    Uses the Nyquist-free ``k`` and ``|k|²`` built from it, so ``P`` is an orthogonal
    projector (``P² = P``) and ``divergence(P v)`` vanishes to round-off.  The mean
    mode passes unchanged.  ``out`` may be ``v_hat`` (in place).
    """
    k = grid.k
    inv_k2 = grid.inverse_k2_odd
    kv = k[0] * v_hat[0]
    for a in range(1, grid.ndim):
        kv += k[a] * v_hat[a]
    kv *= inv_k2
    if out is None:
        out = v_hat.copy()
    elif out is not v_hat:
        out[...] = v_hat
    for a in range(grid.ndim):
        out[a] -= k[a] * kv
    return out


def dealias(grid: Grid, f_hat: np.ndarray) -> np.ndarray:
    """Apply the 2/3-rule mask (a new array)."""
    return f_hat * grid.dealias_mask


def integral(grid: Grid, f: np.ndarray, collective: bool = True) -> float | np.ndarray:
    """``∫_Ω f dx`` of a physical field by the (spectrally accurate) trapezoid rule.

    Leading axes are kept: a vector field gives one integral per component.
    ``collective=False`` returns this process's part (a caller that needs several
    integrals sums them in one collective).
    """
    axes = tuple(range(-grid.ndim, 0))
    local = np.sum(f, axis=axes) * grid.cell_volume
    return grid.decomposition.sum(local) if collective else local


def inner(grid: Grid, f: np.ndarray, g: np.ndarray, collective: bool = True) -> float:
    """``∫_Ω f·g dx`` of two physical fields (scalar or vector; summed over components).

    A single-threaded ``einsum`` rather than BLAS ``dot``: as fast on one core, and a
    threaded BLAS that spin-waits is pathological when the FFT threads or other
    processes hold the cores (measured: 30x slower at 32³ on a loaded 2-core machine).
    ``collective=False``: this process's part (:func:`integral`).
    """
    local = dot(f, g) * grid.cell_volume
    return grid.decomposition.sum(local) if collective else local


def dot(f: np.ndarray, g: np.ndarray) -> float:
    """``Σ f g`` over all entries of two real arrays of equal shape (no temporaries)."""
    return float(np.einsum("i,i->", f.reshape(-1), g.reshape(-1)))


def spectral_inner(grid: Grid, f_hat: np.ndarray, g_hat: np.ndarray, collective: bool = True) -> float:
    """``∫_Ω f g dx`` from real-FFT coefficients by Parseval.

    ``∫ f g = |Ω| / N_tot² Σ_k conj(f̂_k) ĝ_k``, the half spectrum weighted by
    :attr:`Grid.rfft_weights` (interior modes of the last axis stand for two).
    ``collective=False``: this process's part (:func:`integral`).
    """
    f_hat, g_hat = np.asarray(f_hat), np.asarray(g_hat)
    if f_hat.shape != g_hat.shape:  # broadcasting operands: the weighted sum itself
        w = grid.rfft_weights
        total = float(np.sum((w * (np.conj(f_hat) * g_hat)).real))
    else:
        # Σ w Re(conj(f) g) with w = 2 except on the planes k_last = 0 (and N/2):
        # Re(conj(a) b) is the dot product of the (re, im) pairs, so one single-threaded
        # dot of the arrays' float views and one of each plane, no temporaries (a
        # threaded BLAS dot is avoided for the reason given in `inner`)
        def re_dot(a, b):
            if a.flags.c_contiguous and b.flags.c_contiguous:
                return dot(a.view(np.float64), b.view(np.float64))
            return float(np.sum((np.conj(a) * b).real))

        total = 2.0 * re_dot(f_hat, g_hat) - re_dot(f_hat[..., 0], g_hat[..., 0])
        if grid.shape[-1] % 2 == 0:
            total -= re_dot(f_hat[..., -1], g_hat[..., -1])
    local = float(total) * grid.volume / grid.size**2
    return grid.decomposition.sum(local) if collective else local


def spectral_integral(grid: Grid, f_hat: np.ndarray) -> float:
    """``∫_Ω f dx = |Ω| f̂_0 / N_tot`` (the mean mode, held by one process)."""
    mean = float(f_hat[(..., *mean_mode_index(grid))].real) if grid.holds_mean_mode else 0.0
    return grid.decomposition.sum(mean) * grid.volume / grid.size
