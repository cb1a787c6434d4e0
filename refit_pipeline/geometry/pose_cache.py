"""Per-body-pose data shared by every refit to the same pose.

A batch refits every garment unit to the same target poses (7 characters × 4 frames on
the samples): the target's closest-point index, its smoothed normals and the source→target
vertex rotations depend only on the body points, so they are built once per pose (or pair
of poses) and kept for the last few. Keys hash the points and the connectivity, so an
edited body is never served stale data.

The process-wide caches and their sizes. All three are sized by one rule: keep the data of
:data:`POSES_KEPT` body poses, times the number of entries one pose makes in the cache.

- ``refitter._BODY_POSES`` (:data:`BODY_POSES_SIZE`): per target pose, its surface (normals
  and areas), its closest-point index, its smoothed normals, and the rotations from each
  of about two source poses: 5 entries. The source poses' own entries fit in the slack.
- ``frames._FIELDS`` (:data:`FIELDS_SIZE`): one direction field per body pose, for source
  and target poses alike: 2 per target pose.
- ``rays._RAYS`` (:data:`RAYS_SIZE`): one ray scene per target pose (a few MB each).

:func:`clear_caches` (also ``refit_pipeline.geometry.clear_caches``) empties every
:class:`PoseCache` of the process: these three, and ``solver._ANALYSES``, which keeps
symbolic analyses by sparsity pattern and has its own size. A cache serves a value only
for the same input, so clearing one changes no result. The next refits only build their
data again.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from collections import OrderedDict
from typing import Callable, TypeVar

import numpy as np

from .mesh import Mesh

__all__ = ["pose_key", "PoseCache", "clear_caches", "POSES_KEPT", "BODY_POSES_SIZE", "FIELDS_SIZE", "RAYS_SIZE"]

T = TypeVar("T")

#: body poses whose data the process-wide caches keep: a batch's target poses (28 on the
#: samples: 7 characters × 4 frames), with some room to spare
POSES_KEPT = 32
#: entries of ``refitter._BODY_POSES``: 5 per pose (see the module notes)
BODY_POSES_SIZE = 5 * POSES_KEPT
#: entries of ``frames._FIELDS``: 2 per pose, for source and target poses
FIELDS_SIZE = 2 * POSES_KEPT
#: entries of ``rays._RAYS``: 1 per pose
RAYS_SIZE = POSES_KEPT

# every PoseCache made, for clear_caches (weak: a cache nobody holds goes away)
_ALL: "weakref.WeakSet[PoseCache]" = weakref.WeakSet()
_ALL_LOCK = threading.Lock()


def pose_key(mesh: Mesh) -> str:
    """SHA-1 of a mesh's points and connectivity: equal iff the same body pose."""
    h = hashlib.sha1(np.ascontiguousarray(mesh.points).tobytes())
    h.update(mesh.fingerprint.encode())
    return h.hexdigest()


class PoseCache:
    """A small least-recently-used map from pose keys to built values (thread-safe).

    Arrays it holds are made read-only: every refit to the pose shares them, so a caller
    that wrote into one would corrupt the next refit (copy before changing one).

    Parameters
    ----------
    size : int
        Entries kept.
    """

    def __init__(self, size: int = 16):
        self.size = int(size)
        self._items: OrderedDict[tuple, object] = OrderedDict()
        self._lock = threading.Lock()
        with _ALL_LOCK:
            _ALL.add(self)

    def get(self, key: tuple, build: Callable[[], T]) -> T:
        """The value for ``key``, built by ``build()`` on a miss."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        value = build()  # outside the lock: builds may take a while
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


def clear_caches() -> None:
    """Empty every :class:`PoseCache` of the process: per-pose body data, direction fields,
    ray scenes and kept symbolic analyses.

    Results do not change, because a cache serves only data built from the same input.
    This is for memory, and for timing cold runs.
    """
    with _ALL_LOCK:
        caches = list(_ALL)
    for cache in caches:
        cache.clear()
