"""Exception types shared by every layer, each carrying the exit code it maps to.

The CLI maps these to exit codes (see README "Exit codes"); the geometry core raises
only :class:`InputError` subclasses for bad input, never bare ``ValueError``. A task that
fails records a :class:`Failure`: its kind, its one-line message and the exit code of the
error that caused it, so the code survives worker processes and Dask workers (it is
pickled with the failure) and is never guessed from a class name.
"""

from __future__ import annotations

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


class OutputError(RefitError, OSError):
    """An output file or folder cannot be written: full disk, read-only folder, a file in
    the way (exit code 4). The message names the path; nothing partial is left there."""

    exit_code = EXIT_INTERNAL


def exit_code_of(exc: BaseException) -> int:
    """The exit code an exception maps to: its class's ``exit_code``; 4 for anything else."""
    return int(getattr(exc, "exit_code", EXIT_INTERNAL)) if isinstance(exc, RefitError) else EXIT_INTERNAL


class Failure(tuple):
    """Why a task failed: a ``(kind, message)`` pair that also carries ``exit_code``.

    ``kind`` is the error's class name (for people and logs); ``exit_code`` is taken from
    the error itself (:func:`exit_code_of`) when the failure is made, and travels with it
    through pickling (process pools, Dask).
    """

    def __new__(cls, kind: str, message: str, exit_code: int = EXIT_INTERNAL):
        self = tuple.__new__(cls, (kind, message))
        self.exit_code = int(exit_code)
        return self

    def __getnewargs__(self):
        return (self[0], self[1], self.exit_code)

    @classmethod
    def of(cls, exc: BaseException, message: str | None = None) -> "Failure":
        """The failure ``exc`` causes (message: ``str(exc)`` unless given)."""
        return cls(type(exc).__name__, str(exc) if message is None else message, exit_code_of(exc))

    @property
    def kind(self) -> str:
        return self[0]

    @property
    def message(self) -> str:
        return self[1]

    def error(self) -> RefitError:
        """An exception of the failure's exit code, to raise where one task is the command."""
        cls = {EXIT_INPUT: InputError, EXIT_USAGE: ConfigError}.get(self.exit_code, RefitError)
        return cls(self.message)

    def __repr__(self) -> str:
        return f"Failure({self[0]!r}, {self[1]!r}, exit_code={self.exit_code})"
