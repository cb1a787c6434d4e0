"""refit_pipeline: refit garments between characters that share body connectivity.

The public engine API::

    from refit_pipeline import Mesh, RefitOptions, GarmentRefitter, refit
"""

from .geometry import GarmentRefitter, Mesh, RefitOptions, RefitResult, refit

__version__ = "0.1.0"

__all__ = ["GarmentRefitter", "Mesh", "RefitOptions", "RefitResult", "refit", "__version__"]
