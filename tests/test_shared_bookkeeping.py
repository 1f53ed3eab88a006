"""The bookkeeping both backends and the fluid share, held once: penalties, Courant numbers, ETD history.

Each check compares with something written independently here: the classical
Adams–Bashforth weights, a central difference of the penalty energy, a Courant number
counted by hand, and a round trip through a checkpoint archive.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eulerian_vesicle.model.backend import ConstraintSpec, MembranePhysics
from eulerian_vesicle.numerics.timestepping import (
    ExponentialIntegrator,
    advective_bound,
    advective_rate,
    history_from_arrays,
    history_to_arrays,
)
from eulerian_vesicle.storage import load_checkpoint, save_checkpoint


@pytest.mark.parametrize("value", [0.7, 1.0, 1.3])
def test_penalty_slope_is_the_derivative_of_its_energy(value):
    spec = ConstraintSpec(mode="penalty", target=None, stiffness=250.0)
    h = 1e-6
    fd = (spec.penalty_energy(value + h, 1.0) - spec.penalty_energy(value - h, 1.0)) / (2 * h)
    assert spec.penalty_slope(value, 1.0) == pytest.approx(fd, rel=1e-7, abs=1e-9)
    assert spec.penalty_energy(value, 1.0) == pytest.approx(125.0 * (value - 1.0) ** 2, rel=1e-15)


def test_only_penalties_have_an_energy_and_a_slope():
    for mode in ("multipliers", "off"):
        spec = ConstraintSpec(mode=mode, stiffness=10.0)
        assert spec.penalty_energy(2.0, 1.0) == 0.0 and spec.penalty_slope(2.0, 1.0) == 0.0
    physics = MembranePhysics(area=ConstraintSpec("penalty", None, 4.0), volume=ConstraintSpec("multipliers"))
    assert physics.penalty_terms(3.0, 5.0, 2.0, 1.0) == {"area_penalty": 2.0}
    assert physics.penalty_energy(3.0, 5.0, 2.0, 1.0) == 2.0


def test_no_target_holds_the_initial_value():
    assert ConstraintSpec("multipliers").target_or(4.2) == 4.2
    assert ConstraintSpec("multipliers", target=3.0).target_or(4.2) == 3.0


def test_courant_number_by_hand():
    spacing = (0.1, 0.2, 0.05)
    u = np.zeros((3, 4, 4, 4))
    u[0, 1, 2, 3] = -2.0  # 2/0.1 = 20
    u[1, 0, 0, 0] = 3.0  # 3/0.2 = 15
    u[2, 3, 3, 3] = 0.5  # 0.5/0.05 = 10
    assert advective_rate(u, spacing) == pytest.approx(20.0)
    assert advective_rate(u, spacing, "sum") == pytest.approx(45.0)
    assert advective_bound(u, spacing, 0.2) == pytest.approx(0.01)
    assert advective_bound(np.zeros_like(u), spacing, 0.2) == math.inf
    with pytest.raises(ValueError, match="Courant form"):
        advective_rate(u, spacing, "l2")


def test_zero_symbol_combination_is_adams_bashforth():
    """ETD3 of a zero symbol at a fixed step is AB3: weights (23, −16, 5)/12 · h.

    See Hairer, Nørsett & Wanner.
    """
    integ = ExponentialIntegrator(np.zeros(1), scheme="etd3")
    h = 0.01
    n0, n1, n2 = (np.array([v]) for v in (1.0, 10.0, 100.0))
    history = integ.push(integ.push((), n2, h), n1, h)
    assert [dt for _, dt in history] == [h, h]
    got = integ.combine(n0, history, h)[0]
    assert got == pytest.approx(h * (23 * 1.0 - 16 * 10.0 + 5 * 100.0) / 12, rel=1e-12)
    # AB2 while the scheme starts (one earlier term): (3, −1)/2 · h
    assert integ.combine(n0, history[:1], h)[0] == pytest.approx(h * (3 * 1.0 - 10.0) / 2, rel=1e-12)
    # advance is E y + the combination (E = 1 for a zero symbol)
    assert integ.advance(np.array([2.0]), n0, history, h)[0] == pytest.approx(2.0 + got, rel=1e-14)
    # the same weights as numbers, for a caller's own pass
    ab3 = (23 * h / 12, -16 * h / 12, 5 * h / 12)
    assert integ.constant_weights(h, history) == pytest.approx(ab3, rel=1e-12)
    assert integ.constant_weights(h, history[:1]) == pytest.approx((1.5 * h, -0.5 * h), rel=1e-12)
    with pytest.raises(ValueError, match="constant symbol"):
        ExponentialIntegrator(np.array([0.0, -1.0]), scheme="etd3").constant_weights(h, history)


def test_history_round_trips_through_a_checkpoint(tmp_path):
    rng = np.random.default_rng(3)
    history = ((rng.normal(size=(2, 3)) + 1j, 0.01), (rng.normal(size=(2, 3)) + 0j, 0.02))
    arrays = {**history_to_arrays(history), **history_to_arrays((), "transport")}
    save_checkpoint(tmp_path / "c.npz", {"kind": "test"}, arrays)
    _, back = load_checkpoint(tmp_path / "c.npz")
    restored = history_from_arrays(back)
    assert len(restored) == 2
    for (a, ha), (b, hb) in zip(history, restored):
        assert ha == hb and np.array_equal(a, b)
    assert history_from_arrays(back, "transport") == ()
    assert history_from_arrays({}, "absent") == ()


def test_newton_projection_closes_linear_constraints_in_one_step():
    """One Newton step closes two linear functionals X_i(x) = ⟨a_i, x⟩ exactly (to round-off).

    Two linear functionals X_i(x) = ⟨a_i, x⟩: one Newton step along any independent
    directions lands on the targets exactly (to round-off).
    """
    from eulerian_vesicle.model.constraints import held_residual, newton_coefficients

    rng = np.random.default_rng(7)
    a = {"volume": rng.normal(size=50), "area": rng.normal(size=50)}
    d = [rng.normal(size=50), rng.normal(size=50)]
    x = rng.normal(size=50)
    targets = {"volume": 1.5, "area": -0.5}
    scales = {"volume": 1.5, "area": 0.5}
    holds = ("volume", "area")
    values = {w: float(a[w] @ x) for w in holds}
    r = held_residual(holds, values, targets, scales, 1e-12)
    assert r is not None and r.shape == (2,)
    jac = [[float(a[i] @ dj) for dj in d] for i in holds]
    c = newton_coefficients(jac, r)
    x = x + c[0] * d[0] + c[1] * d[1]
    values = {w: float(a[w] @ x) for w in holds}
    assert held_residual(holds, values, targets, scales, 1e-12) is None
    # one held constraint: a 1×1 system
    r1 = held_residual(("area",), {"area": 2.0}, targets, scales, 1e-12)
    assert newton_coefficients([[4.0]], r1)[0] == pytest.approx(-(2.0 + 0.5) / 4.0)
