"""Exception types shared by every layer.

The CLI maps these to exit codes (see README "Exit codes"); the geometry core raises
only :class:`InputError` subclasses for bad input, never bare ``ValueError``.
"""


class RefitError(Exception):
    """Base class for all refit_pipeline errors."""


class InputError(RefitError, ValueError):
    """Bad input asset or mesh (exit code 3)."""


class TopologyError(InputError):
    """A mesh's connectivity is malformed (bad counts/indices)."""


class ConnectivityMismatchError(InputError):
    """Source and target bodies do not share connectivity."""


class ConfigError(RefitError):
    """Bad configuration or usage (exit code 2)."""


class OutputError(RefitError, OSError):
    """An output file or folder cannot be written: full disk, read-only folder, a file in
    the way (exit code 4). The message names the path; nothing partial is left there."""
