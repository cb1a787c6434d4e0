"""refit_pipeline: refit garments between characters that share body connectivity.

The public engine API::

    from refit_pipeline import Mesh, RefitOptions, GarmentRefitter, refit

The engine (numpy, scipy, Embree) is imported on first use of these names, so commands
that do not refit (``--version``, ``--help``, ``plan``) start without it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

__all__ = ["GarmentRefitter", "Mesh", "RefitOptions", "RefitResult", "refit", "__version__"]

_ENGINE = frozenset(__all__) - {"__version__"}

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs
    from .geometry import GarmentRefitter, Mesh, RefitOptions, RefitResult, refit


def __getattr__(name: str):
    if name in _ENGINE:
        from . import geometry  # noqa: PLC0415 - the engine, on first use

        return getattr(geometry, name)
    raise AttributeError(f"module 'refit_pipeline' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _ENGINE)
