"""A FAUST-style set of anny bodies: 2,300 people (2,250 train / 50 test) with varied phenotypes and poses, all in
one topology, so vertex i of every body is the same point of the body.

The set (``N_BODIES`` bodies, body ids 0..N_BODIES-1):

- ids 0..299 are the original 300-body set, ``sample_parameters(300, seed)``: 0..249 train, 250..299 test (the
  paper's FAUST experiment has 50 test bodies too). The 50 test bodies are stored losslessly (float32), bitwise what
  the 300-body set had, and keep their names (``anny_250``..``anny_299``) and normalisation, so numbers and figures
  compare across versions.
- ids 300.. are extra training bodies, ``extra_parameters(N_BODIES - 300, seed)``: the same phenotype/pose ranges
  (so the test bodies lie inside the training distribution), each body from its own generator (child k of
  ``SeedSequence(seed)``), so a smaller set's extra bodies are a prefix of a larger one's.

Storage (``$ATLASNET_CACHE/humans/anny_2300_seed0_v2.npz``, np.savez_compressed, written atomically): training
vertices as int16 multiples of ``VERTEX_STEP`` = 2^-14 m (a fixed grid spanning +-2 m, so a body decodes the same in
every set), i.e. at most ``MAX_QUANTIZATION_ERROR`` = 2^-15 m = 0.0305 mm from anny's float32 vertices (the build
checks it and stores the largest error it found, ``quantization_max_error_m``; decoding is exact in float32). They are
stored as residuals from the mean body with low and high bytes apart: the high bytes vary little and compress well,
the low bytes are nearly random. ``benchmarks/preprocess.py --only humans`` times the build and sizes the file. The
file also holds each body's UnitBall and BoundingBox normalisation, computed at build time exactly as
``ShapeDataset.normalization_of`` would (from a 30k-point surface sample per body), so a training set does not compute
them during its first epoch. In memory a dataset keeps the int16 training vertices (shared by every dataset of the
same file) and decodes one body per item. ``n_bodies=300`` builds the original 250 / 50 set in this format.

anny (NAVER, Apache-2.0 code, CC0 MakeHuman assets) runs offline on CPU. Its first construction builds a large model
cache (put under ``$ATLASNET_CACHE/anny`` unless ``ANNY_CACHE_DIR`` is set), which later constructions reuse.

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

import functools
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..files import atomic_write
from .dataset import DEFAULT_N_POINTS, Record, ShapeDataset
from .paths import cache_root, configure_anny_cache
from .sampling import normalization_cloud
from .transforms import normalization_params

TOPOLOGY = "anny-noeyes-notongue"
N_BASE, N_BASE_TRAIN = 300, 250  # the original set: sample_parameters(300, seed), 250 train / 50 test
N_TEST = N_BASE - N_BASE_TRAIN  # 50: ids 250..299 in every set
N_BODIES = 2300  # the default set: the original 300 + 2,000 extra training bodies
N_TRAIN = N_BODIES - N_TEST  # 2,250
FORMAT_VERSION = 2
VERTEX_STEP = 2.0**-14  # metres: training vertices are int16 multiples of it (+-2 m)
MAX_QUANTIZATION_ERROR = VERTEX_STEP / 2  # 2^-15 m = 0.0305 mm
STORED_NORMALIZATIONS = ("UnitBall", "BoundingBox")

# Adults only: anny's age anchors are newborn -1/3, baby 0, child 1/3, young 2/3, old 1.
PHENOTYPE_RANGES = {
    "gender": (0.0, 1.0),
    "age": (0.6, 1.0),
    "muscle": (0.15, 0.85),
    "weight": (0.15, 0.85),
    "height": (0.1, 0.9),
    "proportions": (0.2, 0.8),
}

# bone: ((x_min, x_max), (y_min, y_max), (z_min, z_max)) in degrees, left side, rest axes (see module doc).
JOINT_RANGES = {
    "upperleg01": ((-45, 15), (-20, 3), (-10, 10)),  # -x: hip flexion (leg forward), -y: abduction
    "lowerleg01": ((0, 70), (0, 0), (0, 0)),  # +x: knee flexion
    "upperarm01": ((-50, 30), (-60, 15), (-20, 20)),  # -x: arm forward, -y: arm raised sideways from A-pose
    "lowerarm01": ((-90, 0), (0, 0), (0, 0)),  # -x: elbow flexion
    "spine03": ((-10, 25), (-12, 12), (-20, 20)),  # +x: bend forward, y: side bend, z: twist
    "neck01": ((-15, 20), (-12, 12), (-30, 30)),  # +x: nod, y: tilt, z: turn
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
    # imported here, not at the top: anny (and warp) are slow to import, and loaded when bodies are generated
    import anny

    return anny.Anny(topology=TOPOLOGY)


def sample_parameters(n=N_BASE, seed=0):
    """Draw the parameters of ``n`` bodies: phenotypes uniform in ``PHENOTYPE_RANGES``, poses uniform in
    ``JOINT_RANGES`` (right side mirrored) scaled by one ``POSE_INTENSITY`` factor per body.

    Args:
        n: how many bodies.
        seed: anything ``np.random.default_rng`` takes; the draw is deterministic in it.

    Returns:
        (phenotypes float64 [n, 6] in ``PHENOTYPE_RANGES`` order, rotation vectors float64
        [n, len(POSED_BONES), 3] in degrees, in anny's local-ref axes).
    """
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
    """Pose and shape anny bodies: their vertices for the given parameters.

    Args:
        model: the anny model (:func:`load_anny`).
        phenotypes: [n, 6] in ``PHENOTYPE_RANGES`` order.
        rotvecs: [n, len(POSED_BONES), 3] rotation vectors in degrees, one per ``POSED_BONES`` bone.
        batch_size: bodies per call of the model.

    Returns:
        float32 [n, V, 3]: vertices in the stored frame (Y-up, facing +Z, metres).
    """
    # imported here, not at the top: anny's rotation library: loaded with the bodies
    import roma

    out = []
    labels = list(PHENOTYPE_RANGES)
    with torch.no_grad():
        for s in range(0, len(phenotypes), batch_size):
            ph = torch.as_tensor(phenotypes[s : s + batch_size], dtype=model.dtype)
            rv = torch.as_tensor(np.deg2rad(rotvecs[s : s + batch_size]), dtype=model.dtype)
            b = len(ph)
            pose = {}
            for j, bone in enumerate(POSED_BONES):
                M = torch.eye(4, dtype=model.dtype).repeat(b, 1, 1)
                M[:, :3, :3] = roma.rotvec_to_rotmat(rv[:, j])
                pose[bone] = M
            result = model(pose_parameters=pose, phenotype_kwargs={k: ph[:, i] for i, k in enumerate(labels)})
            out.append(result["vertices"].numpy() @ ANNY_TO_YUP.T)
    return np.concatenate(out).astype(np.float32)


def extra_parameters(n, seed=0):
    """Parameters of the ``n`` extra training bodies (ids 300..), as :func:`sample_parameters` returns them.

    Same ranges, but extra body k is drawn by its own generator, child k of ``SeedSequence(seed)``
    (``SeedSequence(seed).spawn(k + 1)[k]``), a stream independent of the base set's ``default_rng(seed)``: the
    first m of n extra bodies are the m extra bodies, so a smaller set's extras are a prefix of a larger one's."""
    draws = [sample_parameters(1, np.random.SeedSequence(seed, spawn_key=(k,))) for k in range(n)]
    if not draws:
        return np.zeros((0, len(PHENOTYPE_RANGES))), np.zeros((0, len(POSED_BONES), 3))
    return np.concatenate([d[0] for d in draws]), np.concatenate([d[1] for d in draws])


def set_parameters(n=N_BODIES, seed=0):
    """(phenotypes [n, 6], rotvecs [n, bones, 3]) of bodies 0..n-1 of the set: the base 300, then the extras."""
    split_ids(n)
    base, extra = sample_parameters(N_BASE, seed), extra_parameters(n - N_BASE, seed)
    return np.concatenate([base[0], extra[0]]), np.concatenate([base[1], extra[1]])


def split_ids(n=N_BODIES):
    """(train ids, test ids) of the n-body set: test = 250..299 always, train = 0..249 then 300..n-1."""
    if n < N_BASE:
        raise ValueError(f"the body set has at least the original {N_BASE} bodies (got n={n})")
    return (
        np.concatenate([np.arange(N_BASE_TRAIN), np.arange(N_BASE, n)]).astype(np.int64),
        np.arange(N_BASE_TRAIN, N_BASE, dtype=np.int64),
    )


def quantize(V):
    """Vertices (metres) -> int16 multiples of VERTEX_STEP, each coordinate within MAX_QUANTIZATION_ERROR."""
    V = np.asarray(V)
    # float32 stays float32 (dividing by a power of two is exact), anything else goes through float64
    q = np.rint((V if V.dtype == np.float32 else V.astype(np.float64)) / np.float32(VERTEX_STEP))
    if q.size and np.abs(q).max() > np.iinfo(np.int16).max:
        raise ValueError(f"a vertex lies {np.abs(V).max():.2f} m from the origin, beyond the int16 grid (+-2 m)")
    return q.astype(np.int16)


def dequantize(q, step=VERTEX_STEP):
    """int16 grid -> float32 metres; exact (an int16 times a power of two is a float32)."""
    return np.asarray(q).astype(np.float32) * np.float32(step)


def _pack(q):
    """int16 [n, V, 3] -> (reference int16 [V, 3], low bytes, high bytes uint8 [n, 3, V]) of the residuals from the
    reference (the rounded mean body) in int16 wrap-around arithmetic, which ``_unpack`` undoes exactly. zlib
    compresses the split high bytes well (they vary little); the low bytes are nearly random."""
    ref = np.rint(q.mean(0)).astype(np.int16) if len(q) else np.zeros(q.shape[1:], np.int16)
    r = np.ascontiguousarray((q - ref).transpose(0, 2, 1), dtype="<i2")
    b = r.view(np.uint8).reshape(*r.shape, 2)
    return ref, np.ascontiguousarray(b[..., 0]), np.ascontiguousarray(b[..., 1])


def _unpack(ref, lo, hi):
    r = np.stack([lo, hi], -1).view("<i2")[..., 0]  # [n, 3, V]
    out = np.empty((r.shape[0], r.shape[2], 3), np.int16)
    np.add(r.transpose(0, 2, 1), ref, out=out)  # wraps back exactly
    return out


def humans_path(cache=None, n=N_BODIES, seed=0) -> Path:
    """Where the ``n``-body set of ``seed`` is stored: ``<cache>/humans/anny_<n>_seed<seed>_v<FORMAT_VERSION>.npz``."""
    return cache_root(cache) / "humans" / f"anny_{n}_seed{seed}_v{FORMAT_VERSION}.npz"


def build_humans(cache=None, n=N_BODIES, seed=0, force=False, n_train=None):
    """Generate (or reuse) the ``n``-body set (see the module docstring) and write it atomically.

    Args:
        cache: the cache folder (default: ``$ATLASNET_CACHE``).
        n: bodies in the set, at least ``N_BASE`` (300).
        seed: seed of the bodies' parameters.
        force: rebuild even when the file exists.
        n_train: accepted for compatibility; it must be ``n - 50`` (the test bodies are fixed).

    Returns:
        (path of the file, wall time of the build in seconds, the part of it spent constructing anny); both
        times are 0.0 when the file was reused.
    """
    train_ids, test_ids = split_ids(n)
    if n_train is not None and n_train != len(train_ids):
        raise ValueError(
            f"the {n}-body set has {len(train_ids)} training bodies (the test bodies are fixed), not n_train={n_train}"
        )
    path = humans_path(cache, n, seed)
    if path.is_file() and not force:
        return path, 0.0, 0.0

    t0 = time.perf_counter()
    model = load_anny()
    t_model = time.perf_counter() - t0
    faces = model.faces.numpy().astype(np.int32)
    phenotypes, rotvecs = set_parameters(n, seed)
    # Posed in the 300-body set's batches (0..63, ..., 256..299), then the extras; anny's output is bitwise the same
    # whatever the batch here, but the test bodies should not depend on it even in principle.
    starts = [(s, min(s + 64, N_BASE)) for s in range(0, N_BASE, 64)]
    starts += [(s, min(s + 64, n)) for s in range(N_BASE, n, 64)]
    vertices = np.concatenate(
        [pose_bodies(model, phenotypes[s:e], rotvecs[s:e]) for s, e in tqdm(starts, desc="humans: anny bodies")]
    )
    test_vertices = vertices[test_ids]
    vertices = vertices[train_ids]
    q = quantize(vertices)
    decoded = dequantize(q)
    max_error = float(np.abs(decoded - vertices).max()) if len(q) else 0.0
    del vertices
    if max_error > MAX_QUANTIZATION_ERROR:
        raise AssertionError(f"quantisation error {max_error} m above its bound {MAX_QUANTIZATION_ERROR} m")
    # What every body's dataset item is normalised by: ShapeDataset.normalization_of on the stored vertices.
    F = faces.astype(np.int64)
    norms = {mode: np.zeros((n, 4)) for mode in STORED_NORMALIZATIONS}
    stored = [*zip(train_ids, decoded), *zip(test_ids, test_vertices)]
    for i, V in tqdm(stored, desc="humans: normalisation"):
        cloud = normalization_cloud(V.astype(np.float64), F)
        for mode in STORED_NORMALIZATIONS:
            center, scale = normalization_params(cloud, mode)
            norms[mode][i, :3], norms[mode][i, 3] = center, scale
    reference, lo, hi = _pack(q)
    del q, decoded
    # imported here, not at the top: anny (and warp) are slow to import, and loaded when bodies are generated
    import anny

    arrays = dict(
        format_version=np.int64(FORMAT_VERSION),
        faces=faces,
        train_ids=train_ids,
        test_ids=test_ids,
        n_train=np.int64(len(train_ids)),
        seed=np.int64(seed),
        phenotypes=phenotypes.astype(np.float32),
        phenotype_labels=np.array(list(PHENOTYPE_RANGES)),
        rotvecs_degrees=rotvecs.astype(np.float32),
        posed_bones=np.array(POSED_BONES),
        test_vertices=test_vertices,
        train_reference=reference,
        train_residual_lo=lo,
        train_residual_hi=hi,
        vertex_step=np.float64(VERTEX_STEP),
        quantization_max_error_m=np.float64(max_error),
        topology=np.array(TOPOLOGY),
        anny_version=np.array(anny.__version__),
        **{f"normalization_{mode}": v for mode, v in norms.items()},
    )
    atomic_write(path, lambda tmp: np.savez_compressed(tmp, **arrays))
    return path, time.perf_counter() - t0, t_model


def reference_human(cache=None) -> tuple[np.ndarray, np.ndarray]:
    """The template of the paper's "1 Ref. Human" row: anny's rest pose with every phenotype at the middle of
    its range, in the bodies' frame (Y-up, metres, same topology). Cached beside the body set.

    Returns:
        (vertices float64 [V, 3], faces int64 [m, 3]).
    """
    path = cache_root(cache) / "humans" / "reference_human.npz"
    if not path.is_file():
        model = load_anny()
        mid = np.array([[(lo + hi) / 2 for lo, hi in PHENOTYPE_RANGES.values()]])
        vertices = pose_bodies(model, mid, np.zeros((1, len(POSED_BONES), 3)))[0]
        faces = model.faces.numpy().astype(np.int64)
        atomic_write(path, lambda tmp: np.savez(tmp, vertices=vertices, faces=faces))
    with np.load(path) as z:
        return z["vertices"].astype(np.float64), z["faces"].astype(np.int64)


@functools.lru_cache(maxsize=2)
def _read(path: str, mtime_ns: int, size: int) -> dict:
    """The stored set with the training vertices decoded to int16 [n_train, V, 3]; read-only arrays shared by
    every dataset made from the same file (a train and a train-for-evaluation set keep one copy)."""
    with np.load(path) as z:
        d = {k: z[k] for k in z.files if not k.startswith("train_re")}
        d["train_q"] = _unpack(z["train_reference"], z["train_residual_lo"], z["train_residual_hi"])
    for v in d.values():
        v.setflags(write=False)
    return d


def read_humans(cache=None, n=N_BODIES, seed=0, build=True) -> dict:
    """The stored ``n``-body set as it is on disk, built first if missing and ``build`` (else
    ``FileNotFoundError``).

    Returns:
        dict of read-only arrays shared by every caller (one copy per file in memory): the file's arrays, with the
        training vertices decoded to int16 ``train_q`` [n_train, V, 3] (metres = ``train_q * vertex_step``) and
        the test bodies' float32 ``test_vertices``. :func:`load_humans` gives plain float32 vertices of every body.
    """
    path = humans_path(cache, n, seed)
    if not path.is_file():
        if not build:
            raise FileNotFoundError(f"{path} missing; build it with atlasnet_lib.data.build_humans()")
        build_humans(cache, n, seed)
    st = path.stat()
    return _read(str(path), st.st_mtime_ns, st.st_size)


def load_humans(cache=None, n=N_BODIES, seed=0, build=True) -> dict:
    """The ``n``-body set as writable arrays indexed by body id (built first if missing and ``build``).

    Returns:
        dict: ``vertices`` float32 [n, V, 3] in metres (training bodies decoded from the int16 grid, test bodies as
        stored), ``faces`` [m, 3], ``phenotypes`` [n, 6], ``rotvecs_degrees`` [n, bones, 3], ``train_ids``,
        ``test_ids``, ``n_train``, ``normalization_<mode>`` [n, 4] (center, scale), and the build's metadata.
    """
    d = read_humans(cache, n, seed, build)
    out = {k: np.array(v) for k, v in d.items() if k not in ("train_q", "test_vertices")}
    V = np.empty((len(d["phenotypes"]), *d["test_vertices"].shape[1:]), np.float32)
    V[d["train_ids"]] = dequantize(d["train_q"], float(d["vertex_step"]))
    V[d["test_ids"]] = d["test_vertices"]
    out["vertices"] = V
    return out


class HumansDataset(ShapeDataset):
    """The anny bodies: items carry points/normals sampled on the body, plus ``vertices``/``faces`` of the
    ground-truth mesh, in correspondence across bodies (same vertex index = same body point).

    ``body_ids[i]`` is item i's body id in ``load_humans``'s arrays (the test bodies are ids 250..299 in every
    set). Normalisation parameters come from the file (the values ``ShapeDataset.normalization_of`` computes,
    precomputed); the training vertices stay int16 in memory and are decoded per item. The set is built on first
    use.

    Args:
        root: the cache folder holding ``humans/`` (default: ``$ATLASNET_CACHE``).
        split: ``"train"`` or ``"test"``.
        n_points, normalization, seed: as :class:`ShapeDataset`.
        n_bodies, body_seed: which set (default: the 2,300 bodies of seed 0, 2,250 train / 50 test;
            ``n_bodies=300``: the original 250 / 50 set).
        **augmentation: :class:`ShapeDataset`'s keyword arguments; ``shape_mixing`` is refused (it would break
            the correspondences).
    """

    has_correspondences = True

    def __init__(
        self,
        root=None,
        split="train",
        n_points=DEFAULT_N_POINTS,
        normalization="UnitBall",
        seed=0,
        n_bodies=N_BODIES,
        body_seed=0,
        **augmentation,
    ):
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        d = read_humans(root, n_bodies, body_seed)
        self.faces = d["faces"].astype(np.int64)
        self.vertices = d["train_q"] if split == "train" else d["test_vertices"]
        self.vertex_step = float(d["vertex_step"]) if split == "train" else None
        self.body_ids = [int(i) for i in d[f"{split}_ids"]]
        self._stored_params = d.get(f"normalization_{normalization}")
        records = [Record(f"anny_{i:03d}", "human") for i in self.body_ids]
        super().__init__(records, split, n_points, normalization, seed, **augmentation)

    def raw_mesh(self, index):
        """Body ``index``'s mesh (V float64 [n, 3] in metres, F int64 [m, 3]), decoded from the int16 grid for
        training bodies."""
        V = self.vertices[index]
        if self.vertex_step is not None:
            V = dequantize(V, self.vertex_step)
        return V.astype(np.float64), self.faces

    def normalization_of(self, index):
        """(center [3], scale) of body ``index``, as :meth:`ShapeDataset.normalization_of`: read from the file where
        it stores the normalisation, else computed."""
        if index not in self._params and self._stored_params is not None:
            row = self._stored_params[self.body_ids[index]]
            self._params[index] = (row[:3].copy(), float(row[3]))
        return super().normalization_of(index)
