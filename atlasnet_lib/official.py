"""Auto-encoders trained by the official AtlasNet code, read into this project's ``official`` preset.

The official trainer (github.com/ThibaultGROUEIX/AtlasNet, master, commit c9aba65) leaves two files in its log
folder: ``network.pth``, the ``state_dict()`` of its ``EncoderDecoder`` (training/trainer_abstract.py saves the
``nn.DataParallel`` wrapper, so every key starts with ``module.``; a copy saved from the bare module has no prefix),
and ``options.json``, every command-line option plus the few the trainer adds (``dim_template``, paths, ``date``).
:func:`load_official` reads that pair into an :class:`~atlasnet_lib.models.AtlasNet` that, in eval mode, computes
the same latent codes and the same points for the same input and template points:

==============================================================  ==================================================
official state dict (model/model_blocks.py, model/atlasnet.py)  here (models.py)
==============================================================  ==================================================
``encoder.conv{1,2,3}``: Conv1d, kernel 1, weight [out, in, 1]  ``encoder.point_layers.{0,1,2}``: Linear [out, in]
``encoder.bn{1,2,3}`` / ``encoder.lin{1,2}`` / ``bn{4,5}``      ``point_bns.{0,1,2}`` / ``fcs.{0,1}`` / ``fc_bns``
``decoder.decoder.{k}.conv1``, ``conv2``, ``conv_list.{j}``,    ``decoder.weights.{i}[k]`` [K, out, in] and
``last_conv`` (one ``Mapping2Dto3D`` per primitive k)           ``decoder.biases.{i}[k]`` [K, out]
``decoder.decoder.{k}.bn1``, ``bn2``, ``bn_list.{j}``           ``decoder.bn_weights.{i}``, ``running_mean_{i}``
                                                                ... [K*C]: patch k's channel c at k*C + c
==============================================================  ==================================================

The options that define the network become config fields: ``nb_primitives`` -> ``n_patches``, ``template_type``
SQUARE / SPHERE -> ``template`` square / sphere, ``bottleneck_size`` -> ``latent_dim`` (the PointNet's pooled width
too), ``hidden_neurons`` and ``num_layers`` -> ``decoder_widths = (bottleneck, hidden, hidden x num_layers)``,
``activation`` (the decoder's; the PointNet always uses ReLU, here as there), ``number_points`` -> ``n_points`` and
``n_input_points``. The official decoder adds the latent after its first layer and has no output tanh: the
``official`` preset's ``latent_injection="add"``, ``output_activation="none"``.

``remove_all_batchNorms`` -> ``batch_norm=False``, for the decoder only: the official code replaces
``torch.nn.BatchNorm1d`` by an identity inside ``Atlasnet.__init__``, after ``EncoderDecoder`` has built the PointNet,
so that network's encoder keeps its batch norms (its keys tell; ``encoder_batch_norm`` follows them).

What cannot be represented is refused with a :class:`~atlasnet_lib.checkpoints.CheckpointError` naming the option:
single-view networks (``SVR``: the official ResNet-18), the activations sigmoid / logsigmoid / softsign, and several
SPHERE primitives (a sphere template has one patch here).

The same function, sampled differently -- these change which points are decoded, never how:

* the official regular square grid numbers vertex (i, j) as (i/g, j/g), its *first* coordinate the slow one;
  ``templates.square_grid`` makes the first coordinate the fast one. For a square number of points per patch
  (2,500 / 25 = 10 x 10) they are the same points in another order; otherwise the official grid rounds down to
  int(sqrt(n))^2 points, ``template_grid`` up to the smallest rows x cols >= n;
* the official regular sphere is ``pymesh.generate_icosphere(1, [0, 0, 0], 4)`` whatever ``number_points_eval``: four
  midpoint subdivisions of the icosahedron projected to the sphere, the 2,562 vertices ``sphere_mesh(frequency=16)``
  makes (``template_grid`` picks it for 2,500 points), in another order;
* its random training samples are one draw shared by the batch, here one draw per shape (templates.py).

``model.record.training["options"]`` keeps the options verbatim (the data: ``class_choice`` / ``shapenet13``,
``normalization``; the augmentations without a counterpart here: ``random_rotation``, ``random_translation``,
...). The schedule fields copied into ``cfg`` are ``nepoch``, ``batch_size``, ``lr_decay_{1,2,3}`` and the two
augmentations both codes share; ``cfg.lr`` stays the preset's (the official default, 1e-3), because
``options.json``'s ``lrate`` is the learning rate of the last epoch written (the official scheduler divides
``opt.lrate`` in place).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from .checkpoints import CheckpointError, read_weights
from .config import preset
from .models import AtlasNet
from .record import NetworkRecord

__all__ = ["load_official"]

NETWORK_FILE, OPTIONS_FILE = "network.pth", "options.json"
_TEMPLATES = {"SQUARE": ("square", 2), "SPHERE": ("sphere", 3)}
_ACTIVATIONS = ("relu", "softplus", "tanh")  # the official choices AtlasNetConfig.activation has, same functions
_SHOWN = 6  # keys listed per kind of problem in one error message


def load_official(path: str | os.PathLike, device: str | torch.device = "cpu") -> AtlasNet:
    """An official AtlasNet auto-encoder as this project's ``official`` preset network, in eval mode.

    ``path`` is the official ``network.pth`` or the log folder holding it; ``options.json`` is read beside it. The
    returned model has ``model.cfg`` (the ``official`` preset with the network's fields, and the schedule fields
    whose meaning is the same, from the options) and ``model.record`` (:class:`~atlasnet_lib.record.NetworkRecord`
    with ``source="official"``, ``training={"options_file": ..., "options": {the options verbatim}}``). Anything
    that cannot be read or represented raises one :class:`CheckpointError` naming the file and the problem.
    """
    network_path, options_path = _paths(Path(path))
    options = _read_options(options_path)
    state = _read_state_dict(network_path)
    cfg_fields, encoder_bn = _network_fields(options, state, options_path, network_path)
    _check_keys(state, _expected_shapes(cfg_fields, encoder_bn), network_path, options_path)
    try:
        cfg = preset("official", **cfg_fields, **_schedule_fields(options))
    except ValueError as exc:
        raise CheckpointError(
            f"{options_path}: the options describe a network AtlasNetConfig cannot hold ({exc})"
        ) from None
    model = AtlasNet(cfg)
    model.load_state_dict(_converted(state, model.state_dict(), cfg, encoder_bn))
    choice = options.get("class_choice")
    model.record = NetworkRecord(
        name=network_path.parent.name,
        checkpoint=str(network_path),
        source="official",
        categories=list(choice) if isinstance(choice, list) and choice else None,
        frame="objects",
        precision="fp32",  # the official code trains in float32
        training={"options_file": str(options_path), "options": options},
    )
    return model.to(device).eval()


def _paths(path: Path) -> tuple[Path, Path]:
    network = path / NETWORK_FILE if path.is_dir() else path
    if not network.is_file():
        where = f"{path}: no {NETWORK_FILE} in this folder" if path.is_dir() else f"{path}: no such file"
        raise CheckpointError(f"{where} (load_official reads the official trainer's {NETWORK_FILE} + {OPTIONS_FILE})")
    options = network.parent / OPTIONS_FILE
    if not options.is_file():
        raise CheckpointError(
            f"{options}: missing -- the official trainer writes {OPTIONS_FILE} beside "
            f"{network.name}, and the network's sizes are read from it"
        )
    return network, options


def _read_options(path: Path) -> dict:
    try:
        options = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: not a readable JSON file ({exc})") from None
    if not isinstance(options, dict):
        raise CheckpointError(f"{path}: expected a JSON object of the official options, got {type(options).__name__}")
    return options


def _read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    state = read_weights(path)
    if not isinstance(state, dict) or not state:
        raise CheckpointError(
            f"{path}: not a state dict (a torch.save of {type(state).__name__}; expected the "
            f"official EncoderDecoder's state_dict())"
        )
    if {"config", "model"} <= set(state):
        raise CheckpointError(
            f"{path}: an atlasnet_lib checkpoint, not an official one: read it with "
            "atlasnet_lib.checkpoints.load_checkpoint"
        )
    not_tensors = [k for k, v in state.items() if not (isinstance(k, str) and isinstance(v, torch.Tensor))]
    if not_tensors:
        raise CheckpointError(
            f"{path}: not a state dict of tensors (entries {sorted(map(str, not_tensors))[:_SHOWN]} "
            "are not tensors; an optimizer.pth?)"
        )
    if all(k.startswith("module.") for k in state):  # saved from the nn.DataParallel wrapper
        state = {k[len("module.") :]: v for k, v in state.items()}
    return state


def _option(options: dict, name: str, kind: type, path: Path, minimum: int | None = None):
    if name not in options:
        raise CheckpointError(f"{path}: option {name!r} is missing (the official trainer writes every option)")
    value = options[name]
    # Python's bool is an int, but a JSON true is not a size.
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise CheckpointError(f"{path}: option {name!r} should be {kind.__name__}, got {value!r}")
    if minimum is not None and value < minimum:
        raise CheckpointError(f"{path}: option {name!r} must be >= {minimum}, got {value!r}")
    return value


def _network_fields(options: dict, state: dict, options_path: Path, network_path: Path) -> tuple[dict, bool]:
    """The config fields of the network the options describe, and whether its PointNet has batch norms."""
    image_encoder = any(k.startswith(("encoder.layer1.", "encoder.fc.")) for k in state)
    if options.get("SVR", False) or image_encoder:
        source = options_path if options.get("SVR", False) else network_path
        raise CheckpointError(
            f"{source}: a single-view (SVR) network with the official ResNet-18 image encoder; "
            "load_official reads auto-encoders (PointNet encoder) only"
        )
    template_type = _option(options, "template_type", str, options_path)
    if template_type not in _TEMPLATES:
        raise CheckpointError(
            f"{options_path}: option 'template_type' is {template_type!r}; the official code knows {sorted(_TEMPLATES)}"
        )
    template, dim = _TEMPLATES[template_type]
    if "dim_template" in options and options["dim_template"] != dim:
        raise CheckpointError(
            f"{options_path}: option 'dim_template' is {options['dim_template']!r} but a "
            f"{template_type} template is {dim}-dimensional"
        )
    n_patches = _option(options, "nb_primitives", int, options_path, 1)
    if template == "sphere" and n_patches != 1:
        raise CheckpointError(
            f"{options_path}: option 'nb_primitives' = {n_patches} SPHERE primitives cannot be "
            "represented: a sphere template has one patch here (AtlasNetConfig.n_patches)"
        )
    latent = _option(options, "bottleneck_size", int, options_path, 1)
    hidden = _option(options, "hidden_neurons", int, options_path, 1)
    num_layers = _option(options, "num_layers", int, options_path, 0)
    n_points = _option(options, "number_points", int, options_path, 1)
    activation = _option(options, "activation", str, options_path)
    if activation not in _ACTIVATIONS:
        raise CheckpointError(
            f"{options_path}: option 'activation' = {activation!r} cannot be represented: the "
            f"decoder here has {list(_ACTIVATIONS)}"
        )
    no_batch_norm = _option(options, "remove_all_batchNorms", bool, options_path)
    # The encoder is built before Atlasnet.__init__ swaps BatchNorm1d out (module docstring): with the option set it
    # normally keeps its batch norms, but a process that had swapped it already would have built it without.
    encoder_bn = not no_batch_norm or "encoder.bn1.weight" in state
    fields = {
        "template": template,
        "n_patches": n_patches,
        "latent_dim": latent,
        "decoder_widths": (latent, hidden, *[hidden] * num_layers),
        "activation": activation,
        "batch_norm": not no_batch_norm,
        "encoder_batch_norm": encoder_bn,
        "encoder_widths": (64, 128),
        "encoder_pool_dim": 0,
        "encoder_fc_norm": "batch",
        "latent_injection": "add",
        "output_activation": "none",
        "n_points": n_points,
        "n_input_points": n_points,
    }
    return fields, encoder_bn


def _schedule_fields(options: dict) -> dict:
    """The training fields whose official meaning is exactly ours, where the options hold them well-formed."""
    ints = {"epochs": options.get("nepoch"), "batch_size": options.get("batch_size")}
    fields = {k: v for k, v in ints.items() if isinstance(v, int) and not isinstance(v, bool) and v >= 1}
    decays = [options.get(f"lr_decay_{i}") for i in (1, 2, 3)]
    if all(isinstance(d, int) and not isinstance(d, bool) for d in decays):
        fields["lr_steps"] = tuple(decays)
    flags = {
        "anisotropic_scaling": options.get("anisotropic_scaling"),
        "random_flips": options.get("data_augmentation_random_flips"),
    }
    fields.update({k: v for k, v in flags.items() if isinstance(v, bool)})
    return fields


def _layer_names(num_hidden: int) -> tuple[list[str], list[str]]:
    """Official Mapping2Dto3D convs and batch norms in order: conv1, conv2, conv_list.j ..., last_conv."""
    convs = ["conv1", "conv2", *[f"conv_list.{j}" for j in range(num_hidden)], "last_conv"]
    bns = ["bn1", "bn2", *[f"bn_list.{j}" for j in range(num_hidden)]]
    return convs, bns


def _expected_shapes(fields: dict, encoder_bn: bool) -> dict[str, tuple[int, ...]]:
    """Every key of the official EncoderDecoder's state dict and its shape (num_batches_tracked: optional, below)."""
    L, K, d = fields["latent_dim"], fields["n_patches"], 2 if fields["template"] == "square" else 3
    shapes = {}

    def bn(prefix: str, c: int) -> None:
        for name in ("weight", "bias", "running_mean", "running_var"):
            shapes[f"{prefix}.{name}"] = (c,)
        shapes[f"{prefix}.num_batches_tracked"] = ()

    for i, (c_in, c_out) in enumerate([(3, 64), (64, 128), (128, L)], start=1):
        shapes[f"encoder.conv{i}.weight"], shapes[f"encoder.conv{i}.bias"] = (c_out, c_in, 1), (c_out,)
    for i in (1, 2):
        shapes[f"encoder.lin{i}.weight"], shapes[f"encoder.lin{i}.bias"] = (L, L), (L,)
    if encoder_bn:
        for i, c in enumerate([64, 128, L, L, L], start=1):
            bn(f"encoder.bn{i}", c)
    widths = fields["decoder_widths"]
    convs, bns = _layer_names(len(widths) - 2)
    dims = (d, *widths, 3)
    for k in range(K):
        prefix = f"decoder.decoder.{k}"
        for name, c_in, c_out in zip(convs, dims[:-1], dims[1:]):
            shapes[f"{prefix}.{name}.weight"], shapes[f"{prefix}.{name}.bias"] = (c_out, c_in, 1), (c_out,)
        if fields["batch_norm"]:
            for name, c in zip(bns, widths):
                bn(f"{prefix}.{name}", c)
    return shapes


def _check_keys(state: dict, shapes: dict, network_path: Path, options_path: Path) -> None:
    # num_batches_tracked only counts (BatchNorm's momentum is set): files from PyTorch < 0.4.1 lack it.
    missing = [k for k in shapes if k not in state and not k.endswith(".num_batches_tracked")]
    unexpected = [k for k in state if k not in shapes]
    wrong = [
        f"{k} {tuple(state[k].shape)} (expected {shapes[k]})"
        for k in shapes
        if k in state and tuple(state[k].shape) != shapes[k]
    ]
    problems = [
        f"{what}: {', '.join(keys[:_SHOWN])}{f' and {len(keys) - _SHOWN} more' if len(keys) > _SHOWN else ''}"
        for what, keys in (("missing keys", missing), ("unexpected keys", unexpected), ("wrong shapes", wrong))
        if keys
    ]
    if problems:
        raise CheckpointError(
            f"{network_path}: does not match the network {options_path.name} describes -- " + "; ".join(problems)
        )
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise CheckpointError(f"{network_path}: NaN or Inf in {', '.join(bad[:_SHOWN])}")


def _converted(state: dict, target: dict, cfg, encoder_bn: bool) -> dict[str, torch.Tensor]:
    """The official tensors under this project's names and layouts, over ``target`` (the new model's state)."""
    out = dict(target)

    def put(name: str, value: torch.Tensor) -> None:
        out[name] = value.to(target[name].dtype).reshape(target[name].shape)

    def put_bn(ours: str, theirs: str) -> None:
        for name in ("weight", "bias", "running_mean", "running_var", "num_batches_tracked"):
            if f"{theirs}.{name}" in state:
                put(f"{ours}.{name}", state[f"{theirs}.{name}"])

    for i in range(3):  # kernel-1 Conv1d [out, in, 1] -> Linear [out, in]
        put(f"encoder.point_layers.{i}.weight", state[f"encoder.conv{i + 1}.weight"][:, :, 0])
        put(f"encoder.point_layers.{i}.bias", state[f"encoder.conv{i + 1}.bias"])
        if encoder_bn:
            put_bn(f"encoder.point_bns.{i}", f"encoder.bn{i + 1}")
    for i in range(2):
        put(f"encoder.fcs.{i}.weight", state[f"encoder.lin{i + 1}.weight"])
        put(f"encoder.fcs.{i}.bias", state[f"encoder.lin{i + 1}.bias"])
        if encoder_bn:
            put_bn(f"encoder.fc_bns.{i}", f"encoder.bn{i + 4}")

    patches = [f"decoder.decoder.{k}" for k in range(cfg.n_patches)]
    convs, bns = _layer_names(len(cfg.decoder_widths) - 2)
    for i, conv in enumerate(convs):  # K official [out, in, 1] -> [K, out, in]
        put(f"decoder.weights.{i}", torch.stack([state[f"{p}.{conv}.weight"][:, :, 0] for p in patches]))
        put(f"decoder.biases.{i}", torch.stack([state[f"{p}.{conv}.bias"] for p in patches]))
    if cfg.batch_norm:
        # The fused batch norm runs on a [1, K*C, B*P] view of [K, C, B*P]: patch k's channel c sits at k*C + c.
        for i, bn in enumerate(bns):
            put(f"decoder.bn_weights.{i}", torch.cat([state[f"{p}.{bn}.weight"] for p in patches]))
            put(f"decoder.bn_biases.{i}", torch.cat([state[f"{p}.{bn}.bias"] for p in patches]))
            put(f"decoder.running_mean_{i}", torch.cat([state[f"{p}.{bn}.running_mean"] for p in patches]))
            put(f"decoder.running_var_{i}", torch.cat([state[f"{p}.{bn}.running_var"] for p in patches]))
        counts = [
            state[f"{p}.{bn}.num_batches_tracked"]
            for p in patches
            for bn in bns
            if f"{p}.{bn}.num_batches_tracked" in state
        ]
        if counts:  # one counter for all patches here; the official ones all count the same steps
            put("decoder.num_batches_tracked", torch.stack(counts).max())
    return out
