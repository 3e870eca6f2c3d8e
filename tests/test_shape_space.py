"""The shape space learned from rest-pose registrations: PCA, per-goat averaging, the model file it
makes, its evaluation (compactness, generalisation, specificity) and the ``shape-space`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from goatlab.cli import main
from goatlab.fit.fit_dir import FitResult, FitSource, write_fit_dir
from goatlab.fit.shape_space import (
    LearnedSpace,
    align_rigid,
    evaluate_space,
    learn_shape_space,
    principal_components,
    project_betas,
)
from goatlab.io.errors import GoatlabInputError
from goatlab.model import GoatModel, ModelData, save_model

GOATS = 12


def _goat_shapes(model: ModelData, n: int, seed: int) -> np.ndarray:
    """(n, N, 3) does of the shipped shape space plus individual relief it cannot express (metres)."""
    rng = np.random.default_rng(seed)
    v = model.v_template.astype(np.float64) + np.einsum("nck,gk->gnc", model.shapedirs.astype(np.float64),
                                                         rng.standard_normal((n, model.num_betas)))  # fmt: skip
    freq, phase = rng.uniform(8.0, 20.0, (n, 1)), rng.uniform(0.0, 2 * np.pi, (n, 1))
    v[:, :, 2] += 0.002 * np.sin(freq * v[:, :, 0] + phase)
    return v


def _moved(v: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``v`` (N, 3) turned by a few degrees and shifted by centimetres."""
    return v @ Rotation.from_rotvec(rng.normal(0.0, 0.05, 3)).as_matrix().T + rng.normal(0.0, 0.05, 3)


@pytest.fixture(scope="module")
def herd(model_data: ModelData) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Goat shapes (G, N, 3), and 1-3 registrations per goat, each rigidly moved: (S, N, 3), ids (S,)."""
    rng = np.random.default_rng(1)
    goats = _goat_shapes(model_data, GOATS, seed=0)
    scans, ids = [], []
    for g, v in enumerate(goats):
        for _ in range(1 + g % 3):
            scans.append(_moved(v, rng))
            ids.append(f"goat_{g:02d}")
    return goats, np.stack(scans), ids


@pytest.fixture(scope="module")
def space(herd, model_data: ModelData) -> LearnedSpace:
    return learn_shape_space(herd[1], herd[2], model_data)


def test_all_components_reconstruct_training_goats(space: LearnedSpace, herd, model_data: ModelData) -> None:
    goats = herd[0]
    assert space.num_components == GOATS - 1 and space.goat_ids == tuple(f"goat_{g:02d}" for g in range(GOATS))
    m = space.model
    betas = project_betas(m, space.goats)
    recon = m.v_template.astype(np.float64) + np.einsum("nck,gk->gnc", m.shapedirs.astype(np.float64), betas)
    assert np.abs(recon - space.goats).max() < 1e-6
    np.testing.assert_allclose(betas.std(axis=0), 1.0, atol=1e-4)  # betas ~ N(0, 1) over the goats
    # Alignment took the placement away: each goat is its true shape, rigidly aligned.
    truth = align_rigid(goats, model_data.v_template.astype(np.float64))
    assert np.abs(space.goats - truth).max() < 1e-6
    assert space.explained_variance[0] > space.explained_variance[-1] > 0
    assert space.explained_variance.sum() == pytest.approx(1.0, abs=1e-6)


def test_each_goat_counts_once(space: LearnedSpace, herd, model_data: ModelData) -> None:
    _, scans, ids = herd
    np.testing.assert_array_equal(space.scans_per_goat, [1 + g % 3 for g in range(GOATS)])
    mean = space.goats.mean(axis=0)
    assert np.abs(space.model.v_template - mean).max() < 1e-6
    by_scan = align_rigid(scans, model_data.v_template.astype(np.float64)).mean(axis=0)
    assert np.linalg.norm(by_scan - mean, axis=1).mean() > 1e-3  # weighting by scans would differ by millimetres
    # One goat scanned ten times more moves nothing.
    heavy = learn_shape_space(np.concatenate([scans, np.repeat(scans[:1], 10, axis=0)]), ids + ["goat_00"] * 10, model_data)
    assert np.abs(heavy.model.v_template - space.model.v_template).max() < 1e-6


def test_written_model_loads_and_its_mean_is_betas_zero(space: LearnedSpace, tmp_path: Path) -> None:
    path = save_model(space.model, tmp_path / "learned.npz")
    goat = GoatModel.load(path, dtype=torch.float64)
    assert goat.num_betas == GOATS - 1 and goat.num_joints == space.model.num_joints
    out = goat(betas=torch.zeros(1, goat.num_betas))
    np.testing.assert_allclose(out.v_shaped[0].numpy(), space.goats.mean(axis=0), atol=1e-6)
    extras = goat.data.extras
    assert list(extras["shape_space_goat_ids"]) == list(space.goat_ids)
    assert "regressed from the new mean" in str(extras["joint_regressor_note"])
    np.testing.assert_array_equal(goat.data.f, space.model.f)
    save_model(space.model, path)
    assert (tmp_path / "learned.prev.npz").is_file()


def test_evaluation(space: LearnedSpace) -> None:
    ev = evaluate_space(space, samples=50)
    k = space.num_components
    assert ev.components.tolist() == list(range(1, k + 1))
    assert np.all(np.diff(ev.compactness) > 0) and ev.compactness[-1] == pytest.approx(1.0, abs=1e-6)
    gen = ev.generalisation_mm
    assert np.isnan(gen[-1]) and not np.isnan(gen[:-1]).any()  # G - 1 goats hold G - 2 components
    assert np.all(np.diff(gen[:-1]) < 1e-3) and gen[0] > 2 * gen[-2] > 0  # fewer mm with every component
    assert np.all(ev.specificity_mm > 0) and np.isfinite(ev.specificity_mm).all()
    # The dual (Gram) leave-one-out agrees with rebuilding each space by SVD.
    brute = []
    for i in range(len(space.goats)):
        mean, dirs, _ = principal_components(np.delete(space.goats, i, axis=0), 4)
        d = dirs.reshape(-1, 4)
        r = (space.goats[i] - mean).ravel()
        res = r - d @ np.linalg.lstsq(d, r, rcond=None)[0]
        brute.append(1000 * np.linalg.norm(res.reshape(-1, 3), axis=1).mean())
    assert gen[3] == pytest.approx(np.mean(brute), rel=1e-6)


def test_refuses_other_topology_and_too_few_goats(herd, model_data: ModelData) -> None:
    _, scans, ids = herd
    with pytest.raises(GoatlabInputError, match="topology"):
        learn_shape_space(scans[:, :-1], ids, model_data)
    with pytest.raises(GoatlabInputError, match="at least 2 goats"):
        learn_shape_space(scans[:1], ids[:1], model_data)


def _write_fit(out: Path, rest: np.ndarray, faces: np.ndarray, goat_id: str | None, k: int) -> None:
    fit = FitResult(np.zeros(k), np.zeros((41, 3)), np.zeros(3), 1.0, FitSource("scan.ply", goat_id, out.name))
    write_fit_dir(out, fit, rest, rest, faces)


def test_shape_space_command(tmp_path: Path, model_data: ModelData, capsys) -> None:
    rng = np.random.default_rng(3)
    goats = _goat_shapes(model_data, 5, seed=7)
    root = tmp_path / "fits"
    for g, v in enumerate(goats):
        for f in range(2):
            _write_fit(root / f"goat_{g}" / f"frame_{f}", _moved(v, rng), model_data.f, f"goat_{g}", model_data.num_betas)
    _write_fit(tmp_path / "lone_fit", goats[0] + 0.001, model_data.f, None, model_data.num_betas)  # its own goat
    out = tmp_path / "models" / "learned.npz"
    code = main(["shape-space", str(root), str(tmp_path / "lone_fit"), "--out", str(out), "--components", "3", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report == json.loads((tmp_path / "models" / "learned.report.json").read_text())
    assert report["goats"] == 6 and report["scans"] == 11 and report["components"] == 3
    assert report["scans_per_goat"]["lone_fit"] == 1 and report["scans_per_goat"]["goat_3"] == 2
    assert len(report["by_components"]) == 3 and len(report["explained_variance"]) == 3
    assert GoatModel.load(out).num_betas == 3
    code = main(["info", "--model", str(out), "--json"])
    assert code == 0 and json.loads(capsys.readouterr().out)["shape_components"] == 3
    # The table, in words.
    assert main(["shape-space", str(root), "--out", str(tmp_path / "b.npz")]) == 0
    text = capsys.readouterr().out
    assert "shape space of 5 goats (10 fits): 4 components" in text and "generalisation" in text
    # A fit on another topology is refused, in one line naming its rest.ply.
    bad = root / "goat_9" / "frame_0"
    _write_fit(bad, model_data.extras["base_vertices"], model_data.extras["base_faces"], "goat_9", model_data.num_betas)
    assert main(["shape-space", str(root), "--out", str(tmp_path / "c.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(bad / "rest.ply") in err and "topology" in err
    assert not (tmp_path / "c.npz").exists()
