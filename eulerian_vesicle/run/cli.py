"""The ``eulerian-vesicle`` command.

::

    eulerian-vesicle run SCENE [--backend B] [--out DIR] [--set key.path=value ...] [--t-end T]
                         [--overwrite] [--dry-run] [--ignore-memory-check] [--quiet]
    eulerian-vesicle run --resume DIR [--t-end T] [--set time.output_interval=... ...]
    eulerian-vesicle scenes                 # list the shipped scenes
    eulerian-vesicle plot DIR [--times t ...]
    eulerian-vesicle info                   # versions, FFT threads, plan cache
    eulerian-vesicle --version

``SCENE`` is a path to a TOML file or the name of a shipped scene.  Every failure is
one line ``error: ...`` on stderr that names what was wrong, and one of the exit
codes of :data:`EXIT_CODES` (``--help`` lists them; ``docs/reliability.md`` explains
them).  A traceback is printed only for an internal error (exit 70: a bug).
"""

from __future__ import annotations

import argparse
import errno
import os
import sys
import warnings
from pathlib import Path

__all__ = ["main", "DEFAULT_SCENE", "EXIT_CODES"]

#: The scene of the README's first command.
DEFAULT_SCENE = "ellipsoid_relaxation"

EXIT_OK = 0
EXIT_INPUT = 1
EXIT_UNSTABLE = 2
EXIT_RUN_DIR = 3
EXIT_WRITE = 4
EXIT_MEMORY = 5
EXIT_INTERNAL = 70
EXIT_SIGINT, EXIT_USR1, EXIT_TERM = 130, 138, 143
EXIT_BLOWUP = EXIT_UNSTABLE  # the former name
EXIT_INTERRUPTED = EXIT_SIGINT

#: Exit code → what it means (``--help``, the README and ``docs/reliability.md`` list them).
EXIT_CODES = {
    EXIT_OK: "done (the run completed; or --dry-run, --help, --version, scenes, info, plot)",
    EXIT_INPUT: "bad input: the scene file, an override, an initial-field file, the command line, an "
                "environment variable, or a run directory / checkpoint that cannot be resumed (or a resume "
                "that would change more than the end time and output cadence)",
    EXIT_UNSTABLE: "the run went unstable (blow-up: outputs up to the last good level kept) or its adaptive "
                   "step collapsed below time.dt_min (its state checkpointed)",
    EXIT_RUN_DIR: "the run directory cannot be used: not empty (give --overwrite or --resume), a file, under "
                  "a file, or not a run's (--overwrite clears only a run directory)",
    EXIT_WRITE: "a file could not be written: permission denied, read-only or full file system, quota; the "
                "run directory keeps everything up to the last checkpoint",
    EXIT_MEMORY: "not enough memory: the estimate exceeds the available memory (--ignore-memory-check runs "
                 "anyway), or the run ran out of it",
    EXIT_INTERNAL: "internal error: a bug (the traceback is printed; please report it)",
    EXIT_SIGINT: "stopped by SIGINT (Ctrl-C): the step finished, a checkpoint written; --resume goes on",
    EXIT_USR1: "stopped by SIGUSR1 (a scheduler's warning): as SIGINT",
    EXIT_TERM: "stopped by SIGTERM (a scheduler ending the job): as SIGINT",
}

_EPILOG = "exit codes:\n" + "\n".join(f"  {code:3d}  {text}" for code, text in EXIT_CODES.items()) + (
    "\n\na signal during start-up exits at once with its code (nothing written); while stepping it finishes "
    "the step,\nwrites a checkpoint and exits; further signals are ignored until the checkpoint is on disk.")


class CliError(Exception):
    """A failure the command reports as one line with its exit code."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


def _error(message: str) -> None:
    print(f"error: {message}", file=sys.stderr, flush=True)


# -- environment ---------------------------------------------------------------------------
def _check_environment() -> None:
    """Refuse environment variables the numerics would choke on (before importing them)."""
    for name in ("EULERIAN_VESICLE_FFT_THREADS", "NUMBA_NUM_THREADS"):
        value = os.environ.get(name)
        if value is None or value == "":
            continue
        try:
            ok = int(value) >= 1
        except ValueError:
            ok = False
        if not ok:
            raise CliError(EXIT_INPUT, f"environment variable {name} = {value!r}: must be an integer >= 1 "
                                       "(or unset)")
    value = os.environ.get("EULERIAN_VESICLE_MEMORY_AVAILABLE")
    if value:
        try:
            float(value)
        except ValueError:
            raise CliError(EXIT_INPUT, f"environment variable EULERIAN_VESICLE_MEMORY_AVAILABLE = {value!r}: "
                                       "must be a number of bytes (or unset)") from None
    value = os.environ.get("NUMBA_CACHE_DIR")
    if value:
        p = Path(value)
        if p.exists() and not p.is_dir():
            raise CliError(EXIT_INPUT, f"environment variable NUMBA_CACHE_DIR = {value!r}: is a file, not a "
                                       "directory")


# -- info, scenes, plot -------------------------------------------------------------------------
def _info(args: argparse.Namespace, guard) -> int:
    import importlib.metadata as md
    import platform

    from .._version import __version__
    from ..numerics.fft import SMALL_TRANSFORM_NODES, default_threads, wisdom_path

    def version(pkg: str) -> str:
        try:
            return md.version(pkg)
        except md.PackageNotFoundError:
            return "not installed"

    print(f"eulerian-vesicle {__version__}")
    print(f"python {platform.python_version()}, numpy {version('numpy')}, scipy {version('scipy')}, "
          f"numba {version('numba')}")
    pyfftw = version("pyfftw")
    if pyfftw != "not installed":
        print(f"pyfftw {pyfftw} (default FFT backend; plans are built once per shape and cached in each "
              "transform for the run's lifetime)")
    else:
        print("pyfftw: not installed (use [numerics] fft = \"scipy\")")
    try:
        threads = default_threads()
    except ValueError as exc:
        raise CliError(EXIT_INPUT, str(exc)) from None
    import numexpr

    print(f"numexpr {numexpr.__version__}, threads {numexpr.get_num_threads()}")
    print(f"FFT threads: {threads} for grids of {SMALL_TRANSFORM_NODES} nodes or more, 1 below "
          "(override with EULERIAN_VESICLE_FFT_THREADS or [numerics] threads)")
    mpi = [f"{pkg} {version(pkg)}" for pkg in ("mpi4py", "mpi4py-fft", "mpich")]
    if version("mpi4py-fft") == "not installed":
        print("parallel runs (mpirun): the mpi extra is not installed (README, 'Running on many cores')")
    else:
        print(f"parallel runs (mpirun): {', '.join(mpi)} (docs/parallel.md)")
    path = wisdom_path()
    if path is None:
        print("FFTW plan cache: off (EULERIAN_VESICLE_FFTW_WISDOM is empty)")
    elif path.exists():
        print(f"FFTW plan cache: {path} ({path.stat().st_size} bytes of wisdom)")
    else:
        print(f"FFTW plan cache: {path} (empty; filled by the first measured plan)")
    from .memory import available_bytes, format_bytes

    avail = available_bytes()
    print(f"memory available to a run: {format_bytes(avail) if avail is not None else 'unknown'}")
    return EXIT_OK


def _scenes(args: argparse.Namespace, guard) -> int:
    import tomllib

    from .scene import shipped_scenes

    for name, path in sorted(shipped_scenes().items()):
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        print(f"{name:24s} {doc.get('description', '')}")
    return EXIT_OK


def _plot(args: argparse.Namespace, guard) -> int:
    from ..analysis.plotting import plot_run
    from ..storage import RunFileError

    try:
        written = plot_run(Path(args.run_dir), times=args.times)
    except (FileNotFoundError, RunFileError) as exc:
        raise CliError(EXIT_INPUT, str(exc)) from None
    except (KeyError, ValueError) as exc:
        raise CliError(EXIT_INPUT, f"{args.run_dir}: its files cannot be plotted ({exc}); is it a run "
                                   "directory of this version?") from None
    for p in written:
        print(p)
    return EXIT_OK


# -- run -----------------------------------------------------------------------------------------
def _memory_check(scene, args, compiling: bool, refuse: bool = True):
    from .memory import available_bytes, estimate, format_bytes

    est = estimate(scene, compiling=compiling)
    avail = available_bytes()
    if (refuse and avail is not None and est.total_bytes > avail
            and not getattr(args, "ignore_memory_check", False)):
        raise CliError(EXIT_MEMORY, f"the run would need about {format_bytes(est.total_bytes)} "
                                    f"(grid {'x'.join(map(str, scene.grid.shape))}: {est.fields:g} fields of "
                                    f"{format_bytes(est.field_bytes)} + libraries), but "
                                    f"{format_bytes(avail)} is available (MemAvailable / the cgroup's "
                                    "limit); use a smaller grid, or give --ignore-memory-check to run "
                                    "anyway\n"
                                    + est.describe())
    return est, avail


def _compile_notice(scene):
    from . import compilation

    modules = compilation.modules_of(scene)
    try:
        pending = compilation.pending(modules)
    except Exception:  # noqa: BLE001 - the notice is a courtesy: never fail a run for it
        pending = []
    return modules, pending, compilation.notice(pending)


def _step_plan(scene, sim=None) -> list[str]:
    """Lines describing the clock: the step bound and the estimated number of steps."""
    import math

    tc = scene.time
    ratio = tc.t_end / tc.output_interval
    n_out = int(math.floor(ratio * (1 + 1e-9)))
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        n_out += 1  # the last output, at t_end, off the interval's grid
    lines = []
    if tc.cfl is None:
        n = max(1, math.ceil(tc.t_end / tc.dt - 1e-9))
        lines.append(f"clock: fixed step time.dt = {tc.dt:.6g}: {n} steps to t = {tc.t_end:.6g}, "
                     f"an output every {max(1, round(tc.output_interval / tc.dt))} steps "
                     f"({n_out + 1} outputs)")
        if sim is not None:
            bound = sim.assembly.coupling.max_stable_dt(sim.state, 1.0)
            lines.append(f"step bound at t = 0 (advective CFL 1 or the backend's own): {bound:.6g}"
                         + (" (time.dt exceeds it)" if tc.dt > bound else ""))
        return lines
    lines.append(f"clock: adaptive step at time.cfl = {tc.cfl:g}, at most time.dt_max = {tc.dt_max:.6g}"
                 + (f", at least time.dt_min = {tc.dt_min:.6g}" if tc.dt_min > 0 else "")
                 + f"; {n_out + 1} outputs")
    if sim is not None:
        bounds = sim.assembly.coupling.step_bounds(sim.state, tc.cfl)
        dt = min(min(bounds.values(), default=math.inf), tc.dt_max)
        listed = ", ".join(f"{k} {v:.4g}" for k, v in bounds.items()) or "none"
        lines.append(f"step bounds at t = 0: {listed}; step {dt:.6g}")
        if math.isfinite(dt) and dt > 0:
            steps = math.ceil(tc.t_end / dt) + n_out
            lines.append(f"estimated steps: about {steps} (if the bound stays as at t = 0; the outputs' "
                         "landing steps included)")
        else:
            lines.append(f"estimated steps: about {n_out} (nothing bounds the step but the outputs)")
    else:
        lines.append("step bounds: not evaluated (the run would not fit in memory)")
    return lines


def _dry_run(scene, est, avail, notice) -> int:
    import tomli_w

    from .memory import format_bytes

    print(f"# the resolved scene ({scene.name}, backend {scene.backend.name})")
    print(tomli_w.dumps(dict(scene.raw)).rstrip())
    print()
    print(est.describe())
    print(f"memory available: {format_bytes(avail) if avail is not None else 'unknown'}"
          + (" (the run would refuse to start without --ignore-memory-check)"
             if avail is not None and est.total_bytes > avail else ""))
    sim = None
    if avail is None or est.total_bytes <= avail:
        from dataclasses import replace

        from .simulation import Simulation

        cheap = replace(scene, numerics=replace(scene.numerics, planner="FFTW_ESTIMATE"))
        sim = Simulation(cheap)  # built in memory only: no run directory, nothing written
    for line in _step_plan(scene, sim):
        print(line)
    if notice:
        print(f"kernels: a run would start by {notice}")
    return EXIT_OK


def _resume_scene(args, file: Path, header: dict):
    """Return the scene a resume continues with: the run's own, with the allowed changes applied."""
    from .scene import apply_overrides, parse_scene
    from .simulation import RESUMABLE_CHANGES, ResumeError, checkpoint_scene, read_scene_file, resumable

    own = checkpoint_scene(header, file)
    beside = file.parent / "scene.toml"
    scene = read_scene_file(beside) if beside.exists() else own
    overrides = list(args.set)
    for item in overrides:
        key = item.split("=", 1)[0].strip()
        if "=" in item and not resumable(key):
            raise ResumeError(f"--set {item!r} on --resume: only time.t_end, time.output_interval, "
                              f"time.dt_min and [output] may change when a run goes on (not {key!r}); start "
                              f"a new run (another --out) to change it  "
                              f"[allowed: {', '.join(RESUMABLE_CHANGES)}]")
    if args.t_end is not None:
        overrides.append(f"time.t_end={args.t_end!r}")
    if overrides:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scene = parse_scene(apply_overrides(scene.raw, overrides), origin=str(beside))
    return scene


def _run(args: argparse.Namespace, guard) -> int:
    from .scene import load_scene

    _check_environment()
    warnings.simplefilter("always")
    warnings.formatwarning = lambda msg, cat, *a, **k: f"warning: {msg}\n"
    if args.t_end is not None and not (args.t_end > 0 and args.t_end < float("inf")):
        raise CliError(EXIT_INPUT, f"--t-end {args.t_end!r}: must be a positive, finite time")
    if args.resume:
        return _resume(args, guard)
    if not args.scene:
        raise CliError(EXIT_INPUT, "give a SCENE (a .toml file or a shipped name; see `eulerian-vesicle "
                                   "scenes`) or --resume DIR")
    overrides = list(args.set)
    if args.t_end is not None:
        overrides.append(f"time.t_end={args.t_end!r}")
    # validated before the numerics are imported: bad input answers fast
    scene = load_scene(args.scene, overrides=overrides, backend=args.backend)
    out = Path(args.out) if args.out else Path("runs") / f"{scene.name}-{scene.backend.name}"
    from ..storage import RunFileError
    from .collective import agree, world_decomposition
    from .rundir import RunDirectoryError, prepare_run_dir

    def check_out() -> None:
        prepare_run_dir(out, "overwrite" if args.overwrite else "new", clear=False)
        _check_writable(out)

    parallel = world_decomposition()
    if not args.dry_run:  # a parallel run's root checks, and tells every process
        agree(parallel, check_out, (RunDirectoryError, RunFileError, OSError))
    modules, pending, notice = _compile_notice(scene)
    est, avail = agree(parallel,
                       lambda: _memory_check(scene, args, compiling=bool(pending), refuse=not args.dry_run),
                       (CliError,)) or (None, None)
    if args.dry_run:
        return _dry_run(scene, est, avail, notice)
    from .simulation import Simulation

    if notice:
        print(notice, file=sys.stderr, flush=True)
    sim = Simulation(scene, out, quiet=args.quiet, overwrite=bool(args.overwrite))
    return _finish_run(sim, args, guard, modules)


def _resume(args: argparse.Namespace, guard) -> int:
    if args.scene or args.backend or args.overwrite or args.out:
        given = [f for f, v in (("SCENE", args.scene), ("--backend", args.backend),
                                ("--overwrite", args.overwrite), ("--out", args.out)) if v]
        raise CliError(EXIT_INPUT, f"--resume takes the run directory, --t-end and --set of the output "
                                   f"cadence only, not {', '.join(given)}")
    d = Path(args.resume)
    if not d.exists():
        raise CliError(EXIT_INPUT, f"--resume {d}: no such directory")
    file = d / "checkpoint.npz" if d.is_dir() else d
    if not file.is_file():
        raise CliError(EXIT_INPUT, f"--resume {d}: holds no checkpoint.npz to resume from (was the run "
                                   "started there?)")
    from ..storage import CheckpointError
    from .clock import TIME_TOLERANCE
    from .collective import agree, read_checkpoint_on_root, world_decomposition

    parallel = world_decomposition()
    header, parts = read_checkpoint_on_root(file, parallel)  # the arrays on the root only
    scene = _resume_scene(args, file, header)
    t = float(header["t"])
    if t >= scene.time.t_end * (1 - TIME_TOLERANCE):
        if args.t_end is not None and args.t_end < t * (1 - TIME_TOLERANCE):
            raise CheckpointError(f"--t-end {args.t_end!r} is before the run's t = {t!r}: a resumed run only "
                                  "goes on")
        print(f"nothing to do: the run in {file.parent} is at t = {t:.6g} = time.t_end; give --t-end T (T > "
              f"{t:.6g}) to extend it", file=sys.stderr)
        return EXIT_OK
    modules, pending, notice = _compile_notice(scene)
    agree(parallel, lambda: _memory_check(scene, args, compiling=bool(pending)), (CliError,))
    from .simulation import Simulation

    if notice:
        print(notice, file=sys.stderr, flush=True)
    sim = Simulation._from_parts(file, header, parts, scene=scene, quiet=args.quiet)
    return _finish_run(sim, args, guard, modules)


def _check_writable(out: Path) -> None:
    """Refuse an ``--out`` whose nearest existing folder cannot be written (before start-up)."""
    probe = out if out.exists() else next((p for p in out.parents if p.exists()), Path("."))
    if not os.access(probe, os.W_OK | os.X_OK):
        try:
            read_only = bool(os.statvfs(probe).f_flag & getattr(os, "ST_RDONLY", 1))
        except OSError:
            read_only = False
        code = errno.EROFS if read_only else errno.EACCES
        raise OSError(code, os.strerror(code), str(probe))


def _finish_run(sim, args, guard, modules) -> int:
    from . import compilation

    state = {"first": True}

    def on_step(s) -> None:
        if state["first"]:  # the kernels the run needs are compiled and cached by now
            state["first"] = False
            compilation.mark_compiled(modules)

    # Start-up is over: from here a signal finishes the step under way (the first one
    # included, where a first run compiles the kernels) and checkpoints; the run
    # directory is written (or, with --overwrite, cleared) only from here on.
    guard.defer()
    try:
        result = sim.run(stop=guard, on_step=on_step)
    except OSError as exc:
        raise _write_failure(exc, sim) from None
    except MemoryError:
        raise CliError(EXIT_MEMORY, f"out of memory at step {sim.state.step} (t = {sim.state.t:.6g}); "
                                    f"{_kept(sim)}; resume on a machine with more memory") from None
    s = result.summary
    if result.status in ("blew-up", "step-collapsed"):
        _error(s["blow_up"]["message"])
        kept = "its checkpoint is the state it stopped at" if result.status == "step-collapsed" else \
            "everything up to the last good output"
        print(f"the run directory {result.run_dir} keeps {kept}", file=sys.stderr)
        return EXIT_UNSTABLE
    if result.status == "interrupted":
        from .signals import exit_code, signal_name

        signum = result.signal if result.signal is not None else 2
        print(f"stopped by {signal_name(signum)} at step {result.steps} (t = {result.t:.6g}); checkpoint "
              f"written. Continue with: eulerian-vesicle run --resume {result.run_dir}", file=sys.stderr)
        return exit_code(signum)
    if not args.quiet:
        _print_summary(result)
    return EXIT_OK


def _kept(sim) -> str:
    step = getattr(sim, "_checkpointed_step", None)
    if sim.run_dir is None:
        return "nothing was written"
    if step is None:
        return f"the run directory {sim.run_dir} holds no checkpoint yet"
    return f"the run directory {sim.run_dir} keeps everything up to its checkpoint at step {step}"


def _write_failure(exc: OSError, sim=None) -> CliError:
    reasons = {errno.ENOSPC: "the file system is full", errno.EROFS: "the file system is read-only",
               errno.EACCES: "permission denied", errno.EPERM: "operation not permitted",
               errno.EDQUOT: "the disk quota is exceeded",
               errno.ENOTDIR: "a part of the path is not a directory",
               errno.EISDIR: "it is a directory", errno.ENAMETOOLONG: "the name is too long",
               errno.EIO: "an input/output error of the device", errno.EEXIST: "it exists"}
    what = exc.filename or "a file"
    reason = reasons.get(exc.errno, exc.strerror or str(exc))
    tail = ""
    if sim is not None:
        tail = (f"; {_kept(sim)}; free the space (or fix the permissions) and continue with "
                f"--resume {sim.run_dir}")
    return CliError(EXIT_WRITE, f"cannot write {what}: {reason}{tail}")


def _print_summary(result) -> None:
    s = result.summary
    fin = s["final"]
    print(f"{s['scene']} ({s['backend']}, {s['fluid']}, {'x'.join(map(str, s['grid']))}): {s['steps']} "
          f"steps to t = {s['t']:.6g} in {s['wall_time_s']:.1f} s, peak memory "
          f"{s['peak_memory_bytes'] / 2**20:.0f} MiB "
          f"(estimated {s.get('memory_estimate_bytes', 0) / 2**20:.0f} MiB)")
    keys = ("kinetic_energy", "interface_energy", "area", "volume", "mesh_bending_energy",
            "euler_characteristic")
    print("final: " + ", ".join(f"{k} = {fin[k]:.6g}" if isinstance(fin.get(k), float) else f"{k} = {fin[k]}"
                                for k in keys if k in fin))
    csv_max, all_max = s.get("max_abs_ledger_residual_csv"), s.get("max_abs_ledger_residual")
    if csv_max is not None:
        line = f"max |ledger_residual| over diagnostics.csv = {csv_max:.3e}"
        if all_max is not None and all_max > csv_max:
            line += f" (over every step, the unlisted ones included: {all_max:.3e})"
    else:
        line = "ledger_residual: no output after step 0"
    print(f"{line}; topology events: {len(s['events'])}")
    print(f"run directory: {result.run_dir}")


# -- the parser ----------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse, with usage errors as exit 1 (argparse's 2 is the code of an unstable run)."""

    def error(self, message: str):  # noqa: D102
        self.print_usage(sys.stderr)
        raise CliError(EXIT_INPUT, f"{self.prog}: {message}")


def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    return v


def _parser() -> argparse.ArgumentParser:
    from .._version import __version__
    from ..model.backend import BACKENDS  # the registry: its names, no backend imported

    parser = _Parser(prog="eulerian-vesicle", description=__doc__.splitlines()[0], epilog=_EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"eulerian-vesicle {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("info", help="versions, FFT threads and plans, available memory")
    p.set_defaults(func=_info)
    p = sub.add_parser("scenes", help="list the shipped scenes")
    p.set_defaults(func=_scenes)
    p = sub.add_parser("run", help="run a scene (or resume or extend a run)", epilog=_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", nargs="?", help="a scene file or the name of a shipped scene")
    p.add_argument("--backend", choices=[*BACKENDS, "none"], help="swap the interface model")
    p.add_argument("--out", help="run directory (default runs/<scene>-<backend>); must be new or empty")
    p.add_argument("--overwrite", action="store_true",
                   help="clear an existing run directory first (only a run's files; anything else is "
                        "refused)")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scene key (TOML value syntax), repeatable; with --resume only "
                        "time.t_end, time.output_interval, time.dt_min and output.*")
    p.add_argument("--t-end", type=_float, metavar="T",
                   help="the end time (the same as --set time.t_end=T); with --resume, extends a finished "
                        "run")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.add_argument("--dry-run", action="store_true",
                   help="print the resolved scene, the memory estimate, the step bound and the estimated "
                        "number of steps; write nothing")
    p.add_argument("--ignore-memory-check", action="store_true",
                   help="run even if the memory estimate exceeds the available memory")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    p.set_defaults(func=_run)
    p = sub.add_parser("plot", help="draw the standard figures of a run directory as PNG")
    p.add_argument("run_dir")
    p.add_argument("--times", type=float, nargs="*",
                   help="times of the surface renderings (default: 4 spread over the run)")
    p.set_defaults(func=_plot)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``eulerian-vesicle`` console script; returns the exit code.

    Under an MPI launcher (``mpirun -n P``, :mod:`.parallel`) every process runs this
    and rank 0 alone speaks; an error that only some processes meet ends the whole job
    (``MPI_Abort`` with the error's exit code), since the others would wait for them.
    """
    from .parallel import launched_under_mpi

    if not launched_under_mpi():
        return _main(argv)
    import io
    import time

    from .parallel import world

    try:
        comm = world()
    except ImportError as exc:
        _error(str(exc))
        return EXIT_INPUT
    root = comm.Get_rank() == 0
    if not root:  # the root speaks for the job
        sys.stdout = sys.stderr = io.StringIO()
    code = _main(argv)
    # Every process ends here.  One that met an error the others did not (a failure of
    # its own) would leave them waiting in a collective: if the others do not arrive
    # within PARALLEL_END_TIMEOUT seconds, the job is aborted with this process's code.
    done = comm.Ibarrier()
    started = time.monotonic()
    while not done.Test():
        if time.monotonic() - started > PARALLEL_END_TIMEOUT:  # pragma: no cover - a failure of one process
            if not root:
                sys.__stderr__.write(f"rank {comm.Get_rank()}: {sys.stderr.getvalue()}")
            comm.Abort(code or EXIT_INTERNAL)
        time.sleep(0.01)
    return code


#: Seconds the processes of a parallel job wait for each other at its end before the
#: one that has arrived aborts the job (it met an error alone; the others are stuck).
PARALLEL_END_TIMEOUT = 10.0


def _main(argv: list[str] | None = None) -> int:
    """Run one command (:func:`main` without the parallel job's handling)."""
    from .signals import Interrupted, SignalGuard, exit_code, signal_name

    args = None
    with SignalGuard() as guard:
        try:
            try:
                args = _parser().parse_args(argv)
            except SystemExit as exc:  # --help, --version
                return exc.code if isinstance(exc.code, int) else EXIT_OK
            return int(args.func(args, guard))
        except Interrupted as exc:
            if args is not None and args.command == "run":
                print(f"interrupted by {signal_name(exc.signum)} during start-up: nothing was run and no "
                      "file was written", file=sys.stderr)
            else:
                print(f"interrupted by {signal_name(exc.signum)}", file=sys.stderr)
            return exit_code(exc.signum)
        except KeyboardInterrupt:
            print("interrupted during start-up: nothing was run", file=sys.stderr)
            return EXIT_SIGINT
        except CliError as exc:
            _error(str(exc))
            return exc.code
        except Exception as exc:  # noqa: BLE001 - classified below; only a bug keeps its traceback
            code, message = _classify(exc)
            if code == EXIT_INTERNAL:
                import traceback

                traceback.print_exc()
                _error(f"internal error ({type(exc).__name__}: {exc}); this is a bug: please report it with "
                       "the traceback above")
            else:
                _error(message)
            return code


def _classify(exc: BaseException) -> tuple[int, str]:
    """Return ``(exit code, message)`` of an exception that left a command."""
    from ..model.backend import BackendConfigError
    from ..numerics.decomposition import DecompositionError
    from ..storage import CheckpointError, RunFileError
    from .rundir import RunDirectoryError
    from .scene import SceneError

    if isinstance(exc, MemoryError):
        return EXIT_MEMORY, f"out of memory ({exc or 'an allocation failed'}) while starting the run; " \
                            "nothing was written; see eulerian-vesicle run --dry-run for the estimate"
    if isinstance(exc, RunDirectoryError):
        return EXIT_RUN_DIR, str(exc)
    if isinstance(exc, (SceneError, BackendConfigError, CheckpointError, RunFileError, DecompositionError)):
        return EXIT_INPUT, str(exc)
    if isinstance(exc, FileNotFoundError):
        return EXIT_INPUT, str(exc)
    if isinstance(exc, OSError):
        failure = _write_failure(exc)
        return failure.code, str(failure)
    return EXIT_INTERNAL, str(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
