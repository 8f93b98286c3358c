"""The config in the parts the code uses: the network's fields (what a checkpoint rebuilds), the decoder's (what a
single-view network takes over), the training's; set flat, checked per part; a file from a newer version is one line."""

import dataclasses

import pytest
import torch
import trimesh
from helpers import tiny

import atlasnet_lib as an
from atlasnet_lib.checkpoints import MODEL_FIELDS, CheckpointError, save_checkpoint
from atlasnet_lib.cli import main, parse_overrides
from atlasnet_lib.config import (
    AtlasNetConfig,
    DecoderConfig,
    EncoderConfig,
    NetworkConfig,
    TrainingConfig,
    UnknownFields,
    field_names,
    preset,
)
from atlasnet_lib.models import build_model


def test_every_field_belongs_to_the_network_or_the_training_and_to_one_part_only():
    network, training = set(field_names(NetworkConfig)), set(field_names(TrainingConfig))
    assert network | training == set(field_names(AtlasNetConfig)) and not network & training
    assert set(field_names(EncoderConfig)) | set(field_names(DecoderConfig)) | {"n_points"} == network
    assert "precision" in training  # precision goes with the run, not with the weights


def test_the_fields_a_checkpoint_must_agree_on_are_the_networks():
    assert MODEL_FIELDS == field_names(NetworkConfig)


def test_the_parts_read_back_the_flat_fields():
    cfg = preset("laptop", n_patches=5, lr=3e-4)
    assert cfg.network.n_patches == 5 and cfg.decoder.latent_dim == 256 and cfg.training.lr == 3e-4
    assert AtlasNetConfig(**dataclasses.asdict(cfg.network), **dataclasses.asdict(cfg.training)) == cfg


def test_set_reaches_fields_of_both_parts():
    overrides = parse_overrides(["n_patches=5", "lr=0.0003", "decoder_widths=256,32"])
    cfg = preset("laptop", **overrides)
    assert (cfg.n_patches, cfg.lr, cfg.decoder_widths) == (5, 3e-4, (256, 32))


def test_each_part_checks_its_own_fields():
    with pytest.raises(ValueError, match="DecoderConfig: the sphere template has one patch"):
        DecoderConfig(template="sphere", n_patches=4)
    with pytest.raises(ValueError, match=r"TrainingConfig.lr must be positive"):
        TrainingConfig(lr=0)
    with pytest.raises(ValueError, match=r"EncoderConfig.encoder_fc_norm='group'"):
        EncoderConfig(encoder_fc_norm="group")
    with pytest.raises(ValueError, match="AtlasNetConfig: train_points=3 is fewer than n_patches=25"):
        AtlasNetConfig(train_points=3)  # a check across the two parts


def test_an_unknown_field_is_named():
    with pytest.raises(UnknownFields, match=r"\['future_field'\]"):
        AtlasNetConfig.from_dict({**AtlasNetConfig().to_dict(), "future_field": 1})


@pytest.fixture(scope="module")
def newer_checkpoint(tmp_path_factory):
    """A checkpoint whose config has a field this version does not know, as a newer version would write."""
    cfg = tiny()
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("newer") / "newer.pt"
    state = {"config": {**cfg.to_dict(), "future_field": 3}, "model": build_model(cfg).state_dict()}
    save_checkpoint(path, state)
    return path


def test_a_checkpoint_from_a_newer_version_is_one_error_naming_the_file_and_the_field(newer_checkpoint):
    with pytest.raises(CheckpointError, match=r"newer.pt: its config has field\(s\) \[.future_field.\].*newer version"):
        an.load(newer_checkpoint)


def test_the_command_line_says_the_same_in_one_line(newer_checkpoint, tmp_path, capsys):
    source = tmp_path / "box.obj"
    trimesh.creation.box((1.0, 0.8, 0.6)).export(source)
    code = main(
        ["reconstruct", "--checkpoint", str(newer_checkpoint), "--input", str(source), "--out", str(tmp_path / "o.ply")]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and "future_field" in err[0] and "newer" in err[0]


@pytest.mark.parametrize(
    "bad, message",
    [
        (dict(batch_norm="no"), "batch_norm must be True or False, got 'no'"),
        (dict(n_patches=2.5), "n_patches must be a whole number, got 2.5"),
        (dict(lr="1e-3"), "lr must be a number, got '1e-3'"),
        (dict(decoder_widths=256), r"decoder_widths must be a tuple of whole numbers"),
    ],
)
def test_a_value_of_the_wrong_type_is_named(bad, message):
    with pytest.raises(ValueError, match=message):
        preset("laptop", **bad)


def test_the_config_takes_keywords_only_and_lists_the_networks_fields_first():
    with pytest.raises(TypeError, match="positional"):
        AtlasNetConfig("resnet18")
    names = field_names(AtlasNetConfig)
    assert names[: len(field_names(NetworkConfig))] == field_names(NetworkConfig)
