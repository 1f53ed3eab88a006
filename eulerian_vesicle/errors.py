"""The errors a user can meet, each naming what is wrong and what is allowed.

They live here, below every subpackage, so that a module anywhere in the package can
raise them without importing the layer that reports them (the command line turns
each into a one-line message and an exit code, ``docs/reliability.md``).
"""

from __future__ import annotations

__all__ = ["SceneError", "SceneWarning", "RunFileError", "CheckpointError"]


class SceneError(ValueError):
    """An invalid scene: the message names the key, the value and what is allowed."""


class SceneWarning(UserWarning):
    """A scene a run can use but probably should not."""


class RunFileError(ValueError):
    """A file of a run directory that cannot be read back (damaged, or not what it should be)."""


class CheckpointError(ValueError):
    """A file that is not a checkpoint this version can resume from, or not of this scene."""
