"""What one annotate tab draws in its 3D view: the scan (:class:`ScanDrawing`), and the landmarks'
markers, their names beside them and the proposals (:class:`MarkerDrawing`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import viser

from goatlab import tolerances as tol
from goatlab.ui.common import SCAN_COLOR, colored_mesh_glb

if TYPE_CHECKING:
    from goatlab.ui.annotate_view import AnnotatorView

STATUS_COLORS = {"placed": (30, 150, 60), "unsure": (245, 150, 0), "selected": (220, 20, 110)}
PROPOSAL_COLOR = (40, 120, 240)
MARKER_RADIUS = 0.007  # metres
LABEL_FACING = -0.3  # a name shows while cos(normal, toward the camera) is above this
LABEL_SHIFT = 1.8 * MARKER_RADIUS  # metres from a marker's centre to its name, across the view
LABEL_TURN = np.radians(25.0)  # the names move round their markers when the view turns farther than this
SIDE_ON = 0.5  # |cos| of the goat's left-right axis to the view's right above which the goat is seen from in front or behind
POINT_SIZE_MM = 4.0  # a point-cloud scan's points
DRAG_MODIFIER = "shift"  # held to drag a marker: a plain drag turns the camera


class ScanDrawing:
    """The open scan in the view, with the point size and opacity of the View tab."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view
        self.node: viser.SceneNodeHandle | None = None

    def show(self) -> None:
        """Draw the open scan, and its landmarks afresh."""
        view = self.view
        view.markers.clear()
        scan = view.session.scan
        view.gui.point_size.disabled = scan.is_mesh
        view.gui.opacity.disabled = not scan.is_mesh
        self.style(redraw=True)

    def style(self, redraw: bool = False) -> None:
        """The scan with the point size and opacity asked for (a mesh's opacity is one property; a
        coloured mesh is sent again)."""
        view = self.view
        if view.session is None:
            return
        scan, scene = view.session.scan, view.client.scene
        opacity = float(view.gui.opacity.value)
        if not scan.is_mesh:
            size = float(view.gui.point_size.value) / 1000.0
            if redraw or self.node is None:
                colors = scan.colors if scan.colors is not None else np.array(SCAN_COLOR, np.uint8)
                self.node = scene.add_point_cloud("/scan", scan.vertices, colors, point_size=size)
            else:
                self.node.point_size = size
            return
        drawn = view.app.display_mesh(scan)
        if drawn.colors is not None:
            alpha = None if opacity >= 1.0 else opacity
            self.node = scene.add_glb("/scan", colored_mesh_glb(drawn.vertices, drawn.faces, drawn.colors, alpha),
                                      cast_shadow=False, receive_shadow=False)  # fmt: skip
        elif not redraw and isinstance(self.node, viser.MeshHandle):
            self.node.opacity = None if opacity >= 1.0 else opacity
        else:
            self.node = scene.add_mesh_simple("/scan", drawn.vertices, drawn.faces, color=SCAN_COLOR,
                                              opacity=None if opacity >= 1.0 else opacity, cast_shadow=False,
                                              receive_shadow=False)  # fmt: skip


class MarkerDrawing:
    """The landmarks' markers (coloured by status), their names beside them across the view (shown
    while their point faces the camera) and the proposals (blue, named with a ?)."""

    def __init__(self, view: AnnotatorView) -> None:
        self.view = view
        self.markers: dict[str, viser.IcosphereHandle] = {}
        self.labels: dict[str, tuple[viser.LabelHandle, np.ndarray]] = {}  # (label, the surface normal there)
        self.proposed: dict[str, tuple[viser.IcosphereHandle, viser.LabelHandle]] = {}
        self._label_axis = np.array([0.0, 1.0, 0.0])  # the names stand this way (the view's right) of their markers

    def clear(self) -> None:
        """Take every marker, name and proposal away (a scan is opened)."""
        scene = self.view.client.scene
        for node in ("/landmarks", "/names", "/proposed"):
            scene.remove_by_name(node)
        self.markers, self.labels, self.proposed = {}, {}, {}

    @property
    def radius(self) -> float:
        """The markers' radius, metres."""
        return float(self.view.gui.marker_size.value) / 1000.0

    def show(self, name: str) -> None:
        """One landmark's marker, name, proposal and table row."""
        view = self.view
        session, scene = view.session, view.client.scene
        lm = session.get(name)
        key = "selected" if name == session.current else lm.status if lm is not None else None
        view.gui.show_row(name)
        if lm is None or lm.position is None:
            marker, shown = self.markers.pop(name, None), self.labels.pop(name, None)
            if marker is not None:
                marker.remove()
            if shown is not None:
                shown[0].remove()
        else:
            position = tuple(float(x) for x in lm.position)
            marker = self.markers.get(name)
            if marker is None:
                marker = scene.add_icosphere(f"/landmarks/{name}", radius=self.radius, color=STATUS_COLORS[key],
                                             position=position, cast_shadow=False)  # fmt: skip
                marker.on_drag("left", modifier=DRAG_MODIFIER)(view.safe(lambda event, n=name: view.edits.drag(event, n)))
                self.markers[name] = marker
            else:
                marker.position, marker.color = position, STATUS_COLORS[key]
            normal = session.scan.normals_at(lm.position[None])[0]
            at = self._beside(name, lm.position)
            if name in self.labels:
                label = self.labels[name][0]
                label.position = at
            else:
                label = scene.add_label(f"/names/{name}", name, font_screen_scale=0.85, anchor=self._anchor(name),
                                        position=at)  # fmt: skip
            self.labels[name] = (label, normal)
            self._face(label, normal, view.camera.eye())
        self._show_proposal(name)

    def _show_proposal(self, name: str) -> None:
        view = self.view
        session, scene = view.session, view.client.scene
        proposal = session.proposals.get(name)
        shown = self.proposed.pop(name, None)
        if shown is not None:
            for handle in shown:
                handle.remove()
        if proposal is None:
            return
        position = tuple(float(x) for x in proposal)
        marker = scene.add_icosphere(f"/proposed/{name}", radius=0.8 * self.radius, color=PROPOSAL_COLOR,
                                     position=position, cast_shadow=False, visible=view.gui.proposals.value)  # fmt: skip
        marker.on_click(view.safe(lambda _, n=name: view.assisted.accept_clicked(n)))
        label = scene.add_label(f"/proposed/{name}_name", f"{name}?", font_screen_scale=0.75,
                                anchor=self._anchor(name), position=self._beside(name, proposal),
                                visible=view.gui.proposals.value and view.gui.names.value)  # fmt: skip
        self.proposed[name] = (marker, label)

    def show_proposals(self, on: bool) -> None:
        """The proposals' markers and names shown or hidden."""
        for handle, label in self.proposed.values():
            handle.visible = label.visible = on

    def move(self, name: str, point: np.ndarray) -> None:
        """``name``'s marker at ``point`` (while it is dragged; its name and the session follow at release)."""
        self.markers[name].position = tuple(point)

    def resize(self) -> None:
        """The markers at the size of the View tab's slider, their names beside them."""
        view = self.view
        with view.lock:
            radius = float(view.gui.marker_size.value) / 1000.0
            for marker in self.markers.values():
                marker.radius = radius
            for marker, _ in self.proposed.values():
                marker.radius = 0.8 * radius
            if view.session is not None:
                self.place_names(force=True)

    def _side(self, name: str) -> float:
        """+1 when ``name`` stands right of its marker in the view, -1 left. Seen from in front or
        behind, a side's names go outward, on the side of the screen where that side of the goat is;
        seen from a side, left-side names go left and the others right (neighbours such as the ear
        bases and the poll spread apart); midline names go right."""
        sign = {"_l": 1.0, "_r": -1.0}.get(name[-2:])
        if sign is None:
            return 1.0
        across = float(self._label_axis @ [0.0, 1.0, 0.0])  # how far the goat's left shows to the screen's right
        if abs(across) < SIDE_ON:
            return -1.0 if sign > 0 else 1.0
        return sign * np.sign(across)

    def _beside(self, name: str, position: np.ndarray) -> tuple[float, float, float]:
        """Where a name stands: beside its marker across the view (:meth:`_side`), so that it never
        covers the marker, however near the camera."""
        shift = LABEL_SHIFT * self.radius / MARKER_RADIUS
        return tuple(float(x) for x in np.asarray(position, float) + self._side(name) * shift * self._label_axis)

    def _anchor(self, name: str) -> str:
        """The label's end at its point: its left end for a name right of the marker, else its right end."""
        return "center-left" if self._side(name) > 0 else "center-right"

    def place_names(self, force: bool = False) -> None:
        """After the view turned (or the markers' size changed): the names move round their markers to
        stay beside them."""
        view = self.view
        right = view.camera.right()
        if not force and np.arccos(np.clip(float(right @ self._label_axis), -1.0, 1.0)) < LABEL_TURN:
            return
        self._label_axis = right
        session = view.session
        with view.lock:
            for name, (label, _) in self.labels.items():
                lm = session.get(name)
                if lm is not None and lm.position is not None:
                    label.position, label.anchor = self._beside(name, lm.position), self._anchor(name)
            for name, (_, label) in self.proposed.items():
                label.position, label.anchor = self._beside(name, session.proposals[name]), self._anchor(name)

    def _face(self, label: viser.LabelHandle, normal: np.ndarray, eye: np.ndarray | None) -> None:
        """Show a name while names are on and its point faces the camera (or is seen at a grazing angle)."""
        facing = True
        if eye is not None:
            at = np.asarray(label.position, dtype=np.float64)
            to_eye = (eye - at) / max(float(np.linalg.norm(eye - at)), tol.DEGENERATE)
            facing = float(np.dot(normal, to_eye)) > LABEL_FACING
        visible = facing and bool(self.view.gui.names.value)
        if label.visible != visible:
            label.visible = visible

    def face_labels(self) -> None:
        """Show the names of the landmarks on the side of the scan facing the camera (and the proposals')."""
        view = self.view
        eye = view.camera.eye()
        with view.lock:
            for label, normal in self.labels.values():
                self._face(label, normal, eye)
            for _, label in self.proposed.values():
                visible = bool(view.gui.names.value and view.gui.proposals.value)
                if label.visible != visible:
                    label.visible = visible
