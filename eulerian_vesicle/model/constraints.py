"""The Newton projection onto held constraints, shared by both backends.

A backend that holds its area ``A`` and/or volume ``V`` with Lagrange multipliers
restores them after a step by moving its field along chosen directions ``d_j``::

    field ← field + Σ_j c_j d_j,      J c = −r,      J_ij = ⟨δX_i/δfield, d_j⟩,

with ``r_i = X_i − X0_i`` the residuals of the held functionals ``X_i`` and ``⟨·,·⟩``
the ``L²`` inner product of the box (``docs/conventions.md``).  Which directions and
which inner products, how a field is updated and whether the Jacobian is refreshed at
each iteration (Newton) or kept (chord) are the backend's: the phase field moves along
the variations themselves (``d = X'``, ``J`` their Gram matrix), the level set along a
uniform normal displacement (volume) and a curvature motion (area), with a chord
iteration.  What the two share, and what lives here: the residual and its test, and
the small solve.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

__all__ = ["held_residual", "newton_coefficients", "HELD_ORDER"]

#: The order of the held constraints in a residual and in a Jacobian's rows.
HELD_ORDER = ("volume", "area")


def held_residual(
    holds: Sequence[str],
    values: Mapping[str, float],
    targets: Mapping[str, float],
    scales: Mapping[str, float],
    tolerance: float,
) -> np.ndarray | None:
    """Return ``r = X − X0`` of the held constraints, or ``None`` when every one holds.

    Parameters
    ----------
    holds : sequence of str
        The held constraints, names of :data:`HELD_ORDER`, in the order of ``r``.
    values, targets : mapping str → float
        ``X`` and ``X0`` by name (the backend's own functionals: length² or length³).
    scales : mapping str → float
        The size against which a residual is judged (``|X0|``, or larger where ``X0``
        may vanish, as the phase field's ``V = ∫φ`` does).
    tolerance : float
        A constraint holds when ``|X − X0| ≤ tolerance · scale``.
    """
    residual = np.array([values[w] - targets[w] for w in holds], dtype=float)
    if all(abs(r) <= tolerance * scales[w] for r, w in zip(residual, holds)):
        return None
    return residual


def newton_coefficients(jacobian: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """Return ``c`` solving ``J c = −r`` (one row per held constraint).

    A singular ``J`` (directions that do not change the held functionals, for example
    an interface that has left the grid) raises :class:`numpy.linalg.LinAlgError`.
    """
    return np.linalg.solve(np.atleast_2d(np.asarray(jacobian, dtype=float)),
                           -np.asarray(residual, dtype=float))
