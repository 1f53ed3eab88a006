"""Numerics that know nothing of vesicles: the grid, FFTs, spectral operators, time stepping.

Modules
-------
grid
    The periodic box: shape, spacing, coordinates, wavenumbers.
fft
    :class:`Transform` (pyfftw plans, wisdom, threads) and its numpy fallback.
spectral
    Pure spectral operators (derivatives, Laplacian, Leray projection, dealiasing, inner products).
timestepping
    Exponential time differencing (ETD1–3, ETDRK4), its φ-functions and stability bounds.
buffers
    A pool of recycled work arrays.

Nothing here imports from the rest of the package (``docs/architecture.md``).
"""
