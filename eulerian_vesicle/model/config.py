"""Declared configuration: a backend's scene table as a frozen dataclass, checked at load.

A backend declares its numerical parameters once, as a frozen dataclass whose fields
are made with :func:`param` (a default, a one-line doc, a unit and the allowed values:
a range, a list of names).  From that one declaration come

* the validation of the backend's scene table (:func:`validate_table`: unknown keys
  with a suggestion, types, finiteness, ranges and names, every message naming the
  key, the value and what is allowed, in the words of the shared tables of
  :mod:`eulerian_vesicle.run.scene`);
* the filled-in table a run writes into its resolved ``scene.toml`` (:func:`to_table`);
* the key tables of ``docs/scenes.md`` (:func:`describe`, :func:`markdown_table`;
  ``python -m eulerian_vesicle.model.config`` rewrites them, and a test checks them).

A backend declares itself with a :class:`BackendSpec`: its name, its configuration
class, the ``"module:Class"`` of its implementation, the compiled kernels it uses, its
memory model and its own load-time rules (:attr:`BackendSpec.check`), which read the
rest of the scene through a :class:`BackendContext`.  The registry
(:data:`eulerian_vesicle.model.backend.BACKENDS`) names each spec by a string, so the
core asks a spec, never a backend's name.

This module imports nothing but the standard library and the package's errors, so a
backend's configuration module (and with it the validation of a scene) loads no
numerics.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from ..errors import SceneError
from .fluid_models import FluidModel

__all__ = [
    "Param",
    "param",
    "check_declaration",
    "validate_table",
    "to_table",
    "describe",
    "markdown_table",
    "unknown_key_error",
    "BackendContext",
    "BackendSpec",
    "docs_block",
    "update_docs",
]

#: The key of a field's :class:`Param` in its ``dataclasses.field`` metadata.
PARAM_KEY = "eulerian_vesicle.param"

#: Words of a kind in messages (``must be a number``) and in the docs (``number``).
_KIND_WORDS = {bool: ("a boolean", "boolean"), int: ("an integer", "integer"), float: ("a number", "number"),
               str: ("a string", "string")}


@dataclass(frozen=True)
class Param:
    """What a configuration field allows, beside its default (see :func:`param`)."""

    doc: str
    low: float | None = None
    low_inclusive: bool = True
    high: float | None = None
    high_inclusive: bool = True
    choices: tuple | None = None
    integer: bool = False
    unit: str = ""

    def rule(self, integer: bool) -> str | None:
        """Return the range in the words of a message (``> 0 and <= 1``), ``None`` without one."""
        parts = []
        if self.low is not None:
            parts.append(f"{'>=' if self.low_inclusive else '>'} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<=' if self.high_inclusive else '<'} {self.high:g}")
        if not parts:
            return None
        return ("an integer " if integer else "") + " and ".join(parts)

    def holds(self, value: float) -> bool:
        """Whether ``value`` lies in the range (no range: always)."""
        lo, hi = self.low, self.high
        ok_lo = lo is None or (value >= lo if self.low_inclusive else value > lo)
        ok_hi = hi is None or (value <= hi if self.high_inclusive else value < hi)
        return ok_lo and ok_hi


def param(default: Any, *, doc: str, low: float | None = None, low_inclusive: bool = True,
          high: float | None = None, high_inclusive: bool = True, choices: Iterable | None = None,
          integer: bool = False, unit: str = "") -> Any:
    """Return a dataclass field of a configuration class: its default and what it allows.

    Parameters
    ----------
    default : bool, int, float, str or None
        The default; its type is the field's (an ``int`` default makes an integer field,
        ``None`` an optional number: the backend chooses when it is left out).
    doc : str
        One line: what the parameter is (Markdown allowed; shown in ``docs/scenes.md``).
    low, high : float, optional
        The bounds of a number; ``low_inclusive`` and ``high_inclusive`` say whether
        each bound itself is allowed.
    choices : iterable, optional
        The allowed values (names); messages and docs list them in this order.
    integer : bool
        An optional integer (``default=None``): the value must be an integer.
    unit : str
        The unit (``"length"``, ``"grid spacings"``; empty: dimensionless or a name).
    """
    if not isinstance(doc, str) or not doc.strip():
        raise ValueError("a configuration field needs a one-line doc")
    spec = Param(doc.strip(), low, low_inclusive, high, high_inclusive,
                 None if choices is None else tuple(choices), integer, unit)
    return field(default=default, metadata={PARAM_KEY: spec})


def _param(f: dataclasses.Field) -> Param:
    spec = f.metadata.get(PARAM_KEY)
    if spec is None:
        raise TypeError(f"configuration field {f.name!r} is not declared with "
                        "eulerian_vesicle.model.config.param")
    return spec


def _kind(f: dataclasses.Field) -> type:
    """Return the field's type: that of its default (a ``None`` default: an optional number)."""
    default = f.default
    if isinstance(default, bool):
        return bool
    if _param(f).integer or isinstance(default, int):
        return int
    if default is None or isinstance(default, float):
        return float
    if isinstance(default, str):
        return str
    raise TypeError(f"configuration field {f.name!r} has a default of type {type(default).__name__}; "
                    "it must be a bool, int, float, str or None")


def _fields(cls) -> tuple[dataclasses.Field, ...]:
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise TypeError(f"{cls!r} is not a dataclass")
    return dataclasses.fields(cls)


def check_declaration(cls) -> None:
    """Check a configuration class: frozen, every field a :func:`param` with a valid default.

    Raises
    ------
    TypeError
        Naming the class and the field.
    """
    fields = _fields(cls)
    if not cls.__dataclass_params__.frozen:
        raise TypeError(f"{cls.__name__} must be a frozen dataclass")
    for f in fields:
        if f.default is dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{f.name} has no default (a scene may leave every key out)")
        spec, kind = _param(f), _kind(f)
        if f.default is None:
            continue
        if spec.choices is not None and f.default not in spec.choices:
            raise TypeError(f"{cls.__name__}.{f.name}: the default {f.default!r} is not one of its choices")
        if kind in (int, float) and not (math.isfinite(f.default) and spec.holds(f.default)):
            raise TypeError(f"{cls.__name__}.{f.name}: the default {f.default!r} is outside its range")


def unknown_key_error(path: str, unknown: Iterable[str], allowed: Iterable[str]) -> SceneError:
    """Name each unknown key of table ``path``, with the closest allowed one as a suggestion.

    ``path`` is the table's dotted name (``"time"``, ``"membrane.area"``; ``""`` for the
    top level); the suggestion is :func:`difflib.get_close_matches`'.
    """
    allowed = sorted(allowed)
    names = []
    for k in unknown:
        close = difflib.get_close_matches(k, allowed, n=1)
        names.append(f"'{_key(path, k)}'" + (f" (did you mean '{_key(path, close[0])}'?)" if close else ""))
    where = f"[{path}]" if path else "the top level"
    plural = "s" if len(names) > 1 else ""
    listed = ", ".join(allowed) or "(none)"
    return SceneError(f"unknown scene key{plural} {', '.join(names)} in {where}; allowed here: {listed}")


def _key(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _checked(f: dataclasses.Field, value: Any, key: str) -> Any:
    """``value`` of field ``f`` as the configuration holds it, or a :class:`SceneError`."""
    spec, kind = _param(f), _kind(f)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = number
    else:
        ok = isinstance(value, str)
    if not ok:
        raise SceneError(f"scene key '{key}' = {value!r}: must be {_KIND_WORDS[kind][0]}")
    if kind is float and not math.isfinite(value):
        raise SceneError(f"scene key '{key}' = {value!r}: must be finite")
    if spec.choices is not None and value not in spec.choices:
        raise SceneError(f"scene key '{key}' = {value!r}: must be one of {', '.join(map(str, spec.choices))}")
    if kind in (int, float) and not spec.holds(value):
        raise SceneError(f"scene key '{key}' = {value!r}: must be {spec.rule(kind is int)}")
    # the messages quote the value as written; the configuration holds a number as a float
    return float(value) if kind is float else value


def validate_table(cls, table_data: Mapping[str, Any], key_prefix: str):
    """Check a scene table against the configuration class ``cls``; return the filled-in config.

    Parameters
    ----------
    cls : type
        A frozen dataclass whose fields are made with :func:`param`.
    table_data : mapping
        The table as ``tomllib`` read it.
    key_prefix : str
        The table's dotted name in the scene (``"phasefield"``): messages name
        ``'<key_prefix>.<key>'``.

    Returns
    -------
    cls
        Every field: the table's values (an integer given for a number made a float),
        the defaults for the rest.

    Raises
    ------
    SceneError
        An unknown key (the closest allowed one suggested), or a value of the wrong type,
        not finite, outside its range or not one of its names; the message names the
        key, the value and what is allowed.
    """
    if not isinstance(table_data, Mapping):
        raise SceneError(f"scene key '{key_prefix}' must be a table, got {table_data!r}")
    fields = {f.name: f for f in _fields(cls)}
    unknown = sorted(set(table_data) - set(fields))
    if unknown:  # all unknown keys first, before any value is read (as every scene table)
        raise unknown_key_error(key_prefix, unknown, fields)
    values = {name: _checked(fields[name], value, _key(key_prefix, name))
              for name, value in table_data.items()}
    return cls(**values)


def to_table(config) -> dict[str, Any]:
    """Return a configuration as a TOML table: every field, but those left ``None`` (unset)."""
    values = {f.name: getattr(config, f.name) for f in _fields(type(config))}
    return {name: value for name, value in values.items() if value is not None}


def _shown(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def describe(cls) -> list[tuple[str, str, str, str, str, str]]:
    """Return one row per field: ``(name, type, default, allowed, unit, doc)``, as text.

    ``default`` is ``unset`` for an optional number (the backend chooses; the doc says
    how); ``allowed`` is the range in the words of the messages (``> 0 and <= 1``),
    the names, or what any value of the type must be.
    """
    rows = []
    for f in _fields(cls):
        spec, kind = _param(f), _kind(f)
        if spec.choices is not None:
            allowed = ", ".join(f"`{c}`" for c in spec.choices)
        elif kind in (int, float):
            allowed = spec.rule(False) or "any"
        elif kind is bool:
            allowed = "`true`, `false`"
        else:
            allowed = "any"
        rows.append((f.name, _KIND_WORDS[kind][1], _shown(f.default), allowed, spec.unit, spec.doc))
    return rows


def markdown_table(cls, table: str | None = None) -> str:
    """Return :func:`describe`'s rows as a Markdown table (keys as ``table.key`` if ``table``)."""
    lines = ["| key | type | default | allowed | unit | meaning |", "|---|---|---|---|---|---|"]
    for name, kind, default, allowed, unit, doc in describe(cls):
        key = f"{table}.{name}" if table else name
        cells = (f"`{key}`", kind, default, allowed, unit or "–", doc)
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class BackendContext:
    """What a backend's rules may read of the rest of the scene (:class:`BackendSpec`'s hooks).

    Attributes
    ----------
    table : str
        The backend's scene table (``"phasefield"``), for the keys its messages name.
    shape : tuple of int
        Grid nodes per axis.
    lengths : tuple of float
        Box lengths (length units).
    fluid_model : FluidModel
    flow_kind : str
        ``flow.kind`` (``"zero"``: no initial or prescribed flow).
    time_scheme, coupling : str
        ``time.scheme`` and ``time.coupling``.
    cfl : float or None
        ``time.cfl`` (``None``: a fixed step).
    membrane : MembranePhysics or None
        The scene's membrane physics (spontaneous curvature, area and volume
        constraints); ``None`` where the table belongs to a backend the scene does not
        run (one file may hold both tables): only the table's own rules apply then.
    """

    table: str
    shape: tuple[int, ...]
    lengths: tuple[float, ...]
    fluid_model: FluidModel = FluidModel.NONE
    flow_kind: str = "zero"
    time_scheme: str = "etd3"
    coupling: str = "jacobi"
    cfl: float | None = None
    membrane: Any = None

    def key(self, name: str) -> str:
        """Return the scene key of the table's ``name`` (``"phasefield.cfl"``)."""
        return _key(self.table, name)

    @property
    def spacing(self) -> tuple[float, ...]:
        """Grid spacing per axis (length)."""
        return tuple(length / n for length, n in zip(self.lengths, self.shape))

    @property
    def h(self) -> float:
        """The smallest grid spacing (length)."""
        return min(self.spacing)

    @property
    def box_volume(self) -> float:
        """``|Ω|`` (length³)."""
        return math.prod(self.lengths)

    @property
    def advected(self) -> bool:
        """Whether a velocity carries the membrane (any fluid model but ``none``)."""
        return self.fluid_model is not FluidModel.NONE

    @property
    def dynamic(self) -> bool:
        """Whether the fluid moves under the membrane's force (Navier–Stokes, Stokes)."""
        return self.fluid_model in (FluidModel.NAVIER_STOKES, FluidModel.STOKES)


def _no_rules(config, context: BackendContext) -> list[str]:
    return []


def _no_fields(config, context: BackendContext) -> dict[str, float]:
    return {}


def _never(config, context: BackendContext) -> bool:
    return False


@dataclass(frozen=True)
class BackendSpec:
    """What a backend declares to the core: everything the run machinery asks of it.

    Attributes
    ----------
    name : str
        The backend's name (``backend.name`` in a scene, and its table ``[name]``).
    config : type
        Its configuration: a frozen dataclass of :func:`param` fields, exactly the
        keywords of the implementation's constructor after ``grid, transform, physics``.
    target : str
        ``"module:Class"`` of the implementation (an
        :class:`~eulerian_vesicle.model.backend.InterfaceBackend`), imported only when a
        run is assembled.
    kernel_modules : tuple of (str, str, float)
        The numba kernel files the backend compiles: ``(package, file relative to the
        package, seconds to compile them)`` (:mod:`eulerian_vesicle.run.compilation`).
    uses_ruler_kernels : bool
        Whether the backend itself runs the surface ruler's compiled kernels
        (``eulerian_vesicle/analysis/_kernels.py``), even when no surface is measured.
    check : callable
        ``check(config, context) -> list[str]``: the backend's own load-time rules that
        read the rest of the scene (:class:`BackendContext`); raises
        :class:`~eulerian_vesicle.errors.SceneError` naming the key for a refusal,
        returns the warnings.
    memory : callable
        ``memory(config, context) -> {component: fields}``: grid fields (float64 arrays
        of ``N³``) the backend holds at a run's peak, by component (its own state, and
        what the coupling keeps for it with a dynamic fluid); measured, not counted
        (:mod:`eulerian_vesicle.run.memory`).
    reinitializes : callable
        ``reinitializes(config, context) -> bool``: whether the run rebuilds the
        backend's indicator with the ruler's interpolant (a working set of
        :data:`eulerian_vesicle.run.memory.REINITIALIZATION_BYTES` inside the step).
    """

    name: str
    config: type
    target: str
    kernel_modules: tuple[tuple[str, str, float], ...] = ()
    uses_ruler_kernels: bool = False
    check: Callable[[Any, BackendContext], list[str]] = _no_rules
    memory: Callable[[Any, BackendContext], Mapping[str, float]] = _no_fields
    reinitializes: Callable[[Any, BackendContext], bool] = _never

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name.isidentifier() and self.name != "none"):
            raise ValueError(f"backend name {self.name!r} must be an identifier other than 'none'")
        if not isinstance(self.target, str) or self.target.count(":") != 1:
            raise ValueError(f"backend {self.name!r}: target {self.target!r} must be 'module:Class'")
        check_declaration(self.config)
        for entry in self.kernel_modules:
            if len(entry) != 3:
                raise ValueError(f"backend {self.name!r}: kernel module {entry!r} must be "
                                 "(package, relative file, compile seconds)")


# --- the backend-key tables of docs/scenes.md ---------------------------------------------

#: The lines around the generated tables in ``docs/scenes.md``.
DOCS_BEGIN = "<!-- backend keys: generated by `python -m eulerian_vesicle.model.config`; do not edit -->"
DOCS_END = "<!-- end of the backend keys -->"


def docs_block(specs: Iterable[BackendSpec] | None = None) -> str:
    """Return the generated block of ``docs/scenes.md`` (one table per backend), markers included.

    ``specs``: default, every registered backend whose configuration can be imported.
    """
    if specs is None:
        from .backend import BACKENDS, backend_spec  # the registry (a function-level import: it loads numpy)

        found = []
        for name in BACKENDS:
            try:
                found.append(backend_spec(name))
            except ImportError:  # a backend package that is not installed
                continue
        specs = found
    parts = [DOCS_BEGIN, ""]
    for spec in specs:
        parts += [f"### `[{spec.name}]`", "", markdown_table(spec.config, spec.name)]
    parts.append(DOCS_END)
    return "\n".join(parts)


def _docs_path() -> Path:
    return Path(__file__).resolve().parents[2] / "docs" / "scenes.md"


def update_docs(path: str | Path | None = None) -> bool:
    """Rewrite the generated block of ``docs/scenes.md``; return whether it changed.

    Raises
    ------
    ValueError
        The file holds no block between :data:`DOCS_BEGIN` and :data:`DOCS_END`.
    """
    path = Path(path) if path is not None else _docs_path()
    text = path.read_text(encoding="utf-8")
    begin, end = text.find(DOCS_BEGIN), text.find(DOCS_END)
    if begin < 0 or end < begin:
        raise ValueError(f"{path} holds no block between {DOCS_BEGIN!r} and {DOCS_END!r}")
    new = text[:begin] + docs_block() + text[end + len(DOCS_END):]
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


if __name__ == "__main__":  # pragma: no cover - a maintenance command
    changed = update_docs(sys.argv[1] if len(sys.argv) > 1 else None)
    print("rewritten" if changed else "up to date")
