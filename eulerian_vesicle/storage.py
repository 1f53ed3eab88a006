"""Run directories: atomic writes, the diagnostics CSV, pickle-free checkpoint files.

Every file is written to a temporary name in its directory and renamed into place
(``os.replace`` is atomic on POSIX), so a crash leaves either the old or the new
file, never half of one.  Checkpoints are ``.npz`` files of plain arrays (a JSON
header as a string array), loaded with ``allow_pickle=False``; what a run puts in
them is :mod:`eulerian_vesicle.run.checkpoint`'s.  ``docs/run_directory.md``
describes every file of a run directory and every column, with units.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from .errors import CheckpointError, RunFileError

__all__ = [
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "remove_stale_temporaries",
    "CsvLog",
    "save_checkpoint",
    "load_checkpoint",
    "CheckpointError",
    "RunFileError",
    "names_to_array",
    "array_to_names",
    "read_csv",
]

#: Prefix and suffix of the temporary files of :func:`atomic_write` (``.<name>.<random>.tmp``
#: in the target's folder): a run removes those a killed writer left (:func:`remove_stale_temporaries`).
TEMP_PREFIX, TEMP_SUFFIX = ".", ".tmp"


def _write_all(fh, chunks) -> None:
    """Write ``chunks`` (bytes, or a callable that writes to ``fh``) to the open temporary file.

    The one place a run's bytes reach the disk (tests replace it to simulate a full or
    read-only file system).
    """
    if callable(chunks):
        chunks(fh)
        return
    for chunk in chunks:
        fh.write(chunk)


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (POSIX: the directory entry is data of the directory)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:  # pragma: no cover - a platform without directory descriptors
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems (and platforms) refuse fsync on a directory: best effort
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, chunks) -> None:
    """Write ``chunks`` to ``path`` atomically: all of them or none.

    ``chunks`` is an iterable of bytes, or a callable that writes into the open file
    (``np.savez`` streams a checkpoint without a second copy in memory).

    The protocol (``docs/reliability.md`` argues it): the bytes go to a new temporary
    file in the same folder (created ``0666`` less the umask, like any file, so a run's
    files are ``0644`` under the usual umask), are flushed and ``fsync``-ed, the file is
    renamed onto ``path`` (``os.replace``: atomic on POSIX) and the folder is
    ``fsync``-ed, so that the rename is durable before the next write starts.  On any
    error, the temporary file is removed and the old ``path`` is untouched.

    Raises
    ------
    OSError
        From the file system (``ENOSPC``, ``EROFS``, ``EACCES``, ...), with its
        ``filename`` set to ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        for _ in range(100):
            candidate = path.parent / (f"{TEMP_PREFIX}{path.name}.{os.getpid()}."
                                       f"{os.urandom(4).hex()}{TEMP_SUFFIX}")
            try:
                fd = os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0),
                             0o666)
            except FileExistsError:  # pragma: no cover - 32 random bits collided
                continue
            tmp = candidate
            break
        else:  # pragma: no cover
            raise FileExistsError(f"no free temporary name beside {path}")
        with os.fdopen(fd, "wb") as fh:
            _write_all(fh, chunks)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        tmp = None
        _fsync_dir(path.parent)
    except OSError as exc:
        if exc.filename is None:
            exc.filename = str(path)
        raise
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, (data,))


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, (text.encode(),))


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Remove the temporary files a killed :func:`atomic_write` left in ``folder`` (not below).

    Only names of the writer's pattern (``.<name>.<pid>.<hex>.tmp``) whose process no
    longer runs are removed; returns them.
    """
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for p in entries:
        name = p.name
        if not (name.startswith(TEMP_PREFIX) and name.endswith(TEMP_SUFFIX)) or not p.is_file():
            continue
        parts = name[len(TEMP_PREFIX):-len(TEMP_SUFFIX)].rsplit(".", 2)
        if len(parts) != 3 or not parts[1].isdigit():
            continue
        pid = int(parts[1])
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
            continue  # a live writer (another run in this folder?): leave it
        except ProcessLookupError:
            pass
        except OSError:
            continue
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        v = float(v)  # a NumPy scalar's repr is "np.float64(…)" (NumPy 2): write the number
        return "" if v != v else repr(v)  # NaN (no surface) → empty cell
    if isinstance(v, np.integer):
        return str(int(v))
    return str(v)


class CsvLog:
    """A CSV file with fixed columns, rewritten atomically on every :meth:`append`.

    Run outputs are few (one row per output step), so rewriting keeps the file always
    complete; ``truncate_after`` drops rows past a checkpoint on resume.

    Raises
    ------
    RunFileError
        An existing file that is not such a CSV (no ``step`` column, a step that is not
        an integer, undecodable bytes); the message names it.
    """

    def __init__(self, path: Path, columns: Iterable[str]):
        self.path = Path(path)
        self.columns = tuple(columns)
        self.rows: list[dict[str, str]] = []
        if self.path.exists():
            rows = read_csv(self.path)
            if rows and "step" not in rows[0]:
                raise RunFileError(f"{self.path} has no 'step' column: not a file this run wrote")
            for r in rows:
                if not str(r.get("step") or "").lstrip("-").isdigit():
                    raise RunFileError(f"{self.path}: a row's step is {r.get('step')!r}, not an integer "
                                       "(the file is damaged)")
            self.rows = rows

    def truncate_after(self, step: int) -> None:
        """Drop the rows of steps after ``step`` and rewrite the file."""
        self.rows = [r for r in self.rows if int(r["step"]) <= step]
        self.write()

    def append(self, row: Mapping[str, Any]) -> None:
        """Add ``row`` (its values for :attr:`columns`, formatted; missing ones empty) and rewrite."""
        self.rows.append({c: _fmt(row.get(c)) for c in self.columns})
        self.write()

    def write(self) -> None:
        """Rewrite the whole file (atomically)."""
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns, lineterminator="\n", restval="",
                           extrasaction="ignore")
        w.writeheader()
        w.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())


def read_csv(path: Path) -> list[dict[str, str]]:
    """Read a CSV file written by :class:`CsvLog` (``RunFileError`` if it cannot be decoded)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return list(csv.DictReader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise RunFileError(f"{path} is not a readable CSV file ({exc})") from None


def names_to_array(names: Iterable[str]) -> np.ndarray:
    """Encode names as one ``uint8`` array (UTF-8, newline-separated): a checkpoint holds numbers only."""
    return np.frombuffer("\n".join(names).encode(), dtype=np.uint8).copy()


def array_to_names(array: np.ndarray) -> list[str]:
    """Decode :func:`names_to_array`."""
    text = np.asarray(array, dtype=np.uint8).tobytes().decode()
    return text.split("\n") if text else []


def save_checkpoint(path: Path, header: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
    """Write a checkpoint: ``header`` (JSON-able) and named arrays, atomically.

    The arrays are streamed into the temporary file (no copy of the whole checkpoint
    in memory); a reader sees the old file or the complete new one.
    """
    save_checkpoint_items(path, header, arrays.items())


def save_checkpoint_items(path: Path, header: Mapping[str, Any],
                          items: Iterable[tuple[str, np.ndarray]]) -> None:
    """Write a checkpoint from ``(name, array)`` pairs taken one at a time, atomically.

    The file is the ``.npz`` of ``np.savez`` (uncompressed ZIP, one ``a/<name>.npy``
    member per array and the JSON header as ``header.npy``), written member by member:
    only the array being written need exist (a parallel run gathers its fields to the
    root one at a time, ``eulerian_vesicle/run/collective.py``).
    """
    def write(fh) -> None:
        with zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            for name, value in items:
                with zf.open(f"a/{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
            with zf.open("header.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.array(json.dumps(header)), allow_pickle=False)

    atomic_write(Path(path), write)


#: What a damaged ``.npz`` raises while it is read.
_NPZ_ERRORS = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, UnicodeDecodeError)


@contextlib.contextmanager
def _checkpoint_file(path: Path):
    """Open a checkpoint: yield its JSON header and the open ``.npz`` (no pickle).

    Every failure to read it, also one met while the caller reads its arrays inside
    the ``with`` (a member whose CRC fails), becomes a :class:`CheckpointError` that
    names the file; a missing file stays a ``FileNotFoundError``.
    """
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path} is a directory, not a checkpoint file")
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise CheckpointError(f"{path} is a bare .npy array, not a checkpoint (.npz)")
            if "header" not in data.files:
                raise CheckpointError(f"{path} is an .npz archive without a checkpoint header: "
                                      "not a checkpoint")
            header = json.loads(str(data["header"]))
            if not isinstance(header, dict):
                raise CheckpointError(f"{path}: its header is not a checkpoint header")
            yield header, data
    except (FileNotFoundError, CheckpointError):
        raise
    except _NPZ_ERRORS as exc:
        raise CheckpointError(f"{path} cannot be read as a checkpoint (truncated or damaged: {exc}); "
                              "no run can resume from it") from None


def checkpoint_members(path: Path) -> tuple[dict[str, Any], list[str]]:
    """Return a checkpoint's header and the names of its arrays, reading no array.

    Raises as :func:`load_checkpoint`; a damaged array is found only when it is read
    (:func:`read_checkpoint_arrays`).
    """
    with _checkpoint_file(path) as (header, data):
        return header, [k[2:] for k in data.files if k.startswith("a/")]


def read_checkpoint_arrays(path: Path, names: Iterable[str]) -> Iterable[tuple[str, np.ndarray]]:
    """Yield ``(name, array)`` of a checkpoint's arrays one at a time (each checked as it is read).

    Raises
    ------
    CheckpointError
        A member is damaged (its CRC fails, it is truncated or pickled).
    """
    with _checkpoint_file(path) as (_, data):
        for name in names:
            yield name, np.array(data[f"a/{name}"])


def load_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a checkpoint written by :func:`save_checkpoint` (no pickle).

    Every array is read (so a damaged member fails its CRC here, not later).

    Raises
    ------
    CheckpointError
        The file is not a readable checkpoint (truncated, corrupt, not an ``.npz``,
        pickled arrays, no JSON header); the message names the file.
    FileNotFoundError
        There is no file at ``path``.
    """
    with _checkpoint_file(path) as (header, data):
        return header, {k[2:]: np.array(data[k]) for k in data.files if k.startswith("a/")}
