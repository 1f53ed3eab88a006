"""The clock of a run: the step Δt, the output levels and the end.

Time levels are ``t_n = n Δt`` for a fixed step (never accumulated by addition), the
last step shortened to land on ``t_end``; an adaptive (CFL) step is the smallest of
the coupling's step bounds, at most ``time.dt_max``, clipped to land on every output
time (and on the time an :meth:`~eulerian_vesicle.run.Simulation.advance_to` asks for).
"""

from __future__ import annotations

import math
import warnings

from ..model.coupling import Coupling, SimState
from .guards import StepCollapse
from .scene import SceneWarning, TimeConfig

__all__ = ["TimeController", "TIME_TOLERANCE"]

#: Relative tolerance with which a time counts as having reached an output time.
TIME_TOLERANCE = 1e-9


class TimeController:
    """Chooses each step and says which levels are outputs (``[time]`` of a scene).

    Parameters
    ----------
    time : TimeConfig
        The scene's ``[time]`` table.
    """

    def __init__(self, time: TimeConfig) -> None:
        self.time = time
        self.fixed = time.cfl is None
        self.interval = time.output_interval
        if self.fixed:
            self.n_steps = max(1, int(math.ceil(time.t_end / time.dt - TIME_TOLERANCE)))
            self.output_every = max(1, int(round(self.interval / time.dt)))
        self._warned_bound = False

    def is_output(self, state: SimState) -> bool:
        """Return whether ``state``'s level is an output (level 0 and the last are)."""
        if state.step == 0:
            return True
        if self.fixed:
            return state.step % self.output_every == 0 or state.step >= self.n_steps
        iv, t = self.interval, state.t
        return (abs(t - round(t / iv) * iv) <= TIME_TOLERANCE * max(iv, 1.0)
                or t >= self.time.t_end * (1 - TIME_TOLERANCE))

    def _stop_step(self, t_stop: float | None) -> int:
        if t_stop is None or t_stop >= self.time.t_end:
            return self.n_steps
        return max(0, int(math.ceil(t_stop / self.time.dt - TIME_TOLERANCE)))

    def reached(self, state: SimState, t_stop: float | None = None) -> bool:
        """Return whether ``state`` is at ``t_stop`` (default ``t_end``).

        A fixed step reaches ``t_stop`` at the first level ``n Δt ≥ t_stop``.
        """
        if self.fixed:
            return state.step >= self._stop_step(t_stop)
        t_stop = self.time.t_end if t_stop is None else min(t_stop, self.time.t_end)
        return state.t >= t_stop * (1 - TIME_TOLERANCE)

    def next_step(self, state: SimState, coupling: Coupling,
                  t_stop: float | None = None) -> tuple[float, float]:
        """Return ``(Δt, t_new)`` of the step from ``state``.

        Raises
        ------
        StepCollapse
            An adaptive step below ``time.dt_min``.
        """
        tc = self.time
        if self.fixed:
            n = state.step
            t_new = min((n + 1) * tc.dt, tc.t_end)
            dt = tc.dt
            if n + 1 >= self.n_steps:
                # the last step lands on t_end: shortened, unless it is a whole step
                dt = t_new - n * tc.dt
                if abs(dt - tc.dt) <= TIME_TOLERANCE * tc.dt:
                    # bit for bit the step of a longer run (a run extended with --t-end goes on alike)
                    dt = tc.dt
            self._warn_above_bound(state, coupling, dt)
            return dt, t_new
        bounds = coupling.step_bounds(state, tc.cfl)
        dt = min(min(bounds.values()), tc.dt_max)
        if dt < tc.dt_min:
            raise StepCollapse(state.step, state.t, dt, tc.dt_min, bounds)
        if state.step == 0 and tc.dt is not None:
            dt = min(dt, tc.dt)
        if not math.isfinite(dt):
            dt = self.interval
        target = (math.floor(state.t / self.interval * (1 + TIME_TOLERANCE)) + 1) * self.interval
        target = min(target, tc.t_end)
        if t_stop is not None and t_stop > state.t:
            target = min(target, t_stop)
        if state.t + dt >= target * (1 - TIME_TOLERANCE) or target - (state.t + dt) < 1e-3 * dt:
            return target - state.t, target
        return dt, state.t + dt

    def _warn_above_bound(self, state: SimState, coupling: Coupling, dt: float) -> None:
        """Warn once when a fixed step exceeds the coupling's step bound."""
        if self._warned_bound:
            return
        bound = coupling.max_stable_dt(state, 1.0)
        if dt > bound:
            self._warned_bound = True
            warnings.warn(f"time.dt = {dt:.3g} exceeds the step bound {bound:.3g} at step {state.step} "
                          "(advective CFL = 1 or the backend's own limit); the run may go unstable",
                          SceneWarning, stacklevel=4)
