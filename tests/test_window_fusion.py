"""Model-guided fusion of a walking goat: the skinning warp's round trip, the point field's surface,
a short synthetic walk fused through the fitted model, and ``goatlab fuse --window``'s refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from goatlab.capture.fusion import fuse_depth_views
from goatlab.capture.point_tsdf import points_to_mesh
from goatlab.cli import main
from goatlab.eval.metrics import accuracy_stats
from goatlab.eval.metrics import nearest_distances
from goatlab.fit.canonical_align import align_to_reference, near_model
from goatlab.fit.optimise import FitParams
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.skinning_field import skinning_field
from goatlab.fit.window_dataset import dataset_windows
from goatlab.fit.window_fusion import fuse_window, fused_indices
from goatlab.io.errors import GoatlabInputError
from goatlab.model import GoatModel
from goatlab.synth.herd import sample_herd
from goatlab.synth.rig_views import walk_cases


@pytest.fixture(scope="module")
def goat_model(model_data) -> GoatModel:
    return GoatModel(model_data)


def test_skinning_field_round_trip(goat_model: GoatModel) -> None:
    """Points near a bent goat's surface go to the rest pose and back to within 0.1 mm; a vertex lands on
    its rest place."""
    params = FitParams.zeros(goat_model)
    rng = np.random.default_rng(0)
    params.pose[:] = torch.as_tensor(rng.normal(0.0, 0.15, params.pose.shape), dtype=params.pose.dtype)
    params.orient[:] = torch.tensor([[0.0, 0.0, 0.7]])
    with torch.no_grad():
        out = params.forward(goat_model)
    posed, rest = out.vertices[0].double().numpy(), out.v_shaped[0].double().numpy()
    field = skinning_field(goat_model, params, posed, rest)
    mesh = trimesh.Trimesh(posed, goat_model.data.f, process=False)
    pick = rng.choice(len(posed), 2000, replace=False)
    p = posed[pick] + 0.005 * mesh.vertex_normals[pick]
    q, n = field.to_canonical(p, mesh.vertex_normals[pick])
    back = np.linalg.norm(field.to_posed(q) - p, axis=1)
    assert np.percentile(back, 99) < 1e-4
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    on, _ = field.to_canonical(posed[pick])
    assert np.median(np.linalg.norm(on - rest[pick], axis=1)) < 1e-3


def test_point_field_surface() -> None:
    """Dense oriented points of a sphere give its surface to a tenth of a millimetre; half of them give
    half a sphere, not a closed one."""
    sphere = trimesh.creation.icosphere(5, 0.2)
    p, face = trimesh.sample.sample_surface(sphere, 200_000, seed=0)
    mesh = points_to_mesh(p, sphere.face_normals[face])
    err = np.abs(np.linalg.norm(mesh.vertices, axis=1) - 0.2)
    assert err.mean() < 1e-4
    low = p[:, 2] < 0.0
    half = points_to_mesh(p[low], sphere.face_normals[face][low])
    assert half.vertices[:, 2].max() < 0.012
    with pytest.raises(GoatlabInputError, match="point fusion"):
        points_to_mesh(p[:3], sphere.face_normals[face][:3])


def test_alignment_undoes_a_smooth_misfit(goat_model: GoatModel) -> None:
    """A capture's canonical points bent off the reference's by a smooth 2-7 mm displacement come back
    to within a millimetre where the reference saw them (0.1 mm measured) and next to it, where it did
    not (the surface the target lacks moves with the matched surface round it: 4.5 -> 0.2 mm); far
    from every match they stay; a point far from the model is dropped."""
    with torch.no_grad():
        rest = FitParams.zeros(goat_model).forward(goat_model).v_shaped[0].double().numpy()
    mesh = trimesh.Trimesh(rest, goat_model.data.f, process=False)
    p, face = trimesh.sample.sample_surface(mesh, 60_000, seed=1)
    q, face_q = trimesh.sample.sample_surface(mesh, 60_000, seed=2)
    target = p[:, 0] < np.median(p[:, 0])
    bend = 0.005 * np.stack([np.sin(q[:, 0] / 0.3), np.cos(q[:, 0] / 0.3), 0.5 + 0.5 * np.sin(q[:, 1] / 0.1)], axis=1)
    got = align_to_reference(q + bend, mesh.face_normals[face_q], p[target], mesh.face_normals[face][target], rest)
    before = 1000 * nearest_distances(q + bend, mesh)
    after = 1000 * nearest_distances(got.points, mesh)
    x0 = np.median(p[:, 0])
    seen, beside, away = q[:, 0] < x0 - 0.03, (q[:, 0] > x0) & (q[:, 0] < x0 + 0.03), q[:, 0] > x0 + 0.15
    assert np.median(before[seen]) > 3.0 and np.median(after[seen]) < 1.0
    assert np.median(before[beside]) > 3.0 and np.median(after[beside]) < 1.0
    assert np.allclose(after[away], before[away], atol=1e-4)
    assert 0.3 < got.matched < 0.7 and got.moved_mm > 0.5
    far = near_model(np.array([rest[0], rest[0] + [0.0, 0.0, 0.05]]), rest, 25.0)
    assert far.tolist() == [True, False]


def test_walk_fused_through_the_model(model_data, goat_model: GoatModel) -> None:
    """Three captures of a goat walking past the corridor (30 a second) fused through the fitted model
    (tracked fits refined, aligned to the middle one): 3 points more complete than the middle capture's
    own TSDF scan at least (95.1 % against 89.5 % measured), its mean error under 0.8 mm (0.50 mm
    measured, the TSDF scan's 1.18 mm)."""
    rng = np.random.default_rng(3)
    goat = sample_herd(1, rng, model_data)[0]
    cases = walk_cases(model_data, goat, 3, 30.0, "corridor", rng)
    fused = fuse_window([c.frame for c in cases], FrameFitter(goat_model))
    assert fused.reference == 1 and [c.start for c in fused.captures][0] == "cold"
    assert [c.moved_mm is None for c in fused.captures] == [False, True, False]
    assert all(c.fused for c in fused.captures) and not fused.captures[0].refined
    truth = cases[1]
    views = [(f.depth, None, f.intrinsics, truth.frame.cameras[n].camera_to_world) for n, f in truth.frame.frames.items()]
    single = accuracy_stats(fuse_depth_views(views, masks=[truth.masks[n] for n in truth.frame.frames]), truth.gt_mesh)
    window = accuracy_stats(fused.posed, truth.gt_mesh)
    assert window["completeness"] > single["completeness"] + 0.03
    assert window["mean_mm"] < 0.8
    assert len(fused.canonical.vertices) == len(fused.posed.vertices)


def test_fuse_window_refusals(tmp_path, capsys) -> None:
    """``--window 0`` and ``--stride 0`` are refused in one line before any work; a window longer than
    every pass too (a strided one spans its captures and those between)."""
    assert main(["fuse", str(tmp_path / "a.mkv"), "--rig", "rig.json", "--out", str(tmp_path / "o"),
                 "--window", "0"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "--window must be at least 1" in err and "Traceback" not in err
    assert main(["fuse", str(tmp_path / "a.mkv"), "--rig", "rig.json", "--out", str(tmp_path / "o"),
                 "--window", "3", "--stride", "0"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "--stride must be at least 1" in err and "Traceback" not in err
    assert fused_indices(7, 3) == [0, 3, 6] and fused_indices(2, 1) == [0, 1]
    frames = [{"goat": "pass_000", "frame": f"capture_{k:05d}", "index": k, "path": f"pass_000/capture_{k:05d}"}
              for k in (4, 5, 6)]  # fmt: skip
    (tmp_path / "index.json").write_text(json.dumps({"frames": frames}))
    assert dataset_windows(tmp_path, 2) == {"pass_000": [["pass_000/capture_00004", "pass_000/capture_00005"]]}
    with pytest.raises(GoatlabInputError, match="--window 4: .*the longest pass holds 3"):
        dataset_windows(tmp_path, 4)
    assert dataset_windows(tmp_path, 2, stride=2) == {"pass_000": [[f"pass_000/capture_0000{k}" for k in (4, 5, 6)]]}
    with pytest.raises(GoatlabInputError, match=r"--window 3 \(stride 2: 5 captures\).*holds 3"):
        dataset_windows(tmp_path, 3, stride=2)
