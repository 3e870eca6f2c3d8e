"""The single-view detail stage: its basis (smooth, symmetric, zero off the trunk, neck and upper legs),
the subset's forward pass with it, a fit of a doe outside the shape space with and without it, the fit
folder's round trip, tracking and the joint fit keeping it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree

from goatlab.eval import metrics as M
from goatlab.eval.frame_metrics import visible_vertices
from goatlab.fit.fit_dir import FitSource, read_fit_dir
from goatlab.fit.joint import Keyframe, fit_sequence_shape
from goatlab.fit.observation import observe
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.stages import (
    RGBD_STAGES, SINGLE_VIEW_PARAMETERS, SINGLE_VIEW_TERMS, SOLVERS, read_stage_file, single_view_stages, stages_to_json,
)  # fmt: skip
from goatlab.fit.subset import SubsetGoat, spread_vertices
from goatlab.io.errors import GoatlabInputError
from goatlab.measure.goat import measure_path
from goatlab.measure.measurements import MEASUREMENT_KEYS
from goatlab.model import GoatModel
from goatlab.model.detail_basis import DETAIL_JOINTS, cotangent_laplacian
from goatlab.synth.breeds import BREEDS, sample_breed_herd
from goatlab.synth.single_view import single_view_cases


@pytest.fixture(scope="module")
def goat() -> GoatModel:
    return GoatModel.load()


def test_basis_is_smooth_symmetric_and_zero_off_the_region(goat):
    data, basis = goat.data, goat.detail_basis
    f = basis.fields
    assert f.shape == (data.num_vertices, basis.modes) and basis.modes >= 40
    # Zero off the region; the region holds no head, ear, tail or udder vertex and no lower leg.
    assert np.abs(f[~basis.region]).max() == 0.0
    parts = np.asarray([str(n) for n in data.part_names])[np.asarray(data.part_labels)[basis.region]]
    assert not set(parts) & {"head", "ears", "tail", "udder"}
    dominant = np.asarray([str(n) for n in data.joint_names])[np.asarray(data.weights).argmax(axis=1)]
    assert set(dominant[basis.region]) <= set(DETAIL_JOINTS)
    assert not any(n.startswith(("fore_hoof", "hind_hoof", "carpus", "hock")) for n in dominant[basis.region])
    # Each field 1 cm RMS over the region's area, orthogonal; smooth: its Dirichlet energy over its
    # mean square is its eigenvalue, the roughest still a wavelength of over 10 cm.
    lap, mass = cotangent_laplacian(data.v_template.astype(float), np.asarray(data.f))
    area = mass[basis.region].sum()
    gram = f.T @ (mass[:, None] * f) / area / 0.01**2
    np.testing.assert_allclose(gram, np.eye(basis.modes), atol=1e-6)
    rayleigh = np.einsum("nm,nm->m", f, lap @ f) / np.einsum("nm,n,nm->m", f, mass, f)
    np.testing.assert_allclose(rayleigh, basis.eigenvalues, rtol=1e-6)
    assert np.all(np.diff(basis.eigenvalues) >= 0) and basis.eigenvalues[0] > 0
    assert basis.eigenvalues[-1] < (2 * np.pi / 0.10) ** 2  # measured: 1736 1/m^2, a 15 cm wavelength
    # Symmetric: each vertex's value that of the vertex nearest its mirror image, to within what
    # that vertex's offset (4 mm median on this template) allows: measured 1.4-5 % RMS for the
    # ten smoothest fields, 13 % at most (an antisymmetric field would be 140 %).
    v = data.v_template.astype(float)
    _, mirror = cKDTree(v).query(v * [1.0, -1.0, 1.0])
    rms = np.sqrt(((f - f[mirror]) ** 2).mean(axis=0)) / np.sqrt((f**2).mean(axis=0))
    assert rms[:10].max() < 0.08 and rms.max() < 0.25


def test_subset_with_detail_matches_the_full_model(goat):
    sub = SubsetGoat(goat, spread_vertices(goat, 1500))
    gen = torch.Generator().manual_seed(2)
    betas = torch.randn(1, goat.num_betas, generator=gen) * 0.5
    pose = torch.randn(1, goat.num_joints, 3, generator=gen) * 0.2
    detail = torch.randn(1, goat.num_detail, generator=gen)
    transl, scale = torch.tensor([[0.1, -0.2, 1.5]]), torch.tensor([[1.05]])
    full = goat(betas, pose, transl, scale, goat.detail_displacements(detail))
    part = sub(betas, pose, transl, scale, detail)
    torch.testing.assert_close(part.vertices[0], full.vertices[0, torch.as_tensor(sub.vertex_ids)], atol=1e-5, rtol=0)
    plain = goat(betas, pose, transl, scale)
    moved = (full.vertices - plain.vertices).norm(dim=2)[0].numpy()
    assert moved[~goat.detail_basis.region].max() < 1e-6 and moved.max() > 0.01
    torch.testing.assert_close(full.joints, plain.joints)  # the skeleton stays where the betas put it


@pytest.fixture(scope="module")
def moroccan(goat):
    """Two does of a breed far from the Saanen cohort, standing, side camera."""
    rng = np.random.default_rng(7)
    does = sample_breed_herd(BREEDS["moroccan"], 2, rng, goat.data)
    return list(single_view_cases(goat.data, does, ["standing"], 1, rng, views=["side"]))


@pytest.fixture(scope="module")
def fits(goat, moroccan, tmp_path_factory):
    """Each frame fitted by the default schedule and by a stage file without the detail stage."""
    path = tmp_path_factory.mktemp("stages") / "no_detail.json"
    path.write_text(json.dumps(stages_to_json([s for s in RGBD_STAGES if s.name != "detail"])))
    cold, track = single_view_stages(read_stage_file(path, SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS, SOLVERS))
    with_detail, without = FrameFitter(goat), FrameFitter(goat, cold, track)
    assert with_detail.detail and not without.detail
    out = []
    for case in moroccan:
        obs = observe(case.frame)
        out.append((case, obs, with_detail.fit(obs), without.fit(obs), with_detail))
    return out


def test_detail_brings_a_foreign_doe_closer(goat, fits):
    """Measured (seed 7), the shipped wide space: the true chamfer 0.40 and 0.56 mm closer, the seen
    true surface 0.41 and 0.72 mm (with the Saanen-cohort space before it, whose fits had more to
    gain: 0.88 and 1.52, 0.91 and 1.32 mm)."""
    gains, seen_gains = [], []
    for case, obs, with_, without, _ in fits:
        assert without.params.detail.shape[1] == 0 and "detail" not in without.timings_s
        assert with_.params.detail.abs().max() > 0 and with_.timings_s["detail"] > 0
        truth = np.asarray(case.gt_mesh.vertices)
        seen = truth[visible_vertices(obs, truth, np.asarray(case.gt_mesh.vertex_normals))]
        meshes = [trimesh.Trimesh(f.posed_vertices, goat.data.f, process=False) for f in (without, with_)]
        chamfer = [M.chamfer(case.gt_mesh, mesh) for mesh in meshes]
        seen_mm = [M.scan_to_mesh(seen, mesh) for mesh in meshes]
        gains.append(chamfer[0] - chamfer[1])
        seen_gains.append(seen_mm[0] - seen_mm[1])
    assert np.mean(gains) > 0.3 and min(gains) > 0.2, (gains, seen_gains)
    assert np.mean(seen_gains) > 0.4 and min(seen_gains) > 0.25, (gains, seen_gains)


def test_fit_folder_keeps_the_detail(goat, fits, tmp_path):
    case, obs, fit, _, fitter = fits[0]
    out = fit.write(tmp_path / "fit", FitSource("frame"))
    data = json.loads((out / "fit.json").read_text())
    assert len(data["detail"]) == goat.num_detail
    assert [s["name"] for s in data["stages"]] == [s.name for s in RGBD_STAGES]
    assert data["stages"][-1]["free"] == ["detail"] and data["stages"][-1]["run"]["iterations"] > 0
    back = read_fit_dir(out)
    np.testing.assert_allclose(back.detail, fit.params.detail[0].numpy(), rtol=1e-6)
    # The measures of the folder are the fit's, taken from rest.ply, which holds the displacement:
    # the model at the file's betas, detail and scale gives it.
    measured, _ = measure_path(out, goat.data)
    for key in MEASUREMENT_KEYS:
        assert getattr(measured, key) == pytest.approx(getattr(fit.measurements, key), abs=0.05)
        assert getattr(back.measurements, key) == pytest.approx(getattr(fit.measurements, key), abs=1e-6)
    detail = torch.as_tensor(back.detail, dtype=torch.float32)[None]
    rest = goat(torch.as_tensor(back.betas, dtype=torch.float32)[None],
                displacements=goat.detail_displacements(detail)).v_shaped[0].double().numpy() * back.scale  # fmt: skip
    ply = trimesh.load(out / "rest.ply", process=False)
    assert np.abs(np.asarray(ply.vertices) - rest).max() < 1e-5
    plain = goat(torch.as_tensor(back.betas, dtype=torch.float32)[None]).v_shaped[0].double().numpy() * back.scale
    assert np.abs(np.asarray(ply.vertices) - plain).max() > 1e-3
    # A fit without the stage writes no detail key and reads back without one.
    bare = fits[0][3].write(tmp_path / "bare", FitSource("frame"))
    assert "detail" not in json.loads((bare / "fit.json").read_text()) and read_fit_dir(bare).detail is None
    data["detail"] = [1.0, "x"]
    (out / "fit.json").write_text(json.dumps(data))
    with pytest.raises(GoatlabInputError, match="fit.json: 'detail' must be an array of numbers"):
        read_fit_dir(out)


def test_tracking_and_the_joint_fit_keep_the_detail(goat, fits):
    case, obs, fit, _, fitter = fits[0]
    step = fitter.track_step(obs, fit)
    torch.testing.assert_close(step.params.detail, fit.params.detail)
    assert step.measurements == fit.measurements  # the shape (betas, scale, detail) kept, so its measures
    other = fits[1][2]
    keyframes = [Keyframe("a", obs, fit, 0), Keyframe("b", fits[1][1], other, 1)]
    best = min((fit, other), key=lambda f: f.metrics["chamfer"])
    shape = fit_sequence_shape(fitter, keyframes)
    for f in shape.fits:
        torch.testing.assert_close(f.params.detail, best.params.detail)
