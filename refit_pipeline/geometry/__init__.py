"""Pure numpy/scipy geometry core of the refit (never imports pxr).

Where things happen:

- :mod:`.mesh`      polygon meshes in USD layout, areas, normals, UV islands
- :mod:`.binding`   closest-point binding to the body (Embree BVH + exact float64)
- :mod:`.stencils`  one-rings, seam outlines, layer clusters
- :mod:`.layers`    heights of outer layers over the layers under them (the post-pass's layer order)
- :mod:`.affine`    affine-invariant coordinates W_v, the Laplacian L, whole-set terms
- :mod:`.subdivision` midpoint subdivision (resolution checks)
- :mod:`.solver`    sparse Cholesky, factored once
- :mod:`.cholmod`   CHOLMOD called directly (ctypes): one-pass solves, shared analyses
- :mod:`.concurrency` the thread budget of the engine's helper threads
- :mod:`.frames`    body rotations, frame field, parallel transport
- :mod:`.refitter`  the loop: warp, relax, rebind (GarmentRefitter, refit)
- :mod:`.skinning`  skin weight transfer and inpainting, LBS and its inverse
- :mod:`.pose_cache` the per-pose caches, their sizes, :func:`clear_caches`
- :mod:`.util`      small array helpers (unitize, row_dots)
"""

from .binding import BodyProximity, SurfacePoints, closest_points
from .mesh import Mesh, Topology, check_same_connectivity
from .pose_cache import clear_caches
from .refitter import GarmentRefitter, RefitOptions, RefitResult, refit, tightness_weights

__all__ = [
    "BodyProximity",
    "GarmentRefitter",
    "Mesh",
    "RefitOptions",
    "RefitResult",
    "SurfacePoints",
    "Topology",
    "check_same_connectivity",
    "clear_caches",
    "closest_points",
    "refit",
    "tightness_weights",
]
