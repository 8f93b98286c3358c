"""Training: one readable loop for the auto-encoder, single-view and Points-baseline models.

- Adam. The run's length is ``cfg.steps`` optimiser steps (or ``cfg.epochs`` passes when ``steps`` is 0): a small
  dataset gets many passes. Learning rate per step: ``multistep`` divides it by 10 at each epoch of
  ``cfg.lr_steps`` (paper: 1e-3 for 150 epochs, steps at 120/140/145); ``cosine`` warms up linearly over
  ``cfg.warmup_steps`` and then follows a cosine down to ``lr * lr_final``.
- The precision follows the hardware (:mod:`atlasnet_lib.precision`): ``TrainOptions.precision`` when given, else
  ``$ATLASNET_PRECISION``, else ``cfg.precision`` (a resumed run: the precision its checkpoint asked for); ``"auto"``
  is bf16 autocast only where the device computes bf16 natively. Under bf16 the generated points are cast back to
  float32 first, so the Chamfer loss and its gradient are exact float32. The checkpoint records the precision asked
  for (``config["precision"]``) and the one the run used (``precision``).
- Training draws random template samples per shape; the evaluations of the history
  (:func:`atlasnet_lib.evaluation.evaluate`) use regular grids (paper 4.2: regular sampling
  "yields better performance ... All results used this regular sampling").
- Every source of randomness is re-seeded from (seed, epoch): resuming from the checkpoint of epoch e gives the
  same numbers as never stopping. A checkpoint (atomic) is written at the end of an epoch at most every
  ``checkpoint_seconds``, at every evaluation and at the end; ``resume=True`` continues from it.
- Single view (paper 4.2): the ResNet-18 encoder is trained against the auto-encoder's decoder held *frozen*: its
  parameters are left out of the optimizer and it stays in eval mode, for every learning-rate step (the official
  code rebuilds Adam at each step over all parameters and so silently un-freezes it).
- Multi-process: under ``torchrun`` the model is wrapped in DistributedDataParallel (gloo on CPU, nccl on GPU),
  each process reads its shard, rank 0 writes. Batch-norm statistics stay per process, as with the official
  DataParallel.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch.utils.data import DataLoader, DistributedSampler
from tqdm.auto import tqdm

from . import precision
from .checkpoints import CheckpointError, config_of, load_checkpoint, save_checkpoint
from .checks import InputError
from .config import AtlasNetConfig, DecoderConfig, field_names
from .data.transforms import augment_images
from .evaluation import evaluate
from .files import atomic_write
from .losses import chamfer_distance
from .models import PatchDecoder, autocast, build_encoder, build_model, predict_points, unwrap
from .record import NetworkRecord, frame_of
from .runfolder import run_folder

__all__ = ["TrainOptions", "TrainResult", "train", "plot_history", "lr_factor"]


@dataclass
class TrainResult:
    """What :func:`train` returns: the trained network, its history and where its checkpoint is.

    ``model`` is the network in eval mode (unwrapped from DistributedDataParallel); ``history`` one dict per epoch
    (the keys are listed under :func:`train`); ``checkpoint`` the ``checkpoint.pt`` path, None when the run had no
    ``out_dir``.
    """

    model: torch.nn.Module
    history: list[dict]
    checkpoint: Path | None
    precision: str = ""  # what the run trained with, as its checkpoint records it ("fp32", "bf16, then fp32", ...)


def _train_slice(batch: dict, cfg: AtlasNetConfig) -> dict:
    """The first ``train_points`` points of every item (each item's points are already a random draw)."""
    if not cfg.train_points or cfg.train_points >= batch["points"].shape[1]:
        return batch
    n = cfg.train_points
    return {k: (v[:, :n] if k in ("points", "normals") else v) for k, v in batch.items()}


def lr_factor(cfg: AtlasNetConfig, step: int, steps_per_epoch: int, total_steps: int) -> float:
    """Learning rate of optimiser step ``step`` (0-based) as a fraction of ``cfg.lr``.

    Args:
        cfg: the run's config: ``lr_schedule`` (``"multistep"`` or ``"cosine"``), ``lr_steps`` (epochs),
            ``warmup_steps`` and ``lr_final``.
        step: the optimiser step, 0-based.
        steps_per_epoch: batches per epoch, to turn ``step`` into the epoch that ``lr_steps`` counts.
        total_steps: the run's length in steps; the cosine reaches ``lr_final`` at its last step, and its warm-up is
            at most a fifth of it (a short run is not all warm-up).

    Returns:
        A float factor: ``0.1 ** k`` after the k-th epoch of ``lr_steps`` (``multistep``); a linear ramp to 1 over
        the warm-up, then a cosine from 1 down to ``lr_final`` (``cosine``).
    """
    if cfg.lr_schedule == "multistep":
        epoch = step // steps_per_epoch
        return 0.1 ** sum(epoch >= s for s in cfg.lr_steps)
    warmup = min(cfg.warmup_steps, total_steps // 5)  # a short run is not all warm-up
    if step < warmup:
        return (step + 1) / warmup
    t = (step - warmup) / max(1, total_steps - 1 - warmup)
    return cfg.lr_final + (1 - cfg.lr_final) * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))


# --- the loop ---------------------------------------------------------------------------------------------------


def _distributed() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _loader(dataset, cfg: AtlasNetConfig, epoch: int, shuffle: bool, rank: int, world: int):
    if world > 1:
        sampler = DistributedSampler(dataset, world, rank, shuffle=shuffle, seed=cfg.seed, drop_last=shuffle)
        sampler.set_epoch(epoch)
        return DataLoader(dataset, cfg.batch_size, sampler=sampler, drop_last=shuffle)
    g = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
    # drop_last at training: a last batch of one shape would break batch-norm.
    return DataLoader(
        dataset, cfg.batch_size, shuffle=shuffle, generator=g, drop_last=shuffle and len(dataset) > cfg.batch_size
    )


def _end_mixing(train_set, cfg: AtlasNetConfig, step: int, total_steps: int) -> None:
    """``mixing_until``: from the first epoch that starts at or past that fraction of the steps, the training set
    stops mixing shapes. Only ever switched off, so a dataset built without mixing is never given any."""
    if not cfg.shape_mixing or cfg.mixing_until >= 1:
        return
    if not hasattr(train_set, "set_shape_mixing"):
        raise InputError(
            f"mixing_until={cfg.mixing_until}: the training set ({type(train_set).__name__}) has no "
            "set_shape_mixing(probability) to switch its shape mixing off"
        )
    if step >= cfg.mixing_until * total_steps:
        train_set.set_shape_mixing(0.0)


def _frozen_decoder(model: torch.nn.Module) -> None:
    for p in model.decoder.parameters():
        p.requires_grad_(False)
    model.decoder.eval()


def _submodule_state(state: dict, name: str) -> dict:
    """The weights of submodule ``name`` (e.g. "decoder") from a whole model's state dict, keys without the prefix."""
    prefix = name + "."
    return {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}


def _cli_value(value) -> str:
    """A config value as ``--set`` reads it (tuples comma-separated, booleans lower case)."""
    if isinstance(value, tuple):
        return ",".join(map(str, value))
    return str(value).lower() if isinstance(value, bool) else str(value)


def _teacher_encoder(ae: dict, path, device: torch.device) -> torch.nn.Module:
    """The auto-encoder's PointNet, frozen in eval mode: the codes that ``svr_loss="latent"`` regresses."""
    ae_cfg = config_of(ae, path)
    if ae_cfg.encoder != "pointnet":
        raise CheckpointError(
            f"{path}: svr_loss='latent' needs a point-cloud auto-encoder, this one has a {ae_cfg.encoder} encoder"
        )
    teacher = build_encoder(ae_cfg)
    teacher.load_state_dict(_submodule_state(ae["model"], "encoder"))
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher.to(device).eval()


def _set_train(model: torch.nn.Module, frozen: bool) -> None:
    model.train()
    if frozen:
        model.decoder.eval()  # a frozen decoder keeps its batch-norm statistics too


@torch.no_grad()
def recalibrate_batch_norm(
    model: torch.nn.Module,
    dataset,
    cfg: AtlasNetConfig,
    batches: int,
    device: str | torch.device = "cpu",
    frozen_decoder: bool = False,
) -> int:
    """Precise batch-norm: re-estimate every trained batch-norm layer's running statistics at the current weights.

    The statistics are reset and re-estimated as plain means over ``batches`` training batches -- the inputs
    training sees (``cfg.train_points``, random template samples), under its precision. The network is left in
    eval mode.

    Args:
        model: the network, or its DistributedDataParallel wrapper.
        dataset: the training set; its batches are drawn as :func:`train` draws them (``cfg.batch_size``,
            shuffled with a seed derived from ``cfg.seed``, an incomplete last batch dropped).
        cfg: the run's config.
        batches: how many batches to average over; 0 changes nothing.
        device: where the network runs.
        frozen_decoder: the decoder is held frozen; its batch-norm layers keep their statistics.

    Returns:
        The number of batches used (0 when there is no batch-norm layer to re-estimate).

    Why: the running averages (momentum 0.1) are dominated by the last ~10 batches; at batch size 8 that is ~80
    shapes, seen at slightly older weights, and their noise makes the test error jitter from one evaluation to the
    next.
    """
    device = torch.device(device)
    net = unwrap(model)
    skip = set(net.code_reader().modules()) if frozen_decoder and net.has_surface else set()
    # nn batch-norm layers, and the decoder's own fused ones (PatchDecoder keeps its statistics as buffers)
    norms = [
        m
        for m in net.modules()
        if m not in skip
        and (isinstance(m, torch.nn.modules.batchnorm._BatchNorm) or (isinstance(m, PatchDecoder) and m.batch_norm))
    ]
    if not norms or batches <= 0:
        return 0
    saved = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the batches below
    _set_train(net, frozen_decoder)
    gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + 999_983)
    used, epoch = 0, 0
    try:
        while used < batches:
            n_before = used
            for batch in _loader(dataset, cfg, 10_000 + epoch, True, 0, 1):
                batch = _train_slice(batch, cfg)
                with autocast(net, device):
                    predict_points(
                        net, net.batch_inputs(batch, device), generator=gen, n_points=cfg.train_generated_points
                    )
                used += 1
                if used >= batches:
                    break
            if used == n_before:
                raise InputError(
                    f"recalibrate_batch_norm: no batch of {cfg.batch_size} in a dataset of {len(dataset)} items"
                )
            epoch += 1
    finally:
        for m, momentum in zip(norms, saved):
            m.momentum = momentum
        net.eval()
    return used


@dataclass(frozen=True)
class TrainOptions:
    """How a run is carried out (what is trained is the :class:`AtlasNetConfig`).

    Attributes:
        device: where the network trains.
        resume: continue from ``out_dir/checkpoint.pt`` when it exists (the config must agree with the saved one
            on every field but ``bn_recalibration`` and ``precision``).
        decoder_from: an auto-encoder checkpoint whose decoder is loaded (and, with ``freeze_decoder``, frozen) for
            single-view training.
        freeze_decoder: keep the loaded decoder frozen: out of the optimizer and in eval mode.
        init_from: a checkpoint of the same network whose weights start this run -- e.g. fine-tuning a
            frozen-decoder single-view model end to end (paper 4.2's optional second stage).
        progress: a tqdm bar per epoch (rank 0 only).
        eval_every: evaluate on the test set every this many epochs, and after the last.
        stop_after_epochs: end this call after that many epochs; the schedule still targets the whole run, and a
            later call with ``resume=True`` continues it.
        checkpoint_seconds: the least wall time between two checkpoints written at the end of an epoch; an epoch
            that evaluates, the run's last and this call's last always write one.
        eval_train_set: a dataset (e.g. the training shapes without augmentation) evaluated beside the test set,
            so the history shows the train/test gap measured the same way.
        metadata: plain values stored in every checkpoint as its ``metadata`` entry -- the CLI records the data it
            trained on there (``data_spec``, ``categories``), so ``evaluate`` and ``reconstruct`` can default to it.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"``, over ``$ATLASNET_PRECISION`` and ``cfg.precision``
            (:mod:`atlasnet_lib.precision`); None leaves the choice to those.
    """

    device: str | torch.device = "cpu"
    resume: bool = True
    decoder_from: str | os.PathLike | None = None
    freeze_decoder: bool = True
    init_from: str | os.PathLike | None = None
    progress: bool = True
    eval_every: int = 1
    stop_after_epochs: int | None = None
    checkpoint_seconds: float = 60.0
    eval_train_set: object = None
    metadata: dict | None = None
    precision: str | None = None


@dataclass
class _Run:
    """What the set-up builds and every epoch reads and advances."""

    cfg: AtlasNetConfig
    net: torch.nn.Module  # the network
    model: torch.nn.Module  # what the steps call: the network, or its DDP wrapper under torchrun
    opt: torch.optim.Optimizer
    device: torch.device
    rank: int
    world: int
    frozen: bool
    teacher: torch.nn.Module | None
    extra: dict  # stored in every checkpoint beside the weights
    ckpt_path: Path | None
    history: list[dict]
    start_epoch: int
    step: int
    saved_recalibration: int | None
    steps_per_epoch: int = 0
    total_steps: int = 0
    n_epochs: int = 0

    def state(self, epoch: int) -> dict:
        meta = self.extra.get("metadata") or {}
        record = NetworkRecord(
            data=meta.get("data_spec"),
            categories=meta.get("categories"),
            frame=frame_of(meta.get("data_spec"), self.cfg.template_mesh),
            precision=self.extra["precision"],
        )
        return {
            "model": self.net.state_dict(),
            "optimizer": self.opt.state_dict(),
            "epoch": epoch,
            "step": self.step,
            "config": self.cfg.to_dict(),
            "history": self.history,
            "torch_rng": torch.get_rng_state(),
            "record": record.to_dict(),
            **self.extra,
        }

    def save(self, epoch: int) -> None:
        save_checkpoint(self.ckpt_path, self.state(epoch))
        _write_history(self.ckpt_path.parent, self.history)


def train(
    cfg: AtlasNetConfig,
    train_set,
    test_set=None,
    out_dir: str | os.PathLike | None = None,
    options: TrainOptions | None = None,
    **fields,
) -> TrainResult:
    """Train ``cfg`` on ``train_set``, evaluating on ``test_set``; returns a :class:`TrainResult`.

    Args:
        cfg: what is trained: the network and its schedule (:class:`AtlasNetConfig`).
        train_set: a dataset of items as in ``atlasnet_lib.data``: dicts with ``"points"`` FloatTensor [N, 3] in
            the normalised frame (and ``"normals"`` [N, 3], ``"image"`` [3, S, S] in [0, 1] where the network needs
            them).
        test_set: the same kind of dataset, evaluated on the regular template grid every ``eval_every`` epochs
            and after the last (:func:`atlasnet_lib.evaluation.evaluate`); None: no evaluation.
        out_dir: the run folder. It receives ``checkpoint.pt`` (see ``checkpoint_seconds``), ``history.csv`` and
            ``history.json``; it must be new, empty or a run folder of this project, and is locked while training
            (:mod:`atlasnet_lib.runfolder`): a user's files are never written over, nor one run by two processes.
            None: nothing is written and nothing can be resumed.
        options: a :class:`TrainOptions`; ``**fields`` replace its fields, or give them all when it is None
            (``device="cuda", progress=False``).

    Returns:
        A :class:`TrainResult`. Each history row holds ``epoch`` (1-based), ``step`` (optimiser steps so far),
        ``lr``, ``train_chamfer`` (mean training loss of the epoch's batches, on random template samples) and
        ``cpu_seconds`` (CPU time of this process for the epoch); ``train_latent_mse`` for ``svr_loss="latent"``;
        after an evaluation ``test_chamfer`` and ``test_fscore``, and ``train_eval_chamfer`` when
        ``eval_train_set`` is given.
    """
    options = TrainOptions(**fields) if options is None else dataclasses.replace(options, **fields)
    if out_dir is None or _distributed()[0] != 0:  # only rank 0 writes, so only rank 0 holds the folder
        return _train(cfg, train_set, test_set, out_dir, options)
    with run_folder(out_dir):
        return _train(cfg, train_set, test_set, out_dir, options)


def _train(cfg, train_set, test_set, out_dir, options: TrainOptions) -> TrainResult:
    run = _set_up(cfg, train_set, out_dir, options)
    end_epoch = (
        run.n_epochs
        if options.stop_after_epochs is None
        else min(run.n_epochs, run.start_epoch + options.stop_after_epochs)
    )
    if run.start_epoch >= run.n_epochs and run.saved_recalibration not in (None, cfg.bn_recalibration):
        _refinish(run, train_set, test_set, options)
    last_save = time.monotonic()
    for epoch in range(run.start_epoch, end_epoch):
        started = time.process_time()
        row = _epoch(run, epoch, train_set, options.progress)
        last_epoch = epoch + 1 == run.n_epochs
        if last_epoch and cfg.bn_recalibration:
            recalibrate_batch_norm(run.model, train_set, cfg, cfg.bn_recalibration, run.device, run.frozen)
        row["cpu_seconds"] = time.process_time() - started
        evaluated = test_set is not None and ((epoch + 1) % options.eval_every == 0 or last_epoch) and run.rank == 0
        if evaluated:
            row.update(_evaluation_row(run.net, test_set, options.eval_train_set, cfg, run.device))
        run.history.append(row)
        if (
            run.rank == 0
            and run.ckpt_path is not None
            and (
                evaluated
                or last_epoch
                or epoch + 1 == end_epoch
                or time.monotonic() - last_save >= options.checkpoint_seconds
            )
        ):
            run.save(epoch)
            last_save = time.monotonic()
    return TrainResult(run.net.eval(), run.history, run.ckpt_path, run.extra["precision"])


def _set_up(cfg: AtlasNetConfig, train_set, out_dir, options: TrainOptions) -> _Run:
    """The network (its decoder or its weights from another checkpoint, as asked), the optimizer, and the state a
    resumed run continues from."""
    device = torch.device(options.device)
    rank, world = _distributed()
    torch.manual_seed(cfg.seed)
    net = build_model(cfg).to(device)
    extra = {} if options.metadata is None else {"metadata": dict(options.metadata)}
    frozen, teacher = _load_starting_weights(net, cfg, options, extra, device)
    params = [p for p in net.parameters() if p.requires_grad]
    # One optimizer for the whole run, its lr set at every step from lr_factor: the frozen decoder never enters it.
    # fused: one kernel for the whole update instead of a loop over the tensors: the same arithmetic, faster.
    opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=device.type in ("cpu", "cuda"))
    ckpt_path = Path(out_dir) / "checkpoint.pt" if out_dir is not None else None
    if ckpt_path is not None and rank == 0:
        # A run killed inside save_checkpoint leaves its temp file behind (the checkpoint itself is intact).
        for stale in ckpt_path.parent.glob(".checkpoint.pt.*.tmp"):
            stale.unlink(missing_ok=True)
    run = _Run(cfg, net, net, opt, device, rank, world, frozen, teacher, extra, ckpt_path, [], 0, 0, None)
    state = {}
    if options.resume and ckpt_path is not None and ckpt_path.exists():
        # bn_recalibration acts only after the last step, so a run may resume with another value of it; the
        # precision never blocks a resume (where a run continues may compute bf16 or not)
        state = load_checkpoint(
            ckpt_path, cfg, fields=tuple(f for f in cfg.to_dict() if f not in ("bn_recalibration", "precision"))
        )
        run.saved_recalibration = int(state["config"].get("bn_recalibration", 0))
        # a resumed run keeps the precision it asked for, unless one is forced (options or the environment)
        run.cfg = cfg.replace(precision=state["config"].get("precision", cfg.precision))
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        run.history, run.start_epoch, run.step = list(state["history"]), int(state["epoch"]) + 1, int(state["step"])
        torch.set_rng_state(state["torch_rng"])
        if frozen:
            _frozen_decoder(net)
    if world > 1:
        run.model = torch.nn.parallel.DistributedDataParallel(net, find_unused_parameters=False)
    run.steps_per_epoch = len(_loader(train_set, cfg, 0, True, rank, world))
    if run.steps_per_epoch == 0:
        raise InputError(f"train: no training batch (dataset of {len(train_set)} items, batch size {cfg.batch_size})")
    run.total_steps = cfg.steps or cfg.epochs * run.steps_per_epoch
    run.n_epochs = math.ceil(run.total_steps / run.steps_per_epoch)
    _set_precision(run, options.precision, state.get("precision"), steps_left=run.start_epoch < run.n_epochs)
    return run


def _set_precision(run: _Run, forced: str | None, before: str | None, steps_left: bool) -> None:
    """The run's precision: asked for (forced, else the environment, else its config's), resolved on its device,
    set on the network (every autocast of the run reads it) and recorded in its checkpoints: what it trained with
    (``precision``, e.g. "bf16, then fp32" for a run resumed at another precision) beside the request (its config's,
    which a later resume keeps unless another is forced). A finished run keeps its record as it is."""
    if not steps_left and before is not None:
        run.extra["precision"] = before
        return
    asked = precision.requested(forced, default=run.cfg.precision)
    used = precision.resolve(asked, run.device)
    run.cfg = run.cfg.replace(precision=asked)
    run.net.precision = used
    same = before is None or before.split(", then ")[-1] == used
    run.extra["precision"] = used if before is None else before if same else f"{before}, then {used}"


def _load_starting_weights(net, cfg: AtlasNetConfig, options: TrainOptions, extra: dict, device):
    """``decoder_from`` / ``init_from`` into ``net``; (decoder frozen, the teacher encoder of svr_loss="latent")."""
    frozen, teacher = False, None
    if options.decoder_from is not None:
        if not net.has_surface:
            raise InputError("decoder_from applies to AtlasNet models, not the Points baseline")
        ae = load_checkpoint(options.decoder_from)
        ae_cfg = config_of(ae, options.decoder_from)
        clash = {
            k: (getattr(ae_cfg, k), getattr(cfg, k))
            for k in field_names(DecoderConfig)
            if getattr(ae_cfg, k) != getattr(cfg, k)
        }
        if clash:
            listing = ", ".join(f"{k}: {a!r} there, {b!r} here" for k, (a, b) in clash.items())
            settings = " ".join(f"--set {k}={_cli_value(a)}" for k, (a, _) in clash.items())
            raise CheckpointError(
                f"{options.decoder_from}: its decoder does not fit this config ({listing}); train with the "
                f"auto-encoder's decoder settings ({settings})"
            )
        net.decoder.load_state_dict(_submodule_state(ae["model"], "decoder"))
        extra["decoder_from"] = str(options.decoder_from)
        if options.freeze_decoder:
            _frozen_decoder(net)
            frozen = True
        if cfg.svr_loss == "latent":
            teacher = _teacher_encoder(ae, options.decoder_from, device)
    if cfg.svr_loss == "latent" and teacher is None:
        raise InputError("svr_loss='latent' regresses an auto-encoder's codes: give the auto-encoder as decoder_from")
    if options.init_from is not None:
        init = load_checkpoint(options.init_from, cfg)  # must be the same network
        net.load_state_dict(init["model"])
        extra["init_from"] = str(options.init_from)
    return frozen, teacher


def _epoch(run: _Run, epoch: int, train_set, progress: bool) -> dict:
    """One pass over the training set: the history row of its steps (the mean training Chamfer, over every
    process's batches under torchrun)."""
    cfg = run.cfg
    if hasattr(train_set, "set_epoch"):
        train_set.set_epoch(epoch)
    _end_mixing(train_set, cfg, run.step, run.total_steps)
    gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + epoch * run.world + run.rank)
    _set_train(run.net, run.frozen)
    loss_sum, mse_sum, n_batches = 0.0, 0.0, 0
    loader = _loader(train_set, cfg, epoch, True, run.rank, run.world)
    bar = tqdm(loader, desc=f"epoch {epoch + 1}/{run.n_epochs}", disable=not progress or run.rank != 0, leave=False)
    for batch in bar:
        if run.step >= run.total_steps:
            break
        chamfer, mse = _step(run, batch, gen)
        loss_sum, mse_sum, n_batches = loss_sum + chamfer, mse_sum + mse, n_batches + 1
        bar.set_postfix(chamfer=f"{loss_sum / n_batches:.3e}", refresh=False)
    if run.world > 1:  # the logged training loss is the mean over every process's batches
        totals = torch.tensor([loss_sum, mse_sum, float(n_batches)], dtype=torch.float64)
        dist.all_reduce(totals)
        loss_sum, mse_sum, n_batches = totals[0].item(), totals[1].item(), int(totals[2].item())
    row = {
        "epoch": epoch + 1,
        "step": run.step,
        "lr": run.opt.param_groups[0]["lr"],
        "train_chamfer": loss_sum / max(1, n_batches),
        "cpu_seconds": 0.0,
    }  # the caller times the whole epoch
    if run.teacher is not None:
        row["train_latent_mse"] = mse_sum / max(1, n_batches)
    return row


def _step(run: _Run, batch: dict, gen: torch.Generator) -> tuple[float, float]:
    """The training step: the learning rate of this step, the batch's points (or renders) through the network, the
    Chamfer distance to its shapes -- or, for svr_loss="latent", the codes regressed onto the auto-encoder's --
    and one Adam update. Returns (Chamfer, latent MSE or 0)."""
    cfg, net = run.cfg, run.net
    for group in run.opt.param_groups:
        group["lr"] = cfg.lr * lr_factor(cfg, run.step, run.steps_per_epoch, run.total_steps)
    batch = _train_slice(batch, cfg)
    if cfg.image_augmentation:
        batch["image"] = augment_images(batch["image"], gen)
    with autocast(run.net, run.device):
        pred = predict_points(
            run.model,
            net.batch_inputs(batch, run.device),
            generator=gen,
            n_points=cfg.train_generated_points,
            with_latent=run.teacher is not None,
        )
    mse = 0.0
    if run.teacher is None:
        loss = chamfer = chamfer_distance(pred.float(), net.batch_targets(batch, run.device)).loss.mean()
    else:  # the codes are regressed; the Chamfer through the frozen decoder is only logged
        pred, latent = pred
        with torch.no_grad():
            code = run.teacher(batch["points"].to(run.device))
            chamfer = chamfer_distance(pred.float(), net.batch_targets(batch, run.device)).loss.mean()
        loss = F.mse_loss(latent.float(), code)
        mse = loss.item()
    run.opt.zero_grad(set_to_none=True)
    loss.backward()
    run.opt.step()
    run.step += 1
    return chamfer.item(), mse


def _evaluation_row(model, test_set, eval_train_set, cfg, device) -> dict:
    """The metrics a history row records at an evaluation: test Chamfer and F-score, and the training shapes'
    Chamfer measured the same way when ``eval_train_set`` is given."""
    metrics = evaluate(model, test_set, device=device)
    row = {"test_chamfer": metrics["chamfer"], "test_fscore": metrics["fscore"]}
    if eval_train_set is not None:
        row["train_eval_chamfer"] = evaluate(model, eval_train_set, device=device)["chamfer"]
    return row


def _refinish(run: _Run, train_set, test_set, options: TrainOptions) -> None:
    """A finished run asked for another ``bn_recalibration``: redo what follows its last step (the statistics'
    re-estimate, the last evaluation), as a run trained with that value from the start would have done them."""
    cfg = run.cfg
    if not cfg.bn_recalibration:
        raise CheckpointError(
            f"{run.ckpt_path}: this run finished with bn_recalibration={run.saved_recalibration}; "
            "its running averages are gone, so it cannot be made a bn_recalibration=0 run"
        )
    started = time.process_time()
    if hasattr(train_set, "set_epoch"):
        train_set.set_epoch(run.n_epochs - 1)  # the dataset as the last epoch left it
    _end_mixing(train_set, cfg, run.step, run.step)
    recalibrate_batch_norm(run.net, train_set, cfg, cfg.bn_recalibration, run.device, run.frozen)
    row = dict(run.history[-1])
    row["cpu_seconds"] += time.process_time() - started  # as a run's last epoch counts its re-estimate
    if test_set is not None and run.rank == 0:
        row.update(_evaluation_row(run.net, test_set, options.eval_train_set, cfg, run.device))
    run.history[-1] = row
    if run.rank == 0 and run.ckpt_path is not None:
        run.save(run.n_epochs - 1)


def _write_history(out: Path, history: list[dict]) -> None:
    keys = sorted({k for row in history for k in row}, key=lambda k: (k != "epoch", k))

    def write_csv(tmp):
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, keys)
            writer.writeheader()
            writer.writerows(history)

    atomic_write(out / "history.csv", write_csv)
    atomic_write(out / "history.json", lambda tmp: Path(tmp).write_text(json.dumps(history, indent=1)))


def plot_history(history: list[dict], ax=None, title: str | None = None):
    """Training loss, test (and train, when measured) Chamfer against optimiser steps, log scale; returns the Axes.

    Args:
        history: the rows of :attr:`TrainResult.history` (or ``history.json``); epochs on the x axis when a row
            has no ``step``.
        ax: the matplotlib Axes to draw into; None makes a new figure.
        title: the Axes' title, if any.

    The training loss is measured on random samples of (possibly augmented) shapes; the evaluated curves use the
    regular grid on unaugmented shapes, the way checkpoints are judged.
    """
    # imported here, not at the top: matplotlib is slow to import, and loaded when a figure is drawn
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    key = "step" if all("step" in r for r in history) else "epoch"
    ax.semilogy(
        [r[key] for r in history],
        [r["train_chamfer"] for r in history],
        alpha=0.6,
        label="training loss (random samples)",
    )
    for name, label in (("train_eval_chamfer", "train shapes (regular grid)"), ("test_chamfer", "test (regular grid)")):
        points = [(r[key], r[name]) for r in history if name in r]
        if points:
            ax.semilogy(*zip(*points), "o-", ms=3, label=label)
    ax.set_xlabel("optimiser step" if key == "step" else "epoch")
    ax.set_ylabel("Chamfer distance")
    ax.grid(True, alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    return ax
