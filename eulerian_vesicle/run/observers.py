"""Observers: what a run writes at its outputs, each at its own cadence.

An *output* is a level every ``time.output_interval`` (level 0 and the last
included); the simulation writes one row of ``diagnostics.csv`` for each.  An
observer adds columns to that row or writes files of its own at every ``every``-th
output (``every = 0``: off), and may follow every step (:meth:`Observer.stepped`).
Observers only read: the level, its record and its surface measurement flow to them,
nothing flows back into the state.

=============== ======================== ==========================================
observer        cadence (scene key)      writes
=============== ======================== ==========================================
surface         ``output.mesh_every``    the mesh columns of the diagnostics row
topology        ``output.mesh_every``    ``events.csv`` (changes of χ, genus, components)
ply             ``output.mesh_every``    ``meshes/mesh_<step>.ply`` (with ``output.ply``)
fields          ``output.fields_every``  ``fields/fields_<step>.vti`` and ``fields.pvd``
progress        every step               a progress bar on a terminal (not with ``quiet``)
=============== ======================== ==========================================

The surface of an output is measured once (marching cubes and the field's
curvature, :func:`eulerian_vesicle.analysis.measure_surface`), by the first observer
that asks for it.
"""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Iterable, Mapping, Protocol, runtime_checkable

import numpy as np

from ..model.coupling import LevelRecord, SimState
from ..model.fluid import FluidState
from ..model.ledger import LedgerRow
from ..storage import CsvLog
from .assembly import Assembly
from .columns import EVENT_COLUMNS
from .scene import Scene

__all__ = [
    "RunContext",
    "Output",
    "Observer",
    "SurfaceObserver",
    "TopologyObserver",
    "PlyObserver",
    "FieldsObserver",
    "ProgressObserver",
    "PressureSource",
    "default_observers",
    "topology_changed",
    "field_arrays",
]


@dataclass(frozen=True)
class RunContext:
    """What an observer is opened with: the run directory and the simulation's parts.

    ``resumed``: the run goes on from a checkpoint, so the observer keeps what it
    wrote before (the simulation then calls :meth:`Observer.truncate`); ``t0`` is the
    time the run starts (or goes on) from.
    """

    run_dir: Path
    assembly: Assembly
    resumed: bool
    t0: float = 0.0


class Output:
    """One output level, as the observers see it.

    Attributes
    ----------
    index : int
        The output's number (0 for level 0).
    state : SimState
    record : LevelRecord
        The level's energetics.
    ledger_row : LedgerRow or None
        The ledger's row of the step that reached the level (``None`` at level 0).
    wall_time : float
        Seconds the run has spent so far.
    assembly : Assembly
    tracker : TopologyTracker
        The run's topology tracker (checkpointed with the run).
    """

    def __init__(self, index: int, state: SimState, record: LevelRecord, ledger_row: LedgerRow | None,
                 wall_time: float, assembly: Assembly, tracker) -> None:
        self.index, self.state, self.record, self.ledger_row = index, state, record, ledger_row
        self.wall_time, self.assembly, self.tracker = wall_time, assembly, tracker
        self._surface = None

    def surface(self):
        """Return the :class:`~eulerian_vesicle.analysis.SurfaceMeasures` of the level (measured once)."""
        if self._surface is None:
            from .. import analysis as geometry

            b, g = self.assembly.backend, self.assembly.grid
            # the thinnest-feature figure must reach past the backend's resolved width
            cap = 1.25 * b.resolved_width(self.state.interface)
            self._surface = geometry.measure_surface(b.indicator(self.state.interface), g.spacing, g.origin,
                                                     profile=b.indicator_profile, thickness_cap=cap)
        return self._surface


class Observer:
    """Base of the observers: every hook does nothing.

    Parameters
    ----------
    every : int
        Observe every ``every``-th output (0: never).
    """

    #: The observer's name (for :func:`default_observers`' ``off``).
    name: ClassVar[str] = "observer"
    #: The fields of a level the observer reads (``"indicator"``, ``"velocity"``): what a
    #: parallel run gathers to its root for it (:mod:`.gathered`).
    reads: ClassVar[frozenset] = frozenset()
    #: Observe also an output outside the cadence at which the field's topology changed
    #: (:func:`topology_changed`, scene key ``output.measure_on_change``).
    on_change: ClassVar[bool] = False
    #: What its time is booked as in ``summary.json``: ``"measurement"`` (what a run
    #: measures) or ``"output"`` (files it writes, which a scene may switch off).
    books_as: ClassVar[str] = "measurement"

    def __init__(self, every: int = 1) -> None:
        if int(every) != every or every < 0:
            raise ValueError(f"{self.name} observer: every must be an integer >= 0, got {every!r}")
        self.every = int(every)

    def applies(self, assembly: Assembly) -> bool:
        """Return whether the observer has anything to observe in ``assembly`` (default: yes).

        An observer that does not apply is still opened (it may write an empty file)
        but never asked to observe.
        """
        return True

    def due(self, index: int) -> bool:
        """Return whether output ``index`` is one of this observer's."""
        return self.every > 0 and index % self.every == 0

    def prepare(self, assembly: Assembly) -> None:
        """Load the code observing will run (imports, compiled kernels), at the run's start-up.

        Called once while the simulation is built, so that a one-time cost is booked as
        start-up and not as the first output's measurement (default: nothing).
        """

    def open(self, ctx: RunContext) -> None:
        """Prepare the observer's files in ``ctx.run_dir``."""

    def observe(self, out: Output) -> Mapping[str, Any]:
        """Observe one output; return the columns it adds to the diagnostics row."""
        return {}

    def stepped(self, state: SimState, dt: float) -> None:
        """Follow a step (of length ``dt``) that reached ``state``."""

    def truncate(self, last_step: int | None) -> None:
        """Forget what was written for the levels after ``last_step`` (``None``: all)."""

    def close(self) -> None:
        """Release what :meth:`open` took."""


class SurfaceObserver(Observer):
    """The mesh columns: area, volume, ``∫½H²``, ``∫K``, χ, genus, components, thinnest feature."""

    name = "surface"
    reads = frozenset({"indicator"})
    on_change = True

    def applies(self, assembly: Assembly) -> bool:
        """Return whether there is an interface to measure."""
        return assembly.backend is not None

    def prepare(self, assembly: Assembly) -> None:
        """Load the ruler's kernels and trimesh (:func:`~eulerian_vesicle.analysis.warm_up`)."""
        if self.every > 0:
            from .. import analysis as geometry

            geometry.warm_up(assembly.backend.indicator_profile)

    def __init__(self, every: int = 1) -> None:
        super().__init__(every)
        self._repeats: dict[str, list] = {}  # warning kind → [count, first t, last t]

    def observe(self, out: Output) -> Mapping[str, Any]:
        """Return the mesh columns of the output's surface.

        The ruler's warnings (an under-resolved surface) are shown once per kind; later
        ones are counted and summed up when the run closes: the columns
        ``thinnest_*_cells`` and ``events.csv`` hold them output by output.
        """
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            m = out.surface()
        for w in caught:
            self._digest(w, out.state.t)
        h = min(out.assembly.grid.spacing)
        return {"mesh_area": m.area, "mesh_volume": m.volume, "mesh_bending_energy": m.bending_energy,
                "mesh_gauss_integral": m.gauss_integral, "euler_characteristic": m.euler_characteristic,
                "genus": m.genus, "components": m.components,
                "thinnest_inside_cells": _cells(m.thinnest_inside, h),
                "thinnest_outside_cells": _cells(m.thinnest_outside, h)}


    def _digest(self, w: warnings.WarningMessage, t: float) -> None:
        """Show a warning the first time its kind (its text before the first digit) occurs; count the rest."""
        text = str(w.message)
        kind = text[:next((i for i, c in enumerate(text) if c.isdigit()), len(text))].rstrip()
        seen = self._repeats.get(kind)
        if seen is None:
            self._repeats[kind] = [0, t, t]
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        else:
            if seen[0] == 0:
                seen[1] = t
            seen[0] += 1
            seen[2] = t

    def close(self) -> None:
        """Sum up the warnings shown once and repeated later."""
        for kind, (count, first, last) in self._repeats.items():
            if count:
                warnings.warn(f"{kind} ...: again at {count} later outputs (t = {first:.6g} to "
                              f"{last:.6g}); diagnostics.csv and events.csv hold each output's figures",
                              RuntimeWarning, stacklevel=2)
        self._repeats = {}


def _cells(length: float, h: float) -> float | None:
    """Return a length in grid spacings (``None``, an empty cell, where there is no surface)."""
    return None if math.isinf(length) else length / h


class TopologyObserver(Observer):
    """Events in ``events.csv``: changes of topology, and of resolution.

    A topology event is a change of (χ, genus, components) between outputs.  A surface
    is under-resolved when the thinner of its inside and outside features is below the
    backend's :meth:`~eulerian_vesicle.model.backend.InterfaceBackend.resolved_width`;
    the first output that is (after one that was not, or at the start) writes an
    ``under-resolved`` event, the first one back above it a ``resolved`` event.
    ``events.csv`` is written (its header at least) whenever the observer is in the
    run, also without an interface.
    """

    name = "topology"
    reads = frozenset({"indicator"})
    on_change = True

    def __init__(self, every: int = 1) -> None:
        super().__init__(every)
        self._log: CsvLog | None = None
        self._under = False  # under-resolved at the last measured output (read back on resume)

    def applies(self, assembly: Assembly) -> bool:
        """Return whether there is an interface to follow."""
        return assembly.backend is not None

    def open(self, ctx: RunContext) -> None:
        """Open ``events.csv`` (emptied unless the run is resumed)."""
        self._log = CsvLog(ctx.run_dir / "events.csv", EVENT_COLUMNS)
        if not ctx.resumed:
            self._log.rows = []
        self._log.write()
        self._read_resolution()

    def observe(self, out: Output) -> Mapping[str, Any]:
        """Record the output's topology and resolution; append the events they reveal."""
        m = out.surface()
        h = min(out.assembly.grid.spacing)
        thinnest = min(m.thinnest_inside, m.thinnest_outside)
        resolved = out.assembly.backend.resolved_width(out.state.interface)
        at = {"thinnest_cells": _cells(thinnest, h), "resolved_cells": resolved / h}
        history = out.tracker.history
        previous_t = history[-1][0] if history else None
        for ev in out.tracker.record(out.state.t, out.state.step, m):
            self._log.append({"t": ev.time, "step": ev.step, "previous_t": ev.previous_time,
                              "kind": "topology",
                              "chi_before": ev.before.euler_characteristic, "genus_before": ev.before.genus,
                              "components_before": ev.before.components,
                              "chi_after": ev.after.euler_characteristic, "genus_after": ev.after.genus,
                              "components_after": ev.after.components, **at})
        under = thinnest < resolved
        if under != self._under:
            invariants = {f"{k}_{w}": v for w in ("before", "after") for k, v in (
                ("chi", m.euler_characteristic), ("genus", m.genus), ("components", m.components))}
            self._log.append({"t": out.state.t, "step": out.state.step, "previous_t": previous_t,
                              "kind": "under-resolved" if under else "resolved", **invariants, **at})
        self._under = under
        return {}

    def _read_resolution(self) -> None:
        """Set the resolution state from the log's last resolution event (a resumed run's)."""
        kinds = [r.get("kind") for r in self._log.rows if r.get("kind") in ("under-resolved", "resolved")]
        self._under = bool(kinds) and kinds[-1] == "under-resolved"

    def truncate(self, last_step: int | None) -> None:
        """Drop the events of levels after ``last_step``."""
        if self._log is not None:
            self._log.truncate_after(-1 if last_step is None else last_step)
            self._read_resolution()


class PlyObserver(Observer):
    """The measured membrane as ``meshes/mesh_<step>.ply`` (none for an empty surface)."""

    name = "ply"
    books_as = "output"
    reads = frozenset({"indicator"})
    on_change = True

    def applies(self, assembly: Assembly) -> bool:
        """Return whether there is an interface to mesh."""
        return assembly.backend is not None

    def open(self, ctx: RunContext) -> None:
        """Remember the run directory."""
        self._dir = ctx.run_dir / "meshes"

    def observe(self, out: Output) -> Mapping[str, Any]:
        """Export the output's mesh."""
        from .. import analysis as geometry

        m = out.surface()
        if not m.empty:
            self._dir.mkdir(parents=True, exist_ok=True)
            geometry.export_ply(m, self._dir / f"mesh_{out.state.step:07d}.ply")
        return {}


@runtime_checkable
class PressureSource(Protocol):
    """A fluid model that has a pressure to write.

    None of the present ones is: they eliminate the pressure by the Leray projection.
    """

    def pressure(self, state: FluidState) -> np.ndarray:
        """Return the pressure, physical ``grid.shape``."""
        ...


def field_arrays(assembly: Assembly, state: SimState) -> dict[str, np.ndarray]:
    """Return the fields of a level: the backend's ``indicator``, the ``velocity``, the ``pressure``.

    Each only where the run has it: no indicator without an interface, no velocity for
    ``fluid.model = "none"``, a pressure only from a fluid that is a :class:`PressureSource`.
    """
    out: dict[str, np.ndarray] = {}
    if assembly.backend is not None:
        out["indicator"] = assembly.backend.indicator(state.interface)
    if state.fluid.u is not None:
        out["velocity"] = state.fluid.u
    if isinstance(assembly.fluid, PressureSource):
        out["pressure"] = assembly.fluid.pressure(state.fluid)
    return out


class FieldsObserver(Observer):
    """The fields as VTK image data, ``fields/fields_<step>.vti``, listed in ``fields.pvd``.

    Off by default (``output.fields_every = 0``); :mod:`eulerian_vesicle.run.vtk` has
    the format.
    """

    name = "fields"
    books_as = "output"
    reads = frozenset({"indicator", "velocity"})

    def __init__(self, every: int = 0) -> None:
        super().__init__(every)
        self._pvd = None

    def open(self, ctx: RunContext) -> None:
        """Open ``fields.pvd`` (emptied unless the run is resumed; none while off)."""
        from .vtk import PvdCollection

        self._ctx = ctx
        if self.every > 0:
            self._pvd = PvdCollection(ctx.run_dir / "fields.pvd", keep=ctx.resumed)
            self._pvd.write()

    def observe(self, out: Output) -> Mapping[str, Any]:
        """Write the output's fields and list them."""
        from .vtk import write_vti

        arrays = field_arrays(out.assembly, out.state)
        if arrays:
            g = out.assembly.grid
            name = f"fields/fields_{out.state.step:07d}.vti"
            write_vti(self._ctx.run_dir / name, arrays, g.spacing, g.origin, time=out.state.t)
            self._pvd.add(out.state.step, out.state.t, name)
        return {}

    def truncate(self, last_step: int | None) -> None:
        """Drop the listed fields of levels after ``last_step``."""
        if self._pvd is not None:
            self._pvd.truncate(last_step)


class ProgressObserver(Observer):
    """A progress bar (tqdm) in simulated time, on a terminal only.

    Parameters
    ----------
    enabled : bool
        ``False`` (a ``quiet`` run): no bar.
    """

    name = "progress"
    books_as = "output"

    def __init__(self, enabled: bool = True) -> None:
        super().__init__(0)
        self.enabled = bool(enabled)
        self._bar = None

    def open(self, ctx: RunContext) -> None:
        """Open the bar at the run's current time (only on a terminal)."""
        if not self.enabled or not sys.stderr.isatty():
            return
        from tqdm import tqdm

        tc = ctx.assembly.scene.time
        self._bar = tqdm(total=tc.t_end, initial=ctx.t0, unit="t", unit_scale=False, dynamic_ncols=True,
                         bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]")

    def stepped(self, state: SimState, dt: float) -> None:
        """Move the bar to ``state.t``."""
        if self._bar is not None:
            self._bar.set_postfix_str(f"dt={dt:.3g}", refresh=False)
            self._bar.update(state.t - self._bar.n)

    def close(self) -> None:
        """Close the bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def topology_changed(out: Output) -> bool:
    """Return whether the digital χ of the output's indicator differs from the previous output's.

    The run's topology trigger: an output outside the mesh cadence is measured when
    this is true.  The output's χ is recorded in ``out.tracker`` for the next call.

    With ``output.mesh_every = K > 1`` the surface is measured at every K-th output
    only; a topology event would then be seen up to ``K − 1`` outputs late.  At every
    output the trigger takes the Euler characteristic of the indicator's digital set
    (:func:`~eulerian_vesicle.analysis.topology.digital_euler_characteristic`: one
    compiled pass, 0.1–0.3 ms at 48³–64³, against 15–50 ms for a measurement) and, when
    it differs from the previous output's, the observers that measure the surface
    (``on_change``) observe this output too.  The event's ``t`` is then the first output
    with the new topology, as with ``mesh_every = 1``, wherever the digital set and the
    mesh change together; a change the digital χ does not see (one that keeps
    components − genus, or an ambiguous cube the two resolve differently) is still found
    at the next cadence output.  In a parallel run each process counts its slab with
    the next plane (:meth:`~eulerian_vesicle.numerics.decomposition.Decomposition.ring_planes`)
    and one sum joins them.  The previous output's χ lives in the run's
    :class:`~eulerian_vesicle.analysis.topology.TopologyTracker`, so that a resumed run,
    and a step rolled back, compare with what the uninterrupted run would.
    """
    from ..analysis.topology import digital_euler_characteristic

    a = out.assembly
    field = a.backend.indicator(out.state.interface)
    d = a.grid.decomposition
    if d.distributed:
        n0 = a.grid.shape[0]
        after = d.ring_planes(field, d.real_spans[0][1], 1, n0)
        chi = int(d.sum(np.array(digital_euler_characteristic(field, 0.0, after=after))))
    else:
        chi = digital_euler_characteristic(field)
    tracker = out.tracker
    before, tracker.digital_euler_characteristic = tracker.digital_euler_characteristic, chi
    return before is not None and chi != before


#: The observers :func:`default_observers` builds, by name.
OBSERVERS = ("surface", "topology", "ply", "fields", "progress")


def default_observers(scene: Scene, *, quiet: bool = False, off: Iterable[str] = ()) -> list[Observer]:
    """Return the observers a scene's ``[output]`` table asks for, less those named in ``off``.

    Parameters
    ----------
    scene : Scene
    quiet : bool
        No progress bar.
    off : iterable of str
        Names (:data:`OBSERVERS`) to switch off for this run.
    """
    off = set(off)
    unknown = off - set(OBSERVERS)
    if unknown:
        raise ValueError(f"no observer named {', '.join(sorted(unknown))}; "
                         f"the observers are {', '.join(OBSERVERS)}")
    o = scene.output
    made = {
        "surface": SurfaceObserver(o.mesh_every),
        "topology": TopologyObserver(o.mesh_every),
        "ply": PlyObserver(o.mesh_every if o.ply else 0),
        "fields": FieldsObserver(o.fields_every),
        "progress": ProgressObserver(not quiet),
    }
    return [ob for name, ob in made.items() if name not in off]
