"""``python -m atlasnet_lib train | evaluate | reconstruct | correspond``: the library's commands, presets plus
``--set field=value`` overrides (the paper's reproduction has its own: ``python -m atlasnet_lib.paper``). A thin
layer over the library: ``reconstruct`` and ``correspond`` are ``atlasnet_lib.reconstruct`` / ``.correspond`` /
``.texture`` with their options, and print the API's reports.

Data sources (``--data``): ``objects`` (the CC0 set, cached in the AtlasNet layout), ``humans`` (anny bodies),
``shapenet:DIR`` (AtlasNet's data folder with ShapeNetV1PointCloud / ShapeNetV1Renderings), ``faust:DIR``
(the FAUST folder with training/registrations) and ``folder:DIR`` (any folder of meshes).
Errors in files or options (``checks.InputError``, a bad checkpoint or run folder, a missing or existing file) are
printed as one line ``error: ...`` and exit code 2; any other exception is a bug and shows its traceback (exit code
1). Nothing is written over a user's file: ``train --out`` takes a new or empty folder or an earlier run folder
(locked while training), ``reconstruct --out`` a new file unless ``--overwrite``, never the input or the checkpoint
(with ``--input DIR``: a folder other than the input's, one new file per input), ``correspond --out`` a folder.

The networks expect +Y up, the front towards -Z (objects) or +Z (humans); ``reconstruct --up/--front`` describe
an input in another frame, ``--up auto`` searches it.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import sys
import typing
import warnings
from pathlib import Path

import torch
import torch.distributed as dist

from . import api
from .checkpoints import CheckpointError
from .checks import InputError, camera_view
from .config import PRESETS, AtlasNetConfig, preset
from .data import FirstItems, open_dataset
from .files import MESH_FORMATS, POINT_FORMATS, atomic_write, check_destination, check_output_format
from .inputs import CLOUD_SUFFIXES, IMAGE_SUFFIXES, MESH_SUFFIXES
from .precision import PRECISION_ENV, PRECISIONS, requested
from .runfolder import RunFolderError, check_run_folder
from .training import train

EXIT_USAGE = 2  # as argparse: the input files or options cannot be used


class UsageError(InputError):
    """A command-line option, or a combination of options, that cannot be used."""


def parse_overrides(pairs: list[str]) -> dict:
    """``--set`` pairs as typed config values, by the config's field types: ``["n_patches=5",
    "decoder_widths=256,128"]`` -> ``{"n_patches": 5, "decoder_widths": (256, 128)}``.

    A bool reads true/false, 1/0, yes/no. A pair without ``=``, an unknown field or an unreadable value is a
    ``UsageError`` naming it."""
    hints = typing.get_type_hints(AtlasNetConfig)
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise UsageError(f"--set expects field=value, got {pair!r}")
        name, text = pair.split("=", 1)
        if name not in hints:
            raise UsageError(
                f"--set: unknown config field {name!r}; valid fields: "
                f"{sorted(f.name for f in dataclasses.fields(AtlasNetConfig))}"
            )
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


def _config_from_args(args) -> AtlasNetConfig:
    overrides = parse_overrides(args.set or [])
    if getattr(args, "seed", None) is not None:
        overrides["seed"] = args.seed
    try:
        return preset(args.preset, **overrides)
    except ValueError as exc:  # the config's own validation of the values given with --set
        raise UsageError(f"--set: {exc}") from None


def cmd_train(args) -> dict:
    """``train``: build the config (preset, ``--set``, ``--seed``), open the data and train into ``--out``.

    Under torchrun (``WORLD_SIZE`` > 1) it joins the process group (nccl on CUDA, else gloo). Returns rank 0's
    report -- the checkpoint, the epochs, the precision and the last epoch's figures -- and None on other ranks."""
    cfg = _config_from_args(args)
    forced = _forced_precision(args, cfg)
    requested(forced, default=cfg.precision)  # a bad $ATLASNET_PRECISION is refused before anything is built
    check_run_folder(args.out)  # refuse at once, not after the datasets (maybe a cache build) are ready
    categories = args.categories.split(",") if args.categories else None
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    if distributed:
        dist.init_process_group("nccl" if args.device.startswith("cuda") else "gloo")
        if args.device.startswith("cuda"):
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    try:
        train_set = open_dataset(args.data, "train", cfg, categories, augment=True)
        test_set = open_dataset(args.data, "test", cfg, categories) if not args.no_eval else None
        eval_train = None
        if args.eval_train and not args.no_eval:
            eval_train = FirstItems(open_dataset(args.data, "train", cfg, categories), args.eval_train_shapes)
        res = train(
            cfg,
            train_set,
            test_set,
            args.out,
            device=args.device,
            resume=not args.no_resume,
            decoder_from=args.decoder_from,
            freeze_decoder=not args.finetune_decoder,
            init_from=args.init_from,
            progress=not args.quiet,
            stop_after_epochs=args.stop_after_epochs,
            eval_every=args.eval_every,
            eval_train_set=eval_train,
            metadata={"data_spec": args.data, "categories": categories},
            precision=forced,
        )
        rank = torch.distributed.get_rank() if distributed else 0
        if distributed:
            # The DDP wrapper (its reducer holds the group and hooks into autograd) sits in reference cycles: free
            # it now, while the group is alive, not during the interpreter's teardown. Then no rank tears the group
            # down while another still talks to it (rank 0 writes the last checkpoint). Both guard against a gloo
            # abort at the end of a run ("terminate called without an active exception").
            gc.collect()
            torch.distributed.barrier()
    finally:
        if distributed:
            dist.destroy_process_group()
    if rank != 0:
        return None  # rank 0 reports for everyone
    last = res.history[-1] if res.history else {}
    return {"checkpoint": str(res.checkpoint), "epochs": len(res.history), "precision": res.precision, **last}


def _forced_precision(args, cfg: AtlasNetConfig) -> str | None:
    """The precision a ``train`` command asks for explicitly: ``--precision`` or ``--set precision=`` (either beats
    ``$ATLASNET_PRECISION``, which beats the preset's); None when neither is given."""
    in_set = "precision" in parse_overrides(args.set or [])
    if args.precision and in_set and args.precision != cfg.precision:
        raise UsageError(f"--precision {args.precision} and --set precision={cfg.precision} disagree: give one")
    return args.precision or (cfg.precision if in_set else None)


def cmd_evaluate(args) -> dict:
    """``evaluate``: the checkpoint's mean Chamfer (x1e3 too) and F-score on a split (:func:`atlasnet_lib.evaluate`).

    ``--data`` and ``--categories`` default to what the checkpoint was trained on (its record), so a humans
    network is measured on the bodies and a leave-one-out one on its own categories, not on whatever the CLI's
    default happens to be; given explicitly, they are used as they are (with a note on stderr when the data
    differs). Returns the means, without the per-shape figures."""
    model = api.load(args.checkpoint, args.device)
    spec = model.record.data
    if args.data and spec and args.data != spec:
        print(
            f"note: {args.checkpoint} was trained on --data {spec}; evaluating on --data {args.data} as asked",
            file=sys.stderr,
        )
    categories = args.categories.split(",") if args.categories else None
    try:
        metrics = api.evaluate(model, data=args.data, split=args.split, categories=categories, device=args.device)
    except InputError as exc:
        if args.data or not spec or categories is not None:
            raise UsageError(str(exc).replace("categories", "--categories", 1)) from None
        raise UsageError(
            f"{exc} (the data {args.checkpoint} records it was trained on; pass --data to evaluate on other data)"
        ) from None
    metrics.pop("per_shape")  # the command prints the means; an.evaluate gives each shape's figures too
    return {"checkpoint": args.checkpoint, **metrics}


# --- reconstruct and correspond: the options as the API's arguments, its reports printed -------------------------


@dataclasses.dataclass
class Outcome:
    """A command's report with an exit code of its own: some files of a folder could not be done."""

    report: dict
    exit_code: int


REPORT_FILE = "report.json"  # reconstruct --input DIR: what became of each file, in the output folder
CORRESPOND_FILES = ("map.npz", "a.ply", "b.ply")  # what Correspondence.save writes


def _user_errors() -> tuple[type[BaseException], ...]:
    """What the user can fix (one line ``error: ...``); anything else is a bug and keeps its traceback. Every input
    check raises InputError (UsageError among them); the library's missing- and existing-file errors name the path."""
    return InputError, CheckpointError, RunFolderError, FileNotFoundError, FileExistsError


def _view(text: str | None) -> tuple[float, ...] | None:
    """``--view``, checked as the API checks a view (:func:`atlasnet_lib.checks.camera_view`), named as the flag."""
    if text is None:
        return None
    try:
        return camera_view(text, "--view")
    except InputError:
        raise UsageError(
            f"--view {text!r}: expected AZIMUTH,ELEVATION in degrees, e.g. --view 30,25 (or the 5 "
            "numbers of a rendering_metadata.txt row)"
        ) from None


def _reconstruct_options(args) -> dict:
    """The keyword arguments of ``api.reconstruct`` from the command line."""
    _flagged(api.check_refinement, args.refine or 0, args.refine_decoder, args.view)
    return dict(
        refine=args.refine or 0,
        refine_decoder=args.refine_decoder,
        up=args.up,
        front=args.front,
        n_points=args.points,
        method=args.method,
        view=_view(args.view),
        seed=args.seed,
        device=args.device,
        precision=args.precision,
    )


# the commands of python -m atlasnet_lib.paper (atlasnet_lib.paper.cli), which this command line points to
PAPER_COMMANDS = ("reproduce", "results", "notebooks", "demo")

# the API's option names in its errors, as the command line spells them
FLAGS = {
    "refine_decoder": "--refine-decoder",
    "refine=N": "--refine N",
    "without refine": "without --refine",
    "view ": "--view ",
    "method=": "--method ",
    "up='auto'": "--up auto",
    "n_points": "--points",
}


def _flagged(check, *args) -> None:
    """``check(*args)`` -- one of the API's option checks -- its error naming the command line's flags."""
    try:
        check(*args)
    except InputError as exc:
        message = str(exc)
        for name, flag in FLAGS.items():
            message = message.replace(name, flag)
        raise UsageError(message) from None


def _writes_mesh(model, args) -> bool:
    """Whether the output has faces: a surface network's does; the Points baseline's only through Poisson (psr)."""
    return model.has_surface or args.method == "psr"


def _destination(path, protected, overwrite: bool, mesh: bool | None) -> Path:
    """:func:`~atlasnet_lib.files.check_destination` for an ``--out`` option: its refusal names the option."""
    try:
        return check_destination(path, protected, overwrite, mesh)
    except (InputError, FileExistsError) as exc:
        raise UsageError(f"--out: {exc}") from None


def _check_texture(model, args, suffix: str, instead: str) -> None:
    """--texture writes a .glb of a mesh: refused at once for another suffix (``instead`` says what to give) or a
    network that decodes a point cloud."""
    if not args.texture:
        return
    if suffix.lower() != ".glb":
        raise UsageError(
            f"--texture writes a textured binary glTF (the texture inside the file): give {instead}, "
            f"not {suffix or 'a name without extension'}"
        )
    if not _writes_mesh(model, args):
        raise UsageError(f"--texture: this network ({model.kind}) decodes a point cloud, with no faces to texture")


def _tell(report: dict, name: str = "") -> None:
    """What happened to one input, on stderr: the notices, the orientation found, the refinement before -> after."""
    prefix = f"{name}: " if name else ""
    for notice in report.get("notices", []):
        print(f"notice: {prefix}{notice}", file=sys.stderr)
    frame = report.get("frame") or {}
    if frame.get("how") == "auto":
        print(
            f"{prefix}orientation (--up auto, {frame.get('seconds', 0):.1f} s): up {frame['up']}, front "
            f"{frame['front']}",
            file=sys.stderr,
        )
    if "refinement" in report:
        print(f"{prefix}{_refinement_line(report)}", file=sys.stderr)


def _refinement_line(report: dict) -> str:
    r = report["refinement"]
    if "silhouette_before" in r:
        return (
            f"refinement ({r['what']}, to the silhouette, {r['steps']} steps, {r['seconds']:.1f} s; camera from "
            f"{r['camera_from']}): 2-D Chamfer x1e3 to the silhouette {r['silhouette_before'] * 1e3:.3f} -> "
            f"{r['silhouette_after'] * 1e3:.3f}"
        )
    if "chamfer_x1e3_before" in r:
        return (
            f"refinement ({r['what']}, {r['steps']} steps, {r['seconds']:.1f} s): Chamfer x1e3 to "
            f"{report['measured_on']} {r['chamfer_x1e3_before']:.3f} -> {r['chamfer_x1e3_after']:.3f}"
        )
    return (
        f"refinement ({r['what']}, {r['steps']} steps, {r['seconds']:.1f} s): Chamfer x1e3 to the input points "
        f"{r['loss_before'] * 1e3:.3f} -> {r['loss_after'] * 1e3:.3f}"
    )


def _write(result, out: Path, args) -> dict:
    """Save ``result`` (textured with ``--texture``) at ``out``; the report of what was written."""
    report = {"output": None, **result.report}
    if args.texture:
        textured = api.texture(result, args.texture)
        d = textured.distortion
        report["texture"] = {"method": args.texture, "distortion": {"E_a": d.E_a, "E_s": d.E_s, "E_d": d.E_d}}
        path = textured.save(out, overwrite=args.overwrite)
    else:
        path = result.save(out, overwrite=args.overwrite)
        if result.faces is not None and out.suffix.lower() in (".xyz", ".npy"):
            report["note"] = f"{out.suffix} holds points: the mesh's {len(result.vertices)} vertices, without faces"
    report["output"] = str(path)
    return report


def cmd_reconstruct(args):
    """``reconstruct``: one file to ``--out`` (its report, with ``output``), or with ``--input DIR`` every file
    of the folder the network reads (an :class:`Outcome`: exit code 2 if any failed).

    The options and each output are checked before its input is read. For one file, the notices, the orientation
    found and the refinement go to stderr; for a folder, one line per file, and ``report.json`` in ``--out``."""
    options = _reconstruct_options(args)
    if Path(args.input).is_dir():
        return _reconstruct_folder(args, options)
    if args.format is not None:
        raise UsageError("--format names the outputs' suffix with --input DIR; for one file, --out's suffix says it")
    model = api.load(args.checkpoint, args.device)
    _flagged(
        api.check_options, model, args.method, args.refine or 0, args.refine_decoder, args.view, args.up, args.points
    )
    _check_texture(model, args, Path(args.out).suffix, f"--out {Path(args.out).with_suffix('.glb')}")
    out = _destination(args.out, (args.input, args.checkpoint), args.overwrite, _writes_mesh(model, args))
    result = api.reconstruct(model, args.input, **options)
    _tell(result.report)
    return _write(result, out, args)


def _readable_suffixes(model) -> set[str]:
    return set(IMAGE_SUFFIXES) if model.reads_images else set(MESH_SUFFIXES) | set(CLOUD_SUFFIXES)


def _output_folder(args, folder: Path) -> Path:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file: with --input DIR (a folder), --out is the folder of the outputs")
    if not out.exists() and out.suffix.lower() in set(MESH_FORMATS) | set(POINT_FORMATS):
        raise UsageError(
            f"--input {folder} is a folder: --out names the folder of the outputs (one per input), not "
            f"a file like {out.name}"
        )
    if out.exists() and os.path.samefile(out, folder):
        raise UsageError(f"--out {out} is the --input folder: give another folder, so no output lands among the inputs")
    return out


def _output_suffix(model, args) -> str:
    suffix = "." + (args.format or ("glb" if args.texture else "ply")).lstrip(".").lower()
    _check_texture(model, args, suffix, "--format glb")
    try:
        check_output_format(f"x{suffix}", mesh=_writes_mesh(model, args))
    except InputError as exc:
        raise UsageError(f"--format {args.format}: {str(exc).split('; ', 1)[-1]}") from None
    return suffix


def _reconstruct_folder(args, options: dict) -> Outcome:
    """``reconstruct --input DIR --out DIR``: one output per file the network reads (same stem), one line each; a
    file that cannot be done is reported and skipped, the others go on; the exit code says whether any failed."""

    folder = Path(args.input)
    out = _output_folder(args, folder)
    model = api.load(args.checkpoint, args.device)
    _flagged(
        api.check_options, model, args.method, args.refine or 0, args.refine_decoder, args.view, args.up, args.points
    )
    suffix = _output_suffix(model, args)
    readable = _readable_suffixes(model)
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    inputs = [p for p in files if p.suffix.lower() in readable]
    if not inputs:
        raise UsageError(f"--input {folder}: no file that {model.kind} reads (accepted: {', '.join(sorted(readable))})")
    report_path = _destination(out / REPORT_FILE, (), args.overwrite, None)
    protected = (*inputs, Path(args.checkpoint))
    user_errors = _user_errors()
    entries, first_of = [], {}
    for src in inputs:
        target = out / (src.stem + suffix)
        entry = {"input": str(src), "output": str(target)}
        try:
            if target.name in first_of:
                raise UsageError(f"{target} is also the output of {first_of[target.name]}: rename one of the two")
            first_of[target.name] = src.name
            check_destination(target, protected, args.overwrite, mesh=None)
            result = api.reconstruct(model, src, **options)
            entry = {"input": str(src), **_write(result, target, args)}
        except user_errors as exc:
            message = str(exc) if str(src) in str(exc) else f"{src}: {exc}"
            entry["error"] = message
            print(f"error: {message}", file=sys.stderr)
        else:
            print(_file_line(src, entry), flush=True)
        entries.append(entry)
    failed = sum("error" in e for e in entries)
    summary = {
        "input": str(folder),
        "output": str(out),
        "checkpoint": args.checkpoint,
        "network": model.kind,
        "options": {k: v for k, v in options.items() if k != "device"},
        "texture": args.texture,
        "written": len(entries) - failed,
        "failed": failed,
        "not_read": [p.name for p in files if p.suffix.lower() not in readable],
        "files": entries,
    }
    text = json.dumps(summary, indent=1, default=str)
    atomic_write(report_path, lambda tmp: Path(tmp).write_text(text + "\n"), overwrite=args.overwrite)
    brief = {k: summary[k] for k in ("input", "output", "written", "failed", "not_read")}
    return Outcome({**brief, "report": str(report_path)}, EXIT_USAGE if failed else 0)


def _file_line(src: Path, entry: dict) -> str:
    """One file of a folder, done: where it went and what it measured."""
    parts = [f"{entry['n_vertices']:,} vertices"]
    if entry.get("n_faces"):
        parts.append(f"{entry['n_faces']:,} faces")
    if "chamfer_x1e3" in entry:
        parts.append(f"Chamfer x1e3 {entry['chamfer_x1e3']:.3f}")
    if "refinement" in entry:
        r = entry["refinement"]
        before, after = (
            ("chamfer_x1e3_before", "chamfer_x1e3_after")
            if "chamfer_x1e3_before" in r
            else ("silhouette_before", "silhouette_after")
            if "silhouette_before" in r
            else ("loss_before", "loss_after")
        )
        scale = 1 if before.startswith("chamfer_x1e3") else 1e3
        parts.append(f"refined {r[before] * scale:.3f} -> {r[after] * scale:.3f}")
    if entry.get("frame", {}).get("how") == "auto":
        parts.append(f"up {entry['frame']['up']}, front {entry['frame']['front']}")
    if entry.get("notices"):
        parts.append(f"{len(entry['notices'])} notice{'s' * (len(entry['notices']) > 1)} in {REPORT_FILE}")
    parts.append(f"{entry['seconds']:.1f} s")
    return f"{src.name} -> {entry['output']}: {', '.join(parts)}"


def cmd_correspond(args) -> dict:
    """``correspond``: points of A carried onto B through the atlas (:func:`atlasnet_lib.correspond`), written as
    OUT/map.npz, OUT/a.ply, OUT/b.ply; the three destinations are checked before the network is loaded. Returns
    the folder, the files and the correspondence's report."""
    _flagged(api.check_refinement, args.refine or 0, args.refine_decoder)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file: correspond writes a folder ({', '.join(CORRESPOND_FILES)})")
    protected = (args.a, args.b, args.checkpoint)
    for name in CORRESPOND_FILES:
        _destination(out / name, protected, args.overwrite, True if name.endswith(".ply") else None)
    model = api.load(args.checkpoint, args.device)
    found = api.correspond(
        model,
        args.a,
        args.b,
        refine=args.refine or 0,
        refine_decoder=args.refine_decoder,
        up=args.up,
        front=args.front,
        n_points=args.points,
        seed=args.seed,
        device=args.device,
        precision=args.precision,
    )
    for name, shape in (("A", found.a), ("B", found.b)):
        _tell(shape.report, name)
    files = found.save(out, overwrite=args.overwrite)
    return {"output": str(out), "files": {k: str(v) for k, v in files.items()}, **found.report}


def positive(kind):
    """An argparse ``type`` that reads a ``kind`` (e.g. ``int``) and refuses a value <= 0."""

    def parse(text: str):
        value = kind(text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return value

    return parse


AXIS_CHOICES = ["x", "y", "z", "-x", "-y", "-z"]
RECONSTRUCT_DESCRIPTION = """\
Encode one file with a trained network and write its reconstruction, in the input's own frame and units
(atlasnet_lib.reconstruct; its report is printed as JSON). With --input DIR --out DIR: every file of the folder
the network reads, one output each (same name, --format's suffix), one line each, and DIR/report.json; a file
that fails is reported and skipped, and the exit code is 2 if any failed.

Input frame: the networks were trained with +Y up and the front towards -Z (the objects, ShapeNet's convention)
or +Z (the human bodies, FAUST's). For an input in another frame, say which of its axes points up (--up) and
which way it faces (--front), e.g. --up z --front -y for a Z-up file facing -Y (as Blender's front view shows
it): the input is rotated into the networks' frame before encoding and the output rotated back, so it overlays
the input. --up alone turns the given axis to +Y by the smallest rotation. Without them nothing is rotated; when
the input looks clearly not Y-up (its vertical spread below any training shape's) a notice: line suggests --up.
--up auto finds the frame itself: of the 24 axis-aligned rotations, the one whose reconstruction fits best.
"""


def _model_options(p) -> None:
    """The config options of a command that builds a network: a preset, ``--set`` overrides, the seed."""
    p.add_argument("--preset", default="laptop", choices=sorted(PRESETS))
    p.add_argument("--set", action="append", metavar="FIELD=VALUE", help="override a config field (repeat)")
    p.add_argument("--seed", type=int, default=None)
    _precision_option(
        p,
        "the training steps run at: auto (bf16 only where the CPU or GPU computes it natively), "
        "fp32 or bf16; same as --set precision=... (default: $ATLASNET_PRECISION, else the "
        "preset's: laptop auto, paper and official fp32; a resumed run: the precision it asked for)",
    )


def _precision_option(
    p,
    what: str = "refinement and the orientation search run at: auto (bf16 only where the "
    "CPU or GPU computes it natively), fp32 or bf16; encoding, decoding and every "
    f"figure are float32 (default: ${PRECISION_ENV}, else auto)",
) -> None:
    p.add_argument("--precision", choices=PRECISIONS, default=None, help=f"what {what}")


def _train_parser(sub) -> None:
    """``train``: the data, the run folder, resuming, a decoder to start from, evaluation."""
    t = sub.add_parser("train", help="train a model (resumes from OUT/checkpoint.pt)")
    _model_options(t)
    t.add_argument("--data", default="objects")
    t.add_argument("--categories", default=None, help="comma-separated category names")
    t.add_argument(
        "--out",
        required=True,
        help="run folder: new, empty, or an earlier run to continue (never "
        "a folder holding other files); locked while training",
    )
    t.add_argument("--device", default="cpu")
    t.add_argument("--no-resume", action="store_true")
    t.add_argument("--no-eval", action="store_true")
    t.add_argument("--decoder-from", default=None, help="auto-encoder checkpoint (single view: frozen decoder)")
    t.add_argument("--finetune-decoder", action="store_true", help="with --decoder-from: train the decoder too")
    t.add_argument(
        "--init-from",
        default=None,
        help="start from this checkpoint's weights (same network), e.g. "
        "to fine-tune a frozen-decoder single-view model end to end",
    )
    t.add_argument("--stop-after-epochs", type=positive(int), default=None)
    t.add_argument("--eval-every", type=positive(int), default=1, help="test-set evaluation every N epochs")
    t.add_argument(
        "--eval-train",
        action="store_true",
        help="at each evaluation, also measure the training shapes (regular grid, no augmentation)",
    )
    t.add_argument(
        "--eval-train-shapes",
        type=positive(int),
        default=250,
        help="with --eval-train: measure the first N training shapes (default 250)",
    )
    t.add_argument("--quiet", action="store_true")


def _evaluate_parser(sub) -> None:
    """``evaluate``: a checkpoint measured on a split."""
    e = sub.add_parser("evaluate", help="Chamfer (x1e3) and F-score of a checkpoint on a split")
    e.add_argument("--checkpoint", required=True)
    e.add_argument(
        "--data", default=None, help="default: the data the checkpoint was trained on (its record), else objects"
    )
    e.add_argument(
        "--categories",
        default=None,
        help="comma-separated category names (default: the ones the checkpoint was trained on, with its --data)",
    )
    e.add_argument("--split", default="test", choices=["train", "test"])
    e.add_argument("--device", default="cpu")


def _reconstruct_parser(sub) -> None:
    """``reconstruct``: one file or a folder, the input's frame, the mesh, texture and refinement."""
    r = sub.add_parser(
        "reconstruct",
        help="mesh from a mesh, point cloud (.ply/.npy/.xyz) or image file, or from every such file of a folder",
        description=RECONSTRUCT_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("--checkpoint", required=True)
    r.add_argument(
        "--input",
        required=True,
        help="a file, or a folder: each file the network reads (meshes and "
        "point clouds, or images for a single-view network)",
    )
    r.add_argument(
        "--out",
        required=True,
        help="output file, new unless --overwrite: a mesh (.ply, .obj, .glb, "
        ".off, .stl) or points (.xyz, .npy: the vertices); with --input DIR "
        f"a folder (not the input's): one file per input and {REPORT_FILE}",
    )
    r.add_argument(
        "--format",
        default=None,
        metavar="SUFFIX",
        help="with --input DIR: the outputs' suffix, e.g. obj (default: ply, glb with --texture)",
    )
    r.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing outputs (never the input or the checkpoint); each file is replaced whole, atomically",
    )
    r.add_argument(
        "--up",
        choices=AXIS_CHOICES + ["auto"],
        default=None,
        help="the input's up axis (default y: the networks expect +Y up); auto: search the 24 "
        "axis-aligned rotations for the one the network fits best",
    )
    r.add_argument(
        "--front",
        choices=AXIS_CHOICES,
        default=None,
        help="the way the input faces (default: the networks' front, -z for objects, z for humans)",
    )
    r.add_argument("--points", type=positive(int), default=22_500, help="vertices of the output mesh")
    r.add_argument(
        "--method",
        default="grid",
        choices=["grid", "psr"],
        help="grid: the template's triangulation carried to 3D; psr: Poisson reconstruction from dense "
        "ray-shot oriented points (AtlasNet) or from predicted points + normals (Points baseline)",
    )
    r.add_argument(
        "--texture",
        default=None,
        choices=["slim", "xatlas"],
        help="write a textured .glb: slim keeps the patches as charts (SLIM, one per patch), xatlas cuts the mesh anew",
    )
    r.add_argument(
        "--refine",
        type=positive(int),
        default=None,
        metavar="N",
        help="test-time refinement: N Adam steps on the input's latent code, fitting the surface to the "
        "input's points (3D-CODED); prints the Chamfer before and after, to held-out input points. "
        "For an image (single-view network): fitting the surface's outline to the image's silhouette "
        "(transparent background) seen through its camera (--view)",
    )
    r.add_argument(
        "--view",
        default=None,
        metavar="AZ,EL",
        help="with --refine on an image: the camera's azimuth and elevation in degrees, as the renders' "
        "camera (default: the rendering_metadata.txt row beside a render named like 00.png)",
    )
    r.add_argument(
        "--refine-decoder",
        action="store_true",
        help="with --refine: optimise a copy of the decoder too (finer fit; the checkpoint is unchanged)",
    )
    _precision_option(r)
    r.add_argument("--device", default="cpu")
    r.add_argument("--seed", type=int, default=0)


def _correspond_parser(sub) -> None:
    """``correspond``: two shapes, their frame, the refinement of their codes."""
    c = sub.add_parser(
        "correspond",
        help="points of shape A carried onto shape B through the atlas: OUT/map.npz, "
        "OUT/a.ply, OUT/b.ply (coloured alike)",
    )
    c.add_argument("a", help="mesh or point cloud file")
    c.add_argument("b", help="mesh or point cloud file")
    c.add_argument("--checkpoint", required=True, help="an auto-encoder with a surface (AtlasNet)")
    c.add_argument("--out", required=True, help="output folder (its three files new unless --overwrite)")
    c.add_argument("--overwrite", action="store_true")
    c.add_argument(
        "--refine",
        type=positive(int),
        default=None,
        metavar="N",
        help="fit each shape's code in N steps first: the map follows the shapes more closely",
    )
    c.add_argument("--refine-decoder", action="store_true", help="with --refine: a decoder copy too")
    _precision_option(c)
    c.add_argument("--up", choices=AXIS_CHOICES + ["auto"], default=None, help="both inputs' up axis, or auto")
    c.add_argument("--front", choices=AXIS_CHOICES, default=None)
    c.add_argument(
        "--points", type=positive(int), default=10_000, help="vertices of the two reconstructions the map goes through"
    )
    c.add_argument("--device", default="cpu")
    c.add_argument("--seed", type=int, default=0)


def command_parser(prog: str, description: str, commands) -> argparse.ArgumentParser:
    """A parser of sub-commands: ``prog`` and ``description`` (shown as written) for ``--help``, and one command
    added by each of ``commands`` (a function given the sub-parsers); a command is required."""
    parser = argparse.ArgumentParser(
        prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add_command in commands:
        add_command(sub)
    return parser


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m atlasnet_lib``: ``train``, ``evaluate``, ``reconstruct``, ``correspond``; this
    module's docstring is its ``--help``."""
    return command_parser(
        "python -m atlasnet_lib", __doc__, (_train_parser, _evaluate_parser, _reconstruct_parser, _correspond_parser)
    )


COMMANDS = {"train": cmd_train, "evaluate": cmd_evaluate, "reconstruct": cmd_reconstruct, "correspond": cmd_correspond}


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


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A library warning on the command line is one ``warning: ...`` line, not a source location and its code."""
    print(f"warning: {message}", file=sys.stderr if file is None else file)


def main(
    argv: list[str] | None = None, parser: argparse.ArgumentParser | None = None, commands: dict | None = None
) -> int:
    """Run one command line and return its exit code; the command's result, if any, is printed as one line of JSON.

    Args:
        argv: the arguments (default: ``sys.argv[1:]``).
        parser: what parses them (default: :func:`build_parser`'s).
        commands: the function of each command name, called with the parsed arguments (default: this module's).

    Returns:
        0; 2 (``EXIT_USAGE``) for a mistake the user can fix -- printed as one ``error: ...`` line on stderr --, or
        the command's own exit code (an :class:`Outcome`). Anything else is a bug and propagates with its traceback.
        Library warnings are one ``warning: ...`` line each. (``python -m atlasnet_lib.paper`` runs its own commands
        through this too.)"""
    argv = sys.argv[1:] if argv is None else list(argv)
    if parser is None and argv and argv[0] in PAPER_COMMANDS:
        print(
            f"error: {argv[0]} is the paper's reproduction, not the library's: python -m atlasnet_lib.paper "
            f"{' '.join(argv)}",
            file=sys.stderr,
        )
        return EXIT_USAGE
    parser, commands = parser or build_parser(), commands or COMMANDS
    args = parser.parse_args(_attach_axis_values(argv))
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            result = commands[args.command](args)
    # Only what the user can fix is a usage error (see _user_errors). Anything else -- a plain ValueError included,
    # or a notebook of the sequence failing -- propagates with its traceback (exit code 1).
    except _user_errors() as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    code = 0
    if isinstance(result, Outcome):
        result, code = result.report, result.exit_code
    if result is not None:
        print(json.dumps(result, default=str))
    return code
