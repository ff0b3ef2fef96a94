"""Headless Chromium (the OS package) driven over the DevTools protocol on a pipe, for pages
the tests serve on 127.0.0.1.

``--remote-debugging-pipe`` makes Chromium read protocol messages from its fd 3 and write
replies to its fd 4, each a JSON object ended by a NUL byte: the browser listens on no port.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

#: What works here: no GPU, no sandbox (root in a container), nothing fetched from elsewhere;
#: the page renders with WebGL in software.
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--window-size=1600,1000", "--remote-debugging-pipe")


def chromium_path() -> str:
    """The Chromium binary; skips the test where there is none."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("needs Chromium from the OS packages (apt-get install chromium; .ci/run "
                    "installs it)")
    return path


class Browser:
    """One Chromium with one page; ``evaluate`` runs JavaScript in it."""

    def __init__(self):
        # the profile's crash reporter may still write as the browser ends: not the test's
        self._profile = tempfile.TemporaryDirectory(prefix="gearwatch-chromium-",
                                                    ignore_cleanup_errors=True)
        to_browser, self._send_fd = os.pipe()
        self._recv_fd, from_browser = os.pipe()
        # bash (dash takes one-digit fds only) gives the browser its fd 3 (what we send) and
        # fd 4 (what we read): no preexec_fn, which is unsafe in a process with threads
        self.process = subprocess.Popen(
            ["bash", "-c", f'exec "$0" "$@" 3<&{to_browser} 4>&{from_browser}',
             chromium_path(), *FLAGS, f"--user-data-dir={self._profile.name}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            pass_fds=(to_browser, from_browser))
        os.close(to_browser)
        os.close(from_browser)
        self._ids, self._buffer = itertools.count(1), b""
        targets = self.call("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        self._session = self.call("Target.attachToTarget", targetId=page["targetId"],
                                  flatten=True)["sessionId"]

    def call(self, method: str, timeout: float = 60.0, page: bool = False, **params) -> dict:
        """One DevTools command, to the browser or (``page``) to the page; its result (events
        in between are dropped)."""
        i = next(self._ids)
        message = {"id": i, "method": method, "params": params}
        if page:
            message["sessionId"] = self._session
        os.write(self._send_fd, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            while b"\0" not in self._buffer:
                assert time.monotonic() < deadline, f"no reply to {method} from Chromium"
                assert self.process.poll() is None, f"Chromium ended before {method}"
                self._buffer += os.read(self._recv_fd, 1 << 16)
            raw, _, self._buffer = self._buffer.partition(b"\0")
            reply = json.loads(raw)
            if reply.get("id") == i:
                assert "error" not in reply, reply["error"]
                return reply["result"]

    def open(self, url: str) -> None:
        self.call("Page.navigate", page=True, url=url)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression (promises awaited)."""
        result = self.call("Runtime.evaluate", page=True, expression=expression,
                           returnByValue=True, awaitPromise=True)
        assert "exceptionDetails" not in result, result["exceptionDetails"]
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout: float, until=bool):
        """Poll ``expression`` until ``until(value)`` holds (by default: it is truthy); its
        value."""
        deadline = time.monotonic() + timeout
        while not until(value := self.evaluate(expression)):
            assert time.monotonic() < deadline, f"timed out waiting for {expression}"
            time.sleep(0.2)
        return value

    def bytes(self, expression: str) -> bytes:
        """A ``Uint8Array`` the page computes, fetched as base64."""
        text = self.evaluate(f"(() => {{ const b = {expression}; let s = ''; "
                             "for (let i = 0; i < b.length; i += 8192) "
                             "s += String.fromCharCode(...b.subarray(i, i + 8192)); "
                             "return btoa(s); })()")
        return base64.b64decode(text)

    def screenshot(self, path: Path) -> Path:
        path.write_bytes(base64.b64decode(self.call("Page.captureScreenshot", page=True)["data"]))
        return path

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=10)
        except (AssertionError, OSError):
            self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(10)
        os.close(self._send_fd)
        os.close(self._recv_fd)
        self._profile.cleanup()

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
