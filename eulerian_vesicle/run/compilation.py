"""Whether a run will compile the numba kernels, so that it can say so once.

The compiled kernels (``cache=True``) are cached by numba in the ``__pycache__`` beside
each kernel module, or, where that is not writable, in its user-wide cache
(``~/.cache/numba``, or ``$NUMBA_CACHE_DIR`` when it is set): a first run on a machine
compiles them (tens of seconds), every later run loads them.

How a run knows.  Numba keeps no record one can ask cheaply, so a run leaves its own:
after its first successful step it writes a *stamp* for each kernel module it used,
in the very folder numba caches that module's kernels into (found with numba's own
cache locators), named by a hash of

* the module's source (numba recompiles when it changes),
* the numba, llvmlite and Python versions and the machine (numba's cache is keyed on
  them too),
* the cache folder itself (``$NUMBA_CACHE_DIR`` moves it).

A module whose stamp is missing will be compiled: a fresh machine, an upgrade of
numba, an edited kernel, a deleted ``__pycache__`` (the stamp goes with it) or a new
``$NUMBA_CACHE_DIR``.  The stamp is written only after a step succeeded, so a run
killed while compiling says so again next time.  A wrong answer costs only the
message (the kernels compile, or load, either way).

The seconds quoted (:data:`COMPILE_SECONDS`, and each backend's in its declaration,
``BackendSpec.kernel_modules``) were measured with an empty ``NUMBA_CACHE_DIR`` on 2
shared cores (a whole first run minus a cached one).

A kernel module is named by a key: the core's are :data:`KERNEL_MODULES`' keys; a
backend's is the backend's name where it declares one module, else
``<backend>.<stem>`` with the file's stem stripped of a leading ``_`` and a trailing
``_kernels`` (:func:`kernel_modules`).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import sys
from pathlib import Path
from typing import Iterable

__all__ = ["KERNEL_MODULES", "COMPILE_SECONDS", "kernel_modules", "modules_of", "pending", "mark_compiled",
           "notice", "stamp_path"]

#: The core's kernel modules, by the part of a run that uses them: (package, file in it).
#: A backend declares its own (``BackendSpec.kernel_modules``; :func:`kernel_modules`).
KERNEL_MODULES = {
    "fluid": ("eulerian_vesicle", "model/fluid_kernels.py"),
    "geometry": ("eulerian_vesicle", "analysis/_kernels.py"),
    "thickness": ("eulerian_vesicle", "analysis/_thickness_kernels.py"),
}

#: Seconds to compile each core module's kernels (measured: ``NUMBA_CACHE_DIR`` empty, 32³).
COMPILE_SECONDS = {"fluid": 5, "geometry": 30, "thickness": 3}


def _backend_modules(spec) -> dict[str, tuple[str, str, float]]:
    """Key → (package, file, seconds) of a backend's declared kernel modules."""
    entries = list(spec.kernel_modules)
    if len(entries) == 1:
        return {spec.name: tuple(entries[0])}
    out = {}
    for package, relative, seconds in entries:
        stem = Path(relative).stem.lstrip("_").removesuffix("_kernels")
        out[f"{spec.name}.{stem}"] = (package, relative, seconds)
    return out


def kernel_modules() -> dict[str, tuple[str, str, float]]:
    """Return every kernel module a run may compile: key → (package, file in it, compile seconds).

    The core's (:data:`KERNEL_MODULES`) and each registered backend's whose declaration
    can be imported (a light import: no numerics).
    """
    from ..model.backend import BACKENDS, backend_spec

    out = {k: (*v, COMPILE_SECONDS.get(k, 5)) for k, v in KERNEL_MODULES.items()}
    for name in list(BACKENDS):
        try:
            out.update(_backend_modules(backend_spec(name)))
        except (ImportError, TypeError, ValueError):  # not installed, or not a declaration
            continue
    return out


def _source(package: str, relative: str) -> Path | None:
    """Return the kernel module's file without importing the package."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        p = Path(root) / relative
        if p.is_file():
            return p
    return None


def modules_of(scene) -> list[str]:
    """Return the kernel modules (keys of :data:`KERNEL_MODULES`) a run of ``scene`` uses."""
    from ..model.backend import backend_spec

    out = []
    if scene.fluid.model.value in ("navier-stokes", "stokes"):
        out.append("fluid")
    if scene.backend.name != "none":
        spec = backend_spec(scene.backend.name)
        out += list(_backend_modules(spec))
        if scene.output.mesh_every > 0 or spec.uses_ruler_kernels:
            out.append("geometry")  # the ruler (measuring the surface, or inside the backend's step)
        if scene.output.mesh_every > 0:
            out.append("thickness")  # the thinnest-feature figure of a measurement
    return out


def _cache_dir(source: Path) -> Path | None:
    """Return the folder numba caches ``source``'s kernels into (its own locators)."""
    try:
        from numba.core.caching import CacheImpl
    except Exception:  # noqa: BLE001 - a numba without this (private) API: fall back below
        return None

    def probe():  # numba's locators read the first line number of the function
        pass

    for cls in getattr(CacheImpl, "_locator_classes", ()):
        try:
            locator = cls.from_function(probe, str(source))
        except Exception:  # noqa: BLE001
            continue
        if locator is not None:
            try:
                return Path(locator.get_cache_path())
            except Exception:  # noqa: BLE001
                return None
    return None


def _fallback_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "eulerian-vesicle" / "kernel-stamps"


def stamp_path(module: str) -> Path | None:
    """Return the stamp of ``module`` (:data:`KERNEL_MODULES` key), ``None`` if its source is missing."""
    package, relative, _ = kernel_modules()[module]
    source = _source(package, relative)
    if source is None:
        return None
    try:
        import llvmlite
        import numba

        versions = f"numba {numba.__version__} llvmlite {llvmlite.__version__}"
    except Exception:  # noqa: BLE001
        versions = "numba ?"
    folder = _cache_dir(source) or _fallback_dir()
    h = hashlib.sha256()
    h.update(source.read_bytes())
    h.update(f"{versions}|{sys.version}|{platform.machine()}|{folder}".encode())
    name = f"eulerian-vesicle-{source.stem}-{h.hexdigest()[:16]}.compiled"
    return folder / name


def pending(modules: Iterable[str]) -> list[str]:
    """Return those of ``modules`` whose kernels a run will compile (no stamp)."""
    out = []
    for m in modules:
        try:
            p = stamp_path(m)
        except OSError:
            p = None
        if p is not None and not p.exists():
            out.append(m)
    return out


def mark_compiled(modules: Iterable[str]) -> None:
    """Write the stamps of ``modules`` (after a successful step); best effort."""
    for m in modules:
        try:
            p = stamp_path(m)
            if p is None or p.exists():
                continue
            p.parent.mkdir(parents=True, exist_ok=True)
            package, relative, _ = kernel_modules()[m]
            p.write_text(f"numba kernels of {package}/{relative} compiled and cached\n")
        except OSError:
            pass


def notice(modules: Iterable[str]) -> str | None:
    """Return the message for ``modules`` that will compile (``None``: none will)."""
    modules = list(modules)
    if not modules:
        return None
    known = kernel_modules()
    seconds = sum(known[m][2] if m in known else 5 for m in modules)
    seconds = max(5, int(5 * round(seconds / 5)))
    return f"compiling numerical kernels, once per machine, about {seconds} s"
