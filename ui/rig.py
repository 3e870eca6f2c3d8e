"""Rig: edit the goat model's skeleton in the browser, and save the result as a new model file.

Shows the template with its 41 joints (spheres) and bones (lines, the udder's included). Click a
joint (or pick it in the list) to see its skinning weights as a heat map on the see-through mesh and
to move it with the transform gizmo's arrows, or bend it with its rings; pose sliders bend it too,
shape sliders change the goat (the shape components, +-3 standard deviations). "Mirror" copies the
selected joint's bend and place to its other side (``elbow_l`` <-> ``elbow_r``, across the goat's
midline); "Undo" takes back the last change (bend, shape, move, mirror, rebind), "Redo" makes it again
(until a new change is made). An error line (a joint moved outside the body) stays until the next change
succeeds. "Rebind" recomputes the
joint regressor and skinning weights for the moved joints, "Save model" writes a new versioned file
beside the model (``goat_model.v2.npz``, ...; the file in use is never overwritten). The rigging is
``goatlab.template.rebind``; this file only wires widgets to it.

    goatlab ui rig                       # the shipped model; then open http://127.0.0.1:8080
    goatlab ui rig --model my_goat.npz
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import viser
from scipy.spatial.transform import Rotation

from goatlab import tolerances as tol
from goatlab.io.errors import GoatlabInputError
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, ModelData, load_model
from goatlab.template.rebind import (  # fmt: skip
    EditHistory, moved_joints, rebind, rest_joints, rest_position, save_versioned, template_mesh,
)
from goatlab.ui.common import (  # fmt: skip
    colored_mesh_glb, guarded, heat_colors, look_at_box, notify, report, serve_forever, start_server,
)

JOINT_COLORS = {"joint": (40, 90, 200), "selected": (220, 20, 110), "moved": (245, 150, 0)}
BONE_COLOR = (30, 40, 60)
JOINT_RADIUS = 0.011  # metres
MESH_OPACITY = 0.5  # see-through, so the skeleton shows
HEAT_OPACITY = 0.9  # where the selected joint's weight is 0.5 or more
POSE_LIMIT_DEG = 90.0
SHAPE_LIMIT = 3.0
UNDO_STEPS = 100
MIRROR = np.array([1.0, -1.0, 1.0])  # across the goat's midline (the XZ plane: +Y is its left)


@dataclasses.dataclass(frozen=True)
class _Edit:
    """What an undo or redo restores: the rig's state before or after a change."""

    model: ModelData
    joints: np.ndarray
    preview: ModelData
    pose: np.ndarray
    betas: np.ndarray


def mirror_name(name: str) -> str | None:
    """``elbow_l`` -> ``elbow_r`` and back; None for a joint on the midline."""
    side = {"_l": "_r", "_r": "_l"}.get(name[-2:])
    return None if side is None else name[:-2] + side


@dataclasses.dataclass
class _Gui:
    joint: viser.GuiDropdownHandle
    joint_info: viser.GuiMarkdownHandle
    pose: list[viser.GuiSliderHandle]
    shape: list[viser.GuiSliderHandle]
    heat: viser.GuiCheckboxHandle
    rig_status: viser.GuiMarkdownHandle
    messages: viser.GuiMarkdownHandle


class RigApp:
    """The rig editor on a server (one shared state: every browser sees the same goat).

    Attributes:
        model: the model as last rebound (its weights are the heat map's).
        joints: (J, 3) the edited rest joints (template frame, mean shape, metres).
        preview: ``model`` with the regressor of ``joints`` (the pivots of the live deformation).
        vertices, posed_joints, transforms: the goat shown: (N, 3), (J, 3), (J, 4, 4).
    """

    def __init__(
        self, server: viser.ViserServer, model: ModelData, model_path: Path, selected: str = "elbow_r"
    ) -> None:
        self.server, self.model, self.model_path = server, model, model_path
        self.names = [str(n) for n in self.model.joint_names]
        self.mesh = template_mesh(self.model)
        self.joints = rest_joints(self.model)
        self.preview = self.model
        self.goat = GoatModel(self.preview, dtype=torch.float64)
        self.betas = np.zeros(self.model.num_betas)
        self.pose = np.zeros((self.model.num_joints, 3))
        self.selected = self.names.index(selected)
        self._lock = threading.RLock()
        self._syncing = False
        self.history: EditHistory[_Edit] = EditHistory(UNDO_STEPS)
        safe = guarded(self.error)

        gui = server.gui
        with gui.add_folder("Joint"):
            joint = gui.add_dropdown("Joint", self.names, initial_value=selected, hint="or click a joint sphere")
            joint_info = gui.add_markdown("")
            pose = [gui.add_slider(f"Bend {axis} (deg)", -POSE_LIMIT_DEG, POSE_LIMIT_DEG, 1.0, 0.0) for axis in "XYZ"]
            reset_pose = gui.add_button("Rest pose (all joints)")
            edits = gui.add_button_group("Edit", ("Mirror", "Undo", "Redo"))
        with gui.add_folder("Shape", expand_by_default=False):
            shape = [
                gui.add_slider(f"Shape {k + 1}", -SHAPE_LIMIT, SHAPE_LIMIT, 0.1, 0.0) for k in range(len(self.betas))
            ]
            mean_shape = gui.add_button("Mean shape")
        with gui.add_folder("Rig"):
            heat = gui.add_checkbox("Weight heat map", True)
            rig_status = gui.add_markdown("")
            rebind_button = gui.add_button("Rebind", hint="joint regressor and skinning weights for the moved joints")
            save_button = gui.add_button("Save model", hint="a new versioned file beside the model in use")
        messages = gui.add_markdown("")
        self.gui = _Gui(joint, joint_info, pose, shape, heat, rig_status, messages)

        joint.on_update(safe(lambda _: self._from_gui(lambda: self.select(self.names.index(joint.value)))))
        for slider in pose:
            slider.on_update(safe(lambda _: self._from_gui(self._pose_from_sliders)))
        for slider in shape:
            slider.on_update(safe(lambda _: self._from_gui(self._shape_from_sliders)))
        reset_pose.on_click(safe(lambda _: self.set_pose(np.zeros_like(self.pose))))
        edits.on_click(safe(lambda event: {"Mirror": self.mirror, "Undo": self.undo, "Redo": self.redo}[event.target.value]()))
        mean_shape.on_click(safe(lambda _: self.set_betas(np.zeros_like(self.betas))))
        heat.on_update(safe(lambda _: self._from_gui(self.redraw)))
        rebind_button.on_click(safe(lambda _: self.rebind()))
        save_button.on_click(safe(lambda _: self.save()))

        server.scene.set_up_direction("+z")
        server.scene.add_grid("/ground", width=1.6, height=1.0, cell_size=0.1, plane="xy", position=(0.1, 0.0, 0.0))
        self.gizmo = server.scene.add_transform_controls("/gizmo", scale=0.1, depth_test=False)
        self.gizmo.on_update(safe(self._gizmo_moved))
        self.joint_handles = []
        for j, name in enumerate(self.names):
            handle = server.scene.add_icosphere(f"/joints/{name}", radius=JOINT_RADIUS, color=JOINT_COLORS["joint"],
                                                cast_shadow=False)  # fmt: skip
            handle.on_click(safe(lambda _, j=j: self.select(j)))
            self.joint_handles.append(handle)
        server.on_client_connect(self._connect)
        self.update()

    # ---- reporting ------------------------------------------------------------------------------

    def error(self, message: str) -> None:
        report(self.server, self.gui.messages, message, error=True)

    def _from_gui(self, action: Callable[[], None]) -> None:
        """Run a widget's action, unless the widget changed because the app set it."""
        if not self._syncing:
            action()

    def _connect(self, client: viser.ClientHandle) -> None:
        look_at_box(client.camera, self.vertices.min(0), self.vertices.max(0), direction=(0.15, -1.0, 0.25))

    # ---- state changes --------------------------------------------------------------------------

    def select(self, joint: int) -> None:
        """Make ``joint`` the one shown, posed and moved."""
        with self._lock:
            self.selected = joint
            self._show_selection()
            self.redraw()

    def _show_selection(self) -> None:
        """The joint list and the pose sliders show the selected joint."""
        self._syncing = True
        self.gui.joint.value = self.names[self.selected]
        for slider, value in zip(self.gui.pose, np.degrees(self.pose[self.selected])):
            slider.value = float(round(value))
        self._syncing = False

    def _pose_from_sliders(self) -> None:
        pose = self.pose.copy()
        pose[self.selected] = np.radians([s.value for s in self.gui.pose])
        self.set_pose(pose)

    def _shape_from_sliders(self) -> None:
        self.set_betas(np.array([s.value for s in self.gui.shape]))

    def _state(self) -> _Edit:
        return _Edit(self.model, self.joints.copy(), self.preview, self.pose.copy(), self.betas.copy())

    def _remember(self) -> None:
        """A change succeeds: keep the state before it, for :meth:`undo` (what could be redone is
        gone), and clear the messages line (an earlier error is over)."""
        self.history.record(self._state())
        self.gui.messages.content = ""

    def undo(self) -> bool:
        """Take back the last change; whether there was one."""
        return self._restore("undo", self.history.undo)

    def redo(self) -> bool:
        """Make the last change taken back again; whether there was one."""
        return self._restore("redo", self.history.redo)

    def _restore(self, what: str, trade: Callable[[_Edit], _Edit | None]) -> bool:
        with self._lock:
            edit = trade(self._state())
            if edit is None:
                self.gui.messages.content = f"Nothing to {what}."
                return False
            self.model, self.joints, self.preview = edit.model, edit.joints, edit.preview
            self.pose, self.betas = edit.pose, edit.betas
            self.goat = GoatModel(self.preview, dtype=torch.float64)
            self._syncing = True
            for slider, value in zip(self.gui.shape, self.betas):
                slider.value = float(value)
            self._syncing = False
            self._show_selection()
            self.update()
            undo, redo = self.history.counts
            self.gui.messages.content = f"{'Undone' if what == 'undo' else 'Redone'} ({undo} to undo, {redo} to redo)."
            return True

    def mirror(self) -> str:
        """Copy the selected joint's bend and rest place to its other side, mirrored across the midline.

        Returns:
            The joint changed.
        """
        with self._lock:
            j = self.selected
            other = mirror_name(self.names[j])
            if other is None or other not in self.names:
                raise GoatlabInputError(f"{self.names[j]} is on the midline: it has no other side to mirror to")
            k = self.names.index(other)
            joints = self.joints.copy()
            joints[k] = joints[j] * MIRROR
            pose = self.pose.copy()
            pose[k] = self.pose[j] * -MIRROR  # a rotation mirrored across a plane: its axis mirrored, negated
            preview = self.preview
            if np.linalg.norm(joints[k] - self.joints[k]) > 0:
                preview = rebind(self.model, joints, weights=False, mesh=self.mesh)  # raises: nothing changed
            self._remember()
            self.joints, self.pose, self.preview = joints, pose, preview
            self.goat = GoatModel(self.preview, dtype=torch.float64)
            self.update()
            self.gui.messages.content = f"Mirrored {self.names[j]} to {other}."
            return other

    def set_pose(self, pose: np.ndarray) -> None:
        """Pose the goat: (J, 3) axis-angle per joint, radians."""
        with self._lock:
            self._remember()
            self.pose = np.asarray(pose, dtype=np.float64).reshape(self.pose.shape)
            self._show_selection()
            self.update()

    def set_betas(self, betas: np.ndarray) -> None:
        """Shape the goat: (K,) shape coefficients."""
        with self._lock:
            self._remember()
            self.betas = np.asarray(betas, dtype=np.float64).reshape(self.betas.shape)
            self._syncing = True
            for slider, value in zip(self.gui.shape, self.betas):
                slider.value = float(value)
            self._syncing = False
            self.update()

    def move_joint(self, joint: int, posed: np.ndarray) -> None:
        """Move a joint to ``posed`` (3,) as seen in the goat shown; refuses a place outside the body."""
        with self._lock:
            joints = self.joints.copy()
            joints[joint] = rest_position(self.preview, joint, posed, self.transforms, self.betas)
            preview = rebind(self.model, joints, weights=False, mesh=self.mesh)  # raises: nothing changed
            self._remember()
            self.preview, self.joints = preview, joints
            self.goat = GoatModel(self.preview, dtype=torch.float64)
            self.update()

    def rotate_joint(self, joint: int, wxyz: np.ndarray) -> None:
        """Bend a joint so that its frame turns to ``wxyz`` (a world orientation, as the gizmo's rings set it)."""
        with self._lock:
            parent = self.model.parents[joint]
            r_parent = self.transforms[parent][:3, :3] if parent >= 0 else np.eye(3)
            w, x, y, z = np.asarray(wxyz, dtype=np.float64)
            local = r_parent.T @ Rotation.from_quat([x, y, z, w]).as_matrix()  # world = parent's @ local
            pose = self.pose.copy()
            pose[joint] = Rotation.from_matrix(local).as_rotvec()
            self.set_pose(pose)

    def _gizmo_moved(self, event: viser.TransformControlsEvent) -> None:
        position = np.asarray(event.target.position, dtype=np.float64)
        j = self.selected
        if event.phase != "end":  # while dragging only the sphere follows; the goat follows at release
            self.joint_handles[j].position = tuple(position)
            return
        if np.linalg.norm(position - self.posed_joints[j]) < tol.UNIT:  # the rings turned it, the arrows did not move it
            self.rotate_joint(j, np.asarray(event.target.wxyz))
            return
        try:
            self.move_joint(j, position)
        except GoatlabInputError:
            self.redraw()  # the gizmo and the sphere go back to the joint
            raise

    def rebind(self) -> None:
        """Recompute the regressor and skinning weights for the moved joints."""
        with self._lock:
            moved = moved_joints(self.model, self.joints)
            if len(moved) == 0:
                self.gui.messages.content = "No joint has moved: nothing to rebind."
                return
            self._remember()
            self.model = rebind(self.model, self.joints, mesh=self.mesh)
            self.joints = rest_joints(self.model)  # the regressor's own reproduction (to float32 precision)
            self.preview = self.model
            self.goat = GoatModel(self.model, dtype=torch.float64)
            self.update()
            self.gui.messages.content = f"Rebound {', '.join(self.names[j] for j in moved)}."

    def save(self) -> Path:
        """Rebind if needed and save the model beside the one in use, under the next version number."""
        with self._lock:
            if len(moved_joints(self.model, self.joints)):
                self.rebind()
            path = save_versioned(self.model, self.model_path)
            self.gui.messages.content = f"Saved {path}."
            notify(self.server, "Saved", str(path))
            return path

    # ---- display --------------------------------------------------------------------------------

    def update(self) -> None:
        """Pose and shape the goat (GoatModel forward), then redraw."""
        with self._lock:
            out = self.goat(betas=torch.as_tensor(self.betas[None]), pose=torch.as_tensor(self.pose[None]))
            self.vertices = out.vertices[0].numpy()
            self.posed_joints = out.joints[0].numpy()
            self.transforms = out.transforms[0].numpy()
            self.redraw()

    def redraw(self) -> None:
        """Draw the goat shown: the mesh with the heat map, the skeleton, the gizmo, the texts (one message)."""
        with self._lock, self.server.atomic():
            self._draw()

    def _draw(self) -> None:
        scene = self.server.scene
        j = self.selected
        moved = set(moved_joints(self.model, self.joints).tolist())
        weight = self.model.weights[:, j] if self.gui.heat.value else np.zeros(len(self.vertices))
        alpha = MESH_OPACITY + (HEAT_OPACITY - MESH_OPACITY) * np.minimum(weight / 0.5, 1.0)
        scene.add_glb("/goat", colored_mesh_glb(self.vertices, self.model.f, heat_colors(weight), alpha))
        parents = self.model.parents
        bones = np.stack([[self.posed_joints[p], self.posed_joints[c]] for c, p in enumerate(parents) if p >= 0])
        scene.add_line_segments("/bones", bones, BONE_COLOR, thickness=3.0, thickness_units="screen")
        for k, handle in enumerate(self.joint_handles):
            handle.position = tuple(self.posed_joints[k])
            key = "selected" if k == j else "moved" if k in moved else "joint"
            handle.color = JOINT_COLORS[key]
        self.gizmo.position = tuple(self.posed_joints[j])
        w_xyz = Rotation.from_matrix(self.transforms[j][:3, :3]).as_quat()  # x, y, z, w
        self.gizmo.wxyz = (w_xyz[3], w_xyz[0], w_xyz[1], w_xyz[2])
        scene.add_label("/gizmo/name", self.names[j], anchor="bottom-left", position=(0.02, 0.0, 0.03))
        parent = parents[j]
        rest = self.joints[j] * 1e3
        self.gui.joint_info.content = (
            f"**{self.names[j]}**, child of {self.names[parent] if parent >= 0 else '(root)'}  \n"
            f"rest position {rest[0]:.0f}, {rest[1]:.0f}, {rest[2]:.0f} mm"
            + ("  \n*moved: rebind to update its weights*" if j in moved else "")
        )
        self.gui.rig_status.content = (
            f"{len(moved)} joints moved, not rebound: {', '.join(self.names[k] for k in sorted(moved))}"
            if moved else "Rig bound: the heat map shows the weights in use."
        )  # fmt: skip


def main(model: Path = DEFAULT_MODEL_PATH, port: int = 8080, host: str = "127.0.0.1") -> None:
    """Edit the skeleton of a goat model in the browser.

    Args:
        model: the model file to edit (saved versions go beside it).
        port: the port to serve on.
        host: the address to serve on; 127.0.0.1 keeps it on this machine (another prints a warning).
    """
    data = load_model(model)  # a bad model file is refused here, not in the browser
    server = start_server(host, port, "goatlab rig")
    RigApp(server, data, Path(model))
    serve_forever(server)


if __name__ == "__main__":
    import tyro

    tyro.cli(main)
