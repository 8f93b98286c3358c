"""The training-recipe study behind the ``laptop`` preset: train and test Chamfer against CPU-minutes.

    python benchmarks/recipe.py --rows o8_square_paper,o8_square_nobn   # run some rows (1 thread each)
    python benchmarks/recipe.py --plot                                   # recipe.json + recipe.png from all rows

Every row is one call of ``atlasnet_lib.training.train`` with the ``laptop`` preset and some fields overridden,
evaluated every few epochs on its training shapes and on the test shapes with the same function the checkpoints
are judged by (``evaluate``: regular grid, 2,500 points, Chamfer x 10^3 for objects, x 10^4 for humans).

- ``o8_*`` rows are the sanity check: *over-fit 8 shapes* (the first 8 training shapes, batch 8, 1,500 steps).
  A recipe that cannot drive those 8 shapes to a small Chamfer is wrong before it is slow.
- ``full_*`` rows train on the whole training split and show the train/test gap.
- the objects panel also draws the *nearest-training-shape* baseline: each test shape's Chamfer to the closest of
  the 98 training shapes, the score of perfect memorisation.
- ``--from-runs NAME ...`` adds the histories of checkpoint runs (``runs/<name>/history.json``, trained with
  ``--eval-train``) as rows, so the shipped checkpoints sit on the same axes; ``EXPERIMENTS`` lists the commands
  of the other CLI runs added this way (single view from the auto-encoder, checkpoint-length runs).

Each row's result goes to ``benchmarks/recipe/<row>.json`` (command-free: the row's overrides are in it); the
plot step reads them all. The last printed line is a JSON summary (final train/test Chamfer and CPU-minutes per row).
What the rows showed, and why the preset and the checkpoint commands are what they are: docs/recipe.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from atlasnet_lib.checkout import RUNS_DIR

HERE = Path(__file__).resolve().parent
OUT = HERE / "recipe"

# The levers as overrides of the laptop preset. OLD: the paper's training choices (batch-norm everywhere, float32,
# multistep lr). EARLY: no batch-norm at all (bf16, cosine) -- the preset without its encoder batch-norm, which the
# full-split rows compare it with (full_square_3k_encbn).
OLD = dict(batch_norm=True, encoder_batch_norm=True, precision="fp32", lr_schedule="multistep")
EARLY = dict(encoder_batch_norm=False)
O8 = dict(batch_size=8, steps=1500)
AUG = dict(anisotropic_scaling=True, random_flips=True)


def _o8(**kw):
    return {"data": "objects", "subset": 8, **O8, **kw}


ROWS: dict[str, dict] = {
    # over-fit 8 objects, 25 patches: what each lever buys
    "o8_square_old": _o8(**OLD, lr_steps=(1125, 1375)),
    "o8_square_old_bf16": _o8(**{**OLD, "precision": "bf16"}, lr_steps=(1125, 1375)),
    "o8_square_nobn_decoder": _o8(**{**OLD, "batch_norm": False}, lr_steps=(1125, 1375)),
    "o8_square_nobn": _o8(**{**OLD, "batch_norm": False, "encoder_batch_norm": False}, lr_steps=(1125, 1375)),
    "o8_square": _o8(**EARLY),
    "o8_square_preset": _o8(),
    # the other templates
    "o8_sphere": _o8(**EARLY, template="sphere", n_patches=1),
    "o8_humans_square": {**_o8(**EARLY), "data": "humans"},
    "o8_humans_sphere": {**_o8(**EARLY, template="sphere", n_patches=1), "data": "humans"},
    "o8_humans_ref_human": {**_o8(**EARLY, template="mesh", template_mesh="human", n_patches=1), "data": "humans"},
    "o8_humans_ref_human_residual": {
        **_o8(**EARLY, template="mesh", template_mesh="human", n_patches=1, template_residual=True),
        "data": "humans",
    },
    "o8_humans_sphere_residual": {
        **_o8(**EARLY, template="sphere", n_patches=1, template_residual=True),
        "data": "humans",
    },
    "o8_sphere_preset": _o8(template="sphere", n_patches=1),
    "o8_humans_ref_human_preset": {
        **_o8(template="mesh", template_mesh="human", n_patches=1, template_residual=True),
        "data": "humans",
    },
    "o8_humans_ref_human_old": {
        **_o8(**OLD, lr_steps=(1125, 1375), template="mesh", template_mesh="human", n_patches=1),
        "data": "humans",
    },
    # the whole training split, 3,000 steps
    "full_square_3k": {"data": "objects", **EARLY, "steps": 3000},
    "full_square_3k_aniso": {"data": "objects", **EARLY, "steps": 3000, "anisotropic_scaling": True},
    "full_square_3k_flips": {"data": "objects", **EARLY, "steps": 3000, "random_flips": True},
    "full_square_3k_b16": {"data": "objects", **EARLY, "steps": 3000, "batch_size": 16},
    "full_square_3k_wd": {"data": "objects", **EARLY, "steps": 3000, "weight_decay": 1e-5},
    "full_square_3k_encbn": {"data": "objects", "steps": 3000},
    # the preset with the official augmentations, and the levers tried on top of it
    "full_square_3k_aug": {"data": "objects", "steps": 3000, **AUG},
    "full_square_3k_aug_warp05": {"data": "objects", "steps": 3000, **AUG, "random_warp": 0.05},
    # 8,000 steps: regularisers pay later than 3,000 steps show
    "full_square_8k_aug_warp05": {"data": "objects", "steps": 8000, **AUG, "random_warp": 0.05},
    "full_square_8k_aug_mix50": {"data": "objects", "steps": 8000, **AUG, "shape_mixing": 0.5},
}
NOT_CONFIG = ("data", "subset")

# Runs made with the CLI for levers that rows above cannot express (single view from an auto-encoder, checkpoint-
# length runs), added with --from-runs; their commands, so that each can be made again (1 thread each, two at a time).
_TRAIN = "python -m atlasnet_lib train --preset laptop --seed 0 --eval-train --quiet"
_SVR_INPUTS = "--data objects --eval-every 50 --set encoder=resnet18"
# through checkpoints/laptop/ae_25patches.pt as it was when the run was made: the 8,000-, 12,000- or 18,000-step
# batch-norm auto-encoder, as the comments below say (docs/recipe.md names the commit of each)
_SVR = f"{_SVR_INPUTS} --decoder-from checkpoints/laptop/ae_25patches.pt"
# the objects checkpoints' four augmentations (scripts/train_checkpoints.py AUGMENT)
_AUG = "--set anisotropic_scaling=true --set random_flips=true --set random_warp=0.05 --set shape_mixing=0.5"
# single view as svr_25patches trains it (the --seed given after _TRAIN's overrides it)
_SVR_VARIANTS = "--set image_augmentation=true --set warped_renders=16 --set mixed_renders=16"
_SVR_BN = f"{_SVR_INPUTS} --decoder-from checkpoints/laptop/ae_25patches_bn.pt"
_SVR_NOISE = f"{_SVR_INPUTS} --decoder-from runs/exp_ae25_noise10/checkpoint.pt"
# ae_25patches' layer-norm recipe after the augmentations (scripts/train_checkpoints.py ATLASNET_STEPS + _RECIPE)
_LN = "--set steps=29000 --set train_points=500 --set encoder_fc_norm=layer --set mixing_until=0.625"
_NO_CHAIR = "--categories airplane,bench,cabinet,car,display,lamp,loudspeaker,rifle,sofa,table,vessel"
EXPERIMENTS = {
    "exp_ref_human_20k": f"{_TRAIN} --data humans --out runs/exp_ref_human_20k --eval-every 4 --set steps=20000 "
    "--set template=mesh --set template_mesh=human --set n_patches=1 --set template_residual=true",
    "exp_ae25_24k": f"{_TRAIN} --data objects --out runs/exp_ae25_24k --eval-every 150 --set anisotropic_scaling=true "
    "--set random_flips=true --set steps=24000",
    "exp_svr_wd_w32": f"{_TRAIN} {_SVR} --out runs/exp_svr_wd_w32 --set weight_decay=1e-4 --set resnet_width=32",
    "exp_svr_latent": f"{_TRAIN} {_SVR} --out runs/exp_svr_latent --set svr_loss=latent",
    "exp_svr_joint": f"{_TRAIN} {_SVR} --out runs/exp_svr_joint --finetune-decoder",
    # through the decoder of the 8,000-step ae_25patches (official augmentations only), as the three above
    "exp_svr_imgaug": f"{_TRAIN} {_SVR} --out runs/exp_svr_imgaug --set image_augmentation=true",
    # through the decoder of the 12,000-step ae_25patches (all four augmentations), as the two after it
    "exp_svr_warped16": f"{_TRAIN} {_SVR} --out runs/exp_svr_warped16 --set image_augmentation=true "
    "--set warped_renders=16",
    "exp_svr_warped32_a0.05_16k": f"{_TRAIN} {_SVR} --out runs/exp_svr_warped32_a0.05_16k --eval-every 100 "
    "--set image_augmentation=true --set warped_renders=32 --set warped_amplitude=0.05 "
    "--set steps=16000",
    "exp_svr_warped32_a0.1_16k": f"{_TRAIN} {_SVR} --out runs/exp_svr_warped32_a0.1_16k --eval-every 100 "
    "--set image_augmentation=true --set warped_renders=32 --set warped_amplitude=0.1 "
    "--set steps=16000",
    # the four augmentations at 12,000 steps with a warp of twice the amplitude (random_warp=0.1)
    "exp_ae25_warp10": f"{_TRAIN} --data objects --out runs/exp_ae25_warp10 --eval-every 50 "
    "--set anisotropic_scaling=true --set random_flips=true --set random_warp=0.1 "
    "--set shape_mixing=0.5 --set steps=12000",
    # more mixing (shape_mixing=0.8), and the four augmentations at 19,000 steps: about the 30 CPU-minute budget
    "exp_ae25_mix80": f"{_TRAIN} --data objects --out runs/exp_ae25_mix80 --eval-every 50 "
    "--set anisotropic_scaling=true --set random_flips=true --set random_warp=0.05 "
    "--set shape_mixing=0.8 --set steps=12000",
    "exp_ae25_19k": f"{_TRAIN} --data objects --out runs/exp_ae25_19k --eval-every 80 {_AUG} --set steps=19000",
    # single view through the 18,000-step ae_25patches (now ae_25patches_bn) with 16 warped variants only (--out: it
    # ran as the checkpoint's run, then was renamed)
    "svr_25patches_warped_only": f"{_TRAIN} {_SVR} --out runs/svr_25patches --set image_augmentation=true "
    "--set warped_renders=16",
    # single view through the 18,000-step ae_25patches: the checkpoint's 16 warped variants plus 16 mixed ones
    "exp_svr_mixed16": f"{_TRAIN} {_SVR} --out runs/exp_svr_mixed16 --set image_augmentation=true "
    "--set warped_renders=16 --set mixed_renders=16",
    # the same with 32 mixed variants
    "exp_svr_mixed32": f"{_TRAIN} {_SVR} --out runs/exp_svr_mixed32 --set image_augmentation=true "
    "--set warped_renders=16 --set mixed_renders=32",
    # svr_25patches' command with three quarters of the items drawn from the variants instead of half
    "exp_svr_share75": f"{_TRAIN} {_SVR} --out runs/exp_svr_share75 --set image_augmentation=true "
    "--set warped_renders=16 --set mixed_renders=16 --set variant_share=0.75",
    # svr_25patches' command with seed 1 (its own variants, initialisation and batches): how far two seeds of one
    # recipe land apart on the 26 test shapes
    "exp_svr_mixed16_seed1": f"{_TRAIN} {_SVR} --out runs/exp_svr_mixed16_seed1 --seed 1 "
    "--set image_augmentation=true --set warped_renders=16 --set mixed_renders=16",
    # ae_25patches_bn's command with the encoder's two FC layers normalised per shape (LayerNorm) or not at all,
    # instead of by the statistics of the batch's 8 shapes
    "exp_ae25_fclayer": f"{_TRAIN} --data objects --out runs/exp_ae25_fclayer --eval-every 50 "
    f"{_AUG} --set steps=18000 --set encoder_fc_norm=layer",
    # (stopped at 10,800 of its 18,000 steps)
    "exp_ae25_fcnone": f"{_TRAIN} --data objects --out runs/exp_ae25_fcnone --eval-every 50 "
    f"{_AUG} --set steps=18000 --set encoder_fc_norm=none",
    # seed 2 of svr_25patches' command
    "exp_svr_mixed16_seed2": f"{_TRAIN} {_SVR} --out runs/exp_svr_mixed16_seed2 --seed 2 "
    "--set image_augmentation=true --set warped_renders=16 --set mixed_renders=16",
    # the layer norm for the Points baseline (ae_points' command; stopped at 18,000 of its 21,000 steps) and single
    # view through the layer-norm decoder (exp_ae25_fclayer's weights)
    "exp_points_fclayer": f"{_TRAIN} --data objects --out runs/exp_points_fclayer --eval-every 50 "
    f"{_AUG} --set encoder_fc_norm=layer --set model=points --set steps=21000",
    "exp_svr_fclayer_decoder": f"{_TRAIN} --data objects --eval-every 50 --set encoder=resnet18 "
    "--decoder-from runs/exp_ae25_fclayer/checkpoint.pt --out runs/exp_svr_fclayer_decoder "
    "--set image_augmentation=true --set warped_renders=16 --set mixed_renders=16",
    # seed 1 of ae_25patches_bn's and ae_points' commands: does Table 1's ordering hold across seeds?
    "exp_ae25_seed1": f"{_TRAIN} --data objects --out runs/exp_ae25_seed1 --seed 1 --eval-every 50 "
    f"{_AUG} --set steps=18000",
    "exp_points_seed1": f"{_TRAIN} --data objects --out runs/exp_points_seed1 --seed 1 --eval-every 50 "
    f"{_AUG} --set model=points --set steps=21000",
    # ae_25patches_bn's command on a longer schedule, past the 30 CPU-minute budget (stopped after 9,600 steps)
    "exp_ae25_30k": f"{_TRAIN} --data objects --out runs/exp_ae25_30k --eval-every 100 {_AUG} --set steps=30000",
    # svr_25patches' command with GroupNorm in place of the ResNet's batch-norm (resnet_norm=group: per image, no
    # batch statistics of 8 renders to mis-estimate)
    "exp_svr_gn": f"{_TRAIN} {_SVR} --out runs/exp_svr_gn --set image_augmentation=true --set warped_renders=16 "
    "--set mixed_renders=16 --set resnet_norm=group",
    # ae_25patches_bn's command with a 128-dimensional code (the decoder's first layer follows it, as the "add"
    # injection needs; the encoder still pools 256 features): does a smaller code generalise better?
    "exp_ae25_latent128": f"{_TRAIN} --data objects --out runs/exp_ae25_latent128 --eval-every 50 "
    f"{_AUG} --set steps=18000 --set latent_dim=128 "
    "--set decoder_widths=128,128,128 --set encoder_pool_dim=256",
    # ae_25patches_bn's command with Gaussian noise of std 0.1 on the code the decoder reads at training
    # (latent_noise=0.1; the codes' per-dimension spread over the training shapes is ~0.4): a decoder that draws a
    # shape from a neighbourhood of its code should forgive the encoder's errors on unseen shapes
    "exp_ae25_noise10": f"{_TRAIN} --data objects --out runs/exp_ae25_noise10 --eval-every 50 "
    f"{_AUG} --set steps=18000 --set latent_noise=0.1",
    # ae_25patches_bn's command at twice its steps: where its curve goes past the 30 CPU-minute budget
    "exp_ae25_36k": f"{_TRAIN} --data objects --out runs/exp_ae25_36k --eval-every 100 {_AUG} --set steps=36000",
    # the same 36,000 steps with 500 points a step (train_points=500: the encoder's input, the generated points and
    # the Chamfer target), a step that costs ~55 % of a 1,000-point one
    "exp_ae25_36k_p500": f"{_TRAIN} --data objects --out runs/exp_ae25_36k_p500 --eval-every 100 "
    f"{_AUG} --set steps=36000 --set train_points=500",
    # The layer norm of the PointNet's FC layers with 500 points a step, 30,000 steps (about the 30 CPU-minute
    # budget), with and without shape mixing
    "exp_ae25_fclayer_p500_30k": f"{_TRAIN} --data objects --out runs/exp_ae25_fclayer_p500_30k --eval-every 100 "
    f"{_AUG} --set train_points=500 --set encoder_fc_norm=layer --set steps=30000",
    "exp_ae25_fclayer_p500_30k_nomix": f"{_TRAIN} --data objects --out runs/exp_ae25_fclayer_p500_30k_nomix "
    "--eval-every 100 --set anisotropic_scaling=true --set random_flips=true "
    "--set random_warp=0.05 --set train_points=500 --set encoder_fc_norm=layer "
    "--set steps=30000",
    # The same at 29,000 steps (inside 30 CPU-minutes with the evaluations) with shape mixing only for the first 75 /
    # 62.5 / 50 % of the steps (mixing_until): the last steps, at a small learning rate, fit the real shapes. The
    # 62.5 % run is the shipped ae_25patches.
    "exp_ae25_fclayer_p500_29k_until75": f"{_TRAIN} --data objects --eval-every 100 {_AUG} --set train_points=500 "
    "--set encoder_fc_norm=layer --set steps=29000 --set mixing_until=0.75 "
    "--out runs/exp_ae25_fclayer_p500_29k_until75",
    "exp_ae25_fclayer_p500_29k_until62": f"{_TRAIN} --data objects --eval-every 100 {_AUG} --set train_points=500 "
    "--set encoder_fc_norm=layer --set steps=29000 --set mixing_until=0.625 "
    "--out runs/exp_ae25_fclayer_p500_29k_until62",
    "exp_ae25_fclayer_p500_29k_until50": f"{_TRAIN} --data objects --eval-every 100 {_AUG} --set train_points=500 "
    "--set encoder_fc_norm=layer --set steps=29000 --set mixing_until=0.5 "
    "--out runs/exp_ae25_fclayer_p500_29k_until50",
    # Table 1's ordering under that recipe: 5 patches (the shipped ae_5patches) ...
    "exp_ae5_fclayer_p500_29k_until62": f"{_TRAIN} --data objects --eval-every 100 {_AUG} --set train_points=500 "
    "--set encoder_fc_norm=layer --set steps=29000 --set mixing_until=0.625 "
    "--set n_patches=5 --out runs/exp_ae5_fclayer_p500_29k_until62",
    # ... and 1 patch
    "exp_ae1_fclayer_p500_29k_until62": f"{_TRAIN} --data objects --eval-every 100 {_AUG} --set train_points=500 "
    "--set encoder_fc_norm=layer --set steps=29000 --set mixing_until=0.625 "
    "--set n_patches=1 --out runs/exp_ae1_fclayer_p500_29k_until62",
    # single view, svr_25patches' command through exp_ae25_fclayer_p500_29k_until75's decoder
    "exp_svr_until75_decoder": "python -m atlasnet_lib train --preset laptop --data objects --seed 0 "
    "--out runs/exp_svr_until75_decoder --eval-every 50 --eval-train --quiet "
    "--set encoder=resnet18 --set image_augmentation=true --set warped_renders=16 "
    "--set mixed_renders=16 "
    "--decoder-from runs/exp_ae25_fclayer_p500_29k_until75/checkpoint.pt",
    # svr_25patches' command, unchanged, trained on another CPU model than the checkpoint: bf16 matmuls round
    # differently from one CPU model to another, so the two runs part from the first step (--out: it ran as the
    # checkpoint's run, then was renamed). exp_svr_until75_decoder ran on that CPU model too.
    "exp_svr_mixed16_amd": "python -m atlasnet_lib train --preset laptop --data objects --seed 0 "
    "--out runs/svr_25patches --eval-every 100 --eval-train --quiet --set encoder=resnet18 "
    "--set image_augmentation=true --set warped_renders=16 --set mixed_renders=16 "
    "--decoder-from checkpoints/laptop/ae_25patches_bn.pt",
    # Single view's spread over seeds on that CPU model, and two levers against the crumpled surfaces the frozen
    # decoder draws from an unseen shape's code (per shape: docs/svr_spread.json): svr_25patches' command with
    # seeds 1 and 2 (seed 0: exp_svr_mixed16_amd) ...
    "exp_svr_mixed16_amd_seed1": f"{_TRAIN} {_SVR_BN} --seed 1 --out runs/exp_svr_mixed16_amd_seed1 {_SVR_VARIANTS}",
    "exp_svr_mixed16_amd_seed2": f"{_TRAIN} {_SVR_BN} --seed 2 --out runs/exp_svr_mixed16_amd_seed2 {_SVR_VARIANTS}",
    # ... through a decoder trained with noise on its codes (exp_ae25_noise10's), seeds 0-2 ...
    "exp_svr_noisedec": f"{_TRAIN} {_SVR_NOISE} --out runs/exp_svr_noisedec {_SVR_VARIANTS}",
    "exp_svr_noisedec_seed1": f"{_TRAIN} {_SVR_NOISE} --seed 1 --out runs/exp_svr_noisedec_seed1 {_SVR_VARIANTS}",
    "exp_svr_noisedec_seed2": f"{_TRAIN} {_SVR_NOISE} --seed 2 --out runs/exp_svr_noisedec_seed2 {_SVR_VARIANTS}",
    # ... and noise of std 0.1 on the image encoder's code while it trains (the batch-norm decoder)
    "exp_svr_latnoise": f"{_TRAIN} {_SVR_BN} --out runs/exp_svr_latnoise {_SVR_VARIANTS} --set latent_noise=0.1",
    # seed 1 of ae_25patches' command: how far the recipe's figures move with the seed
    "exp_ae25_ln_seed1": f"{_TRAIN} --data objects --seed 1 --out runs/exp_ae25_ln_seed1 --eval-every 100 {_AUG} {_LN}",
    # Table 2's leave-one-out networks under the Table 1 AtlasNet recipe (_LN; --out: they ran as the checkpoints'
    # runs, then were renamed)
    "exp_ae25_ln_no_chair": f"{_TRAIN} --data objects --out runs/ae_25patches_no_chair --eval-every 100 {_AUG} "
    f"{_LN} {_NO_CHAIR}",
    "exp_ae1_ln_no_chair": f"{_TRAIN} --data objects --out runs/ae_1patch_no_chair --eval-every 100 {_AUG} "
    f"{_LN} --set n_patches=1 {_NO_CHAIR}",
    # Runs stopped early and kept as no row (40,000 steps, lr 2e-3, a 1,024-feature max-pool): docs/recipe.md.
}


def run_row(name: str, progress: bool) -> dict:
    import torch

    from atlasnet_lib.config import preset
    from atlasnet_lib.data import FirstItems, open_dataset
    from atlasnet_lib.training import train

    spec = ROWS[name]
    cfg = preset("laptop", **{k: v for k, v in spec.items() if k not in NOT_CONFIG})
    data = spec["data"]
    train_set = open_dataset(data, "train", cfg, augment=True)
    eval_train = open_dataset(data, "train", cfg)
    test_set = open_dataset(data, "test", cfg)
    if spec.get("subset"):
        train_set = FirstItems(train_set, spec["subset"])
    eval_train = FirstItems(eval_train, spec.get("subset") or 250)  # a cheap measure on a large split
    steps_per_epoch = max(1, len(train_set) // cfg.batch_size)
    epochs = -(-cfg.steps // steps_per_epoch)
    started = time.process_time()
    res = train(
        cfg,
        train_set,
        test_set,
        progress=progress,
        eval_every=max(1, epochs // 10),
        eval_train_set=eval_train,
        checkpoint_seconds=1e9,
    )
    record = {
        "row": name,
        "spec": {k: list(v) if isinstance(v, tuple) else v for k, v in spec.items()},
        "config": cfg.to_dict(),
        "threads": torch.get_num_threads(),
        "cpu_minutes": round((time.process_time() - started) / 60, 2),
        "history": res.history,
    }
    OUT.mkdir(exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps(record, indent=1))
    return record


def from_run(name: str) -> dict:
    """A checkpoint run's history (runs/<name>/history.json) as a study row."""
    history = json.loads((RUNS_DIR / name / "history.json").read_text())
    data = "humans" if "human" in name else "objects"  # the project's run names say which data they trained on
    spec = {"run": f"runs/{name}", "data": data, **({"command": EXPERIMENTS[name]} if name in EXPERIMENTS else {})}
    record = {
        "row": f"run_{name}",
        "spec": spec,
        "history": history,
        "cpu_minutes": round(sum(r["cpu_seconds"] for r in history) / 60, 2),
    }
    OUT.mkdir(exist_ok=True)
    (OUT / f"run_{name}.json").write_text(json.dumps(record, indent=1))
    return record


def retrieval_baseline() -> float:
    """Mean over the test shapes of the Chamfer to the *nearest training shape* (2,500 points each): what a
    network that only memorised its 98 training shapes -- and picked the right one -- would score."""
    import torch

    from atlasnet_lib.data import ShapeNetDataset
    from atlasnet_lib.losses import chamfer_distance

    train, test = ShapeNetDataset(split="train"), ShapeNetDataset(split="test")
    shapes = torch.stack([train[i]["points"] for i in range(len(train))])
    best = [
        chamfer_distance(test[j]["points"][None].expand(len(train), -1, -1).contiguous(), shapes).loss.min().item()
        for j in range(len(test))
    ]
    return sum(best) / len(best)


def _scale(record) -> tuple[float, str]:
    humans = record["spec"].get("data", "humans" if "humans" in record["row"] else "objects") == "humans"
    return (1e4, "x10^4") if humans else (1e3, "x10^3")


def summary(records: list[dict]) -> dict:
    rows = {}
    for r in records:
        evals = [h for h in r["history"] if "test_chamfer" in h]
        if not evals:
            continue
        s, unit = _scale(r)
        last = evals[-1]
        rows[r["row"]] = {
            "cpu_minutes": r["cpu_minutes"],
            "steps": last.get("step"),
            "unit": unit,
            "train": round(last.get("train_eval_chamfer", float("nan")) * s, 3),
            "test": round(last["test_chamfer"] * s, 3),
        }
    return rows


def plot(records: list[dict], path: Path, retrieval: float | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def objects(r):  # (the leave-one-out rows are measured on another test split: in the JSON, not drawn)
        return r["row"].startswith(("full_", "run_")) and _scale(r)[1] == "x10^3" and "no_chair" not in r["row"]

    def levers(r):  # the 25-patch auto-encoder's levers, and the checkpoints they led to
        return objects(r) and r["row"].startswith(("full_", "run_exp_ae25", "run_ae_25patches"))

    groups = [
        ("over-fit 8 objects", lambda r: r["row"].startswith("o8_") and "humans" not in r["row"]),
        ("over-fit 8 anny bodies", lambda r: r["row"].startswith("o8_humans")),
        ("objects, 25 patches: the levers", levers),
        ("objects, the other Table 1 networks", lambda r: objects(r) and "svr" not in r["row"] and not levers(r)),
        ("objects, single view", lambda r: objects(r) and "svr" in r["row"]),
        ("humans, whole training split", lambda r: r["row"].startswith("run_") and _scale(r)[1] == "x10^4"),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(19, 11))
    for ax, (title, keep) in zip(axes.flat, groups):
        for r in filter(keep, records):
            s, unit = _scale(r)
            cpu, rows = 0.0, []
            for h in r["history"]:
                cpu += h["cpu_seconds"] / 60
                if "test_chamfer" in h:
                    rows.append((cpu, h.get("train_eval_chamfer", float("nan")) * s, h["test_chamfer"] * s))
            if not rows:
                continue
            x, tr, te = zip(*rows)
            (line,) = ax.semilogy(x, tr, "-", label=f"{r['row']} (train)")
            if not r["row"].startswith("o8_"):
                ax.semilogy(x, te, "--", color=line.get_color(), label=f"{r['row']} (test)")
            ax.set_ylabel(f"Chamfer {unit}")
        if retrieval is not None and title.startswith("objects"):  # the same test split for all three
            ax.axhline(retrieval * 1e3, color="0.4", ls=":", label="nearest training shape (test)")
        ax.set_title(title)
        ax.set_xlabel("CPU-minutes")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, ncol=2 if len(ax.lines) > 16 else 1)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


# The budget figure: the 25-patch auto-encoder's checkpoint command (all four augmentations) at several step
# budgets, and the single-view recipes through the 18,000-step decoder -- against the study's bars (BARS).
BUDGET_AE = {
    "FC batch-norm": ["run_ae_25patches_s19", "run_ae_25patches_bn", "run_exp_ae25_19k", "run_exp_ae25_36k"],
    "FC layer norm": ["run_exp_ae25_fclayer"],
    "code of 128": ["run_exp_ae25_latent128"],
    "code noise 0.1": ["run_exp_ae25_noise10"],
    "500 points a step": ["run_exp_ae25_36k_p500"],
    "layer norm + 500 points (machine B)": ["run_exp_ae25_fclayer_p500_30k"],
    "the same, no mixing": ["run_exp_ae25_fclayer_p500_30k_nomix"],
    "the same, mixing for the first 75 % of the steps": ["run_exp_ae25_fclayer_p500_29k_until75"],
    "... for 62.5 % (ae_25patches)": ["run_exp_ae25_fclayer_p500_29k_until62"],
    "... for 50 %": ["run_exp_ae25_fclayer_p500_29k_until50"],
}
BUDGET_SVR = {
    "run_svr_25patches_warped_only": "16 warped variants",
    "run_svr_25patches": "16 warped + 16 mixed (svr_25patches)",
    "run_exp_svr_mixed16_seed1": "the same, seed 1",
    "run_exp_svr_mixed16_seed2": "the same, seed 2",
    "run_exp_svr_mixed32": "16 warped + 32 mixed",
    "run_exp_svr_share75": "16 + 16, 3/4 of the items variants",
    "run_exp_svr_gn": "16 + 16, GroupNorm in the ResNet",
    "run_exp_svr_fclayer_decoder": "16 + 16, through the 18,000-step layer-norm decoder",
    "run_exp_svr_until75_decoder": "16 + 16, through the 29,000-step layer-norm decoder (machine B)",
    "run_exp_svr_mixed16_amd": "16 + 16 (svr_25patches' command), machine B",
    "run_exp_svr_mixed16_amd_seed1": "the same, machine B, seed 1",
    "run_exp_svr_mixed16_amd_seed2": "the same, machine B, seed 2",
    "run_exp_svr_latnoise": "the same, machine B, noise 0.1 on the code",
    "run_exp_svr_noisedec": "the same, machine B, noise-trained decoder",
    "run_exp_svr_noisedec_seed1": "the same, noise-trained decoder, seed 1",
    "run_exp_svr_noisedec_seed2": "the same, noise-trained decoder, seed 2",
}
BARS = {"ae_test": 3.5, "ae_train": 2.0, "svr_test": 8.0, "cpu_minutes": 30}


def plot_budget(records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary(records)
    fig, (left, right) = plt.subplots(1, 2, figsize=(15, 5.2), gridspec_kw={"width_ratios": [1, 1.1]})
    for k, (variant, names) in enumerate(BUDGET_AE.items()):
        ae = sorted((rows[n]["steps"], rows[n]) for n in names if n in rows)
        if not ae:
            continue
        steps = [a for a, _ in ae]
        marker = "osD^v<>P*Xh"[k % 11]
        for key, color, ls in (("test", "C0", "--"), ("train", "C1", "-")):
            left.plot(steps, [r[key] for _, r in ae], marker=marker, ls=ls, color=color)
        left.plot([], [], marker=marker, ls="none", color="0.4", label=variant)  # one legend entry per variant
        # the single-point variants sit near 18,000 or 29,000 steps: labels would overlap
        for x, r in ae if k == 0 else ():
            left.annotate(
                f"{r['cpu_minutes']:.0f} CPU-min",
                (x, r["test"]),
                textcoords="offset points",
                xytext=(0, 7),
                ha="center",
                fontsize=7,
            )
    left.plot([], [], color="C0", ls="--", label="test (blue, dashed)")
    left.plot([], [], color="C1", ls="-", label="train (orange, solid)")
    left.axhline(BARS["ae_test"], color="C0", ls=":", label="bar: test 3.5")
    left.axhline(BARS["ae_train"], color="C1", ls=":", label="bar: train 2.0")
    left.set(
        title="auto-encoder, 25 patches, the checkpoints' augmentations",
        xlabel="optimiser steps",
        ylabel="Chamfer x10^3 at the end of the run",
    )
    left.grid(True, alpha=0.3)
    left.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)  # below: many variants
    svr = [(label, rows[n]) for n, label in BUDGET_SVR.items() if n in rows]
    if svr:
        y = range(len(svr))
        right.barh(y, [r["test"] for _, r in svr], color="C0", label="test")
        right.barh(y, [r["train"] for _, r in svr], color="C1", height=0.4, label="train")
        right.set_yticks(list(y), [n for n, _ in svr], fontsize=8)
        for k, (_, r) in enumerate(svr):
            right.text(r["test"] + 0.05, k, f"{r['test']:.2f}", va="center", fontsize=8)
        right.axvline(BARS["svr_test"], color="k", ls=":", label="bar: test 8")
        right.set_xlim(0, max(r["test"] for _, r in svr) * 1.12)
    right.set(
        title="single view, 8,000 steps, frozen decoder\n(the 18,000-step batch-norm one unless named)",
        xlabel="Chamfer x10^3",
    )
    right.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", default="", help=f"comma-separated rows: {', '.join(ROWS)}")
    parser.add_argument("--from-runs", nargs="*", default=[], help="checkpoint runs to add as rows")
    parser.add_argument("--plot", action="store_true", help="write recipe.json and recipe.png from every row")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    for name in filter(None, args.rows.split(",")):
        if name not in ROWS:
            sys.exit(f"error: unknown row {name!r}; known: {', '.join(ROWS)}")
        rec = run_row(name, args.progress)
        print(json.dumps({name: summary([rec]).get(name)}), flush=True)
    for name in args.from_runs:
        from_run(name)
    records = [json.loads(p.read_text()) for p in sorted(OUT.glob("*.json"))]
    result = summary(records)
    if args.plot:
        retrieval = retrieval_baseline()
        plot(records, HERE / "recipe.png", retrieval)
        plot_budget(records, HERE / "recipe_budget.png")
        result = {"rows": result, "objects_nearest_training_shape_test_x1e3": round(retrieval * 1e3, 3)}
        (HERE / "recipe.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
