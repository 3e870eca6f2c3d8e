"""`goatlab synth`: dataset layout, splits, physics of the fused scans and masks, landmarks on the
scan, poses on the ground without interpenetration, and determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from goatlab.capture import read_cameras, read_frame
from goatlab.eval.metrics import accuracy_stats, self_intersecting_faces
from goatlab.io.landmarks import read_landmarks
from goatlab.io.meshes import load_mesh
from goatlab.measure.goat import measure_model_mesh
from goatlab.model import ModelData
from goatlab.synth.dataset import SynthConfig, write_dataset
from goatlab.synth.herd import rest_mesh, sample_herd, template_correspondence
from goatlab.synth.sequences import CATEGORIES, pose_goat, sequence


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, model_data: ModelData) -> Path:
    out = tmp_path_factory.mktemp("synth")
    write_dataset(out, model_data, SynthConfig(goats=3, seed=5, frames=1, views=8, categories=("standing",)))
    return out


def _frames(root: Path) -> list[Path]:
    index = json.loads((root / "index.json").read_text())
    return [root / f["path"] for f in index["frames"]]


def test_layout_and_splits(dataset: Path) -> None:
    index = json.loads((dataset / "index.json").read_text())
    assert index["format"] == "goatlab.synth-index/1" and len(index["goats"]) == 3 and len(index["frames"]) == 3
    splits = {g["id"]: g["split"] for g in index["goats"]}
    assert set(splits.values()) == {"train", "test"}
    for g in index["goats"]:
        assert g["shape_split"] == ("in_shape" if g["split"] == "train" else "out_of_shape")
    train = {f["goat"] for f in index["frames"] if splits[f["goat"]] == "train"}
    test = {f["goat"] for f in index["frames"] if splits[f["goat"]] == "test"}
    assert train and test and not train & test  # disjoint by goat
    for frame in _frames(dataset):
        for rel in ("scan.ply", "scan.landmarks.json", "cameras.json", "gt/mesh.ply", "gt/rest.ply", "gt/landmarks.json",
                    "gt/measurements.json", "gt/params.json"):  # fmt: skip
            assert (frame / rel).is_file(), rel
        cams = read_cameras(frame / "cameras.json")
        assert len(cams) == 8
        for cam in cams:
            view = read_frame(frame / "views" / cam.name)
            assert view.depth.shape == (576, 640) and view.color.shape == (576, 640, 3)


def test_fused_scans_cover_the_goat_within_a_few_mm(dataset: Path) -> None:
    for frame in _frames(dataset):
        stats = accuracy_stats(load_mesh(frame / "scan.ply", units="m"), load_mesh(frame / "gt/mesh.ply", units="m"))
        print(f"{frame.parent.name}/{frame.name}: completeness {100 * stats['completeness']:.1f} %, "
              f"mean {stats['mean_mm']:.2f} mm, p95 {stats['p95_mm']:.2f} mm")  # fmt: skip
        assert stats["completeness"] > 0.8 and stats["mean_mm"] < 5.0 and stats["p95_mm"] < 15.0


def test_masks_match_the_goat(dataset: Path) -> None:
    frame = _frames(dataset)[0]
    gt = load_mesh(frame / "gt/mesh.ply", units="m")
    for cam in read_cameras(frame / "cameras.json"):
        view = read_frame(frame / "views" / cam.name)
        valid = (view.depth > 0) & view.mask
        if valid.sum() < 200:
            continue
        pts = cam.intrinsics.unproject(view.depth.astype(np.float64) / 1000.0)[valid]
        world = pts @ cam.camera_to_world[:3, :3].T + cam.camera_to_world[:3, 3]
        sample = world[:: max(1, len(world) // 3000)]
        _, d, _ = trimesh.proximity.closest_point(gt, sample)
        # Masked readings lie on the goat (a few flying pixels at the outline aside).
        assert np.median(d) < 0.005 and np.mean(d < 0.03) > 0.95, cam.name


def test_landmarks_lie_on_the_scan(dataset: Path) -> None:
    for frame in _frames(dataset):
        scan = load_mesh(frame / "scan.ply", units="m")
        lms = read_landmarks(frame / "scan.landmarks.json")
        placed = lms.placed_positions()
        assert len(placed) >= 20
        _, d, _ = trimesh.proximity.closest_point(scan, np.stack(list(placed.values())))
        assert d.max() < 1e-4
        gt = read_landmarks(frame / "gt/landmarks.json").placed_positions()
        err = [np.linalg.norm(placed[n] - gt[n]) for n in placed]
        assert np.median(err) < 0.01


def test_ground_truth_measurements_are_goatlab_measure(dataset: Path, model_data: ModelData) -> None:
    frame = _frames(dataset)[0]
    rest = load_mesh(frame / "gt/rest.ply", units="m")
    stored = json.loads((frame / "gt/measurements.json").read_text())
    m = measure_model_mesh(model_data, rest.vertices)
    assert stored["body_height"] == pytest.approx(m.body_height, abs=0.01)


def test_poses_stand_on_the_ground_without_interpenetration(model_data: ModelData) -> None:
    corr = template_correspondence(model_data)
    goat = sample_herd(1, np.random.default_rng(11), model_data)[0]
    rest = rest_mesh(goat, model_data, corr)
    rng = np.random.default_rng(2)
    for category in CATEGORIES:
        seq = sequence(category, 3, rng)
        for frame in (seq[0], seq[-1]):
            v, _ = pose_goat(model_data, rest, frame)
            assert abs(v[:, 2].min()) < 1e-9
            assert len(self_intersecting_faces(v, model_data.f)) <= len(model_data.f) // 500, category
        # Consecutive frames of a motion are close (a sequence, not independent poses).
        assert np.abs(seq[1].pose - seq[0].pose).max() < 0.8


def test_rest_shapes_do_not_interpenetrate(model_data: ModelData) -> None:
    corr = template_correspondence(model_data)
    for goat in sample_herd(4, np.random.default_rng(0), model_data):
        v = rest_mesh(goat, model_data, corr)
        assert len(self_intersecting_faces(v, model_data.f)) == 0, goat.goat_id


def test_out_of_shape_detail_is_outside_the_shape_space(model_data: ModelData) -> None:
    corr = template_correspondence(model_data)
    goat = sample_herd(1, np.random.default_rng(4), model_data)[0]
    v = rest_mesh(goat, model_data, corr) - model_data.v_template
    basis = model_data.shapedirs.reshape(-1, model_data.num_betas).astype(np.float64)
    coef, *_ = np.linalg.lstsq(basis, v.reshape(-1), rcond=None)
    residual = v.reshape(-1) - basis @ coef
    rms = np.sqrt((residual.reshape(-1, 3) ** 2).sum(1).mean())
    assert 0.001 < rms < 0.02  # millimetres of individual detail the PCA cannot express


def test_same_seed_same_data(tmp_path, model_data: ModelData) -> None:
    cfg = SynthConfig(goats=1, seed=3, frames=2, views=3, categories=("walking",), fuse=True)
    write_dataset(tmp_path / "a", model_data, cfg)
    write_dataset(tmp_path / "b", model_data, cfg)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) > 10
    for rel in files:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
