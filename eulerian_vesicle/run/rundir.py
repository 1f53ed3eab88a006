"""The run directory's policy: a new run never mixes with an old one.

:func:`prepare_run_dir` is called before a run writes anything:

``mode = "new"``
    the directory must not exist, or be empty; otherwise :class:`RunDirectoryError`
    (the CLI's exit 3), which says what to do (``--overwrite`` or ``--resume``).
``mode = "overwrite"``
    an existing directory is cleared first, but only of what a run writes
    (:data:`RUN_ENTRIES`): a directory that holds anything else (your thesis, the
    home directory given by mistake) is refused and nothing is removed.
``mode = "resume"``
    the directory must exist and hold the run; stale temporary files a killed writer
    left are removed.

In every mode a path that is a file, or lies under one, is refused with a message
that names it (no ``FileExistsError`` traceback).
"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

from ..storage import TEMP_PREFIX, TEMP_SUFFIX, remove_stale_temporaries

__all__ = ["RunDirectoryError", "RUN_ENTRIES", "prepare_run_dir", "check_out_path", "run_entries_in"]

#: What a run (and ``eulerian-vesicle plot``) writes into its directory; ``--overwrite``
#: removes these and nothing else.
RUN_ENTRIES = frozenset({
    "scene.toml", "diagnostics.csv", "events.csv", "checkpoint.npz", "summary.json", "fields.pvd",
    "meshes", "fields", "figures",
    # written by the studies' snapshot runs (studies/_common.py) into a run directory
    "snapshots.csv", "snapshots.pvd", "snapshots.json", "snapshots",
})


class RunDirectoryError(ValueError):
    """A run directory that cannot be used as asked (the message says why and what to do)."""


def _is_temporary(name: str) -> bool:
    return name.startswith(TEMP_PREFIX) and name.endswith(TEMP_SUFFIX)


def check_out_path(path: Path) -> None:
    """Refuse a run directory that is a file or lies under a file (nothing is created).

    Raises
    ------
    RunDirectoryError
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunDirectoryError(f"--out {path}: is a file, not a directory; give a directory for the run")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise RunDirectoryError(
                    f"--out {path}: {parent} is a file, so no directory can be made under it"
                )
            break


def run_entries_in(path: Path) -> tuple[list[str], list[str]]:
    """Return ``(run entries, other entries)`` of an existing directory (temporary files aside)."""
    ours, others = [], []
    for p in sorted(Path(path).iterdir()):
        if p.name in RUN_ENTRIES or _is_temporary(p.name):
            ours.append(p.name)
        else:
            others.append(p.name)
    return ours, others


def prepare_run_dir(path: Path, mode: str = "new", clear: bool = True) -> Path:
    """Check (and for ``"overwrite"`` clear) a run directory before anything is written.

    Parameters
    ----------
    path : path
    mode : {"new", "overwrite", "resume"}
    clear : bool
        ``False``: check only (``"overwrite"`` removes nothing, ``"resume"`` no
        temporary file), so that the command line can refuse before its start-up and
        clear only once the run starts writing.

    Returns
    -------
    Path

    Raises
    ------
    RunDirectoryError
        The directory cannot be used in this mode.
    OSError
        Clearing failed (permissions, a read-only file system).
    """
    path = Path(path)
    if mode not in ("new", "overwrite", "resume"):
        raise ValueError(f"mode must be 'new', 'overwrite' or 'resume', got {mode!r}")
    check_out_path(path)
    if mode == "resume":
        if not path.is_dir():
            raise RunDirectoryError(f"--resume {path}: no such directory")
        if clear:
            remove_stale_temporaries(path)
        return path
    if not path.exists():
        return path
    try:
        ours, others = run_entries_in(path)
    except PermissionError as exc:
        raise OSError(errno.EACCES, "cannot list the directory", str(path)) from exc
    if not ours and not others:
        return path
    if mode == "new":
        listed = ", ".join((ours + others)[:5]) + (", ..." if len(ours) + len(others) > 5 else "")
        if ours:
            raise RunDirectoryError(
                f"--out {path}: the directory already holds a run ({listed}); give --overwrite to replace "
                f"it, --resume {path} to continue it, or another --out")
        raise RunDirectoryError(f"--out {path}: the directory is not empty ({listed}); a run needs a new or "
                                "empty directory (give another --out)")
    if others:
        listed = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
        raise RunDirectoryError(
            f"--overwrite {path}: the directory holds files that are not a run's ({listed}); "
            "--overwrite clears only a run directory, so nothing was removed: remove them yourself or give "
            "another --out")
    if not clear:
        return path
    for name in ours:
        p = path / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            os.unlink(p)
    return path
