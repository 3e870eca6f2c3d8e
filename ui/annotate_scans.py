"""Who is annotating in an annotate tab (:class:`WhoIsAnnotating`: asked when in doubt), and which
of the dataset's scans it has open (:class:`ScanNavigation`: resumed, opened, next and previous)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import viser

from goatlab.annotate.dataset import check_annotator_name, list_scans
from goatlab.annotate.lock import ScanLockedError
from goatlab.annotate.resume import known_annotators, read_resume, write_resume
from goatlab.annotate.session import AnnotationSession
from goatlab.io.errors import GoatlabInputError
from goatlab.io.slicer_markups import MRK_SUFFIX
from goatlab.model.skeleton import LANDMARK_NAMES

if TYPE_CHECKING:
    from viser._gui_handles import GuiModalHandle  # not exported by viser

    from goatlab.ui.annotate_view import AnnotatorView


@dataclasses.dataclass
class Question:
    """The "who is annotating?" window of a tab: its field for a name not offered, and a line for
    what was refused."""

    modal: GuiModalHandle
    typed: viser.GuiTextHandle
    note: viser.GuiMarkdownHandle


class WhoIsAnnotating:
    """A tab's annotator: the server's at once, unless in doubt; then a window asks, offering the names known."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view
        self.question: Question | None = None  # "who is annotating?", while it is asked

    def start(self) -> None:
        """Open the annotator's scan at once (:meth:`ScanNavigation.resume`), unless who is annotating is
        in doubt: the server's annotator is annotating in another tab (own sets), or others have worked
        on the dataset. Then the tab asks first, offering the names known (:meth:`_ask`)."""
        app = self.view.app
        default = app.annotator
        busy = self._busy_names()
        known = known_annotators(app.data)
        if app.own_sets and default in busy:
            reason = f"**{default}** is annotating in another tab."
        elif set(known) - {default}:
            reason = f"{len(set(known) | {default})} annotators have worked on this dataset."
        else:
            self.view.scans.resume()
            return
        self._ask(reason, [name for name in dict.fromkeys([default, *known]) if name not in busy])

    def _busy_names(self) -> set[str]:
        """The annotators with a scan open in the other tabs."""
        view = self.view
        return {v.annotator for v in list(view.app.views.values()) if v is not view and v.session is not None}

    def _ask(self, reason: str, names: list[str]) -> None:
        """A window over the view: a button per name offered (with the scan each had open), and a field
        for another name."""
        view = self.view
        gui = view.client.gui
        view.gui.messages.content = "Who is annotating? Choose in the window over the view."
        with gui.add_modal("Who is annotating?") as modal:
            gui.add_markdown(f"{reason} Choose your name: you go on with your own scan and undo history.")
            for name in names:
                resumed = read_resume(view.app.data, name)
                was = f"had {resumed.parent.name}/{resumed.name} open" if resumed is not None else "no scan open yet"
                button = gui.add_button(name, icon=viser.Icon.USER, hint=was)
                button.on_click(view.safe(lambda _, name=name: self.chosen(name)))
            typed = gui.add_text("Another name", initial_value="")
            start = gui.add_button("Start as this name", icon=viser.Icon.PLAYER_PLAY)
            start.on_click(view.safe(lambda _: self.chosen(typed.value.strip())))
            note = gui.add_markdown("")
        self.question = Question(modal, typed, note)

    def chosen(self, name: str) -> None:
        """The annotator is ``name`` (from the window, or typed in the Files tab meanwhile): resume."""
        view = self.view
        if not name:
            raise GoatlabInputError("type your name, or choose one of the names above")
        if view.app.own_sets:
            check_annotator_name(name)  # it names the annotator's own set
            if name in self._busy_names():
                raise GoatlabInputError(f"{name} is annotating in another tab: choose your own name")
        with view.lock:
            if self.question is None:
                return  # chosen twice: the first choice stands
            self.question.modal.close()
            self.question = None
            view.syncing = True
            view.gui.annotator.value = name
            view.syncing = False
            view.scans.resume()

    def reopen_as(self, annotator: str) -> None:
        """Another name typed in the Files tab: the window's answer, or the open scan reopened as them."""
        if not annotator:
            return
        if self.question is not None:
            self.chosen(annotator)
        elif self.view.session is not None:
            self.view.scans.open(self.view.session.scan.path)


class ScanNavigation:
    """The tab's open scan among the dataset's: resumed, opened by name, the next unfinished or the
    previous one; and the Files tab's list of them with their progress."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view

    def resume(self) -> None:
        """Open the scan this annotator had open (after a restart), else the first unfinished one
        not open elsewhere."""
        view = self.view
        view.statuses = list_scans(view.app.data, view.owner)
        resumed = read_resume(view.app.data, view.annotator)
        candidates = ([resumed] if resumed is not None else []) + [s.scan for s in view.statuses if not s.done]
        for scan in candidates + [view.statuses[0].scan]:
            try:
                self.open(scan)
                return
            except ScanLockedError as e:
                view.gui.messages.content = str(e)
        self._show_list()

    def _show_list(self) -> None:
        """The scan list (with each scan's progress), showing the open scan."""
        view = self.view
        options = [s.summary() for s in view.statuses]
        index = self.open_index()
        view.syncing = True
        view.gui.scans.options = options
        view.gui.scans.value = options[index if index is not None else 0]
        view.syncing = False

    def open_index(self) -> int | None:
        """The open scan's place in the dataset's list (None when none is open)."""
        view = self.view
        current = view.session.scan.path.resolve() if view.session else None
        return next((i for i, s in enumerate(view.statuses) if s.scan.resolve() == current), None)

    def button(self, what: str) -> None:
        if what == "Open":
            self.open(self.view.statuses[self.view.gui.scans.options.index(self.view.gui.scans.value)].scan)
        elif what == "Previous":
            self.previous_scan()
        else:
            self.next_scan()

    def next_scan(self) -> None:
        """Open the next scan (after the open one, wrapping) that is not finished nor open elsewhere."""
        view = self.view
        view.statuses = list_scans(view.app.data, view.owner)
        here = self.open_index() or 0
        for k in range(1, len(view.statuses) + 1):
            s = view.statuses[(here + k) % len(view.statuses)]
            if not s.done and s.locked_by is None and s.error is None:
                self.open(s.scan)
                return
        view.info(f"Every scan of {view.app.data} is annotated (or open in another browser).")

    def previous_scan(self) -> None:
        here = self.open_index() or 0
        self.open(self.view.statuses[(here - 1) % len(self.view.statuses)].scan)

    def open(self, scan: Path) -> None:
        """Open ``scan`` (closing the one open); a refusal leaves the open one as it was."""
        view = self.view
        with view.lock:
            session = AnnotationSession(scan, units=view.app.units, holder=view.annotator, annotator=view.owner)
            if view.session is not None:
                view.session.close()
            view.session = session
            write_resume(view.app.data, view.annotator, scan)
            view.statuses = list_scans(view.app.data, view.owner)
            view.syncing = True
            view.gui.landmark_file.value = f"{scan.stem}{MRK_SUFFIX}"
            view.gui.proposals.value = False
            view.syncing = False
            view.files.list_others()
            view.drawing.show()
            view.highlighted = None
            view.refresh(LANDMARK_NAMES, at_once=False)  # the scan just drawn: see refresh
            self._show_list()
            view.camera.framed = False
            view.camera.frame()
            undo = f" (undo history: {len(session._undo)} steps)" if session.can_undo else ""
            view.gui.messages.content = f"Opened {scan}{undo}."

    def close(self) -> None:
        """Close the open scan (its lock released)."""
        view = self.view
        with view.lock:
            if view.session is not None:
                view.session.close()
                view.session = None
