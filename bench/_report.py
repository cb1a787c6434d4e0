"""Write one '## Section' of docs/BENCHMARKS.md, leaving the other sections as they are."""

from __future__ import annotations

from pathlib import Path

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
