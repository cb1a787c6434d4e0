"""Helpers the bench scripts share: BENCHMARKS.md sections, --set options, means, plotting."""

from __future__ import annotations

from pathlib import Path

import numpy as np

HEADER = "# Benchmarks\n\nFigures measured by the scripts in `bench/` (not part of the test suite).\n"


def update_section(path: Path, heading: str, body: str) -> None:
    """Replace (or append) the section ``## heading`` of a Markdown file with ``body``."""
    text = path.read_text() if path.exists() else HEADER
    marker = f"## {heading}\n"
    new = f"{marker}\n{body.strip()}\n\n"
    if marker in text:
        start = text.index(marker)
        nxt = text.find("\n## ", start + len(marker))
        end = len(text) if nxt < 0 else nxt + 1
        text = text[:start] + new + text[end:]
    else:
        text = text.rstrip("\n") + "\n\n" + new
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def add_set_option(parser, help_text: str) -> None:
    """The benches' repeatable ``--set OPTION=VALUE`` flag (read with :func:`parse_refit_options`)."""
    parser.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE", help=help_text)


def parse_refit_options(pairs: list[str]) -> dict:
    """``OPTION=VALUE`` strings from a bench's ``--set`` flags, typed like RefitOptions' defaults."""
    from refit_pipeline import RefitOptions  # noqa: PLC0415

    defaults = RefitOptions()
    out = {}
    for pair in pairs:
        name, text = pair.split("=", 1)
        default = getattr(defaults, name)
        out[name] = text.lower() in ("1", "true", "yes", "on") if isinstance(default, bool) else type(default)(text)
    return out


def finite_mean(values) -> float:
    """Mean of the finite values (NaN marks a figure a refit does not have), NaN if none."""
    v = np.asarray(list(values), dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (matplotlib is a dev dependency)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt
