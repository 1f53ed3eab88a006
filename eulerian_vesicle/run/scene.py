"""Scenes: a TOML file → validated, frozen configuration.

A scene names everything a run needs and nothing it does not: the grid, the clock,
the fluid model, the membrane physics (constraints, spontaneous curvature), the
initial shape, the initial or prescribed velocity, the backend (one key swaps it) and
each backend's own numerical table.  Validation happens once, here, at load time:
every error names the key, the bad value and what is allowed; unknown keys are
errors.  Values a run can technically use but should not (an interface narrower than
two grid spacings, a step above a backend's bound) are loud warnings.

Schema (defaults in brackets)::

    name = "…"                       description = "…"
    [grid]      n = 64 | [nx, ny, nz]          length [2π] = L | [Lx, Ly, Lz]
    [time]      t_end                          dt (fixed step) and/or cfl (adaptive)
                output_interval                dt_max [∞]   dt_min [0: off]
    [fluid]     model = navier-stokes | stokes | prescribed | none
                viscosity [0]
    [flow]      kind = zero | jet | shear | extension | taylor-green   (+ its parameters)
    [membrane]  spontaneous_curvature [0]
      [membrane.area], [membrane.volume]
                constraint = multipliers | penalty | off [off]
                target [initial value]          stiffness (penalty only)
    [shape]     kind = sphere | spheroid | torus | disc | two-spheres | file | helfrich
                (+ parameters; file: path, field = distance | phase, width (phase only);
                helfrich: branch, reduced_volume, area, axis [z]: see docs/scenes.md)
    [backend]   name = one of the registered backends (model.backend.BACKENDS) | none
    [<backend>] each registered backend's own table, declared by its configuration
                class (its BackendSpec; phasefield/config.py, levelset/config.py)
    [outflow]   axis = x | y | z   width [0.6]   velocity_rate [5000]   interface_rate [2e4]
                (optional: an outflow zone at the periodic seam, the paper's Dirichlet
                boundary; see eulerian_vesicle.model.outflow)
    [output]    mesh_every [1]  measure_on_change [true]  checkpoint_every [10]  ply [true]
                fields_every [0: off]
    [numerics]  fft = pyfftw | scipy [pyfftw]   threads [auto]   planner [FFTW_MEASURE]
                runaway_factor [1e3]

The full schema, key by key, with the semantic rules (stability bounds, output
interval, targets, initial-field files) is in ``docs/scenes.md``.
"""

from __future__ import annotations

import copy
import difflib
import importlib.resources
import math
import os
import tomllib
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from ..errors import SceneError, SceneWarning
from ..model.backend import BACKENDS, CONSTRAINT_MODES, ConstraintSpec, MembranePhysics, backend_spec
from ..model.config import BackendContext, to_table, unknown_key_error, validate_table
from ..model.fluid_models import FluidModel
from ..numerics.timestepping import COUPLING_SCHEMES, MAX_CFL, RUNGE_KUTTA_SCHEMES, SCHEMES

__all__ = [
    "SceneError",
    "SceneWarning",
    "Scene",
    "load_scene",
    "parse_scene",
    "apply_overrides",
    "shipped_scenes",
    "resolve_scene_path",
    "read_scene_text",
    "FLOW_KINDS",
    "SHAPE_KINDS",
    "FIELD_KINDS",
    "MAX_CFL",
]

FLOW_KINDS = ("zero", "jet", "shear", "extension", "taylor-green")
SHAPE_KINDS = ("sphere", "spheroid", "torus", "disc", "two-spheres", "file", "helfrich")
#: Axes a ``helfrich`` shape's symmetry axis may lie along.
SHAPE_AXES = ("x", "y", "z")
FFT_BACKENDS = ("pyfftw", "scipy")
PLANNERS = ("FFTW_ESTIMATE", "FFTW_MEASURE", "FFTW_PATIENT", "FFTW_EXHAUSTIVE")

#: Smallest grid a run accepts per axis.
MIN_NODES = 8
#: A shape must leave this many grid spacings between itself and its periodic copy.
SHAPE_MARGIN_CELLS = 4.0

#: What an initial-field file (``[shape] kind = "file"``) holds: a signed distance
#: (positive inside, length units) or a phase-field indicator in [-1, 1] (positive
#: inside, the profile ``tanh(d/(sqrt(2) width))`` of :func:`eulerian_vesicle.model.shapes.tanh_profile`).
FIELD_KINDS = ("distance", "phase")
#: A phase file may overshoot [-1, 1] by this much (a spectral solver's Gibbs
#: overshoot).  Its distance is ``sqrt(2) width artanh(phi)`` after clipping phi to
#: +-(1 - eulerian_vesicle.model.initial.PHASE_CLIP) (see initial.distance_from_phase).
PHASE_RANGE_TOLERANCE = 1e-3

#: The fluid's default scheme (``time.scheme``); the CFL bounds of every scheme are
#: ``timestepping.MAX_CFL`` (re-exported here).
FLUID_SCHEME = "etd3"
#: Fluid schemes a scene may name (``time.scheme``).
FLUID_SCHEMES = (*SCHEMES, *RUNGE_KUTTA_SCHEMES)

#: ``time.output_interval`` with a fixed ``time.dt`` must be an integer multiple of it
#: within this relative tolerance.
OUTPUT_INTERVAL_RTOL = 1e-9

#: Box lengths outside this range are refused: the numerics take powers of ``h`` up to
#: the fourth (the phase field's bulk Hessian), which overflow beyond it.
LENGTH_RANGE = (1e-12, 1e12)
#: Most steps a run may ask for (``t_end/dt``, or ``t_end/dt_max`` with an adaptive
#: step): more is almost surely a unit slip (and would not finish).
MAX_STEPS = 10**9
#: Most outputs a run may ask for (``t_end/output_interval``): ``diagnostics.csv`` is
#: rewritten at every output.
MAX_OUTPUTS = 100_000
#: Most FFT threads ``numerics.threads`` may name.
MAX_THREADS = 1024
#: A scene's ``name`` names its default run directory (``runs/<name>-<backend>``): it
#: may hold letters, digits and ``. _ + -`` (not start with a dot), no path separator.
NAME_CHARACTERS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._+-")
#: Largest scene file read (a scene is a few kB; anything larger is not one).
MAX_SCENE_BYTES = 4 * 2**20


_REQUIRED = object()


def _backend_names() -> tuple[str, ...]:
    """Return what ``backend.name`` may be: the registered backends (read at each parse), ``none``."""
    return (*BACKENDS, "none")


def _unknown_key_error(t: "_Table", unknown: list[str], allowed) -> SceneError:
    """Name each unknown key, with the closest allowed one (``difflib``) as a suggestion."""
    return unknown_key_error(t.path, unknown, allowed)


class _Table:
    """Reads one TOML table, remembering which keys were used (the rest are errors).

    ``expect`` declares the keys a table may hold and rejects the others at once, before
    any value is read: an unknown key (a typo such as ``t_ned``) is named even when a
    required key (``t_end``) is also missing.
    """

    def __init__(self, data: Mapping[str, Any], path: str, allowed=None):
        if not isinstance(data, Mapping):
            raise SceneError(f"scene key '{path}' must be a table, got {data!r}")
        self.data = dict(data)
        self.path = path
        self.used: set[str] = set()
        if allowed is not None:
            self.expect(allowed)

    def expect(self, allowed) -> None:
        unknown = sorted(set(self.data) - set(allowed))
        if unknown:
            raise _unknown_key_error(self, unknown, allowed)

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data

    def get(self, name: str, kind: type | tuple, default: Any = _REQUIRED, *, choices=None, check=None,
            what=""):
        self.used.add(name)
        if name not in self.data:
            if default is _REQUIRED:
                raise SceneError(f"scene key '{self.key(name)}' is missing{': ' + what if what else ''}")
            return default
        value = self.data[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        bool_as_number = isinstance(value, bool) and kind in (int, float)
        if kind is not None and not (isinstance(value, kind) and not bool_as_number):
            tname = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            raise SceneError(f"scene key '{self.key(name)}' = {value!r}: must be a {tname}")
        if choices is not None and value not in choices:
            allowed = ", ".join(map(str, choices))
            raise SceneError(f"scene key '{self.key(name)}' = {value!r}: must be one of {allowed}")
        if check is not None:
            ok, rule = check(value)
            if not ok:
                raise SceneError(f"scene key '{self.key(name)}' = {value!r}: must be {rule}")
        return value

    def sub(self, name: str, required: bool = False, allowed=None) -> "_Table":
        self.used.add(name)
        if name not in self.data:
            if required:
                raise SceneError(f"scene table '[{self.key(name)}]' is missing")
            return _Table({}, self.key(name))
        return _Table(self.data[name], self.key(name), allowed)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise _unknown_key_error(self, unknown, self.used)


def _safe_name(stem: str) -> str:
    """Return a file stem as a scene name: characters outside :data:`NAME_CHARACTERS` become ``_``."""
    name = "".join(c if c in NAME_CHARACTERS else "_" for c in stem).lstrip(".") or "scene"
    return name


def _name_rule(v: str):
    ok = bool(v) and not v.startswith(".") and set(v) <= NAME_CHARACTERS and len(v) <= 100
    return ok, ("a non-empty name of at most 100 letters, digits and . _ + - (not starting with a dot): it "
                "names the default run directory runs/<name>-<backend>")


def _positive(v):
    return (isinstance(v, (int, float)) and v > 0 and math.isfinite(v), "> 0 and finite")


def _nonnegative(v):
    return (isinstance(v, (int, float)) and v >= 0 and math.isfinite(v), ">= 0 and finite")


def _finite(v):
    return (math.isfinite(v), "finite")


def _vector3(t: _Table, name: str, default=None, positive=False):
    v = t.get(name, (list, int, float), default if default is not None else _REQUIRED)
    if isinstance(v, (int, float)):
        v = [float(v)] * 3
    if len(v) != 3 or not all(_is_number(c) and math.isfinite(c) for c in v):
        raise SceneError(f"scene key '{t.key(name)}' = {v!r}: must be a number or a list of 3 finite numbers")
    if positive and not all(c > 0 for c in v):
        raise SceneError(f"scene key '{t.key(name)}' = {v!r}: must be > 0")
    return tuple(float(c) for c in v)


# --- configuration dataclasses ---------------------------------------------------------


@dataclass(frozen=True)
class GridConfig:
    shape: tuple[int, int, int]
    lengths: tuple[float, float, float]


@dataclass(frozen=True)
class TimeConfig:
    """The clock: a fixed step ``dt``, or an adaptive one at CFL number ``cfl``.

    With ``cfl``, ``dt`` (if also given) is the first step and ``dt_max`` the cap;
    outputs every ``output_interval`` of simulated time.
    """

    t_end: float
    output_interval: float
    dt: float | None
    cfl: float | None
    dt_max: float
    #: Adaptive step only: a run whose step bound falls below it stops ("step-collapsed",
    #: checkpoint kept) instead of crawling (e.g. a surface fragmenting below the grid
    #: drives the level set's bending bound down).  0: never.
    dt_min: float = 0.0
    #: The coupled step's scheme (:data:`~.timestepping.COUPLING_SCHEMES`).
    coupling: str = "jacobi"
    #: The fluid's scheme (``etd1``–``etd3``, ``etdrk4``; the Jacobi coupling's).
    scheme: str = FLUID_SCHEME


@dataclass(frozen=True)
class FluidConfig:
    model: FluidModel
    viscosity: float


@dataclass(frozen=True)
class FlowConfig:
    """Initial velocity (dynamic fluids) or the prescribed velocity.

    ``params`` holds the kind's parameters (see :func:`eulerian_vesicle.model.initial.velocity_field`).
    """

    kind: str
    params: Mapping[str, Any]


@dataclass(frozen=True)
class ShapeConfig:
    kind: str
    params: Mapping[str, Any]


@dataclass(frozen=True)
class BackendConfig:
    """The backend a scene runs and its filled-in configuration.

    Attributes
    ----------
    name : str
        A registered backend (:data:`~eulerian_vesicle.model.backend.BACKENDS`) or ``"none"``.
    config : dataclass instance or None
        The backend's configuration (its spec's ``config`` class): the table's values
        and every default; ``None`` for ``"none"``.
    """

    name: str
    config: Any = None

    @property
    def params(self) -> Mapping[str, Any]:
        """The configuration as a read-only mapping, every field (``{}`` for ``"none"``)."""
        if self.config is None:
            return MappingProxyType({})
        return MappingProxyType({f.name: getattr(self.config, f.name) for f in fields(self.config)})


@dataclass(frozen=True)
class OutputConfig:
    """The ``[output]`` table: cadences in outputs (``time.output_interval``), 0 = off.

    ``mesh_every`` measures the surface (the mesh columns, topology events, PLY when
    ``ply``); ``measure_on_change`` measures it also at an output between those where
    the field's digital topology changed (:func:`~.observers.topology_changed`);
    ``fields_every`` writes the fields as VTK image data (``fields/*.vti``,
    ``fields.pvd``); ``checkpoint_every`` writes ``checkpoint.npz``.
    """

    mesh_every: int
    checkpoint_every: int
    ply: bool
    fields_every: int = 0
    measure_on_change: bool = True


@dataclass(frozen=True)
class OutflowConfig:
    axis: str
    width: float
    velocity_rate: float
    interface_rate: float


#: Defaults of ``[outflow]`` (eulerian_vesicle.model.outflow; measured on the paper's scene at
#: 48³–64³: the zone removes the membrane that the jet pushes into it within the zone's
#: width, and holds the flow there to the jet within a few per cent).
OUTFLOW_DEFAULTS = {"width": 0.6, "velocity_rate": 5000.0, "interface_rate": 2.0e4}


@dataclass(frozen=True)
class NumericsConfig:
    fft: str
    threads: int | None
    planner: str
    runaway_factor: float


@dataclass(frozen=True)
class Scene:
    """A validated scene.  ``raw`` is the resolved TOML document (defaults filled in)."""

    name: str
    description: str
    grid: GridConfig
    time: TimeConfig
    fluid: FluidConfig
    flow: FlowConfig
    membrane: MembranePhysics
    shape: ShapeConfig | None
    backend: BackendConfig
    output: OutputConfig
    numerics: NumericsConfig
    raw: Mapping[str, Any] = field(repr=False, compare=False)
    outflow: OutflowConfig | None = None
    warnings: tuple[str, ...] = ()


# --- parsing -----------------------------------------------------------------------------

def _top_keys() -> tuple[str, ...]:
    """Return the top level's keys: the shared tables and one table per registered backend."""
    return ("name", "description", "grid", "time", "fluid", "flow", "membrane", "shape", "backend",
            *BACKENDS, "outflow", "output", "numerics")


_TIME_KEYS = ("t_end", "dt", "cfl", "output_interval", "dt_max", "dt_min", "coupling", "scheme")
#: The ``[time]`` keys a scene may set per backend, in ``[time.<backend>]``: the step's
#: numerics (the run's length and its outputs stay common to both backends).
BACKEND_TIME_KEYS = ("scheme", "cfl", "dt", "dt_max", "dt_min", "coupling")


def _merge_backend_time(doc: dict) -> None:
    """Replace ``[time]``'s per-backend sub-tables by the running backend's values (in place).

    ``[time.<backend>]`` holds what that backend's runs take instead of the common
    ``[time]`` keys (:data:`BACKEND_TIME_KEYS`), so that one scene file gives each model
    its own best step while ``backend.name`` still swaps the model.  The resolved scene
    keeps the merged table only: it says what ran.
    """
    t = doc.get("time")
    if not isinstance(t, dict):
        return
    subs = {k: t.pop(k) for k in list(t) if isinstance(t[k], dict)}
    names = _backend_names()
    for k, sub in subs.items():
        if k not in names:
            raise SceneError(f"scene table '[time.{k}]': a per-backend time table is named after a backend "
                             f"({', '.join(names)}); the common time keys go in [time] itself")
        bad = sorted(set(sub) - set(BACKEND_TIME_KEYS))
        if bad:
            raise SceneError(f"scene key 'time.{k}.{bad[0]}' = {sub[bad[0]]!r}: not a per-backend time key; "
                             f"[time.{k}] may set {', '.join(BACKEND_TIME_KEYS)} (the others are common, "
                             "in [time])")
    backend = doc.get("backend")
    running = backend.get("name") if isinstance(backend, dict) else None
    if running in subs:
        t.update(subs[running])
_CONSTRAINT_KEYS = ("constraint", "target", "stiffness")

_FLOW_PARAMS = {
    "zero": {},
    "jet": {"amplitude": 50 * math.pi, "sharpness": 48 / math.pi**2},
    "shear": {"rate": 1.0},
    "extension": {"rate": 1.0},
    "taylor-green": {"amplitude": 1.0},
}

_SHAPE_PARAMS = {
    "sphere": {"radius": _REQUIRED},
    "spheroid": {"equatorial": _REQUIRED, "polar": _REQUIRED},
    "torus": {"major": _REQUIRED, "minor": _REQUIRED},
    "disc": {"area": _REQUIRED, "volume": _REQUIRED},
    "two-spheres": {"radius": _REQUIRED, "separation": _REQUIRED},
    "file": {},
    # branch, reduced_volume and axis are read by _parse_shape (not positive numbers).
    "helfrich": {"area": _REQUIRED},
}


def _parse_grid(t: _Table) -> GridConfig:
    n = t.get("n", (int, list))
    if isinstance(n, int):
        n = [n] * 3
    if len(n) != 3 or not all(isinstance(c, int) and not isinstance(c, bool) for c in n):
        raise SceneError(f"scene key '{t.key('n')}' = {n!r}: must be an integer or a list of 3 integers")
    if min(n) < MIN_NODES:
        raise SceneError(f"scene key '{t.key('n')}' = {n!r}: must be >= {MIN_NODES} per axis")
    lengths = _vector3(t, "length", default=2 * math.pi, positive=True)
    lo, hi = LENGTH_RANGE
    if not all(lo <= v <= hi for v in lengths):
        raise SceneError(f"scene key '{t.key('length')}' = {list(lengths)!r}: must be in [{lo:g}, {hi:g}] "
                         "(the numerics take powers of the grid spacing up to the fourth)")
    t.finish()
    return GridConfig(tuple(int(c) for c in n), lengths)


def _parse_time(t: _Table, grid: GridConfig) -> TimeConfig:
    t_end = t.get("t_end", float, check=_positive)
    dt = t.get("dt", float, None, check=_positive)
    coupling = t.get("coupling", str, "jacobi", choices=COUPLING_SCHEMES)
    if coupling == "energy-stable" and t.has("scheme"):
        raise SceneError(f"scene key '{t.key('scheme')}' = {t.data['scheme']!r}: time.coupling = "
                         "'energy-stable' has its own first-order fluid step (docs/coupling.md); drop "
                         "time.scheme")
    scheme = t.get("scheme", str, FLUID_SCHEME, choices=FLUID_SCHEMES)
    max_cfl = MAX_CFL[scheme]
    if coupling == "energy-stable":
        # energy-stable at every step: the CFL number is an accuracy choice only
        cfl = t.get("cfl", float, None, check=_positive)
    elif max_cfl == 0:
        cfl = t.get("cfl", float, None, check=lambda v: (
            False, f"a CFL-controlled step needs a fluid scheme stable on the imaginary axis; time.scheme = "
                   f"{scheme!r} amplifies every advected mode at every step: use \"etd3\" or \"etdrk4\""))
    else:
        cfl = t.get("cfl", float, None, check=lambda v: (
            0 < v <= max_cfl,
            f"in (0, {max_cfl:.4g}]: the fluid's {scheme} scheme is stable on the imaginary axis for CFL <= "
            f"{max_cfl:.4g} (timestepping.MAX_CFL; time.coupling = \"energy-stable\" has no such limit)"))
    if dt is None and cfl is None:
        raise SceneError(f"scene table '[{t.path}]' needs 'dt' (a fixed step) or 'cfl' (an adaptive one)")
    if dt is not None and dt > t_end:
        raise SceneError(f"scene key '{t.key('dt')}' = {dt!r}: must be <= time.t_end = {t_end!r}")
    fixed = cfl is None
    # The default: a tenth of the run, rounded to a whole number of fixed steps.
    default_out = t_end / 10 if not fixed else dt * max(1, round(t_end / 10 / dt))
    out = t.get("output_interval", float, default_out, check=_positive)
    if out > t_end * (1 + OUTPUT_INTERVAL_RTOL):
        raise SceneError(f"scene key '{t.key('output_interval')}' = {out!r}: "
                         f"must be <= time.t_end = {t_end!r}")
    if fixed:
        ratio = out / dt
        k = round(ratio)
        if k < 1 or abs(ratio - k) > OUTPUT_INTERVAL_RTOL * ratio:
            lo, hi = max(1, math.floor(ratio)), max(1, math.ceil(ratio))
            fits = [m * dt for m in (lo, hi) if m * dt <= t_end * (1 + OUTPUT_INTERVAL_RTOL)] or [dt]
            near = " or ".join(dict.fromkeys(f"{v:.12g}" for v in fits))
            raise SceneError(
                f"scene key '{t.key('output_interval')}' = {out!r}: must be a whole multiple of the fixed "
                f"step time.dt = {dt!r} (it is {ratio:.6g} steps); the nearest valid intervals are {near}"
            )
    if out < t_end / MAX_OUTPUTS:
        raise SceneError(f"scene key '{t.key('output_interval')}' = {out!r}: asks for {t_end / out:.3g} "
                         f"outputs (time.t_end / output_interval); at most {MAX_OUTPUTS} (diagnostics.csv is "
                         "rewritten at every output)")
    if fixed and t_end / dt > MAX_STEPS:
        raise SceneError(f"scene key '{t.key('dt')}' = {dt!r}: asks for {t_end / dt:.3g} steps to "
                         f"time.t_end = {t_end!r}; at most {MAX_STEPS:.0e} (a unit slip?)")
    if t.has("dt_max") and fixed:
        raise SceneError(f"scene key '{t.key('dt_max')}' = {t.data['dt_max']!r}: applies to the adaptive "
                         "step only; give time.cfl, or drop dt_max")
    dt_max = t.get("dt_max", float, math.inf, check=_positive)
    dt_min = t.get("dt_min", float, 0.0,
                   check=lambda v: (0 <= v < dt_max, f"in [0, time.dt_max = {dt_max:g})"))
    if not fixed and t_end / dt_max > MAX_STEPS:
        raise SceneError(f"scene key '{t.key('dt_max')}' = {dt_max!r}: caps the step so that time.t_end = "
                         f"{t_end!r} needs at least {t_end / dt_max:.3g} steps; at most {MAX_STEPS:.0e}")
    if dt_min > 0 and cfl is None:
        raise SceneError(f"scene key '{t.key('dt_min')}' = {dt_min!r}: applies to the adaptive step only; "
                         "give time.cfl, or drop dt_min")
    t.finish()
    return TimeConfig(t_end, out, dt, cfl, dt_max, dt_min, coupling, scheme)


def _parse_constraint(t: _Table) -> ConstraintSpec:
    mode = t.get("constraint", str, "off", choices=CONSTRAINT_MODES)
    target = t.get("target", float, None, check=_finite)
    if mode == "off" and target is not None:
        raise SceneError(f"scene key '{t.key('target')}' = {target!r} is only used with "
                         "constraint = \"multipliers\" or \"penalty\", not 'off'")
    stiffness = t.get("stiffness", float, 0.0 if mode != "penalty" else _REQUIRED, check=_positive,
                      what="a penalty constraint needs its stiffness M of (M/2)(X - X0)^2")
    if mode != "penalty" and t.has("stiffness"):
        raise SceneError(f"scene key '{t.key('stiffness')}' is only used with constraint = \"penalty\", "
                         f"not {mode!r}")
    t.finish()
    return ConstraintSpec(mode, target, stiffness)


def _check_area_target(membrane: MembranePhysics) -> None:
    """Check the area target: a value of the backend's own area functional, > 0 for every backend.

    The volume target's range depends on the backend's volume functional (an enclosed
    volume, or the phase field's ``V = int phi``): each backend's own rules check it
    (its :class:`~eulerian_vesicle.model.config.BackendSpec` ``check``).
    """
    area = membrane.area
    if area.mode != "off" and area.target is not None and not area.target > 0:
        raise SceneError(f"scene key 'membrane.area.target' = {area.target!r}: must be > 0 (the membrane's "
                         "area; omit it to hold the initial area)")


def _parse_kind_table(t: _Table, table: Mapping[str, Mapping[str, Any]], kinds: tuple[str, ...],
                      extra: dict) -> tuple[str, dict]:
    # Unknown keys first (against every kind's keys, then against the chosen kind's),
    # so that a typo is named even when a required key is also missing.
    keys_of = {k: {"kind", *table[k], *extra.get(k, {})} for k in kinds}
    named = t.data.get("kind")
    known = isinstance(named, str) and named in keys_of
    t.expect(keys_of[named] if known else set().union(*keys_of.values()))
    kind = t.get("kind", str, choices=kinds)
    params = {}
    for name, default in table[kind].items():
        check = _positive if default is _REQUIRED or default > 0 else _finite
        params[name] = t.get(name, float, default, check=check)
    for name, reader in extra.get(kind, {}).items():
        params[name] = reader(t, name)
    return kind, params


def _read_field_kind(t: _Table, name: str) -> str:
    return t.get(name, str, choices=FIELD_KINDS,
                 what='what the file holds: "distance" (a signed distance, positive inside) or "phase" '
                      '(an indicator in [-1, 1], positive inside, of interface width shape.width)')


def _read_field_width(t: _Table, name: str) -> float | None:
    holds = t.data.get("field")
    if holds != "phase":
        if t.has(name):
            t.used.add(name)
            raise SceneError(f"scene key '{t.key(name)}' = {t.data[name]!r} is only used with "
                             f"field = \"phase\", not {holds!r}")
        return None
    return t.get(name, float, check=_positive,
                 what="a phase file needs the interface width eps of its profile phi = tanh(d/(sqrt(2) eps)) "
                      "(length units), to recover the distance d")


def _read_helfrich_branch(t: _Table, name: str) -> str:
    from ..model.axisymmetric import BRANCHES

    return t.get(name, str, choices=BRANCHES,
                 what="which axisymmetric Helfrich minimum (eulerian_vesicle.model.axisymmetric): "
                      + ", ".join(BRANCHES))


def _read_reduced_volume(t: _Table, name: str) -> float:
    return t.get(name, float, check=lambda v: (
        0 < v <= 1, "in (0, 1]: v = V/((4 pi/3) R0^3), R0 = sqrt(A/(4 pi)), is 1 for a sphere and below "
                    "1 for every other closed surface"),
        what="the reduced volume v = V/((4 pi/3) R0^3) of the minimum")


def _helfrich_shape(p: Mapping[str, Any], path: str):
    """Solve the scene's ``helfrich`` shape (cached), as a :class:`SceneError` if it cannot be."""
    from ..model.initial import helfrich_shape

    try:
        return helfrich_shape(p["branch"], p["reduced_volume"], p["area"])
    except (RuntimeError, ValueError) as exc:
        raise SceneError(
            f"scene keys '{path}.branch' = {p['branch']!r}, "
            f"'{path}.reduced_volume' = {p['reduced_volume']!r}: "
            f"no {p['branch']} Helfrich minimum was found at this reduced volume ({exc})"
        ) from None


def _parse_shape(t: _Table, grid: GridConfig) -> ShapeConfig:
    center = lambda tt, name: _vector3(tt, name, default=0.0)  # noqa: E731
    extra = {k: {"center": center} for k in SHAPE_KINDS if k != "file"}
    extra["two-spheres"]["axis"] = lambda tt, name: tt.get(name, int, 1, choices=(0, 1, 2))
    extra["file"] = {"path": lambda tt, name: tt.get(name, str, what="the .npz holding the array 'field'"),
                     "field": _read_field_kind, "width": _read_field_width}
    extra["helfrich"].update(branch=_read_helfrich_branch, reduced_volume=_read_reduced_volume,
                             axis=lambda tt, name: tt.get(name, str, "z", choices=SHAPE_AXES,
                                                          what="the symmetry axis"))
    kind, params = _parse_kind_table(t, _SHAPE_PARAMS, SHAPE_KINDS, extra)
    if kind == "file" and params["width"] is None:
        del params["width"]
    t.finish()
    _check_shape_fits(kind, params, grid, t.path)
    return ShapeConfig(kind, params)


def _shape_extent(kind: str, p: Mapping[str, Any]) -> tuple[float, float, float]:
    """Diameter of the shape along each axis."""
    if kind == "sphere":
        return (2 * p["radius"],) * 3
    if kind == "spheroid":
        return (2 * p["equatorial"], 2 * p["equatorial"], 2 * p["polar"])
    if kind == "torus":
        w = 2 * (p["major"] + p["minor"])
        return (w, w, 2 * p["minor"])
    if kind == "disc":
        from ..model.initial import disc_semi_axes

        a, c = disc_semi_axes(p["area"], p["volume"])
        return (2 * a, 2 * a, 2 * c)
    if kind == "two-spheres":
        ext = [2 * p["radius"]] * 3
        ext[p["axis"]] = 2 * p["radius"] + p["separation"]
        return tuple(ext)
    if kind == "helfrich":
        from ..model.initial import helfrich_shape

        shape = helfrich_shape(p["branch"], p["reduced_volume"], p["area"])
        # The shape is placed by its volume centroid (z = 0 of the meridian) and wrapped
        # about it (minimum image), so what must fit is twice its reach from the centroid;
        # the stomatocyte is not symmetric about it.
        ext = [2 * float(np.max(shape.r))] * 3
        ext[SHAPE_AXES.index(p["axis"])] = 2 * float(np.max(np.abs(shape.z)))
        return tuple(ext)
    return (0.0, 0.0, 0.0)


def _check_shape_fits(kind: str, p: Mapping[str, Any], grid: GridConfig, path: str) -> None:
    if kind == "torus" and not p["major"] > p["minor"]:
        raise SceneError(f"scene key '{path}.minor' = {p['minor']!r}: must be < {path}.major = "
                         f"{p['major']!r} (a ring torus)")
    if kind == "two-spheres" and not p["separation"] > 2 * p["radius"]:
        raise SceneError(
            f"scene key '{path}.separation' = {p['separation']!r}: must exceed 2 x radius = "
            f"{2 * p['radius']!r} (the spheres would overlap)"
        )
    if kind == "disc":
        from ..model.initial import disc_semi_axes

        try:
            disc_semi_axes(p["area"], p["volume"])
        except ValueError as exc:
            raise SceneError(f"scene keys '{path}.area', '{path}.volume': {exc}") from None
    if kind == "helfrich":
        _helfrich_shape(p, path)
    ext = _shape_extent(kind, p)
    for axis, (e, length, n) in enumerate(zip(ext, grid.lengths, grid.shape)):
        margin = SHAPE_MARGIN_CELLS * length / n
        if e > length - margin:
            raise SceneError(
                f"scene table '[{path}]': a {kind} of extent {e:.4g} along axis {'xyz'[axis]} does not fit "
                f"in the box of length {length:.4g} (it must leave {SHAPE_MARGIN_CELLS:g} grid spacings to "
                "its periodic copy)"
            )


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _backend_context(table: str, grid: GridConfig, fluid: FluidModel, flow: FlowConfig, time: TimeConfig,
                     membrane: MembranePhysics | None) -> BackendContext:
    return BackendContext(table=table, shape=grid.shape, lengths=grid.lengths, fluid_model=fluid,
                          flow_kind=flow.kind, time_scheme=time.scheme, coupling=time.coupling, cfl=time.cfl,
                          membrane=membrane)


def backend_context(scene: Scene) -> BackendContext:
    """Return what the scene's backend's hooks read of the rest of the scene (its ``BackendSpec``)."""
    return _backend_context(scene.backend.name, scene.grid, scene.fluid.model, scene.flow, scene.time,
                            scene.membrane)


def _spec_of(name: str, chosen: bool):
    """Return the backend's declaration, or ``None`` for a table of a backend not installed."""
    try:
        return backend_spec(name)
    except ImportError as exc:
        if not chosen:
            return None  # a table kept for a backend this installation lacks: nothing to check it against
        raise SceneError(f"scene key 'backend.name' = {name!r}: its declaration {BACKENDS[name]} cannot "
                         f"be imported ({exc}); is the backend installed?") from None


def _parse_backend_tables(top: _Table, backend_name: str, grid: GridConfig, fluid: FluidConfig,
                          flow: FlowConfig, time: TimeConfig, membrane: MembranePhysics, warn: list[str]):
    """Validate every backend table present and the chosen one; return the chosen backend's config.

    Each table is checked against its backend's configuration class and by its own
    rules (``BackendSpec.check``); a table of a backend the scene does not run is
    checked too (one file may serve several backends), without the membrane (its
    targets are another backend's convention) and without its warnings.
    """
    chosen_config = None
    for name in list(BACKENDS):
        sub = top.sub(name)
        chosen = name == backend_name
        if not (sub.data or chosen):
            continue
        spec = _spec_of(name, chosen)
        if spec is None:
            continue
        config = validate_table(spec.config, sub.data, sub.path)
        context = _backend_context(sub.path, grid, fluid.model, flow, time, membrane if chosen else None)
        notes = list(spec.check(config, context))
        if chosen:
            warn.extend(notes)
            chosen_config = config
    return chosen_config


def parse_scene(doc: Mapping[str, Any], origin: str = "<scene>") -> Scene:
    """Validate a scene document (the dict ``tomllib`` returns)."""
    doc = copy.deepcopy(dict(doc))
    top = _Table(doc, "", _top_keys())
    name = top.get("name", str, _safe_name(Path(origin).stem), check=_name_rule)
    description = top.get("description", str, "")
    grid = _parse_grid(top.sub("grid", required=True, allowed=("n", "length")))
    _merge_backend_time(doc)
    time = _parse_time(top.sub("time", required=True, allowed=_TIME_KEYS), grid)
    ft = top.sub("fluid", allowed=("model", "viscosity"))
    fluid = FluidConfig(
        FluidModel(ft.get("model", str, "navier-stokes", choices=[m.value for m in FluidModel])),
        ft.get("viscosity", float, 0.0, check=_nonnegative),
    )
    ft.finish()
    flt = top.sub("flow")
    default_flow = "zero"
    kind, params = _parse_kind_table(flt, _FLOW_PARAMS, FLOW_KINDS, {}) if flt.data else (default_flow, {})
    flt.finish()
    flow = FlowConfig(kind, params)
    if fluid.model is FluidModel.NONE and kind != "zero":
        raise SceneError(f"scene key 'flow.kind' = {kind!r}: fluid.model = \"none\" carries no velocity; "
                         "use \"zero\" or another fluid model")
    if fluid.model is FluidModel.PRESCRIBED and kind == "zero":
        warn_zero = True
    else:
        warn_zero = False
    mt = top.sub("membrane", allowed=("spontaneous_curvature", "area", "volume"))
    membrane = MembranePhysics(
        spontaneous_curvature=mt.get("spontaneous_curvature", float, 0.0, check=lambda v: (
            math.isfinite(v) and abs(v) * min(L / n for L, n in zip(grid.lengths, grid.shape)) < 1,
            f"finite with |κ| h < 1 (h = {min(L / n for L, n in zip(grid.lengths, grid.shape)):.4g}): a "
            "spontaneous radius 1/|κ| below the grid spacing is not resolved")),
        area=_parse_constraint(mt.sub("area", allowed=_CONSTRAINT_KEYS)),
        volume=_parse_constraint(mt.sub("volume", allowed=_CONSTRAINT_KEYS)),
    )
    mt.finish()
    bt = top.sub("backend", required=True, allowed=("name",))
    backend_name = bt.get("name", str, choices=_backend_names())
    bt.finish()
    if backend_name != "none":
        _check_area_target(membrane)
    if fluid.model is FluidModel.NAVIER_STOKES and MAX_CFL[time.scheme] == 0:
        raise SceneError(f"scene key 'time.scheme' = {time.scheme!r}: with fluid.model = "
                         f"\"navier-stokes\" the {time.scheme} step amplifies every advected mode at every "
                         "step size (no CFL number is stable on the imaginary axis); use \"etd3\" or "
                         "\"etdrk4\" (it is fine for \"stokes\")")
    advected = backend_name != "none" and fluid.model is not FluidModel.NONE
    # with time.scheme = "etdrk4" a backend with stages is advected by the same RK4
    # (CFL 0.9003); one without holds its own Adams-Bashforth 3 transport, which the
    # assembly checks against the backend (Coupling.cfl_limit)
    if (advected and time.coupling == "jacobi" and time.scheme != "etdrk4" and time.cfl is not None
            and time.cfl > MAX_CFL["etd3"]):
        raise SceneError(
            f"scene key 'time.cfl' = {time.cfl!r}: must be in (0, {MAX_CFL['etd3']:.4g}] with a membrane: in "
            f"the Jacobi coupling the membrane's own transport is Adams-Bashforth 3, stable on the imaginary "
            f"axis for CFL <= {MAX_CFL['etd3']:.4g}, whatever time.scheme = {time.scheme!r} allows the "
            "fluid; time.coupling = \"energy-stable\" has no such limit")
    if time.coupling == "energy-stable" and (
            backend_name == "none" or fluid.model not in (FluidModel.NAVIER_STOKES, FluidModel.STOKES)):
        what = ("backend.name = \"none\"" if backend_name == "none"
                else f"fluid.model = \"{fluid.model.value}\"")
        raise SceneError(f"scene key 'time.coupling' = 'energy-stable': couples a membrane to a fluid that "
                         f"it moves; with {what} there is nothing to exchange; use \"jacobi\"")
    warn: list[str] = []
    if warn_zero:
        warn.append("fluid.model = \"prescribed\" with flow.kind = \"zero\": the membrane relaxes in a fluid "
                    "at rest; fluid.model = \"none\" does the same without the fluid arrays")
    backend_config = _parse_backend_tables(top, backend_name, grid, fluid, flow, time, membrane, warn)
    if backend_config is not None:
        # the resolved scene holds the filled-in table of the backend that runs (every
        # default made explicit, unset optional numbers left out): a run's scene.toml
        # says what ran, and reads back as an equal scene
        doc[backend_name] = to_table(backend_config)
    if backend_name == "none":
        shape = None
        if top.has("shape"):
            top.sub("shape")  # allowed (one file for several backends) but unused
        if membrane.area.mode != "off" or membrane.volume.mode != "off":
            raise SceneError("scene table '[membrane]' holds constraints but backend.name = \"none\" "
                             "has no membrane")
    else:
        shape = _parse_shape(top.sub("shape", required=True), grid)
    outflow = None
    if top.has("outflow"):
        zt = top.sub("outflow", allowed=("axis", *OUTFLOW_DEFAULTS))
        axis = zt.get("axis", str, choices=("x", "y", "z"))
        a = "xyz".index(axis)
        half = 0.25 * grid.lengths[a]
        outflow = OutflowConfig(
            axis=axis,
            width=zt.get("width", float, OUTFLOW_DEFAULTS["width"],
                         check=lambda v: (0 < v <= half, f"in (0, L/4 = {half:g}]")),
            velocity_rate=zt.get("velocity_rate", float, OUTFLOW_DEFAULTS["velocity_rate"],
                                 check=_nonnegative),
            interface_rate=zt.get("interface_rate", float, OUTFLOW_DEFAULTS["interface_rate"],
                                  check=_nonnegative),
        )
        zt.finish()
        if fluid.model not in (FluidModel.NAVIER_STOKES, FluidModel.STOKES) and outflow.velocity_rate > 0:
            warn.append(f"outflow.velocity_rate = {outflow.velocity_rate!r} with "
                        f"fluid.model = \"{fluid.model.value}\": only a dynamic fluid is forced; the zone "
                        "only absorbs the interface")
    ot = top.sub("output",
                 allowed=("mesh_every", "measure_on_change", "checkpoint_every", "ply", "fields_every"))
    output = OutputConfig(
        mesh_every=ot.get("mesh_every", int, 1, check=lambda v: (v >= 0, ">= 0 (0: never)")),
        checkpoint_every=ot.get("checkpoint_every", int, 10, check=lambda v: (v >= 1, ">= 1")),
        ply=ot.get("ply", bool, True),
        fields_every=ot.get("fields_every", int, 0, check=lambda v: (v >= 0, ">= 0 (0: never)")),
        measure_on_change=ot.get("measure_on_change", bool, True),
    )
    ot.finish()
    nt = top.sub("numerics", allowed=("fft", "threads", "planner", "runaway_factor"))
    numerics = NumericsConfig(
        fft=nt.get("fft", str, "pyfftw", choices=FFT_BACKENDS),
        threads=nt.get("threads", int, None,
                       check=lambda v: (1 <= v <= MAX_THREADS, f">= 1 and <= {MAX_THREADS}")),
        planner=nt.get("planner", str, "FFTW_MEASURE", choices=PLANNERS),
        runaway_factor=nt.get("runaway_factor", float, 1e3, check=lambda v: (v > 1, "> 1")),
    )
    nt.finish()
    top.finish()
    scene = Scene(
        name=name, description=description, grid=grid, time=time, fluid=fluid, flow=flow, membrane=membrane,
        shape=shape, backend=BackendConfig(backend_name, backend_config), output=output, numerics=numerics,
        raw=doc, warnings=tuple(warn), outflow=outflow,
    )
    for w in warn:
        warnings.warn(w, SceneWarning, stacklevel=2)
    return scene


# --- files, names and overrides -------------------------------------------------------------


def shipped_scenes() -> dict[str, Path]:
    """Scenes shipped with the package: name → path."""
    root = importlib.resources.files("eulerian_vesicle") / "scenes"
    return {Path(str(p)).stem: Path(str(p)) for p in root.iterdir() if str(p).endswith(".toml")}


def resolve_scene_path(scene: str | Path) -> Path:
    """Return the path of a scene file, or of a shipped scene given by name.

    Raises
    ------
    SceneError
        No such file or shipped scene, a directory, a broken link, something that is
        not a regular file (a FIFO would block the read forever).
    """
    p = Path(scene)
    text = str(scene)
    shipped = None
    if p.is_dir():
        shipped = shipped_scenes()
        if text in shipped:  # a folder of the same name as a shipped scene: the name wins
            return shipped[text]
        raise SceneError(f"scene {text!r} is a directory; give a scene file (.toml) or the name of a shipped "
                         "scene (eulerian-vesicle scenes)")
    if p.is_symlink() and not p.exists():
        raise SceneError(f"scene file {text!r} is a broken symbolic link (to {os.readlink(p)!r})")
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise SceneError(f"scene file {text!r} does not exist")
        if not p.is_file():
            raise SceneError(f"scene file {text!r} is not a regular file (a pipe, socket or device); "
                             "give a .toml file")
        return p
    shipped = shipped if shipped is not None else shipped_scenes()
    if text in shipped:
        return shipped[text]
    close = difflib.get_close_matches(text, list(shipped), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise SceneError(f"scene {text!r} is neither a file nor a shipped scene{hint}; "
                     f"shipped: {', '.join(sorted(shipped))}")


def read_scene_text(path: Path) -> str:
    """Return a scene file's text, as a :class:`SceneError` that names the file if it is not one.

    Refused: unreadable files, files larger than :data:`MAX_SCENE_BYTES`, bytes that
    are not UTF-8 (a binary file, a file saved as Latin-1 or UTF-16).
    """
    where = f"scene file {str(path)!r}"
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_SCENE_BYTES + 1)
    except PermissionError:
        raise SceneError(f"{where}: cannot be read (permission denied)") from None
    except IsADirectoryError:
        raise SceneError(f"{where} is a directory; give a .toml file") from None
    except OSError as exc:
        raise SceneError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    if len(data) > MAX_SCENE_BYTES:
        raise SceneError(f"{where} is larger than {MAX_SCENE_BYTES // 2**20} MiB: not a scene (a scene is a "
                         "few kB of TOML)")
    if b"\x00" in data:
        raise SceneError(f"{where} holds NUL bytes: a binary file, not a TOML scene")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{where} is not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r}); "
                         "a scene is a TOML file in UTF-8") from None
    return text.removeprefix("\ufeff")  # a UTF-8 byte-order mark is harmless


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string


def apply_overrides(doc: Mapping[str, Any], overrides: list[str]) -> dict:
    """Apply ``key.path=value`` overrides (``value`` in TOML syntax; bare words are strings)."""
    doc = copy.deepcopy(dict(doc))
    for item in overrides:
        if "=" not in item:
            raise SceneError(f"override {item!r} must look like key.path=value")
        path, text = item.split("=", 1)
        keys = [k.strip() for k in path.strip().split(".")]
        if not all(keys):
            raise SceneError(f"override {item!r}: the key path {path.strip()!r} has an empty part; "
                             "write it as table.key=value (e.g. grid.n=64)")
        node = doc
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise SceneError(f"override {item!r}: '{k}' is not a table")
        node[keys[-1]] = _parse_value(text.strip())
        if len(keys) == 2 and keys[0] == "time":
            # an override of a common time key applies to every backend: it replaces the
            # per-backend values ([time.<backend>]) of the same key
            for sub in doc["time"].values():
                if isinstance(sub, dict):
                    sub.pop(keys[1], None)
    return doc


def load_scene(scene: str | Path, overrides: list[str] | None = None, backend: str | None = None) -> Scene:
    """Load, override and validate a scene by path or shipped name.

    ``backend`` (the CLI's ``--backend``) is the same as ``--set backend.name=…``.
    """
    path = resolve_scene_path(scene)
    try:
        doc = tomllib.loads(read_scene_text(path))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"scene file {str(path)!r} is not valid TOML: {exc}") from None
    ov = list(overrides or [])
    if backend is not None:
        ov.append(f'backend.name="{backend}"')
    doc = apply_overrides(doc, ov)
    scene_obj = parse_scene(doc, origin=str(path))
    if scene_obj.shape is not None and scene_obj.shape.kind == "file":
        p = Path(scene_obj.shape.params["path"])
        if not p.is_absolute():
            p = (path.parent / p).resolve()
        params = dict(scene_obj.shape.params, path=str(p))
        warn = _check_field_file(p, scene_obj.grid, params["field"])
        for w in warn:
            warnings.warn(w, SceneWarning, stacklevel=2)
        scene_obj = _replace_shape(scene_obj, ShapeConfig("file", params), warn)
    return scene_obj


def _replace_shape(scene: Scene, shape: ShapeConfig, warn: list[str] = ()) -> Scene:
    from dataclasses import replace

    raw = copy.deepcopy(dict(scene.raw))
    raw.setdefault("shape", {})["path"] = shape.params["path"]
    return replace(scene, shape=shape, raw=raw, warnings=(*scene.warnings, *warn))


def _check_field_file(path: Path, grid: GridConfig, holds: str = "distance") -> list[str]:
    """Check an initial-field file (``[shape] kind = "file"``) and return its warnings.

    The file must be a pickle-free ``.npz`` holding a real, finite array ``field`` of the
    grid's shape that changes sign and fits what ``shape.field`` says it holds (a phase
    in [-1, 1], a distance no larger than the box diagonal).  The warnings: a distance
    that looks like a phase field.
    """
    where = f"scene key 'shape.path' = {str(path)!r}"
    if not path.exists():
        raise SceneError(f"{where}: the file does not exist")
    if not path.is_file():
        raise SceneError(f"{where}: not a file (a .npz archive holding the array 'field' is expected)")
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise SceneError(f"{where}: cannot be opened ({exc.strerror or exc})") from None
    with fh:
        try:
            data = np.load(fh, allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise SceneError(f"{where}: cannot read it as .npz without pickle ({exc})") from None
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise SceneError(f"{where}: a bare .npy array, not a .npz archive; "
                             "save it as np.savez(path, field=array)")
        with data:
            if "field" not in data.files:
                raise SceneError(f"{where}: the .npz holds {sorted(data.files)}, not 'field'")
            try:
                f = data["field"]
            except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
                raise SceneError(f"{where}: cannot read its array 'field' without pickle ({exc})") from None
    if f.dtype.kind not in "iuf":
        raise SceneError(f"{where}: 'field' has dtype {f.dtype}; it must be real numbers (a float or "
                         "integer dtype, not complex, boolean, string or object)")
    if f.shape != grid.shape:
        raise SceneError(f"{where}: 'field' has shape {f.shape}, the grid is {grid.shape}")
    f = f.astype(float, copy=False)
    bad = ~np.isfinite(f)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise SceneError(f"{where}: 'field' must be finite; {int(bad.sum())} values are NaN or infinite "
                         f"(the first at index {first}: {f[first]!r})")
    lo, hi = float(f.min()), float(f.max())
    key = f"scene key 'shape.field' = {holds!r}"
    if not hi > 0 > lo:
        raise SceneError(f"{key}: 'field' in {str(path)!r} spans [{lo:.6g}, {hi:.6g}]; it must change sign "
                         "(positive inside, negative outside) to hold a membrane")
    warn = []
    if holds == "phase":
        if lo < -1 - PHASE_RANGE_TOLERANCE or hi > 1 + PHASE_RANGE_TOLERANCE:
            raise SceneError(f"{key}: 'field' in {str(path)!r} spans [{lo:.6g}, {hi:.6g}]; a phase field "
                             f"must lie in [-1, 1] (tolerance {PHASE_RANGE_TOLERANCE:g}); a signed distance "
                             "is field = \"distance\"")
    else:
        diagonal = math.sqrt(sum(length * length for length in grid.lengths))
        if max(hi, -lo) > diagonal:
            raise SceneError(f"{key}: 'field' in {str(path)!r} spans [{lo:.6g}, {hi:.6g}]; a signed distance "
                             f"on this box is at most its diagonal {diagonal:.6g} in magnitude (length "
                             "units, not grid cells?)")
        if lo >= -1 and hi <= 1 and np.mean(np.abs(f) > 0.99) > 0.5:
            warn.append(f"{key}: 'field' in {str(path)!r} lies in [-1, 1] and is saturated at +-1 over most "
                        "of the box: it looks like a phase field; if it is one, say field = \"phase\" and "
                        "give shape.width")
    return warn
