"""Download the CC0 object set from its public source repositories, convert, and verify it.

    python -m atlasnet_lib.data.fetch --dest ~/atlasnet_objects      # then: export ATLASNET_DATA=~/atlasnet_objects

Every row of the manifest (a copy ships as ``objects_manifest.csv``) names a GitHub repository and a path in
it; files are fetched from ``<base-url>/<repo>/<commit>/<path>`` (raw.githubusercontent.com by default) at the
commits the object set was made from, then converted exactly as the set's README describes: all nodes'
transforms applied, one mesh, coincident vertices welded, per-vertex colour, exported as .glb. Quaternius
files are .fbx and need the PyPI package ``assimp-py`` (``pip install assimp-py``); Kenney's .glb need nothing
extra. Verification: each result must reload with the manifest's vertex count, face count and watertightness.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..checks import InputError
from ..files import atomic_write
from .meshes import load_mesh

MANIFEST = Path(__file__).with_name("objects_manifest.csv")
DEFAULT_BASE_URL = "https://raw.githubusercontent.com"
COMMITS = {  # the commits the object set was built from (its README, "Sources")
    "Kenney-CCO/Kenney-CCO.glb": "7464e34900a1bc5e423a0101d6ac256258b65f08",
    "beep2bleep/FreeAssetsByKenneyNLandQuaternius": "dea756baf3b3a4889d8c245e456a4791f961578a",
}


def source_url(row, base_url=DEFAULT_BASE_URL) -> str:
    """The URL of a manifest row's source file: ``<base_url>/<repo>/<commit>/<path>``, at the repository's commit
    in ``COMMITS``."""
    repo = row["source_repo"]
    return f"{base_url.rstrip('/')}/{repo}/{COMMITS[repo]}/{urllib.parse.quote(row['source_path'])}"


def download(url, path, timeout=60) -> Path:
    """Save ``url`` to ``path`` (``timeout`` in seconds per network operation); written atomically, so an interrupted
    download leaves no partial file at ``path``. Returns ``path``."""

    def write(tmp):
        with urllib.request.urlopen(url, timeout=timeout) as r, open(tmp, "wb") as f:
            shutil.copyfileobj(r, f)

    return atomic_write(path, write)


def _convert_glb(path):
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    mesh = trimesh.load(path, force="mesh", process=False)  # flattens the scene with every node transform
    if mesh.visual.kind == "texture":
        mesh.visual = mesh.visual.to_color()  # palette texture sampled at the vertex UVs
    return mesh


def _convert_fbx(path):
    try:
        # imported here, not at the top: an optional dependency, for the file formats trimesh cannot read
        import assimp_py
    except ImportError as exc:
        raise RuntimeError("converting Quaternius .fbx files needs `pip install assimp-py`") from exc
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    flags = assimp_py.Process_Triangulate | assimp_py.Process_JoinIdenticalVertices | assimp_py.Process_SortByPType
    scene = assimp_py.ImportFile(str(path), flags)
    parts = []
    for m in scene.meshes:
        color = np.asarray(scene.materials[m.material_index].get("COLOR_DIFFUSE", [0.8, 0.8, 0.8, 1.0]))[:3]
        V, F = np.asarray(m.vertices, float), np.asarray(m.indices, np.int64).reshape(-1, 3)
        parts.append(
            trimesh.Trimesh(V, F, vertex_colors=np.tile(np.append(color, 1) * 255, (len(V), 1)), process=False)
        )
    return trimesh.util.concatenate(parts)


def convert(source, dest) -> Path:
    """Source model (.glb or .fbx) -> one welded, vertex-coloured triangle mesh in ``dest`` (.glb); returns its path.

    Every node's transform is applied; a .glb's palette texture becomes vertex colours, an .fbx's materials their
    diffuse colour (needs ``assimp-py``)."""
    mesh = _convert_fbx(source) if str(source).lower().endswith(".fbx") else _convert_glb(source)
    mesh.merge_vertices()
    return atomic_write(dest, lambda tmp: mesh.export(tmp, file_type="glb"))


def verify(path, row) -> str | None:
    """None if the mesh at ``path`` matches its manifest ``row`` (vertex count, face count, watertightness), else a
    sentence saying what differs (or why the file does not load)."""
    # imported here, not at the top: trimesh is slow to import, and loaded on first use
    import trimesh

    try:
        m = load_mesh(path)
    except InputError as exc:
        return str(exc)
    watertight = trimesh.Trimesh(m.V, m.F, process=False).is_watertight
    got = (len(m.V), len(m.F), watertight)
    want = (int(row["n_vertices"]), int(row["n_faces"]), row["watertight"] == "true")
    return None if got == want else f"{path}: (vertices, faces, watertight) = {got}, manifest says {want}"


def fetch(dest, base_url=DEFAULT_BASE_URL, categories=None, sources=None, keep_sources=False, progress=True):
    """Download, convert and verify the object set into ``dest``, with its ``manifest.csv``; a failing file is
    reported and the others still fetched.

    Args:
        dest: the folder to fill (then ``ATLASNET_DATA``); sources are downloaded to ``dest/_sources``.
        base_url: a server of ``<repo>/<commit>/<path>`` (default: raw.githubusercontent.com).
        categories: category names to fetch (default: all).
        sources: ``"kenney"`` and / or ``"quaternius"`` (the first word of the manifest's author; default: both).
        keep_sources: keep ``dest/_sources`` (the downloaded originals) afterwards.
        progress: show a progress bar.

    Returns:
        list[str]: one sentence per file that failed, empty when every file verified.
    """
    dest = Path(dest)
    with open(MANIFEST, newline="") as f:
        rows = [
            r
            for r in csv.DictReader(f)
            if (categories is None or r["category"] in categories)
            and (sources is None or r["author"].split()[0].lower() in sources)
        ]
    problems = []
    for row in tqdm(rows, desc="fetch objects", disable=not progress):
        raw = dest / "_sources" / row["source_repo"] / row["source_path"]
        out = dest / row["file"]
        try:
            if not raw.is_file():
                download(source_url(row, base_url), raw)
            convert(raw, out)
            problem = verify(out, row)
        except Exception as exc:  # report every failing file, keep going with the others
            problem = f"{row['file']}: {type(exc).__name__}: {exc}"
        if problem:
            problems.append(problem)
    with open(MANIFEST, newline="") as f:
        header, *lines = f.read().splitlines(keepends=True)
    wanted = {r["file"] for r in rows}
    kept = [line for line in lines if line.split(",", 1)[0] in wanted]
    atomic_write(dest / "manifest.csv", lambda tmp: Path(tmp).write_text(header + "".join(kept)))
    if not keep_sources:
        shutil.rmtree(dest / "_sources", ignore_errors=True)
    return problems


def main(argv=None):
    """``python -m atlasnet_lib.data.fetch`` (see the module docstring); returns the exit status, 1 if a file
    failed."""
    ap = argparse.ArgumentParser(description="Download, convert and verify the CC0 object set.")
    ap.add_argument("--dest", required=True, help="folder to create (becomes ATLASNET_DATA)")
    ap.add_argument("--base-url", default=DEFAULT_BASE_URL, help="mirror serving <repo>/<commit>/<path>")
    ap.add_argument("--categories", nargs="*", default=None)
    ap.add_argument("--sources", nargs="*", default=None, choices=["kenney", "quaternius"])
    ap.add_argument("--keep-sources", action="store_true", help="keep the downloaded originals in _sources/")
    args = ap.parse_args(argv)
    problems = fetch(args.dest, args.base_url, args.categories, args.sources, args.keep_sources)
    for p in problems:
        print("FAILED", p)
    print(f"{'verified' if not problems else f'{len(problems)} problem(s)'}; export ATLASNET_DATA={args.dest}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
