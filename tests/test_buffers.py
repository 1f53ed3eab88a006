"""The recycling pool never hands out an array that anything still refers to."""

import numpy as np
import pytest

from eulerian_vesicle.model.fluid import NavierStokes
from eulerian_vesicle.numerics.buffers import RecyclingPool
from eulerian_vesicle.numerics.fft import make_transform
from eulerian_vesicle.numerics.grid import Grid


def _allocators():
    T = make_transform((8, 8, 8), threads=1, planner_effort="FFTW_ESTIMATE")
    return {
        "numpy": lambda: np.empty((3, 8, 8, 8)),
        "aligned": lambda: T.empty_spectral((3,)),  # a view of an over-allocated buffer
    }


@pytest.mark.parametrize("kind", ["numpy", "aligned"])
def test_pool_reuses_only_unreferenced_arrays(kind):
    pool = RecyclingPool(_allocators()[kind])
    a = pool.take()
    b = pool.take()
    assert b is not a  # a is held
    ida = id(a)
    del b
    assert pool.take() is not None and pool.reused == 1  # b came back
    holders = {
        "view": lambda x: x[1],
        "view of a view": lambda x: x.reshape(-1)[::2],
        "memoryview": lambda x: memoryview(x),
        "asarray": lambda x: np.asarray(x),
        "in a tuple": lambda x: (x,),
    }
    for name, hold in holders.items():
        a = next(x for x in pool._arrays if id(x) == ida)
        held = hold(a)
        del a
        got = [pool.take() for _ in range(3)]
        assert all(id(g) != ida for g in got), f"reused an array still referenced through a {name}"
        del got, held
    # once nothing holds it, it is reused
    got = [pool.take() for _ in range(len(pool))]
    assert any(id(g) == ida for g in got)


def test_pool_limit_bounds_what_it_keeps():
    pool = RecyclingPool(lambda: np.empty(4), limit=2)
    held = [pool.take() for _ in range(5)]
    assert len(pool) == 2 and pool.allocated == 5
    with pytest.raises(ValueError, match="limit"):
        RecyclingPool(lambda: np.empty(1), limit=-1)
    del held


def test_fluid_never_overwrites_a_state_someone_keeps():
    grid = Grid.cube(16)
    T = make_transform(grid.shape, threads=1, planner_effort="FFTW_ESTIMATE")
    x, y, z = grid.coords
    u0 = np.stack(
        np.broadcast_arrays(np.sin(x) * np.cos(y), -np.cos(x) * np.sin(y), np.sin(z) * 0 + np.cos(x))
    )
    fluid = NavierStokes(grid, T, viscosity=0.1)
    state = fluid.initial_state(u0)
    kept = []
    for _ in range(12):
        state, _ = fluid.step(state, None, 1e-2)
        kept.append((state, state.u_hat.copy(), state.u.copy(), state.u[0, 0].copy()))
        velocity_view = state.u[0, 0]  # a view outlives its state below
    for s, uh, u, _ in kept:
        assert np.array_equal(s.u_hat, uh) and np.array_equal(s.u, u)
    # drop the states but keep one view: its memory must not be recycled
    last = kept[-1][3]
    del kept, s
    for _ in range(12):
        state, _ = fluid.step(state, None, 1e-2)
    assert np.array_equal(velocity_view, last)
    assert fluid._spectral_pool.reused > 0  # dropped levels were recycled


def test_recycling_transform_reuses_dropped_arrays_and_transforms_exactly():
    """Outputs equal the plain transform's; memory comes back only once nothing refers to it."""
    from eulerian_vesicle.numerics.fft import RecyclingTransform

    plain = make_transform((8, 8, 8), threads=1, planner_effort="FFTW_ESTIMATE")
    T = RecyclingTransform(plain)
    rng = np.random.default_rng(0)
    f = rng.standard_normal((3, 8, 8, 8))
    f_hat = T.forward(f)
    np.testing.assert_allclose(f_hat, np.fft.rfftn(f, axes=(1, 2, 3)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(T.backward(f_hat), f, rtol=0, atol=1e-14)
    address = f_hat.ctypes.data
    kept = f_hat[1]  # a view keeps the memory
    del f_hat
    assert T.forward(f).ctypes.data != address
    del kept
    assert T.forward(f).ctypes.data == address  # dropped (the result above too): reused
    assert T.real_shape == plain.real_shape and T.threads == plain.threads  # the rest is delegated
    a = T.empty_real()
    assert a.shape == (8, 8, 8) and T.empty_real().ctypes.data != a.ctypes.data


def test_scratch_pool_reuses_a_dropped_buffer_never_a_held_one():
    from eulerian_vesicle.numerics.buffers import SCRATCH_GROWTH, ScratchPool

    pool = ScratchPool(float, limit=2)
    a = pool.take((10, 6))
    a[:] = 1.0
    assert a.shape == (10, 6) and a.flags.c_contiguous and len(pool) == 1
    b = pool.take((4, 3))  # a is held: a second buffer
    assert len(pool) == 2 and not np.shares_memory(a, b)
    c = pool.take((2,))  # both held, the limit reached: fresh and untracked
    assert len(pool) == 2 and not np.shares_memory(c, a) and not np.shares_memory(c, b)
    id_a = id(a.base)  # not a.base itself: holding it would keep the buffer taken
    del a
    d = pool.take((8, 6))  # a's buffer is free again and large enough
    assert id(d.base) == id_a and pool.reused == 1
    held = d[::2]  # a view keeps the buffer taken
    del d
    e = pool.take((8, 6))
    assert not np.shares_memory(e, held)
    del e, held, b, c
    big = pool.take((100,))  # nothing fits: an idle buffer is replaced by a larger one
    assert len(pool) == 2 and max(x.size for x in pool._arrays) == int(SCRATCH_GROWTH * 100)
    assert big.shape == (100,)


def test_cell_polynomials_of_a_kept_measurement_are_not_overwritten():
    """A ``CellPolynomials`` that is kept alive keeps its coefficients through later ones."""
    from eulerian_vesicle.analysis.interpolation import CellPolynomials

    rng = np.random.default_rng(3)
    f1, f2 = rng.standard_normal((2, 12, 12, 12))
    cells = np.array([[0, 0, 0], [3, 4, 5], [11, 11, 11]])
    kept = CellPolynomials(f1, 0.5, np.zeros(3), cells)
    before = kept.coef.copy()
    for _ in range(3):
        CellPolynomials(f2, 0.5, np.zeros(3), cells)
    np.testing.assert_array_equal(kept.coef, before)
    fresh = CellPolynomials(f1, 0.5, np.zeros(3), cells)
    np.testing.assert_array_equal(fresh.coef, before)
