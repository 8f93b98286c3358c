"""Trainer: learning, exact resume, determinism, frozen decoder across lr steps, safe checkpoints."""

import os
import pickle
from pathlib import Path

import pytest
import torch
from helpers import Blobs, tiny

from atlasnet_lib.api import load
from atlasnet_lib.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from atlasnet_lib.evaluation import evaluate
from atlasnet_lib.training import train

REPO = Path(__file__).resolve().parents[1]


def test_training_reduces_chamfer_and_writes_history_and_checkpoint(tmp_path):
    cfg = tiny(epochs=6, lr=3e-3, lr_steps=(5,), encoder_batch_norm=False)  # batch-norm of 4 shapes slows a 24-step fit
    res = train(cfg, Blobs(16, 0), Blobs(4, 1), tmp_path, progress=False)
    h = res.history
    assert len(h) == 6 and h[-1]["train_chamfer"] < 0.6 * h[0]["train_chamfer"]
    assert h[-1]["lr"] == pytest.approx(3e-4)
    assert (tmp_path / "history.csv").read_text().splitlines()[0].startswith("epoch,")
    assert {"test_chamfer", "test_fscore"} <= set(h[-1])
    model = load(tmp_path / "checkpoint.pt")
    cfg2 = model.cfg
    assert cfg2 == cfg
    again = evaluate(model, Blobs(4, 1))
    assert again["chamfer"] == pytest.approx(h[-1]["test_chamfer"], rel=1e-6)


def test_resumed_training_equals_uninterrupted_training(tmp_path):
    cfg = tiny()
    full = train(cfg, Blobs(12, 0), None, tmp_path / "full", progress=False)
    part = train(cfg, Blobs(12, 0), None, tmp_path / "part", progress=False, stop_after_epochs=2)
    assert len(part.history) == 2
    resumed = train(cfg, Blobs(12, 0), None, tmp_path / "part", progress=False)
    assert [r["train_chamfer"] for r in resumed.history] == [r["train_chamfer"] for r in full.history]
    for a, b in zip(full.model.state_dict().values(), resumed.model.state_dict().values()):
        assert torch.equal(a, b)


def test_same_seed_gives_identical_curves_for_points_baseline_with_normals(tmp_path):
    cfg = tiny(model="points", predict_normals=True)
    a = train(cfg, Blobs(8, 0), Blobs(4, 1), progress=False)
    b = train(cfg, Blobs(8, 0), Blobs(4, 1), progress=False)
    assert [r["train_chamfer"] for r in a.history] == [r["train_chamfer"] for r in b.history]
    assert a.history[-1]["test_chamfer"] == b.history[-1]["test_chamfer"]
    c = train(cfg.replace(seed=1), Blobs(8, 0), None, progress=False)
    assert c.history[0]["train_chamfer"] != a.history[0]["train_chamfer"]


def test_single_view_decoder_stays_frozen_across_learning_rate_steps(tmp_path):
    ae = train(tiny(epochs=2), Blobs(8, 0), None, tmp_path / "ae", progress=False)
    svr_cfg = tiny(encoder="resnet18", image_size=32, epochs=4, lr_steps=(1, 2, 3))
    before = {k: v.clone() for k, v in ae.model.decoder.state_dict().items()}
    svr = train(
        svr_cfg, Blobs(8, 0), None, tmp_path / "svr", decoder_from=tmp_path / "ae" / "checkpoint.pt", progress=False
    )
    assert [r["lr"] for r in svr.history] == pytest.approx([1e-3, 1e-4, 1e-5, 1e-6])  # the lr each epoch used
    for k, v in svr.model.decoder.state_dict().items():
        assert torch.equal(v, before[k]), f"decoder tensor {k} changed"  # weights and BN statistics
    one_epoch = train(
        svr_cfg.replace(epochs=1), Blobs(8, 0), None, progress=False, decoder_from=tmp_path / "ae" / "checkpoint.pt"
    ).model
    enc_changed = any(
        not torch.equal(p, q) for p, q in zip(svr.model.encoder.parameters(), one_epoch.encoder.parameters())
    )
    assert enc_changed


def test_decoder_from_a_mismatched_autoencoder_is_refused(tmp_path):
    train(tiny(epochs=1), Blobs(8, 0), None, tmp_path / "ae", progress=False)
    with pytest.raises(CheckpointError, match="n_patches"):
        train(
            tiny(encoder="resnet18", image_size=32, n_patches=4),
            Blobs(8, 0),
            None,
            decoder_from=tmp_path / "ae" / "checkpoint.pt",
            progress=False,
        )


def test_single_view_latent_regression_fits_the_autoencoder_codes_and_keeps_the_decoder(tmp_path):
    from atlasnet_lib.checkpoints import load_checkpoint
    from atlasnet_lib.training import _teacher_encoder

    train(tiny(epochs=3), Blobs(8, 0), None, tmp_path / "ae", progress=False)
    ae_path = tmp_path / "ae" / "checkpoint.pt"
    cfg = tiny(encoder="resnet18", image_size=32, epochs=12, lr=3e-3, lr_steps=(), svr_loss="latent")
    svr = train(cfg, Blobs(8, 0), Blobs(4, 1), tmp_path / "svr", decoder_from=ae_path, progress=False)
    mse = [r["train_latent_mse"] for r in svr.history]
    assert mse[-1] < 0.5 * mse[0]
    assert {"train_chamfer", "test_chamfer"} <= set(svr.history[-1])  # Chamfer through the frozen decoder, logged
    ae = load_checkpoint(ae_path)
    for k, v in svr.model.decoder.state_dict().items():
        assert torch.equal(v, ae["model"]["decoder." + k])
    # the regressed targets are the auto-encoder's codes of the training shapes
    teacher = _teacher_encoder(ae, ae_path, torch.device("cpu"))
    batch = torch.utils.data.default_collate([Blobs(8, 0)[i] for i in range(8)])
    with torch.no_grad():
        err = torch.nn.functional.mse_loss(svr.model.eval().encoder(batch["image"]), teacher(batch["points"]))
    assert err.item() < mse[0]


def test_latent_regression_without_an_autoencoder_is_refused():
    with pytest.raises(ValueError, match="resnet18"):
        tiny(svr_loss="latent")
    from atlasnet_lib.checks import InputError

    with pytest.raises(InputError, match="decoder_from"):
        train(tiny(encoder="resnet18", image_size=32, epochs=1, svr_loss="latent"), Blobs(8, 0), None, progress=False)


def test_checkpoint_from_another_config_names_the_differing_fields(tmp_path):
    train(tiny(epochs=1), Blobs(8, 0), None, tmp_path, progress=False)
    other = tiny(n_patches=5, latent_dim=64, decoder_widths=(64, 16))
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(tmp_path / "checkpoint.pt", other)
    message = str(err.value)
    assert "n_patches: checkpoint 2 vs expected 5" in message and "latent_dim" in message
    assert "decoder_widths" in message and "epochs" not in message  # only the fields that define the network


def test_checkpoint_older_than_a_config_field_reads_it_as_the_default(tmp_path):
    cfg = tiny(epochs=1)
    train(cfg, Blobs(8, 0), None, tmp_path, progress=False)
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    del state["config"]["encoder_pool_dim"]  # as written before the field existed
    torch.save(state, tmp_path / "old.pt")
    assert load_checkpoint(tmp_path / "old.pt", cfg)["config"] == state["config"]
    with pytest.raises(CheckpointError, match="encoder_pool_dim: checkpoint 0 vs expected 64"):
        load_checkpoint(tmp_path / "old.pt", cfg.replace(encoder_pool_dim=64))


def test_truncated_and_empty_checkpoints_give_one_clear_error(tmp_path):
    train(tiny(epochs=1), Blobs(8, 0), None, tmp_path, progress=False)
    data = (tmp_path / "checkpoint.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupted"):
        load_checkpoint(tmp_path / "cut.pt")
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        load_checkpoint(tmp_path / "empty.pt")
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {_Payload.marker}",))


def test_malicious_pickle_checkpoint_is_refused_and_does_not_run(tmp_path):
    marker = tmp_path / "pwned"
    _Payload.marker = marker
    evil = tmp_path / "evil.pt"
    torch.save({"config": {}, "model": _Payload()}, evil)
    with pytest.raises(CheckpointError, match="refused to load"):
        load_checkpoint(evil)
    assert not marker.exists()
    # A raw pickle (not a torch zip) is refused too.
    (tmp_path / "raw.pt").write_bytes(pickle.dumps(_Payload()))
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "raw.pt")
    assert not marker.exists()


def test_save_checkpoint_is_atomic_when_writing_fails(tmp_path):
    path = save_checkpoint(tmp_path / "c.pt", {"config": {}, "model": {"w": torch.ones(2)}})
    with pytest.raises((pickle.PicklingError, AttributeError)):  # a local lambda cannot be pickled: fails half-way
        save_checkpoint(path, {"config": {}, "model": {"w": torch.ones(2)}, "bad": lambda: 0})
    assert torch.equal(load_checkpoint(path)["model"]["w"], torch.ones(2))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pt"]


def test_single_view_fine_tuning_starts_from_the_frozen_stage_and_trains_the_decoder(tmp_path):
    ae = train(tiny(epochs=1), Blobs(8, 0), None, tmp_path / "ae", progress=False)
    svr_cfg = tiny(encoder="resnet18", image_size=32, epochs=1)
    frozen = train(
        svr_cfg, Blobs(8, 0), None, tmp_path / "svr", decoder_from=tmp_path / "ae" / "checkpoint.pt", progress=False
    )
    tuned = train(
        svr_cfg, Blobs(8, 0), None, tmp_path / "tuned", init_from=tmp_path / "svr" / "checkpoint.pt", progress=False
    )
    w_ae = ae.model.decoder.weights[1]
    assert torch.equal(frozen.model.decoder.weights[1], w_ae)
    assert not torch.equal(tuned.model.decoder.weights[1], w_ae)
    with pytest.raises(CheckpointError, match="n_patches"):
        train(
            tiny(encoder="resnet18", image_size=32, n_patches=3),
            Blobs(8, 0),
            None,
            init_from=tmp_path / "svr" / "checkpoint.pt",
            progress=False,
        )


def test_batch_norm_recalibration_sets_statistics_to_the_mean_over_training_batches():
    from atlasnet_lib.models import build_model
    from atlasnet_lib.training import _loader, _train_slice, recalibrate_batch_norm

    cfg = tiny(precision="fp32")
    torch.manual_seed(0)
    model = build_model(cfg)
    model.precision = "fp32"  # the expected means below are computed in float32
    data = Blobs(12, 0)
    bn = model.encoder.point_bns[0]
    bn.running_mean.fill_(5.0)  # stale statistics that the recalibration must replace, not blend in
    used = recalibrate_batch_norm(model, data, cfg, batches=5)
    assert used == 5 and not model.training and bn.momentum == 0.1
    # the same 5 batches (3 per pass over 12 shapes): the first layer's input mean, averaged over batches
    means = []
    for epoch in (10_000, 10_001):
        for batch in _loader(data, cfg, epoch, True, 0, 1):
            x = model.batch_inputs(_train_slice(batch, cfg)).reshape(-1, 3)
            means.append(model.encoder.point_layers[0](x).mean(0))
    expected = torch.stack(means[:5]).mean(0)
    torch.testing.assert_close(bn.running_mean, expected.detach(), rtol=1e-4, atol=1e-5)


def test_training_with_bn_recalibration_is_deterministic_and_changes_only_the_statistics(tmp_path):
    cfg = tiny(epochs=2, bn_recalibration=4)
    a = train(cfg, Blobs(12, 0), Blobs(4, 1), tmp_path / "a", progress=False)
    b = train(cfg, Blobs(12, 0), Blobs(4, 1), tmp_path / "b", progress=False)
    plain = train(cfg.replace(bn_recalibration=0), Blobs(12, 0), Blobs(4, 1), tmp_path / "c", progress=False)
    assert a.history[-1]["test_chamfer"] == b.history[-1]["test_chamfer"]
    sa, sp = a.model.state_dict(), plain.model.state_dict()
    stats = {k for k in sa if k.endswith(("running_mean", "running_var"))}
    assert stats and all(
        torch.equal(sa[k], sp[k]) for k in sa if k not in stats and not k.endswith("num_batches_tracked")
    )
    assert any(not torch.equal(sa[k], sp[k]) for k in stats)


def test_a_finished_run_resumed_with_bn_recalibration_equals_a_run_trained_with_it(tmp_path):
    cfg = tiny(epochs=3, bn_recalibration=5)
    fresh = train(cfg, Blobs(12, 0), Blobs(4, 1), tmp_path / "fresh", progress=False, eval_train_set=Blobs(4, 2))
    train(
        cfg.replace(bn_recalibration=0),
        Blobs(12, 0),
        Blobs(4, 1),
        tmp_path / "late",
        progress=False,
        eval_train_set=Blobs(4, 2),
    )
    late = train(cfg, Blobs(12, 0), Blobs(4, 1), tmp_path / "late", progress=False, eval_train_set=Blobs(4, 2))
    for (k, a), b in zip(fresh.model.state_dict().items(), late.model.state_dict().values()):
        assert torch.equal(a, b), k
    keys = ("step", "train_chamfer", "test_chamfer", "test_fscore", "train_eval_chamfer")
    assert [[r.get(k) for k in keys] for r in late.history] == [[r.get(k) for k in keys] for r in fresh.history]
    saved = load_checkpoint(tmp_path / "late" / "checkpoint.pt")
    assert saved["config"]["bn_recalibration"] == 5 and saved["history"][-1] == late.history[-1]
    # the other way cannot be done: the running averages were replaced
    with pytest.raises(CheckpointError, match="bn_recalibration=5"):
        train(cfg.replace(bn_recalibration=0), Blobs(12, 0), Blobs(4, 1), tmp_path / "late", progress=False)


def test_image_augmentation_changes_single_view_training_and_stays_deterministic():
    cfg = tiny(encoder="resnet18", image_size=32, epochs=2)
    plain = train(cfg, Blobs(8, 0), None, progress=False)
    aug = [train(cfg.replace(image_augmentation=True), Blobs(8, 0), None, progress=False) for _ in range(2)]
    assert [r["train_chamfer"] for r in aug[0].history] == [r["train_chamfer"] for r in aug[1].history]
    assert aug[0].history[-1]["train_chamfer"] != plain.history[-1]["train_chamfer"]


class MixingBlobs(Blobs):
    """Blobs that record, per epoch, the shape-mixing probability their items were drawn with."""

    def __init__(self, n, seed, shape_mixing):
        super().__init__(n, seed)
        self.shape_mixing, self.drawn = shape_mixing, {}

    def set_shape_mixing(self, probability):
        self.shape_mixing = probability

    def __getitem__(self, i):
        self.drawn[self.epoch] = self.shape_mixing
        return super().__getitem__(i)


def test_mixing_until_switches_shape_mixing_off_for_the_last_epochs_and_resumes_so(tmp_path):
    cfg = tiny(epochs=4, shape_mixing=0.5, mixing_until=0.5)  # 12 shapes, batch 4: 3 steps an epoch, 12 in all
    data = MixingBlobs(12, 0, 0.5)
    train(cfg, data, None, tmp_path / "full", progress=False)
    assert data.drawn == {0: 0.5, 1: 0.5, 2: 0.0, 3: 0.0}  # epochs 2 and 3 start at steps 6 and 9 of 12
    part = MixingBlobs(12, 0, 0.5)
    train(cfg, part, None, tmp_path / "part", progress=False, stop_after_epochs=3)
    resumed = MixingBlobs(12, 0, 0.5)  # a fresh process: its dataset mixes again until told otherwise
    train(cfg, resumed, None, tmp_path / "part", progress=False)
    assert resumed.drawn == {3: 0.0}
    kept = MixingBlobs(12, 0, 0.5)
    train(tiny(epochs=4, shape_mixing=0.5), kept, None, None, progress=False)
    assert set(kept.drawn.values()) == {0.5}  # the default, mixing_until=1: mixing throughout


def test_mixing_until_needs_a_training_set_that_can_stop_mixing():
    with pytest.raises(ValueError, match="mixing_until"):
        tiny(mixing_until=0.0)
    with pytest.raises(ValueError, match="set_shape_mixing"):
        train(tiny(epochs=2, shape_mixing=0.5, mixing_until=0.5), Blobs(8, 0), None, None, progress=False)
    train(tiny(epochs=2, mixing_until=0.5), Blobs(8, 0), None, None, progress=False)  # no mixing: nothing to stop


def test_batch_norm_recalibration_also_re_estimates_the_decoders_own_statistics():
    from atlasnet_lib.models import build_model
    from atlasnet_lib.training import recalibrate_batch_norm

    cfg = tiny(precision="fp32", batch_norm=True)
    torch.manual_seed(0)
    model = build_model(cfg)
    decoder = model.decoder
    decoder.running_mean_0.fill_(5.0)  # stale: a cumulative mean over fresh batches cannot keep it
    decoder.running_var_0.fill_(7.0)
    recalibrate_batch_norm(model, Blobs(12, 0), cfg, batches=3)
    assert int(decoder.num_batches_tracked) == 3 and decoder.momentum == 0.1
    assert decoder.running_mean_0.abs().max() < 5.0 and not torch.allclose(
        decoder.running_var_0, torch.full_like(decoder.running_var_0, 7.0)
    )
    frozen = build_model(cfg)
    frozen.decoder.running_mean_0.fill_(5.0)
    recalibrate_batch_norm(frozen, Blobs(12, 0), cfg, batches=3, frozen_decoder=True)
    assert torch.all(frozen.decoder.running_mean_0 == 5.0)  # a frozen decoder keeps its statistics
