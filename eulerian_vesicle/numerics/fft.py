"""Real-to-complex FFTs behind one small interface.

The physics code sees only :class:`Transform`: ``forward`` (real → half spectrum,
unnormalized, ``numpy.fft.rfftn`` convention) and ``backward`` (its exact inverse,
``irfftn``).  Two implementations:

* :class:`FFTWTransform` (default): pyfftw plans built once per array shape on
  SIMD-aligned buffers and reused every call; the planner effort and thread count
  are parameters.  The planner's measurements ("wisdom") are cached on disk
  (:func:`wisdom_path`), so a second run of the same size plans in milliseconds.
* :class:`ScipyTransform`: ``scipy.fft`` with ``workers`` threads — the documented
  fallback when pyfftw cannot be installed (chosen explicitly, never silently).

* :class:`DistributedTransform`: mpi4py-fft's slab decomposition over MPI, for a run
  launched with ``mpirun``; its arrays are this process's slabs (physical arrays split
  along the first axis, spectral ones along the second) and its grid says which
  (:mod:`.decomposition`).

This module is the only one that imports pyfftw or mpi4py-fft.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from .buffers import RecyclingPool

__all__ = [
    "Transform",
    "FFTWTransform",
    "ScipyTransform",
    "RecyclingTransform",
    "make_transform",
    "DistributedTransform",
    "make_distributed_transform",
    "default_threads",
    "TRANSFORMS",
]

#: Planner efforts accepted by FFTW, cheapest first.  ``FFTW_MEASURE`` (the default)
#: times a few candidate algorithms once per shape; at 128^3 that costs seconds and
#: saves 10–30 % per transform over ``FFTW_ESTIMATE``.
PLANNER_EFFORTS = ("FFTW_ESTIMATE", "FFTW_MEASURE", "FFTW_PATIENT", "FFTW_EXHAUSTIVE")


#: Below this many grid nodes one FFT thread is faster than several (thread start-up
#: and synchronization outweigh the work; measured at 32³ on 2 cores).
SMALL_TRANSFORM_NODES = 48**3

#: Arrays of one kind (real or spectral, one batch shape) a :class:`RecyclingTransform`
#: keeps for reuse: a coupled phase-field step holds about ten spectra alive at once (the
#: level's ``φ̂``, the transport's three levels, the constraint rows, work arrays), so 16
#: covers a driver that keeps the previous level too; beyond it arrays are fresh and
#: untracked.
RECYCLED_ARRAYS = 16


def wisdom_path() -> Path | None:
    """Return where FFTW wisdom (the planner's measurements) is cached between runs.

    ``$EULERIAN_VESICLE_FFTW_WISDOM``, else ``~/.cache/eulerian-vesicle/fftw-wisdom``;
    ``None`` when the variable is set to an empty string (no cache).
    """
    env = os.environ.get("EULERIAN_VESICLE_FFTW_WISDOM")
    if env is not None:
        return Path(env) if env else None
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "eulerian-vesicle" / "fftw-wisdom"


def _load_wisdom(pyfftw) -> None:
    path = wisdom_path()
    if path is None or not path.exists():
        return
    try:
        data = json.loads(path.read_text())
        pyfftw.import_wisdom(tuple(bytes.fromhex(w) for w in data["wisdom"]))
    except (OSError, ValueError, KeyError, TypeError):  # a stale or foreign cache is ignored
        pass


def _save_wisdom(pyfftw) -> None:
    path = wisdom_path()
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = json.dumps(
            {"pyfftw": pyfftw.__version__, "wisdom": [w.hex() for w in pyfftw.export_wisdom()]}
        )
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".wisdom.", suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(payload)
        os.replace(tmp, path)
    except OSError:  # a read-only home costs only planning time
        pass


def default_threads(nodes: int | None = None) -> int:
    """Return the number of FFT threads to use.

    ``$EULERIAN_VESICLE_FFT_THREADS`` if set; else 1 for transforms of fewer than
    :data:`SMALL_TRANSFORM_NODES` nodes and the usable CPU count otherwise.
    """
    env = os.environ.get("EULERIAN_VESICLE_FFT_THREADS")
    if env:
        value = int(env)
        if value < 1:
            raise ValueError(f"EULERIAN_VESICLE_FFT_THREADS must be >= 1, got {env!r}")
        return value
    if nodes is not None and nodes < SMALL_TRANSFORM_NODES:
        return 1
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


@runtime_checkable
class Transform(Protocol):
    """What the spectral code needs from an FFT.

    Arrays may carry leading batch axes (a vector field is ``(3, N, N, N)``); the
    transform acts on the last ``ndim`` axes.
    """

    real_shape: tuple[int, ...]
    spectral_shape: tuple[int, ...]
    threads: int

    def forward(self, a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Compute ``â = rfftn(a)``: unnormalized, half spectrum on the last axis."""
        ...

    def backward(
        self,
        a_hat: np.ndarray,
        out: np.ndarray | None = None,
        overwrite_input: bool = False,
        normalized: bool = True,
    ) -> np.ndarray:
        """Compute ``a = irfftn(â)``: the inverse of :meth:`forward`.

        With ``overwrite_input=True`` the transform may destroy ``a_hat`` (it saves a
        copy); otherwise ``a_hat`` is left untouched.  ``normalized=False`` skips the
        factor ``1/N_tot`` (a caller that folds it into its own kernel saves a pass).
        """
        ...

    def empty_real(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized real array of shape ``batch + real_shape`` (aligned)."""
        ...

    def empty_spectral(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized complex array of shape ``batch + spectral_shape`` (aligned)."""
        ...


def _spectral_shape(real_shape: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(real_shape[:-1]) + (real_shape[-1] // 2 + 1,)


class FFTWTransform:
    """pyfftw-planned real FFTs on a fixed grid shape.

    Parameters
    ----------
    real_shape : tuple of int
        Grid shape ``(N_x, N_y[, N_z])``.
    threads : int, optional
        FFTW threads (default :func:`default_threads`).
    planner_effort : str
        One of :data:`PLANNER_EFFORTS`.

    Notes
    -----
    One plan exists per batch shape and direction, built on first use on internal
    aligned buffers (so planning never clobbers caller data).  ``forward`` runs the
    plan directly on the caller's arrays when they are aligned and contiguous (FFTW
    preserves the input of an out-of-place r2c transform), else through the buffers.
    A multi-dimensional c2r transform destroys its input, so ``backward`` copies the
    input into the plan's buffer unless ``overwrite_input=True``.

    Batches (vector fields) use one batched plan on one thread; on several threads each
    component goes through the scalar plan instead (``loop_batches``), which threads
    better: measured on the 2-core machine at 128³, three scalar transforms take 20.5 ms
    forward and 24.8 ms backward against 22.4 and 30.6 for the batched plan (at 64³
    2.0/2.7 against 2.4/2.5; equal on one thread).
    """

    def __init__(
        self,
        real_shape: tuple[int, ...],
        threads: int | None = None,
        planner_effort: str = "FFTW_MEASURE",
        loop_batches: bool | None = None,
    ) -> None:
        try:
            import pyfftw
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "pyfftw is required for the default FFT backend "
                "(pip install pyfftw); or choose the documented fallback with "
                "fft_backend='scipy' / [numerics] fft = \"scipy\" in a scene."
            ) from exc
        if planner_effort not in PLANNER_EFFORTS:
            raise ValueError(
                f"planner_effort={planner_effort!r} is not one of {', '.join(PLANNER_EFFORTS)}"
            )
        self._pyfftw = pyfftw
        if planner_effort != "FFTW_ESTIMATE":
            _load_wisdom(pyfftw)
        self.real_shape = tuple(int(n) for n in real_shape)
        self.spectral_shape = _spectral_shape(self.real_shape)
        self.threads = int(threads) if threads is not None else default_threads(int(np.prod(self.real_shape)))
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads!r}")
        self.planner_effort = planner_effort
        self.loop_batches = self.threads > 1 if loop_batches is None else bool(loop_batches)
        self._plans: dict[tuple[str, tuple[int, ...]], object] = {}
        self._buffers: dict[tuple[str, tuple[int, ...]], tuple[np.ndarray, np.ndarray]] = {}
        self._axes = tuple(range(-len(self.real_shape), 0))

    # -- plans -----------------------------------------------------------------
    def _plan(self, direction: str, batch: tuple[int, ...]):
        key = (direction, batch)
        plan = self._plans.get(key)
        if plan is None:
            pyfftw = self._pyfftw
            real = pyfftw.empty_aligned(batch + self.real_shape, dtype="float64")
            spec = pyfftw.empty_aligned(batch + self.spectral_shape, dtype="complex128")
            if direction == "forward":
                plan = pyfftw.FFTW(
                    real, spec, axes=self._axes, direction="FFTW_FORWARD",
                    flags=(self.planner_effort,), threads=self.threads,
                )
            else:
                plan = pyfftw.FFTW(
                    spec, real, axes=self._axes, direction="FFTW_BACKWARD",
                    flags=(self.planner_effort, "FFTW_DESTROY_INPUT"), threads=self.threads,
                )
            self._plans[key] = plan
            self._buffers[key] = (plan.input_array, plan.output_array)
            if self.planner_effort != "FFTW_ESTIMATE":
                _save_wisdom(pyfftw)
        return plan

    @property
    def plan_count(self) -> int:
        """Number of plans built so far (one per batch shape and direction)."""
        return len(self._plans)

    def _batch(self, shape: tuple[int, ...], core: tuple[int, ...], what: str) -> tuple[int, ...]:
        nd = len(core)
        if tuple(shape[-nd:]) != core:
            raise ValueError(f"{what} has shape {shape}, expected (..., {', '.join(map(str, core))})")
        return tuple(shape[:-nd])

    def _aligned(self, a: np.ndarray) -> bool:
        return a.flags.c_contiguous and self._pyfftw.is_byte_aligned(a)

    # -- transforms ------------------------------------------------------------
    def forward(self, a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Compute ``â = rfftn(a)`` over the last axes (unnormalized; see :meth:`Transform.forward`)."""
        batch = self._batch(a.shape, self.real_shape, "forward input")
        if out is None:
            out = self.empty_spectral(batch)
        if batch and self.loop_batches:
            for idx in np.ndindex(*batch):
                self.forward(a[idx], out=out[idx])
            return out
        plan = self._plan("forward", batch)
        if a.dtype == np.float64 and self._aligned(a) and self._aligned(out) and out.dtype == np.complex128:
            plan.update_arrays(a, out)
            plan.execute()
            return out
        buf_in, buf_out = self._buffers[("forward", batch)]
        plan.update_arrays(buf_in, buf_out)
        buf_in[...] = a
        plan.execute()
        out[...] = buf_out
        return out

    def backward(
        self,
        a_hat: np.ndarray,
        out: np.ndarray | None = None,
        overwrite_input: bool = False,
        normalized: bool = True,
    ) -> np.ndarray:
        """Compute ``a = irfftn(â)`` (see :meth:`Transform.backward`).

        ``a_hat`` is copied into the plan's buffer (the c2r transform destroys its input)
        unless ``overwrite_input=True`` and both arrays are aligned and contiguous.
        """
        batch = self._batch(a_hat.shape, self.spectral_shape, "backward input")
        if out is None:
            out = self.empty_real(batch)
        if batch and self.loop_batches:
            for idx in np.ndindex(*batch):
                self.backward(
                    a_hat[idx], out=out[idx], overwrite_input=overwrite_input, normalized=normalized
                )
            return out
        plan = self._plan("backward", batch)
        n = float(np.prod(self.real_shape))
        if (
            overwrite_input
            and a_hat.dtype == np.complex128
            and self._aligned(a_hat)
            and self._aligned(out)
            and out.dtype == np.float64
        ):
            plan.update_arrays(a_hat, out)
            plan.execute()
        else:
            buf_in, buf_out = self._buffers[("backward", batch)]
            if normalized:  # 1/N applied in the copy the c2r transform needs anyway: no extra pass
                np.multiply(a_hat, 1.0 / n, out=buf_in)
                normalized = False
            else:
                buf_in[...] = a_hat
            direct = self._aligned(out) and out.dtype == np.float64
            plan.update_arrays(buf_in, out if direct else buf_out)
            plan.execute()
            if not direct:
                out[...] = buf_out
        if normalized:
            out *= 1.0 / n
        return out

    def empty_real(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized, byte-aligned real array of shape ``batch + real_shape``."""
        return self._pyfftw.empty_aligned(tuple(batch) + self.real_shape, dtype="float64")

    def empty_spectral(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized, byte-aligned complex array of shape ``batch + spectral_shape``."""
        return self._pyfftw.empty_aligned(tuple(batch) + self.spectral_shape, dtype="complex128")


class RecyclingTransform:
    """A transform whose new arrays reuse the memory of arrays nobody holds any more.

    Wraps any :class:`Transform`: ``empty_real``, ``empty_spectral`` and the outputs of
    ``forward``/``backward`` called without ``out`` come from one
    :class:`~.buffers.RecyclingPool` per kind (real or spectral, each batch shape), which
    hands an array out again only once no one refers to it or to a view of it.  Why:
    the kernel zeroes every fresh page on first write (a 17 MB spectrum at 128³: ~3 ms,
    what a pass over it costs), arrays above glibc's 32 MiB mmap cap are fresh pages
    every time, and a phase-field step makes and drops about twenty such arrays.  The
    arrays are the inner transform's (aligned for FFTW); everything else is delegated.

    Another pool must not allocate through this one (its list would count as a
    reference, and neither would recycle): the fluid's pools take the plain transform.
    """

    def __init__(self, inner: Transform, limit: int | None = None) -> None:
        self.inner = inner
        self._limit = RECYCLED_ARRAYS if limit is None else int(limit)
        self._pools: dict[tuple[str, tuple[int, ...]], RecyclingPool] = {}
        self._core = len(inner.real_shape)

    def __getattr__(self, name):
        if name == "inner":  # not set yet (e.g. while copying): no recursion
            raise AttributeError(name)
        return getattr(self.inner, name)

    def _take(self, kind: str, batch: tuple[int, ...]) -> np.ndarray:
        pool = self._pools.get((kind, batch))
        if pool is None:
            make = self.inner.empty_real if kind == "real" else self.inner.empty_spectral
            pool = self._pools[(kind, batch)] = RecyclingPool(lambda: make(batch), limit=self._limit)
        return pool.take()

    def empty_real(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized real array of shape ``batch + real_shape`` (recycled memory)."""
        return self._take("real", tuple(batch))

    def empty_spectral(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized complex array of shape ``batch + spectral_shape`` (recycled memory)."""
        return self._take("spectral", tuple(batch))

    def forward(self, a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`Transform.forward`, into a recycled array unless ``out`` is given."""
        if out is None:
            out = self.empty_spectral(a.shape[: a.ndim - self._core])
        return self.inner.forward(a, out)

    def backward(self, a_hat: np.ndarray, out: np.ndarray | None = None, overwrite_input: bool = False,
                 normalized: bool = True) -> np.ndarray:
        """:meth:`Transform.backward`, into a recycled array unless ``out`` is given."""
        if out is None:
            out = self.empty_real(a_hat.shape[: a_hat.ndim - self._core])
        if normalized:  # (a minimal Transform may not know the keyword)
            return self.inner.backward(a_hat, out=out, overwrite_input=overwrite_input)
        return self.inner.backward(a_hat, out=out, overwrite_input=overwrite_input, normalized=False)


class ScipyTransform:
    """``scipy.fft`` real FFTs with ``workers`` threads: the documented fallback.

    Slower than planned FFTW (no plan reuse across calls beyond scipy's own cache) but
    needs no compiled extension beyond scipy.
    """

    def __init__(self, real_shape: tuple[int, ...], threads: int | None = None) -> None:
        import scipy.fft

        self._fft = scipy.fft
        self.real_shape = tuple(int(n) for n in real_shape)
        self.spectral_shape = _spectral_shape(self.real_shape)
        self.threads = int(threads) if threads is not None else default_threads(int(np.prod(self.real_shape)))
        self._axes = tuple(range(-len(self.real_shape), 0))

    def forward(self, a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Compute ``â = rfftn(a)`` over the last axes (unnormalized), into ``out`` if given."""
        res = self._fft.rfftn(a, axes=self._axes, workers=self.threads)
        if out is None:
            return res
        out[...] = res
        return out

    def backward(
        self,
        a_hat: np.ndarray,
        out: np.ndarray | None = None,
        overwrite_input: bool = False,
        normalized: bool = True,
    ) -> np.ndarray:
        """Compute ``a = irfftn(â)``, into ``out`` if given (``normalized=False`` skips ``1/N_tot``)."""
        res = self._fft.irfftn(
            a_hat, s=self.real_shape, axes=self._axes, workers=self.threads,
            overwrite_x=overwrite_input, norm="backward" if normalized else "forward",
        )
        if out is None:
            return res
        out[...] = res
        return out

    def empty_real(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized real array of shape ``batch + real_shape``."""
        return np.empty(tuple(batch) + self.real_shape)

    def empty_spectral(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized complex array of shape ``batch + spectral_shape``."""
        return np.empty(tuple(batch) + self.spectral_shape, dtype=complex)


class DistributedTransform:
    """Real FFTs of a grid split over MPI processes: mpi4py-fft's slab decomposition.

    Parameters
    ----------
    global_shape : tuple of int
        The whole grid ``(N_x, N_y, N_z)``.
    comm : mpi4py communicator
        The processes sharing the grid (``MPI.COMM_WORLD`` for ``mpirun``).
    threads : int
        FFTW threads per process (default 1: one process per core).
    planner_effort : str
        One of :data:`PLANNER_EFFORTS`.

    Notes
    -----
    A physical array is held as the slab ``[x0:x1, :, :]`` of the global one and a
    spectral array as ``[:, y0:y1, :]`` (the half spectrum's last axis is never split):
    the forward transform is the r2c along ``z`` and the c2c along ``y`` on the slab,
    one all-to-all exchange, and the c2c along ``x`` (mpi4py-fft's ``PFFT`` with
    ``grid=(-1,)``); the backward is the reverse.  mpi4py-fft transforms its own
    arrays: each call copies the input in and the output out (two passes over the
    array that a serial plan does not make).  A job of one process does not use it:
    :func:`make_distributed_transform` gives it the serial plan.  :attr:`decomposition` gives the
    slabs' index ranges to the :class:`~.grid.Grid`.  The results are those of the
    serial ``rfftn`` to round-off (the order of the 1D transforms is the same;
    ``tests/test_parallel.py``).  Vector fields are transformed component by
    component.
    """

    def __init__(self, global_shape: tuple[int, ...], comm, threads: int = 1,
                 planner_effort: str = "FFTW_MEASURE") -> None:
        try:
            from mpi4py_fft import PFFT
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "a run under MPI needs the parallel extra: pip install \".[mpi]\" "
                "(README, 'Running on many cores')"
            ) from exc
        from .decomposition import DecompositionError, slab_decomposition

        if planner_effort not in PLANNER_EFFORTS:
            raise ValueError(
                f"planner_effort={planner_effort!r} is not one of {', '.join(PLANNER_EFFORTS)}"
            )
        self.global_shape = tuple(int(n) for n in global_shape)
        if comm.Get_size() > self.global_shape[0] or comm.Get_size() > self.global_shape[1]:
            grid = "x".join(map(str, self.global_shape))
            raise DecompositionError(
                f"{comm.Get_size()} processes cannot share a grid of {grid}: "
                "a slab needs at least one plane of each of the first two axes per process; run on at most "
                f"{min(self.global_shape[:2])} processes (docs/parallel.md)")
        self.threads = int(threads)
        self.planner_effort = planner_effort
        # Axis by axis (no ``collapse``): collapsing (y, z) into one 2D plan is faster
        # (27.5 against 37.5 ms a forward-backward pair at 128³ on two processes) but
        # mpi4py-fft then splits the spectrum along its last axis, which the package
        # keeps whole (docs/parallel.md).
        self._fft = PFFT(comm, self.global_shape, axes=tuple(range(len(self.global_shape))),
                         dtype=np.float64, grid=(-1,), backend="fftw", planner_effort=planner_effort,
                         threads=self.threads)
        self.decomposition = slab_decomposition(comm, self._fft.local_slice(False),
                                                self._fft.local_slice(True))
        self.real_shape = tuple(self._fft.forward.input_array.shape)
        self.spectral_shape = tuple(self._fft.forward.output_array.shape)
        self._n = float(np.prod(self.global_shape))

    def forward(self, a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Compute this process's part of ``rfftn(a)`` (unnormalized; one all-to-all per component)."""
        batch = a.shape[: a.ndim - len(self.real_shape)]
        if tuple(a.shape[len(batch):]) != self.real_shape:
            raise ValueError(f"forward input has shape {a.shape}, expected (..., {self.real_shape})")
        if out is None:
            out = self.empty_spectral(batch)
        for idx in np.ndindex(*batch):
            self._fft.forward(a[idx], out[idx], normalize=False)
        return out

    def backward(self, a_hat: np.ndarray, out: np.ndarray | None = None, overwrite_input: bool = False,
                 normalized: bool = True) -> np.ndarray:
        """Compute this process's part of ``irfftn(â)`` (see :meth:`Transform.backward`).

        mpi4py-fft copies ``a_hat`` into its own buffer, so the input is never destroyed.
        """
        batch = a_hat.shape[: a_hat.ndim - len(self.spectral_shape)]
        if tuple(a_hat.shape[len(batch):]) != self.spectral_shape:
            raise ValueError(f"backward input has shape {a_hat.shape}, expected (..., {self.spectral_shape})")
        if out is None:
            out = self.empty_real(batch)
        for idx in np.ndindex(*batch):
            self._fft.backward(a_hat[idx], out[idx], normalize=False)
        if normalized:
            out *= 1.0 / self._n
        return out

    def empty_real(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized real array of shape ``batch + real_shape`` (this process's slab)."""
        return np.empty(tuple(batch) + self.real_shape)

    def empty_spectral(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """Return an uninitialized complex array of shape ``batch + spectral_shape`` (this process's slab)."""
        return np.empty(tuple(batch) + self.spectral_shape, dtype=complex)


def make_distributed_transform(global_shape: tuple[int, ...], comm, threads: int = 1,
                               planner_effort: str = "FFTW_MEASURE"):
    """Return the transform of a run on the processes of ``comm`` (``mpirun``) and its decomposition.

    Several processes: :class:`DistributedTransform`.  One process holds the whole
    grid: the serial :class:`FFTWTransform` (at 128³ a forward-backward pair takes 20 ms
    with it against 85 ms through mpi4py-fft's axis-by-axis slab transform), with a
    decomposition that holds everything and carries ``comm``, so that the run's
    collective paths (the gathers, the root's files) are those of any ``P``.
    """
    from .decomposition import Decomposition

    if comm.Get_size() > 1:
        transform = DistributedTransform(global_shape, comm, threads=threads, planner_effort=planner_effort)
        return transform, transform.decomposition
    transform = FFTWTransform(global_shape, threads=threads, planner_effort=planner_effort)
    spans = tuple((0, n) for n in global_shape)
    spectral = tuple((0, n) for n in _spectral_shape(tuple(global_shape)))
    return transform, Decomposition(spans, spectral, comm)


#: Registered FFT backends by scene name.
TRANSFORMS = {"pyfftw": FFTWTransform, "scipy": ScipyTransform}


def make_transform(
    real_shape: tuple[int, ...],
    backend: str = "pyfftw",
    threads: int | None = None,
    planner_effort: str = "FFTW_MEASURE",
) -> Transform:
    """Build the FFT backend named ``backend`` (``'pyfftw'`` or ``'scipy'``)."""
    if backend == "pyfftw":
        return FFTWTransform(real_shape, threads=threads, planner_effort=planner_effort)
    if backend == "scipy":
        return ScipyTransform(real_shape, threads=threads)
    raise ValueError(f"fft backend {backend!r} is not one of {', '.join(TRANSFORMS)}")
