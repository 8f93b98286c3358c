"""Reading a user's file as model input: a mesh, a point cloud (.ply/.npy/.xyz) or an image.

Every failure is one ``InputError`` naming the file and the problem. Inputs are normalised to the unit ball as in
training; the returned ``(center, scale)`` maps outputs back to the file's own frame.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .data.meshes import MeshError

__all__ = ["InputError", "ModelInput", "read_input", "read_point_cloud", "read_image", "MAX_POINTS"]

MESH_SUFFIXES = {".obj", ".off", ".stl", ".glb", ".gltf", ".ply"}
CLOUD_SUFFIXES = {".npy", ".xyz", ".txt", ".pts", ".ply"}
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".webp"}
MAX_POINTS = 1_000_000  # larger clouds are subsampled (with a notice) before any per-point work


class InputError(MeshError):
    """A user's input file (mesh, point cloud or image) that cannot be used; the message names file and problem."""


@dataclass
class ModelInput:
    tensor: torch.Tensor  # [1, N, 3] points or [1, 3, S, S] image
    kind: str  # "points" or "image"
    center: np.ndarray  # the normalisation: original = normalised * scale + center
    scale: float
    notice: str | None = None


def _check_cloud(points: np.ndarray, path) -> np.ndarray:
    if points.ndim != 2 or points.shape[1] < 3:
        raise InputError(path, f"expected an [N, 3] (or [N, 6] with normals) point array, got shape {points.shape}")
    points = points[:, :3]
    if not np.issubdtype(points.dtype, np.number):
        raise InputError(path, f"point array has non-numeric dtype {points.dtype}")
    if len(points) < 3:
        raise InputError(path, f"a point cloud needs at least 3 points, got {len(points)}")
    if not np.isfinite(points).all():
        raise InputError(path, f"{int((~np.isfinite(points).all(1)).sum())} of {len(points)} points have NaN or Inf "
                               "coordinates")
    extent = points.max(0) - points.min(0)
    if extent.max() <= 0:
        raise InputError(path, "all points coincide: the cloud has no extent")
    return points.astype(np.float64)


def read_point_cloud(path: str | os.PathLike) -> np.ndarray:
    """Points [N, 3] float64 from .npy, .xyz/.txt/.pts (whitespace columns) or a .ply without faces."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file does not exist")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            points = np.load(path, allow_pickle=False)  # never unpickle a user's file
        elif suffix == ".ply":
            import trimesh

            cloud = trimesh.load(path, process=False)
            points = np.asarray(getattr(cloud, "vertices", np.empty((0, 3))))
        else:
            points = np.loadtxt(path, ndmin=2)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(path, f"unreadable point cloud ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None
    return _check_cloud(np.asarray(points), path)


def read_image(path: str | os.PathLike, size: int) -> torch.Tensor:
    """RGB [1, 3, size, size] in [0, 1]; RGBA is composited on white (as the renders), grey expanded to RGB."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file does not exist")
    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode in ("RGBA", "LA", "P"):
                im = im.convert("RGBA")
                white = Image.new("RGBA", im.size, (255, 255, 255, 255))
                im = Image.alpha_composite(white, im)
            im = im.convert("RGB")
            if min(im.size) < 16:
                raise InputError(path, f"image is {im.size[0]}x{im.size[1]} pixels: too small (at least 16x16)")
            im = im.resize((size, size), Image.BILINEAR)
            array = np.asarray(im, dtype=np.float32) / 255.0
    except InputError:
        raise
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise InputError(path, f"not a readable image ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None
    return torch.from_numpy(array.transpose(2, 0, 1).copy())[None]


def _normalise(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    center = points.mean(0)
    scale = float(np.linalg.norm(points - center, axis=1).max())
    return (points - center) / scale, center, scale


def read_input(path: str | os.PathLike, kind: str, n_points: int = 2500, image_size: int = 224,
               seed: int = 0) -> ModelInput:
    """The file as the encoder's input. ``kind`` "points": a mesh (surface-sampled) or a point cloud
    (subsampled to ``n_points``); "image": a picture."""
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.is_file():
        raise InputError(path, "file does not exist")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    if kind == "image":
        if suffix not in IMAGE_SUFFIXES:
            raise InputError(path, f"this model reads images ({sorted(IMAGE_SUFFIXES)}), got a {suffix or 'no'} file")
        return ModelInput(read_image(path, image_size), "image", np.zeros(3), 1.0)
    if kind != "points":
        raise ValueError(f"read_input: kind must be 'points' or 'image', got {kind!r}")
    if suffix in IMAGE_SUFFIXES:
        raise InputError(path, "this model auto-encodes 3D shapes: give a mesh or point cloud, not an image")
    if suffix not in MESH_SUFFIXES | CLOUD_SUFFIXES:
        raise InputError(path, f"unknown file type {suffix or '(none)'}: expected a mesh "
                               f"{sorted(MESH_SUFFIXES)} or a point cloud {sorted(CLOUD_SUFFIXES)}")
    rng = np.random.default_rng(seed)
    notice = None
    faces = None
    if suffix in MESH_SUFFIXES and suffix != ".ply" or (suffix == ".ply" and _ply_has_faces(path)):
        from .data.dataset import sample_surface
        from .data.meshes import load_mesh

        try:
            mesh = load_mesh(path)
        except MeshError as exc:
            raise InputError(path, exc.problem) from None
        points, _ = sample_surface(mesh.V, mesh.F, max(n_points, 30_000), rng)
        points = points.astype(np.float64)
        faces = len(mesh.F)
    else:
        points = read_point_cloud(path)
        if len(points) > MAX_POINTS:
            notice = f"{path}: {len(points):,} points, subsampled to {MAX_POINTS:,} before normalising"
            points = points[rng.choice(len(points), MAX_POINTS, replace=False)]
    normalised, center, scale = _normalise(points)
    pick = rng.choice(len(normalised), n_points, replace=len(normalised) < n_points)
    tensor = torch.from_numpy(normalised[pick].astype(np.float32))[None]
    if faces is None and len(points) < n_points:
        notice = f"{path}: {len(points)} points, resampled with repetition to the {n_points} the model takes"
    return ModelInput(tensor, "points", center, scale, notice)


def _ply_has_faces(path: Path) -> bool:
    """Read the PLY header only: 'element face N' with N > 0 means a mesh."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as exc:
        raise InputError(path, f"unreadable ({exc})") from None
    if not head.startswith(b"ply"):
        raise InputError(path, "not a PLY file (no 'ply' magic at the start)")
    for line in head.split(b"\n"):
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element" and parts[1] == b"face":
            return int(parts[2]) > 0 if parts[2].isdigit() else False
        if line.strip() == b"end_header":
            break
    return False
