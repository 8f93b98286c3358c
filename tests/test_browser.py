"""End to end, as a reader would: every notebook with widgets, run in a real JupyterLab in Debian's Chromium.

JupyterLab is started on 127.0.0.1, on a free port, with a random token and throw-away config, data, runtime,
settings and workspace folders (autosave off, so the committed notebooks are never written; checked). Chromium
(``/usr/bin/chromium``, Debian's package: ``run.sh`` installs it; never ``playwright install``) is driven by
Playwright from PyPI. Every request that does not go to loopback is blocked and recorded, and the test fails if
there was one. For each notebook: run all cells, wait for every 3D canvas, then for every viewer move its control
(drag the slider handle, or click another toggle button), and check that

- the kernel answered: the echo label under the control reads ``"<description> = <new readout>: ..."``, which the
  kernel writes only after it recomputed and sent the new shapes;
- the canvas pixels changed;
- no cell has an error output and no page error was raised.

Screenshots (each viewer before and after, the whole page) go to ``out/test-artifacts/browser/<notebook>/`` (or
``$ATLASNET_ARTIFACTS/browser``). The deliberately broken notebooks in ``tests/browser/`` (a callback that does
nothing; one that echoes but never redraws) must make the same check fail. The server and its kernels are stopped
by their PIDs.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.checkout, pytest.mark.slow]  # the notebooks and JupyterLab of the clone

REPO = Path(__file__).resolve().parents[1]
BROKEN = sorted((REPO / "tests" / "browser").glob("broken_*.ipynb"))
ARTIFACTS = Path(os.environ.get("ATLASNET_ARTIFACTS", REPO / "out" / "test-artifacts")) / "browser"
CHROMIUM = os.environ.get("ATLASNET_CHROMIUM", "/usr/bin/chromium")
# As root in a closed network: no sandbox, no GPU (SwiftShader's WebGL instead), no background connections.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-domain-reliability",
    "--no-pings",
    "--disable-features=Translate,OptimizationHints,MediaRouter",
]
RUN_TIMEOUT = float(os.environ.get("ATLASNET_BROWSER_RUN_TIMEOUT", "900"))  # all cells of one notebook, seconds
ECHO_TIMEOUT = 45.0  # from releasing the slider to the kernel's echo in the page
CANVAS_TIMEOUT = 20.0  # from the echo to changed pixels
LOOPBACK = re.compile(r"^(127\.\d+\.\d+\.\d+|localhost|\[?::1\]?)$")
WIDGET_IMPORT = re.compile(
    r"^\s*(import ipywidgets|from ipywidgets|from atlasnet_lib import .*\bviewer\b|"
    r"import atlasnet_lib\.viewer|from atlasnet_lib\.viewer)",
    re.M,
)


def widget_notebooks() -> list[Path]:
    """The notebooks of the sequence whose code uses widgets."""
    found = []
    for path in sorted((REPO / "notebooks").glob("*.ipynb")):
        cells = json.loads(path.read_text())["cells"]
        if any(c["cell_type"] == "code" and WIDGET_IMPORT.search("".join(c["source"])) for c in cells):
            found.append(path)
    return found


class CheckFailed(AssertionError):
    """The notebook did not behave as a reader must see it behave."""


# --------------------------------------------------------------------------------------------------- the server


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _descendants(pid: int) -> list[int]:
    """PIDs of all processes under ``pid`` (from /proc), children first found first."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] != "Z"
    except OSError:
        return False


def _write_settings(settings: Path):
    """JupyterLab user settings for the throw-away settings folder: no autosave (the committed notebooks stay as
    they are), every cell in the DOM (no windowing), no news or update checks."""
    values = {
        "@jupyterlab/docmanager-extension/plugin": {"autosave": False},
        "@jupyterlab/notebook-extension/tracker": {"windowingMode": "none"},
        "@jupyterlab/apputils-extension/notification": {"fetchNews": "false", "checkForUpdates": False},
    }
    for name, value in values.items():
        path = settings / f"{name}.jupyterlab-settings"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(value))


class LabServer:
    def __init__(self, root: Path, scratch: Path):
        self.token = secrets.token_hex(24)
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        dirs = {k: scratch / k for k in ("config", "data", "runtime", "settings", "workspaces")}
        for d in dirs.values():
            d.mkdir(parents=True)
        _write_settings(dirs["settings"])
        env = dict(
            os.environ,
            JUPYTER_CONFIG_DIR=str(dirs["config"]),
            JUPYTER_DATA_DIR=str(dirs["data"]),
            JUPYTER_RUNTIME_DIR=str(dirs["runtime"]),
            JUPYTERLAB_SETTINGS_DIR=str(dirs["settings"]),
            JUPYTERLAB_WORKSPACES_DIR=str(dirs["workspaces"]),
            ATLASNET_QUICK="1",
            JUPYTER_PLATFORM_DIRS="1",
            PYDEVD_DISABLE_FILE_VALIDATION="1",
        )
        self.log_path = scratch / "jupyterlab.log"
        self._log = open(self.log_path, "w")
        cmd = [
            sys.executable,
            "-m",
            "jupyterlab",
            "--no-browser",
            "--allow-root",
            "--ServerApp.ip=127.0.0.1",
            f"--ServerApp.port={self.port}",
            "--ServerApp.port_retries=0",
            f"--IdentityProvider.token={self.token}",
            f"--ServerApp.root_dir={root}",
            "--LabApp.expose_app_in_browser=True",
            "--LabApp.news_url=",
            "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
        ]
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT, cwd=root)
        deadline = time.monotonic() + 120
        while True:
            if self.proc.poll() is not None:
                log = self.log_path.read_text()[-3000:]
                raise RuntimeError(f"JupyterLab exited with {self.proc.returncode}:\n{log}")
            try:
                self.api("GET", "/api/status")
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise RuntimeError(
                        f"JupyterLab did not answer in 120 s:\n{self.log_path.read_text()[-3000:]}"
                    ) from None
                time.sleep(0.5)

    def api(self, method: str, path: str):
        req = urllib.request.Request(self.base + path, method=method, headers={"Authorization": f"token {self.token}"})
        with urllib.request.urlopen(req, timeout=10) as r:
            body = r.read()
        return json.loads(body) if body else None

    def url(self, path: str) -> str:
        """The notebook in a workspace of its own, reset: only this notebook is open (JupyterLab would otherwise
        restore, and start kernels for, every notebook opened before)."""
        workspace = "t" + hashlib.sha256(path.encode()).hexdigest()[:12]
        return f"{self.base}/lab/workspaces/{workspace}/tree/{urllib.parse.quote(path)}?reset&token={self.token}"

    def shutdown_kernels(self):
        """End every session and kernel (a clean kernel for the next notebook)."""
        for session in self.api("GET", "/api/sessions"):
            self.api("DELETE", f"/api/sessions/{session['id']}")
        for k in self.api("GET", "/api/kernels"):
            self.api("DELETE", f"/api/kernels/{k['id']}")

    def stop(self):
        """Shut the kernels down through the API, then end the server and anything left under it by PID."""
        pids = [self.proc.pid] + _descendants(self.proc.pid)
        try:
            self.shutdown_kernels()
        except OSError:
            pass
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGTERM)
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        if self.proc.poll() is None:
            self.proc.wait(timeout=10)
        self._log.close()
        self.leftover = [p for p in pids if _alive(p)]


# --------------------------------------------------------------------------------------------------- the browser


class Browser:
    """One Chromium for the session; a fresh context (and page) per notebook, with every non-loopback request
    blocked and recorded."""

    def __init__(self):
        from playwright.sync_api import sync_playwright

        self._pw = sync_playwright().start()
        self.browser = self._pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)

    def page(self):
        ctx = self.browser.new_context(viewport={"width": 1400, "height": 1000}, service_workers="block")
        ctx.blocked, ctx.page_errors, ctx.console_errors = [], [], []

        def route(r):
            url = r.request.url
            scheme, host = urllib.parse.urlsplit(url).scheme, urllib.parse.urlsplit(url).hostname or ""
            if scheme in ("data", "blob") or (scheme in ("http", "https", "ws", "wss") and LOOPBACK.match(host)):
                r.continue_()
            else:
                ctx.blocked.append(url)
                r.abort()

        ctx.route("**/*", route)
        page = ctx.new_page()

        def websocket(ws):
            host = urllib.parse.urlsplit(ws.url).hostname or ""
            if not LOOPBACK.match(host):
                ctx.blocked.append(ws.url)

        page.on("websocket", websocket)
        page.on("pageerror", lambda e: ctx.page_errors.append(str(e)))
        page.on("console", lambda m: ctx.console_errors.append(m.text) if m.type == "error" else None)
        return ctx, page

    def close(self):
        self.browser.close()
        self._pw.stop()


# --------------------------------------------------------------------------------------------------- the check

# The notebook panel of `path` (found by its path, not by focus), in page scripts that take `path` as argument.
PANEL = """const panel = (path) => {
  if (!window.jupyterapp) return null;
  for (const w of window.jupyterapp.shell.widgets('main')) if (w.context && w.context.path === path) return w;
  return null;
};"""
KERNEL_IDLE = f"""(path) => {{ {PANEL}
  const nb = panel(path);
  return !!(nb && nb.sessionContext.session && nb.sessionContext.session.kernel &&
            nb.sessionContext.session.kernel.status === 'idle' && nb.content.widgets.length > 0);
}}"""
RUN_ALL = f"""(path) => {{ {PANEL}
  const nb = panel(path);
  window.jupyterapp.shell.activateById(nb.id);
  return window.jupyterapp.commands.execute('notebook:run-all-cells');
}}"""
# All code cells executed (or one failed: run-all stops there), the kernel idle, nothing queued.
RUN_DONE = f"""(path) => {{ {PANEL}
  const nb = panel(path); const k = nb.sessionContext.session && nb.sessionContext.session.kernel;
  if (!k || k.status !== 'idle') return false;
  if ([...nb.node.querySelectorAll('.jp-InputPrompt')].some(p => p.textContent.includes('*'))) return false;
  const code = nb.content.widgets.filter(c => c.model.type === 'code');
  const failed = code.some(c => c.model.outputs.toJSON().some(o => o.output_type === 'error'));
  return failed || code.every(c => c.model.executionCount !== null);
}}"""
OUTPUTS = f"""(path) => {{ {PANEL}
  return panel(path).content.widgets.filter(c => c.model.type === 'code').map((c, i) => ({{
    index: i, count: c.model.executionCount, outputs: c.model.outputs.toJSON().map(o => ({{
      type: o.output_type, name: o.name || null, ename: o.ename || null,
      text: (o.text ? [].concat(o.text).join('') : (o.evalue || '')).slice(0, 2000)}}))}}));
}}"""


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def changed_fraction(a: bytes, b: bytes) -> float:
    """Fraction of pixels whose colour moved by more than 24 (of 255) in some channel."""
    pa, pb = _pixels(a), _pixels(b)
    if pa.shape != pb.shape:
        return 1.0
    return float((np.abs(pa - pb).max(-1) > 24).mean())


def _drawn(png: bytes) -> float:
    """Fraction of pixels that are not the (white) background."""
    return float((_pixels(png).min(-1) < 235).mean())


def _wait(predicate, timeout: float, interval: float = 0.25):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(interval)


def move_control(page, box) -> str:
    """Move the viewer's control as a person would; returns what was done."""
    slider = box.locator(".atlas-control.widget-slider")
    if slider.count():
        handle = slider.locator(".noUi-handle").first
        track = slider.locator(".noUi-base").first
        handle.scroll_into_view_if_needed()
        h, t = handle.bounding_box(), track.bounding_box()
        frac = (h["x"] + h["width"] / 2 - t["x"]) / t["width"]
        target = 0.75 if frac < 0.5 else 0.25
        y = h["y"] + h["height"] / 2
        x0, x1 = h["x"] + h["width"] / 2, t["x"] + target * t["width"]
        page.mouse.move(x0, y)
        page.mouse.down()
        for step in range(1, 11):  # a drag in small moves, as a hand does
            page.mouse.move(x0 + (x1 - x0) * step / 10, y)
        page.mouse.up()
        return f"dragged the slider from {frac:.2f} to {target:.2f} of its track"
    toggles = box.locator(".atlas-control .widget-toggle-button")
    if toggles.count():
        for i in range(toggles.count()):
            button = toggles.nth(i)
            if "mod-active" not in (button.get_attribute("class") or ""):
                label = button.inner_text()
                button.click()
                return f"clicked the toggle button {label!r}"
    raise CheckFailed("a viewer has no slider or toggle buttons with the class atlas-control")


def readout(box) -> str:
    slider = box.locator(".atlas-control.widget-slider")
    if slider.count():
        return slider.locator(".widget-readout").first.inner_text().strip()
    return box.locator(".atlas-control .widget-toggle-button.mod-active").first.inner_text().strip()


def exercise(lab: LabServer, browser: Browser, notebook: Path, shots: Path) -> dict:
    """Open ``notebook`` in JupyterLab, run all cells, move every viewer's control and check the round trip;
    raises :class:`CheckFailed` with what went wrong. Returns a report."""
    if shots.exists():
        shutil.rmtree(shots)
    shots.mkdir(parents=True)
    ctx, page = browser.page()
    report = {"notebook": str(notebook.relative_to(REPO)), "viewers": []}
    try:
        path = str(notebook.relative_to(REPO))
        page.goto(lab.url(path))
        page.wait_for_function(KERNEL_IDLE, arg=path, timeout=120_000)
        open_panels = page.evaluate(
            "() => [...window.jupyterapp.shell.widgets('main')].filter(w => w.context).map(w => w.context.path)"
        )
        if len(open_panels) != 1:
            raise CheckFailed(f"{notebook.name}: expected only this notebook open, found {open_panels}")
        t0 = time.monotonic()
        page.evaluate(RUN_ALL, path)
        page.wait_for_function(RUN_DONE, arg=path, timeout=RUN_TIMEOUT * 1000, polling=500)
        report["run_seconds"] = round(time.monotonic() - t0, 1)
        cells = page.evaluate(OUTPUTS, path)
        errors = [
            f"cell {c['index']}: {o['ename']}: {o['text'][:300]}"
            for c in cells
            for o in c["outputs"]
            if o["type"] == "error"
        ]
        stderr = [
            f"cell {c['index']}: {o['text'][:300]}"
            for c in cells
            for o in c["outputs"]
            if o["type"] == "stream" and o["name"] == "stderr"
        ]
        if errors or stderr:
            page.screenshot(path=str(shots / "page_error.png"), full_page=True)
            raise CheckFailed(f"{notebook.name}: error output in the browser: {errors + stderr}")
        unexecuted = [c["index"] for c in cells if c["count"] is None]
        if unexecuted:
            raise CheckFailed(f"{notebook.name}: code cells {unexecuted} did not run")

        boxes = page.locator(".atlas-viewer")
        n = boxes.count()
        if n == 0:
            raise CheckFailed(f"{notebook.name} uses widgets but shows no atlas viewer (.atlas-viewer)")
        for i in range(n):
            box = boxes.nth(i)
            box.scroll_into_view_if_needed()
            target = box.locator(".k3d-target").first
            canvas = target.locator("canvas").first
            canvas.wait_for(state="visible", timeout=60_000)
            # The first frame: wait until the canvas shows something other than background.
            before = _wait(lambda: (lambda png: png if _drawn(png) > 0.005 else None)(target.screenshot()), 30.0)
            if not before:
                target.screenshot(path=str(shots / f"{i}_blank.png"))
                raise CheckFailed(f"{notebook.name}, viewer {i}: the 3D canvas stayed blank")
            (shots / f"{i}_before.png").write_bytes(before)
            box.screenshot(path=str(shots / f"{i}_viewer_before.png"))
            echo = box.locator(".atlas-echo").first
            echo_before, readout_before = echo.inner_text().strip(), readout(box)
            action = move_control(page, box)
            new = readout(box)
            entry = {"viewer": i, "action": action, "readout": [readout_before, new], "echo_before": echo_before}
            report["viewers"].append(entry)
            if new == readout_before:
                raise CheckFailed(f"{notebook.name}, viewer {i}: the control did not move ({action}, readout {new!r})")
            prefix = f"= {new}:"
            ok = _wait(
                lambda: prefix in echo.inner_text() and "atlas-error" not in (echo.get_attribute("class") or ""),
                ECHO_TIMEOUT,
            )
            entry["echo_after"] = echo.inner_text().strip()
            if not ok:
                box.screenshot(path=str(shots / f"{i}_viewer_no_echo.png"))
                raise CheckFailed(
                    f"{notebook.name}, viewer {i}: no kernel round trip within {ECHO_TIMEOUT:.0f} s "
                    f"after {action}: the echo reads {entry['echo_after']!r}, expected it to contain "
                    f"{prefix!r}"
                )
            after = _wait(
                lambda: (lambda png: png if changed_fraction(before, png) > 0.002 else None)(target.screenshot()),
                CANVAS_TIMEOUT,
                interval=0.5,
            )
            last = after or target.screenshot()
            (shots / f"{i}_after.png").write_bytes(last)
            box.screenshot(path=str(shots / f"{i}_viewer_after.png"))
            entry["changed_pixels"] = round(changed_fraction(before, last), 4)
            if not after:
                raise CheckFailed(
                    f"{notebook.name}, viewer {i}: the echo changed but the canvas did not "
                    f"({entry['changed_pixels']:.2%} of its pixels moved) after {action}"
                )
        page.screenshot(path=str(shots / "page.png"), full_page=True)
        if ctx.page_errors:
            raise CheckFailed(f"{notebook.name}: errors in the page: {ctx.page_errors[:5]}")
        return report
    finally:
        report["blocked_requests"] = list(ctx.blocked)
        report["console_errors"] = list(ctx.console_errors)
        (shots / "report.json").write_text(json.dumps(report, indent=1))
        ctx.close()
        # A clean kernel for the next notebook (run all cells again starts from the same state).
        lab.shutdown_kernels()


# --------------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def chromium():
    if not Path(CHROMIUM).exists():
        message = (
            f"{CHROMIUM} not found: Debian's chromium is needed (bash run.sh test installs it as root; "
            "or apt-get install chromium)"
        )
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    pytest.importorskip("playwright.sync_api")
    browser = Browser()
    yield browser
    browser.close()


@pytest.fixture(scope="module")
def lab(tmp_path_factory, data_caches, chromium):
    server = LabServer(REPO, tmp_path_factory.mktemp("jupyterlab"))
    yield server
    server.stop()
    assert not server.leftover, f"processes left after stopping JupyterLab: {server.leftover}"


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --------------------------------------------------------------------------------------------------- tests


def test_the_sequence_has_widget_notebooks():
    names = [p.name for p in widget_notebooks()]
    assert "07_explore.ipynb" in names, names


@pytest.mark.parametrize("notebook", widget_notebooks(), ids=lambda p: p.stem)
def test_notebook_widgets_in_chromium(lab, chromium, notebook):
    digest = _digest(notebook)
    report = exercise(lab, chromium, notebook, ARTIFACTS / notebook.stem)
    assert not report["blocked_requests"], f"requests that left loopback: {report['blocked_requests']}"
    assert report["viewers"], report
    assert _digest(notebook) == digest, f"{notebook.name} was modified by the browser run"
    print(json.dumps(report, indent=1))


@pytest.mark.parametrize("notebook", BROKEN, ids=lambda p: p.stem)
def test_a_broken_control_fails_the_check(lab, chromium, notebook):
    with pytest.raises(CheckFailed) as failure:
        exercise(lab, chromium, notebook, ARTIFACTS / notebook.stem)
    expected = {"broken_noop_callback": "no kernel round trip", "broken_echo_only": "the canvas did not"}[notebook.stem]
    assert expected in str(failure.value), failure.value
