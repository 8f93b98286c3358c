"""The download command, run against a local HTTP server on 127.0.0.1 serving a copy of the sources."""

import csv
import functools
import http.server
import secrets
import shutil
import threading
import urllib.error
import urllib.request

import pytest

from atlasnet_lib.data import fetch
from atlasnet_lib.data.paths import data_root


@pytest.fixture
def data_mirror(tmp_path):
    """Serve <repo>/<commit>/<path> for the Kenney rows of two categories. Kenney's sources are .glb; the
    shared copy is what converting them gives, and converting it again must give the same mesh."""
    rows = [
        r
        for r in csv.DictReader(open(fetch.MANIFEST))
        if r["author"].startswith("Kenney") and r["category"] in ("display", "loudspeaker")
    ]
    # Loopback only, behind a random token in the path (requests without it get 404), stopped by this fixture.
    token = secrets.token_hex(16)
    root = tmp_path / "www"
    site = root / token
    for r in rows:
        dest = site / r["source_repo"] / fetch.COMMITS[r["source_repo"]] / r["source_path"]
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(data_root() / r["file"], dest)
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(root))
    handler.log_message = lambda *a: None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}"
    try:
        first = f"{rows[0]['source_repo']}/{fetch.COMMITS[rows[0]['source_repo']]}/{rows[0]['source_path']}"
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(f"{base}/{first}", timeout=10)  # no token, no file
        yield f"{base}/{token}", rows, site
    finally:
        server.shutdown()
        server.server_close()


def test_fetch_downloads_converts_and_verifies_against_the_manifest(tmp_path, data_mirror):
    url, rows, _ = data_mirror
    assert len(rows) == 5
    dest = tmp_path / "objects"
    code = fetch.main(
        ["--dest", str(dest), "--base-url", url, "--categories", "display", "loudspeaker", "--sources", "kenney"]
    )
    assert code == 0
    assert sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*.glb")) == sorted(r["file"] for r in rows)
    assert data_root(dest) == dest  # the result is a valid ATLASNET_DATA root
    assert not (dest / "_sources").exists()


def test_fetch_reports_a_corrupted_or_missing_download(tmp_path, data_mirror, capsys):
    url, rows, site = data_mirror
    (site / rows[0]["source_repo"] / fetch.COMMITS[rows[0]["source_repo"]] / rows[0]["source_path"]).write_bytes(b"xx")
    (site / rows[1]["source_repo"] / fetch.COMMITS[rows[1]["source_repo"]] / rows[1]["source_path"]).unlink()
    code = fetch.main(
        [
            "--dest",
            str(tmp_path / "o"),
            "--base-url",
            url,
            "--categories",
            "display",
            "loudspeaker",
            "--sources",
            "kenney",
        ]
    )
    out = capsys.readouterr().out
    assert code == 1 and "2 problem(s)" in out and rows[0]["file"] in out and "HTTPError" in out
