"""File layouts on disk: AtlasNet's ShapeNet cache, FAUST, and "a folder of meshes".

AtlasNet layout (the official ``dataset/data`` folder, which this package also writes for the CC0 objects):

    ShapeNetV1PointCloud/<synset>/<id>.points.ply.npy       float32 [N, 6] xyz + unit normals ([N, 3] accepted)
    ShapeNetV1Renderings/<synset>/<id>/rendering/00.png..23.png    137×137 RGBA (3D-R2N2)
    ShapeNetV1Renderings/<synset>/<id>/rendering/rendering_metadata.txt
    split.json (ours, optional)  {"train": ["<synset>/<id>", ...], "test": [...]}; without it the official rule
                                 applies: per category, the first 80% of the sorted file names train.

FAUST (Bogo et al. 2014): ``training/registrations/tr_reg_000..099.ply`` (6890-vertex meshes in
correspondence), ``training/scans/tr_scan_000..099.ply`` and ``test/scans/test_scan_000..199.ply`` (raw scans).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
from PIL import Image

from ..checks import InputError
from ..files import atomic_write

# The 13 ShapeNetCore v1 categories AtlasNet uses (names as the official code's taxonomy.json shortens them).
CATEGORY_SYNSETS = {
    "airplane": "02691156",
    "bench": "02828884",
    "cabinet": "02933112",
    "car": "02958343",
    "chair": "03001627",
    "display": "03211117",
    "lamp": "03636649",
    "loudspeaker": "03691459",
    "rifle": "04090263",
    "sofa": "04256520",
    "table": "04379243",
    "telephone": "04401088",
    "vessel": "04530566",
}
SYNSET_CATEGORIES = {v: k for k, v in CATEGORY_SYNSETS.items()}
POINTS_DIR, RENDERINGS_DIR = "ShapeNetV1PointCloud", "ShapeNetV1Renderings"
POINTS_SUFFIX = ".points.ply.npy"


def points_path(root, synset, shape_id) -> Path:
    """``<root>/ShapeNetV1PointCloud/<synset>/<shape_id>.points.ply.npy``: a shape's cached cloud."""
    return Path(root) / POINTS_DIR / synset / f"{shape_id}{POINTS_SUFFIX}"


def rendering_dir(root, synset, shape_id) -> Path:
    """``<root>/ShapeNetV1Renderings/<synset>/<shape_id>/rendering``: the folder of a shape's renders."""
    return Path(root) / RENDERINGS_DIR / synset / shape_id / "rendering"


def write_points(path, points, normals) -> Path:
    """Write ``points`` and unit ``normals`` ([N, 3] each) as one float32 [N, 6] ``.npy`` at ``path`` (atomically);
    returns the path."""
    data = np.concatenate([points, normals], axis=1).astype(np.float32)
    return atomic_write(path, lambda tmp: np.save(tmp, data))


def read_points(path):
    """(points [N,3] float32, normals [N,3] float32 or None) from an AtlasNet ``.points.ply.npy``."""
    data = np.load(path)
    if data.ndim != 2 or data.shape[1] not in (3, 6):
        raise InputError(f"{path}: expected an [N, 3] or [N, 6] array, got {data.shape}")
    data = data.astype(np.float32, copy=False)
    return data[:, :3], (data[:, 3:6] if data.shape[1] == 6 else None)


def write_renders(directory, images, views, metadata_text) -> None:
    """Write one folder of renders: ``00.png``.. then ``rendering_metadata.txt`` last, so its presence means the
    folder is complete.

    Args:
        directory: the folder (created).
        images: uint8 RGBA [n, H, W, 4] (or a sequence of [H, W, 4]).
        views: the views of the images; not written here (their text is ``metadata_text``).
        metadata_text: the content of ``rendering_metadata.txt``
            (:func:`atlasnet_lib.viz.raycast.metadata_lines`).
    """
    directory = Path(directory)
    for k, image in enumerate(images):
        atomic_write(directory / f"{k:02d}.png", lambda tmp, im=image: Image.fromarray(im, "RGBA").save(tmp))
    atomic_write(directory / "rendering_metadata.txt", lambda tmp: Path(tmp).write_text(metadata_text))


def count_renders(directory) -> int:
    """How many ``NN.png`` renders ``directory`` holds (0 if it does not exist)."""
    return len([p for p in Path(directory).glob("[0-9][0-9].png")]) if Path(directory).is_dir() else 0


def read_render(directory, index) -> np.ndarray:
    """Rendering ``index`` (``<directory>/<index:02d>.png``) as uint8 RGBA [H, W, 4]."""
    return np.asarray(Image.open(Path(directory) / f"{index:02d}.png").convert("RGBA"))


def read_render_view(directory, index) -> tuple[float, ...]:
    """Row ``index`` of ``rendering_metadata.txt``: (azimuth, elevation, in-plane rotation, distance, field of
    view) of rendering ``index``, as 3D-R2N2 and :func:`atlasnet_lib.viz.raycast.metadata_lines` write it."""
    path = Path(directory) / "rendering_metadata.txt"
    if not path.is_file():
        raise InputError(f"{path}: no such file (the renders' camera parameters)")
    rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
    if not 0 <= index < len(rows):
        raise InputError(f"{path}: no row {index} (it has {len(rows)} views)")
    try:
        values = tuple(float(v) for v in rows[index])
    except ValueError:
        raise InputError(f"{path}: row {index} is not numbers: {' '.join(rows[index])!r}") from None
    if len(values) != 5:
        raise InputError(
            f"{path}: row {index} has {len(values)} values, expected 5 (azimuth elevation in-plane "
            "distance field-of-view)"
        )
    return values


def composite_on_white(rgba: np.ndarray) -> np.ndarray:
    """uint8 RGBA [H,W,4] -> float32 RGB [3,H,W] in [0,1], transparent background made white."""
    x = rgba.astype(np.float32) / 255.0
    rgb = x[..., :3] * x[..., 3:] + (1.0 - x[..., 3:])
    return np.ascontiguousarray(rgb.transpose(2, 0, 1))


def list_atlasnet(root, categories=None):
    """[(category, synset, id)] of every point cloud under ``root/ShapeNetV1PointCloud``, sorted."""
    base = Path(root) / POINTS_DIR
    if not base.is_dir():
        raise FileNotFoundError(f"{base} does not exist (expected AtlasNet's ShapeNetV1PointCloud layout)")
    wanted = None if categories is None else {CATEGORY_SYNSETS.get(c, c) for c in categories}
    out = []
    for synset_dir in sorted(p for p in base.iterdir() if p.is_dir()):
        synset = synset_dir.name
        if wanted is not None and synset not in wanted:
            continue
        for f in sorted(synset_dir.glob(f"*{POINTS_SUFFIX}")):
            out.append((SYNSET_CATEGORIES.get(synset, synset), synset, f.name[: -len(POINTS_SUFFIX)]))
    return out


def read_split(root):
    """``root/split.json`` as a dict (``"train"`` / ``"test"``: lists of ``"<synset>/<id>"``), or None without one."""
    path = Path(root) / "split.json"
    return json.loads(path.read_text()) if path.is_file() else None


def faust_files(root, subset="registrations"):
    """Sorted FAUST files: subset "registrations" (tr_reg), "scans" (tr_scan) or "test_scans" (test_scan)."""
    folder, pattern = {
        "registrations": ("training/registrations", r"tr_reg_(\d{3})\.ply"),
        "scans": ("training/scans", r"tr_scan_(\d{3})\.ply"),
        "test_scans": ("test/scans", r"test_scan_(\d{3})\.ply"),
    }[subset]
    base = Path(root) / folder
    if not base.is_dir():
        raise FileNotFoundError(f"{base} does not exist (expected the FAUST layout {folder}/)")
    return sorted(p for p in base.iterdir() if re.fullmatch(pattern, p.name))


def mesh_files(root):
    """Every file under ``root`` (recursively) whose extension trimesh can load, sorted."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    # Archives and bare point formats trimesh also lists (zip, xyz, ...) are not "meshes".
    exts = {"." + e for e in trimesh.available_formats()} & {".obj", ".off", ".ply", ".stl", ".glb", ".gltf"}
    root = Path(root)
    return sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in exts and not p.name.startswith("."))
