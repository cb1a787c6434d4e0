"""Atomic, durable file writes, the output folder's write lock and leftovers of killed runs.

Durability: :func:`atomic_file` fsyncs the temporary before it is renamed into place and
the folder after (and :func:`ensure_dir` the parents of folders it creates), so a file
that has appeared survives a power loss or kernel crash, not only a killed process.
``REFIT_PIPELINE_FSYNC=0`` turns that off for scratch runs (files still appear whole after
a kill; a power loss may then leave an older version, an empty file or none).

Shared by every layer (USD layers have their own exporter, in usd/layers.py, built on
the same helpers). Every temporary file is named ``<name>.<pid>@<host>.tmp...`` (or
``.probe``) next to its destination, so the temporaries of a process that was killed
can be recognised and removed by the next run on that host (:func:`sweep_stale_temporaries`),
while those of live writers, here or on other hosts sharing the folder, are left alone.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import re
import socket
from pathlib import Path
from typing import Iterator

from refit_pipeline.errors import OutputError

log = logging.getLogger(__name__)

#: fault injection for tests (tests/test_fault_injection.py): SIGKILL this process at the N-th
#: write step, a step being "temporary written" or "replaced into place". Never set it otherwise.
KILL_AT_ENV = "REFIT_PIPELINE_KILL_AT_WRITE_STEP"
_write_steps = 0

#: ``REFIT_PIPELINE_FSYNC=0``: no fsync of files and folders (scratch runs; see the module doc)
FSYNC_ENV = "REFIT_PIPELINE_FSYNC"


def durable() -> bool:
    """Whether writes are fsynced (``REFIT_PIPELINE_FSYNC`` is not ``0``/``false``/``no``/``off``)."""
    return os.environ.get(FSYNC_ENV, "1").strip().lower() not in ("0", "false", "no", "off")


def fsync_path(path: str | os.PathLike, *, directory: bool = False) -> None:
    """fsync a file's data, or a folder's entries (``directory=True``), by path.

    A folder that cannot be opened or synced (some network file systems refuse
    directory fsync with EINVAL) is skipped: the rename is still atomic there.
    """
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        if directory:
            return
        raise
    try:
        os.fsync(fd)
    except OSError as exc:
        if not directory or exc.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(fd)

__all__ = ["atomic_file", "write_text_atomic", "ensure_dir", "durable", "fsync_path", "check_writable", "output_error", "directory_lock",
           "sweep_stale_temporaries", "temp_token", "TEMP_NAME"]

#: temporary files of :func:`write_text_atomic`, ``export_atomic`` and the assembly probe
TEMP_NAME = re.compile(r"^.+\.(?P<pid>\d+)@(?P<host>[A-Za-z0-9_-]+)\.(?:tmp|probe)(?:\.[A-Za-z0-9]+)?$")
HOST = re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname()) or "localhost"


def temp_token(pid: int | None = None) -> str:
    """``<pid>@<host>``: who writes a temporary file (part of its name)."""
    return f"{os.getpid() if pid is None else pid}@{HOST}"


def write_step() -> None:
    """Mark a write step; with ``REFIT_PIPELINE_KILL_AT_WRITE_STEP=N`` the N-th one is a SIGKILL.

    A real kill of the real process at a known point (e.g. a temporary written, not yet
    replaced), so tests can prove a re-run repairs every such state.
    """
    global _write_steps
    at = os.environ.get(KILL_AT_ENV)
    if not at:
        return
    _write_steps += 1
    if _write_steps == int(at):
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def output_error(path: str | os.PathLike, exc: OSError) -> OutputError:
    """One-line :class:`OutputError` naming the file that could not be written."""
    return OutputError(f"cannot write {path}: {exc.strerror or exc}")


def ensure_dir(path: str | os.PathLike) -> Path:
    """``mkdir -p`` that reports a failure as an :class:`OutputError` naming the folder."""
    path = Path(path)
    try:
        missing = [] if path.is_dir() else [p for p in [path, *path.parents] if not p.exists()]
        path.mkdir(parents=True, exist_ok=True)
        if missing and durable():  # the new folders' entries in their parents
            for p in missing:
                fsync_path(p.parent, directory=True)
    except FileExistsError:  # exist_ok covers folders only: a file has that name
        raise OutputError(f"cannot write {path}: it exists and is not a folder") from None
    except OSError as exc:
        raise output_error(path, exc) from None
    return path


def check_writable(directory: str | os.PathLike) -> None:
    """Create ``directory`` and prove a file can be created in it (a real probe, not ``os.access``).

    Raises
    ------
    OutputError
        The folder cannot be created or written (read-only, a file in the way, ...).
    """
    directory = ensure_dir(directory)
    probe = directory / f"write-check.{temp_token()}.tmp"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except OSError as exc:
        raise OutputError(f"cannot write to output folder {directory}: {exc.strerror or exc}") from None
    os.close(fd)
    probe.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, *, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; when the block ends, ``os.replace`` it over ``path``.

    The temporary is fsynced before the replace and the folder after it (unless
    ``REFIT_PIPELINE_FSYNC=0``), so the new file survives a power loss once this returns.

    The temporary is ``<name>.<pid>@<host>.tmp`` (``<stem>.<pid>@<host>.tmp<suffix>`` with
    ``keep_suffix``, for writers that pick the format from the extension), so
    :func:`sweep_stale_temporaries` recognises it if the process is killed. On any failure it
    is removed and ``path`` is untouched; an ``OSError`` becomes an :class:`OutputError`
    naming ``path``.
    """
    path = Path(path)
    ensure_dir(path.parent)
    token = temp_token()
    tmp = path.with_name(f"{path.stem}.{token}.tmp{path.suffix}" if keep_suffix else f"{path.name}.{token}.tmp")
    sync = durable()
    try:
        yield tmp
        if sync:  # the data on disk before the name points at it
            fsync_path(tmp)
        write_step()
        os.replace(tmp, path)
        if sync:  # the rename itself on disk
            fsync_path(path.parent, directory=True)
        write_step()
    except OutputError:
        remove_quietly(tmp)
        raise
    except OSError as exc:
        remove_quietly(tmp)
        raise output_error(path, exc) from None
    except BaseException:
        remove_quietly(tmp)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` so readers never see a half file (see :func:`atomic_file`).

    Raises
    ------
    OutputError
        The file cannot be written (full disk, read-only folder, ...); ``path`` is untouched.
    """
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def remove_quietly(path: Path) -> None:
    """Remove a temporary file if it is there; never raises (it is cleanup on a failure path)."""
    with contextlib.suppress(OSError):
        path.unlink()


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def sweep_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Remove temporaries left under ``directory`` by processes of this host that no longer run.

    A run killed with SIGKILL (OOM killer, farm pre-emption) cannot clean up after
    itself; its ``<name>.<pid>@<host>.tmp...`` files are recognised by their name, this
    host and the pid not running any more. Files of live processes, and of other hosts
    (whose pids mean nothing here), are left alone. Nothing else ever writes such a file,
    so no lock is needed.

    Returns
    -------
    The files removed.
    """
    directory = Path(directory)
    removed = []
    if not directory.is_dir():
        return removed
    for p in directory.rglob("*"):
        m = TEMP_NAME.match(p.name)
        if m and m.group("host") == HOST and not _alive(int(m.group("pid"))) and p.is_file():
            remove_quietly(p)
            removed.append(p)
    return removed


_held: dict[str, list[int]] = {}  # real path -> [fd, depth]: the lock is re-entrant in one process


@contextlib.contextmanager
def directory_lock(directory: str | os.PathLike):
    """Exclusive advisory lock on a folder (POSIX ``flock``), re-entrant within a process.

    Every write to an output folder (task files with their manifest entries, records,
    assemblies) happens under it, so concurrent runs sharing a folder take turns and a
    manifest entry always describes the bytes its writer put there. The kernel releases
    the lock when the holder dies, even by SIGKILL. A no-op where ``fcntl`` is missing
    (Windows: single-writer use only).
    """
    try:
        import fcntl
    except ImportError:
        yield
        return
    key = os.path.realpath(ensure_dir(directory))
    if key in _held:
        _held[key][1] += 1
        try:
            yield
        finally:
            _held[key][1] -= 1
        return
    fd = os.open(key, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError as exc:  # e.g. ENOLCK on an NFS mount without a lock manager
            log.warning("%s: cannot lock the output folder (%s); concurrent runs may race", key,
                        exc.strerror or exc)
        _held[key] = [fd, 1]
        try:
            yield
        finally:
            del _held[key]
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
