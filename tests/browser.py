"""The headless-chromium driver of the browser tests and the screenshot scripts (Debian's chromium,
WebGL in software, through playwright). Not part of the installed package: it needs a browser that a
farm laptop running goatlab does not."""

from __future__ import annotations

import contextlib
import io
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import viser

CHROMIUM = Path("/usr/bin/chromium")
LOOPBACK = "127.0.0.1"
# Playwright's own waits (a click, a selector): generous, as a loaded machine renders in software.
ACTION_TIMEOUT_MS = 120_000


def chromium_missing() -> str | None:
    """Why the browser driver cannot run here (None when it can)."""
    if not CHROMIUM.is_file():
        return f"{CHROMIUM} is not installed (Debian's chromium: apt-get install chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install playwright)"
    return None


def free_port() -> int:
    """A TCP port free on 127.0.0.1 just now."""
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


class Browser:
    """Headless chromium (Debian's, WebGL in software) driving a viser app through playwright.

    Use as a context manager; :meth:`open` loads the app and waits until viser's client connected.
    """

    def __init__(self, width: int = 1280, height: int = 800) -> None:
        self.viewport = {"width": width, "height": height}

    def __enter__(self) -> Browser:
        from playwright.sync_api import sync_playwright

        self._pw = sync_playwright().start()
        self.browser = self._pw.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=["--no-sandbox", "--disable-gpu"]
        )
        return self

    def __exit__(self, *exc: object) -> None:
        self.browser.close()
        self._pw.stop()

    def open(self, server: viser.ViserServer, timeout: float = 30.0, init_script: str | None = None
             ) -> tuple[Any, viser.ClientHandle]:  # fmt: skip
        """A new page on the app (``init_script``: JavaScript run in it before the app's); returns
        (playwright page, the viser client it became)."""
        before = set(server.get_clients())
        page = self.browser.new_page(viewport=self.viewport)
        if init_script is not None:
            page.add_init_script(init_script)
        page.set_default_timeout(ACTION_TIMEOUT_MS)
        page.goto(f"http://{server.get_host()}:{server.get_port()}")
        page.wait_for_selector("canvas", timeout=timeout * 1e3)
        client = wait_for(lambda: next((c for i, c in server.get_clients().items() if i not in before), None),
                          timeout, "the browser to connect")  # fmt: skip
        return page, client

    @staticmethod
    def dismiss_notifications(page: Any) -> None:
        """Close the notifications shown (viser's "software WebGL" one, the app's own)."""
        page.evaluate("document.querySelectorAll('.mantine-Notification-closeButton').forEach(b => b.click())")
        page.wait_for_timeout(600)  # the closing animation

    @staticmethod
    def canvas_pixels(page: Any) -> np.ndarray:
        """(H, W, 3) uint8 screenshot of the 3D view (the WebGL canvas)."""
        from PIL import Image

        png = page.locator("canvas").first.screenshot()
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def settle(self, page: Any, seconds: float = 2.0) -> None:
        """Close the notifications, then wait until the software renderer's frames stop changing
        (labels appear late: their font loads after the scene)."""
        time.sleep(seconds)
        self.dismiss_notifications(page)
        last = self.canvas_pixels(page)

        def still() -> bool:
            nonlocal last
            time.sleep(1.0)
            now = self.canvas_pixels(page)
            same, last = np.array_equal(now, last), now
            return same

        wait_for(still, 30, "the view to settle", every=0.0)

    @staticmethod
    def click_canvas(page: Any, u: float, v: float) -> None:
        """Click the 3D view at (u, v), fractions of its width and height from the top left."""
        box = page.locator("canvas").first.bounding_box()
        page.mouse.click(box["x"] + u * box["width"], box["y"] + v * box["height"])


class Served:
    """One test's viser server on a free port of 127.0.0.1, the pages it opened in ``browser`` (none
    without one), and what else to undo at its end: :meth:`close` (the fixtures' teardown, or the
    test itself when it checks what happens after) undoes them last first: the pages closed (a page
    left open would go on drawing in software, slowing what follows), then the server stopped."""

    def __init__(self, browser: Browser | None = None) -> None:
        from goatlab.ui.common import start_server

        self.browser = browser
        self._undo = contextlib.ExitStack()
        self.server = start_server(port=free_port())
        self._undo.callback(self.server.stop)

    def open(self, timeout: float = 30.0, init_script: str | None = None) -> tuple[Any, viser.ClientHandle]:
        """A new page on the server (:meth:`Browser.open`), closed at the end."""
        assert self.browser is not None, "a server without a browser opens no page"
        page, client = self.browser.open(self.server, timeout, init_script)
        self._undo.callback(page.close)
        return page, client

    def defer(self, undo: Callable[[], Any]) -> None:
        """Call ``undo()`` at the end, before what was deferred earlier (an app's thread to stop, ...)."""
        self._undo.callback(undo)

    def close(self) -> None:
        """Undo everything now (again: nothing more)."""
        self._undo.close()


def wait_for(probe: Callable[[], Any], timeout: float, what: str, every: float = 0.05) -> Any:
    """Poll ``probe()`` until it returns something truthy; raise TimeoutError naming ``what``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = probe()
        if value:
            return value
        time.sleep(every)
    raise TimeoutError(f"waited {timeout:.0f} s for {what}")


class CameraView:
    """A viser client's camera as the server knows it (three.js: vertical fov, the canvas's aspect):
    points (N, 3) metres to pixels (N, 2) of the canvas, and pixels to unit rays."""

    def __init__(self, client: viser.ClientHandle) -> None:
        c = client.camera
        self.eye, self.tan = np.asarray(c.position, float), np.tan(float(c.fov) / 2)
        forward = np.asarray(c.look_at, float) - self.eye
        self.forward = forward / np.linalg.norm(forward)
        right = np.cross(self.forward, np.asarray(c.up_direction, float))
        self.right = right / np.linalg.norm(right)
        self.up = np.cross(self.right, self.forward)
        self.w, self.h = c.image_width, c.image_height

    def pixels(self, points: np.ndarray) -> np.ndarray:
        rel = np.atleast_2d(points) - self.eye
        z = rel @ self.forward
        x = (rel @ self.right) / (z * self.tan * self.w / self.h)
        y = (rel @ self.up) / (z * self.tan)
        return np.stack([(x + 1) / 2 * self.w, (1 - y) / 2 * self.h], axis=1)

    def ray(self, u: float, v: float) -> np.ndarray:
        x, y = (2 * u / self.w - 1) * self.tan * self.w / self.h, (1 - 2 * v / self.h) * self.tan
        d = self.forward + x * self.right + y * self.up
        return d / np.linalg.norm(d)


class SentLog:
    """What the server sends one viser client from now on: (message type, node name, bytes) of each
    message. Instrumentation for tests and benchmarks: viser has no public hook for it."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.log: list[tuple[str, str, int]] = []
        connection = client._websock_connection
        send = connection.queue_message

        def record(message: Any) -> None:
            buffers: list[memoryview] = []
            fields = message.as_serializable_dict(buffers)  # about the bytes on the wire: arrays and the rest
            size = sum(b.nbytes for b in buffers) + len(repr(fields))
            self.log.append((type(message).__name__, str(getattr(message, "name", "")), size))
            send(message)

        connection.queue_message = record
