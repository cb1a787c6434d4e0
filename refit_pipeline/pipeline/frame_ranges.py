"""Frame selection expressions, as used by Open Job Description and most farms.

Grammar: comma-separated items, each ``N``, ``A-B`` (inclusive) or ``A-B:S`` (step S),
or the single word ``all``. Frames are integers and may be negative (``-5--1``).
"""

from __future__ import annotations

import re

from refit_pipeline.errors import ConfigError

_ITEM = re.compile(r"^\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*(?::\s*(\d+))?)?\s*$")
MAX_FRAMES = 1_000_000  # guards against typos like 1-100000000


def parse_frames(expr: str | int | list[int] | None) -> tuple[int, ...] | None:
    """Parse a frame selection.

    Parameters
    ----------
    expr : "all", None, an int, a list of ints, or a range expression like ``"1-10,20,30-40:2"``.

    Returns
    -------
    Sorted unique frames, or None meaning every frame the garment has.

    Raises
    ------
    ConfigError
        Malformed expression (message quotes the bad item).
    """
    if expr is None:
        return None
    if isinstance(expr, bool):
        raise ConfigError(f"frames: expected 'all', a frame or a range expression, got {expr!r}")
    if isinstance(expr, int):
        return (expr,)
    if isinstance(expr, (list, tuple)):
        if not all(isinstance(f, int) and not isinstance(f, bool) for f in expr):
            raise ConfigError(f"frames: a list of frames must hold integers, got {expr!r}")
        return tuple(sorted(set(expr)))
    text = str(expr).strip()
    if text.lower() == "all":
        return None
    if not text:
        raise ConfigError("frames: empty frame expression")
    frames: set[int] = set()
    for item in text.split(","):
        m = _ITEM.match(item)
        if not m:
            raise ConfigError(f"frames: cannot parse {item.strip()!r} in {text!r} "
                              "(expected N, A-B or A-B:S)")
        a, b, step = m.group(1), m.group(2), m.group(3)
        if b is None:
            frames.add(int(a))
            continue
        a, b, s = int(a), int(b), int(step or 1)
        if b < a:
            raise ConfigError(f"frames: range {item.strip()!r} ends before it starts")
        if s <= 0:
            raise ConfigError(f"frames: step in {item.strip()!r} must be positive")
        if (b - a) // s + 1 + len(frames) > MAX_FRAMES:
            raise ConfigError(f"frames: {text!r} selects more than {MAX_FRAMES} frames")
        frames.update(range(a, b + 1, s))
    return tuple(sorted(frames))


def select_times(times: list[float], frames: tuple[int, ...] | None) -> list[float]:
    """The time codes of ``times`` that a selection keeps (non-integer times only with 'all')."""
    if frames is None:
        return list(times)
    wanted = set(frames)
    return [t for t in times if float(t).is_integer() and int(t) in wanted]


def format_frames(frames: list[float] | tuple[int, ...]) -> str:
    """Compact inverse of :func:`parse_frames` for logs: ``[1,2,3,5]`` -> ``"1-3,5"``."""
    if not frames:
        return "none"
    if not all(float(f).is_integer() for f in frames):
        return ",".join(f"{f:g}" for f in frames)
    vals = sorted(int(f) for f in frames)
    parts, start, prev = [], vals[0], vals[0]
    for v in vals[1:] + [None]:
        if v is not None and v == prev + 1:
            prev = v
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if v is not None:
            start = prev = v
    return ",".join(parts)
