"""Independent NumPy implementation of FLAME's linear blend skinning (after lbs.py of the
FLAME/SMPL-X reference code), and the writer of crates/flame's test fixtures.

    python3 tools/flame_reference.py            # rewrites crates/flame/tests/fixtures/

Writes a small random FLAME-layout model twice — as .npz with FLAME's key names, and as a
pickle with the official generic_model.pkl's structure (Python-2 byte strings, chumpy `Ch`
wrappers, a scipy `csc_matrix` regressor; stand-in classes carry the same module and class
names, so neither chumpy nor scipy is needed) — plus parameters and the expected vertices
and joints computed here in float64.
"""
import io
import os
import pickle
import struct
import sys
import types

import numpy as np

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "flame", "tests", "fixtures")
V, J, N_SHAPE, N_EXPR = 40, 5, 6, 100
PARENTS = [-1, 0, 1, 1, 1]


def rodrigues(r):
    angle = np.linalg.norm(r + 1e-8, axis=1, keepdims=True)
    d = r / angle
    c, s = np.cos(angle)[:, :, None], np.sin(angle)[:, :, None]
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    zero = np.zeros_like(x)
    K = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=1).reshape(-1, 3, 3)
    return np.eye(3)[None] + s * K + (1 - c) * (K @ K)


def lbs(betas, pose, model):
    """betas (B, K), pose (B, 3J) → vertices (B, V, 3), joints (B, J, 3)."""
    vt, sd, pd = model["v_template"], model["shapedirs"], model["posedirs"]
    jr, w, parents = model["J_regressor"], model["weights"], PARENTS
    B = betas.shape[0]
    v_shaped = vt[None] + np.einsum("bl,mkl->bmk", betas, sd)
    joints = np.einsum("bik,ji->bjk", v_shaped, jr)
    R = rodrigues(pose.reshape(-1, 3)).reshape(B, -1, 3, 3)
    feat = (R[:, 1:] - np.eye(3)).reshape(B, -1)
    v_posed = v_shaped + (feat @ pd.reshape(-1, pd.shape[2]).T).reshape(B, -1, 3)
    rel = joints.copy()
    rel[:, 1:] -= joints[:, parents[1:]]
    local = np.zeros((B, J, 4, 4))
    local[:, :, :3, :3] = R
    local[:, :, :3, 3] = rel
    local[:, :, 3, 3] = 1
    world = [local[:, 0]]
    for i in range(1, J):
        world.append(world[parents[i]] @ local[:, i])
    world = np.stack(world, axis=1)
    posed_joints = world[:, :, :3, 3].copy()
    jh = np.concatenate([joints, np.zeros((B, J, 1))], axis=2)[..., None]
    A = world.copy()
    A[:, :, :, 3:] -= world @ jh
    T = np.einsum("vj,bjmn->bvmn", w, A)
    verts = (T[:, :, :3, :3] @ v_posed[..., None])[..., 0] + T[:, :, :3, 3]
    return verts, posed_joints


def random_model(rng):
    vt = rng.normal(0, 0.05, (V, 3))
    sd = rng.normal(0, 0.01, (V, 3, N_SHAPE + N_EXPR))
    pd = rng.normal(0, 0.01, (V, 3, 9 * (J - 1)))
    jr = np.zeros((J, V))
    for j in range(J):
        idx = rng.choice(V, 4, replace=False)
        wts = rng.uniform(0.1, 1, 4)
        jr[j, idx] = wts / wts.sum()
    w = rng.uniform(0, 1, (V, J)) ** 3
    w /= w.sum(1, keepdims=True)
    f = np.stack([rng.choice(V, 3, replace=False) for _ in range(60)]).astype(np.uint32)
    return dict(v_template=vt, shapedirs=sd, posedirs=pd, J_regressor=jr, weights=w,
                kintree_table=np.array([[4294967295, 0, 1, 1, 1], [0, 1, 2, 3, 4]], dtype=np.int64),
                f=f)


# --- the official pickle's structure, without chumpy or scipy -----------------------------

def stand_in(module, name, base=object):
    parts = module.split(".")
    for i in range(1, len(parts) + 1):
        name_i = ".".join(parts[:i])
        sys.modules.setdefault(name_i, types.ModuleType(name_i))
        if i > 1:
            setattr(sys.modules[".".join(parts[:i - 1])], parts[i - 1], sys.modules[name_i])
    mod = sys.modules[module]
    cls = type(name, (base,), {})
    cls.__module__ = module
    setattr(mod, name, cls)
    return cls


Ch = stand_in("chumpy.ch", "Ch")
csc_matrix = stand_in("scipy.sparse.csc", "csc_matrix")


def ch(arr):
    o = Ch.__new__(Ch)
    o.__dict__.update({"x": arr, "_dirty_vars": set(), "_itr": None, "_depends_on_deps": {}})
    return o


def csc(dense):
    o = csc_matrix.__new__(csc_matrix)
    rows, cols = dense.shape
    data, indices, indptr = [], [], [0]
    for c in range(cols):
        nz = np.nonzero(dense[:, c])[0]
        data.extend(dense[nz, c]); indices.extend(nz); indptr.append(len(data))
    o.__dict__.update({"_shape": (rows, cols), "maxprint": 50, "format": "csc",
                       "data": np.array(data), "indices": np.array(indices, dtype=np.int32),
                       "indptr": np.array(indptr, dtype=np.int32), "_has_sorted_indices": True})
    return o


class Py2Pickler(pickle._Pickler):
    """Writes bytes as Python 2 `str` (SHORT_BINSTRING/BINSTRING), as cPickle did for FLAME."""
    dispatch = pickle._Pickler.dispatch.copy()

    def save_py2_str(self, obj):
        n = len(obj)
        if n < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([n]) + obj)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", n) + obj)
        self.memoize(obj)

    dispatch[bytes] = save_py2_str


def official_pickle(model):
    d = {
        b"v_template": ch(model["v_template"]),
        b"shapedirs": ch(model["shapedirs"]),
        b"posedirs": model["posedirs"],
        b"J_regressor": csc(model["J_regressor"]),
        b"weights": ch(model["weights"]),
        b"kintree_table": model["kintree_table"],
        b"f": model["f"],
        b"J": ch(np.einsum("ji,ik->jk", model["J_regressor"], model["v_template"])),
        b"bs_style": b"lbs",
        b"bs_type": b"lrotmin",
    }
    buf = io.BytesIO()
    Py2Pickler(buf, protocol=2).dump(d)
    # Name NumPy's reconstructor as NumPy 1.x (and so the official file) does.
    return buf.getvalue().replace(b"numpy._core.multiarray", b"numpy.core.multiarray")


def main():
    rng = np.random.default_rng(7)
    os.makedirs(OUT, exist_ok=True)
    model = random_model(rng)
    np.savez(os.path.join(OUT, "tiny_flame.npz"), n_shape=np.array([N_SHAPE]),
             **{k: (v.astype(np.float32) if v.dtype == np.float64 else v) for k, v in model.items()})
    with open(os.path.join(OUT, "tiny_flame.pkl"), "wb") as fh:
        fh.write(official_pickle(model))

    # FLAME_masks.pkl's structure: a dict of region name → index array (Python 2 pickle).
    masks = {b"lips": np.array([1, 5, 7, 30], dtype=np.int64), b"forehead": np.arange(10, 16, dtype=np.int64),
             b"eye_region": np.array([2, 3], dtype=np.int32)}
    buf = io.BytesIO()
    Py2Pickler(buf, protocol=2).dump(masks)
    with open(os.path.join(OUT, "tiny_masks.pkl"), "wb") as fh:
        fh.write(buf.getvalue().replace(b"numpy._core.multiarray", b"numpy.core.multiarray"))

    # Cases: zero, shape only, shape+expression+jaw, and every joint posed.
    m32 = {k: (v.astype(np.float32).astype(np.float64) if v.dtype == np.float64 else v)
           for k, v in model.items()}
    B = 4
    betas = np.zeros((B, N_SHAPE + N_EXPR))
    pose = np.zeros((B, 3 * J))
    betas[1, :N_SHAPE] = rng.normal(0, 1, N_SHAPE)
    betas[2:] = rng.normal(0, 1, (2, N_SHAPE + N_EXPR))
    pose[2, 6:9] = [0.3, 0.02, -0.01]
    pose[3] = rng.normal(0, 0.4, 3 * J)
    betas, pose = betas.astype(np.float32).astype(np.float64), pose.astype(np.float32).astype(np.float64)
    verts, joints = lbs(betas, pose, m32)
    np.savez(os.path.join(OUT, "tiny_flame_cases.npz"),
             shape=betas[:, :N_SHAPE].astype(np.float32), expression=betas[:, N_SHAPE:].astype(np.float32),
             pose=pose.astype(np.float32), verts=verts.astype(np.float32), joints=joints.astype(np.float32))
    print("wrote", sorted(os.listdir(OUT)))


if __name__ == "__main__":
    main()
