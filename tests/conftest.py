"""Shared fixtures: grids and FFTs planned cheaply (FFTW_ESTIMATE) for fast tests."""

import numpy as np
import pytest

from eulerian_vesicle.numerics.fft import make_transform
from eulerian_vesicle.numerics.grid import Grid


@pytest.fixture(scope="session")
def transform_factory():
    cache = {}

    def make(shape, backend="pyfftw"):
        key = (tuple(shape), backend)
        if key not in cache:
            kw = {"planner_effort": "FFTW_ESTIMATE"} if backend == "pyfftw" else {}
            cache[key] = make_transform(tuple(shape), backend=backend, threads=1, **kw)
        return cache[key]

    return make


@pytest.fixture
def rng():
    return np.random.default_rng(20091215)


def random_smooth(grid: Grid, transform, rng, kmax=4, batch=()):
    """Return a random real field with modes ``|n_a| <= kmax`` only (band-limited)."""
    spec = rng.standard_normal(batch + grid.spectral_shape) + 1j * rng.standard_normal(
        batch + grid.spectral_shape
    )
    keep = np.ones(grid.spectral_shape, dtype=bool)
    for a in range(grid.ndim):
        keep &= np.abs(grid.k_full[a] * grid.lengths[a] / (2 * np.pi)) <= kmax
    # A real field's half spectrum must be Hermitian on the k_last = 0 plane: going
    # through physical space enforces it.
    return transform.backward(spec * keep)
