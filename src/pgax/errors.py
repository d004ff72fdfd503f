"""Errors a user can cause, each carrying one sentence that names the field and what is allowed.

The CLI prints the sentence and exits with status 2; library callers can catch the class.
"""

from __future__ import annotations


class PgaxError(Exception):
    """Base class of every error pgax raises on purpose."""


class ConfigError(PgaxError, ValueError):
    """A bad input: a malformed MDP or policy, a wrong shape, an invalid hyper-parameter."""


class CheckpointError(PgaxError):
    """A checkpoint that is missing, corrupt, or was written by something other than pgax."""


class WriteError(PgaxError, OSError):
    """A file pgax could not write (disk full, permission denied, a read-only filesystem);
    the file that was there before is left as it was."""

    def __str__(self) -> str:
        return self.strerror or super().__str__()


class TrainingError(PgaxError):
    """Training that cannot go on: a loss or parameter became NaN or infinite."""
