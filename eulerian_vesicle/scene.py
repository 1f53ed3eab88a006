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
    [shape]     kind = sphere | spheroid | torus | disc | two-spheres | file (+ parameters)
    [backend]   name = phasefield | levelset | none
    [phasefield], [levelset]   the backend's own parameters (its constructor's keywords)
    [outflow]   axis = x | y | z   width [0.6]   velocity_rate [5000]   interface_rate [2e4]
                (optional: an outflow zone at the periodic seam, the paper's Dirichlet
                boundary; see eulerian_vesicle.outflow)
    [output]    mesh_every [1]  checkpoint_every [10]  ply [true]
    [numerics]  fft = pyfftw | scipy [pyfftw]   threads [auto]   planner [FFTW_MEASURE]
                runaway_factor [1e3]
"""

from __future__ import annotations

import copy
import importlib.resources
import inspect
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .backend import BACKENDS, CONSTRAINT_MODES, ConstraintSpec, MembranePhysics
from .fluid import FluidModel

__all__ = [
    "SceneError",
    "SceneWarning",
    "Scene",
    "load_scene",
    "parse_scene",
    "apply_overrides",
    "shipped_scenes",
    "resolve_scene_path",
    "FLOW_KINDS",
    "SHAPE_KINDS",
]

FLOW_KINDS = ("zero", "jet", "shear", "extension", "taylor-green")
SHAPE_KINDS = ("sphere", "spheroid", "torus", "disc", "two-spheres", "file")
BACKEND_NAMES = (*BACKENDS, "none")
FFT_BACKENDS = ("pyfftw", "scipy")
PLANNERS = ("FFTW_ESTIMATE", "FFTW_MEASURE", "FFTW_PATIENT", "FFTW_EXHAUSTIVE")

#: Smallest grid a run accepts per axis.
MIN_NODES = 8
#: Interface widths below this many grid spacings are rejected (the profile is not
#: resolved at all); below ``WARN_INTERFACE_CELLS`` a warning is raised.
MIN_INTERFACE_CELLS = 1.0
WARN_INTERFACE_CELLS = 2.0
#: A shape must leave this many grid spacings between itself and its periodic copy.
SHAPE_MARGIN_CELLS = 4.0


class SceneError(ValueError):
    """An invalid scene: the message names the key, the value and what is allowed."""


class SceneWarning(UserWarning):
    """A scene a run can use but probably should not."""


_REQUIRED = object()


class _Table:
    """Reads one TOML table, remembering which keys were used (the rest are errors)."""

    def __init__(self, data: Mapping[str, Any], path: str):
        if not isinstance(data, Mapping):
            raise SceneError(f"scene key '{path}' must be a table, got {data!r}")
        self.data = dict(data)
        self.path = path
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def has(self, name: str) -> bool:
        return name in self.data

    def get(self, name: str, kind: type | tuple, default: Any = _REQUIRED, *, choices=None, check=None, what=""):
        self.used.add(name)
        if name not in self.data:
            if default is _REQUIRED:
                raise SceneError(f"scene key '{self.key(name)}' is missing{': ' + what if what else ''}")
            return default
        value = self.data[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if kind is not None and not (isinstance(value, kind) and not (isinstance(value, bool) and kind in (int, float))):
            tname = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            raise SceneError(f"scene key '{self.key(name)}' = {value!r}: must be a {tname}")
        if choices is not None and value not in choices:
            raise SceneError(f"scene key '{self.key(name)}' = {value!r}: must be one of {', '.join(map(str, choices))}")
        if check is not None:
            ok, rule = check(value)
            if not ok:
                raise SceneError(f"scene key '{self.key(name)}' = {value!r}: must be {rule}")
        return value

    def sub(self, name: str, required: bool = False) -> "_Table":
        self.used.add(name)
        if name not in self.data:
            if required:
                raise SceneError(f"scene table '[{self.key(name)}]' is missing")
            return _Table({}, self.key(name))
        return _Table(self.data[name], self.key(name))

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            allowed = ", ".join(sorted(self.used)) or "(none)"
            where = f"[{self.path}]" if self.path else "the top level"
            raise SceneError(f"unknown scene key '{self.key(unknown[0])}' in {where}; allowed here: {allowed}")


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
    if len(v) != 3 or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v):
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
    """``dt`` fixed, or ``cfl`` adaptive (``dt``, if also given, is then the first step
    and ``dt_max`` the cap); outputs every ``output_interval`` of simulated time."""

    t_end: float
    output_interval: float
    dt: float | None
    cfl: float | None
    dt_max: float
    #: Adaptive step only: a run whose step bound falls below it stops ("step-collapsed",
    #: checkpoint kept) instead of crawling (e.g. a surface fragmenting below the grid
    #: drives the level set's bending bound down).  0: never.
    dt_min: float = 0.0


@dataclass(frozen=True)
class FluidConfig:
    model: FluidModel
    viscosity: float


@dataclass(frozen=True)
class FlowConfig:
    """Initial velocity (dynamic fluids) or the prescribed velocity.  ``params`` holds
    the kind's parameters (see :func:`eulerian_vesicle.initial.velocity_field`)."""

    kind: str
    params: Mapping[str, Any]


@dataclass(frozen=True)
class ShapeConfig:
    kind: str
    params: Mapping[str, Any]


@dataclass(frozen=True)
class BackendConfig:
    name: str
    params: Mapping[str, Any]


@dataclass(frozen=True)
class OutputConfig:
    mesh_every: int
    checkpoint_every: int
    ply: bool


@dataclass(frozen=True)
class OutflowConfig:
    axis: str
    width: float
    velocity_rate: float
    interface_rate: float


#: Defaults of ``[outflow]`` (eulerian_vesicle.outflow; measured on the paper's scene at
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
    t.finish()
    return GridConfig(tuple(int(c) for c in n), lengths)


def _parse_time(t: _Table, grid: GridConfig) -> TimeConfig:
    t_end = t.get("t_end", float, check=_positive)
    dt = t.get("dt", float, None, check=_positive)
    cfl = t.get("cfl", float, None, check=lambda v: (0 < v <= 2, "in (0, 2]"))
    if dt is None and cfl is None:
        raise SceneError(f"scene table '[{t.path}]' needs 'dt' (a fixed step) or 'cfl' (an adaptive one)")
    out = t.get("output_interval", float, t_end / 10, check=_positive)
    dt_max = t.get("dt_max", float, math.inf, check=_positive)
    dt_min = t.get("dt_min", float, 0.0, check=lambda v: (0 <= v < dt_max, f"in [0, time.dt_max = {dt_max:g})"))
    if dt_min > 0 and cfl is None:
        raise SceneError(f"scene key '{t.key('dt_min')}' = {dt_min!r}: applies to the adaptive step only; "
                         "give time.cfl, or drop dt_min")
    if dt is not None and dt > t_end:
        raise SceneError(f"scene key '{t.key('dt')}' = {dt!r}: must be <= time.t_end = {t_end!r}")
    if out > t_end:
        raise SceneError(f"scene key '{t.key('output_interval')}' = {out!r}: must be <= time.t_end = {t_end!r}")
    t.finish()
    return TimeConfig(t_end, out, dt, cfl, dt_max, dt_min)


def _parse_constraint(t: _Table) -> ConstraintSpec:
    mode = t.get("constraint", str, "off", choices=CONSTRAINT_MODES)
    target = t.get("target", float, None, check=_finite)
    stiffness = t.get("stiffness", float, 0.0 if mode != "penalty" else _REQUIRED, check=_positive,
                      what="a penalty constraint needs its stiffness M of (M/2)(X - X0)^2")
    if mode != "penalty" and t.has("stiffness"):
        raise SceneError(f"scene key '{t.key('stiffness')}' is only used with constraint = \"penalty\", not {mode!r}")
    t.finish()
    return ConstraintSpec(mode, target, stiffness)


def _parse_kind_table(t: _Table, table: Mapping[str, Mapping[str, Any]], kinds: tuple[str, ...], extra: dict) -> tuple[str, dict]:
    kind = t.get("kind", str, choices=kinds)
    params = {}
    for name, default in table[kind].items():
        params[name] = t.get(name, float, default, check=_positive if default is _REQUIRED or default > 0 else _finite)
    for name, reader in extra.get(kind, {}).items():
        params[name] = reader(t, name)
    return kind, params


def _parse_shape(t: _Table, grid: GridConfig) -> ShapeConfig:
    center = lambda tt, name: _vector3(tt, name, default=0.0)  # noqa: E731
    extra = {k: {"center": center} for k in SHAPE_KINDS if k != "file"}
    extra["two-spheres"]["axis"] = lambda tt, name: tt.get(name, int, 1, choices=(0, 1, 2))
    extra["file"] = {"path": lambda tt, name: tt.get(name, str)}
    kind, params = _parse_kind_table(t, _SHAPE_PARAMS, SHAPE_KINDS, extra)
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
        from .initial import disc_semi_axes

        a, c = disc_semi_axes(p["area"], p["volume"])
        return (2 * a, 2 * a, 2 * c)
    if kind == "two-spheres":
        ext = [2 * p["radius"]] * 3
        ext[p["axis"]] = 2 * p["radius"] + p["separation"]
        return tuple(ext)
    return (0.0, 0.0, 0.0)


def _check_shape_fits(kind: str, p: Mapping[str, Any], grid: GridConfig, path: str) -> None:
    if kind == "torus" and not p["major"] > p["minor"]:
        raise SceneError(f"scene key '{path}.minor' = {p['minor']!r}: must be < {path}.major = {p['major']!r} (a ring torus)")
    if kind == "two-spheres" and not p["separation"] > 2 * p["radius"]:
        raise SceneError(
            f"scene key '{path}.separation' = {p['separation']!r}: must exceed 2 x radius = {2 * p['radius']!r} "
            "(the spheres would overlap)"
        )
    if kind == "disc":
        from .initial import disc_semi_axes

        try:
            disc_semi_axes(p["area"], p["volume"])
        except ValueError as exc:
            raise SceneError(f"scene keys '{path}.area', '{path}.volume': {exc}") from None
    ext = _shape_extent(kind, p)
    for axis, (e, length, n) in enumerate(zip(ext, grid.lengths, grid.shape)):
        margin = SHAPE_MARGIN_CELLS * length / n
        if e > length - margin:
            raise SceneError(
                f"scene table '[{path}]': a {kind} of extent {e:.4g} along axis {'xyz'[axis]} does not fit in the box "
                f"of length {length:.4g} (it must leave {SHAPE_MARGIN_CELLS:g} grid spacings to its periodic copy)"
            )


def _backend_keywords(name: str) -> set[str]:
    module, cls = BACKENDS[name].split(":")
    backend_cls = getattr(importlib.import_module(module), cls)
    params = inspect.signature(backend_cls.__init__).parameters
    return {p for p in params if p not in ("self", "grid", "transform", "physics")}


def _parse_backend_table(t: _Table, name: str, grid: GridConfig, warn: list[str]) -> dict:
    allowed = _backend_keywords(name)
    unknown = sorted(set(t.data) - allowed)
    if unknown:
        raise SceneError(f"unknown scene key '{t.key(unknown[0])}' in [{t.path}]; allowed here: {', '.join(sorted(allowed))}")
    params = dict(t.data)
    for k, v in params.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise SceneError(f"scene key '{t.key(k)}' = {v!r}: must be finite")
    h = min(l / n for l, n in zip(grid.lengths, grid.shape))
    width_cells = None
    if "interface_width" in params:
        width_cells = params["interface_width"] / h
        key = "interface_width"
    elif "interface_width_cells" in params:
        width_cells = params["interface_width_cells"]
        key = "interface_width_cells"
    if width_cells is not None:
        if not width_cells >= MIN_INTERFACE_CELLS:
            raise SceneError(
                f"scene key '{t.key(key)}' = {params[key]!r}: the interface is {width_cells:.3g} grid spacings wide; "
                f"it must be at least {MIN_INTERFACE_CELLS:g} (h = {h:.4g})"
            )
        if width_cells < WARN_INTERFACE_CELLS:
            warn.append(
                f"scene key '{t.key(key)}' = {params[key]!r}: the interface is only {width_cells:.3g} grid spacings wide "
                f"(< {WARN_INTERFACE_CELLS:g}); the profile is under-resolved and the run may be inaccurate or unstable"
            )
    return params


def parse_scene(doc: Mapping[str, Any], origin: str = "<scene>") -> Scene:
    """Validate a scene document (the dict ``tomllib`` returns)."""
    doc = copy.deepcopy(dict(doc))
    top = _Table(doc, "")
    name = top.get("name", str, Path(origin).stem)
    description = top.get("description", str, "")
    grid = _parse_grid(top.sub("grid", required=True))
    time = _parse_time(top.sub("time", required=True), grid)
    ft = top.sub("fluid")
    fluid = FluidConfig(
        FluidModel(ft.get("model", str, "navier-stokes", choices=[m.value for m in FluidModel])),
        ft.get("viscosity", float, 0.0, check=_nonnegative),
    )
    ft.finish()
    if fluid.model is FluidModel.NAVIER_STOKES and time.cfl is None and time.dt is None:  # pragma: no cover - caught above
        raise SceneError("time step missing")
    flt = top.sub("flow")
    default_flow = "zero"
    kind, params = _parse_kind_table(flt, _FLOW_PARAMS, FLOW_KINDS, {}) if flt.data else (default_flow, {})
    flt.finish()
    flow = FlowConfig(kind, params)
    if fluid.model is FluidModel.NONE and kind != "zero":
        raise SceneError(f"scene key 'flow.kind' = {kind!r}: fluid.model = \"none\" carries no velocity; use \"zero\" or another fluid model")
    if fluid.model is FluidModel.PRESCRIBED and kind == "zero":
        warn_zero = True
    else:
        warn_zero = False
    mt = top.sub("membrane")
    membrane = MembranePhysics(
        spontaneous_curvature=mt.get("spontaneous_curvature", float, 0.0, check=_finite),
        area=_parse_constraint(mt.sub("area")),
        volume=_parse_constraint(mt.sub("volume")),
    )
    mt.finish()
    bt = top.sub("backend", required=True)
    backend_name = bt.get("name", str, choices=BACKEND_NAMES)
    bt.finish()
    warn: list[str] = []
    if warn_zero:
        warn.append("fluid.model = \"prescribed\" with flow.kind = \"zero\": the membrane relaxes in a fluid at rest; "
                    "fluid.model = \"none\" does the same without the fluid arrays")
    backend_params: dict[str, Any] = {}
    for name_ in BACKENDS:
        sub = top.sub(name_)
        if sub.data or name_ == backend_name:
            parsed = _parse_backend_table(sub, name_, grid, warn if name_ == backend_name else [])
            if name_ == backend_name:
                backend_params = parsed
    if backend_name == "none":
        shape = None
        if top.has("shape"):
            top.sub("shape")  # allowed (one file for several backends) but unused
        if membrane.area.mode != "off" or membrane.volume.mode != "off":
            raise SceneError("scene table '[membrane]' holds constraints but backend.name = \"none\" has no membrane")
    else:
        shape = _parse_shape(top.sub("shape", required=True), grid)
    outflow = None
    if top.has("outflow"):
        zt = top.sub("outflow")
        axis = zt.get("axis", str, choices=("x", "y", "z"))
        a = "xyz".index(axis)
        half = 0.25 * grid.lengths[a]
        outflow = OutflowConfig(
            axis=axis,
            width=zt.get("width", float, OUTFLOW_DEFAULTS["width"],
                         check=lambda v: (0 < v <= half, f"in (0, L/4 = {half:g}]")),
            velocity_rate=zt.get("velocity_rate", float, OUTFLOW_DEFAULTS["velocity_rate"], check=_nonnegative),
            interface_rate=zt.get("interface_rate", float, OUTFLOW_DEFAULTS["interface_rate"], check=_nonnegative),
        )
        zt.finish()
        if fluid.model not in (FluidModel.NAVIER_STOKES, FluidModel.STOKES) and outflow.velocity_rate > 0:
            warn.append(f"outflow.velocity_rate = {outflow.velocity_rate!r} with fluid.model = \"{fluid.model.value}\": "
                        "only a dynamic fluid is forced; the zone only absorbs the interface")
    ot = top.sub("output")
    output = OutputConfig(
        mesh_every=ot.get("mesh_every", int, 1, check=lambda v: (v >= 0, ">= 0 (0: never)")),
        checkpoint_every=ot.get("checkpoint_every", int, 10, check=lambda v: (v >= 1, ">= 1")),
        ply=ot.get("ply", bool, True),
    )
    ot.finish()
    nt = top.sub("numerics")
    numerics = NumericsConfig(
        fft=nt.get("fft", str, "pyfftw", choices=FFT_BACKENDS),
        threads=nt.get("threads", int, None, check=lambda v: (v >= 1, ">= 1")),
        planner=nt.get("planner", str, "FFTW_MEASURE", choices=PLANNERS),
        runaway_factor=nt.get("runaway_factor", float, 1e3, check=lambda v: (v > 1, "> 1")),
    )
    nt.finish()
    top.finish()
    scene = Scene(
        name=name, description=description, grid=grid, time=time, fluid=fluid, flow=flow, membrane=membrane,
        shape=shape, backend=BackendConfig(backend_name, backend_params), output=output, numerics=numerics,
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
    """A path to a scene file, or the name of a shipped scene."""
    p = Path(scene)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise SceneError(f"scene file {str(p)!r} does not exist")
        return p
    shipped = shipped_scenes()
    if str(scene) in shipped:
        return shipped[str(scene)]
    raise SceneError(f"scene {str(scene)!r} is neither a file nor a shipped scene; shipped: {', '.join(sorted(shipped))}")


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
        keys = path.strip().split(".")
        node = doc
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise SceneError(f"override {item!r}: '{k}' is not a table")
        node[keys[-1]] = _parse_value(text.strip())
    return doc


def load_scene(scene: str | Path, overrides: list[str] | None = None, backend: str | None = None) -> Scene:
    """Load, override and validate a scene by path or shipped name.

    ``backend`` (the CLI's ``--backend``) is the same as ``--set backend.name=…``.
    """
    path = resolve_scene_path(scene)
    try:
        doc = tomllib.loads(path.read_text())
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
        _check_field_file(p, scene_obj.grid)
        scene_obj = _replace_shape(scene_obj, ShapeConfig("file", params))
    return scene_obj


def _replace_shape(scene: Scene, shape: ShapeConfig) -> Scene:
    from dataclasses import replace

    raw = copy.deepcopy(dict(scene.raw))
    raw.setdefault("shape", {})["path"] = shape.params["path"]
    return replace(scene, shape=shape, raw=raw)


def _check_field_file(path: Path, grid: GridConfig) -> None:
    if not path.exists():
        raise SceneError(f"scene key 'shape.path' = {str(path)!r}: the file does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            if "field" not in data:
                raise SceneError(f"scene key 'shape.path' = {str(path)!r}: the .npz holds {sorted(data.files)}, not 'field'")
            f = data["field"]
    except (OSError, ValueError) as exc:
        raise SceneError(f"scene key 'shape.path' = {str(path)!r}: cannot read it as .npz without pickle ({exc})") from None
    if f.shape != grid.shape:
        raise SceneError(f"scene key 'shape.path' = {str(path)!r}: 'field' has shape {f.shape}, the grid is {grid.shape}")
    if not np.all(np.isfinite(f)) or not (f.max() > 0 > f.min()):
        raise SceneError(f"scene key 'shape.path' = {str(path)!r}: 'field' must be finite and change sign (positive inside)")
