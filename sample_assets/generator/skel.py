"""Skeleton, poses and linear blend skinning in numpy (column vectors, world-aligned joint frames).

Every joint's rest frame is the identity rotation placed at the bone head, so a joint's local
rotation is expressed in its parent's posed frame, in world axes at rest (Y up, character facing
+Z, character's left = +X). This is also exactly what is written to USD, so UsdSkel reproduces
these points.
"""
from __future__ import annotations

import numpy as np

POSE_NAMES = ["rest_apose", "walk", "arms_raised", "seated"]
POSE_DESCRIPTIONS = {
    "rest_apose": "MakeHuman base mesh rest pose (A-pose, arms ~49 degrees below horizontal); the bind pose",
    "walk": "walk cycle contact/passing frame: left hip flexed 28, right hip extended 14 with knee bent 32, "
            "counter arm swing, slight torso twist",
    "arms_raised": "both arms raised sideways ~80 degrees (clavicles 12, shoulders 70) to above shoulder height, "
                   "elbows slightly bent",
    "seated": "perched on a stool (no chair geometry): hips flexed ~78, knees ~78, torso leaning back a little, "
              "hands forward over the thighs",
}


def axis_angle(axis, deg):
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    t = np.radians(deg)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * (K @ K)


# Anatomical helpers (world axes at rest). Positive angles:
#   flex_fwd: swings a downward-pointing bone forward (+Z)  -> rotation about -X
#   abduct(L): lifts the left arm/leg sideways (+X side up)  -> rotation about +Z (mirror for R)
def fwd(deg):
    return axis_angle([-1, 0, 0], deg)


def side(deg, left=True):
    return axis_angle([0, 0, 1] if left else [0, 0, -1], deg)


def twist_y(deg):
    return axis_angle([0, 1, 0], deg)


def pose_rotations(name):
    """Local rotations {joint: 3x3} of a named pose (identity elsewhere)."""
    R = {}
    if name == "rest_apose":
        return R
    if name == "walk":
        # contact-to-passing frame of a walk: left leg forward, right leg back, opposite arm swing
        R["upperleg01.L"] = fwd(28)
        R["lowerleg01.L"] = fwd(-12)
        R["foot.L"] = fwd(-8)
        R["upperleg01.R"] = fwd(-14)
        R["lowerleg01.R"] = fwd(-32)
        R["foot.R"] = fwd(14)
        R["upperarm01.L"] = fwd(-16) @ side(-20, True)
        R["lowerarm01.L"] = fwd(4)
        R["upperarm01.R"] = fwd(20) @ side(-20, False)
        R["lowerarm01.R"] = fwd(6)
        R["spine04"] = twist_y(-5)
        R["spine02"] = twist_y(6)
        return R
    if name == "arms_raised":
        for s, left in (("L", True), ("R", False)):
            R[f"clavicle.{s}"] = side(12, left)
            R[f"upperarm01.{s}"] = side(70, left)
            R[f"lowerarm01.{s}"] = fwd(15) @ side(10, left)
        R["spine03"] = fwd(-3)
        return R
    if name == "seated":
        # perched on a stool, leaning back slightly (keeps the LBS groin crease from collapsing)
        R["root"] = fwd(10)
        for s, left in (("L", True), ("R", False)):
            R[f"upperleg01.{s}"] = fwd(68) @ side(5, left)
            R[f"lowerleg01.{s}"] = fwd(-78)
            R[f"foot.{s}"] = fwd(-6)
            R[f"upperarm01.{s}"] = fwd(22) @ side(-12, left)
            R[f"lowerarm01.{s}"] = fwd(2)
        R["spine04"] = fwd(-5)
        R["spine02"] = fwd(-3)
        R["neck01"] = fwd(-4)
        return R
    raise KeyError(name)


class Skeleton:
    def __init__(self, joint_names, parents, heads):
        self.names = list(joint_names)
        self.parents = np.asarray(parents, dtype=np.int64)  # -1 for the root
        self.heads = np.asarray(heads, dtype=np.float64)  # (J, 3) world rest positions
        self.offsets = self.heads.copy()
        nz = self.parents >= 0
        self.offsets[nz] = self.heads[nz] - self.heads[self.parents[nz]]
        self.index = {n: i for i, n in enumerate(self.names)}

    def local_rotations(self, pose_name):
        J = len(self.names)
        loc = np.tile(np.eye(3), (J, 1, 1))
        for jn, rot in pose_rotations(pose_name).items():
            loc[self.index[jn]] = rot
        return loc

    def fk(self, local_rot, root_translation):
        """World rotations (J,3,3) and positions (J,3) for local rotations and a root translation."""
        J = len(self.names)
        A = np.zeros((J, 3, 3))
        t = np.zeros((J, 3))
        for j in range(J):
            p = self.parents[j]
            if p < 0:
                A[j] = local_rot[j]
                t[j] = root_translation
            else:
                A[j] = A[p] @ local_rot[j]
                t[j] = t[p] + A[p] @ self.offsets[j]
        return A, t

    def skin(self, points, jidx, jw, A, t):
        """Linear blend skinning of rest points (N,3) with (N,K) indices/weights."""
        out = np.zeros_like(points)
        for k in range(jidx.shape[1]):
            j = jidx[:, k]
            w = jw[:, k:k + 1]
            local = points - self.heads[j]
            out += w * (np.einsum("nab,nb->na", A[j], local) + t[j])
        return out


def quat_from_matrix(R):
    """(w, x, y, z) unit quaternion of a rotation matrix (column-vector convention), w >= 0."""
    m = R
    tr = np.trace(m)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return q


def matrix_from_quat(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
