"""The library in a few calls: a trained network, your own shape, a mesh in your file's frame.

    import atlasnet_lib as an

    model = an.pretrained("ae_25patches")                  # a shipped network, in eval mode
    result = an.reconstruct(model, "chair.obj", refine=100, up="auto")
    result.save("chair_atlas.ply")                          # in chair.obj's own frame and units
    result.show()                                           # 3-D view in JupyterLab, a picture elsewhere

Every call takes a file (mesh, point cloud, image) or arrays and gives its answer back **in the input's frame and
units**: the input is rotated into the network's frame (+Y up; its front towards -Z for objects, +Z for humans),
normalised to the unit ball, encoded, optionally refined, decoded, and put back. Figures in a ``report`` are
measured in the network's normalised frame (Chamfer x1e3, the paper's convention), so they compare across inputs.

- :func:`pretrained` / :func:`load`: a network as one object (``model.cfg``, ``model.record``, ``model.kind``).
- :func:`evaluate`: its Chamfer and F-score on a split of the data it was trained on (or other data).
- :func:`reconstruct`: one shape -> :class:`Reconstruction` (``vertices``, ``faces``, ``patch_ids``, ``uv``,
  ``report``; ``save``, ``show``).
- :func:`correspond`: points of shape ``a`` carried onto shape ``b`` through the atlas -> :class:`Correspondence`.
- :func:`texture`: a textured GLB of any reconstruction with a surface (SLIM per patch, or xatlas).

The networks answer the same calls whatever their kind (:class:`atlasnet_lib.models.ShapeNetwork`); what a kind
lacks (faces for the Points baseline, patches for a Poisson mesh) is ``None`` and the report's ``missing`` says why.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from . import checkout, checks
from . import parameterization as P
from .checkpoints import CheckpointError, load_network
from .checks import InputError
from .correspondences import decode_at, nearest_atlas_coordinates, position_colors, pull_colors
from .data.formats import read_render_view
from .data.meshes import load_mesh
from .evaluation import evaluate
from .files import atomic_write, check_destination
from .inputs import CLOUD_SUFFIXES, IMAGE_SUFFIXES, MESH_SUFFIXES, ply_has_faces, read_input, read_point_cloud
from .losses import chamfer_distance
from .meshing import patch_colors, save_mesh
from .models import ShapeNetwork, check_network
from .official import load_official
from .orientation import search_orientation
from .parameterization import save_textured_glb
from .poisson import psr_mesh_from_generated, psr_mesh_from_points
from .precision import requested
from .refine import RefineConfig, refine, refine_to_silhouette
from .viewer import AtlasViewer, Shape, render_png, side_by_side

__all__ = [
    "pretrained",
    "load",
    "available",
    "describe",
    "evaluate",
    "reconstruct",
    "Reconstruction",
    "correspond",
    "Correspondence",
    "texture",
    "Textured",
    "checkpoint_folder",
    "CHECKPOINTS_ENV",
]

CHECKPOINTS_ENV = "ATLASNET_CHECKPOINTS"
METHODS = ("grid", "psr")


# --- networks ------------------------------------------------------------------------------------------------------


def checkpoint_folder(root: str | os.PathLike | None = None) -> Path:
    """The folder :func:`pretrained` looks in: ``root``, else ``$ATLASNET_CHECKPOINTS``, else the clone's
    ``checkpoints/laptop`` (when the library is imported from a clone of the project).

    No folder, or one that does not exist, is a ``FileNotFoundError`` that says where it looked and how to get the
    files."""

    if root is not None:
        folder, how = Path(root), "root="
    elif os.environ.get(CHECKPOINTS_ENV):
        folder, how = Path(os.environ[CHECKPOINTS_ENV]), f"${CHECKPOINTS_ENV}"
    elif checkout.in_checkout():
        folder, how = checkout.LAPTOP_DIR, "the clone's checkpoints/laptop"
    else:
        raise FileNotFoundError(
            f"no checkpoint folder: pass root=DIR or set ${CHECKPOINTS_ENV} to the folder of the "
            "<name>.pt files (the project's clone has them under checkpoints/laptop)"
        )
    if not folder.is_dir():
        raise FileNotFoundError(
            f"{folder} ({how}): no such folder; the shipped networks are committed under "
            "checkpoints/laptop of the project's clone: pass that folder as root="
        )
    return folder


def available(root: str | os.PathLike | None = None) -> list[str]:
    """Names of the networks in the checkpoint folder (see :func:`checkpoint_folder`), sorted: its ``.pt`` files'
    stems, each a name :func:`pretrained` takes."""
    return sorted(p.stem for p in checkpoint_folder(root).glob("*.pt"))


def pretrained(
    name: str, root: str | os.PathLike | None = None, device: str | torch.device = "cpu", precision: str | None = None
) -> ShapeNetwork:
    """The shipped network ``name``, in eval mode on ``device``, as one object (read by :func:`load`).

    Args:
        name: the network, e.g. ``"ae_25patches"`` (:func:`available` lists them).
        root: the folder of ``<name>.pt`` and ``<name>.json`` (default: see :func:`checkpoint_folder`).
        device: where it runs (default CPU).
        precision: what it trains and refines at (``model.precision``; see :func:`load`).

    Returns:
        :class:`~atlasnet_lib.models.ShapeNetwork` with ``model.cfg`` (its
        :class:`~atlasnet_lib.config.AtlasNetConfig`) and ``model.record``
        (:class:`~atlasnet_lib.record.NetworkRecord`: its name and file, the data, categories and frame it was
        trained on, its precision, and ``training``: how it was made -- command, steps, CPU-minutes, train/test
        Chamfer).

    No ``<name>.pt`` in the folder is a ``FileNotFoundError`` that lists the available names."""
    folder = checkpoint_folder(root)
    path = folder / f"{name}.pt"
    if not path.is_file():
        names = sorted(p.stem for p in folder.glob("*.pt"))
        raise FileNotFoundError(f"no network {name!r} in {folder}; available: {', '.join(names) or 'none'}")
    return load(path, device, precision)


def describe(*models: ShapeNetwork) -> str:
    """A text table of where ``models`` come from, one row each (``"-"`` where the record does not say).

    The columns: name, kind, optimiser steps, CPU-minutes of training, the precision it was trained with
    (``model.record.precision``; where it runs is ``model.precision``), and the train / test Chamfer x1e3 its
    training record holds (``model.record.training``, the JSON beside a shipped checkpoint)."""
    rows = [("network", "kind", "steps", "CPU-min", "trained in", "train CD x1e3", "test CD x1e3")]
    for m in models:
        r = m.record.training

        def figure(key, scale=1e3, fmt=".2f"):
            return "-" if r.get(key) is None else format(r[key] * scale, fmt)

        rows.append(
            (
                m.record.name or "?",
                m.kind,
                str(r.get("steps", "-")),
                figure("cpu_minutes_total", 1, ".1f"),
                m.record.precision or "-",
                figure("final_train_chamfer"),
                figure("final_test_chamfer"),
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join(
        "  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths))) for row in rows
    )


def load(path: str | os.PathLike, device: str | torch.device = "cpu", precision: str | None = None) -> ShapeNetwork:
    """A network from any checkpoint the project writes, or one trained by the official AtlasNet code, in eval mode
    on ``device``.

    Args:
        path: a shipped ``<name>.pt`` or a run's ``checkpoint.pt`` (read with ``weights_only=True``); or the
            official code's ``network.pth`` with ``options.json`` beside it, or their folder.
        device: where the network runs.
        precision: what the network trains, refines and searches orientations at -- ``"auto"`` (bf16 only where
            the device computes it natively), ``"fp32"``, ``"bf16"``, or None for ``$ATLASNET_PRECISION``, else
            ``"auto"`` (:mod:`atlasnet_lib.precision`). Checked here: a bad value (or ``$ATLASNET_PRECISION``) is
            refused at once, not at first use.

    Returns:
        :class:`~atlasnet_lib.models.ShapeNetwork` with ``model.precision`` (``precision`` as checked, e.g.
        ``"float32"`` read as ``"fp32"``; None stays None, the environment's at each use; ``model.run_precision`` is
        what it gives on the device) and ``model.record``
        (:class:`~atlasnet_lib.record.NetworkRecord`), which says what the network is and where it came from,
        filled the same way for every kind of file: what it was trained with is ``model.record.precision``; its
        file, ``model.record.checkpoint``, is an absolute path, so that "never over the checkpoint" holds after a
        change of working directory.

    A folder that is not the official code's is a ``CheckpointError`` (naming the run's ``checkpoint.pt`` when it
    holds one)."""

    path = Path(path)
    device = torch.device(device)
    if (path / "network.pth").is_file() or (path.suffix == ".pth" and (path.parent / "options.json").is_file()):
        model = load_official(path, device)
    else:
        if path.is_dir():
            hint = f" (the run's checkpoint is {path / 'checkpoint.pt'})" if (path / "checkpoint.pt").is_file() else ""
            raise CheckpointError(f"{path} is a folder, not a checkpoint file{hint}")
        model = load_network(path, device)
    asked = requested(precision)  # a bad precision (or $ATLASNET_PRECISION) is refused here, not at first use
    model.precision = None if precision is None else asked
    # absolute, so that "never over the checkpoint" still finds it after a change of working directory
    model.record.checkpoint = str(Path(model.record.checkpoint).resolve())
    return model.eval()


# --- one shape -----------------------------------------------------------------------------------------------------


@dataclass
class Reconstruction:
    """One shape reconstructed by a network, in the input's own frame and units (what :func:`reconstruct` gives).

    Attributes:
        vertices: float32 [n, 3], in the input's frame and units.
        faces: int64 [m, 3] (None: a point cloud).
        patch_ids: int64 [n], each vertex's patch (None: no patches, e.g. a Poisson mesh or the Points baseline).
        uv: float32 [n, d], the template coordinate of each vertex: d = 2 for square patches, 3 for a sphere or a
            template mesh (None where there are no patches).
        report: what was done and measured (see :func:`reconstruct`); ``missing``, present when a field is None,
            says why.
        template: the atlas's template, ``"square"``, ``"sphere"`` or ``"mesh"`` (None: no atlas, the Points
            baseline).
        protected: the files :meth:`save` never writes over (the input file, the checkpoint).
        rotation: float [3, 3], the rotation from the input's frame into the network's: a point p of the input is
            ``rotation @ p`` in the network's frame (None: not rotated)."""

    vertices: np.ndarray
    faces: np.ndarray | None
    patch_ids: np.ndarray | None
    uv: np.ndarray | None
    report: dict
    template: str | None = None
    protected: tuple[Path, ...] = field(default=(), repr=False)  # files save() never writes over (input, checkpoint)
    rotation: np.ndarray | None = field(default=None, repr=False)  # the network's frame = rotation @ the input's

    @property
    def colors(self) -> np.ndarray | None:
        """RGBA uint8 [n, 4] per vertex, one colour per patch (None without patches)."""
        return None if self.patch_ids is None else patch_colors(self.patch_ids)

    def save(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Write the mesh (``.ply .obj .glb .off .stl``) or its points (``.xyz .npy``), coloured by patch, atomically
        (temp file + rename); returns the path written. Never over the input or the checkpoint; an existing file only
        with ``overwrite``."""
        path = check_destination(path, self.protected, overwrite, mesh=self.faces is not None)
        return save_mesh(path, self.vertices, self.faces, self.colors, overwrite=overwrite)

    def upright(self, points: np.ndarray | None = None) -> np.ndarray:
        """``points`` [N, 3] (default: the vertices) of the input's frame turned into the network's frame, +Y up, in
        their dtype: how the viewers, whose camera is Y up, show a reconstruction of a Z-up file standing."""
        points = self.vertices if points is None else np.asarray(points)
        return points if self.rotation is None else points @ self.rotation.T.astype(points.dtype)

    def shape(self, name: str = "", colors=None, upright: bool = True):
        """The reconstruction as a :class:`atlasnet_lib.viewer.Shape` named ``name``: coloured by patch unless
        ``colors`` (per vertex) is given, turned +Y up when ``upright`` (see :meth:`upright`), else in the input's
        frame."""
        V = self.upright() if upright else self.vertices
        return Shape(V, self.faces, self.colors if colors is None else colors, name=name)

    def show(self, title: str | None = None):
        """The k3d view in a live Jupyter kernel (with its static picture), the static picture otherwise (returned
        as PNG bytes when IPython cannot display it); the shape stands +Y up whatever the input's frame. ``title``
        defaults to the network's name."""
        return _show([self.shape()], title if title is not None else self.report.get("network", ""))


def _show(shapes, title: str):
    if "ipykernel" in sys.modules:
        AtlasViewer(shapes).show(title)
        return None

    return render_png(shapes, title)


def check_refinement(refine: int, refine_decoder: bool = False, view=None) -> None:
    """The refinement options of :func:`reconstruct` and :func:`correspond`, checked before anything is loaded
    (the command line calls it too, and names its flags in the error): ``InputError`` naming the option."""
    if isinstance(refine, bool) or not isinstance(refine, (int, np.integer)) or refine < 0:
        raise InputError(f"refine is a number of steps >= 0, got {refine!r}")
    if refine_decoder and not refine:
        raise InputError("refine_decoder goes with refine=N (the number of refinement steps)")
    if view is not None and not refine:
        raise InputError("view is the camera of an image refined with refine=N: without refine it is unused")


def check_options(model, method: str, refine: int, refine_decoder: bool, view, up, n_points: int) -> None:
    """:func:`reconstruct`'s options checked against ``model`` before the input is read: ``InputError`` naming
    the option (the command line calls it too, and names its flags)."""
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    if view is not None and not model.reads_images:
        raise InputError("view is the camera of an image: this network reads 3-D points")
    check_refinement(refine, refine_decoder, view)
    if not isinstance(n_points, (int, np.integer)) or n_points < 1:
        raise InputError(f"n_points must be a positive number of vertices, got {n_points!r}")
    if method == "psr" and not model.has_surface and not model.has_normals:
        raise InputError("method='psr' needs normals: this Points baseline predicts positions only")
    if model.reads_images:
        if up == "auto":
            raise InputError(
                "up='auto' finds the orientation by fitting 3-D points: an image has none (give the "
                "image's frame with up/front, or none)"
            )
        if refine_decoder:
            raise InputError(
                "refine_decoder: refining to an image moves only the code (one view does not constrain "
                "the depth that a decoder copy could bend)"
            )


def _source_name(source) -> str:
    return str(source) if isinstance(source, (str, os.PathLike)) else type(source).__name__


def reconstruct(
    model: ShapeNetwork,
    source,
    *,
    refine: int = 0,
    refine_decoder: bool = False,
    up: str | None = None,
    front: str | None = None,
    n_points: int = 22_500,
    method: str = "grid",
    view=None,
    seed: int = 0,
    device: str | torch.device | None = None,
    precision: str | None = None,
) -> Reconstruction:
    """Reconstruct one shape with ``model``, in the input's own frame and units.

    The input is rotated into the network's frame (+Y up), normalised to the unit ball, encoded, optionally refined,
    decoded, and put back into its own frame.

    Args:
        model: a network from :func:`pretrained` or :func:`load`.
        source: a file (mesh ``.obj .off .stl .glb .gltf .ply``, point cloud ``.ply .npy .xyz .txt .pts``, image
            ``.png .jpg ...`` for a single-view network) or arrays: points [N, 3], a mesh ``(V, F)`` or
            ``trimesh.Trimesh``, an image [H, W, 3 or 4].
        refine: Adam steps of test-time refinement (3D-CODED) on the code -- fitting the surface to the input's
            points, or for an image its outline to the image's silhouette seen through its camera (``view``).
        refine_decoder: with ``refine``, tune a copy of the decoder too (``model`` itself is unchanged).
        up: the input's axis that points up, ``"x" "y" "z" "-x" "-y" "-z"`` (None: +Y, as the networks expect);
            ``"auto"`` tries the 24 axis-aligned rotations and keeps the one whose surface fits the input best
            (:func:`atlasnet_lib.orientation.search_orientation`); the report says which.
        front: the axis the input faces (None: the network's front, -Z for objects, +Z for humans); not with
            ``up="auto"``, which finds the front too.
        n_points: vertices of the output (the template grid rounds up to whole rows).
        method: ``"grid"`` (the template's triangulation carried to 3-D) or ``"psr"`` (Poisson reconstruction from
            dense oriented points).
        view: for ``refine`` on an image, its camera ``(azimuth, elevation)`` in degrees (default: the
            ``rendering_metadata.txt`` row beside a render named like ``00.png``).
        seed: fixes every random draw.
        device: where the network runs (None: where it is; else ``model`` is moved there).
        precision: what refinement and the orientation search run at (``"auto"``, ``"fp32"``, ``"bf16"``; None:
            the network's ``model.precision``, else ``$ATLASNET_PRECISION``, else ``"auto"``). Encoding, decoding
            and every reported figure are float32 whatever it is.

    Returns:
        :class:`Reconstruction`. Its ``report`` holds the ``input``, ``network``, ``kind``, ``notices``, the
        ``frame`` (up, front and how they were found), the ``precision`` that ran ("fp32" when neither refinement
        nor the orientation search ran), for a 3-D input ``chamfer_x1e3`` (Chamfer x1e3 in the network's
        normalised frame, to held-out input points: ``measured_on`` says which), the ``refinement`` (before ->
        after), ``method``, ``n_vertices``, ``n_faces``, ``seconds`` (the call's wall time) and, when a field is None,
        ``missing`` (why).

    An option that cannot be used is an ``InputError`` naming it, raised before the input is read
    (:func:`check_options`).
    """
    return _reconstruct(
        model,
        source,
        refine=refine,
        refine_decoder=refine_decoder,
        up=up,
        front=front,
        n_points=n_points,
        method=method,
        view=view,
        seed=seed,
        device=device,
        precision=precision,
    )[0]


def _reconstruct(
    model, source, *, refine, refine_decoder, up, front, n_points, method, view, seed, device, precision=None
):
    """:func:`reconstruct`, and what it went through: (result, input, decoding network, code, atlas mesh or None)."""
    model = check_network(model, "reconstruct")
    asked = requested(precision) if precision is not None else None
    with _running_at(model, asked):
        return _reconstruct_at(
            model,
            source,
            refine=refine,
            refine_decoder=refine_decoder,
            up=up,
            front=front,
            n_points=n_points,
            method=method,
            view=view,
            seed=seed,
            device=device,
        )


@contextlib.contextmanager
def _running_at(model: ShapeNetwork, precision: str | None):
    """The block with ``model.precision`` set to ``precision`` (None: as it is), then as it was."""
    before = model.precision
    if precision is not None:
        model.precision = precision
    try:
        yield
    finally:
        model.precision = before


def _reconstruct_at(model, source, *, refine, refine_decoder, up, front, n_points, method, view, seed, device):
    started = time.perf_counter()
    check_options(model, method, refine, refine_decoder, view, up, n_points)
    if up == "auto" and front is not None:
        raise InputError("up='auto' finds the front too: give front only with an explicit up")
    if device is not None:
        model = model.to(device)
    frame = model.record.frame
    auto = up == "auto"
    inp = read_input(
        source,
        "image" if model.reads_images else "points",
        model.cfg.n_input_points,
        model.cfg.image_size,
        seed,
        up=None if auto else up,
        front=front,
        trained_on=frame,
    )
    report: dict = {
        "input": _source_name(source),
        "network": model.record.name,
        "kind": model.kind,
        "notices": list(inp.notices),
        # refinement and the orientation search run at the network's precision; all else is float32
        "precision": model.run_precision if refine or auto else "fp32",
    }
    if auto:
        inp, report["frame"] = _orient(model, inp, seed, frame)
    else:
        report["frame"] = {"up": up or "y", "front": front, "how": "given" if up or front else "as is"}
    feed_forward = model.encode(inp.tensor.to(model.device))
    net, latent, refinement = _code(model, inp, source, feed_forward, refine, refine_decoder, view, seed)
    vertices, faces, patch_ids, uv, mesh, missing = _decode(net, latent, n_points, method, seed)
    if not model.reads_images:
        check = inp.held_out if inp.held_out is not None else inp.tensor[0]
        report["chamfer_x1e3"] = _held_out_chamfer(net, latent, check)
        report["measured_on"] = (
            f"{len(check)} held-out input points"
            if inp.held_out is not None
            else "the input points themselves (too few spare points to hold some out)"
        )
        if refinement is not None:
            refinement["chamfer_x1e3_before"] = _held_out_chamfer(model, feed_forward, check)
            refinement["chamfer_x1e3_after"] = report["chamfer_x1e3"]
    if refinement is not None:
        report["refinement"] = refinement
    report.update(method=method, n_vertices=len(vertices), n_faces=0 if faces is None else len(faces))
    if missing:
        report["missing"] = missing
    report["seconds"] = round(time.perf_counter() - started, 2)
    protected = tuple(
        Path(p)
        for p in (source if isinstance(source, (str, os.PathLike)) else None, model.record.checkpoint)
        if p is not None
    )
    result = Reconstruction(
        inp.to_file_frame(vertices).astype(np.float32),
        faces,
        patch_ids,
        uv,
        report,
        None if mesh is None else mesh.template,
        protected,
        inp.rotation,
    )
    return result, inp, net, latent, mesh


def _orient(model, inp, seed: int, frame: str):
    found = search_orientation(model, inp.tensor[0].cpu().numpy(), seed=seed, trained_on=frame)
    return inp.rotated(found.rotation), {
        "up": found.up,
        "front": found.front,
        "how": "auto",
        "seconds": round(found.seconds, 2),
    }


def _code(model, inp, source, feed_forward, steps: int, refine_decoder: bool, view, seed: int):
    """(the network that decodes the code, the code [1, L], the refinement report or None)."""
    if not steps:
        return model, feed_forward, None
    if inp.kind == "image":
        return _code_from_silhouette(model, source, steps, view, seed)
    if model.has_normals:
        raise InputError("refine: a network that predicts normals is not supported (its output is 6-D)")
    config = RefineConfig(steps=steps, what="latent+decoder" if refine_decoder else "latent", seed=seed)
    result = refine(model, inp.tensor[0], config)
    return (
        result.model,
        result.latent,
        {
            "what": config.what,
            "steps": steps,
            "seconds": round(result.seconds, 2),
            "loss_before": result.losses[0],
            "loss_after": result.losses[-1],
        },
    )


def _code_from_silhouette(model, source, steps: int, view, seed: int):
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        with Image.open(path) as im:
            rgba = np.asarray(im.convert("RGBA"))
    else:
        path, rgba = None, np.asarray(source)
    if view is not None:
        view = checks.camera_view(view)
        camera_from = "view"
    elif path is not None and path.stem.isdigit() and (path.parent / "rendering_metadata.txt").is_file():
        view = read_render_view(path.parent, int(path.stem))
        camera_from = f"{path.parent / 'rendering_metadata.txt'} row {int(path.stem)}"
    else:
        raise InputError(
            f"refine on an image fits its silhouette seen through its camera: give view=(AZIMUTH, "
            f"ELEVATION) in degrees (the renders' camera), or keep rendering_metadata.txt beside a "
            f"render named like 00.png ({_source_name(source)} has neither)"
        )
    try:
        result = refine_to_silhouette(model, rgba, view, RefineConfig(steps=steps, seed=seed))
    except InputError as exc:
        raise InputError(f"{_source_name(source)}: {exc}") from None
    return (
        result.model,
        result.latent,
        {
            "what": "latent",
            "fitted": "the image's silhouette",
            "steps": steps,
            "seconds": round(result.seconds, 2),
            "silhouette_before": result.losses[0],
            "silhouette_after": result.losses[-1],
            "camera": [float(v) for v in np.ravel(view)],
            "camera_from": camera_from,
        },
    )


def _decode(model, latent, n_points: int, method: str, seed: int):
    """(vertices, faces, patch_ids, uv, atlas mesh or None, missing) in the network's frame."""
    if not model.has_surface:
        with torch.no_grad():
            points = model.grid_points(latent)[0].float().cpu().numpy()
        missing = {
            "patch_ids": "the Points baseline decodes a point cloud: no patches",
            "uv": "the Points baseline has no template",
        }
        if method == "psr":
            normals = points[:, 3:] / np.linalg.norm(points[:, 3:], axis=1, keepdims=True).clip(1e-12)
            V, F = psr_mesh_from_points(points[:, :3], normals, augment=True, seed=seed)
            return V, F, None, None, None, missing
        missing["faces"] = "the Points baseline decodes a point cloud (method='psr' meshes it when it has normals)"
        return points[:, :3], None, None, None, None, missing
    mesh = model.generate_mesh(latent, n_points)
    if method == "psr":
        V, F = psr_mesh_from_generated(mesh.vertices, mesh.faces, seed=seed)
        reason = "Poisson reconstruction makes a new mesh: its vertices come from no patch"
        return V, F, None, None, mesh, {"patch_ids": reason, "uv": reason}
    return mesh.vertices, mesh.faces, mesh.patch_ids, mesh.uv, mesh, {}


def _held_out_chamfer(net, latent, held_out: torch.Tensor) -> float:
    """Chamfer x1e3 (network frame) of the decoded shape's regular grid to held-out points of the input."""
    with torch.no_grad():
        points = net.grid_points(latent.to(net.device))[..., :3].float().cpu()
    return chamfer_distance(points, held_out[None]).loss.item() * 1e3


# --- two shapes ----------------------------------------------------------------------------------------------------


@dataclass
class Correspondence:
    """Points of shape A and where they land on shape B through the atlas (paper section 5.3); what
    :func:`correspond` gives.

    Attributes:
        points_a: float32 [N, 3] in A's frame and units (A's vertices for a mesh, its points for a cloud).
        points_b: float32 [N, 3] in B's frame and units: point i of A goes to ``points_b[i]``.
        colors: float [N, 3] RGB in [0, 1]: A's points coloured by position, the colour each carries to B.
        a, b: the two reconstructions (:class:`Reconstruction`), whose vertex j is the same template point in both.
        template_colors: float [n, 3] RGB in [0, 1] per vertex of ``a`` and ``b``: A's reconstruction coloured by
            position, so the two are coloured alike through the template.
        report: ``a`` and ``b`` (the two reconstructions' reports), ``n_points`` (N) and ``refine`` (the steps).
    """

    points_a: np.ndarray
    points_b: np.ndarray
    colors: np.ndarray
    a: Reconstruction
    b: Reconstruction
    template_colors: np.ndarray
    report: dict

    def save(self, folder: str | os.PathLike, overwrite: bool = False) -> dict[str, Path]:
        """Write ``folder/map.npz`` (points_a, points_b, colors) and the two meshes ``a.ply``, ``b.ply`` coloured by
        ``template_colors``; each atomically, none over an existing file (checked for all three before any is
        written) unless ``overwrite``, never over the inputs or the checkpoint. Returns their paths under the keys
        ``"map"``, ``"a"``, ``"b"``."""
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise InputError(f"{folder} is a file: correspond writes a folder (map.npz, a.ply, b.ply)")
        names = {"map": folder / "map.npz", "a": folder / "a.ply", "b": folder / "b.ply"}
        protected = tuple(self.a.protected) + tuple(self.b.protected)
        for path in names.values():
            check_destination(path, protected, overwrite, mesh=True if path.suffix == ".ply" else None)
        folder.mkdir(parents=True, exist_ok=True)
        rgba = (np.c_[self.template_colors, np.ones(len(self.template_colors))] * 255).round().astype(np.uint8)
        arrays = {"points_a": self.points_a, "points_b": self.points_b, "colors": self.colors}

        def write_map(tmp: str) -> None:
            with open(tmp, "wb") as f:  # a file object: np.savez would add ".npz" to a name without it
                np.savez(f, **arrays)

        atomic_write(names["map"], write_map, overwrite=overwrite)
        save_mesh(names["a"], self.a.vertices, self.a.faces, rgba, overwrite=overwrite)
        save_mesh(names["b"], self.b.vertices, self.b.faces, rgba, overwrite=overwrite)
        return names

    def colors_on(self, points_b) -> np.ndarray:
        """RGB colours [M, 3] in [0, 1] for points [M, 3] of B (e.g. its own mesh's vertices, in B's frame): each
        takes the colour of the A point that landed nearest to it -- pulled, so every point of B is coloured, also
        where nothing landed."""
        return pull_colors(self.colors, self.points_b, points_b)

    def show(self, title: str = "A -> B through the atlas"):
        """Both reconstructions side by side (+Y up), coloured alike through the template."""
        shapes = side_by_side([self.a.shape("A", self.template_colors), self.b.shape("B", self.template_colors)])
        return _show(shapes, title)


def correspond(
    model: ShapeNetwork,
    a,
    b,
    *,
    refine: int = 0,
    refine_decoder: bool = False,
    up: str | None = None,
    front: str | None = None,
    n_points: int = 10_000,
    seed: int = 0,
    device: str | torch.device | None = None,
    precision: str | None = None,
) -> Correspondence:
    """Map shape ``a`` onto shape ``b`` through the network's atlas (paper section 5.3, 3D-CODED's
    correspondences).

    Each point of A goes to its nearest point on A's reconstruction, whose template coordinate (patch, uv) is then
    decoded with B's code.

    Args:
        model: an auto-encoder with a surface (AtlasNet), not a single-view network or the Points baseline.
        a, b: meshes or point clouds, files or arrays as :func:`reconstruct` takes them (not images).
        refine: steps fitting each code to its shape first (and with ``refine_decoder`` a decoder copy), which
            makes the map follow the shapes more closely.
        refine_decoder: with ``refine``, tune a copy of the decoder too.
        up, front: the frame of both inputs, as in :func:`reconstruct` (``up="auto"`` finds each one's).
        n_points: vertices of the two reconstructions the map goes through.
        seed: fixes every random draw.
        device, precision: as in :func:`reconstruct`.

    Returns:
        :class:`Correspondence`: A's own points (a mesh's vertices, a cloud's points) and where each lands on B,
        in each input's frame and units."""
    model = check_network(model, "correspond")
    if not model.has_surface:
        raise InputError(f"correspond maps points through the atlas: {model.kind} has no surface to map through")
    if model.reads_images:
        raise InputError("correspond maps 3-D shapes: a single-view network reads images (use an auto-encoder)")
    kinds = {_input_kind(s) for s in (a, b)}
    if "image" in kinds:
        raise InputError("correspond maps 3-D shapes: give two meshes or point clouds, not an image")
    options = dict(
        refine=refine,
        refine_decoder=refine_decoder,
        up=up,
        front=front,
        n_points=n_points,
        method="grid",
        view=None,
        seed=seed,
        device=device,
        precision=precision,
    )
    ra, inp_a, _, _, mesh_a = _reconstruct(model, a, **options)
    rb, inp_b, net_b, z_b, _ = _reconstruct(model, b, **options)
    own = _own_points(a)
    canonical = own @ inp_a.rotation.T if inp_a.rotation is not None else own
    patch_ids, coords, _ = nearest_atlas_coordinates(mesh_a, (canonical - inp_a.center) / inp_a.scale)
    landed = decode_at(net_b, z_b, patch_ids, coords)
    report = {"a": ra.report, "b": rb.report, "n_points": len(own), "refine": refine}
    return Correspondence(
        own.astype(np.float32),
        inp_b.to_file_frame(landed).astype(np.float32),
        position_colors(own),
        ra,
        rb,
        position_colors(mesh_a.vertices),
        report,
    )


def _input_kind(source) -> str:
    if isinstance(source, (str, os.PathLike)):
        return "image" if Path(source).suffix.lower() in IMAGE_SUFFIXES else "shape"
    arr = source if isinstance(source, tuple) or hasattr(source, "faces") else np.asarray(source)
    return "image" if getattr(arr, "ndim", 2) == 3 else "shape"


def _own_points(source) -> np.ndarray:
    """A's points to map, in its own frame: a mesh's vertices, a cloud's points."""
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        suffix = path.suffix.lower()
        if suffix in MESH_SUFFIXES and (suffix != ".ply" or ply_has_faces(path)):
            return np.asarray(load_mesh(path).V, np.float64)
        if suffix in CLOUD_SUFFIXES:
            return read_point_cloud(path)
    if hasattr(source, "vertices"):
        return np.asarray(source.vertices, np.float64)
    if isinstance(source, tuple):
        return checks.points(source[0], "mesh: V")
    return checks.points(source, "points", extra_columns=True)


# --- a texture -----------------------------------------------------------------------------------------------------


@dataclass
class Textured:
    """A reconstruction with a texture atlas, what :func:`texture` gives.

    Attributes:
        vertices: [n, 3] in the input's frame and units (with xatlas, a vertex on a seam appears once per chart).
        faces: [m, 3] vertex indices.
        uv: [n, 2] texture coordinates in [0, 1].
        image: the texture (a PIL image; by default a checker that shows the distortion).
        method: how the atlas was made, ``"slim"`` or ``"xatlas"``.
        distortion: the layout's distortion (:class:`atlasnet_lib.parameterization.Distortion`).
        protected: the files :meth:`save` never writes over (the input file, the checkpoint).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    image: object
    method: str
    distortion: object
    protected: tuple[Path, ...] = field(default=(), repr=False)

    def save(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Write a binary glTF (``.glb``, the only suffix accepted) with the texture embedded, atomically; returns
        the path written. Never over the input or the checkpoint, an existing file only with ``overwrite``."""
        path = check_destination(path, self.protected, overwrite)
        if path.suffix.lower() != ".glb":
            raise InputError(f"{path}: a textured mesh is written as .glb (the texture inside the file)")
        return save_textured_glb(path, self.vertices, self.faces, self.uv, self.image, overwrite=overwrite)


TEXTURE_METHODS = ("slim", "xatlas")


def texture(result: Reconstruction, method: str = "slim", image=None, max_iterations: int = 100) -> Textured:
    """A texture atlas for ``result`` (paper section 5.3); save it with ``.save("shape.glb")``.

    Args:
        result: a reconstruction with faces (not a point cloud).
        method: ``"slim"`` keeps AtlasNet's own charts (one per square patch), scales each to its 3-D area, removes
            their distortion with libigl's SLIM and packs them; ``"xatlas"`` cuts and packs the mesh anew with
            xatlas (any mesh: a Poisson one, a sphere or template-mesh network's too).
        image: the texture (default: a checker that shows the remaining distortion).
        max_iterations: the most SLIM iterations, its stopping rule (``"slim"`` only;
            :func:`atlasnet_lib.parameterization.slim_charts`).

    Returns:
        :class:`Textured`, in ``result``'s frame and units, with the same protected files.

    ``"slim"`` on a reconstruction without 2-D charts is an ``InputError`` that says why and suggests
    ``"xatlas"``."""
    if method not in TEXTURE_METHODS:
        raise InputError(f"texture: method must be one of {TEXTURE_METHODS}, got {method!r}")
    if result.faces is None:
        raise InputError("texture: this reconstruction is a point cloud (no faces to texture)")
    image = P.checker_texture(1024, 32) if image is None else image
    V, F = np.asarray(result.vertices, np.float64), np.asarray(result.faces)
    if method == "xatlas":
        vmap, Fx, UVx, _ = P.xatlas_atlas(V, F)
        return Textured(V[vmap], Fx, UVx, image, method, P.distortion(V[vmap], Fx, UVx), result.protected)
    if result.uv is None or result.uv.shape[1] != 2:
        why = (result.report.get("missing") or {}).get("uv") or f"a {result.template} template has no 2-D charts"
        raise InputError(
            f"texture(method='slim') starts from the square patches' charts, which this reconstruction "
            f"lacks ({why}): use method='xatlas'"
        )
    layout = P.parameterize_atlas(V, F, result.uv, max_iterations=max_iterations, with_xatlas=False)
    return Textured(V, F, layout.uv["slim"], image, method, layout.distortion["slim"], result.protected)
