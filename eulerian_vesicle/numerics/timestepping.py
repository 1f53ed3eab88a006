"""Exponential time differencing for ``y' = c y + N(y, t)`` with a diagonal symbol ``c``.

The stiff linear part (viscosity ``c = −ν|k|²``; the phase field's fourth-order
relaxation) is diagonal in Fourier space and integrated *exactly*; the explicit part
``N`` (advection, interface forces, the remainder of the chemical potential) is
approximated by a polynomial in time.  Exact integration of ``c`` means a decaying
Fourier mode with ``N = 0`` (a Taylor–Green vortex) decays as ``exp(c t)`` to
round-off, and fixed points of ``c y + N(y) = 0`` are fixed points of the scheme
(unlike integrating-factor schemes).

Schemes (a registry by literature name, as Dedalus does):

``etd1``
    Exponential Euler, ``y⁺ = e^{ch} y + h φ₁(ch) N⁰``.  First order; starts ``etd2``.
``etd2``
    The two-step ETD Adams–Bashforth scheme of Cox & Matthews (J. Comput. Phys. 176,
    430, 2002, eq. (7)), here for a variable step ``h`` after a step ``h_p``:
    ``y⁺ = e^{ch} y + h φ₁ N⁰ + (h²/h_p) φ₂ (N⁰ − N⁻¹)``, from interpolating ``N``
    linearly through the two last time levels; second order, one evaluation of ``N``
    per step.
``etd3``
    The three-step scheme of the same paper (eq. (8)), for variable steps: ``N`` is
    interpolated quadratically through the last three levels (Newton form with divided
    differences) and the polynomial is integrated exactly against ``e^{c(h−s)}``:
    ``y⁺ = e^{ch} y + h φ₁ N⁰ + h² φ₂ N'(0) + h³ φ₃ N''(0)``.  Third order; reduces to
    Adams–Bashforth 3 for ``c = 0``.

with ``φ₁(z) = (e^z − 1)/z``, ``φ₂(z) = (e^z − 1 − z)/z²``,
``φ₃(z) = (e^z − 1 − z − z²/2)/z³`` (``φ_j(0) = 1/j!``).  Given no history,
:meth:`ExponentialIntegrator.advance` starts a multistep scheme with the lower-order
members (``etd3``: one ``etd1`` step, one ``etd2`` step); the exponential-Euler start
has a local error ``O(h²)``, so a run started that way is second order globally, and
the start's error may dominate it (on the 3D Taylor–Green vortex such an ``etd3`` run is
no more accurate than ``etd2``).

Third order from a cold start: the one-step exponential Runge–Kutta scheme ETD2RK of
Cox & Matthews (eq. (22)),

    ``a = e^{ch} y + h φ₁ N(y)``,    ``y⁺ = a + h φ₂ (N(a) − N(y))``,

has a local error ``O(h³)``; used as the first step (then ``etd2``, then ``etd3``) it
keeps a whole ``etd3`` run third order, for one more evaluation of ``N``.  Its corrector
is the variable-step ``etd2`` formula above with the predicted term ``N(a)`` as the
"previous" level at a *negative* step ``h_p = −h``: ``(h²/h_p) φ₂ = −h φ₂``, so
``y⁺ = e^{ch} y + (h φ₁ − h φ₂) N(y) + h φ₂ N(a)`` — linear interpolation of ``N``
through ``t`` and ``t + h`` instead of extrapolation through ``t − h_p`` and ``t``
(:meth:`ExponentialIntegrator.etd2rk_corrector`).  The fluid solver starts ``etd3`` and
``etd2`` this way (:class:`eulerian_vesicle.model.fluid.NavierStokes`); :meth:`advance` without
history is still the exponential-Euler start (the interface backends use it).

Why the default is ``etd3``: explicit advection puts eigenvalues ``iθ`` on the
imaginary axis, ``θ = |u| k_max Δt = π·CFL`` for spectral derivatives.  Adams–Bashforth 2
amplifies them for every θ (``|g| − 1 ≈ θ⁴/4``: ×2.4 per step at CFL 0.5, 0.24 % at
CFL 0.1), whereas Adams–Bashforth 3 damps them up to ``θ = 0.72`` (CFL ≈ 0.23); the
extra cost is one stored explicit term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["phi_functions", "ETDCoefficients", "RungeKuttaCoefficients", "etdrk4_coefficients",
           "ExponentialIntegrator", "History", "history_to_arrays", "history_from_arrays", "advective_rate",
           "advective_bound", "COURANT_FORMS", "SCHEMES", "RUNGE_KUTTA_SCHEMES", "COUPLING_SCHEMES",
           "MAX_CFL"]

#: Below this ``|z|`` the φ-functions use their Taylor series: the closed forms lose
#: about ``2·eps/|z|`` relative accuracy to cancellation (2e-14 at the threshold), the
#: 8-term series is exact to round-off there.
PHI_SERIES_THRESHOLD = 1e-2

#: Scheme name → (order, steps of history it uses).
SCHEMES = {"etd1": (1, 0), "etd2": (2, 1), "etd3": (3, 2)}

#: One-step exponential Runge–Kutta schemes: name → order (no history; several
#: evaluations of ``N`` per step, :class:`RungeKuttaCoefficients`).
RUNGE_KUTTA_SCHEMES = {"etdrk4": 4}

#: Where Adams–Bashforth 3 (ETD3 with a zero symbol) stops damping an imaginary
#: eigenvalue ``iθ`` (``tests/test_timestepping.py``).
AB3_IMAGINARY_AXIS_THETA = 0.7236
#: Where classical RK4 (ETDRK4 with a zero symbol) does: ``θ = 2√2`` exactly
#: (:class:`RungeKuttaCoefficients`).
RK4_IMAGINARY_AXIS_THETA = 2.0 * math.sqrt(2.0)
#: Largest stable CFL number of each scheme for explicit advection (eigenvalues ``iθ``,
#: ``θ = π·CFL`` per axis for spectral derivatives; the 2/3 rule would allow 3/2 of
#: it, kept as margin).  ETD2 (AB2) and ETD1 (Euler) amplify every imaginary
#: eigenvalue at every step size: their bound is 0.
MAX_CFL = {"etd1": 0.0, "etd2": 0.0, "etd3": AB3_IMAGINARY_AXIS_THETA / math.pi,
           "etdrk4": RK4_IMAGINARY_AXIS_THETA / math.pi}

#: How the velocity's components combine into a Courant number (:func:`advective_rate`):
#: ``"axis"`` the largest per-axis one, ``max_a max|u_a|/h_a`` (the form in which
#: :data:`MAX_CFL` and every measured stability limit of this package are stated: the
#: fluid and the phase field); ``"sum"`` the sum over axes, which bounds the spectral
#: advection eigenvalue for any direction of the flow, ``Δt max|u·k| ≤ π Δt Σ_a
#: max|u_a|/h_a`` (the level set's transport, whose Adams–Bashforth step has no stiff
#: damping to fall back on).
COURANT_FORMS = ("axis", "sum")


def advective_rate(velocity, spacing, form: str = "axis", decomposition=None) -> float:
    """Return the advective rate ``R`` whose product with ``Δt`` is the Courant number (1/time).

    ``form = "axis"``: ``R = max_a max_x |u_a| / h_a``; ``"sum"``: ``R = Σ_a max_x |u_a| / h_a``
    (:data:`COURANT_FORMS`).  ``velocity`` is ``(d, *shape)`` (length/time), ``spacing``
    the ``d`` grid spacings (length).  ``R = 0`` for a fluid at rest.  On a distributed
    grid (``decomposition``, :mod:`.decomposition`) the per-axis maxima are one
    collective.
    """
    if form not in COURANT_FORMS:
        raise ValueError(f"Courant form {form!r} is not one of {', '.join(COURANT_FORMS)}")
    peaks = np.array([float(np.max(np.abs(velocity[a]))) if velocity[a].size else 0.0
                      for a in range(len(spacing))])
    if decomposition is not None:
        peaks = decomposition.max(peaks)
    rates = [float(p) / h for p, h in zip(peaks, spacing)]
    return max(rates) if form == "axis" else sum(rates)


def advective_bound(velocity, spacing, cfl: float, form: str = "axis", decomposition=None) -> float:
    """Return the largest step with Courant number ``≤ cfl``: ``cfl / R`` (``inf`` at rest; time)."""
    rate = advective_rate(velocity, spacing, form, decomposition)
    return cfl / rate if rate > 0 else math.inf


#: The coupled step's schemes (scene key ``time.coupling``, :mod:`.coupling`):
#: ``"jacobi"`` (fluid and membrane each by its own scheme from level-``n`` data of
#: the other; the fluid's ETD3 caps the CFL number) and ``"energy-stable"`` (one
#: first-order step whose modified total energy decreases at every Δt,
#: ``docs/coupling.md``).
COUPLING_SCHEMES = ("jacobi", "energy-stable")


def phi_functions(z: np.ndarray, with_phi3: bool = False):
    """``(e^z, φ₁(z), φ₂(z))`` (and ``φ₃(z)`` if asked) for real ``z``, to round-off.

    Parameters
    ----------
    z : array of float
        ``c h``: the symbol times the step (``≤ 0`` for dissipative symbols).
    """
    z = np.asarray(z, dtype=float)
    ez = np.exp(z)
    # φ₃'s closed form cancels like eps/z³: switch to the series at a larger |z|.
    threshold = PHI_SERIES_THRESHOLD * (20.0 if with_phi3 else 1.0)
    small = np.abs(z) < threshold
    zs = np.where(small, 1.0, z)
    em1 = np.expm1(zs)
    phis = [em1 / zs, (em1 - zs) / zs**2]
    if with_phi3:
        phis.append((em1 - zs - 0.5 * zs * zs) / zs**3)
    if np.any(small):
        zz = z[small]
        # φ_j(z) = Σ_m z^m / (m + j)!; 12 terms reach round-off for |z| < 0.2
        for j, phi in enumerate(phis, start=1):
            term = np.full_like(zz, 1.0 / math.factorial(j))
            total = np.zeros_like(zz)
            for m in range(12):
                total += term
                term = term * zz / (m + j + 1)
            phi = np.where(small, 0.0, phi)
            phi[small] = total
            phis[j - 1] = phi
    return (ez, *phis)


@dataclass(frozen=True)
class ETDCoefficients:
    """Precomputed multipliers of one step: ``y⁺ = E y + Σ_j C_j N⁻ʲ``.

    ``C[0]`` multiplies the newest explicit term; there are as many as the step uses
    (fewer while a multistep scheme starts).  ``A = C[0]`` and ``B = −C[1]`` name the
    two-step case.  A mask (the 2/3 rule) may be folded into the ``C_j`` so that the
    explicit terms are dealiased for free.
    """

    steps: tuple[float, ...]
    E: np.ndarray
    C: tuple[np.ndarray, ...]

    @property
    def dt(self) -> float:
        """The step these multipliers are for (``steps[0]``, units of time)."""
        return self.steps[0]

    @property
    def A(self) -> np.ndarray:
        """``C[0]``, the multiplier of the newest explicit term."""
        return self.C[0]

    @property
    def B(self) -> np.ndarray | None:
        """``−C[1]`` of the two-step case; ``None`` for a step with no history term."""
        return None if len(self.C) < 2 else -self.C[1]


@dataclass(frozen=True)
class RungeKuttaCoefficients:
    """Multipliers of one ETDRK4 step of ``y' = c y + N(y)`` with step ``h``.

    The step is that of Cox & Matthews (J. Comput. Phys. 176, 2002, eq. (26))::

        a  = E½ y + Q N(y),           b = E½ y + Q N(a),
        c' = E½ a + Q (2N(b) − N(y)),
        y⁺ = E y + F₁ N(y) + F₂ (N(a) + N(b)) + F₃ N(c'),

    ``E½ = e^{ch/2}``, ``Q = (h/2) φ₁(ch/2)``, ``E = e^{ch}``,
    ``F₁ = h(φ₁ − 3φ₂ + 4φ₃)``, ``F₂ = 2h(φ₂ − 2φ₃)``, ``F₃ = h(4φ₃ − φ₂)`` at ``ch`` —
    the closed forms of Cox & Matthews (and of Kassam & Trefethen, SIAM J. Sci.
    Comput. 26, 2005, eq. (2.5)) written with the φ-functions, which
    :func:`phi_functions` evaluates to round-off without their contour integrals.
    For ``c = 0`` it is the classical RK4: on the imaginary axis (explicit advection,
    ``θ = π·CFL``) ``|g(iθ)|² = 1 − θ⁶/72 + θ⁸/576 ≤ 1`` exactly for ``θ ≤ 2√2``,
    i.e. ``CFL ≤ 2√2/π = 0.9003`` (3.9 times ETD3's 0.2303).  ``E`` are
    dimensionless, ``Q`` and ``F_j`` in units of time.
    """

    dt: float
    E_half: np.ndarray
    Q: np.ndarray
    E: np.ndarray
    F1: np.ndarray
    F2: np.ndarray
    F3: np.ndarray


def etdrk4_coefficients(symbol: np.ndarray, dt: float) -> RungeKuttaCoefficients:
    """Return the :class:`RungeKuttaCoefficients` of ``symbol`` for the step ``dt``.

    ``symbol`` holds values of ``c``, of any shape (e.g. ``−ν|k|²`` on the distinct shells).
    """
    c = np.asarray(symbol, dtype=float)
    e_half, p1_half, _ = phi_functions(c * (0.5 * dt))
    e, p1, p2, p3 = phi_functions(c * dt, with_phi3=True)
    return RungeKuttaCoefficients(float(dt), e_half, 0.5 * dt * p1_half, e, dt * (p1 - 3 * p2 + 4 * p3),
                                  2 * dt * (p2 - 2 * p3), dt * (4 * p3 - p2))


class ExponentialIntegrator:
    """ETD stepping of ``y' = c y + N`` for a fixed real symbol ``c`` (spectral shape).

    Parameters
    ----------
    symbol : array of float
        The diagonal linear operator ``c(k)`` (broadcasts against ``y``).
    scheme : str
        ``'etd3'``, ``'etd2'`` or ``'etd1'`` (module docstring); default ``'etd2'``.
    explicit_mask : array of bool, optional
        Folded into the explicit-term multipliers (dealiasing).

    Notes
    -----
    Coefficients depend on ``(h, h_p)`` only; the last set is cached, so a run at a
    fixed step computes them once.  A variable step (CFL control) recomputes them
    every step.  The φ-functions are then evaluated on the symbol's distinct values
    only (a symbol of ``|k|²`` takes a few thousand values on a 128³ grid, a zero
    symbol one) and spread to the array by an index, which gives the same numbers bit
    for bit: at 128³ an ETD3 set costs ~130 ms evaluated per mode (more than a
    Navier–Stokes step) against a few gathers.
    """

    def __init__(self, symbol: np.ndarray, scheme: str = "etd2", explicit_mask: np.ndarray | None = None):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme {scheme!r} is not one of {', '.join(SCHEMES)}")
        self.symbol = np.asarray(symbol, dtype=float)
        # the distinct values of the symbol and where each entry's value sits among them
        # (none needed for a constant symbol, which spreads as a broadcast view)
        levels, inverse = np.unique(self.symbol, return_inverse=True)
        self._levels = levels
        index_type = np.int32 if levels.size < 2**31 else np.intp
        self._inverse = None if levels.size == 1 else inverse.reshape(self.symbol.shape).astype(index_type)
        self.scheme = scheme
        self.order = SCHEMES[scheme][0]
        self._mask = None if explicit_mask is None else np.asarray(explicit_mask, dtype=float)
        self._cache: ETDCoefficients | None = None

    @property
    def history_length(self) -> int:
        """Explicit terms of earlier steps the scheme uses (0, 1 or 2)."""
        return SCHEMES[self.scheme][1]

    def coefficients(self, dt: float, *previous_steps: float | None) -> ETDCoefficients:
        """Return the multipliers for a step ``dt`` after the steps ``previous_steps``.

        ``previous_steps`` are newest first; ``None`` or fewer entries while the scheme
        starts.
        """
        prev = tuple(p for p in previous_steps[: self.history_length] if p is not None)
        key = (float(dt), *map(float, prev))
        cached = self._cache
        if cached is not None and cached.steps == key:
            return cached
        third = len(prev) >= 2
        E, *phis = phi_functions(self._levels * dt, with_phi3=third)
        h = dt
        if not prev:
            C = (h * phis[0],)
        elif len(prev) == 1:
            h1 = prev[0]
            b = (h * h / h1) * phis[1]
            C = (h * phis[0] + b, -b)
        else:
            h1, h2 = prev
            # N(s) = N0 + s d01 + s(s + h1) D2 (Newton form), integrated exactly:
            # y⁺ = E y + h φ1 N0 + h² φ2 (d01 + h1 D2) + 2 h³ φ3 D2
            q = h * h * h1 * phis[1] + 2 * h**3 * phis[2]  # multiplies D2
            r = h * h * phis[1]  # multiplies d01
            s12 = h1 + h2
            C = (
                h * phis[0] + r / h1 + q / (h1 * s12),
                -r / h1 - q * (1 / h1 + 1 / h2) / s12,
                q / (h2 * s12),
            )
        E, C = self._spread(E), tuple(self._spread(c) for c in C)
        if self._mask is not None:
            C = tuple(c * self._mask for c in C)
        self._cache = ETDCoefficients(key, E, C)
        return self._cache

    def etd2rk_corrector(self, dt: float) -> ETDCoefficients:
        """Multipliers of the corrector of ETD2RK (Cox & Matthews 2002, eq. (22)).

        The start step is ``a = E y + h φ₁ N⁰`` (predictor: :meth:`coefficients` with no
        previous step) and ``y⁺ = a + h φ₂ (N(a) − N⁰)`` (corrector), written as one
        update from ``y``::

            y⁺ = E y + (h φ₁ − h φ₂) N⁰ + h φ₂ N(a),

        which is the variable-step ``etd2`` formula with ``N(a)`` in the place of the
        previous explicit term and the previous step ``h_p = −h`` (module docstring):
        ``C = (h φ₁ − h φ₂, h φ₂)``, ``C[0]`` multiplying ``N⁰``, ``C[1]`` ``N(a)``.
        ``E`` is dimensionless; the ``C_j`` have the units of time (``N`` is a rate of
        ``y``).  ``dt > 0`` is the step to take.  Needs a scheme with history
        (``etd2``, ``etd3``): ``etd1`` has no slot for ``N(a)``.
        """
        if self.history_length < 1:
            raise ValueError(f"ETD2RK needs a scheme with a history slot, not {self.scheme!r}")
        # the etd2 branch of `coefficients`: interpolation through t and t + h
        return self.coefficients(dt, -float(dt))

    def rk4_coefficients(self, dt: float) -> RungeKuttaCoefficients:
        """Return the ETDRK4 multipliers of this symbol for the step ``dt`` (:class:`RungeKuttaCoefficients`).

        They are evaluated on the symbol's distinct values and spread to its shape
        (cached for the last ``dt``).
        """
        cached = getattr(self, "_rk4_cache", None)
        if cached is not None and cached.dt == float(dt):
            return cached
        c = etdrk4_coefficients(self._levels, dt)
        self._rk4_cache = RungeKuttaCoefficients(float(dt), *(self._spread(getattr(c, f)) for f in
                                                               ("E_half", "Q", "E", "F1", "F2", "F3")))
        return self._rk4_cache

    def _spread(self, values: np.ndarray) -> np.ndarray:
        """Spread values from the symbol's distinct values back to its shape.

        A constant symbol, such as the level set's zero, gives a read-only broadcast
        view: no array at all.
        """
        if values.size == 1:
            return np.broadcast_to(values[0], self.symbol.shape)
        return values[self._inverse]

    def constant_weights(self, dt: float, history: "History") -> tuple[float, ...]:
        """Return the ``C_j`` of :meth:`combine` as numbers, for a constant symbol (units of time).

        A constant symbol (the Adams–Bashforth weights of a zero one) has one multiplier
        per level of the history, the same for every mode; a caller can then form
        ``Σ_j C_j N⁻ʲ`` in one pass of its own.  ``ValueError`` for a symbol that varies
        or an explicit mask.
        """
        if self._levels.size != 1 or self._mask is not None:
            raise ValueError("constant_weights needs a constant symbol and no explicit mask")
        c = self.coefficients(dt, *(h for _, h in history[: self.history_length]))
        return tuple(float(cj.flat[0]) for cj in c.C)

    def combine(self, explicit_hat: np.ndarray, history: "History", dt: float) -> np.ndarray:
        """Return the explicit part of a step: ``Σ_j C_j N⁻ʲ`` with ``N⁰ = explicit_hat`` (units of ``y``).

        ``history = ((N⁻¹, h₁), (N⁻², h₂))`` holds the explicit terms of earlier levels,
        newest first, each with the step that *followed* it (:meth:`push` builds it);
        entries beyond :attr:`history_length` are ignored, fewer start the scheme at
        lower order.  A zero symbol makes this the Adams–Bashforth extrapolation of the
        explicit term over the step.
        """
        history = history[: self.history_length]
        c = self.coefficients(dt, *(h for _, h in history))
        out = c.C[0] * explicit_hat
        tmp = np.empty_like(out)
        for cj, (nj, _) in zip(c.C[1:], history):
            np.multiply(cj, nj, out=tmp)
            out += tmp
        return out

    def advance(self, y_hat: np.ndarray, explicit_hat: np.ndarray, history: "History",
                dt: float) -> np.ndarray:
        """Take one step ``y⁺ = E y + Σ_j C_j N⁻ʲ`` (:meth:`combine`); returns the new ``y_hat``.

        This is the reference form of the update; the fluid evaluates the same formula
        from :meth:`coefficients` inside its compiled pass.  Inputs are not modified.
        """
        history = history[: self.history_length]
        c = self.coefficients(dt, *(h for _, h in history))
        out = c.E * y_hat
        tmp = c.C[0] * explicit_hat
        out += tmp
        for cj, (nj, _) in zip(c.C[1:], history):
            np.multiply(cj, nj, out=tmp)
            out += tmp
        return out

    def push(self, history: "History", explicit_hat: np.ndarray, dt: float,
             keep: int | None = None) -> "History":
        """Return the history after a step ``dt`` whose explicit term was ``explicit_hat``.

        Keeps the newest ``keep`` entries (default :attr:`history_length`: what the
        scheme's next step uses).
        """
        keep = self.history_length if keep is None else keep
        return ((explicit_hat, float(dt)), *history)[:keep] if keep > 0 else ()


#: A multistep scheme's history: ``((N⁻¹, h₁), (N⁻², h₂), …)``, newest first, each
#: explicit term with the step that followed it.
History = tuple


def history_to_arrays(history: History, prefix: str = "history") -> dict[str, np.ndarray]:
    """Return a history as named arrays for a pickle-free checkpoint.

    The arrays are named ``<prefix><j>`` and ``<prefix>_steps``.
    """
    out = {f"{prefix}_steps": np.array([h for _, h in history], dtype=float)}
    for j, (n_hat, _) in enumerate(history):
        out[f"{prefix}{j}"] = n_hat
    return out


def history_from_arrays(arrays, prefix: str = "history") -> History:
    """Inverse of :func:`history_to_arrays` (empty where the arrays hold no such history)."""
    if f"{prefix}_steps" not in arrays:
        return ()
    steps = [float(h) for h in np.atleast_1d(arrays[f"{prefix}_steps"])]
    return tuple((np.array(arrays[f"{prefix}{j}"]), h) for j, h in enumerate(steps))
