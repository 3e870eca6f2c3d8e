"""The cold fit's fast placement (the heading from the outline, fallbacks when unsure) against the
eight-heading search, and the cold path's cheaper parts: the residual Jacobian, the scan-to-mesh
distance without open3d, the command's imports."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from goatlab.capture.frames import read_frame
from goatlab.eval import metrics as M
from goatlab.fit import rgbd
from goatlab.fit.fit_dir import FitSource
from goatlab.fit.losses import Pairs
from goatlab.fit.frame_terms import FrameTerms
from goatlab.fit.observation import observe
from goatlab.fit.rgbd import FrameFitter
from goatlab.fit.start import HeadingGuess, guess_heading, initial_params, main_axis
from goatlab.fit.uncertainty import residual_jacobian
from goatlab.model import GoatModel

SEQUENCE = Path(__file__).resolve().parents[1] / "sample_data" / "sequence"
FRAMES = ("frame_000", "frame_006", "frame_011")  # the shipped walk's first, middle and last frames


@pytest.fixture(scope="module")
def goat() -> GoatModel:
    return GoatModel.load()


@pytest.fixture(scope="module")
def fitter(goat) -> FrameFitter:
    return FrameFitter(goat)


@pytest.fixture(scope="module")
def observations() -> dict:
    return {name: observe(read_frame(SEQUENCE / name)) for name in FRAMES}


def facing_deg(params, obs) -> float:
    """The placed model's +x (toward the head) in the ground plane, degrees from the main axis."""
    x = Rotation.from_rotvec(params.orient[0].numpy()).as_matrix()[:, 0]
    axis = main_axis(obs)
    return float(np.degrees(np.arctan2(x @ np.cross(obs.ground.normal, axis), x @ axis)))


def turn(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("name", FRAMES)
def test_fast_placement_matches_the_eight_heading_search(goat, fitter, observations, name):
    obs = observations[name]
    fast = fitter.place(obs, FrameTerms(fitter.goat, obs))
    search = FrameFitter(goat, search_headings=True).place(obs, FrameTerms(fitter.goat, obs))
    assert fast.method == "outline" and len(fast.tries) == 1  # a clear side view: one heading
    assert search.method == "search" and len(search.tries) == 8
    assert turn(facing_deg(fast.params, obs), facing_deg(search.params, obs)) < 10
    assert fast.log.loss <= 1.1 * search.log.loss


def test_the_outline_says_which_end_is_the_head(observations):
    obs = observations["frame_000"]
    guess = guess_heading(obs)
    assert guess.confident and guess.margin_m > 0.1
    # The same goat mirrored end for end (about the plane across its main axis) faces the other way.
    axis = main_axis(obs)
    c = obs.points.mean(axis=0)
    mirrored = obs.points - 2 * np.outer((obs.points - c) @ axis, axis)
    flipped = guess_heading(dataclasses.replace(obs, points=mirrored))
    assert flipped.axis @ guess.axis == pytest.approx(-1.0, abs=1e-6)
    assert flipped.overhang_m == pytest.approx(guess.overhang_m, abs=0.01)


def test_an_unsure_outline_tries_both_ends_and_alike_ends_search_every_heading(goat, fitter, observations, monkeypatch):
    obs = observations["frame_000"]
    sure = guess_heading(obs)
    unsure = HeadingGuess(-sure.axis, (0.1, 0.1))  # pointing the wrong way, and no margin
    monkeypatch.setattr(rgbd, "guess_heading", lambda _: unsure)
    both = fitter.place(obs, FrameTerms(fitter.goat, obs))
    assert both.method == "both ends" and [h for _, _, h in both.tries] == [0.0, 180.0]
    assert both.best[2] == 180.0  # the other end, the goat's head: far the lower loss
    sure_placed = fitter.place(obs, FrameTerms(fitter.goat, obs))
    assert turn(facing_deg(both.params, obs), facing_deg(sure_placed.params, obs)) < 10
    monkeypatch.setattr(rgbd, "AMBIGUOUS_RATIO", 1e6)  # no two ends differ enough: every heading
    every = fitter.place(obs, FrameTerms(fitter.goat, obs))
    assert every.method == "search" and len(every.tries) == 8
    assert "alike" in every.why


def test_a_high_placement_loss_tries_the_other_end(fitter, observations, monkeypatch):
    obs = observations["frame_006"]
    monkeypatch.setattr(rgbd, "PLACE_LOSS_SUSPECT", 0.0)
    placed = fitter.place(obs, FrameTerms(fitter.goat, obs))
    assert placed.method == "both ends" and placed.why == "placement loss high"
    assert placed.best[2] == 0.0  # the outline's end was right


def test_fit_json_says_how_the_heading_was_chosen(fitter, observations, tmp_path):
    fit = fitter.fit(observations["frame_011"])
    quality = fit.fit_result(FitSource("frame_011", None, "frame_011")).quality
    assert quality["heading"]["method"] == "outline"
    assert [t["heading_deg"] for t in quality["heading"]["tried"]] == [0.0]
    assert quality["heading"]["overhang_m"][0] > quality["heading"]["overhang_m"][1]
    assert fit.timings_s["place"] < fit.timings_s["total"]


def test_residual_jacobian_equals_forward_mode_autodiff(goat, fitter, observations):
    obs = observations["frame_000"]
    params = initial_params(goat, obs, 180.0)
    g = torch.Generator().manual_seed(0)
    params.betas[:] = torch.randn(params.betas.shape, generator=g, dtype=params.betas.dtype)
    params.pose[:] = 0.2 * torch.randn(params.pose.shape, generator=g, dtype=params.pose.dtype)
    params.log_scale[:] = 0.05
    rng = np.random.default_rng(0)
    ids = rng.choice(len(fitter.goat.vertex_ids), 200, replace=False)
    pairs = Pairs.of(ids, rng.normal(size=(200, 3)), rng.normal(size=(200, 3)), params.betas.dtype)
    jac, r = residual_jacobian(fitter.goat, params, pairs)
    k = goat.num_betas
    pose, transl, vid = params.full_pose(), params.transl, torch.as_tensor(ids)

    def residuals(theta):
        out = fitter.goat(theta[None, :k], pose, transl, theta[k:].exp()[None])
        return ((out.vertices[0][vid] - pairs.target) * pairs.normal).sum(dim=1)

    theta = torch.cat([params.betas[0], params.log_scale[0]])
    ref = torch.autograd.functional.jacobian(residuals, theta, vectorize=True, strategy="forward-mode")
    np.testing.assert_allclose(jac, ref.double().numpy(), atol=2e-5 * np.abs(ref.numpy()).max())
    np.testing.assert_allclose(r, residuals(theta).double().numpy(), atol=1e-5)


def test_near_surface_distances_equal_exact_distances(goat):
    import trimesh
    from trimesh.triangles import closest_point

    v = goat.data.v_template.astype(float)
    f = np.asarray(goat.data.f)
    mesh = trimesh.Trimesh(v, f, process=False)
    rng = np.random.default_rng(1)
    on = trimesh.sample.sample_surface(mesh, 40, seed=1)[0]
    points = on + rng.normal(0.0, 0.01, on.shape)  # a centimetre off the surface, as a fit's points
    near = M.near_surface_distances(points, v, f)
    triangles = v[f]
    exact = [np.linalg.norm(closest_point(triangles, np.broadcast_to(q, (len(f), 3))) - q, axis=1).min()
             for q in points]  # every triangle  # fmt: skip
    np.testing.assert_allclose(near, exact, atol=1e-9)
    one = M.near_surface_distances(points, v, f, neighbours=1)
    assert (one >= near - 1e-12).all()  # fewer triangles searched: never nearer


def test_the_command_loads_neither_open3d_nor_dynamo():
    """Neither the imports of ``goatlab fit-rgbd`` nor a fit's optimiser load what it does not use
    (about 4 s of a cold command on 2 cores)."""
    code = ("import sys, torch; from goatlab.cli import build_parser; build_parser(); import goatlab.fit.rgbd, "
            "goatlab.fit.sequence, goatlab.capture.sources, goatlab.fit.keypoints2d; from goatlab.fit.adam import Adam; "
            "p = torch.ones(2, requires_grad=True); o = Adam([{'params': [p]}], lr=0.1); (p ** 2).sum().backward(); "
            "o.step(); print(sorted(m for m in ('open3d', 'torch._dynamo', 'pymeshlab', 'pyvista') if m in sys.modules))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_command_line_is_parsed_without_torch_or_trimesh():
    """``goatlab --help`` and argument errors answer at once: building the parser loads neither torch
    nor trimesh (the packages' names are imported on first use, goatlab.lazy)."""
    code = ("import sys; from goatlab.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('torch', 'trimesh', 'scipy.spatial', 'cv2') if m in sys.modules))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_only_the_process_entry_freezes_the_heap(capsys):
    """``main`` called with arguments (a test, an app) leaves the garbage collector as it was; the
    command's own entry (``argv`` None) freezes the heap just before exit (gc.freeze)."""
    import gc

    from goatlab.cli import main

    assert main(["info", "--json"]) == 0
    assert gc.get_freeze_count() == 0
    assert '"vertices"' in capsys.readouterr().out
