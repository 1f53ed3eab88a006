"""The simulation: a scene stepped through time, and the run directory it writes.

A step flows one way: the clock chooses ``Δt`` (:mod:`.clock`), the coupling advances
fluid and interface and returns the record of the level it left
(:class:`~eulerian_vesicle.model.coupling.Coupling`), the guards check that record
(:mod:`.guards`), the ledger books it, and at an output the observers see the level
(:mod:`.observers`); only then is the new level committed.  A step interrupted
anywhere (Ctrl-C, a blow-up, a crash) leaves the simulation at its last committed
level, and checkpoints are written only from committed levels (:mod:`.checkpoint`), so
a resumed run books every level exactly once.

:meth:`Simulation.run` runs to ``time.t_end`` into a run directory::

    scene.toml          the resolved scene (overrides and backend switch applied)
    diagnostics.csv     one row per output (columns: run.columns.DIAGNOSTIC_COLUMNS)
    events.csv          topology changes seen between outputs
    meshes/*.ply        the membrane at output steps (marching cubes, measured)
    fields.pvd, fields/*.vti   the fields at output steps (output.fields_every; off by default)
    checkpoint.npz      the last checkpoint (atomic, pickle-free)
    summary.json        versions, timings, peak memory, final figures, status

``docs/run_directory.md`` describes every file and every column, with units.
"""

from __future__ import annotations

import json
import time
import tomllib
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

from ..model.coupling import LevelRecord, SimState
from ..model.energy_terms import UnregisteredEnergyTerm, term_columns, unregistered
from ..model.ledger import EnergyLedger, LedgerRow
from ..storage import CsvLog, RunFileError, atomic_write_text, read_csv
from .assembly import Assembly, assemble
from .checkpoint import (
    CheckpointError,
    FluidStateCodec,
    RunCounters,
    SimStateCodec,
    Snapshot,
    checkpoint_arrays,
    checkpoint_header,
    snapshot_from_parts,
    split_parts,
    write_checkpoint,
)
from .clock import TIME_TOLERANCE, TimeController
from .collective import (
    agree,
    read_checkpoint_on_root,
    save_gathered_checkpoint,
    scatter_checkpoint,
    world_decomposition,
)
from .columns import DIAGNOSTIC_COLUMNS, EVENT_COLUMNS
from .guards import BlowUp, Guards, StepCollapse
from .observers import Observer, Output, RunContext, default_observers, topology_changed
from .provenance import reset_peak_memory, summary
from .rundir import RunDirectoryError, prepare_run_dir, run_entries_in
from .scene import Scene, SceneWarning, parse_scene

__all__ = ["Simulation", "RunResult", "STATUSES", "RESUMABLE_CHANGES", "ResumeError", "RunDirectoryWarning",
           "check_resume_changes", "read_scene_file", "checkpoint_scene"]

#: The statuses of a run (``summary.json``'s ``status``).
STATUSES = ("completed", "interrupted", "blew-up", "step-collapsed")

#: Scene keys a resumed run may change (every other change is refused, naming the key):
#: the end time and the output cadence, and ``time.dt_min`` (a step collapse's remedy;
#: it changes no step, only where the run gives up).
RESUMABLE_CHANGES = ("name", "description", "time.t_end", "time.output_interval", "time.dt_min", "output.")


class RunDirectoryWarning(UserWarning):
    """A simulation writes into a directory that holds an earlier run's files."""


class ResumeError(CheckpointError):
    """A resume that would change the run (a scene key other than :data:`RESUMABLE_CHANGES`)."""


def _flatten(doc, prefix: str = "") -> dict:
    out = {}
    for k, v in dict(doc).items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def resumable(key: str) -> bool:
    """Return whether a resumed run may change the scene key ``key`` (:data:`RESUMABLE_CHANGES`)."""
    return any(key == a or (a.endswith(".") and key.startswith(a)) for a in RESUMABLE_CHANGES)


def check_resume_changes(before: Scene, after: Scene) -> None:
    """Refuse a resumed scene that differs from the checkpoint's in a key a resume may not change.

    Raises
    ------
    ResumeError
        Naming each such key with both values.
    """
    a, b = _flatten(before.raw), _flatten(after.raw)
    changed = sorted(k for k in set(a) | set(b) if a.get(k, "<unset>") != b.get(k, "<unset>"))
    refused = [k for k in changed if not resumable(k)]
    if not refused:
        return
    same = (replace(before, name="", description="", time=after.time, output=after.output, warnings=()) ==
            replace(after, name="", description="", warnings=()))
    if same:  # the same values, only written out (a default made explicit)
        return
    listed = "; ".join(f"'{k}' = {a.get(k, '<unset>')!r} -> {b.get(k, '<unset>')!r}" for k in refused)
    raise ResumeError(f"resuming would change scene key{'s' if len(refused) > 1 else ''} {listed}: a "
                      "resumed run may change only time.t_end, time.output_interval, time.dt_min and "
                      "[output]; start a new run (another --out) to change the rest")

_BESIDE = object()  # from_checkpoint's default run_dir: the checkpoint's folder


@dataclass(frozen=True)
class RunResult:
    """What :meth:`Simulation.run` returns.

    Attributes
    ----------
    status : str
        One of :data:`STATUSES`.
    run_dir : Path
    steps : int
        The step the run stopped at.
    t : float
        Its time.
    summary : dict
        The content of ``summary.json``.
    signal : int or None
        The signal that stopped an ``"interrupted"`` run through ``run(stop=...)``.
    """

    status: str
    run_dir: Path
    steps: int
    t: float
    summary: dict
    signal: int | None = None


class Simulation:
    """A scene stepped through time.

    Parameters
    ----------
    scene : Scene
    run_dir : path, optional
        Where the outputs, checkpoints and summary go.  ``None``: nothing is written
        (the ledger and the guards still run); :meth:`run` needs one.
    observers : sequence of Observer, optional
        What a run writes at its outputs; default :func:`~.observers.default_observers`
        of the scene with a ``run_dir``, none without.
    quiet : bool
        No progress bar (it is also off when stderr is not a terminal).
    overwrite : bool or None
        What a new run does with a ``run_dir`` that is not empty
        (:func:`~.rundir.prepare_run_dir`): ``False`` refuses it
        (:class:`~.rundir.RunDirectoryError`, before anything is written), ``True``
        clears the earlier run's files first; ``None`` (the default) writes into it, with
        a :class:`RunDirectoryWarning` when it holds an earlier run's files.  The
        command line never mixes (``--overwrite``).

    Attributes
    ----------
    scene : Scene
    assembly : Assembly
        The grid, FFT, fluid, backend, zone and coupling.
    ledger : EnergyLedger
        Every level booked so far.
    tracker : TopologyTracker or None
        The topology seen at the outputs (``None`` without an interface).
    observers : list of Observer

    Examples
    --------
    >>> sim = Simulation(load_scene("ellipsoid_relaxation"))     # doctest: +SKIP
    >>> rec = sim.step()                    # the record of level 0   # doctest: +SKIP
    >>> sim.advance_to(1.2).t                                     # doctest: +SKIP
    1.2
    >>> Simulation(scene, "runs/x").run().status                  # doctest: +SKIP
    'completed'
    """

    def __init__(self, scene: Scene, run_dir: str | Path | None = None, *,
                 observers: Sequence[Observer] | None = None, quiet: bool = False,
                 overwrite: bool | None = None) -> None:
        self._overwrite = overwrite
        if run_dir is not None and overwrite is not None:  # refused before anything is built
            prepare_run_dir(Path(run_dir), "overwrite" if overwrite else "new", clear=False)
        self._setup(scene, run_dir, observers, quiet)
        ledger = self.assembly.new_ledger()
        tracker = self._new_tracker()
        self._restore(Snapshot(self.assembly.initial_state(), ledger.to_arrays(),
                               {} if tracker is None else tracker.to_arrays(), RunCounters()))
        self._resumed = False
        #: Seconds from the start of the construction to a ready level: assembly (FFT
        #: plans, operators), the initial fields and their first functionals.
        self.startup_time = time.perf_counter() - self._setup_started

    @classmethod
    def from_checkpoint(cls, path: str | Path, *, run_dir=_BESIDE, scene: Scene | None = None,
                        observers: Sequence[Observer] | None = None, quiet: bool = False) -> "Simulation":
        """Go on from a checkpoint: a ``checkpoint.npz`` or a run directory that holds one.

        Parameters
        ----------
        path : path
        run_dir : path or None, optional
            Default: the folder that holds the checkpoint (a resumed run goes on in its
            own directory); ``None``: write nothing.
        scene : Scene, optional
            Default: the ``scene.toml`` beside the checkpoint (a changed ``time.dt_min``,
            ``time.t_end`` or output cadence applies), else the scene the checkpoint
            holds.  Either way only :data:`RESUMABLE_CHANGES` may differ from the
            checkpoint's own scene (:func:`check_resume_changes`).
        observers, quiet
            As for the constructor.

        Raises
        ------
        FileNotFoundError
            No checkpoint at ``path``.
        CheckpointError
            The checkpoint is of another format, grid or backend than the scene, or is
            damaged or incomplete (the message names the file).
        ResumeError
            The scene changes a key a resume may not change.
        """
        path = Path(path)
        file = path / "checkpoint.npz" if path.is_dir() else path
        header, parts = read_checkpoint_on_root(file, world_decomposition(), asked=path)
        return cls._from_parts(file, header, parts, run_dir=run_dir, scene=scene, observers=observers,
                               quiet=quiet)

    @classmethod
    def _from_parts(cls, file: Path, header: dict, parts: dict, *, run_dir=_BESIDE,
                    scene: Scene | None = None, observers: Sequence[Observer] | None = None,
                    quiet: bool = False) -> "Simulation":
        """:meth:`from_checkpoint` of a checkpoint already read (``read_checkpoint(file)``)."""
        folder = file.parent
        own = checkpoint_scene(header, file)
        if scene is None:
            scene = own
            beside = folder / "scene.toml"
            if beside.exists():
                scene = read_scene_file(beside)
        if list(scene.grid.shape) != list(header["grid"]) or scene.backend.name != header["backend"]:
            raise CheckpointError(f"{file} holds a {header['backend']} run on a {header['grid']} grid; "
                                  f"the scene is a {scene.backend.name} run on {list(scene.grid.shape)}")
        if own is not None:
            check_resume_changes(own, scene)
        sim = cls.__new__(cls)
        sim._overwrite = None
        sim._setup(scene, folder if run_dir is _BESIDE else run_dir, observers, quiet)
        grid = sim.assembly.grid
        if grid.decomposition.distributed:  # the root reads, each takes its slabs
            parts = split_parts(scatter_checkpoint(file, parts, grid))
        try:
            snapshot = snapshot_from_parts(parts, sim._codec)
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            raise CheckpointError(f"{file} is incomplete or damaged (no usable {exc}); no run can resume "
                                  "from it") from None
        if snapshot.state.t > scene.time.t_end * (1 + TIME_TOLERANCE):
            raise ResumeError(f"time.t_end = {scene.time.t_end!r} is before the checkpoint's t = "
                              f"{snapshot.state.t!r} ({file}): a resumed run can only go on from there")
        tc, st = scene.time, snapshot.state
        if (tc.cfl is None and st.t < tc.t_end * (1 - TIME_TOLERANCE)
                and abs(st.t - st.step * tc.dt) > TIME_TOLERANCE * max(abs(st.t), tc.dt)):
            raise ResumeError(f"time.t_end = {tc.t_end!r}: the run ended at t = {st.t!r} with a shortened "
                              f"last step (not a whole number of steps time.dt = {tc.dt!r}), so its "
                              "fixed-step clock cannot go on; rerun with a time.t_end that is a multiple of "
                              "time.dt")
        sim._restore(snapshot)
        sim._resumed = True
        sim._checkpointed_step = snapshot.state.step
        sim.startup_time = time.perf_counter() - sim._setup_started
        return sim

    def _setup(self, scene: Scene, run_dir, observers, quiet: bool) -> None:
        import tomli_w

        self._setup_started = time.perf_counter()
        self.scene = scene
        self.run_dir = None if run_dir is None else Path(run_dir)
        self.quiet = quiet
        self._peak_memory_is_own = reset_peak_memory()
        self.assembly: Assembly = assemble(scene)
        #: This process's part of the run (docs/parallel.md): the root (rank 0, and the
        #: only process of a serial run) writes the run directory.
        self._parallel = self.assembly.grid.decomposition
        self._use_threads()  # before the first kernel runs: a level's bits must not depend on history
        self.clock = TimeController(scene.time)
        a = self.assembly
        self.guards = Guards(a.grid, a.backend, scene.numerics.runaway_factor)
        self._codec = SimStateCodec(FluidStateCodec(a.fluid, a.transform), a.backend)
        if observers is None:
            observers = default_observers(scene, quiet=quiet) if self.run_dir is not None else []
        elif observers and self.run_dir is None:
            raise ValueError("observers write into a run directory: give the simulation a run_dir")
        self.observers: list[Observer] = list(observers)
        self._active = [ob for ob in self.observers if ob.applies(a)]
        o = scene.output
        watch = any(ob.on_change and ob.every > 1 for ob in self._active)
        #: the topology trigger (observers.topology_changed) runs at every output
        self._watch_topology = bool(o.measure_on_change and watch and a.backend is not None)
        for ob in self._active if self._parallel.is_root else ():  # only the root observes
            ob.prepare(a)  # imports and kernels: start-up, not the first output's measurement
        self._scene_toml = tomli_w.dumps(dict(scene.raw))
        self._diag: CsvLog | None = None
        self._opened = False
        self._checkpointed_step: int | None = None

    def _use_threads(self) -> None:
        """Run the compiled kernels on the run's thread count (their reductions' order depends on it).

        Set at every step, not once: another simulation in the process (a study's
        worker) may have changed it, and a resumed run must sum as the first leg did.
        """
        from ..model.fluid_kernels import use_threads

        use_threads(self.assembly.transform.threads)

    def _new_tracker(self):
        if self.assembly.backend is None:
            return None
        from ..analysis import TopologyTracker

        return TopologyTracker()

    # -- the committed level -------------------------------------------------------------
    @property
    def state(self) -> SimState:
        """The current (committed) level."""
        return self._committed.state

    def _restore(self, snapshot: Snapshot) -> None:
        """Make ``snapshot`` the current level, with its ledger, tracker and counters."""
        self._committed = snapshot
        self.ledger = EnergyLedger.from_arrays(snapshot.ledger)
        self.tracker = None
        if self.assembly.backend is not None:
            from ..analysis import TopologyTracker

            topology = snapshot.topology
            self.tracker = TopologyTracker.from_arrays(topology) if topology else TopologyTracker()
        self._counters = snapshot.counters

    def _commit(self, state: SimState, booked: bool, t_enter: float) -> None:
        c = replace(self._counters, wall_time=self._counters.wall_time + time.perf_counter() - t_enter)
        self._counters = c
        topology = self._committed.topology
        if booked and self.tracker is not None:
            topology = self.tracker.to_arrays()
        self._committed = Snapshot(state, self.ledger.to_arrays(), topology, c)

    def _rollback(self) -> None:
        """Return to the committed level, dropping what an unfinished step wrote."""
        self._restore(self._committed)
        self._truncate_outputs()

    def _truncate_outputs(self) -> None:
        if not self._opened or self.run_dir is None or not self._parallel.is_root:
            return
        last = self.ledger.last_step
        self._diag.truncate_after(-1 if last is None else last)
        for ob in self.observers:
            ob.truncate(last)

    # -- one step --------------------------------------------------------------------------
    def step(self) -> LevelRecord:
        """Take one step with the ``Δt`` the scene's clock chooses.

        Returns
        -------
        LevelRecord
            The record of the level the step started from (the coupling's convention).

        Raises
        ------
        BlowUp, StepCollapse
            The guards' verdict; the simulation stays at the level it started from.
        RuntimeError
            The simulation is at ``time.t_end``.
        """
        if self.clock.reached(self.state):
            raise RuntimeError(f"the simulation is at time.t_end = {self.scene.time.t_end!r}")
        return self._step(None)

    def advance_to(self, t: float) -> SimState:
        """Step until time ``t`` (``≤ time.t_end``); return the level reached.

        An adaptive step lands on ``t``; a fixed step reaches the first level
        ``n Δt ≥ t``.
        """
        if t > self.scene.time.t_end * (1 + TIME_TOLERANCE):
            raise ValueError(f"advance_to({t!r}) is past time.t_end = {self.scene.time.t_end!r}")
        while not self.clock.reached(self.state, t):
            self._step(t)
        return self.state

    def _step(self, t_stop: float | None) -> LevelRecord:
        t_enter = time.perf_counter()
        self._open()
        self._use_threads()
        state = self.state
        try:
            if self._checkpoint_due(state):
                self.checkpoint()
            dt, t_new = self.clock.next_step(state, self.assembly.coupling, t_stop)
            new_state, rec = self.assembly.coupling.step(state, dt, t_new)
            booked = self._conclude(state, rec, dt, t_enter)
            self._commit(new_state, booked, t_enter)
        except BaseException:
            self._safe_rollback()
            raise
        for ob in self._active:
            ob.stepped(new_state, dt)
        return rec

    def _safe_rollback(self) -> None:
        """Roll back; a file system that failed the step may fail the rollback's rewrites too.

        The committed level is restored in memory in any case; the files a failed
        rewrite leaves hold at most rows of levels after it, which a resume drops.
        """
        try:
            self._rollback()
        except OSError:
            self._restore(self._committed)

    def _checkpoint_due(self, state: SimState) -> bool:
        """Say whether to checkpoint before stepping from ``state``: every ``checkpoint_every``-th output."""
        return (self.run_dir is not None and self._checkpointed_step != state.step
                and self.ledger.last_step != state.step and self.clock.is_output(state)
                and self._counters.outputs % self.scene.output.checkpoint_every == 0)

    def _conclude(self, state: SimState, rec: LevelRecord, dt: float, t_enter: float) -> bool:
        """Check and book ``rec`` (the level of ``state``), observe it at an output.

        Returns False for a level the ledger has booked already (a finished run's last).
        """
        last = self.ledger.last_step
        if last is not None and rec.step <= last:
            self.ledger.amend_last(rec)  # an extended run's last level: now with its step's rates
            return False
        c = self._counters
        scale = c.energy_scale
        if scale is None:
            scale = abs(self.guards.guarded_energy(rec, self.ledger))
        self.guards.check(rec, state, dt, scale, self.ledger)
        row = self.ledger.add(rec)
        c = replace(c, energy_scale=scale)
        if self.clock.is_output(state):
            c = self._output(state, rec, row, c, t_enter)
        self._counters = c
        return True

    def _output(self, state: SimState, rec: LevelRecord, row: LedgerRow | None, c: RunCounters,
                t_enter: float) -> RunCounters:
        out = Output(c.outputs, state, rec, row, c.wall_time + time.perf_counter() - t_enter, self.assembly,
                     self.tracker)
        cols = self._row(out)
        t0 = time.perf_counter()
        changed = self._watch_topology and topology_changed(out)  # on every process alike
        due = [ob for ob in self._active if ob.due(out.index) or (changed and ob.on_change and ob.every > 0)]
        if self._parallel.distributed and due:
            from .gathered import gathered_output

            out = gathered_output(out, due)  # collective: the fields the observers read, on the root
        writing = 0.0
        if out is not None:
            for ob in due:
                t1 = time.perf_counter()
                cols.update(ob.observe(out))
                if ob.books_as == "output":
                    writing += time.perf_counter() - t1
        spent = time.perf_counter() - t0 - writing
        if self._diag is not None:
            self._diag.append(cols)
        return replace(c, outputs=c.outputs + 1, observer_time=c.observer_time + spent,
                       output_time=c.output_time + writing)

    def _row(self, out: Output) -> dict:
        """Return the diagnostics row's own columns (the observers add theirs)."""
        st, rec = out.state, out.record
        has_interface = self.assembly.backend is not None
        row = {
            "step": st.step, "t": st.t, "dt": st.fluid.dt_prev if st.step else None,
            "kinetic_energy": rec.kinetic_energy, "viscous_dissipation": rec.viscous_dissipation,
            "force_power": rec.force_power,
            "area": rec.area if has_interface else None,
            "volume": rec.volume if has_interface else None,
            "wall_time": out.wall_time,
        }
        if has_interface:
            row.update(interface_energy=rec.interface_energy_total,
                       interface_dissipation=rec.interface_dissipation,
                       upkeep_energy_change=rec.upkeep_energy_change)
            row.update(term_columns(rec.interface_energy))  # one column per declared term
            for name in unregistered(rec.interface_energy):  # shown once per name (warnings' registry)
                warnings.warn(f"energy term {name!r} is not declared in eulerian_vesicle.model.energy_terms: "
                              "it counts in interface_energy but has no column of its own",
                              UnregisteredEnergyTerm, stacklevel=2)
        if self.assembly.zone is not None:
            row.update(zone_power=rec.zone_power, zone_energy_change=rec.zone_energy_change)
        if st.step > 0 and out.ledger_row is not None:
            row.update(ledger_residual=out.ledger_row.ledger_residual, dt=out.ledger_row.dt)
        return row

    # -- files -------------------------------------------------------------------------------
    def checkpoint(self, path: str | Path | None = None) -> Path:
        """Write the current level to ``path`` (default ``run_dir/checkpoint.npz``).

        Always a level between steps with its complete bookkeeping: the file resumes
        (:meth:`from_checkpoint`) exactly where this simulation stands.
        """
        if path is None:
            if self.run_dir is None:
                raise ValueError("checkpoint() needs a path: the simulation has no run_dir")
            path = self.run_dir / "checkpoint.npz"
        header = {"grid": list(self.scene.grid.shape), "backend": self.scene.backend.name,
                  "scene": self._scene_toml}
        if self._parallel.distributed:  # the fields gathered to the root one by one, the serial format
            save_gathered_checkpoint(path, checkpoint_header(self._committed, header),
                                     checkpoint_arrays(self._committed, self._codec), self.assembly.grid)
            out = Path(path)
        else:
            out = write_checkpoint(path, self._committed, self._codec, header)
        if self.run_dir is not None and Path(path) == self.run_dir / "checkpoint.npz":
            self._checkpointed_step = self.state.step
        return out

    def _open(self) -> None:
        """Start the run directory (or take it up again) before the first step."""
        if self._opened:
            return
        self._opened = True
        if self.run_dir is None:
            return
        agree(self._parallel, self._open_files, (RunFileError, OSError, CheckpointError, RunDirectoryError))

    def _open_files(self) -> None:
        """Open the run directory's files and the observers' (the root's part of :meth:`_open`)."""
        d = self.run_dir
        if self._resumed:
            prepare_run_dir(d, "resume")  # also removes the temporary files a killed writer left
        elif self._overwrite is not None:
            prepare_run_dir(d, "overwrite" if self._overwrite else "new")
        elif d.is_dir():
            ours = [n for n in run_entries_in(d)[0] if not n.startswith(".")]
            if ours:
                warnings.warn(f"{d} holds an earlier run's files ({', '.join(ours)}): this run writes over "
                              "and beside them; pass overwrite=True to clear them or False to refuse "
                              "(the command line refuses without --overwrite)", RunDirectoryWarning,
                              stacklevel=3)
        if self._resumed:  # read (and so check) every file a resume keeps before writing any
            self._diag = CsvLog(d / "diagnostics.csv", DIAGNOSTIC_COLUMNS)
            if (d / "events.csv").exists():
                CsvLog(d / "events.csv", EVENT_COLUMNS)
            if (d / "fields.pvd").exists():
                from .vtk import PvdCollection

                PvdCollection(d / "fields.pvd", keep=True)
        d.mkdir(parents=True, exist_ok=True)
        if not self._resumed or not (d / "scene.toml").exists():
            atomic_write_text(d / "scene.toml", self._scene_toml)
        elif self._scene_toml != _read_text(d / "scene.toml"):
            atomic_write_text(d / "scene.toml", self._scene_toml)  # a resume's new t_end or cadence
        if not self._resumed:
            self._diag = CsvLog(d / "diagnostics.csv", DIAGNOSTIC_COLUMNS)
            self._diag.rows = []
        else:
            self._check_rows_against_checkpoint()
        self._diag.write()
        ctx = RunContext(d, self.assembly, self._resumed, self.state.t)
        for ob in self.observers:
            ob.open(ctx)
        if self._resumed:
            self._truncate_outputs()

    def _check_rows_against_checkpoint(self) -> None:
        """Warn when ``diagnostics.csv`` lacks rows the checkpoint says were written.

        A file system that lost the last rewrite of the CSV but kept a later checkpoint
        (no ordering between files: see docs/reliability.md) leaves a gap that a resume
        cannot fill; the run goes on, and says so.
        """
        last = self.ledger.last_step
        kept = [r for r in self._diag.rows if last is not None and int(r["step"]) <= last]
        expected = self._counters.outputs
        if len(kept) < expected:
            warnings.warn(f"{self._diag.path} holds {len(kept)} rows up to step {last}, but the checkpoint "
                          f"counts {expected} outputs: rows were lost (a write the file system did not "
                          "keep); the run goes on from the checkpoint", RunDirectoryWarning, stacklevel=3)

    def close(self) -> None:
        """Release what the observers hold (the progress bar); :meth:`run` does it itself."""
        for ob in self.observers:
            ob.close()

    # -- the whole run -------------------------------------------------------------------------
    def _finish(self) -> None:
        """Book and observe the last level, then checkpoint it."""
        t_enter = time.perf_counter()
        state = self.state
        if self.ledger.last_step != state.step:
            try:
                self._use_threads()
                rec = self.assembly.coupling.record(state)
                booked = self._conclude(state, rec, state.fluid.dt_prev or 0.0, t_enter)
                self._commit(state, booked, t_enter)
            except BaseException:
                self._safe_rollback()
                raise
            t_enter = time.perf_counter()
        self.checkpoint()
        c = replace(self._counters, wall_time=self._counters.wall_time + time.perf_counter() - t_enter)
        self._counters = c
        self._committed = replace(self._committed, counters=c)

    def run(self, stop: Callable[[], int | None] | None = None,
            on_step: Callable[["Simulation"], None] | None = None) -> RunResult:
        """Run to ``time.t_end`` into the run directory (also after a resume).

        Ctrl-C (status "interrupted") and a step collapse ("step-collapsed") write a
        checkpoint of the level the run stopped at; a blow-up ("blew-up") keeps the last
        checkpoint and every output before the bad level.  ``summary.json`` is written
        in every case but a crash (an exception other than these), which propagates.

        Parameters
        ----------
        stop : callable, optional
            Asked after every step; a signal number (not ``None``) stops the run there:
            the step is finished, a checkpoint written, the status "interrupted"
            (:class:`~.signals.SignalGuard` is such a callable).
        on_step : callable, optional
            Called with the simulation after every step (the command line writes the
            kernels' compile stamps after the first).
        """
        if self.run_dir is None:
            raise ValueError("run() writes a run directory: give the simulation a run_dir")
        status, blowup, stopped_by = "completed", None, None
        try:
            self._open()
            while not self.clock.reached(self.state):
                self._step(None)
                if on_step is not None:
                    on_step(self)
                stopped_by = stop() if stop is not None else None
                if self._parallel.distributed:  # every process stops at the same step
                    said = int(self._parallel.max(float(stopped_by or 0)))
                    stopped_by = said or None
                if stopped_by is not None:
                    status = "interrupted"
                    self.checkpoint()
                    break
            else:
                self._finish()
        except StepCollapse as exc:
            status, blowup = "step-collapsed", exc
            self.checkpoint()  # the state is good: a run can resume from it with a smaller dt_min
        except BlowUp as exc:
            status, blowup = "blew-up", exc
        except KeyboardInterrupt as exc:
            status = "interrupted"
            stopped_by = getattr(exc, "signum", None)
            self.checkpoint()
        finally:
            self.close()
        state, c = self.state, self._counters
        if not self._parallel.is_root:
            return RunResult(status, self.run_dir, state.step, state.t, _blowup_only(blowup), stopped_by)
        events_path = self.run_dir / "events.csv"
        content = summary(
            scene=self.scene, status=status, steps=state.step, t=state.t, wall_time=c.wall_time,
            observer_time=c.observer_time, output_time=c.output_time,
            peak_memory_is_own=self._peak_memory_is_own,
            fft_threads=self.assembly.transform.threads, max_abs_ledger_residual=self.ledger.max_abs_residual,
            final=self._diag.rows[-1] if self._diag is not None and self._diag.rows else {},
            events=read_csv(events_path) if events_path.exists() else [], blowup=blowup,
            rows=self._diag.rows if self._diag is not None else (),
            signal=None if stopped_by is None else _signal_name(stopped_by),
            memory_estimate_bytes=_memory_estimate(self.scene), startup_time=self.startup_time,
            processes=self._parallel.size,
        )
        atomic_write_text(self.run_dir / "summary.json", json.dumps(content, indent=2, default=float))
        return RunResult(status, self.run_dir, state.step, state.t, content, stopped_by)


def _blowup_only(blowup) -> dict:
    """Return the part of a summary a process other than the root reports (the blow-up's message)."""
    return {} if blowup is None else {"blow_up": {"message": str(blowup)}}


def _signal_name(signum: int) -> str:
    from .signals import signal_name

    return signal_name(signum)


def _memory_estimate(scene: Scene) -> int:
    from .memory import estimate

    return estimate(scene).total_bytes


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None


def read_scene_file(path: Path) -> Scene:
    """Read a run directory's ``scene.toml`` (SceneWarnings silenced: they were shown at the start).

    Raises
    ------
    RunFileError
        The file cannot be read or is not TOML (the message names it).
    SceneError
        It is TOML but not a valid scene.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise RunFileError(f"{path} is not UTF-8 text: the run directory's scene is damaged") from None
    except IsADirectoryError:
        raise RunFileError(f"{path} is a directory, not the run's scene file") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RunFileError(f"{path} is not valid TOML ({exc}): the run directory's scene is damaged; "
                           "restore it, or delete it to resume with the scene the checkpoint holds") from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return parse_scene(doc, origin=str(path))


def checkpoint_scene(header: dict, file: Path) -> Scene | None:
    """Return the scene a checkpoint's header holds (``None`` if it holds none)."""
    text = header.get("scene")
    if not isinstance(text, str):
        return None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CheckpointError(f"{file}: the scene in its header is not valid TOML ({exc}): the file is "
                              "damaged") from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return parse_scene(doc, origin=str(file))
