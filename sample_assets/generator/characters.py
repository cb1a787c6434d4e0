"""The seven sample characters: MakeHuman macro parameters -> rest body, skeleton, weights, poses."""
from __future__ import annotations

import numpy as np

from mh_data import MakeHumanData, to_cm_yup
from skel import POSE_NAMES, Skeleton, matrix_from_quat, quat_from_matrix

# MakeHuman macro parameters (macro.json semantics; age 0.5 = 25 years, 0.1875 = 11 years,
# 1.0 = 90 years; ages below 25 map linearly from 1 year at 0.0).
def _age(years):
    return (years - 1) / 48.0 if years <= 25 else 0.5 + (years - 25) / 130.0


CHARACTERS = {
    "adult_male":   dict(gender=1.0, age=_age(25), muscle=0.5, weight=0.5, height=0.55, proportions=0.6,
                         description="adult male, 25 years, average build (main source body)"),
    "adult_female": dict(gender=0.0, age=_age(25), muscle=0.5, weight=0.5, height=0.5, proportions=0.6,
                         description="adult female, 25 years, average build (second source body)"),
    "teen_male":    dict(gender=1.0, age=_age(16), muscle=0.45, weight=0.45, height=0.65, proportions=0.5,
                         description="teen male, 16 years, slim"),
    "teen_female":  dict(gender=0.0, age=_age(15), muscle=0.45, weight=0.5, height=0.68, proportions=0.5,
                         description="teen female, 15 years"),
    "child":        dict(gender=0.8, age=_age(8), muscle=0.5, weight=0.5, height=0.56, proportions=0.5,
                         description="child, about 8 years (boy)"),
    "heavy_adult":  dict(gender=1.0, age=_age(40), muscle=0.45, weight=1.0, height=0.5, proportions=0.5,
                         description="heavy adult male, 40 years, maximum weight"),
    "elder":        dict(gender=0.0, age=_age(78), muscle=0.3, weight=0.6, height=0.5, proportions=0.5,
                         description="elder female, about 78 years"),
}
CHARACTER_NAMES = list(CHARACTERS)


def usd_joint_name(bone):
    return bone.replace(".", "_").replace("-", "_")


class Character:
    def __init__(self, name, data: MakeHumanData, joint_order, jidx, jw):
        self.name = name
        p = CHARACTERS[name]
        V, used = data.macro_shape(p["gender"], p["age"], p["muscle"], p["weight"], p["height"], p["proportions"])
        self.targets_used = used
        full = to_cm_yup(V)
        body = full[data.body_vertex_ids]
        floor = body[:, 1].min()
        shift = np.array([0.0, -floor, 0.0])
        self.rest = body + shift
        self.base_rest = full + shift  # every base-mesh vertex, the helper garments included
        self.height = float(np.ptp(self.rest[:, 1]))
        heads = data.joint_heads(full)
        H = np.array([heads[b] for b in joint_order]) + shift
        parents = [joint_order.index(data.rig[b]["parent"]) if data.rig[b].get("parent") else -1
                   for b in joint_order]
        self.skel = Skeleton(joint_order, parents, H)
        self.faces = data.body_faces
        self.jidx, self.jw = jidx, jw
        self.poses = POSE_NAMES
        self._posed = None

    def pose_data(self):
        """Per pose: float32 quats (J,4 wxyz), root translation, world A, t and posed points."""
        if self._posed is not None:
            return self._posed
        out = []
        for pn in self.poses:
            loc = self.skel.local_rotations(pn)
            q = np.array([quat_from_matrix(r) for r in loc]).astype(np.float32)
            locq = np.array([matrix_from_quat(x.astype(np.float64) / np.linalg.norm(x.astype(np.float64))) for x in q])
            root = self.skel.heads[0].copy()
            A, t = self.skel.fk(locq, root)
            pts = self.skel.skin(self.rest, self.jidx, self.jw, A, t)
            # keep the feet (or the seat) on the floor: lift/lower the root so the lowest point is at y=0
            dy = -pts[:, 1].min()
            root = root + np.array([0.0, dy, 0.0])
            root = root.astype(np.float32).astype(np.float64)
            A, t = self.skel.fk(locq, root)
            pts = self.skel.skin(self.rest, self.jidx, self.jw, A, t)
            out.append(dict(name=pn, quats=q, root=root, A=A, t=t, points=pts, local=locq))
        self._posed = out
        return out
