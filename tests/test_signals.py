"""Signals, sent to a real ``eulerian-vesicle run`` process at several moments, then resumed.

SIGINT, SIGTERM and SIGUSR1 each finish the current step, write a checkpoint and exit
with their own code (130, 143, 138); a second signal while that checkpoint is written
is ignored (the checkpoint is whole); a signal during start-up exits at once with the
signal's code and writes nothing.  Every interrupted run is resumed and must equal the
uninterrupted one bit for bit (``tests/test_resume.assert_same_run``).

The child process is the command line with test hooks (an environment variable
``EV_HOOK``): ``slow-startup`` makes the assembly take 3 s, ``slow-steps`` each step
0.3 s longer, ``slow-checkpoint`` each checkpoint write 1 s longer; each prints a marker
on stderr, so that the test sends its signal at a known moment.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import pytest

from eulerian_vesicle.run import Simulation
from eulerian_vesicle.run.cli import main
from eulerian_vesicle.run.scene import load_scene
from eulerian_vesicle.storage import load_checkpoint

from .test_resume import assert_same_run

WRAPPER = r'''
import os, sys, time
hooks = set(filter(None, os.environ.get("EV_HOOK", "").split(",")))

def say(msg):
    print(f"HOOK {msg}", file=sys.stderr, flush=True)

if "slow-startup" in hooks:
    from eulerian_vesicle.run import simulation
    real_assemble = simulation.assemble
    def assemble(scene):
        say("assembling")
        time.sleep(3)
        return real_assemble(scene)
    simulation.assemble = assemble
if "slow-steps" in hooks:
    from eulerian_vesicle.model import coupling
    real_step = coupling.Coupling.step
    def step(self, state, dt, t_new=None):
        out = real_step(self, state, dt, t_new)
        say(f"step {state.step}")
        time.sleep(0.3)
        return out
    coupling.Coupling.step = step
if "slow-checkpoint" in hooks:
    from eulerian_vesicle.run import checkpoint
    real_save = checkpoint.save_checkpoint
    def save(path, header, arrays):
        say(f"checkpoint-start {header['step']}")
        time.sleep(1.0)
        real_save(path, header, arrays)
        say(f"checkpoint-end {header['step']}")
    checkpoint.save_checkpoint = save
from eulerian_vesicle.run.cli import main
sys.exit(main(sys.argv[1:]))
'''

SCENES = {
    "phasefield": (
        "sphere_at_rest",
        ["grid.n=16", "numerics.planner=FFTW_ESTIMATE", "time.t_end=0.2", "time.output_interval=0.02",
         "output.checkpoint_every=1"],
    ),
    "levelset": (
        "sphere_at_rest",
        ["grid.n=16", "numerics.planner=FFTW_ESTIMATE", 'backend.name="levelset"', "time.t_end=0.1",
         "time.output_interval=0.02", "output.checkpoint_every=1"],
    ),
}
CODES = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGUSR1: 138}


class Child:
    """A command-line run in a subprocess whose stderr lines are collected as they come."""

    def __init__(self, tmp: Path, argv, hooks=()):
        wrapper = tmp / "wrapper.py"
        wrapper.write_text(WRAPPER)
        env = {**os.environ, "EV_HOOK": ",".join(hooks), "OPENBLAS_NUM_THREADS": "1"}
        self.proc = subprocess.Popen([sys.executable, str(wrapper), *map(str, argv)], stderr=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, text=True, env=env)
        self.lines: list[str] = []
        self._q: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stderr:
            self._q.put(line.rstrip("\n"))
        self._q.put(None)

    def wait_for(self, text: str, count: int = 1, timeout: float = 120) -> None:
        """Block until ``count`` lines containing ``text`` have been seen."""
        deadline = time.monotonic() + timeout
        while sum(text in ln for ln in self.lines) < count:
            try:
                line = self._q.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(
                    f"no {text!r} within {timeout} s; stderr:\n" + "\n".join(self.lines)
                ) from None
            if line is None:
                raise AssertionError(f"the process ended before {text!r}; stderr:\n" + "\n".join(self.lines))
            self.lines.append(line)

    def signal(self, sig) -> None:
        self.proc.send_signal(sig)

    def finish(self, timeout: float = 120) -> tuple[int, str]:
        rc = self.proc.wait(timeout=timeout)
        while True:
            try:
                line = self._q.get(timeout=5)
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
        self.proc.stderr.close()
        return rc, "\n".join(self.lines)


def _argv(backend, out):
    scene, overrides = SCENES[backend]
    return ["run", scene, "--quiet", "--out", out, *sum((["--set", o] for o in overrides), [])]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    cache = {}

    def get(backend):
        if backend not in cache:
            scene, overrides = SCENES[backend]
            d = tmp_path_factory.mktemp(f"ref-{backend}") / "run"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = load_scene(scene, overrides=overrides)
            assert Simulation(s, d, quiet=True).run().status == "completed"
            cache[backend] = d
        return cache[backend]

    return get


def _check_stopped(rc, err, sig, out: Path):
    assert rc == CODES[sig], err
    assert "Traceback" not in err, err
    name = signal.Signals(sig).name
    assert f"{name} received" in err and f"stopped by {name}" in err and "--resume" in err, err
    header, _ = load_checkpoint(out / "checkpoint.npz")  # whole and readable
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["signal"] == name
    assert header["step"] == summary["steps"]
    return header["step"]


def _resume_and_compare(out: Path, reference: Path):
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert_same_run(reference, out)


def _mid_step(sig, backend, tmp_path, reference):
    out = tmp_path / "run"
    child = Child(tmp_path, _argv(backend, out), hooks=["slow-steps"])
    child.wait_for("HOOK step 3")
    child.signal(sig)
    rc, err = child.finish()
    step = _check_stopped(rc, err, sig, out)
    assert step >= 4  # the step under way was finished
    _resume_and_compare(out, reference(backend))


def _during_checkpoint(sig, backend, tmp_path, reference):
    """Send signals during checkpoint writes: the writes complete, the later signals are ignored.

    The first signal while a checkpoint is written, a second in the same write, a third in the
    stop checkpoint: the writes complete, the later signals are ignored.
    """
    out = tmp_path / "run"
    child = Child(tmp_path, _argv(backend, out), hooks=["slow-checkpoint"])
    child.wait_for("HOOK checkpoint-start", count=2)  # the one before the step from step 2
    child.signal(sig)
    time.sleep(0.3)
    child.signal(signal.SIGINT)
    child.wait_for("HOOK checkpoint-start", count=3)  # the stop's own checkpoint
    time.sleep(0.3)
    child.signal(signal.SIGTERM)
    rc, err = child.finish()
    _check_stopped(rc, err, sig, out)
    assert err.count("ignored: the checkpoint is being written") == 2, err
    assert err.count("HOOK checkpoint-end") == 3
    _resume_and_compare(out, reference(backend))


def _during_startup(sig, backend, tmp_path):
    out = tmp_path / "run"
    child = Child(tmp_path, _argv(backend, out), hooks=["slow-startup"])
    child.wait_for("HOOK assembling")
    child.signal(sig)
    rc, err = child.finish()
    assert rc == CODES[sig], err
    assert "Traceback" not in err and "during start-up" in err and "no file was written" in err, err
    assert not out.exists()


# --- the default run: one of each ---------------------------------------------------------------------------
def test_sigterm_mid_step_checkpoints_and_resumes(tmp_path, reference):
    _mid_step(signal.SIGTERM, "phasefield", tmp_path, reference)


def test_a_second_signal_during_the_checkpoint_cannot_corrupt_it(tmp_path, reference):
    _during_checkpoint(signal.SIGINT, "phasefield", tmp_path, reference)


def test_sigusr1_mid_step(tmp_path, reference):
    _mid_step(signal.SIGUSR1, "levelset", tmp_path, reference)


def test_a_signal_during_start_up_exits_cleanly(tmp_path):
    _during_startup(signal.SIGINT, "phasefield", tmp_path)


# --- the matrix ---------------------------------------------------------------------------------------------
SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGUSR1]


@pytest.mark.slow
@pytest.mark.parametrize("backend", list(SCENES))
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_signal_matrix_mid_step(sig, backend, tmp_path, reference):
    _mid_step(sig, backend, tmp_path, reference)


@pytest.mark.slow
@pytest.mark.parametrize("backend", list(SCENES))
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_signal_matrix_during_checkpoint(sig, backend, tmp_path, reference):
    _during_checkpoint(sig, backend, tmp_path, reference)


@pytest.mark.slow
@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_signal_matrix_during_start_up(sig, tmp_path):
    _during_startup(sig, "levelset", tmp_path)


@pytest.mark.slow
def test_sigkill_at_random_moments_leaves_a_resumable_run(tmp_path, reference):
    """A ``kill -9`` (no handler can run) at several moments leaves a run that ``--resume`` completes.

    kill -9 (no handler can run) at several moments: the files are whole (atomic writes), and
    --resume completes the run to the same result.
    """
    out = tmp_path / "run"
    for delay in (2.5, 3.5, 5.0):
        child = Child(tmp_path, _argv("phasefield", out) if not out.exists() else
                      ["run", "--resume", out, "--quiet"], hooks=["slow-steps"])
        time.sleep(delay)
        child.signal(signal.SIGKILL)
        child.finish()
        if (out / "checkpoint.npz").exists():
            load_checkpoint(out / "checkpoint.npz")
    if not (out / "checkpoint.npz").exists():
        pytest.skip("killed before the first checkpoint every time")
    _resume_and_compare(out, reference("phasefield"))
