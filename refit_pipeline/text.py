"""The short texts every layer prints: an error as one line, a time code as a frame label."""

from __future__ import annotations


def one_line(value: object, limit: int | None = None) -> str:
    """``value`` (an exception or any text) on one line, whitespace runs collapsed; an
    exception without a message gives its class name. ``limit`` cuts it to that many characters."""
    text = " ".join(str(value).split())
    if not text and isinstance(value, BaseException):
        text = type(value).__name__
    return text if limit is None else text[:limit]


def frame_label(time: float | None) -> str:
    """A time code as messages print it: ``"1"``, ``"2.5"``; ``"default"`` for None (a
    static garment's default value)."""
    return "default" if time is None else f"{time:g}"
