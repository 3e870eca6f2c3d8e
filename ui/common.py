"""Pieces the viser apps share.

- :func:`start_server`: a viser server on 127.0.0.1 unless another host is asked for, with a warning
  then (the apps have no login: anyone who reaches the port can edit);
- :func:`report`: a message in the app's messages panel and a notification;
- :func:`guarded`: a callback wrapper that shows errors in the browser (a notification and the
  app's status panel) instead of losing them in the server's log;
- :func:`colored_mesh_glb`: a mesh with per-vertex colours (and transparency) for the scene.

The headless-chromium driver of the browser tests and screenshots is ``tests/browser.py``.
"""

from __future__ import annotations

import functools
import ipaddress
import logging
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import viser

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
SCAN_COLOR = (200, 190, 172)  # a scan without colours: the colour of a Saanen's coat in barn light


def is_loopback(host: str) -> bool:
    """Whether ``host`` is only reachable from this machine (127.x, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_port(host: str, port: int) -> None:
    """Refuse a port out of range or in use on ``host`` (viser itself would move to the next one).

    Raises:
        GoatlabInputError: naming the port and what to do.
    """
    if not 1 <= port <= 65535:
        raise GoatlabInputError(f"--port {port}: a port is a number from 1 to 65535")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will: a closed one's port is free
        try:
            s.bind((host, port))
        except OSError as e:
            raise GoatlabInputError(f"{host}:{port}: cannot serve there ({e.strerror}; another goatlab ui running? "
                                    "choose another with --port)") from None  # fmt: skip


def start_server(host: str = LOOPBACK, port: int = 8080, label: str | None = None) -> viser.ViserServer:
    """Start a viser server on exactly ``host:port``; warn on stderr when it is reachable from other machines.

    Raises:
        GoatlabInputError: the port is out of range or in use (viser would silently take the next).
    """
    check_port(host, port)
    if not is_loopback(host):
        print(f"warning: serving on {host}:{port}: anyone who can reach this machine on the network can open "
              "the app and change files (there is no login); use the default 127.0.0.1 unless you mean to "
              "share it on a trusted farm network", file=sys.stderr)  # fmt: skip
    server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
    if server.get_port() != port:  # taken between the check and the start
        server.stop()
        raise GoatlabInputError(f"{host}:{port}: in use (another goatlab ui running? choose another with --port)")
    return server


def serve_forever(server: viser.ViserServer) -> None:
    """Block until interrupted (Ctrl-C), then stop the server."""
    print(f"open http://{server.get_host()}:{server.get_port()} in a browser (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(3600.0)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()


def notify(target: viser.ClientHandle | viser.ViserServer, title: str, body: str, error: bool = False) -> None:
    """A notification in one client's browser (a ClientHandle) or in every connected one (the server)."""
    clients = list(target.get_clients().values()) if isinstance(target, viser.ViserServer) else [target]
    for client in clients:
        client.add_notification(title, body, color="red" if error else "green",
                                auto_close_seconds=None if error else 4.0)  # fmt: skip


def report(target: viser.ClientHandle | viser.ViserServer, messages: viser.GuiMarkdownHandle, message: str,
           error: bool = False) -> None:  # fmt: skip
    """Tell the user ``message``: in the app's ``messages`` panel (``**Error:** ...`` for an error) and
    as a notification (:func:`notify`: "Done", or a red "Not done" that stays until closed)."""
    messages.content = f"**Error:** {message}" if error else message
    notify(target, "Not done" if error else "Done", message, error=error)


def guarded(report: Callable[[str], None]) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a GUI callback so that its errors reach the user through ``report(message)``.

    A :class:`GoatlabInputError` is the user's problem (its one-line message is shown as it is);
    anything else is a bug, shown with its type and logged with the traceback.
    """

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            except GoatlabInputError as e:
                report(str(e))
            except Exception as e:  # a GUI must stay up; the traceback goes to the log
                log.exception("%s failed", fn.__name__)
                report(f"internal error ({type(e).__name__}: {e}); see the server's log")
            return None

        return wrapper

    return decorate


# Bone grey through orange to deep red: skinning weights on the rig.
HEAT_STOPS = np.array([[0.70, 0.68, 0.63], [0.99, 0.75, 0.30], [0.90, 0.25, 0.10], [0.55, 0.0, 0.10]])


def ramp_colors(values: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours of ``values`` (N,) in [0, 1] (clipped), linear between the RGB ``stops``
    (S, 3) in [0, 1], spaced evenly from 0 to 1."""
    x = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[:, None]
    return np.round(255 * ((1 - f) * stops[i] + f * stops[i + 1])).astype(np.uint8)


def heat_colors(values: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours of values in [0, 1]: bone grey at 0 through orange to deep red at 1."""
    return ramp_colors(values, HEAT_STOPS)


def colored_mesh_glb(
    vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray, alpha: float | np.ndarray | None = None
) -> bytes:
    """A binary glTF of a mesh with per-vertex colours, smooth normals, and optional transparency.

    Args:
        vertices: (N, 3) float, metres.
        faces: (F, 3) int.
        colors: (N, 3) uint8 sRGB (as scans and pictures store them).
        alpha: None for opaque; else the opacity (0-1), one for all or (N,) per vertex (an
            alpha-blended material).
    """
    import pygltflib

    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces), process=False)
    srgb = np.asarray(colors, np.float64) / 255.0
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)  # glTF colours are linear
    a = np.broadcast_to(1.0 if alpha is None else np.asarray(alpha, np.float64), (len(colors),))
    rgba = np.round(255 * np.clip(np.concatenate([linear, a[:, None]], axis=1), 0, 1)).astype(np.uint8)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=rgba)
    data = mesh.export(file_type="glb", include_normals=True)
    if alpha is None:
        return data
    gltf = pygltflib.GLTF2.load_from_bytes(data)
    gltf.materials = [pygltflib.Material(
        pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(metallicFactor=0.0, roughnessFactor=0.8),
        alphaMode=pygltflib.BLEND,
    )]  # fmt: skip
    for primitive in gltf.meshes[0].primitives:
        primitive.material = 0
    return b"".join(gltf.save_to_bytes())


def load_png(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 pixels of a PNG file."""
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def look_at_box(
    camera: viser.CameraHandle,
    lo: np.ndarray,
    hi: np.ndarray,
    direction: tuple[float, float, float] = (0.25, -1.0, 0.3),
    panel_px: int = 0,
) -> None:
    """Aim a client's camera at a box (corners ``lo``, ``hi``, metres) from ``direction``, +Z up.

    The distance fits the box's diagonal into the camera's vertical field of view, and, with
    ``panel_px`` > 0, into the width of the view left of a panel that wide (pixels) over its right
    side, where the box is then centred.
    """
    center = (np.asarray(lo, float) + np.asarray(hi, float)) / 2.0
    radius = float(np.linalg.norm(np.asarray(hi, float) - np.asarray(lo, float))) / 2.0
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    half = np.tan(float(camera.fov) / 2.0)  # half the view's height at distance 1
    shift = 0.0
    if panel_px > 0:
        width, height = camera.image_width, camera.image_height
        visible = max(width - panel_px, width / 3) / height  # the free part's width, in view heights
        half = min(half, half * visible)
        shift = panel_px / 2.0 / height * 2.0  # the free part's centre, right of it, in view heights
    distance = 1.1 * radius / half
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(-d, up)
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > tol.UNIT else np.array([0.0, 1.0, 0.0])
    offset = right * shift * distance * np.tan(float(camera.fov) / 2.0)
    camera.up_direction = tuple(up)
    camera.position = tuple(center + distance * d + offset)
    camera.look_at = tuple(center + offset)
