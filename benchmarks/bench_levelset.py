"""The level-set step against its FFT floor and against the phase field, and its stable step.

``--cost`` (default), per size, each size in a fresh subprocess:

* the paper's scene (``disc_in_jet_outflow``: the disc in the jet, penalties, the outflow
  zone, ν = 0.1) and a relaxation (``ellipsoid_relaxation`` with ``fluid.model =
  "navier-stokes"``, ν = 1, both multipliers), each run through
  :class:`~eulerian_vesicle.model.coupling.Coupling` with the level set's defaults
  (reinitialization on, so its cost is amortized over the steps timed) and with the
  phase field's, at half the coupled step bound;
* per run: seconds per step (median of ``--repeats`` blocks), the FFTs a step does and
  the time they take *inside the step* (a wrapping transform counts and times every
  call), the ratio step ÷ (FFT count × in-step FFT time), the same for the level set's
  own part (``advance`` and ``force`` alone), and how many steps reinitialized;
* the level-set step ÷ the phase-field step, beside the ratio of their FFT counts (what
  the FFTs alone imply).

``--stability``: the largest stable fixed step of the relaxation (ν = 1, both
multipliers — or none with ``--free`` — from rest, 300 steps; unstable = a non-finite field, a kinetic energy
above 1 or a bending energy 10 % above its start) by bisection, with and without the
bending stabilization, and the exponent ``p`` of ``Δt_max ∝ h^p`` between sizes; beside
it the backend's own bound ``max_stable_dt`` at the start.

``--bounds``: the paper's scene to its end at the coupled step bound, counting the bound
that sets each step (the level set's split into its advective and its bending part).

``--scheme etd3`` / ``etdrk4`` (any mode): every run in the Jacobi step at CFL 0.2, or in
the coupled ETDRK4 step at CFL 0.8 (the phase field with its ETD2 scheme); without it
each backend runs as the scene has it (the paper's scene runs the level set in the
coupled ETDRK4 step, ``[time.levelset]``).

Usage::

    python benchmarks/bench_levelset.py [--sizes 32 64] [--repeats 3] [--threads N] [--scheme etdrk4]
    python benchmarks/bench_levelset.py --stability [--sizes 32 64] [--free] [--scheme etdrk4]
        [--bracket NONE_LO NONE_HI SMEREKA_LO SMEREKA_HI]
    python benchmarks/bench_levelset.py --bounds [--sizes 64] [--scheme etdrk4]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _driver import TimingTransform, machine_line, measure_in_subprocess  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

#: The stability criterion of ``--stability``: steps run, and what counts as a blow-up.
STABILITY_STEPS = 300
STABILITY_MAX_KINETIC = 1.0
STABILITY_MAX_ENERGY_RISE = 0.1
#: Bisections after ``--bracket`` (a bracket of width 2 → 2^(1/4) = 1.19: the stable step
#: to ±10 %, at 4–5 runs a stabilization instead of ~10; for 128³, where a run is minutes).
BRACKET_BISECTIONS = 2


def _assemble(scene_name: str, backend: str, n: int, threads: int, effort: str, overrides=()):
    """Assemble a shipped scene at ``N = n`` with a timing transform; returns (assembly, transform)."""
    import eulerian_vesicle.run.assembly as assembly
    from eulerian_vesicle.numerics.fft import make_transform
    from eulerian_vesicle.run.scene import load_scene

    holder = {}

    def timed(*args, **kw):
        kw["threads"] = threads
        kw.setdefault("planner_effort", effort)
        holder["T"] = TimingTransform(make_transform(*args, **kw))
        return holder["T"]

    original = assembly.make_transform
    assembly.make_transform = timed
    try:
        sc = load_scene(scene_name, backend=backend, overrides=[f"grid.n={n}", *overrides])
        a = assembly.assemble(sc)
    finally:
        assembly.make_transform = original
    return a, holder["T"]


RELAXATION = (
    "ellipsoid_relaxation",
    ['fluid.model="navier-stokes"', "fluid.viscosity=1.0", 'flow.kind="zero"'],
)
PAPER = ("disc_in_jet_outflow", [])


def _scheme_overrides(backend: str) -> list[str]:
    """``--scheme`` for the cost runs: ``time.scheme``, and the phase field's staged ETD2 with ``etdrk4``."""
    scheme = os.environ.get("BENCH_LEVELSET_SCHEME")
    if not scheme:
        return []
    out = [f'time.scheme="{scheme}"']
    if scheme == "etdrk4" and backend == "phasefield":
        out.append('phasefield.scheme="etd2"')
    # each scheme at its own CFL (a common override replaces the scene's per-backend values)
    out.append("time.cfl=0.8" if scheme == "etdrk4" else "time.cfl=0.2")
    return out


def _time_run(scene, backend, n, repeats, threads, effort):
    a, T = _assemble(scene[0], backend, n, threads, effort, [*scene[1], *_scheme_overrides(backend)])
    c = a.coupling
    s = a.initial_state()
    if a.fluid_is_dynamic and getattr(s.fluid, "u", None) is not None and not np.any(s.fluid.u):
        pass
    dt = 0.5 * c.max_stable_dt(s, a.scene.time.cfl)
    if not math.isfinite(dt):
        dt = a.scene.time.dt or 1e-3
    for _ in range(4):  # plans, ETD coefficients, the history
        s, _ = c.step(s, dt)
    block = max(5, 2 * 5 * 32 // n)  # covers at least one scheduled reinitialization
    times, counts, fft_s, reinit = [], [], [], 0
    for _ in range(repeats):
        T.reset()
        t0 = time.perf_counter()
        for _ in range(block):
            s, _ = c.step(s, dt)
            reinit += bool(getattr(s.interface, "reinitialized", False))
        times.append((time.perf_counter() - t0) / block)
        counts.append(T.count / block)
        fft_s.append(T.seconds / max(T.count, 1))
    out = {
        "step_s": float(np.median(times)),
        "ffts": float(np.median(counts)),
        "fft_s": float(np.median(fft_s)),
        "reinitialized": reinit,
        "steps": repeats * block,
        "dt": dt,
    }
    out["ratio"] = out["step_s"] / (out["ffts"] * out["fft_s"])
    if backend == "levelset" and not c._staged:  # the Jacobi step's own interface part
        b = a.backend
        u = s.fluid.u
        it, ic, isec = [], [], []
        for _ in range(repeats):
            T.reset()
            t0 = time.perf_counter()
            b.force(s.interface)
            b.advance(s.interface, u, dt)
            it.append(time.perf_counter() - t0)
            ic.append(T.count)
            isec.append(T.seconds)
        k = int(np.argmin(it))
        out["interface_s"] = float(np.median(it))
        out["interface_ffts"] = int(ic[k])
        out["interface_ratio"] = float(np.median([t / s_ for t, s_ in zip(it, isec)]))
    return out


def measure(n: int, repeats: int, threads: int, effort: str) -> dict:
    """Time both scenes with both backends at ``N = n``."""
    res = {"N": n, "threads": threads}
    for label, scene in (("paper", PAPER), ("relaxation", RELAXATION)):
        for backend in ("levelset", "phasefield"):
            res[f"{label}_{backend}"] = _time_run(scene, backend, n, repeats, threads, effort)
    return res


def _free():
    """Return the overrides of ``--free`` (constraints off) and ``--scheme`` (the fluid's time scheme)."""
    out = []
    if os.environ.get("BENCH_LEVELSET_FREE"):
        out += ['membrane.area.constraint="off"', 'membrane.volume.constraint="off"']
    return out + _scheme_overrides("levelset")


def _backend_bound(a, s) -> float:
    """Return the backend's bending bound at ``s`` (no flow); the staged one in the ETDRK4 step."""
    b = a.backend
    bound = b.staged_max_stable_dt if a.coupling._staged else b.max_stable_dt
    return bound(s.interface, np.zeros((3, *a.grid.shape)))


def _stable(n, dt, stabilization, threads):
    a, _ = _assemble(
        RELAXATION[0],
        "levelset",
        n,
        threads,
        "FFTW_ESTIMATE",
        [*RELAXATION[1], *_free(), f'levelset.bending_stabilization="{stabilization}"'],
    )
    c = a.coupling
    s = a.initial_state()
    e0 = a.backend.energy(s.interface)["bending"]
    with np.errstate(all="ignore"):
        try:
            for _ in range(STABILITY_STEPS):
                s, rec = c.step(s, dt)
                ke = rec.kinetic_energy
                e = rec.interface_energy["bending"]
                if not (
                    math.isfinite(ke)
                    and ke < STABILITY_MAX_KINETIC
                    and e < (1 + STABILITY_MAX_ENERGY_RISE) * e0
                ):
                    return False
        except (FloatingPointError, ValueError, np.linalg.LinAlgError):
            return False
    return True


def stability(n: int, threads: int) -> dict:
    """Bisect the largest stable fixed step at ``N = n`` with and without the stabilization."""
    from levelset.backend import LevelSetBackend  # noqa: F401  (import errors early)

    out = {"N": n}
    for stab in ("none", "smereka"):
        a, _ = _assemble(
            RELAXATION[0],
            "levelset",
            n,
            threads,
            "FFTW_ESTIMATE",
            [*RELAXATION[1], *_free(), f'levelset.bending_stabilization="{stab}"'],
        )
        s = a.initial_state()
        bound = _backend_bound(a, s)
        bracket = json.loads(os.environ.get("BENCH_LEVELSET_BRACKET", "{}")).get(stab)
        if bracket:  # a bracket from smaller grids: check both ends, then fewer bisections
            lo, hi = bracket
            while not _stable(n, lo, stab, threads):
                lo, hi = lo / 2, lo
            while _stable(n, hi, stab, threads):
                lo, hi = hi, hi * 2
            bisections = BRACKET_BISECTIONS
        else:
            lo, hi = bound / 4, None
            while _stable(n, lo, stab, threads) is False:
                lo /= 2
            x = lo * 2
            while hi is None:
                if _stable(n, x, stab, threads):
                    lo, x = x, x * 2
                    if x > 64 * bound:
                        hi = x
                else:
                    hi = x
            bisections = 5
        for _ in range(bisections):
            mid = math.sqrt(lo * hi)
            if _stable(n, mid, stab, threads):
                lo = mid
            else:
                hi = mid
        out[stab] = {"dt_stable": lo, "dt_unstable": hi, "backend_bound": bound}
    return out


def active_bounds(n: int, threads: int) -> dict:
    """Run the paper's scene at ``N = n`` to its end at the bound; count the bound that sets each step.

    The level set's own bound is split into its advective part and its bending part.
    """
    from eulerian_vesicle.numerics.timestepping import advective_bound
    from levelset.backend import COURANT_FORM, STAGED_GAIN

    a, _ = _assemble(PAPER[0], "levelset", n, threads, "FFTW_ESTIMATE",
                     [*PAPER[1], *_scheme_overrides("levelset")])
    c, b, g = a.coupling, a.backend, a.grid
    cfl, t_end = a.scene.time.cfl, a.scene.time.t_end
    s = a.initial_state()
    counts: dict[str, int] = {}
    t0 = time.perf_counter()
    while s.t < t_end * (1 - 1e-12):
        bounds = c.step_bounds(s, cfl)
        which = min(bounds, key=bounds.get)
        if which == "backend":
            gain = STAGED_GAIN if c._staged else 1.0
            own = advective_bound(s.fluid.u, g.spacing, gain * b.cfl, form=COURANT_FORM)
            which = "level set: advection" if bounds["backend"] >= own * (1 - 1e-12) else "level set: bending"
        counts[which] = counts.get(which, 0) + 1
        s, _ = c.step(s, min(min(bounds.values()), t_end - s.t))
    return {"N": n, "staged": c._staged, "cfl": cfl, "steps": sum(counts.values()), "counts": counts,
            "wall_s": time.perf_counter() - t0}


def main() -> None:
    """Run each size in a subprocess and print the tables."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 64])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--effort", default="FFTW_MEASURE")
    p.add_argument("--stability", action="store_true")
    p.add_argument("--free", action="store_true", help="--stability with the constraints off")
    p.add_argument("--bracket", type=float, nargs=4,
                   metavar=("NONE_LO", "NONE_HI", "SMEREKA_LO", "SMEREKA_HI"),
                   help="--stability from these brackets of the stable step (extrapolated from smaller N)")
    p.add_argument("--scheme", default=None,
                   help="this time.scheme (e.g. etdrk4: the coupled ETDRK4 step; the phase field with ETD2)")
    p.add_argument("--bounds", action="store_true",
                   help="the paper's scene to its end at the bound: which bound sets each step")
    p.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    from eulerian_vesicle.numerics.fft import default_threads

    if args.one:
        threads = args.threads or default_threads(args.one**3)
        if os.environ.get("BENCH_LEVELSET_STABILITY"):
            print(json.dumps(stability(args.one, threads)))
        elif os.environ.get("BENCH_LEVELSET_BOUNDS"):
            print(json.dumps(active_bounds(args.one, threads)))
        else:
            print(json.dumps(measure(args.one, args.repeats, threads, args.effort)))
        return
    print(machine_line(args.threads, args.effort))
    if args.scheme:
        os.environ["BENCH_LEVELSET_SCHEME"] = args.scheme
    if args.bounds:
        os.environ["BENCH_LEVELSET_BOUNDS"] = "1"
        for n in args.sizes:
            r = measure_in_subprocess(__file__, n, 1, args.threads, args.effort)
            print(f"N = {r['N']}, {'staged ETDRK4' if r['staged'] else 'Jacobi'} step, CFL {r['cfl']}: "
                  f"{r['steps']} steps to the end ({r['wall_s']:.0f} s, no measurement); the bound that set "
                  "each: " + ", ".join(f"{k} {v}" for k, v in sorted(r["counts"].items())))
        return
    if args.stability:
        os.environ["BENCH_LEVELSET_STABILITY"] = "1"
        if args.free:
            os.environ["BENCH_LEVELSET_FREE"] = "1"
        if args.bracket:
            b = args.bracket
            os.environ["BENCH_LEVELSET_BRACKET"] = json.dumps({"none": b[:2], "smereka": b[2:]})
        rows = [measure_in_subprocess(__file__, n, 1, args.threads, args.effort) for n in args.sizes]
        print(f"{'N':>5} {'stabilization':>13} {'dt_stable':>10} {'dt_unstable':>11} {'max_stable_dt':>13} "
              f"{'ratio':>6}")
        for r in rows:
            for stab in ("none", "smereka"):
                q = r[stab]
                print(
                    f"{r['N']:>5} {stab:>13} {q['dt_stable']:>10.3g} {q['dt_unstable']:>11.3g} "
                    f"{q['backend_bound']:>13.3g} {q['dt_stable'] / q['backend_bound']:>6.2f}"
                )
        for stab in ("none", "smereka"):
            for r0, r1 in zip(rows, rows[1:]):
                p_ = math.log(r0[stab]["dt_stable"] / r1[stab]["dt_stable"]) / math.log(r1["N"] / r0["N"])
                print(f"exponent p (dt ∝ h^p), {stab}, N = {r0['N']}→{r1['N']}: {p_:.2f}")
        return
    print(
        f"{'N':>5} {'scene':>10} {'backend':>10} {'s/step':>9} {'FFTs':>6} {'s/FFT in step':>13} "
        f"{'ratio':>6} {'reinit':>7} {'iface ratio':>11}"
    )
    for n in args.sizes:
        r = measure_in_subprocess(__file__, n, args.repeats, args.threads, args.effort)
        for label in ("paper", "relaxation"):
            for backend in ("levelset", "phasefield"):
                q = r[f"{label}_{backend}"]
                extra = (
                    f"{q['interface_ratio']:>11.2f} ({q['interface_ffts']} FFTs)"
                    if "interface_ratio" in q
                    else ""
                )
                re = f"{q['reinitialized']}/{q['steps']}" if backend == "levelset" else ""
                print(
                    f"{n:>5} {label:>10} {backend:>10} {q['step_s']:>9.4g} {q['ffts']:>6.1f} "
                    f"{q['fft_s']:>13.3g} "
                    f"{q['ratio']:>6.2f} {re:>7} {extra}"
                )
            ls, pf = r[f"{label}_levelset"], r[f"{label}_phasefield"]
            print(
                f"{n:>5} {label:>10} level set ÷ phase field: step {ls['step_s'] / pf['step_s']:.2f}, "
                f"FFT counts {ls['ffts'] / pf['ffts']:.2f}; at half each one's bound, Δt "
                f"{ls['dt']:.3g} and {pf['dt']:.3g}: seconds per unit time "
                f"{(ls['step_s'] / ls['dt']) / (pf['step_s'] / pf['dt']):.2f}"
            )


if __name__ == "__main__":
    main()
