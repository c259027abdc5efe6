"""Headless Chromium driven over its DevTools pipe (``--remote-debugging-pipe``: JSON
messages ending in a NUL byte on file descriptors 3 and 4), so a page can be measured
in real time (``requestAnimationFrame`` runs on the wall clock, unlike under
``--virtual-time-budget``). Used by the viewer test and ``bench/bench_view.py``.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time

NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")


def find_chromium():
    """The Chromium executable, or None."""
    for name in NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """One headless Chromium with one page; ``evaluate`` runs JavaScript in it.

    Examples
    --------
    >>> with Browser(find_chromium()) as b:            # doctest: +SKIP
    ...     b.open("file:///tmp/page.html")
    ...     b.evaluate("1 + 1")
    2
    """

    def __init__(self, binary: str, width: int = 1200, height: int = 900, timeout: float = 120.0):
        self.timeout = timeout
        self._profile = tempfile.mkdtemp(prefix="rigidseg-chromium-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def wire():  # the child's fd 3 reads our commands, its fd 4 writes the replies (kept open: pass_fds)
            os.dup2(to_child_r, 3)
            os.dup2(from_child_w, 4)

        self._proc = subprocess.Popen(
            [binary, "--headless", "--no-sandbox", "--hide-scrollbars", "--no-first-run",
             "--disable-dev-shm-usage", "--remote-debugging-pipe", f"--user-data-dir={self._profile}",
             f"--window-size={width},{height}", "about:blank"],
            preexec_fn=wire, pass_fds=(3, 4), stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
        os.close(to_child_r)
        os.close(from_child_w)
        self._buffer = b""
        self._next = 0
        self._session = None

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, method: str, params=None, session=None) -> dict:
        self._next += 1
        message = {"id": self._next, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._to_child, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        while True:
            while b"\0" not in self._buffer:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"Chromium did not answer {method} in {self.timeout} s")
                chunk = os.read(self._from_child, 1 << 16)
                if not chunk:
                    raise RuntimeError("Chromium closed its DevTools pipe")
                self._buffer += chunk
            raw, self._buffer = self._buffer.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._next:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def open(self, url: str) -> None:
        target = self._send("Target.createTarget", {"url": url})["targetId"]
        self._session = self._send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]

    def evaluate(self, expression: str):
        """The value of ``expression`` (a promise is awaited)."""
        result = self._send("Runtime.evaluate", {"expression": expression, "awaitPromise": True,
                                                 "returnByValue": True}, self._session)
        if "exceptionDetails" in result:
            raise RuntimeError(f"page error: {result['exceptionDetails'].get('exception', {}).get('description')}")
        return result["result"].get("value")

    def wait_ready(self) -> None:
        """Until the viewer sets ``data-rigidseg-status`` (or reports an error)."""
        deadline = time.monotonic() + self.timeout
        while True:  # the page's context replaces about:blank's once the navigation commits
            try:
                if self.evaluate("location.protocol") == "file:":
                    break
            except RuntimeError:
                pass
            if time.monotonic() > deadline:
                raise TimeoutError("the page did not load")
            time.sleep(0.05)
        self.evaluate("new Promise(done => { const check = () => { const b = document.body;"
                      " if (b && (b.getAttribute('data-rigidseg-status') === 'ready' ||"
                      " b.getAttribute('data-rigidseg-error'))) done(true); else setTimeout(check, 20); };"
                      " check(); })")

    def close(self) -> None:
        try:
            if self._proc.poll() is None:
                try:
                    self._send("Browser.close")
                except (RuntimeError, TimeoutError, OSError):
                    pass
                try:
                    self._proc.wait(10)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
        finally:
            for fd in (self._to_child, self._from_child):
                try:
                    os.close(fd)
                except OSError:
                    pass
            shutil.rmtree(self._profile, ignore_errors=True)


#: Plays the page by moving its frame slider once per animation frame for ``seconds``;
#: resolves to frames per second. The same for every viewer that has a #slider.
PLAY_FPS = """(seconds => new Promise(done => {
  const slider = document.getElementById('slider'), n = +slider.max + 1;
  let count = 0, start = 0;
  function step(t) {
    if (!start) start = t;
    if (t - start >= seconds * 1000) { done(count * 1000 / (t - start)); return; }
    slider.value = String((+slider.value + 1) % n);
    slider.dispatchEvent(new Event('input'));
    count++;
    requestAnimationFrame(step);
  }
  requestAnimationFrame(step);
}))(SECONDS)"""


def page_fps(binary: str, url: str, seconds: float = 4.0) -> float:
    """Frames per second of a viewer page played in headless Chromium (see PLAY_FPS)."""
    with Browser(binary) as browser:
        browser.open(url)
        browser.wait_ready()
        return float(browser.evaluate(PLAY_FPS.replace("SECONDS", repr(float(seconds)))))
