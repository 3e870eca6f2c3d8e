"""The annotation library without a browser: scan lists, sessions (place, occluded, unsure, undo, redo,
autosave, resume), refusals that leave files untouched, locks, concurrent edits, ray picking,
MeshLab .pp, assisted-mode proposals, reference pictures."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from goatlab.annotate.dataset import find_scans, landmarks_path_for, list_scans
from goatlab.annotate.lock import ScanLock, ScanLockedError, is_stale, lock_path_for, read_lock
from goatlab.annotate.picking import nearest_to_ray, pick, ray_mesh_hit
from goatlab.annotate.reference import LANDMARK_REGIONS, landmark_label, reference_pictures, reference_views
from goatlab.annotate.scan import load_scan
from goatlab.annotate.saved_set import ConcurrentEditError
from goatlab.annotate.session import AnnotationSession
from goatlab.io.atomic import previous_version_path
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import Landmark, LandmarkSet, read_landmarks, write_landmarks, write_pp
from goatlab.model import DEFAULT_MODEL_PATH, LANDMARK_NAMES, ModelData
from goatlab.render import VIEWS

REPO = Path(__file__).resolve().parents[1]
SYNTH = REPO / "sample_data" / "synth"


def _sphere_scan(path: Path, radius: float = 0.4, scale: float = 1.0, colors: bool = False) -> Path:
    """A sphere 'scan' (metres * scale), optionally with per-vertex colours."""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius * scale)
    if colors:
        rgb = (np.abs(mesh.vertices / mesh.vertices.max()) * 255).astype(np.uint8)
        mesh.visual.vertex_colors = np.concatenate([rgb, np.full((len(rgb), 1), 255, np.uint8)], axis=1)
    mesh.export(path)
    return path


def _down(session: AnnotationSession, x: float = 0.0, y: float = 0.0) -> str | None:
    """Click straight down at (x, y) onto the sphere's top."""
    return session.place_at_ray(np.array([x, y, 2.0]), np.array([0.0, 0.0, -1.0])).name


def test_list_scans_of_the_synthetic_layout_and_of_a_folder(tmp_path) -> None:
    root = tmp_path / "synth"
    shutil.copytree(SYNTH / "goat_000", root / "goat_000", ignore=shutil.ignore_patterns("views", "gt"))
    statuses = list_scans(root)
    assert [s.label for s in statuses] == ["goat_000/standing_00", "goat_000/walking_00"]
    truth = read_landmarks(statuses[0].landmarks)
    assert statuses[0].decided == len(truth) == 32 and statuses[0].done
    assert statuses[0].counts["occluded"] == sum(lm.status == "occluded" for lm in truth)
    assert "32/32" in statuses[0].summary()
    folder = tmp_path / "folder"
    folder.mkdir()
    _sphere_scan(folder / "b.ply")
    _sphere_scan(folder / "a.obj")
    (folder / "notes.txt").write_text("not a scan")
    assert [p.name for p in find_scans(folder)] == ["a.obj", "b.ply"]
    assert [s.summary() for s in list_scans(folder)] == ["a.obj  0/32", "b.ply  0/32"]
    assert landmarks_path_for(folder / "b.ply") == folder / "b.landmarks.json"
    (tmp_path / "empty").mkdir()
    with pytest.raises(GoatlabInputError, match="no scans found"):
        find_scans(tmp_path / "empty")


def test_session_places_in_order_autosaves_undoes_and_resumes(tmp_path) -> None:
    scan = _sphere_scan(tmp_path / "goat.ply")
    lm_path = tmp_path / "goat.landmarks.json"
    with AnnotationSession(scan) as s:
        assert s.current == "nose" and s.decided == 0 and not lm_path.exists()
        assert _down(s) == "nose"
        saved = read_landmarks(lm_path)
        assert saved.scan == "goat.ply" and saved["nose"].status == "placed"
        np.testing.assert_allclose(saved["nose"].position, [0, 0, 0.4], atol=5e-3)  # the sphere's top
        assert s.current == "eye_l"
        assert s.place_at_ray(np.array([5.0, 5.0, 2.0]), np.array([0.0, 0.0, -1.0])).name is None  # a miss
        assert s.mark_occluded() == "eye_l" and s.current == "eye_r"
        assert s.toggle_unsure() == "nose"  # the current has no position: the one placed last
        assert read_landmarks(lm_path)["nose"].status == "unsure"
        assert s.undo() == "nose" and read_landmarks(lm_path)["nose"].status == "placed"
        assert s.redo() == "nose" and read_landmarks(lm_path)["nose"].status == "unsure"
        # Select a placed landmark to place it again; the next unplaced comes up after it.
        s.select("nose")
        _down(s, 0.1, 0.05)
        assert s.get("nose").status == "placed" and s.current == "eye_r"
        assert previous_version_path(lm_path).is_file()  # the version before the last change
        assert s.undo() == "nose" and s.get("nose").status == "unsure"
        s.undo()
        s.undo()  # back to nose placed and eye_l not annotated
        assert s.get("eye_l") is None and s.can_redo
        _down(s, -0.1)  # a new change drops the redo stack
        assert not s.can_redo
        state = s.landmark_set()
    with AnnotationSession(scan) as resumed:
        assert resumed.landmark_set() == state and resumed.current == resumed.next_unplaced()


def test_all_placed_then_current_is_none(tmp_path) -> None:
    with AnnotationSession(_sphere_scan(tmp_path / "g.ply")) as s:
        for _ in LANDMARK_NAMES:
            s.mark_occluded()
        assert s.current is None and s.decided == 32
        with pytest.raises(GoatlabInputError, match="select one"):
            s.place(np.zeros(3))


def test_millimetre_scan_keeps_its_units_in_the_file(tmp_path) -> None:
    scan = _sphere_scan(tmp_path / "mm.ply", scale=1000.0)
    with AnnotationSession(scan) as s:
        assert s.scan.units == "mm"
        s.place_at_ray(np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, -1.0]))  # the ray is in metres
    data = json.loads((tmp_path / "mm.landmarks.json").read_text())
    assert data["units"] == "mm" and data["landmarks"][0]["position"][2] == pytest.approx(400, abs=5)


def test_refusals_leave_every_file_untouched(tmp_path) -> None:
    scan = _sphere_scan(tmp_path / "goat.ply")
    lm_path = tmp_path / "goat.landmarks.json"
    write_landmarks(lm_path, LandmarkSet([Landmark("nose", "placed", np.array([0, 0, 0.4]))], "m", "other.ply"))
    before = lm_path.read_bytes()
    with pytest.raises(GoatlabInputError, match="written for the scan 'other.ply'"):
        AnnotationSession(scan)
    assert lm_path.read_bytes() == before and not lock_path_for(lm_path).exists()
    not_a_scan = tmp_path / "notes.ply"
    not_a_scan.write_text("hello")
    with pytest.raises(GoatlabInputError, match="notes.ply"):
        AnnotationSession(not_a_scan)
    with pytest.raises(GoatlabInputError, match="unsupported"):
        AnnotationSession(tmp_path / "goat.landmarks.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["goat.landmarks.json", "goat.ply", "notes.ply"]


def test_lock_refuses_a_second_session_and_stale_locks_are_taken_over(tmp_path) -> None:
    scan = _sphere_scan(tmp_path / "goat.ply")
    lock_file = tmp_path / "goat.landmarks.lock"
    first = AnnotationSession(scan, holder="anna")
    info = read_lock(lock_file)
    assert info["holder"] == "anna" and info["pid"] == os.getpid() and not is_stale(info)
    with pytest.raises(ScanLockedError, match="anna"):
        AnnotationSession(scan, holder="ben")
    assert list_scans(tmp_path)[0].locked_by.startswith("anna on ")
    first.close()
    assert not lock_file.exists()
    # A lock whose process died on this host is stale.
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    ScanLock(lock_file, "carl").acquire()
    stale = read_lock(lock_file) | {"pid": int(dead.stdout)}
    lock_file.write_text(json.dumps(stale))
    with AnnotationSession(scan, holder="ben") as s:
        assert read_lock(lock_file)["holder"] == "ben"
        # An old lock is stale whatever its host; and a session whose lock was taken over cannot save.
        lock_file.write_text(json.dumps(read_lock(lock_file) | {"host": "elsewhere", "time": time.time() - 13 * 3600}))
        with AnnotationSession(scan, holder="dora"):
            with pytest.raises(ScanLockedError, match="dora"):
                s.mark_occluded()
            assert not (tmp_path / "goat.landmarks.json").exists()


def test_a_file_changed_underneath_is_not_overwritten(tmp_path) -> None:
    scan = _sphere_scan(tmp_path / "goat.ply")
    lm_path = tmp_path / "goat.landmarks.json"
    with AnnotationSession(scan) as s:
        _down(s)
        theirs = LandmarkSet([Landmark("poll", "occluded")], "m", "goat.ply")
        write_landmarks(lm_path, theirs, keep_previous=False)  # someone edits it without the lock
        with pytest.raises(ConcurrentEditError, match="changed on disk"):
            s.mark_occluded()
        assert read_landmarks(lm_path) == theirs  # their edit survives
        assert s.get("eye_l") is None and s.get("nose").status == "placed"  # the refused change is not kept


def test_picking_on_meshes_and_point_clouds(tmp_path) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    hit = ray_mesh_hit(sphere, [0, -3, 0.1], [0, 1, 0])
    assert hit is not None and hit[1] == pytest.approx(-np.sqrt(0.25 - 0.01), abs=2e-3)  # the near side
    assert ray_mesh_hit(sphere, [0, -3, 0.0], [0, -1, 0]) is None  # pointing away
    points = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.004], [0.0, 2.0, -0.001], [0.0, -1.0, 0.0], [0.5, 1.0, 0.0]])
    assert nearest_to_ray(points, [0, -0.5, 0], [0, 1, 0], tolerance=0.01) == 0  # front-most within tolerance
    assert nearest_to_ray(points, [0, 0.5, 0], [0, 1, 0], tolerance=0.01, front=False) == 2  # nearest the ray
    assert nearest_to_ray(points, [0, 0, 1], [0, 1, 0], tolerance=0.01) is None
    cloud = tmp_path / "cloud.ply"
    trimesh.PointCloud(sphere.vertices).export(cloud)
    scan = load_scan(cloud)
    assert not scan.is_mesh
    picked = pick(scan, np.array([0.0, -3.0, 0.0]), np.array([0.0, 1.0, 0.0]), tolerance=0.05)
    assert picked is not None and picked[1] < -0.45 and any(np.array_equal(picked, v) for v in scan.vertices)


def test_scan_colours_are_read(tmp_path) -> None:
    path = _sphere_scan(tmp_path / "c.ply", colors=True)
    scan = load_scan(path)
    expected = trimesh.load(path, process=False).visual.vertex_colors[:, :3]
    assert scan.is_mesh and scan.colors is not None and np.array_equal(scan.colors, expected)
    assert load_scan(_sphere_scan(tmp_path / "plain.obj")).colors is None


def test_pp_export_and_import_round_trip_and_refuse_other_units(tmp_path) -> None:
    scan = _sphere_scan(tmp_path / "goat.ply")
    with AnnotationSession(scan) as s:
        _down(s)
        s.mark_occluded()
        _down(s, 0.05, 0.05)
        s.toggle_unsure()
        state = s.landmark_set()
        pp = s.export_pp(tmp_path / "goat.pp")
        with pytest.raises(GoatlabInputError, match="ends in .pp"):
            s.export_pp(scan)
    shutil.copy(scan, tmp_path / "copy.ply")
    with AnnotationSession(tmp_path / "copy.ply") as other:
        with pytest.raises(GoatlabInputError, match="written for the scan 'goat.ply'"):
            other.import_pp(pp)
    (tmp_path / "goat.landmarks.json").unlink()
    with AnnotationSession(scan) as fresh:
        assert fresh.import_pp(pp) == 3
        imported = [dataclasses.replace(lm, source="imported") for lm in state]  # a session's import says so
        assert fresh.landmark_set() == dataclasses.replace(state, landmarks=imported) and fresh.current == "ear_base_l"
        assert fresh.undo() is not None and fresh.decided == 0  # one undoable step
        mm = LandmarkSet([Landmark("nose", "placed", np.array([0.0, 0.0, 400.0]))], "mm", "goat.ply")
        write_pp(tmp_path / "mm.pp", mm)  # numbers in millimetres, read as the scan's metres
        with pytest.raises(GoatlabInputError, match="off the scan"):
            fresh.import_pp(tmp_path / "mm.pp")
        assert fresh.decided == 0


def test_assisted_mode_hook_proposes_only_what_is_missing(tmp_path) -> None:
    with AnnotationSession(_sphere_scan(tmp_path / "goat.ply")) as s:
        _down(s)
        asked = {}

        def proposer(scan, placed: LandmarkSet) -> dict[str, np.ndarray]:
            asked["placed"] = placed.names
            return {"nose": np.array([9.0, 9, 9]), "eye_l": np.array([0.0, 0, 0.9]), "poll": np.array([0.0, 0.8, 0])}

        proposals = s.propose(proposer)
        assert asked["placed"] == ("nose",) and set(proposals) == {"eye_l", "poll"}  # nose is annotated
        np.testing.assert_allclose(proposals["eye_l"], [0, 0, 0.4], atol=5e-3)  # snapped onto the scan
        assert s.accept_proposals(["poll"]) == ["poll"] and s.get("poll").status == "placed"
        assert set(s.proposals) == {"eye_l"}
        s.undo()
        assert s.get("poll") is None


def test_regions_labels_and_reference_views(model_data: ModelData) -> None:
    assert tuple(LANDMARK_REGIONS) == LANDMARK_NAMES
    assert LANDMARK_REGIONS["teat_l"] == "abdomen, udder" and LANDMARK_REGIONS["hock_r"] == "hind limbs"
    assert landmark_label("shoulder_point_l") == "shoulder point (left)" and landmark_label("poll") == "poll"
    views = reference_views(model_data)
    assert set(views) == set(LANDMARK_NAMES) and set(views.values()) <= set(VIEWS) - {"top"}
    assert views["eye_l"] == "left" and views["eye_r"] == "side" and views["pin_l"] in ("rear", "rear_quarter")


def test_reference_picture_is_drawn_once_and_cached(tmp_path) -> None:
    first = reference_pictures(DEFAULT_MODEL_PATH, ["withers"], tmp_path)["withers"]
    stamp = first.stat().st_mtime_ns
    from PIL import Image

    image = np.asarray(Image.open(first).convert("RGB"))
    assert 150 < image.shape[0] < 700 and 150 < image.shape[1] < 900  # cropped to the goat
    red = (image[..., 0] > 180) & (image[..., 1] < 60) & (image[..., 2] < 60)
    assert red.sum() > 20  # the landmark's dot
    assert reference_pictures(DEFAULT_MODEL_PATH, ["withers"], tmp_path)["withers"].stat().st_mtime_ns == stamp


def test_assisted_mode_proposes_and_accepts(tmp_path):
    """The model proposer fills in the landmarks not placed; placing one by hand replaces its proposal."""
    import shutil

    from conftest import REPO

    from goatlab.annotate.session import AnnotationSession
    from goatlab.fit.assist import model_proposer
    from goatlab.io.landmarks import read_landmarks
    from goatlab.model import GoatModel

    src = REPO / "sample_data" / "synth" / "goat_001" / "standing_00"
    shutil.copy(src / "scan.ply", tmp_path / "scan.ply")
    truth = read_landmarks(src / "scan.landmarks.json")
    session = AnnotationSession(tmp_path / "scan.ply", lock=False)
    seen = [lm.name for lm in truth if lm.position is not None]
    seeds, by_hand = seen[:6], seen[-1]
    for name in seeds:
        session.place(truth[name].position, name=name)
    offered = session.propose(model_proposer(GoatModel.load()))
    assert len(offered) > 20 and not set(seeds) & set(offered)
    session.place(truth[by_hand].position, name=by_hand)  # moved by hand
    assert by_hand not in session.proposals
    accepted = session.accept_proposals()
    saved = read_landmarks(tmp_path / "scan.landmarks.json")
    assert set(accepted) <= set(saved.names) and saved[by_hand].position is not None
    errors = [np.linalg.norm(saved[n].position - truth[n].position) for n in accepted if truth[n].position is not None]
    assert np.median(errors) < 0.01


def _plate_over_plate(hole_radius: float) -> trimesh.Trimesh:
    """A 20 cm plate at z = 0 with a round hole at its centre, over a second plate 20 cm below (a leg
    seen with the other leg behind it): metres."""
    x, y = np.meshgrid(np.linspace(-0.1, 0.1, 81), np.linspace(-0.1, 0.1, 81))
    grid = trimesh.Trimesh(*_grid_mesh(x, y))
    front = grid.copy()
    centres = front.triangles_center
    front.update_faces(np.linalg.norm(centres[:, :2], axis=1) > hole_radius)
    back = grid.copy()
    back.apply_translation([0.0, 0.0, -0.2])
    return trimesh.util.concatenate([front, back])


def _grid_mesh(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, m = x.shape
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    i = np.arange(n * m).reshape(n, m)[:-1, :-1].ravel()
    faces = np.concatenate([np.stack([i, i + 1, i + m], 1), np.stack([i + 1, i + m + 1, i + m], 1)])
    return vertices, faces


def test_a_click_into_a_hole_lands_on_the_surface_round_it_never_behind(tmp_path) -> None:
    from goatlab.annotate.picking import SNAP_RINGS, pick_visible

    path = tmp_path / "plates.ply"
    _plate_over_plate(hole_radius=0.006).export(path)
    scan = load_scan(path)
    down = np.array([0.0, 0.0, -1.0])
    assert ray_mesh_hit(scan.mesh, [0, 0, 1], down)[2] == pytest.approx(-0.2)  # the plain ray: the plate behind
    picked = pick_visible(scan, np.array([0.0, 0.0, 1.0]), down)
    assert picked.refused is None and abs(picked.point[2]) < 1e-6  # the front plate, at the hole's rim
    assert 0.006 <= picked.snap <= SNAP_RINGS[-1] and np.hypot(*picked.point[:2]) == pytest.approx(picked.snap)
    direct = pick_visible(scan, np.array([0.05, 0.0, 1.0]), down)  # on the plate: the hit itself
    assert direct.snap == 0.0 and direct.point == pytest.approx([0.05, 0.0, 0.0], abs=1e-6)
    edge = pick_visible(scan, np.array([0.105, 0.0, 1.0]), down)  # just past the front plate's edge
    assert edge.point is None or edge.point[2] == pytest.approx(-0.2)  # what is seen there, or refused
    assert pick_visible(scan, np.array([0.5, 0.5, 1.0]), down).refused == "That click missed the scan."
    with AnnotationSession(path, units="m") as s:  # the session places what pick_visible picks
        placement = s.place_at_ray(np.array([0.0, 0.0, 1.0]), down)
        assert placement.name == "nose" and abs(s.get("nose").position[2]) < 1e-6 and placement.pick.snap > 0
    # A hole wider than the rings cannot be told from a gap: the surface seen through it is what is picked.
    path_wide = tmp_path / "wide.ply"
    _plate_over_plate(hole_radius=0.05).export(path_wide)
    assert pick_visible(load_scan(path_wide), np.array([0.0, 0.0, 1.0]), down).point[2] == pytest.approx(-0.2)


def test_the_undo_history_survives_a_restart_and_is_dropped_for_another_file(tmp_path) -> None:
    from goatlab.annotate.history import history_path_for
    from goatlab.annotate.resume import known_annotators, read_resume, write_resume

    scan = _sphere_scan(tmp_path / "goat.ply")
    with AnnotationSession(scan) as s:
        _down(s)
        s.mark_occluded()
        s.move("nose", s.get("nose").position + [0.0, 0.0, 0.0])
        s.undo()  # the move: on the redo stack
    with AnnotationSession(scan) as s:  # as after a crash: a new process, the same files
        assert s.can_undo and s.can_redo
        assert s.undo() == "eye_l" and s.get("eye_l") is None
        assert s.undo() == "nose" and s.get("nose") is None and not s.can_undo
        assert s.redo() == "nose" and s.get("nose").source == "clicked"
    lm_path = tmp_path / "goat.landmarks.json"
    write_landmarks(lm_path, LandmarkSet([Landmark("withers", "occluded")], "m", "goat.ply"))  # edited elsewhere
    with AnnotationSession(scan) as s:
        assert not s.can_undo and not s.can_redo  # a history of another file is not applied to this one
    assert json.loads(history_path_for(lm_path).read_text())["format"] == "goatlab.annotate-history/1"
    assert read_resume(tmp_path, "anna") is None
    write_resume(tmp_path, "anna", scan)
    assert read_resume(tmp_path, "anna") == scan.resolve() and read_resume(tmp_path, "ben") is None
    assert known_annotators(tmp_path) == ["anna"]
    write_resume(tmp_path, "ben", scan)
    resumed = tmp_path / ".goatlab" / "annotate.ben.json"
    os.utime(resumed, ns=(resumed.stat().st_mtime_ns + 10**9,) * 2)  # ben opened a scan after anna
    (tmp_path / ".goatlab" / "annotate.x.json").write_text("{")  # half-written: no one
    assert known_annotators(tmp_path) == ["ben", "anna"]  # the last to open a scan first


def test_hotkeys_file_changes_keys_and_refuses_bad_ones(tmp_path) -> None:
    from goatlab.ui.hotkeys import ACTIONS, load_hotkeys

    keys = {h.action: h for h in load_hotkeys()}
    assert set(keys) == set(ACTIONS) and keys["undo"].shown == "Ctrl+Z" and keys["previous_landmark"].modifier == "shift"
    path = tmp_path / "keys.json"
    path.write_text(json.dumps({"format": "goatlab.hotkeys/1", "occluded": "x", "undo": "ctrl+shift+z"}))
    with pytest.raises(GoatlabInputError, match="modifiers are cmd/ctrl, alt and shift"):
        load_hotkeys(path)
    path.write_text(json.dumps({"format": "goatlab.hotkeys/1", "occluded": "x", "undo": "cmd/ctrl+shift+z"}))
    keys = {h.action: h for h in load_hotkeys(path)}
    assert (keys["occluded"].key, keys["undo"].key, keys["undo"].modifier) == ("X", "Z", "cmd/ctrl+shift")
    for bad, message in (({"occluded": "W"}, "moves the camera"), ({"occluded": "F13"}, "not a key viser can bind"),
                         ({"occluded": "U"}, "unsure and occluded are both on U|occluded and unsure are both"),
                         ({"jump": "J"}, "unknown action 'jump'")):  # fmt: skip
        path.write_text(json.dumps({"format": "goatlab.hotkeys/1", **bad}))
        with pytest.raises(GoatlabInputError, match=message):
            load_hotkeys(path)


def test_after_kill_9_the_annotator_is_back_on_the_scan_with_the_undo_history(tmp_path) -> None:
    """A process that annotates (as the app does: the open scan recorded, each change saved) is
    killed with SIGKILL; the next one finds the scan and undoes what the killed one did."""
    import signal

    from goatlab.annotate.resume import read_resume

    scan = _sphere_scan(tmp_path / "goat.ply")
    script = (
        "import sys, time, numpy as np\n"
        "from goatlab.annotate.resume import write_resume\n"
        "from goatlab.annotate.session import AnnotationSession\n"
        f"s = AnnotationSession({str(scan)!r}, holder='anna')\n"
        f"write_resume({str(tmp_path)!r}, 'anna', s.scan.path)\n"
        "s.place_at_ray(np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, -1.0]))\n"
        "s.mark_occluded()\n"
        "print('saved', flush=True)\n"
        "time.sleep(600)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert child.stdout.readline().strip() == "saved"
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    resumed = read_resume(tmp_path, "anna")
    assert resumed == scan.resolve()
    with AnnotationSession(resumed, holder="anna") as s:  # the dead process's lock is stale: taken over
        assert s.decided == 2 and s.can_undo
        assert s.undo() == "eye_l" and s.undo() == "nose" and s.decided == 0
        assert read_landmarks(tmp_path / "goat.landmarks.json").names == ()
