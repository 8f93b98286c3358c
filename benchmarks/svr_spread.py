"""Single view's test figure over seeds: where it flattens, and why. Per-shape test Chamfer x10^3 of finished
single-view runs (the 26 CC0 test shapes, each seen through its first render, ``training.evaluate``'s protocol),
with the two cheap variance levers measured on them: averaging several image encoders into one frozen decoder
(their codes averaged, or their decoded points averaged sample by sample), and test-time augmentation (the code
averaged over the six colour permutations, or over eight draws of the training-time image augmentation). Beside
each shape's errors: its nearest training shape's Chamfer (picked with the true points), which says whether the
98 training shapes hold anything like it; and, for the shipped network, what its code is worth against retrieving
a training shape's code or the training shape whose render it codes nearest.

    python benchmarks/svr_spread.py        # the runs of RUNS (runs/<name>/checkpoint.pt) -> svr_spread.{json,png}

The runs are the recipe study's (benchmarks/recipe.py EXPERIMENTS gives each one's command; 1 thread each, ~12
CPU-minutes on the AMD host) plus the shipped ``svr_25patches``. A run that is missing is skipped and listed.
The last printed line is the JSON summary.
"""

from __future__ import annotations

import copy
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import torch

from atlasnet_lib.cli import open_dataset
from atlasnet_lib.data import ShapeNetDataset
from atlasnet_lib.data.transforms import augment_images
from atlasnet_lib.losses import chamfer_distance
from atlasnet_lib.notebook import LAPTOP_DIR, RUNS_DIR
from atlasnet_lib.training import evaluate, load_model, model_inputs, predict_points

HERE = Path(__file__).resolve().parent
# {label: checkpoint}: svr_25patches' command (16 warped + 16 mixed variants,
# 8,000 steps) over seeds, hosts and frozen decoders
RUNS = {
    "seed 0, Intel (svr_25patches)": LAPTOP_DIR / "svr_25patches.pt",
    "seed 1, Intel": RUNS_DIR / "exp_svr_mixed16_seed1/checkpoint.pt",
    "seed 2, Intel": RUNS_DIR / "exp_svr_mixed16_seed2/checkpoint.pt",
    "seed 0, AMD": RUNS_DIR / "exp_svr_mixed16_amd/checkpoint.pt",
    "seed 1, AMD": RUNS_DIR / "exp_svr_mixed16_amd_seed1/checkpoint.pt",
    "seed 2, AMD": RUNS_DIR / "exp_svr_mixed16_amd_seed2/checkpoint.pt",
    "seed 0, AMD, code noise 0.1": RUNS_DIR / "exp_svr_latnoise/checkpoint.pt",
    "seed 0, AMD, GroupNorm ResNet": RUNS_DIR / "exp_svr_gn/checkpoint.pt",
    "seed 0, AMD, noise decoder": RUNS_DIR / "exp_svr_noisedec/checkpoint.pt",
    "seed 1, AMD, noise decoder": RUNS_DIR / "exp_svr_noisedec_seed1/checkpoint.pt",
    "seed 2, AMD, noise decoder": RUNS_DIR / "exp_svr_noisedec_seed2/checkpoint.pt",
    "seed 0, AMD, layer-norm decoder": RUNS_DIR / "exp_svr_until75_decoder/checkpoint.pt",
}
# encoders trained through one decoder, averaged
ENSEMBLES = {"batch-norm decoder, seeds 0-2 on the AMD host": ["seed 0, AMD", "seed 1, AMD", "seed 2, AMD"],
             "noise decoder, seeds 0-2": ["seed 0, AMD, noise decoder", "seed 1, AMD, noise decoder",
                                          "seed 2, AMD, noise decoder"]}
HARD = 6  # the shapes with the largest mean error over the runs: how much of the mean they carry


class _Averaged(torch.nn.Module):
    """Several image encoders as one: their codes averaged."""

    def __init__(self, encoders):
        super().__init__()
        self.encoders = torch.nn.ModuleList(encoders)

    def forward(self, images):
        return torch.stack([e(images) for e in self.encoders]).mean(0)


class _TestTimeAugmented(torch.nn.Module):
    """One image encoder, its code averaged over transformed copies of the input render."""

    def __init__(self, encoder, kind: str):
        super().__init__()
        self.encoder, self.kind = encoder, kind

    def forward(self, images):
        if self.kind == "colour permutations":
            views = [images[:, list(p)] for p in itertools.permutations(range(3))]
        else:  # the training-time augmentation, 7 draws beside the render itself
            gen = torch.Generator().manual_seed(0)
            views = [images] + [augment_images(images, gen) for _ in range(7)]
        return torch.stack([self.encoder(v) for v in views]).mean(0)


def _renders(test, cfg):
    """(encoder input [1, 3, S, S], true points [1, N, 3]) of each test shape, one at a time."""
    for i in range(len(test)):
        item = test[i]
        yield model_inputs({"image": item["image"][None]}, cfg, "cpu"), item["points"][None]


def _grid(model) -> torch.Tensor:
    """The model's regular template samples [1, K, P, d], to decode codes with."""
    grid, _ = model.template_grid(model.cfg.n_points)
    return torch.as_tensor(grid, dtype=torch.float32)[None]


def _cd_x1e3(pred, points) -> float:
    return chamfer_distance(pred.reshape(1, -1, 3).float(), points).loss.item() * 1e3


@torch.no_grad()
def per_shape(model, cfg, test) -> np.ndarray:
    model.eval()
    return np.array([_cd_x1e3(predict_points(model, x, cfg, regular=True)[..., :3], points)
                     for x, points in _renders(test, cfg)])


@torch.no_grad()
def mean_of_points(models, cfg, test) -> float:
    """Chamfer x10^3 of the decoded points averaged over the encoders, template sample by template sample (one
    frozen decoder: the samples correspond)."""
    decoder_net = models[0]
    samples = _grid(decoder_net)
    return float(np.mean([_cd_x1e3(torch.stack([decoder_net.decode(m.encoder(x), samples) for m in models]).mean(0),
                                   points) for x, points in _renders(test, cfg)]))


@torch.no_grad()
def nearest_training_shape(test, train) -> np.ndarray:
    """Per test shape, Chamfer x10^3 to the closest training shape, picked with the true points: what retrieving
    the right one of the training shapes would score (the recipe study's "nearest training shape" line is its
    mean). Where it is as large as a network's error, the training set holds nothing like that shape."""
    shapes = torch.stack([train[i]["points"] for i in range(len(train))])
    return np.array([chamfer_distance(test[j]["points"][None].expand(len(train), -1, -1).contiguous(),
                                      shapes).loss.min().item() * 1e3 for j in range(len(test))])


@torch.no_grad()
def code_retrieval(model, cfg, autoencoder, test, train) -> dict:
    """Does keeping the image encoder's code near the training shapes' codes help? Per-shape Chamfer x10^3 of the
    network as it is ("plain"), of its code replaced by the nearest of the training shapes' auto-encoder codes
    ("nearest_training_code", decoded by the same frozen decoder), and of the training shape whose render the
    encoder codes nearest ("nearest_training_render", that shape's true points returned: image retrieval)."""
    model.eval()
    autoencoder.eval()
    samples = _grid(model)
    train_points = torch.stack([train[i]["points"] for i in range(len(train))])
    ae_codes = torch.cat([autoencoder.encoder(p[None]) for p in train_points])
    render_codes = torch.cat([model.encoder(model_inputs({"image": train[i]["image"][None]}, cfg, "cpu"))
                              for i in range(len(train))])
    out = {"plain": [], "nearest_training_code": [], "nearest_training_render": []}
    for x, points in _renders(test, cfg):
        z = model.encoder(x)
        out["plain"].append(_cd_x1e3(model.decode(z, samples), points))
        nearest = ((ae_codes - z) ** 2).sum(1).argmin()
        out["nearest_training_code"].append(_cd_x1e3(model.decode(ae_codes[nearest][None], samples), points))
        shown = ((render_codes - z) ** 2).sum(1).argmin()
        out["nearest_training_render"].append(_cd_x1e3(train_points[shown], points))
    return {k: np.array(v) for k, v in out.items()}


def main() -> None:
    torch.set_num_threads(1)
    present = {k: p for k, p in RUNS.items() if p.exists()}
    missing = sorted(set(RUNS) - set(present))
    if len(present) < 2:
        sys.exit(f"error: fewer than two of the runs exist (missing: {missing})")
    loaded = {k: load_model(p) for k, p in present.items()}
    cfg = next(iter(loaded.values()))[1]
    test = open_dataset("objects", "test", cfg)
    names = [r.name.split("/")[-1] for r in test.records]
    errors = {k: per_shape(m, c, test) for k, (m, c) in loaded.items()}
    for k, e in errors.items():  # the per-shape sum is training.evaluate's figure
        check = evaluate(loaded[k][0], test, loaded[k][1])["chamfer"] * 1e3
        assert abs(e.mean() - check) < 1e-3 * check, (k, e.mean(), check)
        print(f"{k:34s} test {e.mean():6.2f}  median {np.median(e):5.2f}", flush=True)
    table = np.stack(list(errors.values()))  # [runs, shapes]
    hard = np.argsort(-table.mean(0))[:HARD]
    plain_test, train = ShapeNetDataset(split="test"), ShapeNetDataset(split="train")
    assert [r.name for r in plain_test.records] == [r.name for r in test.records]
    retrieval = nearest_training_shape(plain_test, train)
    summary = {
        "runs": {k: round(float(e.mean()), 3) for k, e in errors.items()},
        "missing": missing,
        "hard_shapes": [names[i] for i in hard],
        "hard_share_of_mean": round(float(table[:, hard].sum() / table.sum()), 3),
        "mean_without_hard": {k: round(float(np.delete(e, hard).mean()), 3) for k, e in errors.items()},
        # each hard shape: the runs' mean error beside the nearest training shape's
        "hard_runs_mean_vs_nearest_training_shape": {names[i]: [round(float(table[:, i].mean()), 2),
                                                                round(float(retrieval[i]), 2)] for i in hard},
        "nearest_training_shape": {"mean": round(float(retrieval.mean()), 3),
                                   "mean_without_hard": round(float(np.delete(retrieval, hard).mean()), 3)},
        "ensembles": {}, "test_time_augmentation": {},
    }
    shipped = "seed 0, Intel (svr_25patches)"
    if shipped in loaded:
        model, c = loaded[shipped]
        autoencoder, _ = load_model(LAPTOP_DIR / "ae_25patches_bn.pt")  # the frozen decoder's auto-encoder
        probe = code_retrieval(model, c, autoencoder, test, train)
        assert abs(probe["plain"].mean() - summary["runs"][shipped]) < 1e-3 * summary["runs"][shipped]
        summary["code_retrieval"] = {"run": shipped, **{k: round(float(v.mean()), 3) for k, v in probe.items()}}
        print("code retrieval", summary["code_retrieval"], flush=True)
    for label, keys in ENSEMBLES.items():
        keys = [k for k in keys if k in present]
        if len(keys) < 2:
            continue
        models = [loaded[k][0] for k in keys]
        ens = copy.deepcopy(models[0])
        ens.encoder = _Averaged([m.encoder for m in models])
        summary["ensembles"][label] = {"members": {k: summary["runs"][k] for k in keys},
                                       "codes_averaged": round(float(per_shape(ens, cfg, test).mean()), 3),
                                       "points_averaged": round(mean_of_points(models, cfg, test), 3)}
        print(label, summary["ensembles"][label], flush=True)
    for k in list(present)[:4]:
        model, c = loaded[k]
        row = {}
        for kind in ("colour permutations", "augmentation draws"):
            tta = copy.deepcopy(model)
            tta.encoder = _TestTimeAugmented(model.encoder, kind)
            row[kind] = round(float(per_shape(tta, c, test).mean()), 3)
        summary["test_time_augmentation"][k] = {"plain": summary["runs"][k], **row}
        print(k, row, flush=True)
    plot(errors, names, hard, summary["ensembles"], HERE / "svr_spread.png", retrieval)
    (HERE / "svr_spread.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary))


def plot(errors: dict, names: list[str], hard, ensembles: dict, path: Path, retrieval=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = np.stack(list(errors.values()))
    order = np.argsort(table.mean(0))
    fig, (left, right) = plt.subplots(1, 2, figsize=(15, 6.2), gridspec_kw={"width_ratios": [1.5, 1]})
    for k, (label, e) in enumerate(errors.items()):
        left.plot(range(len(order)), e[order], ls="none", ms=4, alpha=0.75, color=f"C{k % 10}",
                  marker="osD^v<>P*Xh"[k % 11], label=label)
    if retrieval is not None:
        left.plot(range(len(order)), retrieval[order], ls="none", marker="_", ms=14, mew=2, color="k",
                  label="nearest training shape (picked with the true points)")
    left.set_xticks(range(len(order)), [names[i][:26] for i in order], rotation=75, fontsize=7)
    left.set(ylabel="test Chamfer x10^3 (one render per shape)",
             title=f"single view per test shape, {len(errors)} runs of one recipe\n"
                   f"(the {len(hard)} hardest shapes, right, carry "
                   f"{table[:, hard].sum() / table.sum():.0%} of the mean)")
    left.grid(True, alpha=0.3)
    left.legend(fontsize=7, ncol=2, loc="upper left")
    labels = list(errors) + [f"{k}: points averaged" for k in ensembles]
    means = [e.mean() for e in errors.values()] + [v["points_averaged"] for v in ensembles.values()]
    y = range(len(labels))
    right.barh(y, means, color=["C0"] * len(errors) + ["0.55"] * len(ensembles))
    for k, m in enumerate(means):
        right.text(m + 0.05, k, f"{m:.2f}", va="center", fontsize=8)
    right.set_yticks(list(y), labels, fontsize=8)
    right.axvline(8.0, color="k", ls=":", label="bar: test 8")
    right.set(xlabel="test Chamfer x10^3 (mean over the 26 shapes)",
              title="each run's figure, and encoders averaged into their one decoder (grey)")
    right.set_xlim(0, max(means) * 1.12)
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100, bbox_inches="tight")


if __name__ == "__main__":
    main()
