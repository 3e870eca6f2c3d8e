"""One browser tab of the annotate app: its :class:`goatlab.annotate.AnnotationSession` and the parts
that show and change it (panel, camera, scene, who is annotating, scans, edits, proposals, files)."""

from __future__ import annotations

import contextlib
import dataclasses
import threading
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np
import viser

from goatlab.annotate.dataset import ScanStatus
from goatlab.annotate.session import AnnotationSession
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import Landmark
from goatlab.ui.annotate_camera import OPEN_VIEW, CameraControl
from goatlab.ui.annotate_edits import Assist, Editing, FilesAndReview
from goatlab.ui.annotate_panel import AnnotatePanel
from goatlab.ui.annotate_scans import Question, ScanNavigation, WhoIsAnnotating
from goatlab.ui.annotate_scene import MarkerDrawing, ScanDrawing
from goatlab.ui.common import guarded, notify, report

if TYPE_CHECKING:
    from goatlab.ui.annotate import AnnotateApp

Snapshot = tuple[dict[str, Landmark], dict[str, np.ndarray]]


def _same(a: Landmark | np.ndarray, b: Landmark | np.ndarray) -> bool:
    """Whether two landmarks (or two proposals) are equal, field by field."""
    if isinstance(a, np.ndarray):
        return bool(np.array_equal(a, b))
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if x is None or y is None or not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


class AnnotatorView:
    """One browser tab: its GUI, its scene, its :class:`AnnotationSession`.

    Each change redraws only what it changed: the markers, names and table rows of the landmarks
    it concerned (and of the current landmark before and after), never the whole scene or panel.
    """

    def __init__(self, app: AnnotateApp, client: viser.ClientHandle) -> None:
        self.app, self.client = app, client
        self.session: AnnotationSession | None = None
        self.statuses: list[ScanStatus] = []
        self.lock = threading.RLock()
        self.syncing = False  # the app sets a widget: its callback does nothing
        self.highlighted: str | None = None  # the landmark drawn as current
        self.safe = guarded(self.error)
        self.camera = CameraControl(self)
        self.drawing = ScanDrawing(self)
        self.markers = MarkerDrawing(self)
        self.who = WhoIsAnnotating(self)
        self.scans = ScanNavigation(self)
        self.edits = Editing(self)
        self.assisted = Assist(self)
        self.files = FilesAndReview(self)
        self.gui = AnnotatePanel(self)
        client.scene.on_click()(self.safe(lambda event: self.edits.click(event.ray_origin, event.ray_direction)))
        client.camera.on_update(self.safe(lambda _: self._camera_moved()))

    # ---- reporting ------------------------------------------------------------------------------

    def error(self, message: str) -> None:
        """Show an error: a red notification and the messages panel, and the window asking who is
        annotating while it is open (nothing was changed)."""
        if self.who.question is not None:
            self.who.question.note.content = f"**{message}**"
        report(self.client, self.gui.messages, message, error=True)

    def info(self, message: str) -> None:
        report(self.client, self.gui.messages, message)

    # ---- who, and which scan --------------------------------------------------------------------

    def start(self) -> None:
        """Open the annotator's scan, or ask who is annotating first (:meth:`WhoIsAnnotating.start`)."""
        self.who.start()

    @property
    def annotator(self) -> str:
        return self.gui.annotator.value or self.app.annotator

    @property
    def owner(self) -> str | None:
        """Whose set is annotated: the annotator's own (``--own-sets``), else the scan's main set (None)."""
        return self.annotator if self.app.own_sets else None

    @property
    def _question(self) -> Question | None:
        return self.who.question

    @property
    def aimed(self) -> bool:
        """Whether the browser shows the view the app last aimed the camera at (:attr:`CameraControl.aimed`)."""
        return self.camera.aimed

    def close(self) -> None:
        self.scans.close()

    # ---- what the panel's buttons do, by name (scripts and tests) -------------------------------

    def frame(self, direction: tuple[float, float, float] = OPEN_VIEW) -> None:
        self.camera.frame(direction)

    def show_proposals(self, on: bool) -> None:
        self.assisted.show_proposals(on)

    def show_other(self) -> None:
        self.files.show_other()

    def _list_others(self) -> None:
        self.files.list_others()

    # ---- changes and redraws --------------------------------------------------------------------

    def need_session(self) -> AnnotationSession:
        if self.session is None:
            raise GoatlabInputError("open a scan first")
        return self.session

    def snapshot(self) -> Snapshot:
        session = self.need_session()
        return {lm.name: lm for lm in session.landmark_set()}, dict(session.proposals)

    def changed(self, before: Snapshot) -> set[str]:
        """The landmarks whose state or proposal differ from ``before`` (a :meth:`snapshot`)."""
        after = self.snapshot()
        changed = set()
        for old, new in zip(before, after):
            for name in old.keys() | new.keys():
                a, b = old.get(name), new.get(name)
                if a is None or b is None or not _same(a, b):
                    changed.add(name)
        return changed

    def refresh(self, changed: Iterable[str], at_once: bool = True) -> None:
        """Redraw the landmarks in ``changed`` and the current one (before and after), then the texts.

        ``at_once``: the markers, names and rows go out in one message (``client.atomic()``). Not
        right after the scan was drawn: batched with it, the browser draws the scan otherwise (some
        of its holes differ in the screenshots), so a scan opened sends its markers as before.
        """
        session = self.session
        current = session.current
        with self.client.atomic() if at_once else contextlib.nullcontext():
            for name in (set(changed) | {self.highlighted, current}) - {None}:
                self.markers.show(name)
        self.client.flush()  # the markers go out at once; the texts and the next picture follow
        finished = self.highlighted is not None and current is None and session.decided == session.total
        self.highlighted = current
        self.gui.show_texts()
        if finished:
            notify(self.client, "Scan done", "All 32 landmarks are annotated: Next unfinished scan opens the next one.")

    def _camera_moved(self) -> None:
        self.camera.moved()
        if self.session is not None:
            self.markers.place_names()
        self.markers.face_labels()
