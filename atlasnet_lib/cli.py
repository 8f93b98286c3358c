"""``python -m atlasnet_lib train | evaluate | reconstruct | reproduce | notebooks | demo``: presets plus ``--set field=value`` overrides.

Data sources (``--data``): ``objects`` (the CC0 set, cached in the AtlasNet layout), ``humans`` (anny bodies),
``shapenet:DIR`` (AtlasNet's data folder with ShapeNetV1PointCloud / ShapeNetV1Renderings), ``faust:DIR``
(the FAUST folder with training/registrations) and ``folder:DIR`` (any folder of meshes).
Errors in files or options (``checks.InputError``, a bad checkpoint or run folder, a missing or existing file) are
printed as one line ``error: ...`` and exit code 2; any other exception is a bug and shows its traceback (exit code
1). Nothing is written over a user's file: ``train --out`` takes a new or empty folder or an earlier run folder
(locked while training), ``reconstruct --out`` a new file unless ``--overwrite``, never the input or the checkpoint.

The networks expect +Y up, the front towards -Z (objects) or +Z (humans); ``reconstruct --up/--front`` describe
an input in another frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import typing
from pathlib import Path

from .checks import InputError
from .config import PRESETS, AtlasNetConfig, preset

EXIT_USAGE = 2  # as argparse: the input files or options cannot be used


class UsageError(InputError):
    """A command-line option, or a combination of options, that cannot be used."""


def parse_overrides(pairs: list[str]) -> dict:
    """``["n_patches=5", "decoder_widths=256,128"]`` -> typed values, by the config's field types."""
    hints = typing.get_type_hints(AtlasNetConfig)
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise UsageError(f"--set expects field=value, got {pair!r}")
        name, text = pair.split("=", 1)
        if name not in hints:
            raise UsageError(f"--set: unknown config field {name!r}; valid fields: "
                             f"{sorted(f.name for f in dataclasses.fields(AtlasNetConfig))}")
        kind = hints[name]
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(text)
                out[name] = text.lower() in ("true", "1", "yes")
            elif kind in (int, float, str):
                out[name] = kind(text)
            else:  # tuple[int, ...]
                out[name] = tuple(int(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise UsageError(f"--set {name}: cannot read {text!r} as {getattr(kind, '__name__', kind)}") from None
    return out


def open_dataset(spec: str, split: str, cfg: AtlasNetConfig, categories: list[str] | None = None,
                 augment: bool = False):
    """A dataset from a ``--data`` spec (see the module docstring); ``augment``: the config's training-time
    augmentation (anisotropic scaling, flips, warps, mixing; warped renders for single view)."""
    from . import data

    kind, _, root = spec.partition(":")
    common = dict(split=split, n_points=cfg.n_input_points, seed=cfg.seed, **(cfg.augmentation if augment else {}))
    if augment:  # a training set: its items carry only what the network reads
        common.update(with_normals=cfg.model == "points" and cfg.predict_normals,
                      with_images=cfg.encoder == "resnet18")
        if cfg.warped_renders or cfg.mixed_renders:
            common.update(warped_renders=cfg.warped_renders, warped_amplitude=cfg.warped_amplitude,
                          mixed_renders=cfg.mixed_renders, variant_share=cfg.variant_share)
    if kind == "objects":
        data.preprocess_objects()  # builds the cache once, then reuses it
        return data.ShapeNetDataset(categories=categories, **common)
    if kind == "humans":
        return data.HumansDataset(**common)
    if kind not in ("shapenet", "faust", "folder"):
        raise UsageError(f"--data: unknown source {kind!r} (objects, humans, shapenet:DIR, faust:DIR, folder:DIR)")
    if not root:
        raise UsageError(f"--data {kind}: give the folder as {kind}:DIR")
    if not Path(root).is_dir():
        raise UsageError(f"--data {spec}: {root} is not a folder")
    if kind == "shapenet":
        return data.ShapeNetDataset(root=root, categories=categories, **common)
    if kind == "faust":
        return data.FaustDataset(root, **common)
    return data.MeshFolderDataset(root, categories=categories, **common)


def _config_from_args(args) -> AtlasNetConfig:
    overrides = parse_overrides(args.set or [])
    if getattr(args, "seed", None) is not None:
        overrides["seed"] = args.seed
    try:
        return preset(args.preset, **overrides)
    except ValueError as exc:  # the config's own validation of the values given with --set
        raise UsageError(f"--set: {exc}") from None


def cmd_train(args) -> dict:
    import torch

    from .runfolder import check_run_folder
    from .training import train

    cfg = _config_from_args(args)
    check_run_folder(args.out)  # refuse at once, not after the datasets (maybe a cache build) are ready
    categories = args.categories.split(",") if args.categories else None
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    if distributed:
        import torch.distributed as dist

        dist.init_process_group("nccl" if args.device.startswith("cuda") else "gloo")
        if args.device.startswith("cuda"):
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    try:
        train_set = open_dataset(args.data, "train", cfg, categories, augment=True)
        test_set = open_dataset(args.data, "test", cfg, categories) if not args.no_eval else None
        eval_train = None
        if args.eval_train and not args.no_eval:
            from .data import FirstItems

            eval_train = FirstItems(open_dataset(args.data, "train", cfg, categories), args.eval_train_shapes)
        res = train(cfg, train_set, test_set, args.out, device=args.device, resume=not args.no_resume,
                    decoder_from=args.decoder_from, freeze_decoder=not args.finetune_decoder, init_from=args.init_from,
                    progress=not args.quiet, stop_after_epochs=args.stop_after_epochs, eval_every=args.eval_every,
                    eval_train_set=eval_train, metadata={"data_spec": args.data, "categories": categories})
        rank = torch.distributed.get_rank() if distributed else 0
        if distributed:
            import gc

            # The DDP wrapper (its reducer holds the group and hooks into autograd) sits in reference cycles: free
            # it now, while the group is alive, not during the interpreter's teardown. Then no rank tears the group
            # down while another still talks to it (rank 0 writes the last checkpoint). Both guard against a gloo
            # abort at the end of a run ("terminate called without an active exception") seen in CI.
            gc.collect()
            torch.distributed.barrier()
    finally:
        if distributed:
            import torch.distributed as dist

            dist.destroy_process_group()
    if rank != 0:
        return None  # rank 0 reports for everyone
    last = res.history[-1] if res.history else {}
    return {"checkpoint": str(res.checkpoint), "epochs": len(res.history), **last}


def cmd_evaluate(args) -> dict:
    """``--data`` and ``--categories`` default to what the checkpoint was trained on (its record), so a humans
    network is measured on the bodies and a leave-one-out one on its own categories, not on whatever the CLI's
    default happens to be; given explicitly, they are used as they are (with a note when they differ)."""
    from .checkpoints import load_checkpoint
    from .training import evaluate, load_model

    path = _checkpoint_file(args.checkpoint)
    model, cfg = load_model(path, args.device)
    spec, recorded = recorded_data(load_checkpoint(path))
    data_spec = args.data or spec or "objects"
    if args.categories:
        categories = args.categories.split(",")
    else:
        categories = recorded if data_spec == spec else None
    if args.data and spec and args.data != spec:
        print(f"note: {path} was trained on --data {spec}; evaluating on --data {args.data} as asked",
              file=sys.stderr)
    try:
        dataset = open_dataset(data_spec, args.split, cfg, categories)
    except InputError as exc:
        if args.data:
            raise
        raise UsageError(f"{exc} (the data {path} records it was trained on; pass --data to evaluate on other "
                         "data)") from None
    metrics = evaluate(model, dataset, cfg, args.device)
    return {"checkpoint": args.checkpoint, "data": data_spec, "categories": categories, "split": args.split,
            "chamfer_x1e3": metrics["chamfer"] * 1e3, "fscore": metrics["fscore"], "n_shapes": metrics["n_shapes"]}


def recorded_data(state: dict) -> tuple[str | None, list[str] | None]:
    """(data spec, categories) a checkpoint was trained on, as far as its ``metadata`` says: ``data_spec`` and
    ``categories`` (run folders of ``train``; the project's checkpoints record the spec), else the ``--data`` and
    ``--categories`` of its recorded training ``command``. (None, None) when nothing is recorded."""
    import shlex

    meta = state.get("metadata") or {}
    spec, categories = meta.get("data_spec"), meta.get("categories")
    command = meta.get("command")
    if isinstance(command, str) and (spec is None or categories is None):
        options = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
        options.add_argument("--data")
        options.add_argument("--categories")
        ran, _ = options.parse_known_args(shlex.split(command))
        spec = spec or ran.data
        if categories is None and ran.categories:
            categories = ran.categories.split(",")
    return (str(spec) if spec else None), (list(categories) if categories else None)


def _checkpoint_file(path: str) -> Path:
    path = Path(path)
    if path.is_dir():
        hint = f" (the run's checkpoint is {path / 'checkpoint.pt'})" if (path / "checkpoint.pt").is_file() else ""
        raise UsageError(f"--checkpoint {path} is a folder, not a checkpoint file{hint}")
    return path


def _output_file(args) -> Path:
    """``--out`` as reconstruct may write it: never a folder, the input or the checkpoint (also through a link or
    under another name), and not an existing file unless ``--overwrite``."""
    out = Path(args.out)
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder: give a file name, e.g. {out / 'reconstruction.ply'}")
    for option in ("input", "checkpoint"):
        other = Path(getattr(args, option))
        if out.exists() and other.exists() and os.path.samefile(out, other):
            raise UsageError(f"--out {out} is the --{option} file {other}: refusing to write over it "
                             "(choose another output name)")
    if out.exists() and not args.overwrite:
        raise UsageError(f"--out {out} already exists: pass --overwrite to replace it, or choose another name")
    return out


def _trained_on(path: Path, cfg) -> str:
    """The training data's frame: "humans" (facing +Z) for networks trained on anny or FAUST bodies -- known from
    the data source recorded with the checkpoint (:func:`recorded_data`), or a human template -- else "objects"."""
    from .checkpoints import load_checkpoint

    spec = recorded_data(load_checkpoint(path))[0] or ""
    return "humans" if spec.split(":")[0] in ("humans", "faust") or cfg.template_mesh == "human" else "objects"


def _points_baseline_output(pred, cfg, args):
    """(V, F or None, colours, report) from the Points baseline's prediction [N, 3 or 6]."""
    import numpy as np

    if args.method == "psr":
        from .poisson import psr_mesh_from_points

        normals = pred[:, 3:] / np.linalg.norm(pred[:, 3:], axis=1, keepdims=True).clip(1e-12)
        V, F = psr_mesh_from_points(pred[:, :3], normals, augment=True, seed=args.seed)
        return V, F, None, {"n_vertices": len(V), "n_faces": len(F), "method": "psr"}
    return pred[:, :3], None, None, {"n_points": len(pred), "note": "Points baseline: a point cloud"}


def _atlas_output(model, latent, cfg, args):
    """(V, F, colours, report): the template's grid carried through the decoder at ``latent``, or its PSR mesh."""
    from .meshing import patch_colors

    mesh = model.generate_mesh(latent, args.points)
    V, F, ids = mesh.vertices, mesh.faces, mesh.patch_ids
    if args.method == "psr":
        from .poisson import psr_mesh_from_generated

        V, F = psr_mesh_from_generated(V, F, seed=args.seed)
        return V, F, None, {"n_vertices": len(V), "n_faces": len(F), "method": "psr"}
    return V, F, patch_colors(ids), {"n_vertices": len(V), "n_faces": len(F), "method": "grid"}


def _refine(model, cfg, inp, args):
    """Test-time refinement of the input's code (and, with --refine-decoder, of a decoder copy) to its points;
    the Chamfer before and after, to held-out points of the input, goes to stderr and into the report."""
    from .losses import chamfer_distance
    from .refine import RefineConfig, refine

    if inp.kind == "image":
        return _refine_to_image(model, args)
    if cfg.model == "points" and cfg.predict_normals:
        raise UsageError("--refine: the Points baseline + normals is not supported (its output is 6-D)")
    config = RefineConfig(steps=args.refine, what="latent+decoder" if args.refine_decoder else "latent",
                          seed=args.seed)
    target = inp.tensor[0]
    check, on = (inp.held_out, f"{len(inp.held_out)} held-out input points") if inp.held_out is not None else (
        target, "the input points themselves (too few spare points to hold some out)")
    result = refine(model, target, config, progress=sys.stderr.isatty())
    start = refine(model, target, RefineConfig(steps=0, seed=args.seed), progress=False)
    before, after = (chamfer_distance(r.points()[None].cpu(), check[None]).loss.item() for r in (start, result))
    print(f"refinement ({config.what}, {config.steps} steps, {result.seconds:.1f} s): Chamfer x1e3 to {on} "
          f"{before * 1e3:.3f} -> {after * 1e3:.3f}", file=sys.stderr)
    return result, {"what": config.what, "steps": config.steps, "seconds": round(result.seconds, 2),
                    "chamfer_before": before, "chamfer_after": after, "measured_on": on}


def _refine_to_image(model, args):
    """--refine on an image: the single-view code refined to the image's silhouette (its alpha channel), seen
    through the camera of --view or of the rendering_metadata.txt row beside an NN.png render
    (:func:`atlasnet_lib.refine.refine_to_silhouette`); the 2-D Chamfer to the silhouette before and after goes to
    stderr and into the report (an image has no 3-D points to measure against)."""
    import re

    import numpy as np
    from PIL import Image

    from .data.formats import read_render_view
    from .refine import RefineConfig, refine_to_silhouette

    if args.refine_decoder:
        raise UsageError("--refine-decoder: refining to an image moves only the code (one view does not constrain "
                         "the depth that a decoder copy could bend)")
    path = Path(args.input)
    metadata = path.parent / "rendering_metadata.txt"
    if args.view is not None:
        try:
            view = tuple(float(v) for v in args.view.split(","))
        except ValueError:
            view = ()
        if len(view) != 2 or not np.isfinite(view).all():
            raise UsageError(f"--view {args.view!r}: expected AZIMUTH,ELEVATION in degrees, e.g. --view 30,25")
        camera_from = "--view"
    elif re.fullmatch(r"\d+", path.stem) and metadata.is_file():
        view = read_render_view(path.parent, int(path.stem))
        camera_from = f"{metadata} row {int(path.stem)}"
    else:
        raise UsageError(f"--refine on an image fits its silhouette seen through its camera: pass --view "
                         f"AZIMUTH,ELEVATION (degrees, the renders' camera), or keep rendering_metadata.txt beside a "
                         f"render named like 00.png ({path} has neither)")
    with Image.open(path) as im:
        rgba = np.asarray(im.convert("RGBA"))
    config = RefineConfig(steps=args.refine, seed=args.seed)
    try:
        result = refine_to_silhouette(model, rgba, view, config, progress=sys.stderr.isatty())
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    before, after = result.losses[0], result.losses[-1]
    print(f"refinement (latent, to the silhouette, {config.steps} steps, {result.seconds:.1f} s; camera from "
          f"{camera_from}): 2-D Chamfer x1e3 to the silhouette {before * 1e3:.3f} -> {after * 1e3:.3f}",
          file=sys.stderr)
    return result, {"what": "latent", "fitted": "the image's silhouette", "steps": config.steps,
                    "seconds": round(result.seconds, 2), "silhouette_before": before, "silhouette_after": after,
                    "camera": list(view), "camera_from": camera_from}


def cmd_reconstruct(args) -> dict:
    import torch

    from .inputs import read_input
    from .meshing import check_output_format, save_mesh
    from .training import load_model

    if args.refine_decoder and not args.refine:
        raise UsageError("--refine-decoder goes with --refine N (the number of refinement steps)")
    if args.view is not None and not args.refine:
        raise UsageError("--view is the camera of an image refined with --refine N: without --refine it is unused")
    out = _output_file(args)
    checkpoint = _checkpoint_file(args.checkpoint)
    model, cfg = load_model(checkpoint, args.device)
    if cfg.model == "points" and args.method == "psr" and not cfg.predict_normals:
        raise UsageError("--method psr needs normals: this Points baseline predicts positions only")
    check_output_format(out, mesh=not (cfg.model == "points" and args.method == "grid"))
    inp = read_input(args.input, "image" if cfg.encoder == "resnet18" else "points", cfg.n_input_points,
                     cfg.image_size, args.seed, up=args.up, front=args.front, trained_on=_trained_on(checkpoint, cfg))
    for notice in inp.notices:
        print(f"notice: {notice}", file=sys.stderr)
    refined, refinement = _refine(model, cfg, inp, args) if args.refine else (None, None)
    with torch.no_grad():
        x = inp.tensor.to(args.device)
        if cfg.model == "points":
            pred = model(x)[0] if refined is None else refined.decode()[0]
            V, F, colors, report = _points_baseline_output(pred.cpu().numpy(), cfg, args)
        elif refined is None:
            V, F, colors, report = _atlas_output(model, model.encoder(x), cfg, args)
        else:
            V, F, colors, report = _atlas_output(refined.model, refined.latent, cfg, args)
    if refinement is not None:
        report["refinement"] = refinement
    # the output goes back to the input's frame (and units), so it overlays the input
    save_mesh(out, inp.to_file_frame(V), F, colors, overwrite=args.overwrite)
    if F is not None and out.suffix.lower() in (".xyz", ".npy"):
        report["note"] = f"{out.suffix} holds points: the mesh's {len(V)} vertices, without its faces"
    if args.up or args.front:
        report["input_frame"] = {"up": args.up or "y", "front": args.front}
    return {"output": str(out), **report}


def cmd_reproduce(args) -> dict:
    from .reproduce import reproduce

    if args.checkpoints is None:
        from .notebook.repo import LAPTOP_DIR, in_checkout

        if not in_checkout():
            raise UsageError("reproduce: give --checkpoints DIR (the default, checkpoints/laptop, is a folder of a "
                             "clone of the project)")
        checkpoints = LAPTOP_DIR
    else:
        checkpoints = Path(args.checkpoints)
    return reproduce(checkpoints, quick=args.quick, progress=not args.quiet, device=args.device)


def cmd_demo(args) -> dict:
    from .notebook.demo import run_demo
    from .fitting import FitConfig

    config = FitConfig(n_patches=1 if args.sphere else args.patches, template="sphere" if args.sphere else "square",
                       steps=args.steps, seed=args.seed)
    return run_demo(args.out, args.shape, config, mesh_points=args.mesh_points)


def _positive(kind):
    def parse(text: str):
        value = kind(text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return value
    return parse


AXIS_CHOICES = ["x", "y", "z", "-x", "-y", "-z"]
RECONSTRUCT_DESCRIPTION = """\
Encode one file with a trained network and write its reconstruction, in the input's own frame and units.

Input frame: the networks were trained with +Y up and the front towards -Z (the objects, ShapeNet's convention)
or +Z (the human bodies, FAUST's). For an input in another frame, say which of its axes points up (--up) and
which way it faces (--front), e.g. --up z --front -y for a Z-up file facing -Y (as Blender's front view shows
it): the input is rotated into the networks' frame before encoding and the output rotated back, so it overlays
the input. --up alone turns the given axis to +Y by the smallest rotation. Without them nothing is rotated; when
the input looks clearly not Y-up (its vertical spread below any training shape's) a notice: line suggests --up.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m atlasnet_lib", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    def model_options(p):
        p.add_argument("--preset", default="laptop", choices=sorted(PRESETS))
        p.add_argument("--set", action="append", metavar="FIELD=VALUE", help="override a config field (repeat)")
        p.add_argument("--seed", type=int, default=None)

    t = sub.add_parser("train", help="train a model (resumes from OUT/checkpoint.pt)")
    model_options(t)
    t.add_argument("--data", default="objects")
    t.add_argument("--categories", default=None, help="comma-separated category names")
    t.add_argument("--out", required=True, help="run folder: new, empty, or an earlier run to continue (never "
                                                "a folder holding other files); locked while training")
    t.add_argument("--device", default="cpu")
    t.add_argument("--no-resume", action="store_true")
    t.add_argument("--no-eval", action="store_true")
    t.add_argument("--decoder-from", default=None, help="auto-encoder checkpoint (single view: frozen decoder)")
    t.add_argument("--finetune-decoder", action="store_true", help="with --decoder-from: train the decoder too")
    t.add_argument("--init-from", default=None, help="start from this checkpoint's weights (same network), e.g. "
                                                     "to fine-tune a frozen-decoder single-view model end to end")
    t.add_argument("--stop-after-epochs", type=_positive(int), default=None)
    t.add_argument("--eval-every", type=_positive(int), default=1, help="test-set evaluation every N epochs")
    t.add_argument("--eval-train", action="store_true",
                   help="at each evaluation, also measure the training shapes (regular grid, no augmentation)")
    t.add_argument("--eval-train-shapes", type=_positive(int), default=250,
                   help="with --eval-train: measure the first N training shapes (default 250)")
    t.add_argument("--quiet", action="store_true")

    e = sub.add_parser("evaluate", help="Chamfer (x1e3) and F-score of a checkpoint on a split")
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--data", default=None, help="default: the data the checkpoint was trained on (its record), "
                                                "else objects")
    e.add_argument("--categories", default=None, help="comma-separated category names (default: the ones the "
                                                      "checkpoint was trained on, with its --data)")
    e.add_argument("--split", default="test", choices=["train", "test"])
    e.add_argument("--device", default="cpu")

    r = sub.add_parser("reconstruct", help="mesh from a mesh, point cloud (.ply/.npy/.xyz) or image file",
                       description=RECONSTRUCT_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("--checkpoint", required=True)
    r.add_argument("--input", required=True)
    r.add_argument("--out", required=True, help="output file, new unless --overwrite: a mesh (.ply, .obj, .glb, "
                                                ".off, .stl) or points (.xyz, .npy: the vertices)")
    r.add_argument("--overwrite", action="store_true", help="replace --out if it exists (never the input or the "
                                                            "checkpoint); the file is replaced whole, atomically")
    r.add_argument("--up", choices=AXIS_CHOICES, default=None,
                   help="the input's up axis (default y: the networks expect +Y up)")
    r.add_argument("--front", choices=AXIS_CHOICES, default=None,
                   help="the way the input faces (default: the networks' front, -z for objects, z for humans)")
    r.add_argument("--points", type=_positive(int), default=22_500, help="vertices of the output mesh")
    r.add_argument("--method", default="grid", choices=["grid", "psr"],
                   help="grid: the template's triangulation carried to 3D; psr: Poisson reconstruction from dense "
                        "ray-shot oriented points (AtlasNet) or from predicted points + normals (Points baseline)")
    r.add_argument("--refine", type=_positive(int), default=None, metavar="N",
                   help="test-time refinement: N Adam steps on the input's latent code, fitting the surface to the "
                        "input's points (3D-CODED); prints the Chamfer before and after, to held-out input points. "
                        "For an image (single-view network): fitting the surface's outline to the image's silhouette "
                        "(transparent background) seen through its camera (--view)")
    r.add_argument("--view", default=None, metavar="AZ,EL",
                   help="with --refine on an image: the camera's azimuth and elevation in degrees, as the renders' "
                        "camera (default: the rendering_metadata.txt row beside a render named like 00.png)")
    r.add_argument("--refine-decoder", action="store_true",
                   help="with --refine: optimise a copy of the decoder too (finer fit; the checkpoint is unchanged)")
    r.add_argument("--device", default="cpu")
    r.add_argument("--seed", type=int, default=0)

    rp = sub.add_parser("reproduce", help="Table 1 and FAUST analogues from the checkpoints, with the paper's claims")
    rp.add_argument("--quick", action="store_true", help="a few test shapes and fewer samples (for tests)")
    rp.add_argument("--checkpoints", default=None, metavar="DIR",
                    help="folder of the <name>.pt checkpoints (default: the project's checkpoints/laptop)")
    rp.add_argument("--device", default="cpu")
    rp.add_argument("--quiet", action="store_true")

    nb = sub.add_parser("notebooks", help="execute the notebook sequence; write executed copies and figures")
    nb.add_argument("--out", default="out/notebooks", help="output folder (default: out/notebooks)")
    nb.add_argument("--only", default=None, help="comma-separated notebook numbers, e.g. 01,03 (default: all)")
    nb.add_argument("--quick", action="store_true", help="ATLASNET_QUICK=1: smaller runs, every cell executed")
    nb.add_argument("--timeout", type=_positive(int), default=1800, help="seconds allowed per cell")
    nb.add_argument("--jobs", type=_positive(int), default=min(2, os.cpu_count() or 1),
                    help="notebooks executed at once, each kernel with cpu_count / jobs threads (default: 2 when the "
                         "machine has 2 cores or more: one notebook alone leaves the second core idle most of the time)")
    nb.add_argument("--threads", type=_positive(int), default=None,
                    help="threads of each kernel (OMP_NUM_THREADS; default: the cores divided among the jobs)")

    d = sub.add_parser("demo", help="fit AtlasNet patches directly to one shape; write a PLY mesh and a PNG")
    d.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    d.add_argument("--shape", default=None, help="mesh file to fit (default: an airplane of the CC0 set)")
    d.add_argument("--patches", type=_positive(int), default=10, help="number of square patches K")
    d.add_argument("--sphere", action="store_true", help="deform one sphere instead of K squares")
    d.add_argument("--steps", type=_positive(int), default=1500, help="optimisation steps")
    d.add_argument("--mesh-points", type=_positive(int), default=22_500, help="vertices of the output mesh")
    d.add_argument("--seed", type=int, default=0)
    return parser


def cmd_notebooks(args) -> dict:
    from .data import ensure_caches
    from .notebook.sequence import run_sequence

    only = [o.strip() for o in args.only.split(",") if o.strip()] if args.only else None
    # Built here, once, before any kernel starts: the notebooks run two at a time, and on a fresh clone one that
    # reads a cache would otherwise start while another is still building it (05 beside 01 did, and failed).
    ensure_caches()
    summary = run_sequence(args.out, only=only, quick=args.quick, timeout=args.timeout, jobs=args.jobs,
                           threads=args.threads)
    print(f"executed notebooks and figures in {Path(args.out).resolve()}")
    return summary


COMMANDS = {"train": cmd_train, "evaluate": cmd_evaluate, "reconstruct": cmd_reconstruct, "demo": cmd_demo,
            "reproduce": cmd_reproduce, "notebooks": cmd_notebooks}


def _attach_axis_values(argv: list[str]) -> list[str]:
    """``--up -x`` as ``--up=-x``: argparse would take the ``-x`` for an option and stop."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in ("--up", "--front") and i + 1 < len(argv) and argv[i + 1] in AXIS_CHOICES:
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    from .checkpoints import CheckpointError
    from .notebook.repo import use_checkout_defaults
    from .runfolder import RunFolderError

    use_checkout_defaults()  # run from a clone: its data and cache folders unless $ATLASNET_DATA/CACHE say otherwise
    args = build_parser().parse_args(_attach_axis_values(sys.argv[1:] if argv is None else list(argv)))
    try:
        result = COMMANDS[args.command](args)
    # Only what the user can fix is a usage error: every input check raises InputError (UsageError among them), and
    # the library's missing-file / existing-file errors name the path. Anything else -- a plain ValueError included,
    # or a notebook of the sequence failing -- propagates with its traceback (exit code 1).
    except (InputError, CheckpointError, RunFolderError, FileNotFoundError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if result is not None:
        print(json.dumps(result, default=str))
    return 0
