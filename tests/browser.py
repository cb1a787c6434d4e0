"""Load a page in real headless Chromium and report what a reader would see go wrong.

Talks the Chrome DevTools Protocol over ``--remote-debugging-pipe`` (file descriptors 3
and 4, NUL-separated JSON), so it needs nothing but the browser: Debian's ``chromium``
package (`.ci/run` installs it; locally ``apt-get install chromium``).
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

BROWSERS = ("chromium", "chromium-browser", "google-chrome")


def find_browser() -> str | None:
    """Path of a Chromium executable, or None."""
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


@dataclass
class PageLoad:
    """What happened while a page loaded."""

    console_errors: list[str] = field(default_factory=list)  # console.error/warn, exceptions, Log errors
    failed_requests: list[str] = field(default_factory=list)
    images: list[dict] = field(default_factory=list)  # {src, complete, width, height}
    title: str = ""
    text: str = ""


class _Pipe:
    def __init__(self, proc: subprocess.Popen, to_browser: int, from_browser: int):
        self.proc, self.w, self.r = proc, to_browser, from_browser
        self.buf = b""
        self.next_id = 0
        self.events: list[dict] = []

    def send(self, method: str, params: dict | None = None, session: str | None = None, timeout: float = 60) -> dict:
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        while True:
            m = self.read(timeout)
            if m.get("id") == self.next_id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def read(self, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                raise TimeoutError("no answer from the browser")
            ready, _, _ = select.select([self.r], [], [], left)
            if ready:
                chunk = os.read(self.r, 1 << 16)
                if not chunk:
                    raise RuntimeError("the browser closed the pipe")
                self.buf += chunk
        raw, self.buf = self.buf.split(b"\0", 1)
        return json.loads(raw)

    def wait_event(self, method: str, timeout: float = 60) -> dict:
        for i, m in enumerate(self.events):
            if m.get("method") == method:
                return self.events.pop(i)
        deadline = time.monotonic() + timeout
        while True:
            m = self.read(max(deadline - time.monotonic(), 0.01))
            if m.get("method") == method:
                return m
            self.events.append(m)


_IMAGES_JS = """JSON.stringify(Array.from(document.images).map(i => ({
  src: i.getAttribute('src'), complete: i.complete, width: i.naturalWidth, height: i.naturalHeight})))"""


@contextlib.contextmanager
def _browser_page(path: Path, browser: str, timeout: float):
    """Headless Chromium with ``path`` loaded: yields (pipe, session); closes the browser after."""
    r1, w1 = os.pipe()  # we write commands -> browser reads fd 3
    r2, w2 = os.pipe()  # browser writes fd 4 -> we read
    profile = tempfile.mkdtemp(prefix="refit-browser-")
    # software WebGL (SwiftShader through ANGLE) for the 3D views: a test page is trusted content; with
    # --disable-gpu the canvas is read back for software compositing and Chromium logs a "GPU stall"
    args = [browser, "--headless", "--no-sandbox", "--no-first-run", "--no-default-browser-check",
            "--disable-extensions", "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-quic", "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--window-size=1000,800",
            f"--user-data-dir={profile}", "--remote-debugging-pipe", "about:blank"]

    def child_fds():  # the protocol's fixed descriptors; copy high first so 3/4 cannot clobber them
        a, b = fcntl.fcntl(r1, fcntl.F_DUPFD, 10), fcntl.fcntl(w2, fcntl.F_DUPFD, 10)
        os.dup2(a, 3)
        os.dup2(b, 4)

    # pass_fds keeps 3 and 4 open past subprocess's close_fds (which runs after preexec_fn)
    proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            pass_fds=(3, 4), preexec_fn=child_fds)
    os.close(r1)
    os.close(w2)
    pipe = _Pipe(proc, w1, r2)
    try:
        target = pipe.send("Target.createTarget", {"url": "about:blank"}, timeout=timeout)["targetId"]
        session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            pipe.send(f"{domain}.enable", session=session)
        pipe.send("Page.navigate", {"url": path.resolve().as_uri()}, session=session)
        pipe.wait_event("Page.loadEventFired", timeout)
        yield pipe, session
        try:
            pipe.send("Browser.close", timeout=10)
        except (RuntimeError, TimeoutError):
            pass
    finally:
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        os.close(w1)
        os.close(r2)
        shutil.rmtree(profile, ignore_errors=True)


def _evaluate(pipe: _Pipe, session: str, expression: str):
    res = pipe.send("Runtime.evaluate", {"expression": expression, "returnByValue": True}, session=session)
    if "exceptionDetails" in res:
        raise RuntimeError(f"{expression}: {res['exceptionDetails'].get('text')}")
    return res["result"].get("value")


def _problems(pipe: _Pipe, out: PageLoad) -> None:
    """Move the console errors, exceptions, log errors and failed requests seen so far into ``out``."""
    for m in pipe.events:
        method, p = m.get("method"), m.get("params", {})
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "warning", "assert"):
            out.console_errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p["args"]))
        elif method == "Runtime.exceptionThrown":
            d = p["exceptionDetails"]
            out.console_errors.append(f"{d.get('text', 'exception')} {d.get('exception', {}).get('description', '')}")
        elif method == "Log.entryAdded" and p["entry"].get("level") in ("error", "warning"):
            out.console_errors.append(f"{p['entry'].get('source')}: {p['entry'].get('text')} {p['entry'].get('url', '')}")
        elif method == "Network.loadingFailed":
            out.failed_requests.append(f"{p.get('errorText')} ({p.get('requestId')})")
    pipe.events.clear()


def load_page(path: Path, browser: str, timeout: float = 90) -> PageLoad:
    """Open ``path`` (a local HTML file) in headless Chromium and collect errors and images."""
    out = PageLoad()
    with _browser_page(path, browser, timeout) as (pipe, session):
        out.images = json.loads(_evaluate(pipe, session, _IMAGES_JS))
        out.title = _evaluate(pipe, session, "document.title")
        out.text = _evaluate(pipe, session, "document.body.innerText")
        _problems(pipe, out)
    return out


@dataclass
class View3D:
    """A report page's 3D view, opened from one of its "3D" buttons."""

    page: PageLoad
    buttons: int = 0                  # visible "3D" buttons
    scripts_before: list[str] = field(default_factory=list)  # script srcs of the page before the click
    scripts_after: list[str] = field(default_factory=list)   # scripts the view added (its mesh payloads)
    states: list[str] = field(default_factory=list)          # the overlay's state after each step
    screenshots: list[bytes] = field(default_factory=list)   # PNG after each step


_SCRIPTS_JS = "JSON.stringify(Array.from(document.scripts).map(s => s.getAttribute('src')).filter(s => s))"
_STATE_JS = "(document.getElementById('v3d') || {dataset: {}}).dataset.state || ''"


def open_view3d(path: Path, browser: str, button: int = 0, keys: tuple[str, ...] = (), timeout: float = 90) -> View3D:
    """Load ``path``, click its ``button``-th "3D" button, wait until the view is drawn and take
    a screenshot; then press each of ``keys`` (e.g. "s": source / refit) and screenshot again."""
    out = View3D(PageLoad())
    with _browser_page(path, browser, timeout) as (pipe, session):
        out.buttons = _evaluate(pipe, session, "document.querySelectorAll('button.v3d-open:not([hidden])').length")
        out.scripts_before = json.loads(_evaluate(pipe, session, _SCRIPTS_JS))
        _evaluate(pipe, session, f"document.querySelectorAll('button.v3d-open')[{button}].click()")
        for key in ("", *keys):
            if key:
                _evaluate(pipe, session, f"document.dispatchEvent(new KeyboardEvent('keydown', {{key: '{key}'}}))")
            deadline = time.monotonic() + timeout
            state = ""
            while time.monotonic() < deadline:
                state = _evaluate(pipe, session, _STATE_JS)
                if state == "drawn" or state.startswith("error"):
                    break
                time.sleep(0.1)
            out.states.append(state)
            shot = pipe.send("Page.captureScreenshot", {"format": "png"}, session=session, timeout=timeout)
            out.screenshots.append(base64.b64decode(shot["data"]))
        out.scripts_after = [r for r in json.loads(_evaluate(pipe, session, _SCRIPTS_JS)) if r not in out.scripts_before]
        _problems(pipe, out.page)
    return out
