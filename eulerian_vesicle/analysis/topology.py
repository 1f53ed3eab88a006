"""Topology of a closed triangle mesh, and topology events over a run.

* ``χ = V − E + F`` of the welded mesh, per connected component and in total.
* Genus: a closed orientable component has ``χ_i = 2 − 2 g_i``; the reported genus is
  the total ``Σ g_i = components − χ/2`` (two disjoint spheres: ``χ = 4``, genus 0; a
  torus plus a sphere: ``χ = 2``, genus 1).  A component that wraps around the
  periodic box is a closed surface of the 3-torus; its genus is that of the surface
  itself (a periodic cylinder is a torus, ``g = 1``).
* Discrete Gauss–Bonnet: the angle defects ``2π − Σ θ`` summed over the vertices of a
  closed triangulation equal ``2πχ`` exactly (``Σ_v 2π − Σ_f π = 2π(V − F/2)`` and
  ``E = 3F/2``), so the computed sum equals ``2πχ`` to round-off; angles are computed
  with ``atan2(|a × b|, a · b)``, accurate for every non-degenerate triangle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .mesh import PeriodicMesh

__all__ = [
    "MeshTopology",
    "mesh_topology",
    "angle_defect_sum",
    "TopologyState",
    "TopologyEvent",
    "TopologyTracker",
    "digital_euler_characteristic",
]


@dataclass(frozen=True)
class MeshTopology:
    """Combinatorial topology of a mesh.

    Attributes
    ----------
    euler_characteristic : int
        ``V − E + F``.
    components : int
        Connected components.
    genus : int
        Total genus ``components − χ/2`` (meaningful when ``closed``).
    component_euler_characteristics : tuple of int
        ``χ_i`` per component, largest component (by faces) first.
    closed : bool
        Every edge in exactly two faces, consistently oriented.
    """

    euler_characteristic: int
    components: int
    genus: int
    component_euler_characteristics: tuple[int, ...]
    closed: bool


def mesh_topology(mesh: PeriodicMesh) -> MeshTopology:
    """χ, components and genus of a (welded) mesh.

    Parameters
    ----------
    mesh : PeriodicMesh

    Returns
    -------
    MeshTopology
        All zeros (and ``closed = False``) for an empty mesh.
    """
    if mesh.n_faces == 0:
        return MeshTopology(0, 0, 0, (), False)
    edges, _ = mesh.edges()
    ncomp, labels = mesh.component_labels()
    v_c = np.bincount(labels, minlength=ncomp)
    e_c = np.bincount(labels[edges[:, 0]], minlength=ncomp)
    f_c = np.bincount(labels[mesh.faces[:, 0]], minlength=ncomp)
    chi_c = v_c - e_c + f_c
    order = np.argsort(-f_c, kind="stable")
    chi = int(mesh.n_vertices - len(edges) + mesh.n_faces)
    closed = mesh.is_closed_oriented()
    return MeshTopology(
        euler_characteristic=chi,
        components=int(ncomp),
        genus=int((2 * ncomp - chi) // 2),
        component_euler_characteristics=tuple(int(c) for c in chi_c[order]),
        closed=closed,
    )


def angle_defect_sum(corners: np.ndarray, n_vertices: int) -> float:
    """``Σ_v (2π − Σ θ_v)``: the discrete ``∫K dS`` of a closed triangulation.

    Parameters
    ----------
    corners : (F, 3, 3) array
        Unwrapped corner coordinates per face (:meth:`PeriodicMesh.face_coordinates`).
    n_vertices : int
        ``V`` (every vertex belongs to some face).

    Returns
    -------
    float
        Equal to ``2πχ`` to round-off on a closed mesh.
    """
    if len(corners) == 0:
        return 0.0
    total_angle = 0.0
    for k in range(3):
        a = corners[:, (k + 1) % 3] - corners[:, k]
        b = corners[:, (k + 2) % 3] - corners[:, k]
        total_angle += np.sum(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b)))
    return float(2.0 * math.pi * n_vertices - total_angle)


# --- topology over time -------------------------------------------------------------


@dataclass(frozen=True)
class TopologyState:
    """The topological invariants tracked over a run.

    Attributes
    ----------
    euler_characteristic : int
    genus : int
    components : int
    """

    euler_characteristic: int
    genus: int
    components: int

    def __str__(self) -> str:
        return f"χ={self.euler_characteristic}, g={self.genus}, c={self.components}"


@dataclass(frozen=True)
class TopologyEvent:
    """A change of topology between two consecutive recorded outputs.

    Attributes
    ----------
    time : float
        Time of the output at which the change was first seen.
    step : int
        Step number of that output.
    before, after : TopologyState
        Invariants at the previous and at this output.
    previous_time : float
        Time of the previous output: the change happened in ``(previous_time, time]``.
    """

    time: float
    step: int
    before: TopologyState
    after: TopologyState
    previous_time: float

    def __str__(self) -> str:
        return f"t={self.time:.6g} (step {self.step}): {self.before} → {self.after}"


class TopologyTracker:
    """Records χ, genus and components at each output step; reports every change.

    Examples
    --------
    >>> tracker = TopologyTracker()
    >>> tracker.record(0.0, 0, measures_at_t0)      # doctest: +SKIP
    []
    >>> tracker.record(0.01, 100, measures_at_t1)   # doctest: +SKIP
    [TopologyEvent(time=0.01, step=100, before=χ=2…, after=χ=0…)]

    Notes
    -----
    ``measures`` is anything with ``euler_characteristic``, ``genus`` and
    ``components`` attributes (a :class:`~eulerian_vesicle.analysis.SurfaceMeasures`,
    a :class:`TopologyState`).  Times must increase.  A change is dated by the output
    at which it is first seen; its true time lies between that output and the
    previous one, so the output cadence is the resolution of the event times.
    """

    def __init__(self) -> None:
        self._history: list[tuple[float, int, TopologyState]] = []
        self._events: list[TopologyEvent] = []
        #: The digital Euler characteristic of the indicator at the last output (the
        #: run's topology trigger, ``run/observers.py``); kept here so that it is
        #: checkpointed and rolled back with the rest of the topology.
        self.digital_euler_characteristic: int | None = None

    def record(self, t: float, step: int, measures) -> list[TopologyEvent]:
        """Record the invariants of one output and return the events it reveals.

        Parameters
        ----------
        t : float
            Simulation time of the output.
        step : int
            Step number of the output.
        measures : object
            Carries ``euler_characteristic``, ``genus`` and ``components``.

        Returns
        -------
        list of TopologyEvent
            Empty, or the one change since the previous output.
        """
        state = TopologyState(
            int(measures.euler_characteristic), int(measures.genus), int(measures.components)
        )
        if self._history and not t > self._history[-1][0]:
            raise ValueError(
                f"TopologyTracker.record: time {t!r} does not increase past {self._history[-1][0]!r}"
            )
        new: list[TopologyEvent] = []
        if self._history and self._history[-1][2] != state:
            prev_t, _, prev_state = self._history[-1]
            new.append(TopologyEvent(float(t), int(step), prev_state, state, prev_t))
        self._history.append((float(t), int(step), state))
        self._events.extend(new)
        return new

    @property
    def events(self) -> tuple[TopologyEvent, ...]:
        """All events so far, in time order."""
        return tuple(self._events)

    @property
    def history(self) -> tuple[tuple[float, int, TopologyState], ...]:
        """Every recorded ``(time, step, state)``."""
        return tuple(self._history)

    @property
    def current(self) -> TopologyState | None:
        """The last recorded state (``None`` before the first record)."""
        return self._history[-1][2] if self._history else None

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Return the recorded history as named arrays (inverse of :meth:`from_arrays`).

        ``times`` (float), ``steps`` (int) and ``invariants`` (int, one row
        ``(χ, genus, components)`` per record); the events follow from the history.
        ``digital_chi`` when the trigger has seen an output.
        """
        out = {
            "times": np.array([t for t, _, _ in self._history], dtype=float),
            "steps": np.array([s for _, s, _ in self._history], dtype=np.int64),
            "invariants": np.array(
                [(st.euler_characteristic, st.genus, st.components) for _, _, st in self._history],
                dtype=np.int64,
            ).reshape(-1, 3),
        }
        if self.digital_euler_characteristic is not None:
            out["digital_chi"] = np.array(self.digital_euler_characteristic, dtype=np.int64)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "TopologyTracker":
        """Build a tracker that has recorded what :meth:`to_arrays` saved, events included."""
        tracker = cls()
        times, steps = np.atleast_1d(arrays["times"]), np.atleast_1d(arrays["steps"])
        invariants = np.asarray(arrays["invariants"]).reshape(-1, 3)
        for t, step, (chi, genus, comps) in zip(times, steps, invariants):
            tracker.record(float(t), int(step), TopologyState(int(chi), int(genus), int(comps)))
        if "digital_chi" in arrays:
            tracker.digital_euler_characteristic = int(arrays["digital_chi"])
        return tracker


def digital_euler_characteristic(field: np.ndarray, level: float = 0.0,
                                 after: np.ndarray | None = None) -> int:
    """χ of the nodes ``field ≥ level`` on the periodic grid, as a cubical complex.

    The nodes of the set, the grid edges, squares and cubes whose corners all belong to
    it form a cubical complex (6-connectivity for the set, 26 for its complement);
    ``χ = V − E + F − C`` in one compiled pass (:func:`._kernels.digital_euler_counts`).
    For a set bounded by a closed surface ``Σ``, ``χ(Σ) = 2χ``.  It is not the
    measured mesh's χ: where the field is ambiguous within a cube (two corners of the
    set diagonally across a face) the digital set and marching cubes may disagree, and
    it says nothing of the geometry.  It is a cheap sign that the topology of the field
    changed (0.1–0.3 ms at 48³–64³, against 15–50 ms for a full measurement), which is
    what :func:`~eulerian_vesicle.run.observers.topology_changed` uses it for.

    Parameters
    ----------
    field : (N0, N1, N2) array
        Node values, positive inside; periodic along every axis, or a slab of planes of
        the first axis followed by ``after``.
    level : float
    after : (1, N1, N2) array, optional
        The plane that follows the slab's last along the first axis (default: the
        first plane, the whole periodic box).

    Returns
    -------
    int
        The Euler characteristic (of the slab's cells, when ``after`` is given: the
        shares of a decomposed box sum to the whole).
    """
    from . import _kernels

    field = np.ascontiguousarray(field, dtype=float)
    after = field[:1] if after is None else np.ascontiguousarray(after, dtype=float)
    return int(_kernels.digital_euler_counts(field, after, float(level)))
