"""The relaxed scalar-auxiliary-variable (SAV) step of the constrained phase-field flow.

The energy ``E(φ) = G_ε(φ) + P(φ)`` (bending plus any penalty) is split as
``E = ½⟨φ, Lφ⟩ + E₁(φ)`` with ``L = σ(ε/c0)(Δ − 2/ε²)²`` (the bulk Hessian of ``G_ε``,
diagonal in Fourier space, positive definite) and the auxiliary scalar
``r = √(E₁(φ) + C)``.  One step from level ``n`` (backward Euler in ``L``, the
transport ``T = u·∇φ`` by Adams–Bashforth weights ``β_j``)::

    φ⁺ − φ = −Σ_j β_j T^{n−j} − γΔt μ,     μ = Lφ⁺ + r⁺ b + Σ_i λ_i a_i,
    r⁺ − r = ½⟨b, φ⁺ − φ⟩,                  b = E₁'(φ)/√(E₁(φ) + C),
    ⟨a_i, φ⁺ − φ⟩ = 0                        (each multiplier-held constraint),
    λ_i = M_i s_i⁺,  s_i⁺ = s_i + ⟨a_i, φ⁺ − φ⟩   (each penalized one, s_i = X_i − X_i⁰),

with ``a_i = V'(φ)`` or ``S_ε'(φ)`` at level ``n``.  A penalty is thus a multiplier with
compliance ``1/M_i`` (the multiple-SAV treatment of Cheng & Shen, SIAM J. Sci. Comput.
40, 2018, with the linearized constraint value as its auxiliary variable): its stiffness
is implicit and sets no step bound, and ``E₁ = G_ε − ½⟨φ, Lφ⟩`` holds the bending alone.
The step is linear in ``(φ⁺, r⁺, λ_i)``: ``φ⁺ = q₀ − r⁺ q_b − Σ λ_i q_i`` with ``q₀ = A⁻¹(φ − Σβ_j T^{n−j})``,
``q_x = γΔt A⁻¹ x`` and ``A = 1 + γΔt L`` (a division per Fourier mode), and the scalars
solve a system of at most 3 × 3 whose entries are Parseval inner products.

Energy (the proof is in ``docs/phasefield.md``): with ``δ = φ⁺ − φ`` and the modified
energy ``Ẽ = ½⟨φ, Lφ⟩ + r² − C + Σ_pen (M_i/2) s_i²``, taking ``⟨·, μ⟩`` of the first
line gives exactly ::

    Ẽ⁺ − Ẽ = −γΔt‖μ‖² − ⟨μ, Σβ_j T^{n−j}⟩ − ½⟨δ, Lδ⟩ − (r⁺ − r)² − Σ_pen (M_i/2)(s_i⁺ − s_i)²

for every ``Δt``: without transport ``Ẽ`` decreases unconditionally.  The relaxation
(Jiang, Zhang & Zhao, J. Comput. Phys. 456, 2022) then moves ``r⁺`` towards
``R⁺ = √(E₁(φ⁺) + C)`` — which makes ``Ẽ⁺ = E(φ⁺)`` — as far as the numerical
dissipation ``½⟨δ, Lδ⟩ + (r⁺ − r)²`` and a fraction ``η`` of the physical one allow, so
the decrease survives and the modified energy equals the true one whenever it can.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eulerian_vesicle.numerics import spectral
from eulerian_vesicle.numerics.grid import Grid

__all__ = ["SAVSolution", "ExchangeRow", "solve_step", "relaxed_auxiliary", "offset_for"]

#: The offset ``C`` of ``r = √(E₁ + C)`` is this many times ``max(½⟨φ,Lφ⟩, |E|, 1)`` at
#: the level it is chosen for (``E₁ ≥ −½⟨φ,Lφ⟩`` because ``E ≥ 0``): ``E₁ + C`` starts at
#: least ``½⟨φ,Lφ⟩`` above zero.
OFFSET_FACTOR = 2.0

#: Re-anchor ``C`` (raise it, keeping ``Ẽ`` unchanged by ``r² ← r² + ΔC``) when
#: ``E₁ + C`` falls below this fraction of ``C``: the square root must stay away from 0.
OFFSET_MARGIN = 0.25


@dataclass(frozen=True)
class SAVSolution:
    """One solved step.

    Attributes
    ----------
    phi_hat : array
        ``φ̂⁺`` before any projection.
    r : float
        ``r⁺`` of the linear system (before relaxation).
    multipliers : tuple of float
        ``λ_i``, in the order of the constraint directions given.
    dissipation : float
        ``γΔt‖μ‖²`` (energy).
    numerical_dissipation : float
        ``½⟨δ, Lδ⟩ + (r⁺ − r)² + Σ (M_i/2)(s_i⁺ − s_i)²`` (energy): what the scheme
        removes beyond the physics.
    exchange : float
        ``⟨μ, Σβ_j T^{n−j}⟩`` (energy): the transport's share, balanced by the fluid
        (with an :class:`ExchangeRow`, ``Q⁺⟨μ, T̂⟩``).
    penalty_energy : float
        ``Σ (M_i/2) s_i⁺²``: the penalties' energy at the linearized constraint values.
    exchange_q : float
        ``Q⁺`` of an :class:`ExchangeRow` (1 without one).
    quadratic : float
        ``½⟨φ⁺, Lφ⁺⟩`` (energy), the SAV split's quadratic part at the new level.
    """

    phi_hat: np.ndarray
    r: float
    multipliers: tuple[float, ...]
    dissipation: float
    numerical_dissipation: float
    exchange: float
    penalty_energy: float = 0.0
    exchange_q: float = 1.0
    quadratic: float = math.nan


@dataclass(frozen=True)
class ExchangeRow:
    """The coupled step's exchange scalar ``Q`` as one more unknown of the solve.

    In the energy-stable coupled step (``docs/coupling.md``) every term whose power
    cancels between fluid and membrane — advection ``u×ω``, the membrane force ``f``
    and the transport ``u·∇φ`` — is multiplied by ``Q⁺``, which obeys ::

        S (Q⁺ − Q) = ⟨μ⁺, T̂⟩ − Δt⟨u⁺, N_Q⟩,   u⁺ = u_a + Q⁺ u_b,

    so that ``E_kin + Ẽ + (S/2) Q²`` decreases at every ``Δt``.  The phase field gives
    ``⟨μ⁺, T̂⟩`` (affine in the unknowns), the fluid the two scalars of its side.

    Attributes
    ----------
    transport_hat : array
        ``T̂ = Δt F[u^n·∇φ^n]`` (φ units): the transport over the step at ``Q = 1``.
    fluid_fixed, fluid_slope : float
        ``Δt⟨u_a, N_Q⟩`` and ``Δt⟨u_b, N_Q⟩ ≥ 0`` (energy): the fluid's side.
    q : float
        ``Q`` at level ``n``.
    scale : float
        ``S > 0`` (energy).
    """

    transport_hat: np.ndarray
    fluid_fixed: float
    fluid_slope: float
    q: float
    scale: float


def offset_for(quadratic: float, energy: float) -> float:
    """Return the offset ``C`` for a level with ``½⟨φ,Lφ⟩ = quadratic`` and ``E = energy``."""
    return OFFSET_FACTOR * max(quadratic, abs(energy), 1.0)


def solve_step(
    grid: Grid,
    phi_hat: np.ndarray,
    transport_hat: np.ndarray | None,
    b_hat: np.ndarray,
    constraint_hats: tuple[np.ndarray, ...],
    symbol: np.ndarray,
    r: float,
    gamma_dt: float,
    compliances: tuple[float, ...] = (),
    offsets: tuple[float, ...] = (),
    exchange: ExchangeRow | None = None,
    out: np.ndarray | None = None,
    b_scale: float | None = None,
) -> SAVSolution:
    """Solve the linear SAV step (module docstring) in Fourier space.

    Parameters
    ----------
    grid : Grid
    phi_hat : array
        ``φ̂`` at level ``n``.
    transport_hat : array or None
        ``F[Σβ_j T^{n−j}]``: the transport over the step (``Δt`` included), or ``None``.
    b_hat : array
        ``F[E₁'(φ)/√(E₁ + C)]``.
    constraint_hats : tuple of arrays
        ``F[a_i]`` for each multiplier-held or penalized constraint (may be empty).
    symbol : array
        ``L(k) ≥ 0`` (energy per length³ per φ²: the units of ``E'' ``).
    r : float
        ``r`` at level ``n``.
    gamma_dt : float
        ``γΔt``.
    compliances, offsets : tuple of float
        Per constraint, ``1/M_i`` and ``s_i = X_i − X_i⁰`` of a penalty, ``(0, 0)`` for a
        multiplier (default: all multipliers).
    exchange : ExchangeRow, optional
        The coupled step's exchange unknown ``Q⁺`` (then ``transport_hat`` must be
        ``None``: the transport is ``Q⁺ T̂``).  Its row, from ``μ⁺ = L φ⁺ + Σ x_j d_j``
        and ``φ⁺ = q₀ − Σ x_j q_j − Q⁺ q_T`` with ``q_T = A⁻¹ T̂``::

            Σ_j x_j (⟨L q_j, T̂⟩ − ⟨d_j, T̂⟩) + Q⁺ (S + ⟨L q_T, T̂⟩ + Δt⟨u_b, N_Q⟩)
                = S Q + ⟨L q₀, T̂⟩ − Δt⟨u_a, N_Q⟩.
    out : array, optional
        Where the compiled path writes ``φ̂⁺`` (e.g. a transform's recycled array).
    b_scale : float, optional
        ``1/R``: then ``b_hat`` holds ``F[E₁'(φ)]`` and the direction is
        ``b̂ = (F[E₁'] − Lφ̂)/R``, formed by the compiled passes as they read it
        (``docs/phasefield.md``).

    Returns
    -------
    SAVSolution
    """
    if exchange is not None and transport_hat is not None:
        raise ValueError("with an exchange row the transport is Q T: give transport_hat=None")
    compliances = compliances or (0.0,) * len(constraint_hats)
    offsets = offsets or (0.0,) * len(constraint_hats)
    arrays = (phi_hat, transport_hat, b_hat, *constraint_hats,
              None if exchange is None else exchange.transport_hat)
    if _compiled_path(symbol, arrays):
        return _solve_compiled(grid, phi_hat, transport_hat, b_hat, tuple(constraint_hats), symbol, r,
                               gamma_dt, tuple(compliances), tuple(offsets), exchange, out, b_scale)
    if b_scale is not None:
        b_hat = b_scale * (b_hat - symbol * phi_hat)
    return _solve_reference(grid, phi_hat, transport_hat, b_hat, tuple(constraint_hats), symbol, r, gamma_dt,
                            tuple(compliances), tuple(offsets), exchange)


def _compiled_path(symbol, arrays) -> bool:
    """Whether the compiled kernels take these arrays (3D, C-contiguous, one shape)."""
    shape = arrays[0].shape
    if (len(shape) != 3 or symbol.shape != shape or symbol.dtype != np.float64
            or not symbol.flags.c_contiguous):
        return False
    return all(a is None or (a.shape == shape and a.dtype == np.complex128 and a.flags.c_contiguous)
               for a in arrays)


def _scalars(grid, x, r, compliances, offsets, n_dirs):
    """``(r⁺ − r)²`` and the penalties' numerical dissipation and energy from the solved ``x``."""
    numerical = (x[0] - r) ** 2
    penalty = 0.0
    for c, s0, xi in zip(compliances, offsets, x[1:n_dirs]):
        if c > 0:  # s⁺ = λ/M = c λ; (M/2) s⁺² and (M/2)(s⁺ − s)²
            numerical += 0.5 * (c * xi - s0) ** 2 / c
            penalty += 0.5 * c * xi * xi
    return numerical, penalty


def _solve_compiled(grid, phi_hat, transport_hat, b_hat, constraint_hats, symbol, r, gamma_dt, compliances,
                    offsets, exchange, out=None, b_scale=None):
    """:func:`solve_step` in two compiled passes (:mod:`phasefield._sav_kernels`)."""
    from . import _sav_kernels as k

    dirs = (b_hat, *constraint_hats)
    m = len(dirs)
    slots = dirs + (phi_hat,) * (3 - m)  # unused slots: any array of the shape
    has_rhs, has_ex = transport_hat is not None, exchange is not None
    t_rhs = transport_hat if has_rhs else phi_hat
    t_ex = exchange.transport_hat if has_ex else phi_hat
    nyquist = grid.shape[-1] % 2 == 0
    acc = np.empty((phi_hat.shape[0], k.SUM_SLOTS))
    scale_b = 0.0 if b_scale is None else float(b_scale)
    k.sums(phi_hat, t_rhs, t_ex, *slots, has_rhs, has_ex, symbol, float(gamma_dt), scale_b, nyquist, acc)
    tot = grid.decomposition.sum(acc.sum(axis=0)) * (grid.volume / grid.size**2)
    n = m + (1 if has_ex else 0)

    def a(row, col):  # column m is q_T, which the kernel keeps in slot 3
        return tot[k.A_SLOT + 4 * row + (col if col < m else k.TRANSPORT_COLUMN)]

    matrix = np.empty((n, n))
    rhs_vec = np.empty(n)
    for j in range(n):
        matrix[0, j] = 0.5 * a(0, j)
    matrix[0, 0] += 1.0
    rhs_vec[0] = r + 0.5 * tot[k.B_SLOT]
    for i in range(1, m):
        for j in range(n):
            matrix[i, j] = a(i, j)
        matrix[i, i] += compliances[i - 1]
        rhs_vec[i] = tot[k.B_SLOT + i] + offsets[i - 1]
    if has_ex:
        for j in range(m):
            matrix[-1, j] = tot[k.E1_SLOT + j] - tot[k.E2_SLOT + j]
        matrix[-1, -1] = exchange.scale + tot[k.E1_SLOT + k.TRANSPORT_COLUMN] + exchange.fluid_slope
        rhs_vec[-1] = exchange.scale * exchange.q + tot[k.E3_SLOT] - exchange.fluid_fixed
    x = np.linalg.solve(matrix, rhs_vec)
    out = np.empty_like(phi_hat) if out is None else out
    acc2 = np.empty((phi_hat.shape[0], 4))
    k.update(phi_hat, t_rhs, t_ex, *slots, m, has_rhs, has_ex, symbol, float(gamma_dt), scale_b,
             np.ascontiguousarray(x, float), nyquist, out, acc2)
    mu2, dls, power, quad = grid.decomposition.sum(acc2.sum(axis=0)) * (grid.volume / grid.size**2)
    numerical, penalty = _scalars(grid, x, r, compliances, offsets, m)
    numerical += 0.5 * dls
    q_new = float(x[-1]) if has_ex else 1.0
    exchange_power = q_new * power if has_ex else power
    return SAVSolution(out, float(x[0]), tuple(float(v) for v in x[1:m]), float(gamma_dt * mu2),
                       float(numerical), float(exchange_power), float(penalty), q_new, float(0.5 * quad))


def _solve_reference(grid, phi_hat, transport_hat, b_hat, constraint_hats, symbol, r, gamma_dt, compliances,
                     offsets, exchange):
    """:func:`solve_step` written with numpy arrays (about thirty passes over the spectrum).

    This is the reference the compiled path is tested against, and the path for arrays
    the kernels do not take (not 3D, or not contiguous).
    """
    if exchange is not None and transport_hat is not None:
        raise ValueError("with an exchange row the transport is Q T: give transport_hat=None")
    inv = 1.0 / (1.0 + gamma_dt * symbol)
    rhs = phi_hat if transport_hat is None else phi_hat - transport_hat
    q0 = inv * rhs
    d0 = q0 - phi_hat
    dirs = (b_hat, *constraint_hats)
    qs = [gamma_dt * inv * d for d in dirs]
    if exchange is not None:
        qs.append(inv * exchange.transport_hat)
    n = len(qs)
    matrix = np.empty((n, n))
    rhs_vec = np.empty(n)
    for j, qj in enumerate(qs):
        matrix[0, j] = 0.5 * spectral.spectral_inner(grid, b_hat, qj)
    matrix[0, 0] += 1.0
    rhs_vec[0] = r + 0.5 * spectral.spectral_inner(grid, b_hat, d0)
    compliances = compliances or (0.0,) * len(constraint_hats)
    offsets = offsets or (0.0,) * len(constraint_hats)
    for i, ai in enumerate(constraint_hats, start=1):
        for j, qj in enumerate(qs):
            matrix[i, j] = spectral.spectral_inner(grid, ai, qj)
        matrix[i, i] += compliances[i - 1]
        rhs_vec[i] = spectral.spectral_inner(grid, ai, d0) + offsets[i - 1]
    if exchange is not None:
        t_hat = exchange.transport_hat
        for j, (dj, qj) in enumerate(zip(dirs, qs)):
            matrix[-1, j] = (spectral.spectral_inner(grid, symbol * qj, t_hat)
                             - spectral.spectral_inner(grid, dj, t_hat))
        matrix[-1, -1] = (exchange.scale + spectral.spectral_inner(grid, symbol * qs[-1], t_hat)
                          + exchange.fluid_slope)
        rhs_vec[-1] = (exchange.scale * exchange.q + spectral.spectral_inner(grid, symbol * q0, t_hat)
                       - exchange.fluid_fixed)
    x = np.linalg.solve(matrix, rhs_vec)
    new_hat = q0
    for xj, qj in zip(x, qs):
        new_hat = new_hat - xj * qj
    # μ = Lφ⁺ + r⁺b + Σλ_i a_i, from φ⁺ − φ = −transport − γΔt μ (evaluated directly,
    # not by dividing δ by γΔt, which cancels catastrophically for small γΔt)
    mu_hat = symbol * new_hat
    for xj, dj in zip(x, dirs):
        mu_hat = mu_hat + xj * dj
    delta = new_hat - phi_hat
    dissipation = gamma_dt * spectral.spectral_inner(grid, mu_hat, mu_hat)
    numerical = 0.5 * spectral.spectral_inner(grid, delta, symbol * delta) + (x[0] - r) ** 2
    penalty = 0.0
    for c, s0, xi in zip(compliances, offsets, x[1:len(dirs)]):
        if c > 0:  # s⁺ = λ/M = c λ; (M/2) s⁺² and (M/2)(s⁺ − s)²
            numerical += 0.5 * (c * xi - s0) ** 2 / c
            penalty += 0.5 * c * xi * xi
    q_new = 1.0
    if exchange is not None:
        q_new = float(x[-1])
        exchange_power = q_new * spectral.spectral_inner(grid, mu_hat, exchange.transport_hat)
    else:
        exchange_power = (0.0 if transport_hat is None
                          else spectral.spectral_inner(grid, mu_hat, transport_hat))
    quadratic = 0.5 * spectral.spectral_inner(grid, new_hat, symbol * new_hat)
    return SAVSolution(new_hat, float(x[0]), tuple(float(v) for v in x[1:len(dirs)]), float(dissipation),
                       float(numerical), float(exchange_power), float(penalty), q_new, float(quadratic))


def relaxed_auxiliary(r_solved: float, target_sq: float, allowance: float) -> float:
    """Return the relaxed ``r⁺``.

    That is the value closest to ``R⁺ = √target_sq`` with ``r⁺² ≤ r_solved² + allowance``
    (``allowance ≥ 0``: the dissipation the relaxation may give back); ``R⁺`` itself when
    it fits, and then ``Ẽ⁺`` is the true energy.
    """
    bound = r_solved * r_solved + max(allowance, 0.0)
    if target_sq <= bound:
        return math.sqrt(max(target_sq, 0.0))
    return math.sqrt(bound)
