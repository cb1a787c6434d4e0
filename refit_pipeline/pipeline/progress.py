"""Progress reporting: a live bar on a terminal, plain lines otherwise, or OpenJD lines.

``openjd`` mode prints ``openjd_progress: N`` (percent) and ``openjd_status: ...`` lines
on stdout, which Deadline Cloud / Open Job Description adaptors parse.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

MODES = ("auto", "bar", "plain", "openjd", "none")
UNFINISHED = 0.99  # the largest share of a task not finished yet (its frames refit, its files not written)


def plural(n: int, noun: str) -> str:
    """'1 frame', '3 frames'."""
    return f"{n} {noun}{'s' * (n != 1)}"


def frames_text(n: int) -> str:
    """'1 frame', '3 frames'."""
    return plural(n, "frame")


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
        self._finished: dict[str, bool] = {}  # task -> failed (True) or done (False)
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
        """Record that ``task_id`` is ``fraction`` (0..1) done (1 only through :meth:`finish`: a
        task whose frames are all refit is not done until its files are written)."""
        cap = 1.0 if task_id in self._finished else UNFINISHED
        self._fractions[task_id] = max(self._fractions.get(task_id, 0.0), min(max(fraction, 0.0), cap))
        self._emit()

    def advance(self, task_id: str, delta: float) -> None:
        """Add ``delta`` (a fraction of one task) to ``task_id``'s progress."""
        self.update(task_id, self._fractions.get(task_id, 0.0) + delta)

    def finish(self, task_id: str, message: str, failed: bool = False) -> None:
        """``task_id`` is over (written, or ``failed``): its status line, then its share of the
        percentage, so 100 % comes after the last task's line."""
        self._finished[task_id] = failed
        if message:
            self.status(message)
        self.update(task_id, 1.0)

    def _counts(self) -> str:
        failed = sum(self._finished.values())
        done = len(self._finished) - failed
        return f"{done}/{self.total} tasks done" + (f", {failed} failed" if failed else "")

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
                print(f"progress: {pct}% ({self._counts()})", file=self.stream, flush=True)
                self._last_plain = now
        self._last_pct = pct

    def _draw(self) -> None:
        width = 30
        filled = int(width * self.percent / 100)
        elapsed = time.monotonic() - self._t0
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.percent:5.1f}% "
                          f"{self._counts()} {elapsed:6.1f}s")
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
