"""Analysis shared by both backends: the surface ruler (mesh, measure, topology) and plots.

Modules
-------
mesh, interpolation, curvature, measure, topology, export, _kernels
    The ruler: the zero level meshed, measured and exported (below).
plotting
    The figures of a run directory (``eulerian-vesicle plot``).

The ruler
---------

The zero level of a backend's indicator (positive inside: the phase field ``φ``, the
level set ``ρ``) is meshed by periodic marching cubes and measured against the
project's conventions (docs/conventions.md, "The common ruler"): area, enclosed volume,
``∫ ½ H² dS``, ``∫ K dS = 2πχ``, Euler characteristic, genus, components.

Public API
----------
measure_surface(field, spacing, origin, level=0.0, *, profile="identity")
    Everything in one call, as a frozen :class:`SurfaceMeasures` (with the mesh).
TopologyTracker, TopologyEvent, TopologyState
    χ, genus and components over a run; each change reported as an event.
compare_with_mesh(measures, field_energy, field_area=None, label=...)
    A backend's ``G_ε``/``S_ε`` or ``F`` against the mesh measures.
export_ply(measures_or_mesh, path)
    Atomic PLY export.

How the ruler works, and how accurate it is
-------------------------------------------
Curvature from the marching-cubes triangles alone does not converge (cotangent and
ball measures stall at 2–12 %, see :mod:`.curvature`).  The ruler instead takes
curvature from the field — the degree-5 tensor Lagrange interpolant of each grid cube
that holds a triangle (:mod:`.interpolation`) — and integrates it over the curved
surface through the exact closest-point map of each flat triangle (:mod:`.curvature`).
Marching cubes runs only on the box of cubes that the surface crosses (:mod:`.mesh`);
the interpolation, projection, quadrature and mesh combinatorics are compiled loops
(numba, cached on disk; :mod:`._kernels`).  On the test shapes at N = 64 (signed
distances, and tanh phase fields with ``ε = 2.5 h`` measured with ``profile="tanh"``)
the relative errors are ≤ 1.4e-7 in area, ≤ 2.3e-7 in volume and ≤ 5.1e-4 in ``∫½H²``
(the paper's oblate vesicle 2.403 : 0.948; 1.3e-4 for a 2:1 oblate spheroid, 7e-6 for
the Clifford torus, 4e-9 for a sphere), falling at about fourth order (≥ 3.8) from
N = 64 to 128 (``tests/test_geometry.py`` prints the tables).  One measurement takes
0.02–0.14 s at 64³ and 0.09–0.47 s at 128³ on two shared cores, 13–23× less than the
previous ruler (``benchmarks/bench_geometry.py``; ``docs/ruler.md`` has the algorithm,
its parameters and the measured accuracy and speed).

Phase fields: pass ``profile="tanh"``.  On φ itself the curvature error does not fall
with h at fixed ``ε/h`` (``∫½H²`` stalls near −3e-3); see :func:`measure_surface`.

scikit-image and trimesh are imported only inside this subpackage, and only when a
name below is first used (PEP 562).
"""

from __future__ import annotations

from .._lazy import lazy_exports

#: Public name → the submodule that defines it.
_PUBLIC = {
    "measure_surface": ".measure",
    "warm_up": ".measure",
    "SurfaceMeasures": ".measure",
    "PROFILES": ".measure",
    "compare_with_mesh": ".measure",
    "MeshComparison": ".measure",
    "export_ply": ".export",
    "TopologyTracker": ".topology",
    "TopologyEvent": ".topology",
    "TopologyState": ".topology",
    "plot_run": ".plotting",
}

__all__ = sorted(_PUBLIC)


__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC, globals())
