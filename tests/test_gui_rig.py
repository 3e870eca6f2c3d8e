"""The rig app in headless chromium (WebGL in software; ``tests/browser.py``), as a rigger uses it:
Undo and Redo from the panel (a new change clears what could be redone), an error line that goes
once the next change succeeds, and a model edited in a modeler (``goatlab model export`` ->
Blender-style edit -> ``goatlab model import``) opened with the moved joint drawn at its new place.
Waits are on the app's state or the page, never on time. Skipped, saying why, without a browser."""

from __future__ import annotations

import json

import numpy as np
import pytest
from browser import chromium_missing, wait_for
from glb_edit import GlbEdit

from goatlab.cli import main as cli_main
from goatlab.model import DEFAULT_MODEL_PATH, load_model
from goatlab.template.rebind import rest_joints
from goatlab.ui.common import guarded

pytestmark = pytest.mark.skipif(chromium_missing() is not None, reason=f"no headless browser: {chromium_missing()}")


def _panel_says(page, text: str) -> bool:
    """Whether the page shows ``text`` (the panel's, once the notifications are closed)."""
    return page.get_by_text(text).count() > 0


def test_undo_redo_from_the_panel_and_an_error_line_that_goes_with_the_next_change(browser, gui, model_data) -> None:
    """Checks Redo (absent before: the rig had Undo only): Undo then Redo brings a bend back, a new
    bend after an Undo leaves nothing to redo; and that "joints outside the body" (a gizmo release
    outside the goat) leaves the panel once the next change succeeds (it stayed before)."""
    from goatlab.ui.rig import RigApp

    app = RigApp(gui.server, model_data, DEFAULT_MODEL_PATH, selected="elbow_r")
    page, _ = gui.open()
    j = app.selected
    bent = np.zeros_like(app.pose)
    bent[j, 1] = np.radians(40)
    app.set_pose(bent)  # what the Bend Y slider does
    page.get_by_role("button", name="Undo").click()
    wait_for(lambda: app.gui.messages.content.startswith("Undone"), 30, "the undo")
    assert not app.pose.any()
    page.get_by_role("button", name="Redo").click()
    wait_for(lambda: app.gui.messages.content.startswith("Redone"), 30, "the redo")
    assert np.allclose(app.pose, bent) and app.gui.pose[1].value == 40
    wait_for(lambda: _panel_says(page, "Redone (1 to undo, 0 to redo)."), 30, "the redo in the panel")
    page.get_by_role("button", name="Undo").click()
    wait_for(lambda: app.gui.messages.content == "Undone (0 to undo, 1 to redo).", 30, "the second undo")
    other = np.zeros_like(app.pose)
    other[j, 0] = np.radians(-20)
    app.set_pose(other)  # a new change: the undone bend cannot come back
    page.get_by_role("button", name="Redo").click()
    wait_for(lambda: app.gui.messages.content == "Nothing to redo.", 30, "redo refused")
    assert np.allclose(app.pose, other)

    # A joint released outside the body (the gizmo's callback is guarded so): refused, said in the panel.
    guarded(app.error)(app.move_joint)(j, app.posed_joints[j] + [0.0, 0.0, 0.5])
    assert app.gui.messages.content.startswith("**Error:** joints outside the body")
    wait_for(lambda: _panel_says(page, "joints outside the body"), 30, "the error in the panel")
    browser.dismiss_notifications(page)  # the red notification stays until closed; the panel line must go itself
    page.get_by_role("button", name="Rest pose (all joints)").click()  # the next change, which succeeds
    wait_for(lambda: not app.pose.any(), 30, "the rest pose")
    wait_for(lambda: not _panel_says(page, "joints outside the body"), 30, "the error line to go")
    assert "Error" not in app.gui.messages.content


def test_a_joint_moved_in_a_modeler_shows_at_its_new_place_in_the_rig(browser, gui, model_data, tmp_path,
                                                                      capsys) -> None:  # fmt: skip
    """Checks the modeler's round trip end to end: the shipped model exported to glTF, one bone's head
    moved as Blender's edit mode does (``tests/glb_edit.py``), imported with ``goatlab model import``,
    then opened in the rig app: the moved joint's sphere is drawn at its new place (the scene) and the
    panel gives its new rest position, as ``goatlab info --json``'s ``rest_joints_m`` does."""
    from goatlab.ui.rig import RigApp

    glb, edited, m2 = tmp_path / "goat.glb", tmp_path / "edited.glb", tmp_path / "goat_edited.npz"
    assert cli_main(["model", "export", "--glb", str(glb)]) == 0
    edit = GlbEdit(glb)
    delta = np.array([0.0, 0.0, 0.008])  # 8 mm up, inside the body
    edit.move_joint("elbow_l", delta)
    edit.save(edited)
    assert cli_main(["model", "import", str(edited), "--out", str(m2)]) == 0
    assert "moved joints: elbow_l" in capsys.readouterr().out
    assert cli_main(["info", "--model", str(m2), "--json"]) == 0
    info = np.array(json.loads(capsys.readouterr().out)["rest_joints_m"]["elbow_l"])

    app = RigApp(gui.server, load_model(m2), m2, selected="elbow_l")
    page, _ = gui.open()
    j = app.names.index("elbow_l")
    before = rest_joints(model_data)[j]
    drawn = np.asarray(app.joint_handles[j].position)  # the sphere as the scene has it (sent to the page)
    np.testing.assert_allclose(drawn, before + delta, atol=2e-5)
    np.testing.assert_allclose(drawn, info, atol=2e-5)
    others = np.delete(np.arange(len(app.names)), j)
    shown = np.stack([h.position for h in app.joint_handles])[others]
    np.testing.assert_allclose(shown, rest_joints(model_data)[others], atol=2e-5)  # the other joints did not move
    x, y, z = np.round(info * 1e3)
    wait_for(lambda: _panel_says(page, f"rest position {x:.0f}, {y:.0f}, {z:.0f} mm"), 30,
             "the new rest position in the panel")  # fmt: skip
    assert _panel_says(page, "Rig bound")  # imported rebound: nothing left to rebind
