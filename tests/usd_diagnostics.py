"""Assert the exact set of USD (Tf) diagnostics a block of code emits.

Like usd-exchange's ``ScopedDiagnosticChecker``: every expected diagnostic must occur
exactly once and nothing else may be reported. Built on ``pxr.Tf.DiagnosticTrap``
(USD 25.x+), which captures warnings, statuses and non-fatal errors posted from C++
or Python; the trap is cleared so the captured diagnostics are not re-posted.

Example
-------
>>> with expect_diagnostics([("warning", r"Could not open asset @.*missing\\.usda@")]):
...     stage = Usd.Stage.Open(path_with_broken_reference)   # doctest: +SKIP
"""

from __future__ import annotations

import re
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterable, Iterator

from pxr import Tf


@dataclass(frozen=True)
class Diagnostic:
    kind: str  # "warning", "error" or "status"
    text: str


class Captured(list):
    """Diagnostics captured so far (filled when the block exits)."""


@contextmanager
def expect_diagnostics(expected: Iterable[tuple[str, str]] = (), *, include_statuses: bool = False
                       ) -> Iterator[Captured]:
    """Fail unless the block emits exactly ``expected`` (kind, regex) diagnostics.

    Parameters
    ----------
    expected : (kind, pattern) pairs; kind is "warning", "error" or "status"; pattern
        is searched (``re.search``) in the diagnostic's commentary. Order does not matter.
    include_statuses : also require status messages to be expected (default: ignored).
    """
    expected = [(k, re.compile(p)) for k, p in expected]
    for kind, _ in expected:
        if kind not in ("warning", "error", "status"):
            raise ValueError(f"unknown diagnostic kind {kind!r}")
    captured = Captured()
    failed = False
    with Tf.DiagnosticTrap() as trap:
        try:
            yield captured
        except BaseException:
            failed = True
            raise
        finally:
            captured.extend(Diagnostic("warning", d.commentary) for d in trap.GetWarnings())
            captured.extend(Diagnostic("error", d.commentary) for d in trap.GetErrors())
            if include_statuses or any(k == "status" for k, _ in expected):
                captured.extend(Diagnostic("status", d.commentary) for d in trap.GetStatuses())
            trap.Clear()
    if failed:
        return
    remaining = list(captured)
    missing = []
    for kind, pattern in expected:
        hit = next((d for d in remaining if d.kind == kind and pattern.search(d.text)), None)
        if hit is None:
            missing.append(f"{kind}: /{pattern.pattern}/")
        else:
            remaining.remove(hit)
    if missing or remaining:
        lines = ["USD diagnostics differ from the expected set"]
        lines += [f"  expected but not seen: {m}" for m in missing]
        lines += [f"  unexpected {d.kind}: {d.text}" for d in remaining]
        raise AssertionError("\n".join(lines))


def no_diagnostics(**kw):
    """Shorthand: the block must emit no USD warnings or errors."""
    return expect_diagnostics((), **kw)
