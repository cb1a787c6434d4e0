"""Progress reporting: a live bar on a terminal, plain lines otherwise, or OpenJD lines.

``openjd`` mode prints ``openjd_progress: N`` (percent) and ``openjd_status: ...`` lines
on stdout, which Deadline Cloud / Open Job Description adaptors parse.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

MODES = ("auto", "bar", "plain", "openjd", "none")


class Progress:
    """Tracks fractional completion of a fixed set of tasks.

    Parameters
    ----------
    total : number of tasks.
    mode : one of :data:`MODES`; ``auto`` is ``bar`` on a terminal, else ``plain``.
    """

    def __init__(self, total: int, mode: str = "auto", stream: TextIO | None = None,
                 stdout: TextIO | None = None):
        self.total = max(total, 0)
        self.stream = stream or sys.stderr
        self.stdout = stdout or sys.stdout
        if mode == "auto":
            mode = "bar" if getattr(self.stream, "isatty", lambda: False)() else "plain"
        self.mode = mode
        self._fractions: dict[str, float] = {}
        self._last_pct = -1
        self._last_plain = 0.0
        self._t0 = time.monotonic()
        if self.mode == "bar":
            from refit_pipeline.pipeline.logs import set_active_bar

            set_active_bar(self)

    @property
    def percent(self) -> float:
        if self.total == 0:
            return 100.0
        return 100.0 * min(sum(self._fractions.values()), self.total) / self.total

    def update(self, task_id: str, fraction: float) -> None:
        """Record that ``task_id`` is ``fraction`` (0..1) done."""
        self._fractions[task_id] = max(self._fractions.get(task_id, 0.0), min(max(fraction, 0.0), 1.0))
        self._emit()

    def advance(self, task_id: str, delta: float) -> None:
        """Add ``delta`` (a fraction of one task) to ``task_id``'s progress."""
        self.update(task_id, self._fractions.get(task_id, 0.0) + delta)

    def status(self, message: str) -> None:
        """A one-line status message (task started/finished/failed)."""
        if self.mode == "openjd":
            print(f"openjd_status: {message}", file=self.stdout, flush=True)
        elif self.mode == "bar":
            self._clear()
            print(message, file=self.stream, flush=True)
            self._draw()
        elif self.mode == "plain":
            print(message, file=self.stream, flush=True)

    def _emit(self) -> None:
        pct = int(self.percent)
        if self.mode == "openjd":
            if pct != self._last_pct:
                print(f"openjd_progress: {pct}", file=self.stdout, flush=True)
        elif self.mode == "bar":
            self._draw()
        elif self.mode == "plain":
            now = time.monotonic()
            if pct != self._last_pct and (pct == 100 or now - self._last_plain >= 2.0):
                done = sum(1 for f in self._fractions.values() if f >= 1.0)
                print(f"progress: {pct}% ({done}/{self.total} tasks)", file=self.stream, flush=True)
                self._last_plain = now
        self._last_pct = pct

    def _draw(self) -> None:
        width = 30
        filled = int(width * self.percent / 100)
        done = sum(1 for f in self._fractions.values() if f >= 1.0)
        elapsed = time.monotonic() - self._t0
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.percent:5.1f}% "
                          f"{done}/{self.total} tasks {elapsed:6.1f}s")
        self.stream.flush()

    def _clear(self) -> None:
        self.stream.write("\r\033[K")

    def clear_line(self) -> None:
        """Erase the bar (before another line is printed)."""
        self._clear()
        self.stream.flush()

    def redraw(self) -> None:
        self._draw()

    def close(self) -> None:
        if self.mode == "bar":
            from refit_pipeline.pipeline.logs import set_active_bar

            set_active_bar(None)
            self.stream.write("\n")
            self.stream.flush()
