"""Train the project's laptop checkpoints with the CLI, one after the other, and record how each was made.

    python scripts/train_checkpoints.py [NAME ...]        # all of them, or only the named ones
    python scripts/train_checkpoints.py --adopt NAME TIME_LOG COMMIT   # a finished run started by hand (see adopt)
    python scripts/train_checkpoints.py --adopt NAME TIME_LOG COMMIT --reproduced-by RUN COMMIT2

Each run trains in runs/<name>/ (resumable: run the script again after an interruption), then exports the
weights (no optimizer state) to checkpoints/laptop/<name>.pt with <name>.json beside it: the exact command, the
commit, the data, the seed, the CPU minutes and the final train and test metrics. Why each command is what it is, and
how each shipped checkpoint was made: docs/checkpoints.md.
"""

from __future__ import annotations

import ast
import json
import os
import re
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path

from atlasnet_lib.checkout import LAPTOP_DIR as OUT
from atlasnet_lib.checkout import RUNS_DIR as RUNS
from atlasnet_lib.checkout import repo_root

REPO = repo_root()
# The humans: the preset on the 2,250 training bodies, no augmentation (they are many), 16,000 steps: at 8,000 the
# test curves of all three templates were still falling.
HUMANS: list[str] = ["--set", "steps=16000"]
# The two one-patch templates that the paper compares (reference human, sphere): 20,000 steps, inside the 30
# CPU-minute budget, and precise batch-norm statistics at the end: with batch 8 the running averages leave the test
# figure jittering from one evaluation to the next. 25 patches cost more per step and stay at 16,000.
HUMANS_ONE_PATCH: list[str] = ["--set", "steps=20000", "--set", "bn_recalibration=300"]
# The CC0 objects are few (98 training shapes): the official augmentations (per-axis scaling, flips) and two of ours
# (a smooth random warp, same-category shape mixing) narrow the train/test gap. No precise batch-norm for them: its
# re-estimates move their test figure only within their own spread (benchmarks/precise_bn.py).
AUGMENT = [
    "--set",
    "anisotropic_scaling=true",
    "--set",
    "random_flips=true",
    "--set",
    "random_warp=0.05",
    "--set",
    "shape_mixing=0.5",
]
# The AtlasNet auto-encoders of Table 1 (25, 5 and 1 patches, sphere) change three fields of the preset:
# - the PointNet's two FC layers layer-normalised: batch-normalised, their statistics come from only 8 shapes a step;
# - 500 points a step instead of 1,000: a step then costs ~55 %, so the same CPU time buys more steps;
# - shape mixing only for the first 62.5 % of the steps, so that the last steps, at a small learning rate, fit the
#   real shapes (mixing is what the test shapes need and what costs the training shapes' fit).
ATLASNET_RECIPE = ["--set", "train_points=500", "--set", "encoder_fc_norm=layer", "--set", "mixing_until=0.625"]
# 29,000 of those steps fit in 30 CPU-minutes, evaluations included.
ATLASNET_STEPS = ["--set", "steps=29000"]
# The sphere has fewer steps: what fit in 30 CPU-minutes at the rate the machine ran when it was trained
# (docs/checkpoints.md). Fewer steps than the other three are a handicap in Table 1, not an advantage.
SPHERE_STEPS = ["--set", "steps=22000"]
# The earlier recipe (batch-norm FC layers, 1,000 points a step, mixing throughout), 18,000 steps inside the budget.
# It makes ae_25patches_bn, the frozen decoder that svr_25patches is trained through (single view through the
# layer-norm decoders did no better), and Table 2's leave-one-out networks.
BN_STEPS = ["--set", "steps=18000"]
# Table 1 at one CPU budget: a Points baseline step costs ~85 % of a batch-norm AtlasNet step, one with normals ~130 %
# (its items carry normals, which the warp moves by a per-point Jacobian solve), so 21,000 and 14,500 steps cost
# what 18,000 AtlasNet steps do. The baseline keeps batch-norm in the encoder's FC layers: layer norm hurt it.
POINTS = ["--set", "model=points", "--set", "steps=21000"]
POINTS_NORMALS = ["--set", "model=points", "--set", "predict_normals=true", "--set", "steps=14500"]
# Single view, the preset's 8,000 steps: the renders augmented (zoom, shift, colour permutation: a shape's colours no
# longer identify it) and, for half of the items, one of 16 warped or 16 mixed variants of the shape with its own
# render (data/warped_renders.py: a smooth warp, or the shape cut by a plane and joined to another same-category
# shape's other side) -- without them the image encoder memorises the ~100 training shapes.
SVR = [
    "--set",
    "encoder=resnet18",
    "--set",
    "image_augmentation=true",
    "--set",
    "warped_renders=16",
    "--set",
    "mixed_renders=16",
]
# Test (and train) evaluation every this many epochs: ~10 points on each curve of the recipe study (29,000 steps are
# ~2,400 epochs of the 98 objects). Some checkpoints were trained with 50 for the objects and their records say so.
EVAL_EVERY = {"objects": 100, "humans": 2}
# Leave-one-category-out (the paper's Table 2): every CC0 category except the held-out one.
CATEGORIES = [
    "airplane",
    "bench",
    "cabinet",
    "car",
    "chair",
    "display",
    "lamp",
    "loudspeaker",
    "rifle",
    "sofa",
    "table",
    "vessel",
]


def all_but(category: str) -> list[str]:
    return ["--categories", ",".join(c for c in CATEGORIES if c != category)]


CHECKPOINTS = {
    "ae_25patches": ("objects", [*AUGMENT, *ATLASNET_STEPS, *ATLASNET_RECIPE]),
    "ae_5patches": ("objects", [*AUGMENT, *ATLASNET_STEPS, *ATLASNET_RECIPE, "--set", "n_patches=5"]),
    "ae_1patch": ("objects", [*AUGMENT, *ATLASNET_STEPS, *ATLASNET_RECIPE, "--set", "n_patches=1"]),
    "ae_sphere": (
        "objects",
        [*AUGMENT, *SPHERE_STEPS, *ATLASNET_RECIPE, "--set", "template=sphere", "--set", "n_patches=1"],
    ),
    # single view's frozen decoder (BN_STEPS above)
    "ae_25patches_bn": ("objects", [*AUGMENT, *BN_STEPS]),
    "ae_points": ("objects", [*AUGMENT, *POINTS]),
    "ae_points_normals": ("objects", [*AUGMENT, *POINTS_NORMALS]),
    # single view: no shape augmentation on its own (the render would no longer show the target), only the variants
    # that come with their own render (SVR)
    "svr_25patches": ("objects", [*SVR, "--decoder-from", "checkpoints/laptop/ae_25patches_bn.pt"]),
    "svr_points": ("objects", [*SVR, "--set", "model=points"]),  # its step costs as svr's
    "humans_25patches": ("humans", HUMANS),
    "humans_sphere": ("humans", HUMANS_ONE_PATCH + ["--set", "template=sphere", "--set", "n_patches=1"]),
    # the reference human deforms the template by displacements, which fit the bodies far better than absolute
    # positions (the recipe study's o8_humans_ref_human_residual row)
    "humans_ref_human": (
        "humans",
        HUMANS_ONE_PATCH
        + [
            "--set",
            "template=mesh",
            "--set",
            "template_mesh=human",
            "--set",
            "n_patches=1",
            "--set",
            "template_residual=true",
        ],
    ),
    # Table 2's three networks that never saw a chair stay on the batch-norm recipe (BN_STEPS, POINTS): one recipe
    # for the whole leave-one-out row, since the layer-norm one's 25-patch run costs more than 30 CPU-minutes on 11
    # categories (docs/checkpoints.md).
    "ae_25patches_no_chair": ("objects", [*AUGMENT, *BN_STEPS, *all_but("chair")]),
    "ae_points_no_chair": ("objects", [*AUGMENT, *POINTS, *all_but("chair")]),
    "ae_1patch_no_chair": ("objects", [*AUGMENT, *BN_STEPS, "--set", "n_patches=1", *all_but("chair")]),
}


def cpu_model() -> str:
    """The CPU's model name: CPU-minutes and bf16 results compare only on one kind of CPU (bf16 matrix instructions,
    or their absence, change both what a step costs and how it rounds)."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or "unknown"


def commit() -> str:
    sha = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=REPO).stdout.strip()
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "atlasnet_lib"], capture_output=True, text=True, cwd=REPO
    ).stdout.strip()
    return sha + ("+uncommitted-library-changes" if dirty else "")


def n_parameters(path) -> int:
    """Counted by a fresh interpreter, with the library as it is now: this process may have imported an older one
    (a queue of runs outlives edits to the library, and a checkpoint with a newer config field would not load)."""
    code = (
        "import sys; from atlasnet_lib import load; m = load(sys.argv[1]); "
        "print(sum(p.numel() for p in m.parameters()))"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, cwd=REPO)
    if proc.returncode != 0:
        raise SystemExit(f"{path}: the exported checkpoint does not load:\n{proc.stderr[-3000:]}")
    return int(proc.stdout.strip().splitlines()[-1])


def train_one(name: str) -> dict:
    data, extra = CHECKPOINTS[name]
    args = [
        "-m",
        "atlasnet_lib",
        "train",
        "--preset",
        "laptop",
        "--data",
        data,
        "--seed",
        "0",
        "--out",
        f"runs/{name}",
        "--eval-every",
        str(EVAL_EVERY[data]),
        "--eval-train",
        "--quiet",
        *extra,
    ]
    command = "python " + shlex.join(args)
    print(f"== {name}: {command}", flush=True)
    code = commit()  # the code the run starts with
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.time()
    proc = subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{name} failed:\n{proc.stderr[-3000:]}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_minutes = (after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime) / 60
    return export(name, RUNS / name, command, code, cpu_minutes, (time.time() - started) / 60)


def library_code(commit: str) -> dict[str, str]:
    """What the library at ``commit`` computes with: each module's syntax tree without its docstrings (comments
    are not in it), and the bytes of its data files -- so a commit that changes only documentation changes nothing
    here."""
    files = subprocess.run(
        ["git", "ls-tree", "-r", "--name-only", commit, "atlasnet_lib"],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=True,
    ).stdout.split()
    code = {}
    for path in files:
        text = subprocess.run(["git", "show", f"{commit}:{path}"], capture_output=True, cwd=REPO, check=True).stdout
        if not path.endswith(".py"):
            code[path] = text.hex()
            continue
        tree = ast.parse(text)
        for node in ast.walk(tree):
            body = getattr(node, "body", None)
            if (
                isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                and body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                node.body = body[1:] or [ast.Pass()]
        code[path] = ast.dump(tree)
    return code


def _resolve(code: str) -> str:
    return (
        subprocess.run(
            ["git", "rev-parse", "--verify", code + "^{commit}"], capture_output=True, text=True, cwd=REPO
        ).stdout.strip()
        or code
    )


def _finished(run: Path) -> dict:
    from atlasnet_lib.checkpoints import load_checkpoint

    state = load_checkpoint(run / "checkpoint.pt")
    steps, epochs = state["config"].get("steps") or 0, state["config"].get("epochs")
    if (steps and state["step"] < steps) or (not steps and state["epoch"] + 1 < epochs):
        raise SystemExit(
            f"{run}: the run stopped at step {state['step']} of {steps or epochs} "
            f"{'steps' if steps else 'epochs'}: finish it first"
        )
    return state


def adopt(name: str, time_log: str, code: str, reproduced_by: tuple[str, str] | None = None) -> dict:
    """Make checkpoint ``name`` from a finished run started by hand under GNU time (``/usr/bin/time -v python -m
    atlasnet_lib train ... --out runs/X``, its report in ``time_log``), so a study run that meets the bars is not
    trained twice. The record keeps what ran: the command and CPU time from the report, and ``code``, the commit the
    run started from. Refused if the library's code has changed since (documentation may change), unless
    ``reproduced_by`` = (RUN, COMMIT2) names a finished run of the same configuration started from COMMIT2, whose
    code is the library's now, that ended with the very same weights: then the adopted run is what the library
    trains today, and the record says which run showed it (and what that one cost)."""
    report = Path(time_log).read_text()

    def field(label):
        match = re.search(rf"^\s*{re.escape(label)}: (.+)$", report, re.M)
        if match is None:
            raise SystemExit(f"{time_log}: no '{label}' line: not a GNU time -v report")
        return match.group(1).strip()

    ran = shlex.split(field("Command being timed").strip('"'))
    if ran[1:4] != ["-m", "atlasnet_lib", "train"] or "--out" not in ran:
        raise SystemExit(f"{time_log}: not an atlasnet_lib training command: {ran}")
    code = _resolve(code)
    if commit().endswith("changes"):
        raise SystemExit("the library has uncommitted changes: commit them first")
    run = REPO / ran[ran.index("--out") + 1]
    state = _finished(run)
    extra, now = {}, library_code("HEAD")
    if library_code(code) != now:
        if reproduced_by is None:
            raise SystemExit(
                f"the library's code differs from {code}, where the run started: train {name} again "
                "instead, or name a run that reproduced it (--reproduced-by RUN COMMIT2)"
            )
        again, code2 = REPO / reproduced_by[0], _resolve(reproduced_by[1])
        if library_code(code2) != now:
            raise SystemExit(
                f"the library's code differs from {code2}, where {again} started: it shows nothing "
                "about the library now"
            )
        other = _finished(again)
        if other["config"] != state["config"]:
            raise SystemExit(f"{again} trained another configuration than {run}")
        a, b = state["model"], other["model"]
        if a.keys() != b.keys() or not all(a[k].equal(b[k]) for k in a):
            raise SystemExit(f"{again} ended with other weights than {run}: the library no longer trains that run")
        cpu = sum(r["cpu_seconds"] for r in json.loads((again / "history.json").read_text())) / 60
        extra = {
            "reproduced_by": {
                "run": reproduced_by[0],
                "commit": code2,
                "cpu_minutes_total": round(cpu, 2),
                "weights": "identical",
            }
        }
    h, m, s = ([0, 0] + [float(x) for x in field("Elapsed (wall clock) time (h:mm:ss or m:ss)").split(":")])[-3:]
    cpu_minutes = (float(field("User time (seconds)")) + float(field("System time (seconds)"))) / 60
    command = "python " + shlex.join(ran[1:])
    return export(name, run, command, code, cpu_minutes, h * 60 + m + s / 60, **extra)


def export(name: str, run: Path, command: str, code: str, cpu_minutes: float, wall_minutes: float, **extra) -> dict:
    """checkpoints/laptop/<name>.pt (the run's weights, no optimizer state) and <name>.json: how it was made."""
    from atlasnet_lib.checkpoints import export_weights

    data = CHECKPOINTS[name][0]
    history = json.loads((run / "history.json").read_text())
    last = history[-1]
    dst = OUT / f"{name}.pt"
    record = {
        "name": name,
        "command": command,
        "commit": code,
        "seed": 0,
        "data": {
            "objects": "CC0 ShapeNet-lite, 124 models ($ATLASNET_DATA, default ../shared/data/objects), "
            "cached by atlasnet_lib.data.preprocess_objects (seed 0 split)",
            "humans": "anny bodies, atlasnet_lib.data.HumansDataset() defaults (build_humans)",
        }[data],
        "data_spec": data,
        "epochs": last["epoch"],
        "cpu_minutes_this_run": round(cpu_minutes, 2),
        "cpu_minutes_total": round(sum(r["cpu_seconds"] for r in history) / 60, 2),
        "wall_minutes": round(wall_minutes, 2),
        "steps": last.get("step"),
        # the training loss of the last epoch (random samples, augmented shapes) -- not comparable to test
        "final_train_loss": last["train_chamfer"],
        # the training shapes measured as the test shapes are (regular grid, 2,500 points, no augmentation)
        "final_train_chamfer": last.get("train_eval_chamfer"),
        "final_test_chamfer": last.get("test_chamfer"),
        "final_test_fscore": last.get("test_fscore"),
        "machine": "2 CPU cores, no GPU",
        "cpu_model": cpu_model(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS", "default (2)"),
        **extra,
    }
    export_weights(run / "checkpoint.pt", dst, **record)
    record["n_parameters"] = n_parameters(dst)
    record["file_mb"] = round(dst.stat().st_size / 2**20, 2)
    tmp = dst.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(dst.with_suffix(".json"))
    print(json.dumps(record), flush=True)
    return record


if __name__ == "__main__":
    if sys.argv[1:2] in (["-h"], ["--help"]):
        print(__doc__.strip())
        raise SystemExit(0)
    if sys.argv[1:2] == ["--adopt"]:
        args = sys.argv[2:]
        again = tuple(args[4:6]) if args[3:4] == ["--reproduced-by"] else None
        if len(args) != (6 if again else 3) or args[0] not in CHECKPOINTS:
            raise SystemExit(
                "usage: python scripts/train_checkpoints.py --adopt NAME TIME_LOG COMMIT [--reproduced-by RUN COMMIT2]"
            )
        adopt(*args[:3], reproduced_by=again)
        raise SystemExit(0)
    names = sys.argv[1:] or list(CHECKPOINTS)
    unknown = [n for n in names if n not in CHECKPOINTS]
    if unknown:
        raise SystemExit(f"unknown checkpoint(s) {unknown}; known: {list(CHECKPOINTS)}")
    for n in names:
        train_one(n)
