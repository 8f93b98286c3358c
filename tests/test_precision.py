"""Precision follows the hardware: bf16 autocast only where the CPU computes bf16 natively, whatever a checkpoint
recorded; an explicit precision and $ATLASNET_PRECISION override, in that order."""

import contextlib
import shutil
import warnings

import numpy as np
import pytest
import torch
from helpers import Blobs, tiny
from torch.nn.modules.module import register_module_forward_pre_hook

import atlasnet_lib as an
from atlasnet_lib import precision
from atlasnet_lib.checkpoints import load_checkpoint, save_checkpoint
from atlasnet_lib.checks import InputError
from atlasnet_lib.data import data_root
from atlasnet_lib.refine import RefineConfig, refine_to_silhouette
from atlasnet_lib.runfolder import run_folder
from atlasnet_lib.training import train

CHAIR = ("chair", "quaternius_furniture2019-officechair.glb")


@pytest.fixture
def cpu_bf16(monkeypatch):
    """``cpu_bf16(True/False)``: the CPU reported as having native bf16 or not; no environment override."""
    monkeypatch.delenv(precision.PRECISION_ENV, raising=False)
    precision._warn_emulated.cache_clear()

    def report(native: bool) -> None:
        monkeypatch.setattr(precision, "_cpu_bf16", lambda: native)

    return report


@contextlib.contextmanager
def autocast_seen():
    """Whether CPU autocast was on at each forward call of any layer in the block (copies and vmapped calls too)."""
    seen: list[bool] = []
    handle = register_module_forward_pre_hook(lambda *_: seen.append(torch.is_autocast_enabled("cpu")))
    try:
        yield seen
    finally:
        handle.remove()


def _disc_render(size: int = 64) -> np.ndarray:
    yy, xx = np.mgrid[:size, :size]
    rgba = np.full((size, size, 4), 200, np.uint8)
    rgba[..., 3] = np.where((xx - size / 2) ** 2 + (yy - size / 2) ** 2 < (size / 4) ** 2, 255, 0)
    return rgba


def _runs_of_a_shipped_network(tmp_path, **precision_given) -> tuple[str, str, list[bool]]:
    """A shipped checkpoint (recorded bf16) through reconstruct with up="auto" and refinement of code and decoder,
    two steps of the silhouette fit, and two training steps resumed from it: (the precision reconstruct reports,
    the one the resumed training records, whether autocast was on at each layer call)."""
    model = an.pretrained("ae_25patches", **precision_given)
    assert model.trained_precision == model.record.precision == "bf16"
    # a run folder holding the shipped weights as a checkpoint after 2 of 4 steps, its config as the file says
    cfg = model.cfg.replace(
        steps=4, batch_size=2, warmup_steps=0, n_input_points=300, train_points=200, shape_mixing=0.0
    )
    with run_folder(tmp_path / "run") as run:
        save_checkpoint(
            run / "checkpoint.pt",
            {
                "model": model.state_dict(),
                "optimizer": torch.optim.Adam(model.parameters()).state_dict(),
                "step": 2,
                "epoch": 0,
                "history": [],
                "torch_rng": torch.get_rng_state(),
                "config": {**cfg.to_dict(), "precision": "bf16"},
            },
        )
    svr = an.pretrained("svr_25patches", **precision_given)
    with autocast_seen() as seen:
        result = an.reconstruct(
            model, data_root().joinpath(*CHAIR), refine=2, refine_decoder=True, up="auto", n_points=400
        )
        refine_to_silhouette(
            svr, _disc_render(svr.cfg.image_size), (30.0, 20.0), RefineConfig(steps=2, n_points=200), progress=False
        )
        resumed = train(
            cfg, Blobs(4, 0, n_points=300), None, run, progress=False, precision=precision_given.get("precision")
        )
    assert [row["step"] for row in resumed.history] == [4]  # two steps, resumed
    return result.report["precision"], load_checkpoint(run / "checkpoint.pt")["precision"], seen


@pytest.mark.slow
def test_without_native_bf16_a_bf16_checkpoint_never_runs_under_autocast(cpu_bf16, tmp_path):
    cpu_bf16(False)
    used, trained_at, seen = _runs_of_a_shipped_network(tmp_path)
    assert used == "fp32" and trained_at == "bf16, then fp32"  # the shipped steps ran bf16, the resumed ones not
    assert len(seen) > 100 and not any(seen)


@pytest.mark.slow
def test_with_native_bf16_the_same_calls_run_under_autocast(cpu_bf16, tmp_path):
    cpu_bf16(True)
    used, trained_at, seen = _runs_of_a_shipped_network(tmp_path)
    assert used == trained_at == "bf16"
    assert any(seen)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["explicit", "environment"])
def test_an_explicit_precision_or_the_environment_overrides_the_hardware(cpu_bf16, monkeypatch, tmp_path, how):
    cpu_bf16(False)
    if how == "environment":
        monkeypatch.setenv(precision.PRECISION_ENV, "bf16")
    with pytest.warns(UserWarning, match="emulates it"):
        used, trained_at, seen = _runs_of_a_shipped_network(
            tmp_path, **({"precision": "bf16"} if how == "explicit" else {})
        )
    assert used == trained_at == "bf16" and any(seen)


def _tiny_run_layers_under_autocast(tmp_path, name, **options) -> tuple[list[bool], dict]:
    """A tiny training of 2 steps; whether its layers ran under autocast, and its checkpoint."""
    with autocast_seen() as seen:
        train(tiny(steps=2, epochs=1), Blobs(8, 0), None, tmp_path / name, progress=False, **options)
    return seen, load_checkpoint(tmp_path / name / "checkpoint.pt")


def test_training_follows_the_hardware_unless_a_precision_is_forced(cpu_bf16, monkeypatch, tmp_path):
    cpu_bf16(False)
    seen, state = _tiny_run_layers_under_autocast(tmp_path, "auto")
    assert seen and not any(seen)
    assert state["precision"] == "fp32" and state["config"]["precision"] == "auto"
    cpu_bf16(True)
    seen, state = _tiny_run_layers_under_autocast(tmp_path, "native")
    assert all(seen) and state["precision"] == "bf16"
    # the environment beats the preset's default; an explicit precision beats the environment
    monkeypatch.setenv(precision.PRECISION_ENV, "fp32")
    seen, state = _tiny_run_layers_under_autocast(tmp_path, "env")
    assert not any(seen) and state["precision"] == "fp32" and state["config"]["precision"] == "fp32"
    seen, state = _tiny_run_layers_under_autocast(tmp_path, "explicit", precision="bf16")
    assert all(seen) and state["precision"] == "bf16"


def test_forcing_bf16_without_native_units_warns_once_and_runs_bf16(cpu_bf16):
    cpu_bf16(False)
    with pytest.warns(UserWarning, match="emulates it"):
        assert precision.resolve("bf16") == "bf16"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert precision.resolve("bf16") == "bf16"  # once per process
    assert precision.resolve("auto") == precision.resolve() == "fp32"


def test_the_environment_variable_sets_a_loaded_networks_precision_and_an_explicit_one_beats_it(cpu_bf16, monkeypatch):
    cpu_bf16(True)
    model = an.pretrained("ae_points")
    assert model.precision is None and precision.resolve(model.precision) == "bf16"
    monkeypatch.setenv(precision.PRECISION_ENV, "fp32")
    assert precision.resolve(model.precision) == "fp32"
    assert precision.resolve(an.pretrained("ae_points", precision="bf16").precision) == "bf16"
    points = np.random.default_rng(0).normal(size=(3000, 3)).astype(np.float32)
    assert an.reconstruct(model, points).report["precision"] == "fp32"
    result = an.reconstruct(model, points, refine=1, precision="bf16")
    assert result.report["precision"] == "bf16" and model.precision is None  # only for that call


@pytest.mark.parametrize("bad", ["float16", "half", "bf8"])
def test_an_unknown_precision_is_one_error_naming_it_and_the_choices(cpu_bf16, monkeypatch, bad):
    cpu_bf16(False)
    with pytest.raises(InputError, match=f"precision: unknown precision {bad!r}; expected auto, fp32"):
        precision.resolve(bad)
    monkeypatch.setenv(precision.PRECISION_ENV, bad)
    with pytest.raises(InputError, match=rf"\$ATLASNET_PRECISION: unknown precision {bad!r}"):
        an.pretrained("ae_points")  # refused when the network is loaded, not at its first refinement


def test_precision_names_are_read_in_any_case_and_by_their_long_names(cpu_bf16, monkeypatch):
    cpu_bf16(False)
    assert precision.requested("FP32") == precision.requested("float32") == "fp32"
    assert precision.requested(" BFloat16 ") == "bf16"
    monkeypatch.setenv(precision.PRECISION_ENV, " ")  # a blank variable is not set
    assert precision.resolve() == "fp32"


def test_a_resumed_run_keeps_the_precision_it_asked_for_and_never_refuses_another(cpu_bf16, tmp_path):
    run, cfg = tmp_path / "run", tiny(steps=6, epochs=1)  # 3 epochs of 2 steps, run one epoch per call

    def epoch(**forced) -> dict:
        train(cfg, Blobs(8, 0), None, run, progress=False, stop_after_epochs=1, **forced)
        return load_checkpoint(run / "checkpoint.pt")

    cpu_bf16(True)
    assert epoch(precision="bf16")["precision"] == "bf16"
    cpu_bf16(False)
    with pytest.warns(UserWarning, match="emulates it"):  # it asked for bf16: kept, with the warning
        assert epoch()["precision"] == "bf16"
    state = epoch(precision="fp32")  # forced: another precision resumes, never refused
    assert state["precision"] == "bf16, then fp32" and state["config"]["precision"] == "fp32"
    assert [row["step"] for row in state["history"]] == [2, 4, 6]
    copy = tmp_path / "copy.pt"
    shutil.copy(run / "checkpoint.pt", copy)
    assert an.load(copy).trained_precision == "bf16, then fp32"


def test_a_reconstruction_that_neither_refines_nor_searches_reports_float32(cpu_bf16):
    cpu_bf16(True)
    model = an.pretrained("ae_points")
    points = np.random.default_rng(0).normal(size=(3000, 3)).astype(np.float32)
    assert model.run_precision == "bf16"
    assert an.reconstruct(model, points).report["precision"] == "fp32"  # encoding and decoding are float32


def test_the_command_line_prints_the_emulated_bf16_warning_as_one_line(cpu_bf16, tmp_path, capsys):
    from atlasnet_lib.cli import main

    cpu_bf16(False)
    points = tmp_path / "cloud.npy"
    np.save(points, np.random.default_rng(0).normal(size=(3000, 3)).astype(np.float32))
    checkpoint = an.pretrained("ae_points").record.checkpoint
    assert (
        main(
            [
                "reconstruct",
                "--checkpoint",
                str(checkpoint),
                "--input",
                str(points),
                "--out",
                str(tmp_path / "out.xyz"),
                "--refine",
                "1",
                "--precision",
                "bf16",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    warning = [line for line in captured.err.splitlines() if "emulates it" in line]
    assert len(warning) == 1 and warning[0].startswith("warning: bf16 asked for on a CPU without AVX-512 BF16")
    assert '"precision": "bf16"' in captured.out
