"""Whether this process is one of several sharing a run (``mpirun -n P``), and its communicator.

A run is distributed when an MPI launcher started it: the launcher sets the size of
the job in the environment (``PMI_SIZE`` for MPICH's Hydra and Intel MPI,
``OMPI_COMM_WORLD_SIZE`` for Open MPI).  ``mpirun -n 1`` is a distributed run of one
process: it takes the parallel path (mpi4py-fft's transform), which is how the tests
compare that path with the serial one at ``P = 1``.  Without a launcher nothing here
imports MPI, so the default install needs none (``docs/parallel.md``).
"""

from __future__ import annotations

import os

__all__ = ["LAUNCHER_VARIABLES", "launched_under_mpi", "world"]

#: Environment variables an MPI launcher sets in every process it starts.
LAUNCHER_VARIABLES = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE")

#: Set to ``0`` to run serially even under a launcher (each process its own run).
DISABLE_VARIABLE = "EULERIAN_VESICLE_MPI"


def launched_under_mpi() -> bool:
    """Return whether an MPI launcher started this process (and it was not disabled).

    A launcher's job of one process (``srun`` of a serial task sets ``PMI_SIZE=1`` too)
    is taken as one only where mpi4py is installed; a job of several always is.
    """
    if os.environ.get(DISABLE_VARIABLE, "") == "0":
        return False
    sizes = [os.environ[v] for v in LAUNCHER_VARIABLES if v in os.environ]
    if not sizes:
        return False
    if any(s.strip() not in ("", "1") for s in sizes):
        return True
    import importlib.util

    return importlib.util.find_spec("mpi4py") is not None


def world():
    """Return ``MPI.COMM_WORLD`` under a launcher, else ``None`` (no MPI import).

    Raises
    ------
    ImportError
        Launched under MPI but the parallel extra is not installed (the message says
        how to install it).
    """
    if not launched_under_mpi():
        return None
    try:
        from mpi4py import MPI
    except ImportError as exc:
        raise ImportError("this process was started by an MPI launcher, but mpi4py is not installed: "
                          "pip install \".[mpi]\" (README, 'Running on many cores'), or set "
                          f"{DISABLE_VARIABLE}=0 to run serially") from exc
    return MPI.COMM_WORLD
