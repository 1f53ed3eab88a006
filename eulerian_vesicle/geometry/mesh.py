"""Periodic marching cubes: a closed triangle mesh of a level set on the 3-torus.

Pipeline (:func:`extract_periodic_mesh`):

1. **Exact and near-exact level values.** A node whose value is within
   ``s · max|f − level|`` of the level is moved to ``level ± s · max|f − level|``
   (``+`` if ``f ≥ level``: a node on the surface counts as inside; the sign pattern,
   hence the topology, is unchanged).  Marching cubes then never puts a vertex on a
   node, where several edges would produce coincident vertices and zero-area
   triangles: every vertex lies strictly inside its edge, at least ``s / 2`` of the
   edge length from either end.  scikit-image returns the vertices in float32, whose
   spacing near index coordinate ``N`` is ``N · 2^-23``; so
   ``s = max(ZERO_NODE_SHIFT, FLOAT32_MARGIN · N · 2^-23)`` (:func:`node_shift`),
   which keeps each vertex at least two float32 spacings off its nodes (at 64³ a
   node 9e-7 of an edge from the level once rounded onto the node, and two vertices
   of one triangle became one).  The shifted copy is used for the connectivity only;
   the geometry is measured on the original field (the vertices are projected onto its
   exact level afterwards, see :mod:`.curvature`).
2. **Periodic padding.** The field is extended by one wrapped layer per axis, so that
   marching cubes visits each of the ``N^3`` periodic cells exactly once.
3. **Seam welding.** Vertices on the last layer (index ``N``) are the same points as
   those on layer ``0``; their index coordinate ``N`` is mapped to ``0`` and exact
   duplicates are merged.  The values there are bit-for-bit equal, so no tolerance is
   needed, and step 1 guarantees no other pair of vertices coincides.
4. **Orientation.** Faces are oriented so that their normals point outward, from the
   region ``f > level`` to ``f < level`` (the field is positive inside).
5. **Closedness.** The mesh is closed on the torus when every undirected edge belongs
   to exactly two faces that traverse it in opposite directions; this is checked, not
   assumed, and reported as ``watertight``.

Vertex coordinates are stored wrapped into the fundamental cell
``[origin, origin + L)``; a face that crosses the seam has vertices on both sides and is
unwrapped by the minimum-image convention (:meth:`PeriodicMesh.face_coordinates`).
:meth:`PeriodicMesh.lift` finds, per connected component, integer box shifts that
make the component a closed surface in ``R^3`` — possible unless the component wraps
around the torus (a periodic cylinder or slab), which it then reports.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

__all__ = ["PeriodicMesh", "extract_periodic_mesh", "ZERO_NODE_SHIFT", "FLOAT32_MARGIN", "node_shift"]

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
    """

    vertices: np.ndarray
    faces: np.ndarray
    lengths: np.ndarray
    origin: np.ndarray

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
            Sorted vertex pairs, unique.
        counts : (E,) int array
            Number of faces containing each edge (2 on a closed manifold).
        """
        return self._edge_table[:2]

    @cached_property
    def _edge_table(self):
        n = max(self.n_vertices, 1)
        directed = self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        lo, hi = directed.min(axis=1), directed.max(axis=1)
        keys, counts = np.unique(lo * n + hi, return_counts=True)
        edges = np.stack([keys // n, keys % n], axis=1)
        dkeys, dcounts = np.unique(directed[:, 0] * n + directed[:, 1], return_counts=True)
        return edges, counts, dcounts

    def is_closed_oriented(self) -> bool:
        """Every edge in exactly two faces, traversed in opposite directions."""
        if self.n_faces == 0:
            return False
        _, counts, dcounts = self._edge_table
        return bool(np.all(counts == 2) and np.all(dcounts == 1))

    def component_labels(self) -> tuple[int, np.ndarray]:
        """Return the connected components of the vertex graph: ``(count, label per vertex)``."""
        return self._components

    @cached_property
    def _components(self):
        if self.n_vertices == 0:
            return 0, np.zeros(0, dtype=int)
        edges, _ = self.edges()
        graph = sparse.coo_matrix(
            (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(self.n_vertices,) * 2
        )
        return csgraph.connected_components(graph, directed=False)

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
        minimum image; the shifts are propagated from a root per component along a
        breadth-first spanning tree and checked on every edge.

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
        verts = self.vertices if vertices is None else vertices
        ncomp, labels = self.component_labels()
        edges, _ = self.edges()
        n = self.n_vertices
        # One breadth-first search from a virtual root (index n) joined to one vertex
        # of every component gives a spanning forest in O(V), however many components.
        roots = np.unique(labels, return_index=True)[1]
        rows = np.concatenate([edges[:, 0], np.full(len(roots), n)])
        cols = np.concatenate([edges[:, 1], roots])
        graph = sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n + 1, n + 1))
        _, pred = csgraph.breadth_first_order(graph, n, directed=False, return_predecessors=True)
        parent = pred[:n]
        parent[parent == n] = -1  # component roots
        # Shift of v relative to its parent, then accumulate to the root by pointer
        # jumping (log depth passes, all vectorized).
        has_parent = parent >= 0
        anc = np.where(has_parent, parent, np.arange(n))
        step = np.zeros((n, 3))
        d = verts[has_parent] - verts[parent[has_parent]]
        step[has_parent] = np.round((self.minimum_image(d) - d) / self.lengths)
        acc = step
        while np.any(anc != anc[anc]):
            acc = acc + acc[anc]  # acc[v]: shift of v relative to anc[v]
            anc = anc[anc]
        lifted = verts + acc * self.lengths
        # Consistency: every edge, lifted, is its own minimum image.
        de = lifted[edges[:, 1]] - lifted[edges[:, 0]]
        bad = np.any(np.abs(self.minimum_image(de) - de) > 1e-9 * self.lengths, axis=1)
        wraps = np.zeros(ncomp, dtype=bool)
        wraps[np.unique(labels[edges[bad, 0]])] = True
        return lifted, wraps


def _protect_level(field: np.ndarray, level: float) -> np.ndarray:
    """Copy of ``field`` with values within the shift of ``level`` moved off it."""
    dev = field - level
    scale = float(np.max(np.abs(dev)))
    shift = node_shift(field.shape) * scale
    near = np.abs(dev) < shift
    if not near.any():
        return field
    out = field.copy()
    out[near] = level + np.where(dev[near] >= 0, shift, -shift)
    return out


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
    """
    from skimage import measure

    field = np.asarray(field, float)
    if field.ndim != 3 or min(field.shape) < 2:
        raise ValueError(
            f"the field must be a full 3D array (N0, N1, N2), got shape {field.shape}; "
            "broadcast a shape evaluated on sparse coordinates first"
        )
    shape = np.asarray(field.shape)
    spacing = np.broadcast_to(np.asarray(spacing, float), (3,)).copy()
    origin = np.asarray(origin, float).reshape(3)
    lengths = shape * spacing
    empty = PeriodicMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), lengths, origin)
    protected = _protect_level(field, level)
    if protected.max() <= level or protected.min() >= level:
        return empty
    padded = np.pad(protected, [(0, 1)] * 3, mode="wrap")
    verts, faces, _, _ = measure.marching_cubes(padded, level=level, method="lewiner", allow_degenerate=True)
    # Weld the seam: index coordinate N on an axis is node 0 of that axis.
    for a in range(3):
        verts[verts[:, a] == shape[a], a] = 0.0
    # Seam copies are bit-for-bit equal (same node values, same arithmetic), and no
    # other two vertices coincide (see node_shift): exact matching suffices.
    uniq, inverse = np.unique(verts, axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    if np.any((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])):
        raise RuntimeError("periodic marching cubes produced a degenerate face after welding")
    mesh = PeriodicMesh(origin + uniq * spacing, faces.astype(np.int64), lengths, origin)
    return _orient_outward(mesh, protected, level)


def _orient_outward(mesh: PeriodicMesh, field: np.ndarray, level: float) -> PeriodicMesh:
    """Flip the winding, if needed, so that face normals point from ``f > level`` out.

    skimage's winding depends on its ``gradient_direction`` convention; rather than rely
    on it, compare each face normal with the direction from the inside node to the
    outside node of a crossing edge.  The winding of a marching-cubes mesh is globally
    consistent, so a majority vote over faces decides.
    """
    corners = mesh.face_coordinates()
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    # Outward direction ≈ −∇f at the face centroid, by central differences of the
    # (periodic) node values at the nearest node: enough for a sign.
    spacing = mesh.lengths / np.asarray(field.shape)
    centroid = corners.mean(axis=1)
    idx = np.round((centroid - mesh.origin) / spacing).astype(int) % np.asarray(field.shape)
    grad = np.stack(
        [(np.roll(field, -1, a) - np.roll(field, 1, a))[idx[:, 0], idx[:, 1], idx[:, 2]] for a in range(3)],
        axis=1,
    )
    votes = np.sum(np.einsum("ij,ij->i", normals, -grad) > 0)
    if votes < mesh.n_faces - votes:
        return PeriodicMesh(mesh.vertices, mesh.faces[:, ::-1].copy(), mesh.lengths, mesh.origin)
    return mesh
