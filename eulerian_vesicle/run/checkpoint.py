"""Checkpoints: each component serializes its own state through one protocol.

The protocol is :class:`ArrayCodec`: ``to_arrays(value)`` gives named arrays (scalars
as 0-d arrays), ``from_arrays(arrays)`` gives the value back.  The codecs of a run:

========== ======================================= ===============================
part       value                                   codec
========== ======================================= ===============================
level      the :class:`~.coupling.SimState` clock  :class:`SimStateCodec`
fluid      the :class:`~.fluid.FluidState`         :class:`FluidStateCodec`
interface  the backend's state                     the backend itself
ledger     the :class:`~.energy.EnergyLedger`      the class (``to_arrays``/``from_arrays``)
topology   the :class:`~.geometry.TopologyTracker` the class
loop       the loop's :class:`RunCounters`         the class
========== ======================================= ===============================

A checkpoint holds one :class:`Snapshot`: a level *between* steps, whose bookkeeping
is complete (the ledger has booked, and the observers have seen, every level before
it, and the level itself only once a run has finished), so that a resumed run books
each level exactly once.  The file is the pickle-free, atomic ``checkpoint.npz`` of
:func:`eulerian_vesicle.storage.save_checkpoint`: the arrays of part ``p`` under
``p/<name>``, and a JSON header with the format, the clock, the grid, the backend and
the resolved scene (TOML text).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping, Protocol, TypeVar

import numpy as np

from ..model.backend import InterfaceBackend
from ..model.coupling import SimState
from ..model.fluid import FluidSolver, FluidState
from ..numerics.fft import Transform
from ..numerics.timestepping import history_from_arrays, history_to_arrays
from ..storage import (
    CheckpointError,
    array_to_names,
    checkpoint_members,
    load_checkpoint,
    names_to_array,
    save_checkpoint,
)

__all__ = [
    "ArrayCodec",
    "FluidStateCodec",
    "SimStateCodec",
    "RunCounters",
    "Snapshot",
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "write_checkpoint",
    "read_checkpoint",
    "read_checkpoint_header",
    "checkpoint_arrays",
    "checkpoint_header",
]

T = TypeVar("T")

#: The header's ``format``: a checkpoint of another format is refused with a message.
CHECKPOINT_FORMAT = "eulerian-vesicle checkpoint 2"


class ArrayCodec(Protocol[T]):
    """Turns a component's state into named arrays and back (no pickle)."""

    def to_arrays(self, value: T) -> dict[str, np.ndarray]:
        """Return ``value`` as named arrays (scalars as 0-d arrays)."""
        ...

    def from_arrays(self, arrays: Mapping[str, np.ndarray]) -> T:
        """Return the value :meth:`to_arrays` saved."""
        ...


class FluidStateCodec:
    """The codec of a fluid's state: ``û`` and ``u`` (where the model has them), the scheme's history.

    The physical ``u`` is stored beside ``û`` (as the step computed it, so that a
    resumed run is bit-identical); a prescribed flow's is the flow at the level's time
    (``fluid.initial_state(None, t)``).

    Parameters
    ----------
    fluid : FluidSolver
    transform : Transform
    """

    def __init__(self, fluid: FluidSolver, transform: Transform) -> None:
        self.fluid = fluid
        self.transform = transform

    def to_arrays(self, value: FluidState) -> dict[str, np.ndarray]:
        """Return the fluid state as named arrays.

        ``t``, ``dt_prev`` (absent: none), ``u_hat`` with ``u``, and ``history<j>`` with
        their steps.
        """
        out = {"t": np.array(value.t), **history_to_arrays(value.history)}
        if value.dt_prev is not None:
            out["dt_prev"] = np.array(value.dt_prev)
        if value.u_hat is not None:
            out["u_hat"] = value.u_hat
            # u as the step left it: the step's backward FFT folds 1/N into its own pass,
            # so ``backward(u_hat)`` differs in the last bit and a resume would not be
            # bit-identical (tests/test_resume.py)
            out["u"] = value.u
        return out

    def from_arrays(self, arrays: Mapping[str, np.ndarray]) -> FluidState:
        """Return the fluid state :meth:`to_arrays` saved."""
        t = float(arrays["t"])
        dt_prev = float(arrays["dt_prev"]) if "dt_prev" in arrays else None
        history = history_from_arrays(arrays)
        u_hat = arrays.get("u_hat")
        if u_hat is not None:
            u_hat = np.array(u_hat)
            u = np.array(arrays["u"]) if "u" in arrays else self.transform.backward(u_hat)
        else:
            u = self.fluid.initial_state(None, t).u
        return FluidState(t=t, u_hat=u_hat, u=u, history=history, dt_prev=dt_prev)


class SimStateCodec:
    """The codec of a whole level: its clock (``level``), ``fluid`` and ``interface``.

    Every field of :class:`~eulerian_vesicle.model.coupling.SimState` other than the fluid
    and the interface is a scalar of the clock (step, time, the zone's and the
    exchange's bookkeeping): stored by name, ``None`` as a listed absence (names
    are stored as numbers, :func:`~eulerian_vesicle.storage.names_to_array`).

    Parameters
    ----------
    fluid : FluidStateCodec
    backend : InterfaceBackend or None
        The interface's codec (``None``: no interface).
    """

    def __init__(self, fluid: FluidStateCodec, backend: InterfaceBackend | None) -> None:
        self.fluid = fluid
        self.backend = backend

    @staticmethod
    def _scalars() -> list[str]:
        return [f.name for f in fields(SimState) if f.name not in ("fluid", "interface")]

    def to_arrays(self, value: SimState) -> dict[str, np.ndarray]:
        """Return ``level/<field>``, ``fluid/<name>`` and ``interface/<name>`` arrays."""
        out: dict[str, np.ndarray] = {}
        absent = []
        for name in self._scalars():
            v = getattr(value, name)
            if v is None:
                absent.append(name)
            else:
                out[f"level/{name}"] = np.array(v)
        out["level/absent"] = names_to_array(absent)
        out.update({f"fluid/{k}": v for k, v in self.fluid.to_arrays(value.fluid).items()})
        if self.backend is not None:
            out.update({f"interface/{k}": v for k, v in self.backend.to_arrays(value.interface).items()})
        return out

    def from_arrays(self, arrays: Mapping[str, np.ndarray]) -> SimState:
        """Return the level :meth:`to_arrays` saved."""
        parts = split_parts(arrays)
        level = parts.get("level", {})
        absent = set(array_to_names(level["absent"])) if "absent" in level else set()
        kw: dict[str, Any] = {}
        for name in self._scalars():
            if name in level:
                kw[name] = np.asarray(level[name]).item()
            elif name in absent:
                kw[name] = None
        kw["step"] = int(kw["step"])
        iface = None if self.backend is None else self.backend.from_arrays(parts.get("interface", {}))
        return SimState(fluid=self.fluid.from_arrays(parts["fluid"]), interface=iface, **kw)


@dataclass(frozen=True)
class RunCounters:
    """The loop's counters, carried across a resume.

    Attributes
    ----------
    outputs : int
        Outputs written (rows of ``diagnostics.csv``).
    wall_time : float
        Seconds spent stepping and observing so far.
    observer_time : float
        Seconds of it spent measuring (the surface, topology and resolution events,
        the topology trigger, a parallel run's gather for them).
    output_time : float
        Seconds of it spent in the observers that write files (PLY meshes, VTK fields)
        and the progress bar.
    energy_scale : float or None
        The first level's guarded energy (the runaway bound's scale); ``None`` before
        the first level is booked.
    """

    outputs: int = 0
    wall_time: float = 0.0
    observer_time: float = 0.0
    energy_scale: float | None = None
    output_time: float = 0.0

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Return the counters as 0-d arrays (``energy_scale`` absent: none yet)."""
        out = {"outputs": np.array(self.outputs), "wall_time": np.array(self.wall_time),
               "observer_time": np.array(self.observer_time), "output_time": np.array(self.output_time)}
        if self.energy_scale is not None:
            out["energy_scale"] = np.array(self.energy_scale)
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> "RunCounters":
        """Return the counters :meth:`to_arrays` saved."""
        scale = float(arrays["energy_scale"]) if "energy_scale" in arrays else None
        return cls(int(arrays["outputs"]), float(arrays["wall_time"]), float(arrays["observer_time"]), scale,
                   float(arrays.get("output_time", 0.0)))  # absent from a checkpoint before the split


@dataclass(frozen=True)
class Snapshot:
    """A level between steps with the complete bookkeeping that goes with it.

    Attributes
    ----------
    state : SimState
        The level (its arrays are never written in place, so holding it is free).
    ledger, topology : mapping of str to array
        The ledger's and the topology tracker's :meth:`to_arrays` at this level.
    counters : RunCounters
    """

    state: SimState
    ledger: Mapping[str, np.ndarray]
    topology: Mapping[str, np.ndarray]
    counters: RunCounters


def split_parts(arrays: Mapping[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """Group ``part/name`` arrays by part (the name may hold further slashes)."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for key, value in arrays.items():
        part, _, name = key.partition("/")
        out.setdefault(part, {})[name] = value
    return out


def checkpoint_arrays(snapshot: Snapshot, codec: SimStateCodec) -> dict[str, np.ndarray]:
    """Return the named arrays a checkpoint of ``snapshot`` holds (``part/name``)."""
    arrays = dict(codec.to_arrays(snapshot.state))
    for part, values in (("ledger", snapshot.ledger), ("topology", snapshot.topology),
                         ("loop", RunCounters.to_arrays(snapshot.counters))):
        arrays.update({f"{part}/{k}": v for k, v in values.items()})
    return arrays


def checkpoint_header(snapshot: Snapshot, header: Mapping[str, Any]) -> dict[str, Any]:
    """Return the JSON header of ``snapshot``'s checkpoint: the format, its clock and ``header``."""
    return {"format": CHECKPOINT_FORMAT, "step": snapshot.state.step, "t": snapshot.state.t, **header}


def write_checkpoint(path: str | Path, snapshot: Snapshot, codec: SimStateCodec,
                     header: Mapping[str, Any]) -> Path:
    """Write ``snapshot`` to ``path`` atomically; ``header`` joins the file's JSON header."""
    save_checkpoint(Path(path), checkpoint_header(snapshot, header), checkpoint_arrays(snapshot, codec))
    return Path(path)


def read_checkpoint(path: str | Path) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """Read a checkpoint's header and its arrays grouped by part (:func:`split_parts`).

    Raises
    ------
    CheckpointError
        The file is not a checkpoint of :data:`CHECKPOINT_FORMAT`.
    """
    header, arrays = load_checkpoint(Path(path))
    _check_contents(path, header, arrays)
    return header, split_parts(arrays)


def read_checkpoint_header(path: str | Path) -> tuple[dict[str, Any], list[str]]:
    """Return a checkpoint's header and its arrays' names, checked as :func:`read_checkpoint` checks them.

    No array is read (a parallel run's root reads them one at a time,
    :func:`eulerian_vesicle.storage.read_checkpoint_arrays`).
    """
    header, names = checkpoint_members(Path(path))
    _check_contents(path, header, dict.fromkeys(names))
    return header, names


def _check_contents(path, header: Mapping[str, Any], arrays: Mapping[str, Any]) -> None:
    """Refuse a checkpoint of another format, or one whose header or parts are missing."""
    if header.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a checkpoint of this version ({CHECKPOINT_FORMAT!r}; it has "
                              f"{header.get('format', 'no format')!r}): rerun the scene")
    missing = [k for k in ("step", "t", "grid", "backend", "scene") if k not in header]
    if missing:
        raise CheckpointError(f"{path}: its header lacks {', '.join(missing)}: the file is damaged")
    parts = split_parts(arrays)
    missing = [p for p in ("level", "fluid", "ledger", "loop") if p not in parts]
    if missing:
        raise CheckpointError(f"{path} holds no {', '.join(missing)} arrays: the file is incomplete; "
                              "no run can resume from it")


def snapshot_from_parts(parts: Mapping[str, Mapping[str, np.ndarray]], codec: SimStateCodec) -> Snapshot:
    """Rebuild the :class:`Snapshot` a checkpoint holds (the state through ``codec``)."""
    flat = {f"{p}/{k}": v for p in ("level", "fluid", "interface") for k, v in parts.get(p, {}).items()}
    return Snapshot(
        state=codec.from_arrays(flat),
        ledger=dict(parts["ledger"]),
        topology=dict(parts.get("topology", {})),
        counters=RunCounters.from_arrays(parts["loop"]),
    )
