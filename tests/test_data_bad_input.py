"""Bad meshes raise one InputError naming the file and the problem; bulk preprocessing reports what it skipped."""

import pytest
import trimesh

from atlasnet_lib.checks import InputError
from atlasnet_lib.data import load_mesh, preprocess_objects
from atlasnet_lib.data.objects import ObjectEntry


def _write_bad(tmp_path):
    files = {}
    files["unreadable"] = tmp_path / "garbage.glb"
    files["unreadable"].write_bytes(b"this is not a glb file")
    files["empty"] = tmp_path / "empty.obj"
    files["empty"].write_text("# no geometry\n")
    files["non-finite"] = tmp_path / "nan.obj"
    files["non-finite"].write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n")
    files["degenerate"] = tmp_path / "flat.obj"
    files["degenerate"].write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    files["missing"] = tmp_path / "missing.ply"
    return files


@pytest.mark.parametrize(
    "kind, words",
    [
        ("unreadable", "unreadable"),
        ("empty", "empty"),
        ("non-finite", "non-finite"),
        ("degenerate", "degenerate"),
        ("missing", "does not exist"),
    ],
)
def test_bad_meshes_raise_input_error_naming_file_and_problem(tmp_path, kind, words):
    path = _write_bad(tmp_path)[kind]
    with pytest.raises(InputError) as info:
        load_mesh(path)
    assert str(path) in str(info.value) and words in str(info.value)
    assert isinstance(info.value, ValueError)


def test_bulk_preprocessing_skips_bad_files_with_a_printed_report(tmp_path, capsys):
    root = tmp_path / "objects"
    (root / "chair").mkdir(parents=True)
    trimesh.creation.box((1, 2, 1)).export(root / "chair" / "good.glb")
    (root / "chair" / "bad.glb").write_bytes(b"broken")
    entries = [
        ObjectEntry("chair/good.glb", "chair", "03001627", "good", 0.0, 1.0),
        ObjectEntry("chair/bad.glb", "chair", "03001627", "bad", 0.0, 1.0),
    ]
    report = preprocess_objects(
        root=root, cache=tmp_path / "cache", entries=entries, workers=1, n_views=2, n_points=1000, progress=False
    )
    out = capsys.readouterr().out
    assert "skipped 1 file" in out and "bad.glb" in out and "unreadable" in out
    assert [f for f, _ in report["skipped"]] == ["chair/bad.glb"] and report["processed"] == 1
    assert (tmp_path / "cache" / "ShapeNetV1PointCloud" / "03001627" / "good.points.ply.npy").is_file()
    assert not (tmp_path / "cache" / "ShapeNetV1PointCloud" / "03001627" / "bad.points.ply.npy").exists()
