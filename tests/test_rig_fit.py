"""Fitting several calibrated cameras at once: ``fit-rgbd`` of a rig's view folders and recordings, a
camera dropping out, and the refusals that keep a fit from being silently misaligned."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from goatlab.capture.rig_frames import RigFrame
from goatlab.cli import main
from goatlab.model import ModelData

SIDE, TOP = "cam0_side_2.0m", "overhead"


@pytest.fixture(scope="module")
def slow_walk(model_data: ModelData) -> list:
    """Three captures of a doe walking at 0.8 m/s under a side + overhead rig, 15 a second (5 cm apart:
    a rate the tracker keeps up with)."""
    from goatlab.synth.herd import sample_herd
    from goatlab.synth.rig_views import walk_cases

    rng = np.random.default_rng(4)
    return walk_cases(model_data, sample_herd(1, rng, model_data)[0], 3, 15.0, "side+overhead", rng, with_masks=False)


@pytest.fixture(scope="module")
def capture(rig_walk, model_data: ModelData, tmp_path_factory):
    """The first capture as ``goatlab synth`` writes one: views/<camera>/ and cameras.json."""
    from goatlab.synth.rig_views import write_rig_case

    return write_rig_case(tmp_path_factory.mktemp("rig") / "frame", rig_walk[0], model_data)


def _refusal(capsys, argv: list[str], names: str) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and names in err[0], err
    return err[0]


def test_view_folders_are_fitted_at_once_in_the_rigs_world(capture, rig_walk, tmp_path) -> None:
    out = tmp_path / "fit"
    views = [str(capture / "views" / n) for n in (SIDE, TOP)]
    assert main(["fit-rgbd", *views, "--rig", str(capture / "cameras.json"), "--out", str(out)]) == 0
    quality = json.loads((out / "fit.json").read_text())["quality"]
    assert quality["rig"]["cameras"] == [SIDE, TOP] and quality["rig"]["missing"] == {}
    assert set(quality["rig"]["views"]) == {SIDE, TOP}
    # The fitted surface lies on the true one in the world frame (the floor at z = 0), not in a camera's.
    posed = trimesh.load(out / "posed.ply", process=False).vertices
    assert cKDTree(rig_walk[0].gt_mesh.vertices).query(posed)[0].mean() < 0.012
    assert abs(posed[:, 2].min()) < 0.03


def test_recordings_are_matched_by_time_and_a_dropped_frame_fitted_without(slow_walk, tmp_path) -> None:
    from goatlab.synth.rig_views import write_rig_recordings

    paths = write_rig_recordings(tmp_path / "rec", slow_walk, drop={TOP: {1}})
    out = tmp_path / "fit"
    assert main(["fit-rgbd", *map(str, paths), "--rig", str(tmp_path / "rec" / "rig.json"), "--out", str(out)]) == 0
    rows = json.loads((out / "frames.json").read_text())["frames"]
    assert [r["frame"] for r in rows] == ["00000", "00001", "00002"]
    assert [r["views"] for r in rows] == [[SIDE, TOP], [SIDE], [SIDE, TOP]]
    assert TOP in rows[1]["missing"] and rows[0]["missing"] == {}
    assert not rows[0]["warm"] and all(r["warm"] for r in rows[1:])  # tracked on rig captures


def _rewritten(src, dst, change) -> str:
    doc = json.loads(src.read_text())
    change(doc["cameras"])
    dst.write_text(json.dumps(doc))
    return str(dst)


def _turned(cameras: list[dict]) -> None:
    """The side camera turned 6 degrees about the world's x axis (knocked since calibration)."""
    from scipy.spatial.transform import Rotation

    m = np.array(cameras[0]["camera_to_world"])
    m[:3, :3] = Rotation.from_euler("x", 6, degrees=True).as_matrix() @ m[:3, :3]
    cameras[0]["camera_to_world"] = m.tolist()


def test_a_rig_that_does_not_match_its_frames_is_refused(capture, tmp_path, capsys) -> None:
    views = [str(capture / "views" / n) for n in (SIDE, TOP)]
    out = ["--out", str(tmp_path / "fit")]
    rig = capture / "cameras.json"
    _refusal(capsys, ["fit-rgbd", *views, *out], "--rig")
    _refusal(capsys, ["fit-rgbd", views[0], str(capture / "views" / "nope"), "--rig", str(rig), *out], "'nope' is not in")
    _refusal(capsys, ["fit-rgbd", views[0], views[0], "--rig", str(rig), *out], "two paths of camera")
    focal = _rewritten(rig, tmp_path / "focal.json", lambda cams: cams[1]["intrinsics"].update(fx=cams[1]["intrinsics"]["fx"] + 5))
    assert "fx" in _refusal(capsys, ["fit-rgbd", *views, "--rig", focal, *out], f"camera '{TOP}'")
    moved = _rewritten(rig, tmp_path / "moved.json", _turned)
    assert "calibrate again" in _refusal(capsys, ["fit-rgbd", *views, "--rig", moved, *out], f"camera '{SIDE}'")
    kp = tmp_path / "kp.json"
    kp.write_text("{}")
    _refusal(capsys, ["fit-rgbd", *views, "--rig", str(rig), "--keypoints", str(kp), *out], "single camera")
    assert not (tmp_path / "fit").exists()


def test_recordings_out_of_sync_are_refused(rig_walk, tmp_path, capsys) -> None:
    from goatlab.synth.rig_views import write_rig_recordings

    paths = write_rig_recordings(tmp_path / "rec", rig_walk[:2], offset_ms={TOP: 15.0})
    line = _refusal(capsys, ["fit-rgbd", *map(str, paths), "--rig", str(tmp_path / "rec" / "rig.json"), "--out",
                             str(tmp_path / "fit")], "sync fault")  # fmt: skip
    assert "15.0 ms" in line and not (tmp_path / "fit").exists()


def test_a_view_from_another_moment_is_graded_poor_not_silently_fitted(rig_walk, model_data: ModelData) -> None:
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.fit.rig_observation import observe_rig
    from goatlab.model import GoatModel

    first, last = rig_walk[0].frame, rig_walk[2].frame  # 0.4 m of walking apart
    mixed = RigFrame({SIDE: first.frames[SIDE], TOP: last.frames[TOP]}, first.cameras)
    fit = FrameFitter(GoatModel(model_data)).fit(observe_rig(mixed))
    assert fit.quality["flag"] != "good"
    assert any("out of sync" in r for r in fit.quality["reasons"])


def test_a_camera_dropping_out_and_back_is_tracked_through(slow_walk, model_data: ModelData) -> None:
    """A capture without the overhead camera, and the next with it again, are tracked, not re-placed:
    the start moves by each camera's own points (the centroid of all points jumps when a camera drops)."""
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.model import GoatModel

    fitter = FrameFitter(GoatModel(model_data))
    first = fitter.next_fit(slow_walk[0].frame, None, np.inf)
    side_only = slow_walk[1].frame
    side_only = RigFrame({SIDE: side_only.frames[SIDE]}, side_only.cameras, {TOP: "dropped"})
    dropped = fitter.next_fit(side_only, first.fit, first.fit.metrics["chamfer"])
    back = fitter.next_fit(slow_walk[2].frame, dropped.fit, first.fit.metrics["chamfer"], before=first.fit)
    assert (first.start, dropped.start, back.start) == ("cold", "tracked", "tracked")
    assert dropped.fit.rig["cameras"] == [SIDE] and back.fit.rig["cameras"] == [SIDE, TOP]
