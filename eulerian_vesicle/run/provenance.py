"""Provenance of a run: package versions, peak memory, and ``summary.json``."""

from __future__ import annotations

import math
import platform
import resource
from typing import Any, Mapping, Sequence

__all__ = ["versions", "reset_peak_memory", "peak_memory_bytes", "summary", "SUMMARY_SCHEMA_VERSION",
           "csv_number", "max_abs_csv_residual"]

#: ``summary.json``'s ``schema_version``: 2 holds numbers as JSON numbers (the CSV cells
#: of ``final`` and ``events`` included), the ledger residual as the CSV shows it, and
#: the signal that stopped an interrupted run; 3 books the mesh and field files apart
#: (``output_time_s``), which ``stepping_time_s`` no longer holds.
SUMMARY_SCHEMA_VERSION = 3

#: The packages whose versions a summary names.
PACKAGES = ("eulerian-vesicle", "numpy", "scipy", "pyfftw", "numexpr", "scikit-image", "trimesh",
            "matplotlib")


def versions() -> dict[str, str]:
    """Return the Python version and those of :data:`PACKAGES` ("not installed" where absent)."""
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def reset_peak_memory() -> bool:
    """Reset this process's peak resident set (Linux ≥ 4.0: ``5 > /proc/self/clear_refs``).

    A run's ``peak_memory_bytes`` is then its own and not that of an earlier, larger
    run in the same (worker) process.  False where the system does not allow it.
    """
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def peak_memory_bytes() -> int:
    """Return the peak resident set since the last :func:`reset_peak_memory`.

    ``VmHWM``, or ``ru_maxrss`` (since the process started) where ``/proc`` has no such line.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def csv_number(cell: str) -> int | float | str | None:
    """Return a CSV cell as the number it holds (``int`` where it is an integer, else ``float``).

    An empty cell is ``None``; a cell that is not a number is returned as it is.  A
    non-finite float (``nan``, ``inf``) is ``None`` too, so that ``summary.json`` stays
    strict JSON.
    """
    if cell is None or cell == "":
        return None
    if isinstance(cell, (int, float)):
        value = cell
    else:
        text = str(cell).strip()
        try:
            value = int(text)
        except ValueError:
            try:
                value = float(text)
            except ValueError:
                return cell
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def max_abs_csv_residual(rows: Sequence[Mapping[str, str]]) -> float | None:
    """Return the largest ``|ledger_residual|`` of the diagnostics rows (``None``: no such cell)."""
    values = [abs(v) for v in (csv_number(r.get("ledger_residual", "")) for r in rows)
              if isinstance(v, (int, float))]
    return max(values) if values else None


def _finite_or_none(v):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None


def summary(*, scene, status: str, steps: int, t: float, wall_time: float, observer_time: float,
            output_time: float = 0.0,
            peak_memory_is_own: bool, fft_threads: int, max_abs_ledger_residual: float,
            final: Mapping[str, str], events: Sequence[Mapping[str, str]], blowup=None,
            rows: Sequence[Mapping[str, str]] = (), signal: str | None = None,
            memory_estimate_bytes: int | None = None, startup_time: float | None = None,
            processes: int = 1) -> dict[str, Any]:
    """Return the content of ``summary.json`` (``docs/run_directory.md`` lists its keys).

    Every number is a JSON number (CSV cells are converted by :func:`csv_number`); a
    quantity that is not finite is ``null``.
    """
    out = {
        "schema_version": SUMMARY_SCHEMA_VERSION,
        "scene": scene.name,
        "backend": scene.backend.name,
        "fluid": scene.fluid.model.value,
        "grid": list(scene.grid.shape),
        "status": status,
        "steps": steps,
        "t": t,
        "wall_time_s": wall_time,
        # measuring (surface, topology, the trigger), writing mesh and field files, and the
        # rest: the steps with their checkpoints and CSV rows
        "measurement_time_s": observer_time,
        "output_time_s": output_time,
        "stepping_time_s": wall_time - observer_time - output_time,
        # building the run before its first step (plans, operators, the initial level)
        "startup_time_s": _finite_or_none(startup_time),
        "seconds_per_step": wall_time / max(steps, 1),
        "peak_memory_bytes": peak_memory_bytes(),
        # "run": the peak since this run started; "process": since the process did
        "peak_memory_scope": "run" if peak_memory_is_own else "process",
        "fft": {"backend": scene.numerics.fft, "threads": fft_threads},
        # MPI processes sharing the grid (1: a serial run; docs/parallel.md); the memory
        # figures are rank 0's
        "processes": int(processes),
        # over every step (the first, cold-started one included) and over the CSV's rows
        # (the residual of the step that reached each output), which is what the CSV shows
        "max_abs_ledger_residual": _finite_or_none(max_abs_ledger_residual),
        "max_abs_ledger_residual_csv": max_abs_csv_residual(rows),
        "final": {k: csv_number(v) for k, v in final.items() if v != ""},
        "events": [{k: csv_number(v) for k, v in ev.items()} for ev in events],
        "versions": versions(),
        "warnings": list(scene.warnings),
    }
    if memory_estimate_bytes is not None:
        out["memory_estimate_bytes"] = int(memory_estimate_bytes)
    if signal is not None:
        out["signal"] = signal
    if blowup is not None:
        value = blowup.value
        out["blow_up"] = {"step": blowup.step, "t": blowup.t, "quantity": blowup.quantity,
                          "value": (value if isinstance(value, (int, float)) and math.isfinite(value)
                                    else repr(value)),
                          "hint": blowup.hint, "message": str(blowup)}
    return out
