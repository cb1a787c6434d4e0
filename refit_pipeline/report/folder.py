"""The report folder: what ``-o DIR`` may be, the signature that proves a report wrote it, the swap.

``DIR`` is replaced only when this tool can prove it wrote everything in it: an empty
folder, a folder holding a signature (``.refit-report``, listing every file and folder the
report wrote) and nothing the signature does not list, or a report of an older version
(exactly ``index.html``, ``report.json`` naming every image, ``img/``). Anything else, and
any ``DIR`` holding the config, an input stage or the refit outputs, is refused before any
work (:class:`~refit_pipeline.errors.ConfigError`, exit 2); when an old report is removed,
only the entries it was proven to hold are deleted.
"""

from __future__ import annotations

import json
import logging
import os
import stat
from pathlib import Path, PurePosixPath

from refit_pipeline.errors import ConfigError

log = logging.getLogger(__name__)

__all__ = ["SIGNATURE", "report_folder", "hidden_sibling", "write_signature", "replace_dir"]

#: the signature file of a report folder and what it must say to be taken for one
SIGNATURE = ".refit-report"
SIGNATURE_TOOL = "refit-pipeline report"
SIGNATURE_FORMAT = 1
#: the whole top level of a report written before signatures existed
LEGACY_ENTRIES = frozenset({"index.html", "report.json", "img/"})
LEGACY_JSON_KEYS = frozenset({"config", "refits_dir", "garments"})
NAMED_ENTRIES = 3  # unknown entries named in a refusal


def report_folder(out: str | os.PathLike, plan, config: str | os.PathLike) -> Path:
    """The folder to write for ``-o out``, refused unless it is safe to replace.

    A symbolic link given as ``out`` is followed (the report goes where it points; the
    link stays).

    Raises
    ------
    ConfigError
        ``out`` holds the config, an input stage or layer, or the refit output folder,
        or it exists and is not a report folder this tool wrote (see :func:`_replaceable`).
    """
    given = Path(out).absolute()  # named in messages as the user wrote it
    real = Path(os.path.realpath(given))  # compared: links and `..` resolved on both sides
    for path in _input_files(plan, config):
        if Path(path).is_relative_to(real):
            raise ConfigError(f"{given}: the report folder must not hold the run's inputs (it holds {path}); "
                              f"choose another -o")
    if Path(os.path.realpath(plan.out_dir)).is_relative_to(real):
        raise ConfigError(f"{given}: the report folder must not be (or contain) the refit output folder "
                          f"{plan.out_dir}; choose another -o")
    out = real if given.is_symlink() else given
    _replaceable(out)
    return out


def _input_files(plan, config: str | os.PathLike) -> list[str]:
    """Real paths of the config file and of every stage and layer it names (selected or not)."""
    from refit_pipeline.pipeline.plan import input_files

    return sorted(input_files(plan) | {os.path.realpath(config)})


def _replaceable(final: Path) -> set[str] | None:
    """The entries of ``final`` a report wrote, if it may be replaced; None if it does not exist.

    Returns
    -------
    The relative paths (folders ending in ``/``) found in ``final``, every one proven to
    be the report's: listed by its signature, or by an older version's ``report.json``.
    An empty folder gives an empty set.

    Raises
    ------
    ConfigError
        ``final`` is a file, cannot be listed, or holds anything the report did not write.
    """
    if not os.path.lexists(final):
        return None
    if final.is_symlink() or not final.is_dir():
        raise ConfigError(f"{final}: exists and is not a folder; choose another -o")
    try:
        signed = _signed_entries(final)
        known = signed if signed is not None else _legacy_entries(final)
        found, unknown = _scan(final, known or set())
    except OSError as exc:
        raise ConfigError(f"{final}: cannot be listed ({exc.strerror or exc}); choose another -o") from None
    if not unknown:
        return found
    if signed is not None:
        raise ConfigError(f"{final}: this report folder also holds files the report did not write "
                          f"({_some(unknown)}); move them out or choose another -o")
    raise ConfigError(f"{final}: exists and is not a report folder this tool wrote (it holds {_some(unknown)}); "
                      f"choose another -o")


def _some(names: list[str]) -> str:
    """The first few of ``names`` for a one-line message: ``a, b, c and 4 more``."""
    shown = ", ".join(names[:NAMED_ENTRIES])
    return shown if len(names) <= NAMED_ENTRIES else f"{shown} and {len(names) - NAMED_ENTRIES} more"


def _scan(folder: Path, known: set[str]) -> tuple[set[str], list[str]]:
    """Split what ``folder`` holds into ``known`` entries and the rest (symbolic links never follow).

    Returns
    -------
    (found, unknown): the known entries present, and the others in name order (an unknown
    folder is named once, not walked; a link or special file is unknown: the report writes
    only plain files and folders).
    """
    found: set[str] = set()
    unknown: list[str] = []

    def walk(path: str, prefix: str) -> None:
        with os.scandir(path) as it:
            for entry in sorted(it, key=lambda e: e.name):
                rel = prefix + entry.name
                if entry.is_dir(follow_symlinks=False):
                    if rel + "/" in known:
                        found.add(rel + "/")
                        walk(entry.path, rel + "/")
                    else:
                        unknown.append(rel + "/")
                elif entry.is_file(follow_symlinks=False) and rel in known:
                    found.add(rel)
                else:
                    unknown.append(rel)

    walk(str(folder), "")
    return found, unknown


def _tree_entries(folder: Path) -> list[str]:
    """Every file and folder under ``folder``, relative, folders ending in ``/``, sorted."""
    entries = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder).as_posix()
        prefix = "" if rel == "." else rel + "/"
        entries += [prefix + d + "/" for d in dirs] + [prefix + f for f in files]
    return sorted(entries)


def write_signature(folder: Path, version: str) -> None:
    """Write ``folder/.refit-report``: the tool, the signature format and what the folder holds.

    Written last, so it lists every file of the finished report (and no timestamp: a
    rebuilt report has the same bytes).
    """
    from refit_pipeline.files import write_text_atomic

    write_text_atomic(folder / SIGNATURE, json.dumps({
        "tool": SIGNATURE_TOOL, "format": SIGNATURE_FORMAT, "version": version,
        "entries": _tree_entries(folder)}, indent=2) + "\n")


def _signed_entries(folder: Path) -> set[str] | None:
    """The entries ``folder``'s signature lists (and the signature), or None without a valid one."""
    path = folder / SIGNATURE
    if path.is_symlink() or not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not (isinstance(data, dict) and data.get("tool") == SIGNATURE_TOOL and data.get("format") == SIGNATURE_FORMAT
            and isinstance(data.get("entries"), list)):
        return None
    entries = data["entries"]
    if not all(isinstance(e, str) and _is_inside(e) for e in entries):
        return None
    return set(entries) | {SIGNATURE}


def _is_inside(entry: str) -> bool:
    """Whether a listed entry is a plain relative path inside the folder (no ``..``, not absolute)."""
    parts = PurePosixPath(entry.rstrip("/")).parts
    return bool(parts) and not entry.startswith("/") and all(p not in ("", ".", "..") for p in parts)


def _legacy_entries(folder: Path) -> set[str] | None:
    """The entries of a report written before signatures, or None if ``folder`` is not one.

    Such a folder holds exactly ``index.html``, ``report.json`` and ``img/``, its
    ``report.json`` is this tool's (keys ``config``, ``refits_dir``, ``garments``), and
    the entries allowed under ``img/`` are the garment folders and images it names.
    """
    with os.scandir(folder) as it:
        top = {e.name + ("/" if e.is_dir(follow_symlinks=False) else "") for e in it}
    if top != LEGACY_ENTRIES or (folder / "report.json").is_symlink() or (folder / "index.html").is_symlink():
        return None
    try:
        data = json.loads((folder / "report.json").read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not (isinstance(data, dict) and LEGACY_JSON_KEYS <= data.keys() and isinstance(data["garments"], list)):
        return None
    known = set(LEGACY_ENTRIES)
    for section in data["garments"]:
        if not isinstance(section, dict):
            return None
        names = [f"img/{section.get('name')}/"]
        for cell in section.get("cells") or []:
            if isinstance(cell, dict):
                links = cell.get("links") if isinstance(cell.get("links"), dict) else {}
                names += [cell.get("tile"), cell.get("detail"), cell.get("strip"), *links.values()]
        for name in names:
            if isinstance(name, str) and name.startswith("img/") and _is_inside(name):
                known.add(name)
                known.update(p.as_posix() + "/" for p in PurePosixPath(name).parents if p.name)
    return known


def hidden_sibling(final: Path, tag: str) -> Path:
    """A free hidden name next to ``final``: ``.NAME.TAG-PID`` (or ``.NAME.TAG-PID.N``)."""
    base = final.with_name(f".{final.name}.{tag}-{os.getpid()}")
    path, n = base, 0
    while os.path.lexists(path):
        n += 1
        path = base.with_name(f"{base.name}.{n}")
    return path


def replace_dir(tmp: Path, final: Path) -> None:
    """Swap the finished ``tmp`` folder in for ``final`` (kept intact until the swap).

    ``final`` is checked again first (it may have changed while the report was built).
    The old report is moved aside to a hidden sibling and only the entries found in it
    by that check are deleted, so a file dropped in meanwhile is kept (and said so).
    """
    found = _replaceable(final)
    if found is None:
        os.replace(tmp, final)
        return
    old = hidden_sibling(final, "old")
    os.replace(final, old)
    try:
        os.replace(tmp, final)
    except OSError:
        os.replace(old, final)  # the old report back in place, whole
        raise
    if not _remove_entries(old, found):
        log.warning("%s: the earlier report was kept aside there: it holds files the report did not write", old)


def _remove_entries(folder: Path, entries: set[str]) -> bool:
    """Delete the listed plain files and folders of ``folder``, then ``folder`` if empty.

    Works through folder descriptors without following links, so an entry swapped for a
    link meanwhile cannot lead outside ``folder``. Returns whether ``folder`` is gone.
    """
    flags = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW

    def clear(dir_fd: int, prefix: str) -> None:
        for name in os.listdir(dir_fd):
            rel = prefix + name
            try:
                mode = os.stat(name, dir_fd=dir_fd, follow_symlinks=False).st_mode
                if stat.S_ISDIR(mode) and rel + "/" in entries:
                    sub = os.open(name, flags, dir_fd=dir_fd)
                    try:
                        clear(sub, rel + "/")
                    finally:
                        os.close(sub)
                    os.rmdir(name, dir_fd=dir_fd)
                elif stat.S_ISREG(mode) and rel in entries:
                    os.unlink(name, dir_fd=dir_fd)
            except OSError:
                pass  # changed under us or not empty: left in place

    try:
        fd = os.open(folder, flags)
    except OSError:
        return False
    try:
        clear(fd, "")
    finally:
        os.close(fd)
    try:
        os.rmdir(folder)
    except OSError:
        return False
    return True
