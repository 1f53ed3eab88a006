"""Periodic marching cubes: a closed triangle mesh of a level set on the 3-torus.

Pipeline (:func:`extract_periodic_mesh`):

1. **Exact and near-exact level values.** A node whose value is within
   ``s · max|f − level|`` of the level is moved to ``level ± s · max|f − level|``
   (``+`` if ``f ≥ level``: a node on the surface counts as inside; the sign pattern,
   hence the topology, is unchanged).  Marching cubes then never puts a vertex on a
   node, where several edges would produce coincident vertices and zero-area
   triangles: every vertex lies strictly inside its edge, at least ``s / 2`` of the
   edge length from either end.  scikit-image works in float32, whose spacing near
   index coordinate ``N`` is ``N · 2^-23``; so
   ``s = max(ZERO_NODE_SHIFT, FLOAT32_MARGIN · N · 2^-23)`` (:func:`node_shift`),
   which keeps each vertex at least two float32 spacings off its nodes (at 64³ a
   node 9e-7 of an edge from the level once rounded onto the node, and two vertices
   of one triangle became one).  The shifted copy is used for the connectivity only;
   the geometry is measured on the original field (the vertices are projected onto its
   exact level afterwards, see :mod:`.curvature`).  It is handed to marching cubes as
   ``f − level`` at level 0, so that the shift keeps its sign in float32 whatever the
   level.
2. **Only the box that holds the surface.** One compiled pass marks, per axis, the node
   planes that touch an edge with a sign change (:func:`crossing_box`).  A cube with a
   sign change has both of its node planes marked on every axis, so the cyclic interval
   that leaves out the longest run of unmarked planes holds every such cube.  Marching
   cubes visits that sub-box only (at 64³: 12.5 % of the cells for a sphere of radius
   1.5 in ``[−π, π)³``, 17 % for the paper's disc, 29 % for the Clifford torus); an
   axis whose planes are all marked keeps its ``N`` planes plus the wrapped copy of
   plane 0, so that each of its periodic cells is visited exactly once.
3. **Seam welding.** A vertex lies strictly inside one grid edge (step 1): two of its
   index coordinates are integers — exactly, in float32 — and the edge, i.e. its lower
   node (wrapped) and its axis, is its key.  Copies of a vertex on the two sides of a
   seam share the key and are merged; no other two vertices do.
4. **Orientation.** Faces are oriented so that their normals point outward, from the
   region ``f > level`` to ``f < level`` (the field is positive inside): along the edge
   of each face's first vertex the outward direction is from its inside node to its
   outside node; the winding of a marching-cubes mesh is globally consistent, so a
   majority vote of the faces decides.
5. **Closedness.** The mesh is closed on the torus when every undirected edge belongs
   to exactly two faces that traverse it in opposite directions; this is checked, not
   assumed, and reported as ``watertight``.

Marching cubes keeps every triangle inside one grid cube; the mesh records that cube
per face (and, per vertex, the cube whose lowest edge along the vertex's axis holds it):
:mod:`.measure` measures each face on the interpolation polynomial of its cube.

Vertex coordinates are stored wrapped into the fundamental cell
``[origin, origin + L)``; a face that crosses the seam has vertices on both sides and is
unwrapped by the minimum-image convention (:meth:`PeriodicMesh.face_coordinates`).
:meth:`PeriodicMesh.lift` finds, per connected component, integer box shifts that
make the component a closed surface in ``R^3`` — possible unless the component wraps
around the torus (a periodic cylinder or slab), which it then reports.  The edge table,
the components and the lift are compiled loops (:mod:`._kernels`): ``O(F)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = [
    "PeriodicMesh",
    "extract_periodic_mesh",
    "crossing_box",
    "ZERO_NODE_SHIFT",
    "FLOAT32_MARGIN",
    "node_shift",
]

#: Relative shift of node values that (nearly) equal the level, in units of
#: ``max|f − level|`` (see the module docstring).  ``1e-7`` keeps every vertex at least
#: ``5e-8`` edge lengths from a node — far above round-off in index coordinates up to
#: ``N ≈ 10^6`` — while moving the surface by at most ``~1e-7`` of the field's range,
#: before the vertices are projected back onto the unshifted level anyway.
ZERO_NODE_SHIFT = 1e-7

#: Float32 spacings (at index coordinate ``N``) that a vertex keeps from its nodes; the
#: relative shift is then at least ``2 · FLOAT32_MARGIN · N · 2^-24`` (:func:`node_shift`).
FLOAT32_MARGIN = 4.0


def node_shift(shape) -> float:
    """Relative shift of near-level node values for a grid of ``shape`` (module docstring, step 1).

    ``max(ZERO_NODE_SHIFT, FLOAT32_MARGIN · max(N) · 2^-23)``: 3.1e-5 at N = 64, 6.1e-5 at 128.
    """
    return max(ZERO_NODE_SHIFT, FLOAT32_MARGIN * max(shape) * float(np.finfo(np.float32).eps))


@dataclass(frozen=True)
class PeriodicMesh:
    """A triangle mesh on the periodic box, welded across the seam.

    Attributes
    ----------
    vertices : (V, 3) float array
        Physical coordinates wrapped into ``[origin, origin + lengths)``.
    faces : (F, 3) int array
        Vertex indices, oriented so that normals point out of ``f > level``.
    lengths : (3,) float array
        Box period per axis.
    origin : (3,) float array
        Coordinates of node ``(0, 0, 0)``.
    vertex_cells, face_cells : (V, 3), (F, 3) int arrays or None
        Lower node (wrapped index) of a grid cell containing each vertex / face, when
        known (meshes from :func:`extract_periodic_mesh`): the cell whose interpolation
        polynomial measures it (:class:`.interpolation.CellPolynomials`).
    """

    vertices: np.ndarray
    faces: np.ndarray
    lengths: np.ndarray
    origin: np.ndarray
    vertex_cells: np.ndarray | None = None
    face_cells: np.ndarray | None = None

    # --- combinatorics ------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        """Number of vertices ``V``."""
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        """Number of faces ``F``."""
        return len(self.faces)

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Undirected edges and their face counts.

        Returns
        -------
        edges : (E, 2) int array
            Sorted vertex pairs ``(lo, hi)``, unique, in lexicographic order.
        counts : (E,) int array
            Number of faces containing each edge (2 on a closed manifold).
        """
        return self._edge_table[:2]

    @cached_property
    def _edge_table(self):
        from . import _kernels

        if self.n_faces == 0:
            return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64), False
        faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        return _kernels.edge_table(faces, self.n_vertices)

    def is_closed_oriented(self) -> bool:
        """Every edge in exactly two faces, traversed in opposite directions."""
        if self.n_faces == 0:
            return False
        return bool(self._edge_table[2])

    def component_labels(self) -> tuple[int, np.ndarray]:
        """Return the connected components of the vertex graph: ``(count, label per vertex)``.

        Labels are numbered in the order of each component's smallest vertex index.
        """
        return self._components

    @cached_property
    def _components(self):
        from . import _kernels

        if self.n_vertices == 0:
            return 0, np.zeros(0, dtype=int)
        edges, _ = self.edges()
        n, labels = _kernels.component_labels(edges, self.n_vertices)
        return int(n), labels

    # --- geometry -----------------------------------------------------------------
    def minimum_image(self, delta: np.ndarray) -> np.ndarray:
        """Wrap displacement vectors into ``[−L/2, L/2)`` per axis."""
        return delta - self.lengths * np.floor(delta / self.lengths + 0.5)

    def face_coordinates(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """``(F, 3, 3)`` corner coordinates per face, unwrapped around corner 0.

        Parameters
        ----------
        vertices : (V, 3) array, optional
            Vertex positions to use instead of ``self.vertices`` (e.g. projected ones).
        """
        verts = self.vertices if vertices is None else vertices
        corners = verts[self.faces]
        corners[:, 1:] = corners[:, :1] + self.minimum_image(corners[:, 1:] - corners[:, :1])
        return corners

    def lift(self, vertices: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Unwrap each component into ``R^3`` by integer box shifts of its vertices.

        Along every edge the shift difference is chosen so that the edge is its own
        minimum image; the shifts are propagated from the smallest vertex of each
        component along a breadth-first spanning tree and checked on every edge.

        Parameters
        ----------
        vertices : (V, 3) array, optional
            Vertex positions (default ``self.vertices``).

        Returns
        -------
        lifted : (V, 3) array
            ``vertices + shift · lengths``.
        wraps : (C,) bool array
            Per component (labels of :meth:`component_labels`): true when no
            consistent shift exists, i.e. the component wraps around the torus and
            bounds no region of ``R^3``.
        """
        from . import _kernels

        verts = np.ascontiguousarray(self.vertices if vertices is None else vertices, dtype=float)
        ncomp, labels = self.component_labels()
        if self.n_vertices == 0:
            return verts.copy(), np.zeros(0, dtype=bool)
        edges, _ = self.edges()
        return _kernels.lift_components(verts, edges, labels, ncomp, np.asarray(self.lengths, float))


def _protect_level(field: np.ndarray, level: float) -> np.ndarray:
    """Copy of ``field`` with values within the shift of ``level`` moved off it.

    The whole-grid form of step 1 (reference; :func:`extract_periodic_mesh` applies the
    same rule on the fly to the cropped copy it meshes).
    """
    dev = field - level
    scale = float(np.max(np.abs(dev)))
    shift = node_shift(field.shape) * scale
    near = np.abs(dev) < shift
    if not near.any():
        return field
    out = field.copy()
    out[near] = level + np.where(dev[near] >= 0, shift, -shift)
    return out


def crossing_box(field: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Find the periodic sub-box of nodes that marching cubes must visit (pipeline step 2).

    Returns ``(start, size)`` per axis: node indices ``start + [0, size)`` (wrapped).
    On each axis the node planes touching a crossing edge are marked; a cube with a
    sign change has both of its node planes marked on every axis, so the cyclic
    interval that leaves out the longest run of unmarked planes holds every such cube.
    An axis without unmarked planes keeps all ``N`` planes plus the wrapped copy of
    plane 0 (``size = N + 1``), and its seam is welded in step 3.
    """
    from . import _kernels

    occ = _kernels.crossing_planes(field, level)
    start = np.zeros(3, dtype=np.int64)
    size = np.zeros(3, dtype=np.int64)
    for a, n in enumerate(field.shape):
        marked = occ[a, :n].astype(bool)
        if marked.all():
            start[a], size[a] = 0, n + 1
            continue
        # Longest cyclic run of unmarked planes: unroll twice and scan.
        free = np.concatenate([~marked, ~marked])
        best_len, best_end, run = 0, 0, 0
        for i, f in enumerate(free):
            run = run + 1 if f else 0
            if run > best_len:
                best_len, best_end = run, i
        best_len = min(best_len, n)
        first_marked = (best_end + 1) % n
        start[a], size[a] = first_marked, n - best_len
    return start, size


def extract_periodic_mesh(field, spacing, origin, level: float = 0.0) -> PeriodicMesh:
    """Mesh the level ``f = level`` of a periodic field into a welded torus mesh.

    Parameters
    ----------
    field : (N0, N1, N2) array
        Periodic node values, positive inside.
    spacing : float or (3,) sequence
        Grid spacing per axis.
    origin : (3,) sequence
        Coordinates of node ``(0, 0, 0)``.
    level : float, optional
        Iso-value.

    Returns
    -------
    PeriodicMesh
        Possibly empty (no vertices, no faces) when the field does not cross ``level``.
        ``vertex_cells`` and ``face_cells`` give, per vertex and per face, the lower
        node (wrapped) of a grid cell that contains it.
    """
    from skimage import measure

    from . import _kernels

    field = np.asarray(field, float)
    if field.ndim != 3 or min(field.shape) < 2:
        raise ValueError(
            f"the field must be a full 3D array (N0, N1, N2), got shape {field.shape}; "
            "broadcast a shape evaluated on sparse coordinates first"
        )
    field = np.ascontiguousarray(field)
    shape = np.asarray(field.shape)
    spacing = np.broadcast_to(np.asarray(spacing, float), (3,)).copy()
    origin = np.asarray(origin, float).reshape(3)
    lengths = shape * spacing
    empty = PeriodicMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), lengths, origin)
    level = float(level)
    scale = float(_kernels.max_abs_deviation(field, level))
    if not scale > 0:
        return empty
    shift = node_shift(field.shape) * scale
    # Step 1 decides the signs: a node is inside when f >= level (a node on the level
    # moves up).  Step 2: the box of cubes with a sign change.
    start, size = crossing_box(field, level)
    if np.any(size < 2):
        return empty
    # The cropped copy, protected and shifted to level 0: marching cubes works in
    # float32, and values of order `shift` keep their sign there whatever the level.
    sub = _kernels.cropped_protected(field, level, shift, start, size)
    sub -= level
    if sub.max() <= 0 or sub.min() >= 0:
        return empty
    verts, faces, _, _ = measure.marching_cubes(sub, level=0.0, method="lewiner", allow_degenerate=True)
    # Step 3: weld.  A vertex lies strictly inside one grid edge (step 1): two of its
    # index coordinates are integers, exactly, in float32; the edge (its lower node and
    # axis) is its key, and seam copies share it.  Lewiner's vertices *inside* an
    # ambiguous cube get keys of their own (``_kernels.vertex_keys``).
    key, node, axis = _kernels.vertex_keys(verts, start, shape)
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    # Each face's cube (the floor of its centroid: marching cubes keeps every triangle
    # inside one cube).  Step 4: orientation.  Along the edge of each face's first
    # vertex the outward direction is from the inside node to the outside one; the
    # winding is globally consistent, so a majority vote of the faces decides.
    faces, face_cells, votes, degenerate = _kernels.weld_faces(verts, faces, inverse, axis, sub, start, shape)
    if degenerate:
        raise RuntimeError("periodic marching cubes produced a degenerate face after welding")
    if votes < len(faces) - votes:
        faces = faces[:, ::-1].copy()
    index_coords = (verts[first].astype(np.float64) + start) % shape
    return PeriodicMesh(
        origin + index_coords * spacing,
        faces,
        lengths,
        origin,
        vertex_cells=node[first],
        face_cells=face_cells,
    )
