"""An outflow zone: the paper's Dirichlet boundary in one direction, on a periodic box.

The paper's scene (§3) is periodic in x and y with "a Dirichlet boundary condition along
the z direction which is compatible with the initial velocity": the jet keeps entering
at ``z = −L/2`` and leaves at ``z = L/2``, and whatever the jet pushes against that
boundary leaves with it.  A spectral code is periodic in every direction; the standard
way to impose such a condition on it is a *fringe* (sponge) zone at the periodic seam
(Spalart 1988; Nordström, Nordin & Henningson, SIAM J. Sci. Comput. 20, 1999):

* the fluid is forced towards the boundary flow, ``f_zone = −λ_u w (u − u_b)``, with
  ``u_b`` the scene's initial flow (for the jet, exactly the Dirichlet data);
* the interface is relaxed towards the exterior, ``ind ← ind_ext + (ind − ind_ext) e^{−λ_i w Δt}``
  (split after each step and integrated exactly; the backend's ``absorb``);
* the membrane force is switched off inside the zone (``(1 − w) f``): the zone is
  outside the physical domain.

``w`` is a C∞ window, 1 at the seam plane ``|x_a| = L_a/2`` and 0 beyond the zone's
``width`` (Nordström's smooth step).  Nothing the zone does is hidden from the energy
ledger: its power on the fluid, ``P_zone = ∫ (f_applied − f_membrane)·u``, and the
interface energy each absorption removes are columns of their own
(:mod:`.energy`).

Numerical choices (named, scene keys of ``[outflow]``): ``width`` (a length; default
0.6, about five cells at 64³), ``velocity_rate`` ``λ_u`` (1/time; explicit, so the
step obeys ``λ_u Δt ≤`` :data:`VELOCITY_RATE_STEP_LIMIT` in the ETD3 step; the
energy-stable coupled step relaxes exactly and has no bound), ``interface_rate`` ``λ_i``
(1/time; exact, no step bound).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..numerics.buffers import RecyclingPool, prefaulted_empty
from ..numerics.grid import Grid

__all__ = ["OutflowZone", "smooth_step", "seam_window", "VELOCITY_RATE_STEP_LIMIT", "AXES"]

#: The explicit zone force is a damping term in the fluid's Adams–Bashforth-type ETD3
#: step, stable on the negative real axis up to ``λ Δt = 6/11``; 0.5 leaves a margin.
VELOCITY_RATE_STEP_LIMIT = 0.5
AXES = ("x", "y", "z")


def smooth_step(s: np.ndarray) -> np.ndarray:
    """Nordström's C∞ step: 0 for ``s ≤ 0``, 1 for ``s ≥ 1``, ``1/(1 + exp(1/(s − 1) + 1/s))`` between."""
    s = np.asarray(s, dtype=float)
    out = np.where(s >= 1.0, 1.0, 0.0)
    inner = (s > 0.0) & (s < 1.0)
    si = s[inner]
    with np.errstate(over="ignore"):
        out[inner] = 1.0 / (1.0 + np.exp(1.0 / (si - 1.0) + 1.0 / si))
    return out


def seam_window(grid: Grid, axis: int, width: float) -> np.ndarray:
    """Return the window ``w`` on the nodes (broadcast shape along ``axis``).

    ``w`` is 1 on the seam plane ``|x_a| = L_a/2``, falling smoothly to 0 at depth
    ``width`` into the box.
    """
    x = grid.coords[axis]
    depth = 0.5 * grid.lengths[axis] - np.abs(x)
    return 1.0 - smooth_step(depth / width)


@dataclass(frozen=True)
class OutflowZone:
    """The zone of one scene: window, rates and the boundary flow.

    Attributes
    ----------
    window : array
        ``w`` (broadcastable to the grid).
    velocity_rate, interface_rate : float
        ``λ_u`` and ``λ_i`` (1/time).
    boundary_velocity : (3, *shape) array or None
        ``u_b`` (None: the fluid is not forced, only the interface absorbed).
    """

    window: np.ndarray
    velocity_rate: float
    interface_rate: float
    boundary_velocity: np.ndarray | None
    #: The applied force's arrays, by shape: recycled once the fluid has dropped them
    #: (a fresh 3-vector field, first written by the compiled pass's threads, costs
    #: page faults that dwarf the pass: ``numerics/buffers.py``).
    _pools: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def build(cls, grid: Grid, axis: str, width: float, velocity_rate: float, interface_rate: float,
              boundary_velocity: np.ndarray | None) -> "OutflowZone":
        """Build the zone along the seam of ``axis`` (``'x'``, ``'y'`` or ``'z'``).

        ``width`` is the window's depth into the box, in ``(0, L/4]``; the rates
        ``velocity_rate`` (``λ_u``) and ``interface_rate`` (``λ_i``), in 1/time, must be
        ``>= 0``; ``boundary_velocity`` is ``u_b`` (``None``: the fluid is not forced).
        """
        if axis not in AXES[: grid.ndim]:
            raise ValueError(f"outflow axis {axis!r} is not one of {', '.join(AXES[: grid.ndim])}")
        a = AXES.index(axis)
        if not 0.0 < width <= 0.25 * grid.lengths[a]:
            raise ValueError(f"outflow width {width!r} must be in (0, L/4 = {0.25 * grid.lengths[a]:g}]")
        if velocity_rate < 0 or interface_rate < 0:
            raise ValueError(f"outflow rates must be >= 0, got {velocity_rate!r}, {interface_rate!r}")
        ub = None if boundary_velocity is None else np.array(boundary_velocity, dtype=float)
        return cls(seam_window(grid, a, width), float(velocity_rate), float(interface_rate), ub)

    def applied_force(self, membrane_force: np.ndarray | None, velocity: np.ndarray | None,
                      relax_over: float | None = None) -> np.ndarray | None:
        """``(1 − w) f_membrane − λ_u w (u − u_b)``: what the fluid receives.

        ``relax_over = Δt`` replaces the rate ``λ_u w`` by ``(1 − e^{−λ_u w Δt})/Δt``:
        a forward-Euler step with it relaxes ``u − u_b`` exactly (by ``e^{−λ_u w Δt}``)
        and is stable at every ``Δt`` (the energy-stable coupled step's first-order
        fluid step; the ETD3 step extrapolates the force and keeps the rate and
        :meth:`max_stable_dt`).
        """
        forced = velocity is not None and self.velocity_rate > 0
        if not forced:
            return None if membrane_force is None else (1.0 - self.window) * membrane_force
        if relax_over is None:
            rate = self.velocity_rate * self.window
        else:
            rate = -np.expm1(-self.velocity_rate * relax_over * self.window) / relax_over
        u = np.asarray(velocity, dtype=float)
        grid_shape = u.shape[1:]
        has_f = membrane_force is not None
        f = np.asarray(membrane_force, dtype=float) if has_f else u
        if f.shape != u.shape or u.shape[0] != 3 or u.ndim != 4:
            raise ValueError(f"outflow zone: force {f.shape} and velocity {u.shape} must be (3, *grid)")
        ub = self.boundary_velocity
        pool = self._pools.get(u.shape)
        if pool is None:
            pool = self._pools[u.shape] = RecyclingPool(lambda: prefaulted_empty(u.shape), limit=4)
        out = pool.take()
        from . import fluid_kernels as kernels

        keep = np.broadcast_to(1.0 - self.window, grid_shape)
        kernels.zone_force(f, has_f, u, u if ub is None else ub, ub is not None, keep,
                           np.broadcast_to(rate, grid_shape), out)
        return out

    def retention(self, dt: float) -> np.ndarray:
        """``e^{−λ_i w Δt}``: the fraction of ``ind − ind_ext`` a step keeps."""
        return np.exp(-self.interface_rate * dt * self.window)

    def max_stable_dt(self, relaxed: bool = False) -> float:
        """Return ``VELOCITY_RATE_STEP_LIMIT / λ_u`` (the explicit zone force in the ETD3 step).

        ``inf`` for the exactly relaxing rate of ``applied_force(..., relax_over=Δt)``.
        """
        if relaxed or self.velocity_rate <= 0:
            return float("inf")
        return VELOCITY_RATE_STEP_LIMIT / self.velocity_rate

