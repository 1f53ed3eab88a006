"""The parallel path's step against the threaded serial step, and a model of larger runs.

    python benchmarks/bench_parallel.py --sizes 128 256 --procs 1 2 [--repeats 5] [--threads 2]
    python benchmarks/bench_parallel.py --model [--cores-per-node 64] [--bandwidth 12.5e9]

For each size the serial step on ``--threads`` FFT threads (a plain process) and the
parallel step on ``P`` processes of one thread each (``mpiexec -n P``, the run's own
assembly: mpi4py-fft's slab transform): the fluid alone (Taylor–Green, Navier–Stokes
ETD3) and the coupled phase-field step of the paper's scene (``disc_in_jet_outflow``).
Medians of ``--repeats`` steps after two warm-up steps; in parallel every step starts and
ends at a barrier and counts the slowest process.  Also per step: the FFTs' share
(the transform timed inside the step), the number of global reductions
(``MPI_Allreduce``), and the gather of one indicator to the root for the ruler (seconds,
and the root's extra memory, measured).

``--model`` prints the step time predicted for 512³–2048³ on ``K`` nodes from the
measured serial rates and a network bandwidth (``benchmarks/README.md`` states the
model and its assumptions).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from _driver import machine_line  # noqa: E402

SCENES = {"fluid": ("taylor_green", None), "coupled": ("disc_in_jet_outflow", "phasefield")}


def _assembly(kind: str, n: int, threads: int):
    from eulerian_vesicle.run.assembly import assemble
    from eulerian_vesicle.run.scene import load_scene

    scene_name, backend = SCENES[kind]
    overrides = [f"grid.n={n}", f"numerics.threads={threads}", "numerics.planner=FFTW_MEASURE"]
    return assemble(load_scene(scene_name, overrides=overrides, backend=backend))


class _Counting:
    """Counts the decomposition's reductions and times the transform inside a step."""

    def __init__(self, decomposition, transform) -> None:
        self.reductions = 0
        self.fft_seconds = 0.0
        self.ffts = 0
        self._depth = 0
        original = decomposition._allreduce

        def counted(value, op):
            self.reductions += 1
            return original(value, op)

        if decomposition.distributed:
            object.__setattr__(decomposition, "_allreduce", counted)
        for name in ("forward", "backward"):
            method = getattr(transform, name)

            def timed(*a, _method=method, **k):
                if self._depth:  # a batch the transform loops over itself: counted by the outer call
                    return _method(*a, **k)
                self._depth += 1
                t0 = time.perf_counter()
                try:
                    out = _method(*a, **k)
                finally:
                    self._depth -= 1
                self.fft_seconds += time.perf_counter() - t0
                batch = a[0].ndim - 3
                self.ffts += int(np.prod(a[0].shape[:batch])) if batch > 0 else 1
                return out

            setattr(transform, name, timed)


def _barrier(comm) -> None:
    if comm is not None:
        comm.Barrier()


def measure_one(n: int, repeats: int, threads: int) -> dict:
    """Time the fluid and the coupled step of this process's run (serial or one rank of P)."""
    from eulerian_vesicle.run.clock import TimeController
    from eulerian_vesicle.run.parallel import world

    comm = world()
    out = {"n": n, "procs": 1 if comm is None else comm.Get_size(), "threads": threads}
    for kind in SCENES:
        a = _assembly(kind, n, threads)
        d = a.grid.decomposition
        state = a.initial_state()
        dt, _ = TimeController(a.scene.time).next_step(state, a.coupling, None)  # the scene's own step
        counter = _Counting(d, a.transform)
        times, ffts, reductions, fft_s = [], [], [], []
        for i in range(repeats + 2):
            counter.reductions, counter.ffts, counter.fft_seconds = 0, 0, 0.0
            _barrier(comm)
            t0 = time.perf_counter()
            state, _ = a.coupling.step(state, dt, state.t + dt)
            elapsed = time.perf_counter() - t0
            _barrier(comm)
            if comm is not None:  # the slowest process sets the step
                elapsed = d.max(elapsed)
            if i >= 2:
                times.append(elapsed)
                ffts.append(counter.ffts)
                reductions.append(counter.reductions)
                fft_s.append(d.max(counter.fft_seconds))
        out[kind] = {"s_per_step": float(np.median(times)), "ffts": int(np.median(ffts)),
                     "fft_share": float(np.median(fft_s) / np.median(times)),
                     "reductions": int(np.median(reductions))}
        if kind == "coupled":
            out["gather"] = _gather_cost(a, state, comm)
        del a, state
    return out


def _gather_cost(a, state, comm) -> dict:
    """Seconds to gather one indicator to the root, and the root's peak memory growth for it (MB)."""
    from eulerian_vesicle.run.collective import gather_field

    local = np.ascontiguousarray(a.backend.indicator(state.interface))
    if comm is None:
        return {"seconds": 0.0, "root_mb": 0.0, "array_mb": 0.0}
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    times = []
    for _ in range(3):
        _barrier(comm)
        t0 = time.perf_counter()
        full = gather_field(local, a.grid)
        _barrier(comm)
        times.append(time.perf_counter() - t0)
        del full
    grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024.0
    return {"seconds": float(np.median(times)), "root_mb": float(grown),
            "array_mb": float(np.prod(a.grid.shape) * 8 / 2**20)}


def _run_one(n: int, procs: int | None, repeats: int, threads: int) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, __file__, "--one", str(n), "--repeats", str(repeats), "--threads", str(threads)]
    if procs is None:
        env["EULERIAN_VESICLE_MPI"] = "0"
    else:
        mpiexec = os.path.join(os.path.dirname(sys.executable), "mpiexec")
        cmd = [mpiexec if os.path.exists(mpiexec) else "mpiexec", "-n", str(procs), *cmd]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _fields(kind: str) -> float:
    """Return the run's memory estimate in ``N³`` float64 fields (``eulerian_vesicle/run/memory.py``)."""
    from eulerian_vesicle.run.memory import estimate
    from eulerian_vesicle.run.scene import load_scene

    scene_name, backend = SCENES[kind]
    return estimate(load_scene(scene_name, backend=backend)).fields


def model(cores_per_node: int, bandwidth: float, serial: dict) -> None:
    """Print the modelled step time at 512³–2048³ on K nodes (benchmarks/README.md)."""
    n0 = serial["n"]
    for kind in SCENES:
        m = serial[kind]
        fields = _fields(kind)
        t_fft = m["s_per_step"] * m["fft_share"] / m["ffts"]  # one serial FFT at n0 on the measuring machine
        rest = m["s_per_step"] * (1 - m["fft_share"])  # the step's passes at n0
        print(f"\n{kind}: {m['ffts']} FFTs a step; measured at {n0}^3 on one process: one FFT {t_fft:.3g} s, "
              f"the passes {rest:.3g} s")
        print(f"memory: {fields:g} fields of 8 N^3 bytes (the run's estimate), spread over the nodes")
        print("| N | K nodes | memory/node [GB] | FFT compute [s] | all-to-all [s] | passes [s] | step [s] |")
        print("|---:|---:|---:|---:|---:|---:|---:|")
        for n in (512, 1024, 2048):
            work = (n / n0) ** 3 * math.log2(n**3) / math.log2(n0**3)
            for k in (1, 2, 4, 8, 16, 32):
                cores = k * cores_per_node
                if cores > n:  # a slab needs a plane per process
                    continue
                compute = m["ffts"] * t_fft * work / cores
                exchange = m["ffts"] * (16.0 * n**3 / 2) * (1 - 1 / k) / (k * bandwidth)
                passes = rest * (n / n0) ** 3 / cores
                memory = fields * 8.0 * n**3 / k / 1e9
                print(f"| {n} | {k} | {memory:.3g} | {compute:.3g} | {exchange:.3g} | {passes:.3g} | "
                      f"{compute + exchange + passes:.3g} |")


def main() -> None:
    """Measure the sizes and process counts asked for, or print the model (``--model``)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[128])
    ap.add_argument("--procs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2, help="FFT threads of the serial step")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--model", action="store_true")
    ap.add_argument("--model-from", help="a JSON line of a serial --one run (default: measure 128^3)")
    ap.add_argument("--cores-per-node", type=int, default=64)
    ap.add_argument("--bandwidth", type=float, default=12.5e9, help="bytes/s per node (100 Gb/s)")
    args = ap.parse_args()
    if args.one is not None:
        result = measure_one(args.one, args.repeats, args.threads)
        from eulerian_vesicle.run.parallel import world

        comm = world()
        if comm is None or comm.Get_rank() == 0:
            print(json.dumps(result))
        return
    if args.model:
        serial = json.loads(args.model_from) if args.model_from else _run_one(128, None, args.repeats, 1)
        model(args.cores_per_node, args.bandwidth, serial)
        return
    print(machine_line(args.threads, "FFTW_MEASURE"))
    print("| N | run | fluid s/step | FFTs | FFT share | reductions | coupled s/step | FFTs | FFT share | "
          "reductions | gather s | gathered MB | root peak growth MB |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        runs = [("serial, %d threads" % args.threads, None, args.threads)]
        runs += [(f"P = {p}", p, 1) for p in args.procs]
        for label, procs, threads in runs:
            r = _run_one(n, procs, args.repeats, threads)
            f, c, g = r["fluid"], r["coupled"], r.get("gather", {})
            print(f"| {n} | {label} | {f['s_per_step']:.4g} | {f['ffts']} | {f['fft_share']:.2f} | "
                  f"{f['reductions']} | {c['s_per_step']:.4g} | {c['ffts']} | {c['fft_share']:.2f} | "
                  f"{c['reductions']} | {g.get('seconds', 0):.3g} | {g.get('array_mb', 0):.0f} | "
                  f"{g.get('root_mb', 0):.0f} |", flush=True)


if __name__ == "__main__":
    main()
