"""Grid, FFT and spectral operators: exact on trigonometric fields, spectrally convergent on smooth ones.

Spectrally convergent on smooth non-trigonometric periodic fields.
"""

import math

import numpy as np
import pytest

from eulerian_vesicle.numerics import spectral as sp
from eulerian_vesicle.numerics.fft import FFTWTransform, Transform, make_transform
from eulerian_vesicle.numerics.grid import Grid

from .conftest import random_smooth

GRIDS = [
    Grid.cube(16),
    Grid((16, 24, 12), (2 * math.pi, 4 * math.pi, math.pi)),
    Grid((15, 16, 9), (2.0, 3.0, 1.5)),  # odd sizes: no Nyquist mode on two axes
    Grid.cube(32, ndim=2),
]


def _trig_field(grid):
    """Return ``f = Π sin(m_a x_a + a)`` and its exact gradient and Laplacian.

    ``f`` has the lowest nonzero mode per axis.
    """
    k = [2 * math.pi / length for length in grid.lengths]
    phases = [0.3 * (a + 1) for a in range(grid.ndim)]
    parts = [np.sin(k[a] * grid.coords[a] + phases[a]) for a in range(grid.ndim)]
    dparts = [k[a] * np.cos(k[a] * grid.coords[a] + phases[a]) for a in range(grid.ndim)]
    f = np.ones(grid.shape)
    for p in parts:
        f = f * p
    grad = []
    for a in range(grid.ndim):
        g = np.ones(grid.shape)
        for b in range(grid.ndim):
            g = g * (dparts[b] if a == b else parts[b])
        grad.append(g)
    lap = -sum(kk**2 for kk in k) * f
    return f, np.stack(grad), lap


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: "x".join(map(str, g.shape)))
def test_operators_exact_on_trigonometric_fields(grid, transform_factory):
    T = transform_factory(grid.shape)
    f, grad, lap = _trig_field(grid)
    f_hat = T.forward(f)
    scale = np.abs(grad).max()
    assert np.abs(T.backward(f_hat) - f).max() < 1e-14
    assert np.abs(T.backward(sp.gradient(grid, f_hat)) - grad).max() < 1e-13 * scale
    assert np.abs(T.backward(sp.laplacian(grid, f_hat)) - lap).max() < 1e-13 * np.abs(lap).max()
    assert np.abs(T.backward(sp.divergence(grid, T.forward(grad))) - lap).max() < 1e-13 * np.abs(lap).max()
    # Δ⁻¹ inverts Δ on zero-mean fields
    assert np.abs(T.backward(sp.inverse_laplacian(grid, T.forward(lap))) - f).max() < 1e-13
    # ∫ f² = |Ω|/2^d for a product of shifted sines, by quadrature and by Parseval
    exact = grid.volume / 2**grid.ndim
    assert sp.inner(grid, f, f) == pytest.approx(exact, rel=1e-13)
    assert sp.spectral_inner(grid, f_hat, f_hat) == pytest.approx(exact, rel=1e-13)
    assert abs(sp.integral(grid, f)) < 1e-13 * grid.volume
    assert sp.spectral_integral(grid, T.forward(f + 2.5)) == pytest.approx(2.5 * grid.volume, rel=1e-14)


def test_curl_of_gradient_vanishes_and_curl_is_exact(transform_factory):
    grid = Grid.cube(16)
    T = transform_factory(grid.shape)
    x, y, z = grid.coords
    # v = (sin y, sin z, sin x) ⇒ ∇×v = (−cos z, −cos x, −cos y)
    v = np.stack(np.broadcast_arrays(np.sin(y) + 0 * x, np.sin(z) + 0 * y, np.sin(x) + 0 * z))
    curl = T.backward(sp.curl(grid, T.forward(v)))
    exact = -np.stack(np.broadcast_arrays(np.cos(z) + 0 * x, np.cos(x) + 0 * y, np.cos(y) + 0 * z))
    assert np.abs(curl - exact).max() < 1e-14
    f_hat = T.forward(np.exp(np.sin(x) * np.cos(y) + np.sin(z)))
    assert np.abs(sp.curl(grid, sp.gradient(grid, f_hat))).max() < 1e-12 * np.abs(f_hat).max()


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: "x".join(map(str, g.shape)))
def test_leray_projection(grid, transform_factory, rng):
    T = transform_factory(grid.shape)
    v = rng.standard_normal((grid.ndim, *grid.shape))
    v_hat = T.forward(v)
    p_hat = sp.leray_project(grid, v_hat)
    scale = np.abs(v_hat).max()
    assert (
        np.abs(sp.divergence(grid, p_hat)).max()
        < 1e-13 * scale * max(map(max, ([abs(k).max() for k in grid.k],)))
    )
    assert np.abs(sp.leray_project(grid, p_hat) - p_hat).max() < 1e-13 * scale  # idempotent
    # annihilates gradients (of band-limited fields, Nyquist excluded)
    f_hat = T.forward(random_smooth(grid, T, rng, kmax=3))
    assert np.abs(sp.leray_project(grid, sp.gradient(grid, f_hat))).max() < 1e-12 * np.abs(f_hat).max()
    # orthogonal: ∫ P v · (v − P v) = 0
    q = T.backward(p_hat)
    assert abs(sp.inner(grid, q, v - q)) < 1e-12 * sp.inner(grid, v, v)
    # in place gives the same
    w_hat = v_hat.copy()
    sp.leray_project(grid, w_hat, out=w_hat)
    assert np.array_equal(w_hat, p_hat)


@pytest.mark.parametrize("backend", ["pyfftw", "scipy"])
@pytest.mark.parametrize("shape", [(16, 16, 16), (12, 10, 9), (32, 30)])
def test_transforms_match_numpy(backend, shape, rng):
    T = make_transform(
        shape,
        backend=backend,
        threads=2,
        **({"planner_effort": "FFTW_ESTIMATE"} if backend == "pyfftw" else {}),
    )
    assert isinstance(T, Transform)
    assert T.spectral_shape == shape[:-1] + (shape[-1] // 2 + 1,)
    for batch in [(), (3,)]:
        a = rng.standard_normal(batch + shape)
        a_copy = a.copy()
        ref = np.fft.rfftn(a, axes=tuple(range(-len(shape), 0)))
        a_hat = T.forward(a)
        assert np.array_equal(a, a_copy)
        assert np.abs(a_hat - ref).max() < 1e-12 * np.abs(ref).max()
        h_copy = a_hat.copy()
        back = T.backward(a_hat)
        assert np.array_equal(a_hat, h_copy), "backward must not destroy its input by default"
        assert np.abs(back - a).max() < 1e-13 * np.abs(a).max()
        # the aligned, in-place paths give the same answer
        out_r = T.empty_real(batch)
        out_c = T.empty_spectral(batch)
        T.forward(a, out=out_c)
        assert np.abs(out_c - ref).max() < 1e-12 * np.abs(ref).max()
        T.backward(out_c, out=out_r, overwrite_input=True)
        assert np.abs(out_r - a).max() < 1e-13 * np.abs(a).max()


@pytest.mark.parametrize("batch", [(3,), (2, 3)])
def test_looped_and_batched_plans_agree(batch, rng):
    """Vector fields go through one batched plan or component by component: both are the same transform.

    Component by component is the multithreaded default.
    """
    shape = (12, 10, 8)
    a = rng.standard_normal(batch + shape)
    ref = np.fft.rfftn(a, axes=(-3, -2, -1))
    results = []
    for loop in (False, True):
        T = FFTWTransform(shape, threads=2, planner_effort="FFTW_ESTIMATE", loop_batches=loop)
        assert T.loop_batches is loop
        a_hat = T.forward(a)
        assert np.abs(a_hat - ref).max() < 1e-12 * np.abs(ref).max()
        back = T.backward(a_hat.copy(), overwrite_input=True)
        assert np.abs(back - a).max() < 1e-13 * np.abs(a).max()
        results.append((a_hat, back))
    assert np.abs(results[0][0] - results[1][0]).max() < 1e-12 * np.abs(ref).max()
    assert FFTWTransform(shape, threads=1, planner_effort="FFTW_ESTIMATE").loop_batches is False


def test_plans_are_built_once(rng):
    T = FFTWTransform((16, 16, 16), threads=1, planner_effort="FFTW_ESTIMATE")
    a = rng.standard_normal((16, 16, 16))
    for _ in range(5):
        T.backward(T.forward(a))
    assert T.plan_count == 2
    T.forward(rng.standard_normal((3, 16, 16, 16)))
    assert T.plan_count == 3


def test_bad_transform_arguments():
    with pytest.raises(ValueError, match="fft backend 'cufft' is not one of pyfftw, scipy"):
        make_transform((8, 8, 8), backend="cufft")
    with pytest.raises(ValueError, match="planner_effort"):
        FFTWTransform((8, 8, 8), planner_effort="FAST")
    T = FFTWTransform((8, 8, 8), threads=1, planner_effort="FFTW_ESTIMATE")
    with pytest.raises(ValueError, match="expected"):
        T.forward(np.zeros((8, 8, 9)))


def test_bad_grids():
    with pytest.raises(ValueError, match="N >= 4"):
        Grid((2, 8, 8), (1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="one entry per axis"):
        Grid((8, 8, 8), (1.0, 1.0))
    with pytest.raises(ValueError, match="positive"):
        Grid((8, 8, 8), (1.0, -1.0, 1.0))


def test_dealias_mask_follows_two_thirds_rule():
    grid = Grid.cube(24)
    kept = np.unique(
        np.abs(np.round(grid.k_full[0].ravel() * grid.lengths[0] / (2 * np.pi)))[grid.dealias_mask[:, 0, 0]]
    )
    assert kept.max() == 7  # |n| < 8 = (2/3)(24/2)
    # a product of two fields band-limited to the mask has no alias inside the mask
    T = make_transform(grid.shape, threads=1, planner_effort="FFTW_ESTIMATE")
    x, y, z = grid.coords
    f = np.cos(7 * x) + 0 * y + 0 * z
    prod_hat = T.forward(f * f) * grid.dealias_mask  # cos² = (1 + cos 14x)/2; 14 aliases to −10
    assert np.abs(T.backward(prod_hat) - 0.5).max() < 1e-14


def test_spectral_convergence_on_smooth_periodic_field(transform_factory):
    """Derivative errors must fall exponentially in ``N`` on ``f = exp(sin x + cos 2y + sin z cos x)``.

    ``f`` is smooth and periodic but not a finite trigonometric polynomial.
    """
    errs = {}
    for n in (8, 16, 24, 32, 40, 48):
        grid = Grid.cube(n)
        T = transform_factory(grid.shape)
        x, y, z = grid.coords
        s = np.sin(x) + np.cos(2 * y) + np.sin(z) * np.cos(x)
        f = np.exp(s)
        dfdx = (np.cos(x) - np.sin(z) * np.sin(x)) * f
        lap_s = -np.sin(x) - 4 * np.cos(2 * y) - 2 * np.sin(z) * np.cos(x)
        grad_s_sq = (
            (np.cos(x) - np.sin(z) * np.sin(x)) ** 2 + 4 * np.sin(2 * y) ** 2 + (np.cos(z) * np.cos(x)) ** 2
        )
        lap = (lap_s + grad_s_sq) * f
        f_hat = T.forward(f)
        e_grad = np.abs(T.backward(sp.gradient(grid, f_hat))[0] - dfdx).max() / np.abs(dfdx).max()
        e_lap = np.abs(T.backward(sp.laplacian(grid, f_hat)) - lap).max() / np.abs(lap).max()
        errs[n] = max(e_grad, e_lap)
    print("spectral convergence, max relative error of ∂x and Δ:", errs)
    assert errs[48] < 1e-11
    # Faster than any power of N: an algebraic error C N^-p gains (1 + 8/N)^p per +8
    # nodes, a factor that *shrinks* with N; here the gain grows until round-off.
    gains = [errs[n] / errs[n + 8] for n in (8, 16, 24, 32)]
    assert all(g > 40 for g in gains), gains
    assert all(b > a for a, b in zip(gains, gains[1:])), gains


def test_fftw_wisdom_is_cached_between_transforms(tmp_path, monkeypatch):
    """A measured plan leaves wisdom on disk; a new transform of the same size loads it.

    The new transform gives the same result; an empty setting turns the cache off.
    """
    cache = tmp_path / "wisdom.json"
    monkeypatch.setenv("EULERIAN_VESICLE_FFTW_WISDOM", str(cache))
    a = np.random.default_rng(1).standard_normal((24, 20, 18))
    T1 = FFTWTransform(a.shape, threads=1, planner_effort="FFTW_MEASURE")
    r1 = T1.forward(a)
    assert cache.exists() and cache.stat().st_size > 0
    import json

    assert json.loads(cache.read_text())["wisdom"]
    T2 = FFTWTransform(a.shape, threads=1, planner_effort="FFTW_MEASURE")
    assert np.abs(T2.forward(a) - r1).max() < 1e-12 * np.abs(r1).max()
    monkeypatch.setenv("EULERIAN_VESICLE_FFTW_WISDOM", "")
    from eulerian_vesicle.numerics.fft import wisdom_path

    assert wisdom_path() is None
