"""The periodic box and its Fourier dual.

Conventions (docs/conventions.md): the box is ``Ω = [-L/2, L/2)^d`` per axis, periodic, with
``N`` nodes per axis at ``x_j = -L/2 + j h``, ``h = L/N``.  ``d`` is 3 (the physics)
or 2 (cheap tests of the operators).  Spectral arrays use the real-FFT layout: the
last axis holds the non-negative wavenumbers ``0 … N/2`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .decomposition import SERIAL, Decomposition

__all__ = ["Grid"]

#: Fraction of the resolved wavenumbers kept by the 2/3 rule (Orszag 1971): a
#: quadratic product of fields band-limited to ``|n| < N/3`` aliases only onto
#: modes that the mask then removes.
DEALIAS_FRACTION = 2.0 / 3.0


@dataclass(frozen=True)
class Grid:
    """A uniform periodic grid on ``[-L/2, L/2)^d``.

    Parameters
    ----------
    shape : tuple of int
        Nodes per axis, ``(N_x, N_y, N_z)`` or ``(N_x, N_y)``; any ``N >= 4``.
    lengths : tuple of float
        Box length per axis (same length as ``shape``); the package's default is ``2π``.
    decomposition : Decomposition
        The part of the global arrays this process holds (:mod:`.decomposition`); the
        default :data:`SERIAL` holds all of it.  ``shape`` and ``spectral_shape`` are
        always the global ones; the coordinates, wavenumbers and masks are this
        process's part (``local_shape``, ``local_spectral_shape``).

    Notes
    -----
    Derived arrays are broadcastable ("sparse") and cached on first use, so a grid
    costs a few 1D arrays until an operator asks for ``k2`` or the dealias mask.
    For odd derivatives (gradient, divergence, curl, Leray projection) the Nyquist
    wavenumber of an even ``N`` is set to zero (``k``): its derivative is not a real
    field.  Even derivatives keep it (``k2``), so ``Δ`` is the exact symbol.
    """

    shape: tuple[int, ...]
    lengths: tuple[float, ...]
    decomposition: Decomposition = field(default=SERIAL, compare=False, repr=False)

    def __post_init__(self) -> None:
        shape = tuple(int(n) for n in self.shape)
        lengths = tuple(float(length) for length in self.lengths)
        if len(shape) not in (2, 3):
            raise ValueError(f"Grid.shape must have 2 or 3 axes, got {shape!r}")
        if len(lengths) != len(shape):
            raise ValueError(
                f"Grid.lengths {lengths!r} must have one entry per axis of shape {shape!r}"
            )
        if any(n < 4 for n in shape):
            raise ValueError(f"Grid.shape needs N >= 4 per axis, got {shape!r}")
        if any(not (length > 0 and math.isfinite(length)) for length in lengths):
            raise ValueError(f"Grid.lengths must be positive and finite, got {lengths!r}")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "lengths", lengths)

    @classmethod
    def cube(cls, n: int, length: float = 2 * math.pi, ndim: int = 3) -> "Grid":
        """Build an ``n^ndim`` grid on a cube of side ``length``."""
        return cls((n,) * ndim, (length,) * ndim)

    # --- physical space -------------------------------------------------------
    @property
    def ndim(self) -> int:
        """Number of axes (2 or 3)."""
        return len(self.shape)

    @property
    def spacing(self) -> tuple[float, ...]:
        """Grid spacing ``h = L/N`` per axis."""
        return tuple(length / n for length, n in zip(self.lengths, self.shape))

    @property
    def origin(self) -> tuple[float, ...]:
        """Coordinates of node ``(0, …, 0)``: ``-L/2`` per axis."""
        return tuple(-length / 2 for length in self.lengths)

    @property
    def size(self) -> int:
        """Number of grid nodes ``Π N``."""
        return math.prod(self.shape)

    @property
    def volume(self) -> float:
        """``|Ω| = Π L``."""
        return math.prod(self.lengths)

    @property
    def cell_volume(self) -> float:
        """Quadrature weight of one node, ``Π h`` (the trapezoid rule, spectrally accurate)."""
        return math.prod(self.spacing)

    @property
    def local_shape(self) -> tuple[int, ...]:
        """Shape of this process's part of a physical array (``shape`` in a serial run)."""
        return tuple(s.stop - s.start for s in self.decomposition.real_slices(self.shape))

    @property
    def local_spectral_shape(self) -> tuple[int, ...]:
        """Shape of this process's part of a spectral array (``spectral_shape`` in a serial run)."""
        return tuple(s.stop - s.start for s in self.decomposition.spectral_slices(self.spectral_shape))

    @cached_property
    def global_axes(self) -> tuple[np.ndarray, ...]:
        """1D node coordinates per axis, over the whole box."""
        return tuple(o + h * np.arange(n) for o, h, n in zip(self.origin, self.spacing, self.shape))

    @cached_property
    def axes(self) -> tuple[np.ndarray, ...]:
        """1D node coordinates per axis of this process's part (all of them in a serial run)."""
        cut = self.decomposition.real_slices(self.shape)
        return tuple(a[c] for a, c in zip(self.global_axes, cut))

    @cached_property
    def coords(self) -> tuple[np.ndarray, ...]:
        """Broadcastable node coordinates ``(x, y[, z])`` (``indexing='ij'``, sparse)."""
        return tuple(np.meshgrid(*self.axes, indexing="ij", sparse=True))

    # --- Fourier space --------------------------------------------------------
    @property
    def spectral_shape(self) -> tuple[int, ...]:
        """Shape of a real-FFT array: ``(N_x, N_y, N_z//2 + 1)``."""
        return self.shape[:-1] + (self.shape[-1] // 2 + 1,)

    def _mode_numbers(self, axis: int) -> np.ndarray:
        """Integer mode numbers along ``axis`` held by this process."""
        n = self.shape[axis]
        if axis == self.ndim - 1:
            m = np.arange(n // 2 + 1, dtype=float)
        else:
            m = np.fft.fftfreq(n, 1.0 / n)
        return m[self.decomposition.spectral_slices(self.spectral_shape)[axis]]

    def _broadcast(self, axis: int, values: np.ndarray) -> np.ndarray:
        shape = [1] * self.ndim
        shape[axis] = values.size
        return values.reshape(shape)

    @cached_property
    def k_full(self) -> tuple[np.ndarray, ...]:
        """Wavenumbers ``2π n / L`` per axis, Nyquist included (for even derivatives)."""
        return tuple(
            self._broadcast(a, 2 * np.pi / self.lengths[a] * self._mode_numbers(a))
            for a in range(self.ndim)
        )

    @cached_property
    def k(self) -> tuple[np.ndarray, ...]:
        """Wavenumbers for odd derivatives: as ``k_full`` with the Nyquist mode set to 0."""
        out = []
        for a in range(self.ndim):
            n = self.shape[a]
            m = self._mode_numbers(a).copy()
            if n % 2 == 0:
                m[np.abs(m) == n // 2] = 0.0
            out.append(self._broadcast(a, 2 * np.pi / self.lengths[a] * m))
        return tuple(out)

    @cached_property
    def k2(self) -> np.ndarray:
        """``|k|^2`` with the Nyquist modes (the exact symbol of ``-Δ``), spectral shape."""
        total = np.zeros(self.local_spectral_shape)
        for ka in self.k_full:
            total = total + ka**2
        return total

    @cached_property
    def k2_odd(self) -> np.ndarray:
        """``|k|^2`` built from ``k`` (Nyquist zeroed).

        This is the symbol that makes the Leray projector idempotent and ``div ∘ P``
        exactly zero.
        """
        total = np.zeros(self.local_spectral_shape)
        for ka in self.k:
            total = total + ka**2
        return total

    @cached_property
    def inverse_k2_odd(self) -> np.ndarray:
        """``1/|k|²`` of :attr:`k2_odd`, 0 where it vanishes (the mean mode, all-Nyquist modes)."""
        k2 = self.k2_odd
        return np.divide(1.0, k2, out=np.zeros_like(k2), where=k2 > 0)

    @cached_property
    def dealias_mask(self) -> np.ndarray:
        """Boolean 2/3-rule mask: keeps ``|n_a| < (2/3)(N_a/2)`` on every axis."""
        mask = np.ones(self.local_spectral_shape, dtype=bool)
        for a in range(self.ndim):
            n = self.shape[a]
            keep = np.abs(self._mode_numbers(a)) < DEALIAS_FRACTION * (n / 2)
            mask &= self._broadcast(a, keep)
        return mask

    @cached_property
    def rfft_weights(self) -> np.ndarray:
        """Multiplicity of each stored mode in the full spectrum (1 or 2) for Parseval."""
        n = self.shape[-1]
        w = np.full(n // 2 + 1, 2.0)
        w[0] = 1.0
        if n % 2 == 0:
            w[-1] = 1.0
        return self._broadcast(self.ndim - 1, w[self.decomposition.spectral_slices(self.spectral_shape)[-1]])

    @property
    def holds_mean_mode(self) -> bool:
        """Whether this process holds the ``k = 0`` coefficient (always, in a serial run)."""
        return all(s.start == 0 for s in self.decomposition.spectral_slices(self.spectral_shape))

    def max_resolved_wavenumber(self) -> float:
        """Largest ``|k_a|`` kept by the dealias mask, over axes (``≈ N/3`` for ``L = 2π``)."""
        return min(
            2 * np.pi / length * math.ceil(DEALIAS_FRACTION * n / 2 - 1)
            for length, n in zip(self.lengths, self.shape)
        )
