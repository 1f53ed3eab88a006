"""What every benchmark script shares: one subprocess per grid size and the machine line.

One subprocess per grid size, so that peak memory belongs to that size alone, and the machine
line printed above each table.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

import numpy as np


def machine_line(threads: int | None, effort: str) -> str:
    return (f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.system()}, "
            f"python {platform.python_version()}, numpy {np.__version__}, "
            f"FFT threads {threads or 'default per size'}, planner {effort}")


def measure_in_subprocess(script: str, n: int, repeats: int, threads: int | None, effort: str) -> dict:
    """Run ``script --one n`` in a fresh interpreter and return the JSON it prints last."""
    extra = ["--threads", str(threads)] if threads else []
    proc = subprocess.run(
        [sys.executable, script, "--one", str(n), "--repeats", str(repeats), *extra, "--effort", effort],
        check=True, capture_output=True, text=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def planned_fft_times(transform, repeats: int) -> tuple[float, float]:
    """Return the median seconds of one planned scalar forward and one backward FFT.

    Aligned arrays, the backward allowed to destroy its input and unnormalized, as a step
    uses it: the step folds ``1/N`` into its own passes.
    """
    import time

    a = transform.empty_real()
    a[...] = np.random.default_rng(0).standard_normal(a.shape)
    a_hat = transform.empty_spectral()
    tf, tb = [], []
    for _ in range(max(repeats, 21)):
        t0 = time.perf_counter()
        transform.forward(a, out=a_hat)
        tf.append(time.perf_counter() - t0)
        b = a_hat.copy()
        t0 = time.perf_counter()
        transform.backward(b, out=a, overwrite_input=True, normalized=False)
        tb.append(time.perf_counter() - t0)
    return float(np.median(tf)), float(np.median(tb))


class TimingTransform:
    """Wraps a transform; counts scalar FFTs (a vector of 3 counts 3) and times them."""

    def __init__(self, inner):
        self.inner = inner
        self.count = 0
        self.seconds = 0.0
        self.real_shape, self.spectral_shape, self.threads = (
            inner.real_shape,
            inner.spectral_shape,
            inner.threads,
        )

    def reset(self):
        """Zero the counters."""
        self.count, self.seconds = 0, 0.0

    def _tally(self, a):
        self.count += int(np.prod(a.shape[: a.ndim - len(self.real_shape)]))

    def forward(self, a, out=None):
        """Count, time, forward-transform."""
        self._tally(a)
        t0 = time.perf_counter()
        r = self.inner.forward(a, out)
        self.seconds += time.perf_counter() - t0
        return r

    def backward(self, a_hat, out=None, overwrite_input=False, normalized=True):
        """Count, time, backward-transform."""
        self._tally(a_hat)
        t0 = time.perf_counter()
        r = self.inner.backward(a_hat, out, overwrite_input, normalized)
        self.seconds += time.perf_counter() - t0
        return r

    def empty_real(self, batch=()):
        """Delegate (no FFT)."""
        return self.inner.empty_real(batch)

    def empty_spectral(self, batch=()):
        """Delegate (no FFT)."""
        return self.inner.empty_spectral(batch)
