"""The annotate app's camera control: one tab's camera aimed at the whole goat beside the panel (until
the browser reports the aim back), turned to a named view, or brought closer to a landmark."""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

import numpy as np
import viser

from goatlab import tolerances as tol
from goatlab.ui.common import look_at_box

if TYPE_CHECKING:
    from goatlab.ui.annotate_view import AnnotatorView

AIM_TRIES = 5  # camera reports awaited for the browser to take the camera the app set
JUMP_ZOOM = 0.5  # a jump to a landmark brings the camera this much closer
# The control panel's width in pixels (viser's "medium" panel and its margin): the goat is framed in
# the part of the view left of it.
PANEL_PX = 340
# Where the camera looks from (model frame: +X toward the head, +Y the goat's left, +Z up). The
# first view is the goat's left side from in front and above: the head at the screen's left, away
# from the panel, and the nose (the first landmark) in sight.
OPEN_VIEW = (0.35, 1.0, 0.35)
VIEWS = {"Left": (0.0, 1.0, 0.12), "Right": (0.0, -1.0, 0.12), "Front": (1.0, 0.0, 0.12), "Top": (-0.15, 0.0, 1.0),
         "3/4": OPEN_VIEW}  # fmt: skip


def camera_known(camera: viser.CameraHandle) -> bool:
    """Whether the browser has reported its camera (viser's camera properties assert that it has)."""
    try:
        return camera.image_height > 0
    except AssertionError:
        return False


class CameraControl:
    """One tab's camera: framed on the open scan from a direction, aimed again until the browser
    reports the app's aim back (:attr:`aimed`), or brought closer to a point."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view
        self.ready = threading.Event()  # the browser has reported its camera
        self.framed = False
        # (position, look_at), metres, the camera was aimed at, until the browser reports it back; and
        # the camera's update time just after: a camera state of that time is the app's own, not a report.
        self._aim: tuple[np.ndarray, np.ndarray] | None = None
        self._aim_stamp = 0.0
        self._aim_direction, self._aim_tries = OPEN_VIEW, 0

    @property
    def camera(self) -> viser.CameraHandle:
        return self.view.client.camera

    def moved(self) -> None:
        """A camera report from the browser: frame the scan if not yet, or aim again at what the app
        aimed at until the browser shows it."""
        camera = self.camera
        if not self.ready.is_set():
            self.ready.set()
        with self.view.lock:
            if self.view.session is not None and not self.framed:
                self.frame()
            elif self._aim is not None and camera.update_timestamp != self._aim_stamp:
                # A report received since the app aimed (one received before, and read only now, holds
                # the app's own aim written over it: it tells nothing of the browser). A browser still
                # starting up may report its own camera after ours, and one that had not applied ours
                # yet reports its old one: aim again until it reports ours (a few times at most, so a
                # person moving it at once is not fought).
                position, look_at = self._aim
                aimed = (np.linalg.norm(np.asarray(camera.position) - position) < 1e-3
                         and np.linalg.norm(np.asarray(camera.look_at) - look_at) < 1e-3)  # fmt: skip
                self._aim_tries += 1
                if aimed or self._aim_tries > AIM_TRIES:
                    self._aim = None
                else:
                    self._aim_at(self._aim_direction)

    def frame(self, direction: tuple[float, float, float] = OPEN_VIEW) -> None:
        """Aim the camera at the whole goat from ``direction``, beside the panel."""
        with self.view.lock:
            self._aim_tries = 0
            self._aim_at(direction)

    def _aim_at(self, direction: tuple[float, float, float]) -> None:
        """:meth:`frame`'s aim, sent (again) unless the camera is there already."""
        camera = self.camera
        if camera_known(camera):  # it may have been reported before this view listened
            self.ready.set()
        if self.view.session is None or not self.ready.is_set():
            return
        v = self.view.session.scan.vertices
        stamp = camera.update_timestamp
        look_at_box(camera, v.min(0), v.max(0), direction, panel_px=PANEL_PX)
        self._aim_direction, self.framed = direction, True
        if camera.update_timestamp != stamp:  # sent: aimed once the browser reports it back
            self._aim = (np.array(camera.position, dtype=np.float64), np.array(camera.look_at, dtype=np.float64))
            self._aim_stamp = camera.update_timestamp
        elif self._aim is not None and stamp != self._aim_stamp:
            self._aim = None  # nothing to send: the browser's last report is this view already

    @property
    def aimed(self) -> bool:
        """Whether the browser shows the view the app last aimed the camera at: it has reported it
        back (or was moved by hand meanwhile). Until then a click's ray is the old view's."""
        return self.framed and self._aim is None

    def look_closer(self, position: np.ndarray) -> None:
        """Look at ``position`` (metres), from :data:`JUMP_ZOOM` of the distance the camera was."""
        camera = self.camera
        with self.view.lock:
            self._aim = None  # this view replaces one still being aimed: not aimed again
            eye, target = np.asarray(camera.position), np.asarray(camera.look_at)
            camera.look_at = tuple(position)
            camera.position = tuple(position + (eye - target) * JUMP_ZOOM)

    def eye(self) -> np.ndarray | None:
        """(3,) the camera's position, metres; None before the browser has reported its camera."""
        return np.asarray(self.camera.position, dtype=np.float64) if self.ready.is_set() else None

    def right(self) -> np.ndarray:
        """(3,) unit vector to the right of the view (+Y before the browser has reported its camera)."""
        if not self.ready.is_set():
            return np.array([0.0, 1.0, 0.0])
        camera = self.camera
        right = np.cross(np.asarray(camera.look_at) - np.asarray(camera.position), [0.0, 0.0, 1.0])
        norm = float(np.linalg.norm(right))
        return right / norm if norm > tol.DEGENERATE else np.array([0.0, 1.0, 0.0])
