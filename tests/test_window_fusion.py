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
from goatlab.fit.optimise import FitParams
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.skinning_field import skinning_field
from goatlab.fit.window_dataset import dataset_windows
from goatlab.fit.window_fusion import fuse_window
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


def test_walk_fused_through_the_model(model_data, goat_model: GoatModel) -> None:
    """Three captures of a goat walking past the corridor (30 a second) fused through the fitted model:
    more complete than the middle capture's own TSDF scan, its mean error under 1.2 mm (0.6 mm measured)."""
    rng = np.random.default_rng(3)
    goat = sample_herd(1, rng, model_data)[0]
    cases = walk_cases(model_data, goat, 3, 30.0, "corridor", rng)
    fused = fuse_window([c.frame for c in cases], FrameFitter(goat_model))
    assert fused.reference == 1 and [c.start for c in fused.captures][0] == "cold"
    truth = cases[1]
    views = [(f.depth, None, f.intrinsics, truth.frame.cameras[n].camera_to_world) for n, f in truth.frame.frames.items()]
    single = accuracy_stats(fuse_depth_views(views, masks=[truth.masks[n] for n in truth.frame.frames]), truth.gt_mesh)
    window = accuracy_stats(fused.posed, truth.gt_mesh)
    assert window["completeness"] > single["completeness"]
    assert window["mean_mm"] < 1.2
    assert len(fused.canonical.vertices) == len(fused.posed.vertices)


def test_fuse_window_refusals(tmp_path, capsys) -> None:
    """``--window 0`` is refused in one line before any work; a window longer than every pass too."""
    assert main(["fuse", str(tmp_path / "a.mkv"), "--rig", "rig.json", "--out", str(tmp_path / "o"),
                 "--window", "0"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "--window must be at least 1" in err and "Traceback" not in err
    frames = [{"goat": "pass_000", "frame": f"capture_{k:05d}", "index": k, "path": f"pass_000/capture_{k:05d}"}
              for k in (4, 5, 6)]  # fmt: skip
    (tmp_path / "index.json").write_text(json.dumps({"frames": frames}))
    assert dataset_windows(tmp_path, 2) == {"pass_000": [["pass_000/capture_00004", "pass_000/capture_00005"]]}
    with pytest.raises(GoatlabInputError, match="--window 4: .*the longest pass holds 3"):
        dataset_windows(tmp_path, 4)
