"""Reading a user's file as model input: a mesh, a point cloud (.ply/.npy/.xyz) or an image.

Every failure is one ``checks.InputError`` naming the file and the problem. Inputs are normalised to the unit ball
as in training; ``ModelInput.to_file_frame`` maps outputs back to the file's own frame.

The frame the networks expect is the training data's (``atlasnet_lib.data``): **+Y up** for every network; the
front of the CC0 objects towards **-Z** (ShapeNetCore's convention, ``data/objects.py``), the anny bodies facing
**+Z** (FAUST's, ``data/humans.py``). A file in another frame is described by ``up`` / ``front`` (``--up`` /
``--front`` on the command line): which of its axes (x, y, z, -x, -y, -z) points up and which way the shape
faces. The input is rotated into the networks' frame before encoding and the output rotated back, so it overlays
the input; without them nothing is rotated. Only when the input is clearly not Y-up (see ``UP_SHARE``) is a notice
added suggesting ``--up``, never a silent rotation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError

from . import checks
from .checks import InputError
from .data.meshes import load_mesh
from .data.sampling import sample_surface
from .data.transforms import normalize

__all__ = [
    "ModelInput",
    "read_input",
    "points_input",
    "image_tensor",
    "read_point_cloud",
    "read_image",
    "frame_rotation",
    "up_shares",
    "AXES",
    "NETWORK_FRONT",
    "UP_SHARE",
    "MAX_POINTS",
]

MESH_SUFFIXES = {".obj", ".off", ".stl", ".glb", ".gltf", ".ply"}
CLOUD_SUFFIXES = {".npy", ".xyz", ".txt", ".pts", ".ply"}
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".webp"}
HELD_OUT_MIN = 500  # fewer spare points than this make no held-out measurement
MAX_POINTS = 1_000_000  # larger clouds are subsampled (with a notice) before any per-point work

AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1), "-x": (-1, 0, 0), "-y": (0, -1, 0), "-z": (0, 0, -1)}
NETWORK_UP = "y"
NETWORK_FRONT = {"objects": "-z", "humans": "z"}  # by training data, see the module docstring

# "Up share" of a shape: s_y / |s|, s = the standard deviation of its points along x, y, z -- how much of its
# spread is vertical. UP_SHARE holds, per training set, the minimum and the median up share of its training split
# as up_shares() gives them (2,500 points per item, no augmentation). A notice when the input's up share is below
# the training minimum by UP_SHARE_MARGIN; it names the axis whose share is nearest the training median. Upright
# bodies all have a large up share, so for humans the test tells a body lying on its side from an upright one;
# objects range from flat (airplanes) to tall (lamps), so it fires only on shapes flatter along Y than any
# training object, and a silent wrong frame stays possible.
UP_SHARE = {"objects": {"min": 0.135, "median": 0.395}, "humans": {"min": 0.786, "median": 0.872}}
UP_SHARE_MARGIN = 0.05


@dataclass
class ModelInput:
    """A user's input as the encoder takes it, with what is needed to map outputs back to the file's frame.

    ``tensor`` is what the encoder reads; ``center``, ``scale`` and ``rotation`` undo the normalisation
    (:meth:`to_file_frame`); ``notices`` are warnings for the user (a subsampled cloud, a frame that looks wrong).
    """

    tensor: torch.Tensor  # [1, N, 3] points or [1, 3, S, S] image, in the networks' frame
    kind: str  # "points" or "image"
    center: np.ndarray  # the normalisation, in the networks' frame: canonical = normalised * scale + center
    scale: float
    notices: list[str] = field(default_factory=list)
    rotation: np.ndarray | None = None  # canonical = rotation @ file-frame point; None: the file is in the frame
    # up to 2,500 other points of the input, normalised as ``tensor`` and disjoint from it (None: too few, or an
    # image): what a reconstruction fitted to ``tensor`` (test-time refinement) is measured against
    held_out: torch.Tensor | None = None

    def rotated(self, rotation: np.ndarray) -> ModelInput:
        """The same input turned by ``rotation`` (3 x 3, about the centroid, which keeps the unit-ball normalisation
        exactly): the encoder then sees ``rotation @`` each point, and :meth:`to_file_frame` still returns the
        file's frame. Used once the input's orientation is known (``up="auto"``)."""
        R = np.asarray(rotation, np.float64)
        Rt = torch.from_numpy(R.T.astype(np.float32))
        total = R if self.rotation is None else R @ self.rotation
        return ModelInput(
            self.tensor @ Rt,
            self.kind,
            R @ self.center,
            self.scale,
            list(self.notices),
            None if np.array_equal(total, np.eye(3)) else total,
            None if self.held_out is None else self.held_out @ Rt,
        )

    def to_file_frame(self, points: np.ndarray) -> np.ndarray:
        """Points [N, 3] in the networks' normalised frame (e.g. a reconstruction) -> the file's frame and units."""
        points = np.asarray(points)
        canonical = points * self.scale + self.center.astype(points.dtype)
        # a signed permutation: the inverse is the transpose, and the product is exact
        return canonical if self.rotation is None else canonical @ self.rotation.astype(points.dtype)


def _check_cloud(points: np.ndarray, path) -> np.ndarray:
    # fewer than 3 points span no surface to fit; an [N, 6] file carries normals, which are not read
    points = checks.points(points, f"{path}: points", min_count=3, extra_columns=True)
    extent = points.max(0) - points.min(0)
    if extent.max() <= 0:
        raise InputError(f"{path}: all points coincide: the cloud has no extent")
    return points


def _check_file(path: Path) -> None:
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a file: give one mesh, point cloud or image file")
    if not path.exists():
        raise InputError(f"{path}: file does not exist")
    if not path.is_file():
        raise InputError(f"{path}: is not a regular file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: file is empty")


def read_point_cloud(path: str | os.PathLike) -> np.ndarray:
    """Points [N, 3] float64 from .npy, .xyz/.txt/.pts (whitespace columns) or a .ply without faces.

    Extra columns (e.g. normals in an [N, 6] file) are not read. A file that is missing, unreadable, has fewer than
    3 points, non-finite values or no extent raises ``InputError`` naming it.
    """
    path = Path(path)
    _check_file(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            points = np.load(path, allow_pickle=False)  # never unpickle a user's file
        elif suffix == ".ply":
            # imported here, not at the top: trimesh is slow to import, and loaded on first use
            import trimesh

            cloud = trimesh.load(path, process=False)
            points = np.asarray(getattr(cloud, "vertices", np.empty((0, 3))))
        else:
            points = np.loadtxt(path, ndmin=2)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(
            f"{path}: unreadable point cloud ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})"
        ) from None
    return _check_cloud(np.asarray(points), path)


def read_image(path: str | os.PathLike, size: int) -> torch.Tensor:
    """RGB float32 [1, 3, size, size] in [0, 1] of an image file, resized bilinearly to ``size`` x ``size``.

    RGBA (and palette, grey + alpha) is composited on white, as the renders are; grey is expanded to RGB. An image
    smaller than 16 x 16 pixels, or not an image, raises ``InputError``.
    """
    path = Path(path)
    _check_file(path)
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
                raise InputError(f"{path}: image is {im.size[0]}x{im.size[1]} pixels: too small (at least 16x16)")
            im = im.resize((size, size), Image.BILINEAR)
            array = np.asarray(im, dtype=np.float32) / 255.0
    except InputError:
        raise
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise InputError(
            f"{path}: not a readable image ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})"
        ) from None
    return torch.from_numpy(array.transpose(2, 0, 1).copy())[None]


def frame_rotation(up: str | None = None, front: str | None = None, trained_on: str = "objects") -> np.ndarray | None:
    """The rotation R (canonical = R @ point) taking a file whose ``up`` / ``front`` axes are given into the frame of
    networks trained on ``trained_on``; None when that is no rotation.

    Args:
        up: the file's axis that points up, one of ``AXES`` ("x", "y", "z", "-x", "-y", "-z"); None: +Y.
        front: the file's axis the shape faces along, perpendicular to ``up``; None: see below.
        trained_on: "objects" (front towards -Z) or "humans" (front towards +Z): ``NETWORK_FRONT``.

    Returns:
        A float64 [3, 3] signed permutation matrix, or None. ``front`` alone keeps +Y up; ``up`` alone is the
        smallest rotation taking it to +Y (for -y: half a turn about Z, which keeps the front axis). The result is
        always a proper rotation, never a mirror.
    """
    if trained_on not in NETWORK_FRONT:
        raise ValueError(f"trained_on must be one of {sorted(NETWORK_FRONT)}, got {trained_on!r}")
    for option, name in (("up", up), ("front", front)):
        if name is not None and name not in AXES:
            raise InputError(f"{option}: expected one of {', '.join(AXES)}, got {name!r}")
    U, Fc = np.array(AXES[NETWORK_UP], float), np.array(AXES[NETWORK_FRONT[trained_on]], float)
    u = np.array(AXES[up], float) if up is not None else U
    if front is not None:
        f = np.array(AXES[front], float)
        if abs(u @ f) > 0:
            raise InputError(f"front {front} is parallel to up {up or NETWORK_UP}: give two perpendicular axes")
        R = np.stack([U, Fc, np.cross(U, Fc)]).T @ np.stack([u, f, np.cross(u, f)])
    elif u @ U == 1:
        R = np.eye(3)
    elif u @ U == -1:
        R = np.diag([-1.0, -1.0, 1.0])
    else:  # a quarter turn about u x U (Rodrigues at 90 degrees: I + K + K^2)
        k = np.cross(u, U)
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + K + K @ K
    return None if np.array_equal(R, np.eye(3)) else R


def _axis_name(vector: np.ndarray) -> str:
    return "xyz"[int(np.argmax(np.abs(vector)))]


def _frame_notice(points: np.ndarray, path: Path, trained_on: str, rotation: np.ndarray | None) -> str | None:
    """The ``UP_SHARE`` heuristic on points in the networks' frame; the suggestion names the file's own axis."""
    spread = points.std(0)
    share = spread / np.linalg.norm(spread)
    ref = UP_SHARE[trained_on]
    if share[1] >= ref["min"] - UP_SHARE_MARGIN:
        return None
    best = min((0, 2), key=lambda a: abs(share[a] - ref["median"]))
    file_axis = _axis_name(rotation[best] if rotation is not None else np.eye(3)[best])
    shape = {"objects": "object", "humans": "body"}[trained_on]
    return (
        f"{path}: only {share[1]:.0%} of its spread lies along the up axis the network expects (+Y; every "
        f"training {shape} has at least {ref['min']:.0%}); if the file is not Y-up, pass "
        f"--up {file_axis} (or --up -{file_axis}); nothing was rotated"
    )


def up_shares(dataset) -> np.ndarray:
    """The up share (see ``UP_SHARE``) of every item of ``dataset``, in its stored frame: how ``UP_SHARE`` was
    measured, e.g. ``up_shares(ShapeNetDataset(split="train", n_points=2500))``."""
    shares = []
    for i in range(len(dataset)):
        spread = np.asarray(dataset[i]["points"], np.float64).std(0)
        shares.append(spread[1] / np.linalg.norm(spread))
    return np.array(shares)


def read_input(
    source,
    kind: str,
    n_points: int = 2500,
    image_size: int = 224,
    seed: int = 0,
    up: str | None = None,
    front: str | None = None,
    trained_on: str = "objects",
) -> ModelInput:
    """``source`` as the encoder's input: a :class:`ModelInput`.

    Args:
        source: a file (mesh, point cloud or image), or arrays -- points [N, 3], a mesh as ``(V, F)`` or a
            ``trimesh.Trimesh``, an image [H, W, 3 or 4] (uint8 or floats in [0, 1]).
        kind: "points": a mesh is surface-sampled, a point cloud subsampled to ``n_points``; "image": a picture.
        n_points: points the encoder takes (``kind="points"``).
        image_size: the side the image is resized to (``kind="image"``).
        seed: seeds the surface sampling and the subsampling.
        up, front: the input's axes (see the module docstring and :func:`frame_rotation`); an image is not
            rotated, but the reconstruction's :meth:`ModelInput.to_file_frame` turns it into that frame.
        trained_on: "objects" or "humans": the networks' frame ``up`` / ``front`` map to, and the reference of
            the up-share notice.

    Returns:
        A :class:`ModelInput`: points normalised to the unit ball in the networks' frame ([1, n_points, 3]
        float32, with held-out points when there are enough), or an image [1, 3, image_size, image_size].
        Every problem with the input raises ``InputError`` naming it.
    """
    if kind not in ("points", "image"):
        raise ValueError(f"read_input: kind must be 'points' or 'image', got {kind!r}")
    rotation = frame_rotation(up, front, trained_on)
    if not isinstance(source, (str, os.PathLike)):
        return _array_input(source, kind, n_points, image_size, seed, rotation, trained_on)
    path = Path(source)
    suffix = path.suffix.lower()
    _check_file(path)
    if kind == "image":
        if suffix not in IMAGE_SUFFIXES:
            raise InputError(f"{path}: this model reads images ({sorted(IMAGE_SUFFIXES)}), got a {suffix or 'no'} file")
        return ModelInput(read_image(path, image_size), "image", np.zeros(3), 1.0, rotation=rotation)
    if suffix in IMAGE_SUFFIXES:
        raise InputError(f"{path}: this model auto-encodes 3D shapes: give a mesh or point cloud, not an image")
    if suffix not in MESH_SUFFIXES | CLOUD_SUFFIXES:
        raise InputError(
            f"{path}: unknown file type {suffix or '(none)'}: expected a mesh "
            f"{sorted(MESH_SUFFIXES)} or a point cloud {sorted(CLOUD_SUFFIXES)}"
        )
    if suffix in MESH_SUFFIXES and suffix != ".ply" or (suffix == ".ply" and ply_has_faces(path)):
        mesh = load_mesh(path)
        return points_input((mesh.V, mesh.F), n_points, seed, rotation, trained_on, str(path))
    return points_input(read_point_cloud(path), n_points, seed, rotation, trained_on, str(path))


def _array_input(source, kind: str, n_points: int, image_size: int, seed: int, rotation, trained_on: str):
    if kind == "image":
        image = checks._numpy(source, "image")
        if image.ndim != 3 or image.shape[2] not in (3, 4) or min(image.shape[:2]) < 16:
            raise InputError(f"image must be [H, W, 3] or [H, W, 4] with H, W >= 16, got {list(image.shape)}")
        return ModelInput(image_tensor(image, image_size), "image", np.zeros(3), 1.0, rotation=rotation)
    if hasattr(source, "vertices") and hasattr(source, "faces"):  # a trimesh.Trimesh
        source = (np.asarray(source.vertices), np.asarray(source.faces))
    if isinstance(source, tuple) and len(source) == 2:
        V = checks.points(source[0], "mesh: V", min_count=3)
        return points_input(
            (V, checks.faces(source[1], len(V), "mesh: F")), n_points, seed, rotation, trained_on, "mesh"
        )
    return points_input(
        _check_cloud(checks._numpy(source, "points"), "points"), n_points, seed, rotation, trained_on, "points"
    )


def image_tensor(image: np.ndarray, size: int) -> torch.Tensor:
    """An image array [H, W, 3 or 4] (uint8, or floats in [0, 1]) as RGB [1, 3, size, size] in [0, 1], composited on
    white as the renders are."""
    if not np.issubdtype(image.dtype, np.integer):
        image = np.clip(np.asarray(image, np.float64) * 255 + 0.5, 0, 255)
    im = Image.fromarray(np.asarray(image, np.uint8))
    if im.mode == "RGBA":
        im = Image.alpha_composite(Image.new("RGBA", im.size, (255, 255, 255, 255)), im)
    im = im.convert("RGB").resize((size, size), Image.BILINEAR)
    return torch.from_numpy((np.asarray(im, np.float32) / 255.0).transpose(2, 0, 1).copy())[None]


def points_input(
    source,
    n_points: int = 2500,
    seed: int = 0,
    rotation: np.ndarray | None = None,
    trained_on: str = "objects",
    name: str = "points",
) -> ModelInput:
    """A point cloud or a mesh as the encoder's input: a :class:`ModelInput` of ``kind="points"``.

    Args:
        source: points [N, 3] float, or a mesh ``(V, F)``, sampled at max(``n_points``, 30,000) points of its
            surface.
        n_points: points for the encoder, drawn without repetition when there are enough (with a notice when
            not).
        seed: seeds the sampling and every draw.
        rotation: R [3, 3] (canonical = R @ point) applied before normalising, e.g. :func:`frame_rotation`'s;
            None: the input is in the networks' frame.
        trained_on: "objects" or "humans", the reference of the up-share notice.
        name: names the input in notices.

    Returns:
        A :class:`ModelInput`: ``tensor`` float32 [1, n_points, 3] normalised to the unit ball, up to 2,500 other
        points held out (none when fewer than 500 are left), and the notices. A cloud of more than ``MAX_POINTS``
        points is subsampled first, with a notice.
    """
    rng = np.random.default_rng(seed)
    notices = []
    faces = None
    if isinstance(source, tuple):
        V, F = source
        points, _ = sample_surface(np.asarray(V), np.asarray(F), max(n_points, 30_000), rng)
        points = points.astype(np.float64)
        faces = len(F)
    else:
        points = np.asarray(source, np.float64)
        if len(points) > MAX_POINTS:
            notices.append(f"{name}: {len(points):,} points, subsampled to {MAX_POINTS:,} before normalising")
            points = points[rng.choice(len(points), MAX_POINTS, replace=False)]
    if rotation is not None:
        points = points @ rotation.T
    normalised, center, scale = normalize(points)
    pick = rng.choice(len(normalised), n_points, replace=len(normalised) < n_points)
    tensor = torch.from_numpy(normalised[pick].astype(np.float32))[None]
    rest = np.setdiff1d(np.arange(len(normalised)), pick)
    held_out = None
    if len(rest) >= HELD_OUT_MIN:
        held_out = torch.from_numpy(
            normalised[rng.choice(rest, min(len(rest), 2500), replace=False)].astype(np.float32)
        )
    if faces is None and len(points) < n_points:
        notices.append(f"{name}: {len(points)} points, resampled with repetition to the {n_points} the model takes")
    frame = _frame_notice(normalised, name, trained_on, rotation)
    if frame:
        notices.append(frame)
    return ModelInput(tensor, "points", center, scale, notices, rotation, held_out)


def ply_has_faces(path: Path) -> bool:
    """Read the PLY header only: 'element face N' with N > 0 means a mesh."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as exc:
        raise InputError(f"{path}: unreadable ({exc})") from None
    if not head.startswith(b"ply"):
        raise InputError(f"{path}: not a PLY file (no 'ply' magic at the start)")
    for line in head.split(b"\n"):
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element" and parts[1] == b"face":
            return int(parts[2]) > 0 if parts[2].isdigit() else False
        if line.strip() == b"end_header":
            break
    return False
