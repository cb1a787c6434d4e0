"""Per-body-pose data shared by every refit to the same pose.

A batch refits every garment unit to the same target poses (7 characters × 4 frames on
the samples): the target's closest-point index, its smoothed normals and the source→target
vertex rotations depend only on the body points, so they are built once per pose (or pair
of poses) and kept for the last few. Keys hash the points and the connectivity, so an
edited body is never served stale data.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from typing import Callable, TypeVar

import numpy as np

from .mesh import Mesh

__all__ = ["pose_key", "PoseCache"]

T = TypeVar("T")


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
