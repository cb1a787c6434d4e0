"""Logging to stderr, as text or one JSON object per line."""

from __future__ import annotations

import json
import logging
import sys


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        data = {"level": record.levelname.lower(), "logger": record.name, "message": record.getMessage(),
                "time": round(record.created, 3)}
        if record.exc_info:
            data["exception"] = self.formatException(record.exc_info)
        return json.dumps(data)


class _BarAwareHandler(logging.StreamHandler):
    """Clears a live progress bar before a log line and redraws it after."""

    bar = None  # the active refit_pipeline.pipeline.progress.Progress in bar mode, if any

    def emit(self, record: logging.LogRecord) -> None:
        bar = _BarAwareHandler.bar
        if bar is not None:
            bar.clear_line()
        super().emit(record)
        if bar is not None:
            bar.redraw()


def set_active_bar(bar) -> None:
    """Register (or with None, unregister) the live progress bar log lines must not garble."""
    _BarAwareHandler.bar = bar


def setup_logging(level: int = logging.INFO, json_lines: bool = False) -> None:
    """Configure the ``refit_pipeline`` logger to write to stderr (idempotent)."""
    logger = logging.getLogger("refit_pipeline")
    for h in list(logger.handlers):
        if getattr(h, "_refit_pipeline", False):
            logger.removeHandler(h)
    handler = _BarAwareHandler(sys.stderr)
    handler._refit_pipeline = True  # type: ignore[attr-defined]
    handler.setFormatter(JsonFormatter() if json_lines else logging.Formatter("%(levelname)s %(message)s"))
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False
