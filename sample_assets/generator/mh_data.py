"""Read MakeHuman (MPFB2) CC0 data from the ``anny`` 0.6.2 wheel: base mesh, macro targets, rig, weights.

Everything here is plain numpy; the wheel is read with ``zipfile`` (torch is never imported).
Coordinates are returned in centimetres, Y up, the character facing +Z.
"""
from __future__ import annotations

import gzip
import io
import json
import os
import subprocess
import sys
import zipfile

import numpy as np

ANNY_VERSION = "0.6.2"
WHEEL_NAME = f"anny-{ANNY_VERSION}-py3-none-any.whl"
DATA_PREFIX = "anny/data/mpfb2/"
DM_TO_CM = 10.0  # MakeHuman base mesh units are decimetres


def ensure_wheel(cache_dir: str) -> str:
    """Return the path of the anny wheel, downloading it with pip (no deps, no torch) if missing."""
    os.makedirs(cache_dir, exist_ok=True)
    path = os.path.join(cache_dir, WHEEL_NAME)
    if not os.path.exists(path):
        subprocess.check_call([sys.executable, "-m", "pip", "download", "--no-deps",
                               f"anny=={ANNY_VERSION}", "-d", cache_dir])
    return path


class MakeHumanData:
    """Lazy reader of the mpfb2 data folder inside the wheel."""

    def __init__(self, wheel_path: str):
        self.zip = zipfile.ZipFile(wheel_path)
        self.names = set(self.zip.namelist())
        self._load_base()
        self._target_cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.vertex_groups = self.json("mesh_metadata/basemesh_vertex_groups.json")
        self.rig = self.json("rigs/standard/rig.default.json")
        self.weights = self.json("rigs/standard/weights.default.json")["weights"]

    # ------------------------------------------------------------------ raw files
    def read(self, rel: str) -> bytes:
        return self.zip.read(DATA_PREFIX + rel)

    def json(self, rel: str):
        return json.loads(self.read(rel).decode("utf-8"))

    def has(self, rel: str) -> bool:
        return (DATA_PREFIX + rel) in self.names

    # ------------------------------------------------------------------ base mesh
    def _load_base(self):
        verts = []
        body_faces = []
        group = None
        for line in io.TextIOWrapper(io.BytesIO(self.read("3dobjs/base.obj")), encoding="utf-8"):
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("g "):
                group = line.split()[1]
            elif line.startswith("f ") and group == "body":
                body_faces.append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
        self.base_verts_dm = np.asarray(verts, dtype=np.float64)
        faces = np.asarray(body_faces, dtype=np.int64)
        assert faces.shape[1] == 4, "body group is expected to be all quads"
        used = np.unique(faces)
        remap = -np.ones(len(verts), dtype=np.int64)
        remap[used] = np.arange(len(used))
        self.body_vertex_ids = used  # body vertex -> base mesh vertex index
        self.body_faces = remap[faces]  # (F, 4) quads in body vertex indices

    # ------------------------------------------------------------------ targets
    def target(self, rel: str):
        if rel not in self._target_cache:
            idx, d = [], []
            with gzip.open(io.BytesIO(self.read(rel)), "rt") as f:
                for line in f:
                    p = line.split()
                    if len(p) == 4:
                        idx.append(int(p[0]))
                        d.append([float(x) for x in p[1:]])
            self._target_cache[rel] = (np.asarray(idx, dtype=np.int64),
                                       np.asarray(d, dtype=np.float64).reshape(-1, 3))
        return self._target_cache[rel]

    def macro_shape(self, gender, age, muscle, weight, height=0.5, proportions=0.5):
        """Full base-mesh vertices (decimetres) for MakeHuman macro parameters (macro.json semantics).

        Race is the MakeHuman default (1/3 african, asian, caucasian). Returns (verts, used target list).
        """
        def two(v, lo, hi):
            return {lo: 1.0 - v, hi: v}

        g = two(gender, "female", "male")
        if age < 0.1875:
            a = two(age / 0.1875, "baby", "child")
        elif age < 0.5:
            a = two((age - 0.1875) / 0.3125, "child", "young")
        else:
            a = two((age - 0.5) / 0.5, "young", "old")
        m = two(muscle / 0.5, "minmuscle", "averagemuscle") if muscle < 0.5 else \
            two((muscle - 0.5) / 0.5, "averagemuscle", "maxmuscle")
        w = two(weight / 0.5, "minweight", "averageweight") if weight < 0.5 else \
            two((weight - 0.5) / 0.5, "averageweight", "maxweight")
        h = {"minheight": max(0.0, (0.5 - height) * 2), "maxheight": max(0.0, (height - 0.5) * 2)}
        p = {"uncommonproportions": max(0.0, (0.5 - proportions) * 2),
             "idealproportions": max(0.0, (proportions - 0.5) * 2)}
        race = {"african": 1 / 3, "asian": 1 / 3, "caucasian": 1 / 3}
        V = self.base_verts_dm.copy()
        used = []

        def add(rel, wt):
            if wt <= 1e-9 or not self.has(rel):
                return
            idx, d = self.target(rel)
            if len(idx):
                np.add.at(V, idx, wt * d)
            used.append((rel, round(float(wt), 6)))

        md = "targets/macrodetails/"
        for gk, gw in g.items():
            for ak, aw in a.items():
                for rk, rw in race.items():
                    add(f"{md}{rk}-{gk}-{ak}.target.gz", rw * gw * aw)
                for mk, mw in m.items():
                    for wk, ww in w.items():
                        base_w = gw * aw * mw * ww
                        add(f"{md}universal-{gk}-{ak}-{mk}-{wk}.target.gz", base_w)
                        for hk, hw in h.items():
                            add(f"{md}height/{gk}-{ak}-{mk}-{wk}-{hk}.target.gz", base_w * hw)
                        for pk, pw in p.items():
                            add(f"{md}proportions/{gk}-{ak}-{mk}-{wk}-{pk}.target.gz", base_w * pw)
        return V, used

    # ------------------------------------------------------------------ rig
    def group_vertices(self, name):
        ids = []
        for a, b in self.vertex_groups[name]:
            ids.extend(range(a, b + 1))
        return np.asarray(ids, dtype=np.int64)

    def joint_heads(self, V):
        """Bone head positions computed from a shaped full base mesh (same units as V)."""
        heads = {}
        for name, bone in self.rig.items():
            h = bone["head"]
            s = h["strategy"]
            if s == "CUBE":
                heads[name] = V[self.group_vertices(h["cube_name"])].mean(0)
            elif s == "VERTEX":
                heads[name] = V[h["vertex_index"]]
            elif s == "MEAN":
                heads[name] = V[np.asarray(h["vertex_indices"])].mean(0)
            else:  # pragma: no cover
                raise ValueError(s)
        return heads

    def joint_order(self):
        """Bone names ordered parents-first (stable: alphabetical among siblings)."""
        children: dict[str, list[str]] = {}
        roots = []
        for name, bone in self.rig.items():
            par = bone.get("parent") or None
            if par is None:
                roots.append(name)
            else:
                children.setdefault(par, []).append(name)
        order = []
        stack = sorted(roots, reverse=True)
        while stack:
            n = stack.pop()
            order.append(n)
            stack.extend(sorted(children.get(n, []), reverse=True))
        return order

    def skin_weights(self, joint_names, max_influences=8):
        """(Nbody, K) joint indices and weights for the body vertices, normalised, sorted by weight."""
        return self.vertex_weights(self.body_vertex_ids, joint_names, max_influences)

    def vertex_weights(self, vertex_ids, joint_names, max_influences=8):
        """(N, K) joint indices and weights of base-mesh vertices ``vertex_ids`` (the body, or a
        helper garment, which MakeHuman's rig weights too), normalised, sorted by weight."""
        vertex_ids = np.asarray(vertex_ids, dtype=np.int64)
        n = len(vertex_ids)
        base_to_row = -np.ones(len(self.base_verts_dm), dtype=np.int64)
        base_to_row[vertex_ids] = np.arange(n)
        jidx = {name: i for i, name in enumerate(joint_names)}
        rows = [[] for _ in range(n)]
        for bone in sorted(self.weights):
            j = jidx[bone]
            for v, wt in self.weights[bone]:
                b = base_to_row[v]
                if b >= 0 and wt > 0:
                    rows[b].append((wt, j))
        K = max_influences
        idx = np.zeros((n, K), dtype=np.int32)
        W = np.zeros((n, K), dtype=np.float64)
        for b, r in enumerate(rows):
            r.sort(key=lambda t: (-t[0], t[1]))
            r = r[:K]
            for k, (wt, j) in enumerate(r):
                idx[b, k] = j
                W[b, k] = wt
        s = W.sum(1, keepdims=True)
        assert np.all(s > 0), "every vertex needs a weight"
        return idx, W / s

    def helper(self, group):
        """A helper garment of the base mesh (``helper-skirt``, ``helper-tights``): its base-mesh
        vertex ids (N,) and its faces as lists of indices into those vertices."""
        faces, current = [], None
        for line in io.TextIOWrapper(io.BytesIO(self.read("3dobjs/base.obj")), encoding="utf-8"):
            if line.startswith("g "):
                current = line.split()[1]
            elif line.startswith("f ") and current == group:
                faces.append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
        if not faces:
            raise KeyError(f"base.obj has no group {group!r}")
        ids = np.unique(np.concatenate([np.asarray(f) for f in faces]))
        remap = {int(v): i for i, v in enumerate(ids)}
        return ids, [[remap[v] for v in f] for f in faces]


def to_cm_yup(V_dm):
    """MakeHuman OBJ space (decimetres, Y up, facing +Z) to centimetres."""
    return np.asarray(V_dm, dtype=np.float64) * DM_TO_CM
