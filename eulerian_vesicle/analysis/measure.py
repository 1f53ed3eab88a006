"""One call that measures the surface ``f = level`` of a periodic field.

:func:`measure_surface` = periodic marching cubes (:mod:`.mesh`) for the connectivity
and topology, + vertices projected onto the level set of a local high-order
interpolant of the field (:mod:`.interpolation`), + curvature from the field integrated
over curved triangles (:mod:`.curvature`).  See those modules for the numerics and
their error orders; ``tests/test_geometry.py`` measures them against exact answers.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from dataclasses import field as dataclass_field

import numpy as np

from .curvature import QUADRATURE_DEGREE, face_quadrature, project_to_level
from .interpolation import DEFAULT_ORDER, CellPolynomials
from .mesh import PeriodicMesh, extract_periodic_mesh
from .thickness import thinnest_feature
from .topology import digital_euler_characteristic, mesh_topology

__all__ = ["SurfaceMeasures", "measure_surface", "warm_up", "MeshComparison", "compare_with_mesh", "STAGES"]

#: Stages timed by ``measure_surface(..., timings=dict)``: the field transform
#: (``profile="tanh"``), marching cubes on the cropped box with welding and orientation,
#: the mesh combinatorics (edges, components, χ, lift), the per-cell polynomials, the
#: vertex projection, the curved-triangle quadrature (projection of its points,
#: curvature and weights, fused in one compiled loop), and the sums and mesh export.
STAGES = ("profile", "mesh", "topology", "polynomials", "projection", "quadrature", "sums", "thickness")

#: The widest feature the thinnest-feature figure measures, in grid spacings
#: (:mod:`.thickness`): a side with nothing narrower reports this many cells.  Both
#: backends resolve a feature 16 cells across (the level set needs 2, the phase field
#: about 5 ε with ε ≈ 1–3 h), and balls that start small search locally (at 64³ the
#: figure then costs a few per cent of a measurement; from the half box it cost 10×
#: the rest of the ruler).
THICKNESS_CAP_CELLS = 16.0

#: Field transforms accepted by :func:`measure_surface` (``profile=``).
PROFILES = ("identity", "tanh")

#: ``profile="tanh"`` clips ``|φ|`` to ``1 − PHASE_FIELD_CLIP`` before ``artanh``: the
#: transformed field is then at most ``artanh(1 − 1e-12) ≈ 14.2`` in magnitude, and
#: values that saturate or overshoot ``±1`` (far from the interface, where the
#: stencils of the measurement never reach) stay finite.
PHASE_FIELD_CLIP = 1e-12

#: ``measure_surface`` warns when a quadrature point stays farther than this many grid
#: spacings from the level set after the closest-point iteration (its last move, see
#: :func:`.curvature.project_to_level`): the local polynomial has no regular level set
#: there (a near-critical level), and the curvature integrals are unreliable.
RESIDUAL_WARNING = 1e-6

#: ``measure_surface`` also warns when a principal curvature exceeds this many radians
#: per grid spacing (``|k| h > 1``: a radius of curvature below one cell) at a
#: quadrature point.  Each triangle is measured on one smooth polynomial, so a kink of
#: the field on the surface (a crease, a pinching neck) shows as a curvature of order
#: its angle over ``h`` rather than as a failed projection.  The smooth test shapes stay
#: at ``|k| h ≤ 0.52`` at N = 32 (the paper's vesicle rim); the creased genus-2 union
#: reaches 2.2.
UNDER_RESOLVED_CURVATURE = 1.0

#: Width, in grid spacings, of the linear ramp of the smoothed indicator used for the
#: volume only when a component wraps around the box (``volume_exact = False``).
WRAPPED_VOLUME_RAMP = 1.0


@dataclass(frozen=True)
class SurfaceMeasures:
    """Measures of the surface ``f = level`` (the field positive inside).

    Attributes
    ----------
    area : float
        ``∫ dS``.
    volume : float
        Volume of the region ``f > level``.
    bending_energy : float
        ``∫ ½ H² dS``, ``H = (k1 + k2)/2`` from the field (``2π`` per sphere).
    gauss_integral : float
        ``∫ K dS`` as the angle-defect sum of the closed mesh: ``2πχ`` to round-off.
    euler_characteristic : int
        ``V − E + F`` of the welded mesh.
    genus : int
        Total genus ``components − χ/2``.
    components : int
        Connected components of the surface.
    mesh : trimesh.Trimesh
        The projected mesh for export: components lifted to ``R^3`` (closed meshes
        there) unless one wraps around the box, in which case faces are unwrapped one
        by one and share no vertices across the seam.
    watertight : bool
        The welded mesh is closed on the periodic box: every edge in exactly two
        consistently oriented faces.  ``False`` also for an empty result.
    gauss_integral_field : float
        ``∫ K dS`` with ``K`` from the field, integrated like the energy: converges to
        ``2πχ`` (a check of the field curvature, independent of the mesh).
    volume_exact : bool
        ``False`` when a component wraps around the periodic box: the divergence
        theorem does not apply and ``volume`` is the second-order smoothed-indicator
        estimate (ramp width :data:`WRAPPED_VOLUME_RAMP` cells).
    wraps : bool
        Some component wraps around the periodic box (closed on the torus only).
    surface_residual : float
        Largest last move of the closest-point projection over the quadrature points
        (a distance; it bounds ``|f − level|/|∇f|`` at the foot point, which is of
        third order in it: below ``PASS_TOL = 1e-7`` grid spacings when the projection
        converged; above :data:`RESIDUAL_WARNING` grid spacings a ``RuntimeWarning``
        is issued).
    mesh_area : float
        Area of the flat triangles through the projected vertices (for reference).
    component_euler_characteristics : tuple of int
        ``χ`` per component, largest first.
    thinnest_inside, thinnest_outside : float
        The smallest diameter of a maximal ball in the enclosed and in the excluded
        region (length; :mod:`.thickness`); ``inf`` for an empty result.
    """

    area: float
    volume: float
    bending_energy: float
    gauss_integral: float
    euler_characteristic: int
    genus: int
    components: int
    mesh: object = dataclass_field(repr=False, compare=False)
    watertight: bool = False
    gauss_integral_field: float = 0.0
    volume_exact: bool = True
    wraps: bool = False
    surface_residual: float = 0.0
    mesh_area: float = 0.0
    component_euler_characteristics: tuple[int, ...] = ()
    thinnest_inside: float = math.inf
    thinnest_outside: float = math.inf

    @property
    def empty(self) -> bool:
        """No surface: the field does not cross the level on the grid."""
        return self.components == 0

    @property
    def reduced_volume(self) -> float:
        """``v = V / ((4π/3) R0³)``, ``R0 = √(A/4π)`` (docs/conventions.md); ``nan`` if empty."""
        if self.area <= 0:
            return math.nan
        r0 = math.sqrt(self.area / (4 * math.pi))
        return self.volume / (4 / 3 * math.pi * r0**3)


def _empty_result(field: np.ndarray, level: float, cell_volume: float) -> SurfaceMeasures:
    import trimesh

    inside = bool(np.all(field > level))
    return SurfaceMeasures(
        area=0.0,
        volume=float(field.size * cell_volume) if inside else 0.0,
        bending_energy=0.0,
        gauss_integral=0.0,
        euler_characteristic=0,
        genus=0,
        components=0,
        mesh=trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False),
        watertight=False,
    )


def measure_surface(
    field,
    spacing,
    origin,
    level: float = 0.0,
    *,
    profile: str = "identity",
    order: int = DEFAULT_ORDER,
    quadrature_degree: int = QUADRATURE_DEGREE,
    timings: dict | None = None,
    thickness_cap: float | None = None,
) -> SurfaceMeasures:
    """Measure the surface ``field = level`` of a periodic field.

    Parameters
    ----------
    field : (N0, N1, N2) array
        Node values on the periodic box, **positive inside** (phase field ``φ``, or the
        level-set indicator ``ρ``).  Node ``j`` of axis ``a`` is at
        ``origin[a] + j spacing[a]``; the period is ``N_a spacing[a]``.
    spacing : float or (3,) sequence
        Grid spacing ``h`` per axis (``grid.spacing``).
    origin : (3,) sequence
        Coordinates of node ``(0, 0, 0)`` (``grid.origin``).
    level : float, optional
        The iso-value of the surface.
    profile : {"identity", "tanh"}, optional
        ``"tanh"`` for a phase field (``|φ| ≤ 1``, a ``tanh`` profile across the
        interface): the measurement is done on ``ψ = artanh(φ)`` (clipped, see
        :data:`PHASE_FIELD_CLIP`) at the level ``artanh(level)``.  Every level set of
        ``ψ`` is the corresponding level set of ``φ``, so the surface, its topology and
        its curvature are unchanged; but for the profile ``φ = tanh(d/(√2 ε))``, ψ is
        the smooth ``d/(√2 ε)``, whereas φ itself varies on the scale ``ε``.  At a
        fixed ``ε/h`` (the backends' ``ε = 2.5 h``) the local interpolant of φ has a
        curvature error that does not fall with ``h``: measured on φ directly,
        ``∫½H²`` stalls at ≈ −3e-3 relative for every test shape at N = 32…128 (area
        and volume still converge at second order, ≈ 7e-6 at N = 64), while on ψ it
        converges like the signed distance (``tests/test_geometry.py``).  Default
        ``"identity"``: the field as given (signed distance, level-set indicator).
    order : int, optional
        Degree of the local interpolant (:data:`.interpolation.DEFAULT_ORDER`).
    quadrature_degree : int, optional
        Degree of the flat-triangle rule (:data:`.curvature.QUADRATURE_DEGREE`).
    timings : dict, optional
        If given, filled with the wall time in seconds of each stage (keys of
        :data:`STAGES`; ``benchmarks/bench_geometry.py`` prints them).
    thickness_cap : float, optional
        The widest feature the thinnest-feature figure measures (length; at least
        :data:`THICKNESS_CAP_CELLS` grid spacings, the default).

    Returns
    -------
    SurfaceMeasures
        For a field that does not cross ``level`` on the grid: the **empty result** —
        area, energies, χ, genus and components all zero, an empty mesh,
        ``watertight = False``, and ``volume = |Ω|`` if the field is above the level
        everywhere, ``0`` otherwise.

    Notes
    -----
    Surfaces crossing the periodic boundary are meshed on the torus and welded
    (:mod:`.mesh`); nodes exactly on the level are nudged so that no triangle is
    degenerate (they count as inside).  The volume is the sum over components of
    ``⅓∫(x − c)·n dS`` on the lifted components, plus the multiple of ``|Ω|`` that
    makes it agree with the node count of ``f > level`` (a bubble, whose outside is the
    inside, has a negative divergence-theorem volume).
    """
    clock = _Clock(timings)
    field = np.ascontiguousarray(field, dtype=float)  # one copy of a broadcast view, shared below
    if profile not in PROFILES:
        raise ValueError(f"measure_surface: profile must be one of {PROFILES}, got {profile!r}")
    if profile == "tanh":
        if not abs(level) < 1:
            raise ValueError(f"measure_surface: a tanh profile needs |level| < 1, got {level!r}")
        bound = 1.0 - PHASE_FIELD_CLIP
        field = np.clip(field, -bound, bound)
        np.arctanh(field, out=field)
        level = float(np.arctanh(level))
    clock("profile")
    mesh = extract_periodic_mesh(field, spacing, origin, level)
    shape = np.asarray(field.shape)
    h = mesh.lengths / shape
    cell_volume = float(np.prod(h))
    clock("mesh")
    if mesh.n_faces == 0:
        return _empty_result(field, level, cell_volume)

    topo = mesh_topology(mesh)
    clock("topology")
    # One interpolation polynomial per cell that holds a face or a vertex.
    nf = mesh.n_faces
    keys = np.concatenate([_cell_keys(mesh.face_cells, shape), _cell_keys(mesh.vertex_cells, shape)])
    ukeys, rows = np.unique(keys, return_inverse=True)
    rows = np.asarray(rows).reshape(-1)
    polys = CellPolynomials(
        field, h, mesh.origin, np.stack(np.unravel_index(ukeys, shape), axis=1), order=order
    )
    clock("polynomials")

    # Vertices onto the level set (the exported mesh's vertices), lifted into R^3.
    projected, vertex_normal = project_to_level(polys, mesh.vertices, rows[nf:], level)[:2]
    clock("projection")
    lifted, wraps = mesh.lift(projected)
    _, labels = mesh.component_labels()
    centre = np.stack([np.bincount(labels, lifted[:, a]) / np.bincount(labels) for a in range(3)], axis=1)
    clock("topology")
    quad = face_quadrature(
        polys, lifted, mesh.faces, rows[:nf], centre, labels[mesh.faces[:, 0]], level, quadrature_degree
    )
    clock("quadrature")

    # compensated sums in array order: deterministic, unlike numpy's SIMD reductions
    # (which depend on memory alignment), so a resumed run measures the same bits
    area = _sum(quad.area)
    bending = _sum(quad.bending)
    gauss_field = _sum(quad.gauss)
    volume, volume_exact = _volume(mesh, quad, wraps, field, level, cell_volume)

    hmin = float(np.min(h))
    residual = float(np.max(quad.residual))
    unconverged = int(np.count_nonzero(quad.residual > RESIDUAL_WARNING * hmin))
    sharp = int(np.count_nonzero(quad.max_curvature * hmin > UNDER_RESOLVED_CURVATURE))
    if unconverged or sharp:
        warnings.warn(
            f"measure_surface: the surface is under-resolved on {max(unconverged, sharp)} faces "
            f"(h = {hmin:.3g}): {sharp} bend by more than {UNDER_RESOLVED_CURVATURE:g} rad per grid "
            f"spacing (largest |k| h = {float(np.max(quad.max_curvature)) * hmin:.2f}), {unconverged} have "
            f"quadrature points that did not reach the level set (largest distance {residual:.2e}); "
            "the curvature integrals are unreliable there",
            RuntimeWarning,
            stacklevel=2,
        )
    gauss = float(2.0 * math.pi * mesh.n_vertices - _sum(quad.angle_sum))
    clock("sums")
    thick = thinnest_feature(projected, mesh.faces, mesh.lengths, mesh.origin, normals=vertex_normal,
                             cap=max(THICKNESS_CAP_CELLS * hmin, thickness_cap or 0.0))
    clock("thickness")
    exported = _export_mesh(mesh, lifted, bool(wraps.any()))
    clock("sums")
    return SurfaceMeasures(
        area=area,
        volume=volume,
        bending_energy=bending,
        gauss_integral=gauss,
        euler_characteristic=topo.euler_characteristic,
        genus=topo.genus,
        components=topo.components,
        mesh=exported,
        watertight=topo.closed,
        gauss_integral_field=gauss_field,
        volume_exact=volume_exact,
        wraps=bool(wraps.any()),
        surface_residual=residual,
        mesh_area=_sum(quad.flat_area),
        component_euler_characteristics=topo.component_euler_characteristics,
        thinnest_inside=thick.inside,
        thinnest_outside=thick.outside,
    )


class _Clock:
    """Accumulates the wall time since the previous call under a stage name."""

    def __init__(self, timings):
        self.timings = timings
        self.last = time.perf_counter()

    def __call__(self, stage):
        if self.timings is None:
            return
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + now - self.last
        self.last = now


#: Nodes per axis of the sphere :func:`warm_up` measures (a radius of a quarter of the box).
WARM_UP_NODES = 16


def warm_up(profile: str = "identity") -> float:
    """Load what a measurement runs (the compiled kernels, trimesh); return the seconds it took.

    One measurement of a small sphere (:data:`WARM_UP_NODES` nodes a side) with ``profile``:
    the first call in a process loads every kernel of the ruler from numba's cache (or
    compiles them, on a machine's first run) and imports trimesh, 0.3–0.8 s that a run
    books as its start-up rather than as its first measurement.
    """
    start = time.perf_counter()
    n = WARM_UP_NODES
    x = (np.arange(n) - n / 2) / n
    r = np.sqrt(x[:, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2)
    field = 0.25 - r
    if profile == "tanh":
        field = np.tanh(field * n / 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        measure_surface(np.ascontiguousarray(field), 1.0 / n, (-0.5, -0.5, -0.5), profile=profile)
    digital_euler_characteristic(field)  # the run's topology trigger (run/observers.py)
    return time.perf_counter() - start


def _sum(values) -> float:
    """``Σ values`` (compensated, deterministic: :func:`._kernels.compensated_sum`)."""
    from ._kernels import compensated_sum

    return float(compensated_sum(np.ascontiguousarray(values, dtype=float).reshape(-1)))


def _cell_keys(cells, shape):
    """Linear index of wrapped cell lower nodes."""
    return (cells[:, 0] * shape[1] + cells[:, 1]) * shape[2] + cells[:, 2]


def _volume(mesh: PeriodicMesh, quad, wraps, field, level, cell_volume):
    """Enclosed volume of ``f > level`` (see :func:`measure_surface`, Notes)."""
    box = float(np.prod(mesh.lengths))
    count = float(np.count_nonzero(field > level)) * cell_volume
    if wraps.any():
        # Smoothed indicator of the normalised distance (f − level)/|∇f|, with |∇f| by
        # periodic central differences: second order, and cheap on the whole grid.
        h = mesh.lengths / np.asarray(field.shape)
        grad2 = sum(((np.roll(field, -1, a) - np.roll(field, 1, a)) / (2 * h[a])) ** 2 for a in range(3))
        ramp = WRAPPED_VOLUME_RAMP * float(np.min(h))
        dist = (field - level) / np.maximum(np.sqrt(grad2), 1e-300)
        return float(np.sum(np.clip(0.5 + dist / ramp, 0.0, 1.0)) * cell_volume), False
    signed = _sum(quad.volume)
    shift = round((count - signed) / box)
    return signed + shift * box, True


def _export_mesh(mesh: PeriodicMesh, lifted, wraps: bool):
    import trimesh

    if not wraps:
        return trimesh.Trimesh(lifted, mesh.faces, process=False)
    corners = mesh.face_coordinates(lifted)
    faces = np.arange(3 * mesh.n_faces).reshape(-1, 3)
    return trimesh.Trimesh(corners.reshape(-1, 3), faces, process=False)


# --- field against mesh -------------------------------------------------------------


@dataclass(frozen=True)
class MeshComparison:
    """A backend's field functionals against the mesh measures of its zero level.

    Attributes
    ----------
    label : str
        What is compared (e.g. ``"phasefield G_eps/S_eps"``, ``"levelset F"``).
    field_energy, mesh_energy : float
        The field functional (``G_ε`` or ``F``) and the mesh's ``∫½H² dS``.
    energy_difference : float
        ``field_energy − mesh_energy``.
    energy_relative : float
        ``energy_difference / mesh_energy`` (``nan`` if the mesh energy is zero).
    field_area, mesh_area, area_difference, area_relative : float or None
        The same for the area (``S_ε`` against the mesh area), when a field area is
        given.
    """

    label: str
    field_energy: float
    mesh_energy: float
    energy_difference: float
    energy_relative: float
    field_area: float | None = None
    mesh_area: float | None = None
    area_difference: float | None = None
    area_relative: float | None = None

    def __str__(self) -> str:
        text = (
            f"{self.label}: energy field {self.field_energy:.6g} vs mesh {self.mesh_energy:.6g} "
            f"({100 * self.energy_relative:+.3g} %)"
        )
        if self.field_area is not None:
            text += (
                f"; area field {self.field_area:.6g} vs mesh {self.mesh_area:.6g} "
                f"({100 * self.area_relative:+.3g} %)"
            )
        return text


def _relative(diff: float, ref: float) -> float:
    return diff / ref if ref != 0 else math.nan


def compare_with_mesh(
    measures: SurfaceMeasures, field_energy: float, field_area: float | None = None, label: str = "field"
) -> MeshComparison:
    """Compare a backend's field functionals with the mesh measures of its surface.

    For the phase field pass ``G_ε`` (``field_energy``) and ``S_ε`` (``field_area``):
    both converge to the mesh values as ``ε → 0`` (diffuse bias ``O(ε²)``).  For the
    level set pass ``F``, with no area: ``F = ∫_Ω |∇ρ| H²`` averages ``∫H²`` over every
    level set the box carries, so it differs from ``∫½H²`` of ``ρ = 0`` by design
    (docs/conventions.md); the comparison states by how much.

    Parameters
    ----------
    measures : SurfaceMeasures
        From :func:`measure_surface` on the backend's indicator.
    field_energy : float
    field_area : float, optional
    label : str, optional

    Returns
    -------
    MeshComparison
    """
    e_diff = float(field_energy) - measures.bending_energy
    kwargs = {}
    if field_area is not None:
        a_diff = float(field_area) - measures.area
        kwargs = dict(
            field_area=float(field_area),
            mesh_area=measures.area,
            area_difference=a_diff,
            area_relative=_relative(a_diff, measures.area),
        )
    return MeshComparison(
        label=label,
        field_energy=float(field_energy),
        mesh_energy=measures.bending_energy,
        energy_difference=e_diff,
        energy_relative=_relative(e_diff, measures.bending_energy),
        **kwargs,
    )
