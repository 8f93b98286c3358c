"""A FAUST-style set of anny bodies: 300 people (250 train / 50 test, as the paper's FAUST experiment) with
varied phenotypes and poses, all in one topology, so vertex i of every body is the same point of the body.

anny (NAVER, Apache-2.0 code, CC0 MakeHuman assets) runs offline on CPU. Its first construction builds a
~790 MB cache (put under ``$ATLASNET_CACHE/anny`` unless ``ANNY_CACHE_DIR`` is set); later ones take 0.2 s.

Topology: ``anny-noeyes-notongue``. The default topology adds closed eyeballs and a mouth/tongue part inside
the head. We drop them: FAUST registrations have no such parts, a scanner cannot see them, and surface
sampling would put points inside the head that no reconstruction of the outer surface can match. What is left
is one closed, watertight surface of 13,348 vertices.

Frame: anny is Z-up, facing -Y, in metres. We store bodies Y-up facing +Z (FAUST's convention), still metres.

Poses: rotation vectors (degrees) per bone in anny's "local-ref" parameterisation, whose axes are the body's
rest axes (X = body's left, Y = back, Z = up), drawn uniformly within plausible joint ranges. Ranges are for
the left side; the right side mirrors them (Y and Z components change sign).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .dataset import DEFAULT_N_POINTS, Record, ShapeDataset
from .paths import atomic_write, cache_root, configure_anny_cache

TOPOLOGY = "anny-noeyes-notongue"
N_BODIES, N_TRAIN = 300, 250

# Adults only: anny's age anchors are newborn -1/3, baby 0, child 1/3, young 2/3, old 1.
PHENOTYPE_RANGES = {"gender": (0.0, 1.0), "age": (0.6, 1.0), "muscle": (0.15, 0.85), "weight": (0.15, 0.85),
                    "height": (0.1, 0.9), "proportions": (0.2, 0.8)}

# bone: ((x_min, x_max), (y_min, y_max), (z_min, z_max)) in degrees, left side, rest axes (see module doc).
JOINT_RANGES = {
    "upperleg01": ((-45, 15), (-20, 3), (-10, 10)),    # -x: hip flexion (leg forward), -y: abduction
    "lowerleg01": ((0, 70), (0, 0), (0, 0)),            # +x: knee flexion
    "upperarm01": ((-50, 30), (-60, 15), (-20, 20)),    # -x: arm forward, -y: arm raised sideways from A-pose
    "lowerarm01": ((-90, 0), (0, 0), (0, 0)),           # -x: elbow flexion
    "spine03": ((-10, 25), (-12, 12), (-20, 20)),       # +x: bend forward, y: side bend, z: twist
    "neck01": ((-15, 20), (-12, 12), (-30, 30)),        # +x: nod, y: tilt, z: turn
}
# Each body's angles are scaled by one factor in this range, so the set mixes near-rest and strong poses
# (FAUST has both) instead of putting every joint near a random extreme at once.
POSE_INTENSITY = (0.3, 1.0)
MIDLINE_BONES = ("spine03", "neck01")
POSED_BONES = [b + side for b in JOINT_RANGES for side in (("",) if b in MIDLINE_BONES else (".L", ".R"))]

# anny (x, y, z) Z-up facing -Y  ->  (x, z, -y) Y-up facing +Z; a proper rotation (det +1), no mirroring.
ANNY_TO_YUP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


def load_anny():
    """The anny model in our topology (slow the very first time: builds anny's cache)."""
    configure_anny_cache()
    import anny

    return anny.Anny(topology=TOPOLOGY)


def sample_parameters(n=N_BODIES, seed=0):
    """Phenotypes [n, 6] (PHENOTYPE_RANGES order) and pose rotation vectors [n, len(POSED_BONES), 3] in
    degrees, both deterministic in ``seed``."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(list(PHENOTYPE_RANGES.values())).T
    phenotypes = rng.uniform(lo, hi, (n, len(lo)))
    rotvecs = np.zeros((n, len(POSED_BONES), 3))
    for j, bone in enumerate(POSED_BONES):
        r = np.array(JOINT_RANGES[bone.split(".")[0]], float)
        v = rng.uniform(r[:, 0], r[:, 1], (n, 3))
        if bone.endswith(".R"):
            v[:, 1:] *= -1
        rotvecs[:, j] = v
    rotvecs *= rng.uniform(*POSE_INTENSITY, n)[:, None, None]
    return phenotypes, rotvecs


def pose_bodies(model, phenotypes, rotvecs, batch_size=64):
    """Vertices [n, V, 3] float32 (Y-up, metres) of anny bodies for the given parameters."""
    import roma
    import torch

    out = []
    labels = list(PHENOTYPE_RANGES)
    with torch.no_grad():
        for s in range(0, len(phenotypes), batch_size):
            ph = torch.as_tensor(phenotypes[s:s + batch_size], dtype=model.dtype)
            rv = torch.as_tensor(np.deg2rad(rotvecs[s:s + batch_size]), dtype=model.dtype)
            b = len(ph)
            pose = {}
            for j, bone in enumerate(POSED_BONES):
                M = torch.eye(4, dtype=model.dtype).repeat(b, 1, 1)
                M[:, :3, :3] = roma.rotvec_to_rotmat(rv[:, j])
                pose[bone] = M
            result = model(pose_parameters=pose, phenotype_kwargs={k: ph[:, i] for i, k in enumerate(labels)})
            out.append(result["vertices"].numpy() @ ANNY_TO_YUP.T)
    return np.concatenate(out).astype(np.float32)


def humans_path(cache=None, n=N_BODIES, seed=0) -> Path:
    return cache_root(cache) / "humans" / f"anny_{n}_seed{seed}.npz"


def build_humans(cache=None, n=N_BODIES, seed=0, force=False, n_train=None):
    """Generate (or reuse) the body set; returns (path, seconds spent, of which anny construction)."""
    path = humans_path(cache, n, seed)
    if path.is_file() and not force:
        return path, 0.0, 0.0
    from tqdm import tqdm

    t0 = time.perf_counter()
    model = load_anny()
    t_model = time.perf_counter() - t0
    phenotypes, rotvecs = sample_parameters(n, seed)
    chunks = []
    for s in tqdm(range(0, n, 64), desc="humans: anny bodies"):
        chunks.append(pose_bodies(model, phenotypes[s:s + 64], rotvecs[s:s + 64]))
    vertices = np.concatenate(chunks)
    faces = model.faces.numpy().astype(np.int32)
    n_train = round(n * N_TRAIN / N_BODIES) if n_train is None else n_train
    import anny

    atomic_write(path, lambda tmp: np.savez(
        tmp, vertices=vertices, faces=faces, phenotypes=phenotypes.astype(np.float32),
        phenotype_labels=np.array(list(PHENOTYPE_RANGES)), rotvecs_degrees=rotvecs.astype(np.float32),
        posed_bones=np.array(POSED_BONES), n_train=np.int64(n_train), seed=np.int64(seed),
        topology=np.array(TOPOLOGY), anny_version=np.array(anny.__version__)))
    return path, time.perf_counter() - t0, t_model


def reference_human(cache=None) -> tuple[np.ndarray, np.ndarray]:
    """The template of the paper's "1 Ref. Human" row: anny's rest pose with every phenotype at the middle of
    its range, in the bodies' frame (Y-up, metres, same topology). Cached beside the body set."""
    path = cache_root(cache) / "humans" / "reference_human.npz"
    if not path.is_file():
        model = load_anny()
        mid = np.array([[(lo + hi) / 2 for lo, hi in PHENOTYPE_RANGES.values()]])
        vertices = pose_bodies(model, mid, np.zeros((1, len(POSED_BONES), 3)))[0]
        faces = model.faces.numpy().astype(np.int64)
        atomic_write(path, lambda tmp: np.savez(tmp, vertices=vertices, faces=faces))
    with np.load(path) as z:
        return z["vertices"].astype(np.float64), z["faces"].astype(np.int64)


def load_humans(cache=None, n=N_BODIES, seed=0, build=True) -> dict:
    path = humans_path(cache, n, seed)
    if not path.is_file():
        if not build:
            raise FileNotFoundError(f"{path} missing; build it with atlasnet_lib.data.build_humans()")
        build_humans(cache, n, seed)
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


class HumansDataset(ShapeDataset):
    """The anny bodies: items carry points/normals sampled on the body, plus ``vertices``/``faces`` of the
    ground-truth mesh, in correspondence across bodies (same vertex index = same body point)."""

    has_correspondences = True

    def __init__(self, root=None, split="train", n_points=DEFAULT_N_POINTS, normalization="UnitBall", seed=0,
                 n_bodies=N_BODIES, body_seed=0, **augmentation):
        data = load_humans(root, n_bodies, body_seed)
        self.vertices, self.faces = data["vertices"], data["faces"].astype(np.int64)
        n_train = int(data["n_train"])
        ids = range(n_train) if split == "train" else range(n_train, len(self.vertices))
        self.body_ids = list(ids)
        records = [Record(f"anny_{i:03d}", "human") for i in ids]
        super().__init__(records, split, n_points, normalization, seed, **augmentation)

    def raw_mesh(self, index):
        return self.vertices[self.body_ids[index]].astype(np.float64), self.faces
