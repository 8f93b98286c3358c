"""The CC0 "ShapeNet-lite" object set: manifest, canonical pose, and preprocessing into AtlasNet's layout.

Canonical pose is ShapeNetCore's: +Y up and the object's front towards -Z (the convention ShapeNetCore v2
documents). The source files are Y-up already but face different ways, so every file gets one rotation about
+Y; ``orientation.csv`` (next to this module) records, per file, which way the source faced, the yaw applied
and the evidence seen on the raw contact sheets. Quaternius files are in centimetres, Kenney's in metres:
``scale`` brings both to metres (normalisation makes this cosmetic, but Identity normalisation keeps it).
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..checks import InputError
from ..files import atomic_write
from ..viz import raycast
from . import formats, scanner
from .meshes import Mesh, load_mesh
from .paths import cache_root, data_root

ORIENTATION_TABLE = Path(__file__).with_name("orientation.csv")
INDEX_FILE = "objects_index.csv"  # in the cache root: which source file and pose made each cached shape


@dataclass(frozen=True)
class ObjectEntry:
    """One file of the object set with its category and the pose (``orientation.csv``) that makes it canonical."""

    file: str  # relative to the data root, e.g. "chair/kenney_chair.glb"
    category: str
    synset: str
    shape_id: str  # file stem, the <id> of the AtlasNet layout
    yaw_degrees: float
    scale: float


def read_manifest(root=None) -> list[dict]:
    """The rows of the object set's ``manifest.csv`` (under ``root``, default ``$ATLASNET_DATA``), as dicts."""
    with open(data_root(root) / "manifest.csv", newline="") as f:
        return list(csv.DictReader(f))


def read_orientation_table() -> dict[str, dict]:
    """``orientation.csv`` (next to this module) by file: each row's yaw, scale and the evidence for them."""
    with open(ORIENTATION_TABLE, newline="") as f:
        return {row["file"]: row for row in csv.DictReader(f)}


def list_objects(root=None, categories=None) -> list[ObjectEntry]:
    """Every file of the object set under ``root`` (default ``$ATLASNET_DATA``) in manifest order, with its pose;
    ``categories``: only those."""
    pose = read_orientation_table()
    out = []
    for row in read_manifest(root):
        if categories is not None and row["category"] not in categories:
            continue
        p = pose[row["file"]]
        out.append(
            ObjectEntry(
                row["file"],
                row["category"],
                row["synset"],
                Path(row["file"]).stem,
                float(p["yaw_degrees"]),
                float(p["scale"]),
            )
        )
    return out


def yaw_matrix(degrees: float) -> np.ndarray:
    """Rotation about +Y (right-handed): yaw 90 takes +X to -Z."""
    c, s = np.cos(np.deg2rad(degrees)), np.sin(np.deg2rad(degrees))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def canonical_mesh(path, yaw_degrees=0.0, scale=1.0) -> Mesh:
    """Load a mesh and put it in canonical pose: vertices rotated by ``yaw_degrees`` about +Y
    (:func:`yaw_matrix`), then multiplied by ``scale``. Raises ``InputError`` naming the file on bad input."""
    mesh = load_mesh(path)
    mesh.V = (mesh.V @ yaw_matrix(yaw_degrees).T) * scale
    return mesh


def split_names(names, seed=0, train_fraction=0.8):
    """Deterministic train/test split of one category: (sorted train names, sorted test names).

    A seeded shuffle of the sorted names, ``train_fraction`` of them train (at least one test shape when there are
    two or more). A shuffle rather than the official sorted cut, because sorted names here put all Kenney models
    first."""
    names = sorted(names)
    order = np.random.default_rng(seed).permutation(len(names))
    n_train = len(names) if len(names) < 2 else min(len(names) - 1, max(1, round(train_fraction * len(names))))
    return sorted(names[i] for i in order[:n_train]), sorted(names[i] for i in order[n_train:])


def _shape_done(cache, entry, n_views) -> bool:
    return (
        formats.points_path(cache, entry.synset, entry.shape_id).is_file()
        and (formats.rendering_dir(cache, entry.synset, entry.shape_id) / "rendering_metadata.txt").is_file()
        and formats.count_renders(formats.rendering_dir(cache, entry.synset, entry.shape_id)) >= n_views
    )


def _seed_of(seed, shape_id):
    # Stable per-shape seed (Python's hash() is salted per process).
    return [seed, int.from_bytes(shape_id.encode()[:16].ljust(16, b"\0"), "little") % (2**63)]


def preprocess_one(args):
    """Scan and render one object into the cache (one job of :func:`preprocess_objects`' pool).

    ``args`` is one tuple, (entry, source path, cache, n_points, n_views, seed), so that ``Pool.imap`` can pass it.
    Returns (entry, wall time in seconds, the ``InputError`` message or None); other errors propagate."""
    entry, source, cache, n_points, n_views, seed = args
    t0 = time.perf_counter()
    try:
        mesh = canonical_mesh(source, entry.yaw_degrees, entry.scale)
        pts, nrm = scanner.virtual_scan(mesh.V, mesh.F, n_points=n_points, seed=_seed_of(seed, entry.shape_id))
        formats.write_points(formats.points_path(cache, entry.synset, entry.shape_id), pts, nrm)
        images, views = raycast.render_views(
            mesh.V, mesh.F, mesh.colors, n_views=n_views, seed=_seed_of(seed + 1, entry.shape_id)
        )
        formats.write_renders(
            formats.rendering_dir(cache, entry.synset, entry.shape_id), images, views, raycast.metadata_lines(views)
        )
    except InputError as exc:
        return entry, time.perf_counter() - t0, str(exc)
    return entry, time.perf_counter() - t0, None


def preprocess_objects(
    root=None,
    cache=None,
    categories=None,
    *,
    n_points=scanner.N_POINTS,
    n_views=raycast.N_VIEWS,
    seed=0,
    workers=2,
    force=False,
    entries=None,
    progress=True,
):
    """Build (or reuse) the object cache in AtlasNet's layout, with its index and ``split.json``.

    A shape is redone when its files are missing or incomplete, or when ``orientation.csv`` changed its pose. A
    file that fails to load (InputError) is skipped and listed in the printed report, never silently.

    Args:
        root: the object set (default: ``$ATLASNET_DATA``).
        cache: the cache folder (default: ``$ATLASNET_CACHE``).
        categories: only these categories (default: all).
        n_points: points of each scan (:func:`~atlasnet_lib.data.scanner.virtual_scan`).
        n_views: renders per shape (:func:`~atlasnet_lib.viz.raycast.render_views`).
        seed: seed of the scans and renders (per shape, by its id).
        workers: processes (more than 1: a fork pool).
        force: redo every shape.
        entries: the :class:`ObjectEntry` s to process instead of the manifest's (``root`` may then be None).
        progress: show a progress bar.

    Returns:
        dict: ``seconds`` (wall time, in seconds), ``processed`` and ``reused`` (shape counts), ``skipped``
        ([(file, message)]) and ``cache`` (the folder, str).
    """
    cache = cache_root(cache)
    root_path = data_root(root) if entries is None else (Path(root) if root else None)
    entries = list_objects(root, categories) if entries is None else entries
    index = read_index(cache)

    def stale(e):  # cached under another pose (orientation.csv edited): redo it
        row = index.get(f"{e.synset}/{e.shape_id}")
        return row is not None and (float(row["yaw_degrees"]), float(row["scale"])) != (e.yaw_degrees, e.scale)

    todo = [e for e in entries if force or stale(e) or not _shape_done(cache, e, n_views)]
    jobs = [(e, str(root_path / e.file), str(cache), n_points, n_views, seed) for e in todo]
    skipped, t0 = [], time.perf_counter()
    if jobs:
        if workers > 1 and len(jobs) > 1:
            with get_context("fork").Pool(workers) as pool:
                results = list(
                    tqdm(
                        pool.imap_unordered(preprocess_one, jobs),
                        total=len(jobs),
                        desc="objects: scan + render",
                        disable=not progress,
                    )
                )
        else:
            results = [preprocess_one(j) for j in tqdm(jobs, desc="objects: scan + render", disable=not progress)]
        skipped = [(e.file, err) for e, _, err in results if err]
    ok = [e for e in entries if e.file not in {f for f, _ in skipped}]
    _write_index(cache, ok, root_path, seed)
    if skipped:
        print(f"preprocess_objects: skipped {len(skipped)} file(s):")
        for _, err in skipped:
            print(f"  - {err}")
    return {
        "seconds": time.perf_counter() - t0,
        "processed": len(jobs) - len(skipped),
        "reused": len(entries) - len(jobs),
        "skipped": skipped,
        "cache": str(cache),
    }


def _write_index(cache, entries, root_path, seed):
    """objects_index.csv (source file and pose of each cached shape, for ground-truth meshes) and split.json.

    Rows already in the index (shapes cached by an earlier run) are kept, so the index always describes the
    whole cache; the split is recomputed from all of them.
    """
    rows = read_index(cache)
    for e in entries:
        rows[f"{e.synset}/{e.shape_id}"] = {
            "synset": e.synset,
            "shape_id": e.shape_id,
            "category": e.category,
            "file": e.file,
            "source": str(root_path / e.file) if root_path else e.file,
            "yaw_degrees": e.yaw_degrees,
            "scale": e.scale,
        }
    fields = ["synset", "shape_id", "category", "file", "source", "yaw_degrees", "scale"]

    def write_csv(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(rows[k] for k in sorted(rows))

    atomic_write(Path(cache) / INDEX_FILE, write_csv)
    by_synset = {}
    for key in sorted(rows):
        synset, shape_id = key.split("/")
        by_synset.setdefault(synset, []).append(shape_id)
    split = {"rule": f"per category, seeded (seed={seed}) shuffle of sorted ids, 80% train", "train": [], "test": []}
    for synset, ids in by_synset.items():
        train, test = split_names(ids, seed=seed)
        split["train"] += [f"{synset}/{i}" for i in train]
        split["test"] += [f"{synset}/{i}" for i in test]
    atomic_write(Path(cache) / "split.json", lambda tmp: Path(tmp).write_text(json.dumps(split, indent=1)))


def read_index(cache) -> dict[str, dict]:
    """The cache's ``objects_index.csv`` by ``"<synset>/<shape_id>"``: each cached shape's source file and pose
    (empty when there is no index)."""
    path = Path(cache) / INDEX_FILE
    if not path.is_file():
        return {}
    with open(path, newline="") as f:
        return {f"{r['synset']}/{r['shape_id']}": r for r in csv.DictReader(f)}
