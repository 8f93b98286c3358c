#!/usr/bin/env bash
# The library from an installed wheel, outside the clone:
#   bash scripts/check_wheel.sh [tests/test_x.py ...]   (all of tests/ by default; the last line says how long)
# 1. builds the wheel from a copy of pyproject.toml, README.md and atlasnet_lib/ (nothing is written in the clone)
#    and checks what it holds: the package data the code reads, no checkpoints, notebooks or tests;
# 2. makes a fresh venv in a temporary folder that sees .venv's installed dependencies (a .pth line naming .venv's
#    site-packages: its packages, not its .pth files, so the clone's editable install stays invisible) and installs
#    the wheel there without dependencies;
# 3. runs the public API end to end there, outside the clone: an.pretrained("ae_25patches", root=<clone>/
#    checkpoints/laptop), an.reconstruct of a Z-up file with refine= and with up="auto", save, and checks that each
#    saved mesh is in the file's own frame (its bounding box overlaps the input's) and that save refuses to overwrite;
# 4. runs a copy of tests/ from a folder outside the clone, so only the wheel can be imported. The tests that need
#    the clone (marker "checkout": notebooks, checkpoints/laptop, benchmarks, scripts) are skipped with that reason;
#    the data come from $ATLASNET_DATA / $ATLASNET_CACHE (default: the clone's, as a user points at their own).
set -euo pipefail
CLONE="$(cd "$(dirname "$0")/.." && pwd)"
VENV_PY="$CLONE/${ATLASNET_VENV:-.venv}/bin/python"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/atlasnet-wheel.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
started=$SECONDS

mkdir -p "$WORK/src" "$WORK/dist" "$WORK/run"
tar -C "$CLONE" --exclude=__pycache__ -cf - pyproject.toml README.md atlasnet_lib | tar -C "$WORK/src" -xf -
"$VENV_PY" -m pip wheel --no-deps --no-build-isolation --disable-pip-version-check -q "$WORK/src" -w "$WORK/dist" \
  2> >(grep -v "is ignored: it is neither" >&2)
WHEEL="$(ls "$WORK"/dist/atlasnet_lib-*.whl)"
"$VENV_PY" - "$WHEEL" <<'EOF'
import sys, zipfile
names = zipfile.ZipFile(sys.argv[1]).namelist()
needed = ["atlasnet_lib/__init__.py", "atlasnet_lib/data/orientation.csv", "atlasnet_lib/data/objects_manifest.csv",
          "atlasnet_lib/paper/__init__.py", "atlasnet_lib/paper/notebook/__init__.py"]  # the paper wing ships too
missing = [n for n in needed if n not in names]
unwanted = [n for n in names if n.endswith((".pt", ".ipynb")) or n.split("/")[0] in ("checkpoints", "notebooks", "tests")]
assert not missing and not unwanted, f"wheel: missing {missing}, should not hold {unwanted}"
print(f"wheel: {sys.argv[1].rsplit('/', 1)[-1]}, {len(names)} files, package data present, no checkpoints")
EOF

"$VENV_PY" -m venv --without-pip "$WORK/venv"
PY="$WORK/venv/bin/python"
site_of() { "$1" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])'; }
site_of "$VENV_PY" > "$(site_of "$PY")/atlasnet-dependencies.pth"
# the console script torch's installation would have made (tests/test_cli.py trains with torchrun)
printf '#!%s\nimport sys\nfrom torch.distributed.run import main\nsys.exit(main())\n' "$PY" > "$WORK/venv/bin/torchrun"
chmod +x "$WORK/venv/bin/torchrun"
"$VENV_PY" -m pip --python "$PY" install --no-deps --no-index --disable-pip-version-check -q "$WHEEL" \
  2> >(grep -v "is ignored: it is neither" >&2)

tar -C "$CLONE" --exclude=__pycache__ -cf - tests | tar -C "$WORK/run" -xf -
cd "$WORK/run"
export ATLASNET_DATA="${ATLASNET_DATA:-$CLONE/../shared/data/objects}" ATLASNET_CACHE="${ATLASNET_CACHE:-$CLONE/cache}"
unset PYTHONPATH
"$PY" - "$WORK" <<'EOF'
import sys
import atlasnet_lib
from atlasnet_lib.checkout import in_checkout
assert atlasnet_lib.__file__.startswith(sys.argv[1] + "/venv/"), atlasnet_lib.__file__
assert not in_checkout()
print(f"atlasnet_lib imported from {atlasnet_lib.__file__}")
EOF
# 3. the public API from the wheel (see the top)
OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" "$PY" - "$CLONE/checkpoints/laptop" "$WORK/api" <<'EOF'
import sys
from pathlib import Path

import numpy as np
import trimesh

import atlasnet_lib as an

checkpoints, folder = Path(sys.argv[1]), Path(sys.argv[2])
folder.mkdir()
model = an.pretrained("ae_25patches", root=checkpoints)  # as a user points at their copy of the networks
z_up = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])  # a box lying as a Z-up exporter writes it
src = folder / "box.obj"
trimesh.creation.box(extents=[2.0, 1.0, 0.6]).apply_transform(z_up).apply_translation([10, 0, 5]).export(src)
lo, hi = trimesh.load(src, force="mesh").bounds


def check_in_file_frame(path):
    a, b = trimesh.load(path, force="mesh", process=False).bounds
    assert np.all(a < hi) and np.all(lo < b), f"{path}: {a}..{b} does not overlap the input's {lo}..{hi}"


refined = an.reconstruct(model, src, refine=10, n_points=2500)
check_in_file_frame(refined.save(folder / "refined.ply"))
r = refined.report["refinement"]
assert r["chamfer_x1e3_after"] < r["chamfer_x1e3_before"], r
try:
    refined.save(folder / "refined.ply")
    raise AssertionError("save wrote over an existing file")
except FileExistsError:
    pass
found = an.reconstruct(model, src, up="auto", n_points=2500)
check_in_file_frame(found.save(folder / "auto.ply"))
assert found.report["frame"]["how"] == "auto" and found.report["frame"]["up"] in ("z", "-z"), found.report["frame"]
print(f"API from the wheel: {model.record.name}, refined Chamfer x1e3 {r['chamfer_x1e3_before']:.2f} -> "
      f"{r['chamfer_x1e3_after']:.2f}; up='auto' found up {found.report['frame']['up']}; outputs in the file's frame")
EOF
OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" "$PY" -m pytest -q -ra -p no:cacheprovider "${@:-tests}"
echo "wheel check passed in $(( (SECONDS - started) / 60 )) min $(( (SECONDS - started) % 60 )) s"
