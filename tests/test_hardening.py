"""Failure modes: a run killed while writing its checkpoint, huge inputs, memory bounds, single-view determinism."""

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import tiny_args

from atlasnet_lib.checkpoints import load_checkpoint

REPO = Path(__file__).resolve().parents[1]
TINY = tiny_args(epochs=8, lr_steps=(6,))

# Child: the real CLI, with torch.save slowed down on its 3rd call (epoch 3's checkpoint) *after* writing the
# temp file and before the rename, and a marker file telling the parent that the write is under way.
SLOW_SAVE = textwrap.dedent("""
    import sys, time, pathlib, torch
    marker = pathlib.Path(sys.argv[1]); calls = [0]; real_save = torch.save
    def slow_save(obj, f, *a, **k):
        calls[0] += 1
        real_save(obj, f, *a, **k)
        if calls[0] == 3:
            marker.touch()
            time.sleep(120)
    torch.save = slow_save
    from atlasnet_lib.cli import main
    sys.exit(main(sys.argv[2:]))
""")


def _train_args(folder, out):
    return ["train", "--data", f"folder:{folder}", "--out", str(out), "--quiet", *TINY]


@pytest.mark.slow
def test_kill_during_checkpoint_write_keeps_last_complete_checkpoint_and_resumes_exactly(boxes_and_cans, tmp_path):
    ref = subprocess.run(
        [sys.executable, "-m", "atlasnet_lib", *_train_args(boxes_and_cans, tmp_path / "ref")],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
    )
    assert ref.returncode == 0, ref.stderr[-2000:]
    out, marker = tmp_path / "run", tmp_path / "saving"
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_SAVE, str(marker), *_train_args(boxes_and_cans, out)],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    while not marker.exists() and time.time() < deadline:
        time.sleep(0.05)
    assert marker.exists(), "the child never reached its third checkpoint write"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    stale = list(out.glob(".checkpoint.pt.*.tmp"))
    assert stale, "the kill should land while the temp file exists"
    state = load_checkpoint(out / "checkpoint.pt")  # the previous checkpoint is whole and loadable
    assert state["epoch"] == 1  # epochs are 0-based: epoch 2 (index 1) was the last complete one
    resumed = subprocess.run(
        [sys.executable, "-m", "atlasnet_lib", *_train_args(boxes_and_cans, out)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert not list(out.glob(".checkpoint.pt.*.tmp"))  # the stale temp file was cleaned up
    a = json.loads((tmp_path / "ref" / "history.json").read_text())
    b = json.loads((out / "history.json").read_text())
    assert [r["epoch"] for r in b] == list(range(1, 9))
    assert [r["train_chamfer"] for r in b] == [r["train_chamfer"] for r in a]
    assert b[-1]["test_chamfer"] == a[-1]["test_chamfer"]


@pytest.mark.checkout
@pytest.mark.slow
def test_ten_million_point_cloud_is_subsampled_with_a_notice(boxes_and_cans, tmp_path):
    ckpt = tmp_path / "m"
    subprocess.run(
        [sys.executable, "-m", "atlasnet_lib", *_train_args(boxes_and_cans, ckpt), "--set", "epochs=1"],
        check=True,
        capture_output=True,
        cwd=REPO,
        timeout=600,
    )
    cloud = tmp_path / "big.npy"
    np.save(cloud, np.random.default_rng(0).random((10_000_000, 3), dtype=np.float32))
    probe = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, "benchmarks")
        from _measure import _status_kb
        from atlasnet_lib.cli import main
        code = main(["reconstruct", "--checkpoint", "{ckpt / "checkpoint.pt"}", "--input", "{cloud}",
                     "--out", "{tmp_path / "big.ply"}", "--points", "2000"])
        # VmHWM is this process's own peak; ru_maxrss would carry the forking pytest process's peak over exec
        print("PEAK_MB", _status_kb("VmHWM") / 1024)
        sys.exit(code)
    """)
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "10,000,000 points, subsampled to 1,000,000" in proc.stderr
    peak = float(proc.stdout.split("PEAK_MB")[1])
    assert peak < 2000  # the 120 MB file is read once; nothing per-point is done on all 10M points
    assert (tmp_path / "big.ply").is_file()


MEMORY_PROBE = textwrap.dedent("""
    import sys, torch
    sys.path.insert(0, "benchmarks")
    from _measure import peak_extra_mb
    from atlasnet_lib.config import preset
    from atlasnet_lib.losses import chamfer_distance
    from atlasnet_lib.models import build_model
    torch.manual_seed(0)
    if sys.argv[1] == "mesh":
        model = build_model(preset("laptop")).eval()
        with torch.no_grad():
            z = model.encoder(torch.rand(1, 2500, 3))
        run = lambda: model.generate_mesh(z, 122_500)
    else:
        x, y = torch.rand(1, 30_000, 3, requires_grad=True), torch.rand(1, 30_000, 3)
        run = lambda: chamfer_distance(x, y).loss.sum().backward()
    print(peak_extra_mb(run))
""")


@pytest.mark.checkout
@pytest.mark.parametrize("what, bound_mb", [("mesh", 500), ("chamfer", 150)])
def test_peak_memory_stays_within_the_issue_bounds(what, bound_mb):
    proc = subprocess.run(
        [sys.executable, "-c", MEMORY_PROBE, what], capture_output=True, text=True, cwd=REPO, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    extra = float(proc.stdout.strip().splitlines()[-1])
    assert 0 < extra <= bound_mb, f"{what}: {extra:.0f} MB"


def test_single_view_training_is_deterministic(tmp_path):
    from atlasnet_lib.config import preset
    from atlasnet_lib.training import train

    cfg = preset(
        "laptop",
        encoder="resnet18",
        image_size=32,
        n_patches=2,
        n_points=100,
        latent_dim=32,
        decoder_widths=(32, 16),
        batch_size=2,
        epochs=2,
        resnet_width=8,
    )

    class Items(torch.utils.data.Dataset):
        def __len__(self):
            return 6

        def __getitem__(self, i):
            g = torch.Generator().manual_seed(i)
            return {"points": torch.rand(100, 3, generator=g), "image": torch.rand(3, 32, 32, generator=g)}

    a = train(cfg, Items(), Items(), progress=False)
    b = train(cfg, Items(), Items(), progress=False)
    assert [r["train_chamfer"] for r in a.history] == [r["train_chamfer"] for r in b.history]
    assert a.history[-1]["test_chamfer"] == b.history[-1]["test_chamfer"]
