"""The memory a run will need, estimated from its scene before anything is allocated.

A run's peak resident memory is the libraries it loads plus a number of arrays the
size of the grid: ``estimate = libraries + fields · 8 N³ (+ constants)``, ``N³`` the
number of grid nodes, a "field" one float64 array on the grid (a complex half
spectrum of one component counts as one).  The counts are per component of the scene
(:data:`FIELDS` for the shared parts, each backend's own in its declaration:
``BackendSpec.memory``, :mod:`eulerian_vesicle.model.config`) and were measured
(``peak_memory_bytes`` of ``summary.json``, the peak resident set of the run) at 32³,
48³, 64³ and 96³ on 13 configurations (``benchmarks/bench_memory.py`` prints the table
and the error of the estimate; ``tests/test_run.py`` checks it at 32³ and, marked slow,
64³).  They include what a count of the code's arrays misses: the FFT plans' aligned
buffers, the recycling pools of the fluid's state arrays, the temporaries of the step,
the observers' working set.

:func:`estimate` needs only the scene (no numerics imported); :func:`available_bytes`
reads ``MemAvailable`` of ``/proc/meminfo`` and the cgroup's limit (a batch job's
allocation), the smaller of the two.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from ..model.backend import backend_spec
from .scene import backend_context

__all__ = ["MemoryEstimate", "estimate", "available_bytes", "format_bytes", "components", "reinitializes",
           "FIELDS", "LIBRARIES", "COMPILE_BYTES", "REINITIALIZATION_BYTES"]

MiB = 2**20

#: Resident memory of the loaded libraries and interpreter (bytes): ``core`` (Python,
#: NumPy, SciPy, pyFFTW, numba and the compiled kernels, the run machinery, a backend),
#: ``measurement`` (scikit-image and trimesh, loaded by the surface measurement).
LIBRARIES = {"core": 193 * MiB, "measurement": 33 * MiB}

#: A backend's reinitialization (when a flow carries the surface, so that its profile
#: drifts and is rebuilt; ``BackendSpec.reinitializes``, the level set's) evaluates the
#: ruler's interpolant on chunks of ``geometry.interpolation.CHUNK_POINTS`` points,
#: inside the step: a working set of this many bytes on top of the step's fields,
#: whatever the grid.
REINITIALIZATION_BYTES = 116 * MiB

#: Extra resident memory while numba compiles the kernels (a first run on a machine;
#: measured 50 MiB for the fluid alone, 150–230 MiB with a backend and the ruler).
COMPILE_BYTES = 200 * MiB

#: Grid fields (float64 arrays of ``N³``) at the peak, per shared component (fitted to
#: the measured peaks with the backends' own, ``BackendSpec.memory``;
#: ``benchmarks/bench_memory.py``).
FIELDS = {
    "grid_and_fft": 5.0,            # wavenumbers, masks, the FFT plans' aligned buffers
    "fluid.navier-stokes": 39.0,    # û, u, the ETD history, the step's work arrays and recycling pools
    "fluid.stokes": 29.0,
    "fluid.prescribed": 7.0,        # the flow and the copies the coupling keeps
    "coupled.prescribed": 13.0,     # a membrane in a prescribed flow (any backend)
    "outflow": 1.5,                 # the zone's masks and target flow
    "observer.surface": 6.5,        # marching cubes and the field's curvature
    "observer.fields": 4.0,         # the VTK writer's copy
}


@dataclass(frozen=True)
class MemoryEstimate:
    """The estimated peak of a run.

    Attributes
    ----------
    total_bytes : int
    nodes : int
        ``N³``: the grid's nodes.
    fields : float
        Grid fields at the peak (:data:`FIELDS` summed over the scene's components).
    parts : dict
        Fields per component.
    libraries_bytes, constant_bytes : int
        What does not scale with the grid.
    compile_bytes : int
        Included when the kernels will be compiled.
    """

    total_bytes: int
    nodes: int
    fields: float
    parts: Mapping[str, float] = field(default_factory=dict)
    libraries_bytes: int = 0
    constant_bytes: int = 0
    compile_bytes: int = 0

    @property
    def field_bytes(self) -> int:
        """Bytes of one grid field (``8 N³``)."""
        return 8 * self.nodes

    def describe(self) -> str:
        """Return the estimate as lines: the total, then each part."""
        lines = [f"memory estimate: {format_bytes(self.total_bytes)} "
                 f"({self.fields:g} grid fields of {format_bytes(self.field_bytes)} "
                 f"+ {format_bytes(self.libraries_bytes + self.constant_bytes + self.compile_bytes)} "
                 "libraries and constant working sets)"]
        for name, n in self.parts.items():
            lines.append(f"  {name:34s} {n:6g} fields  {format_bytes(n * self.field_bytes):>10s}")
        lines.append(f"  {'libraries':34s} {'':6s}         {format_bytes(self.libraries_bytes):>10s}")
        if self.constant_bytes:
            lines.append(f"  {'reinitialization':34s} {'':6s}         "
                         f"{format_bytes(self.constant_bytes):>10s}")
        if self.compile_bytes:
            lines.append(f"  {'compiling the kernels (once)':34s} {'':6s}         "
                         f"{format_bytes(self.compile_bytes):>10s}")
        return "\n".join(lines)


def format_bytes(n: float) -> str:
    """Return ``n`` bytes as ``"1.5 GiB"``."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def components(scene) -> dict[str, float]:
    """Return the grid fields of each component of ``scene`` (the parts of :func:`estimate`)."""
    parts = {"grid_and_fft": FIELDS["grid_and_fft"]}
    model = scene.fluid.model.value
    dynamic = model in ("navier-stokes", "stokes")
    if model != "none":
        parts[f"fluid.{model}"] = FIELDS[f"fluid.{model}"]
    backend = scene.backend.name
    if backend != "none":
        # the backend's own state and, with a dynamic fluid, what the coupling keeps for it
        parts.update(_spec(scene).memory(scene.backend.config, backend_context(scene)))
        if not dynamic and model == "prescribed":
            parts["coupled.prescribed"] = FIELDS["coupled.prescribed"]
    if scene.outflow is not None:
        parts["outflow"] = FIELDS["outflow"]
    if backend != "none" and scene.output.mesh_every > 0:
        parts["observer.surface"] = FIELDS["observer.surface"]
    if scene.output.fields_every > 0:
        parts["observer.fields"] = FIELDS["observer.fields"]
    return parts


def _spec(scene):
    return backend_spec(scene.backend.name)


def reinitializes(scene) -> bool:
    """Return whether the run's backend rebuilds its indicator in the step (``BackendSpec.reinitializes``)."""
    if scene.backend.name == "none":
        return False
    return bool(_spec(scene).reinitializes(scene.backend.config, backend_context(scene)))


def estimate(scene, *, compiling: bool = False) -> MemoryEstimate:
    """Return the estimated peak memory of a run of ``scene`` (nothing is allocated).

    ``libraries + fields · 8N³``, plus :data:`REINITIALIZATION_BYTES` for a backend
    that reinitializes (:func:`reinitializes`) and :data:`COMPILE_BYTES` when the run
    compiles the kernels.

    Parameters
    ----------
    scene : Scene
    compiling : bool
        The run will compile the numba kernels (:mod:`.compilation`).
    """
    nodes = math.prod(scene.grid.shape)
    field_bytes = 8 * nodes
    parts = components(scene)
    n_fields = sum(parts.values())
    measuring = scene.backend.name != "none" and scene.output.mesh_every > 0
    libraries = LIBRARIES["core"] + (LIBRARIES["measurement"] if measuring else 0)
    constant = 0
    grid_part = n_fields * field_bytes
    if reinitializes(scene):
        constant = REINITIALIZATION_BYTES
    extra = COMPILE_BYTES if compiling else 0
    total = libraries + constant + extra + grid_part
    return MemoryEstimate(int(total), nodes, n_fields, parts, libraries, constant, extra)


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_available() -> int | None:
    """Return what the cgroup (v2, else v1) still allows this process, or ``None``."""
    candidates = []
    try:
        with open("/proc/self/cgroup") as fh:
            for line in fh:
                parts = line.strip().split(":", 2)
                if len(parts) == 3 and parts[0] == "0":  # v2
                    candidates.append((Path("/sys/fs/cgroup") / parts[2].lstrip("/"),
                                       "memory.max", "memory.current"))
                elif len(parts) == 3 and "memory" in parts[1].split(","):
                    candidates.append((Path("/sys/fs/cgroup/memory") / parts[2].lstrip("/"),
                                       "memory.limit_in_bytes", "memory.usage_in_bytes"))
    except OSError:
        return None
    for folder, limit_name, usage_name in candidates:
        for d in (folder, *folder.parents):
            try:
                limit_text = (d / limit_name).read_text().strip()
                usage_text = (d / usage_name).read_text().strip()
            except OSError:
                continue
            if limit_text == "max":
                break
            try:
                limit, usage = int(limit_text), int(usage_text)
            except ValueError:
                break
            if limit >= 2**60:  # v1's "no limit"
                break
            return max(0, limit - usage)
    return None


def available_bytes() -> int | None:
    """Return the memory a new run may use: ``MemAvailable``, less where a cgroup limits it.

    ``$EULERIAN_VESICLE_MEMORY_AVAILABLE`` (bytes) replaces the reading (for tests, or a
    scheduler that knows better).  ``None`` where the system says nothing.
    """
    env = os.environ.get("EULERIAN_VESICLE_MEMORY_AVAILABLE")
    if env:
        try:
            return int(float(env))
        except ValueError:
            raise ValueError(f"EULERIAN_VESICLE_MEMORY_AVAILABLE = {env!r}: must be a number of "
                             "bytes") from None
    values = [v for v in (_meminfo_available(), _cgroup_available()) if v is not None]
    return min(values) if values else None
