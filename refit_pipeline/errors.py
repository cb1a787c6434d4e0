"""Exception types shared by every layer, each carrying the exit code it maps to.

The CLI maps these to exit codes (see README "Exit codes"); the geometry core raises
only :class:`InputError` subclasses for bad input, never bare ``ValueError``. A task that
fails records a :class:`Failure`: its kind, its one-line message and the exit code of the
error that caused it, so the code survives worker processes and Dask workers (it is
pickled with the failure) and is never guessed from a class name.
"""

from __future__ import annotations

from dataclasses import dataclass

# the exit codes of every command (README "Exit codes"); declared here only
EXIT_OK = 0
EXIT_VALIDATION = 1  # validate: a check failed
EXIT_USAGE = 2  # a bad config, option or argument
EXIT_INPUT = 3  # a bad input asset
EXIT_INTERNAL = 4  # a bug, a crash below Python
EXIT_INCOMPLETE = 5  # assemble / report: some tasks have not run
EXIT_INTERRUPTED = 130  # Ctrl-C


class RefitError(Exception):
    """Base class for all refit_pipeline errors."""

    exit_code = EXIT_INTERNAL


class InputError(RefitError, ValueError):
    """Bad input asset or mesh (exit code 3)."""

    exit_code = EXIT_INPUT


class TopologyError(InputError):
    """A mesh's connectivity is malformed (bad counts/indices)."""


class ConnectivityMismatchError(InputError):
    """Source and target bodies do not share connectivity."""


class ConfigError(RefitError):
    """Bad configuration or usage (exit code 2)."""

    exit_code = EXIT_USAGE


class OptionsError(ConfigError, ValueError):
    """An engine option out of range (:class:`~refit_pipeline.RefitOptions`): a usage error
    (exit code 2), and a ``ValueError`` for callers that catch one."""


class OutputError(RefitError, OSError):
    """An output file or folder cannot be written: full disk, read-only folder, a file in
    the way (exit code 4). The message names the path; nothing partial is left there."""

    exit_code = EXIT_INTERNAL


def exit_code_of(exc: BaseException) -> int:
    """The exit code an exception maps to: its class's ``exit_code``; 4 for anything else."""
    return int(getattr(exc, "exit_code", EXIT_INTERNAL)) if isinstance(exc, RefitError) else EXIT_INTERNAL


@dataclass(frozen=True)
class Failure:
    """Why a task failed: the error's class name (``kind``, for people and logs), its one-line
    ``message``, and the ``exit_code`` taken from the error itself (:func:`exit_code_of`)
    when the failure is made. Plain data, so it travels through pickling (process pools,
    Dask) with its exit code."""

    kind: str
    message: str
    exit_code: int = EXIT_INTERNAL

    @classmethod
    def of(cls, exc: BaseException, message: str | None = None) -> "Failure":
        """The failure ``exc`` causes (message: ``str(exc)`` unless given)."""
        return cls(type(exc).__name__, str(exc) if message is None else message, exit_code_of(exc))

    def error(self) -> RefitError:
        """An exception of the failure's exit code, to raise where one task is the command."""
        cls = {EXIT_INPUT: InputError, EXIT_USAGE: ConfigError}.get(self.exit_code, RefitError)
        return cls(self.message)
