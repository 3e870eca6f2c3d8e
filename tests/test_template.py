"""The shipped template: surface quality, rig, bends that keep the surface whole, landmarks, shape
space and the mean measurements against the paper's means."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import torch
import trimesh

from goatlab.eval.metrics import self_intersecting_faces
from goatlab.measure.goat import measure_model_mesh
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, ModelData, load_model, save_model
from goatlab.model.poses import POSE_NAMES, example_pose
from goatlab.model.skeleton import JOINT_INDEX, JOINT_NAMES, LANDMARK_NAMES, PART_NAMES
from goatlab.template.anatomy import GoatAnatomy
from goatlab.template.body_plan import body_plan
from goatlab.synth.shipped import shipped_model
from goatlab.synth.wide_herd import POPULATIONS, TRAINING_POPULATIONS
from goatlab.synth.wide_space import learn_wide_space, space_from_rest
from goatlab.template.build import TemplateConfig, build_template
from goatlab.template.surface import loop_subdivision_matrix

PAPER_MEANS_MM = {"body_length": 779, "body_height": 715, "hip_height": 740, "chest_width": 214, "hip_width": 231,
                  "chest_girth": 945}  # fmt: skip


def _mesh(model: ModelData, v: np.ndarray | None = None) -> trimesh.Trimesh:
    return trimesh.Trimesh(model.v_template if v is None else v, model.f, process=False)


def test_sizes_names_and_topology(model_data: ModelData) -> None:
    assert model_data.num_joints == 41 and list(model_data.joint_names) == list(JOINT_NAMES)
    assert list(model_data.landmark_names) == list(LANDMARK_NAMES)
    assert 12_000 <= model_data.num_vertices <= 16_000  # the paper: 13,815
    assert 3_000 <= len(model_data.extras["base_vertices"]) <= 4_200  # the paper: 3,647
    mesh = _mesh(model_data)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert len(mesh.split(only_watertight=False)) == 1 and mesh.euler_number == 2  # one closed sphere-like surface
    assert len(self_intersecting_faces(model_data.v_template, model_data.f)) == 0
    assert model_data.num_betas > 0 and np.all(np.diff(model_data.shape_std) <= 0)


def test_stands_on_the_ground_facing_plus_x(model_data: ModelData) -> None:
    v = model_data.v_template
    assert abs(v[:, 2].min()) < 2e-3  # hooves on z = 0
    lmk = dict(zip(LANDMARK_NAMES, model_data.landmark_positions(v)))
    assert lmk["nose"][0] > lmk["withers"][0] > lmk["sacrum"][0] > lmk["pin_l"][0]
    assert lmk["eye_l"][1] > 0 > lmk["eye_r"][1] and lmk["hip_l"][1] > 0 > lmk["hip_r"][1]
    assert lmk["sacrum"][2] > lmk["withers"][2]  # pelvis higher than the withers at this age
    assert lmk["poll"][2] > lmk["withers"][2] + 0.15  # head carried high on a long neck
    assert lmk["ear_base_l"][2] < v[model_data.part_labels == PART_NAMES.index("ears"), 2].max() - 0.06  # ears point up
    for side in "lr":  # teats hang between the hind legs, well above the ground
        assert 0.15 < lmk[f"teat_{side}"][2] < 0.32
        assert lmk[f"hock_{side}"][0] < lmk[f"teat_{side}"][0] < lmk[f"stifle_{side}"][0] + 0.05
    # Left-right symmetric up to the remeshing's own discretisation.
    mirrored = v * np.array([1.0, -1.0, 1.0])
    _, d, _ = trimesh.proximity.closest_point(_mesh(model_data), mirrored[::7])
    assert np.median(d) < 5e-4 and np.percentile(d, 99) < 0.003


def test_mean_measurements_within_3_percent_of_the_paper(model_data: ModelData) -> None:
    """The rig's template is the paper's mean doe; the shipped mean (the wide herd's) lies among the
    training populations' published figures."""
    m = measure_model_mesh(model_data, model_data.rig_template.astype(np.float64))
    for key, target in PAPER_MEANS_MM.items():
        assert getattr(m, key) == pytest.approx(target, rel=0.03), key
    assert m.chest_girth_ellipse == pytest.approx(945, rel=0.03)
    herd_mean = measure_model_mesh(model_data, model_data.v_template.astype(np.float64)).as_dict()
    for key, value in herd_mean.items():
        published = [POPULATIONS[p].means_mm[key] for p in TRAINING_POPULATIONS if key in POPULATIONS[p].means_mm]
        if len(published) >= 2:  # chest and hip width: only the cohort publishes them
            assert min(published) < value < max(published), (key, value)


def test_joints_inside_the_body(model_data: ModelData) -> None:
    rig_joints = model_data.J_regressor.astype(np.float64) @ model_data.rig_template
    np.testing.assert_allclose(rig_joints, body_plan(GoatAnatomy()).joint_array(), atol=1e-4)
    for surface in (model_data.rig_template, model_data.v_template):  # the rig's doe, the herd's mean
        joints = model_data.J_regressor.astype(np.float64) @ surface
        depth = trimesh.proximity.signed_distance(_mesh(model_data, surface), joints)  # positive inside
        assert (depth > 0.005).all(), [JOINT_NAMES[i] for i in np.flatnonzero(depth <= 0.005)]
    np.testing.assert_allclose(model_data.J_regressor.sum(1), 1.0, atol=1e-5)
    assert (model_data.J_regressor >= -1e-7).all()


def test_weights_are_smooth_and_sparse(model_data: ModelData) -> None:
    w = model_data.weights
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-5)
    assert (w >= 0).all() and ((w > 0).sum(1) <= 12).all()
    # Neighbouring vertices have close weights (no hard seams): the largest jump along an edge.
    e = _mesh(model_data).edges_unique
    jump = np.abs(w[e[:, 0]] - w[e[:, 1]]).max(1)
    assert np.percentile(jump, 99.9) < 0.35
    # Hooves follow the hoof joints, the head follows the head, the teats their teat joints.
    lm = dict(zip(LANDMARK_NAMES, model_data.landmark_faces))
    for lmk, joint in (("nose", "head"), ("teat_l", "teat_l"), ("fore_hoof_r", "fore_hoof_r"), ("sacrum", "pelvis"),
                       ("hock_l", "hock_l"), ("carpus_r", "carpus_r")):  # fmt: skip
        vid = model_data.f[lm[lmk]]
        assert (w[vid].argmax(axis=1) == JOINT_INDEX[joint]).all(), lmk


@pytest.mark.parametrize(
    "bend",
    [{"carpus_l": (0, 1, 0)}, {"hock_r": (0, -1, 0)}, {"stifle_l": (0, 1, 0)}, {"elbow_r": (0, -1, 0)},
     {"neck_base": (0, 0.5, 0), "neck_mid": (0, 0.5, 0)}, {"neck_mid": (0, 0, 1)}, {"udder": (0, 1, 0)},
     {"udder_half_l": (0, 1, 0)}],  # fmt: skip
    ids=lambda b: "+".join(b),
)
def test_60_degree_bends_keep_the_surface_whole(model_data: ModelData, bend: dict) -> None:
    gm = GoatModel(model_data, dtype=torch.float64)
    pose = torch.zeros(1, 41, 3, dtype=torch.float64)
    for joint, axis in bend.items():
        pose[0, JOINT_INDEX[joint]] = torch.tensor(axis, dtype=torch.float64) * np.deg2rad(60)
    v = gm(pose=pose).vertices[0].numpy()
    rest, posed = _mesh(model_data), _mesh(model_data, v)
    assert abs(posed.volume / rest.volume - 1) < 0.03
    e = rest.edges_unique
    ratio = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1) / rest.edges_unique_length
    assert ratio.max() < 3.0 and ratio.min() > 0.1  # the skin over a flexed stifle stretches most
    # Linear blend skinning may fold a few triangles in the crease of a bend: at most 0.1 % of faces.
    assert len(self_intersecting_faces(v, model_data.f)) <= len(model_data.f) // 1000


def test_example_poses_are_clean(model_data: ModelData) -> None:
    gm = GoatModel(model_data, dtype=torch.float64)
    for name in POSE_NAMES:
        v = gm(pose=torch.as_tensor(example_pose(name))[None]).vertices[0].numpy()
        assert len(self_intersecting_faces(v, model_data.f)) <= len(model_data.f) // 1000, name


def test_shape_space_makes_plausible_goats(model_data: ModelData) -> None:
    gm = GoatModel(model_data, dtype=torch.float64)
    heights = []
    for k in range(min(4, gm.num_betas)):
        for sign in (-2.0, 2.0):
            betas = torch.zeros(1, gm.num_betas, dtype=torch.float64)
            betas[0, k] = sign
            v = gm.forward_shape(betas)[0].numpy()
            mesh = _mesh(model_data, v)
            assert mesh.volume > 0 and abs(v[:, 2].min()) < 0.03
            heights.append(measure_model_mesh(model_data, v).body_height)
    # Two standard deviations of the first components span several centimetres of withers height.
    assert max(heights) - min(heights) > 30


def test_anatomy_directions_mean_what_they_say(model_data: ModelData) -> None:
    names = [str(n) for n in model_data.extras["anatomy_names"]]
    dirs = model_data.extras["anatomy_dirs"].astype(np.float64)
    base = measure_model_mesh(model_data, model_data.rig_template.astype(np.float64))
    def after(name: str):
        return measure_model_mesh(model_data, model_data.rig_template + dirs[:, :, names.index(name)])
    assert after("size").body_height > base.body_height + 15
    assert after("chest_width").chest_width > base.chest_width + 8
    assert after("hip_width").hip_width > base.hip_width + 8
    assert after("length").body_length > base.body_length + 15


def test_loop_subdivision_matrix_matches_trimesh() -> None:
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.vertices += np.random.default_rng(1).normal(scale=0.02, size=mesh.vertices.shape)
    S, faces = loop_subdivision_matrix(mesh.faces, len(mesh.vertices))
    assert isinstance(S, sp.csr_matrix)
    ours = trimesh.Trimesh(S @ mesh.vertices, faces, process=False)
    ref_v, ref_f = trimesh.remesh.subdivide_loop(mesh.vertices, mesh.faces, iterations=1)
    assert len(ours.vertices) == len(ref_v) and len(ours.faces) == len(ref_f)
    # Same vertex positions (matched by nearest vertex; trimesh orders the new vertices differently).
    d, _ = trimesh.proximity.ProximityQuery(trimesh.Trimesh(ref_v, ref_f)).vertex(ours.vertices)
    assert d.max() < 1e-9 and ours.is_watertight and ours.is_winding_consistent
    np.testing.assert_allclose(np.asarray(S.sum(1)).ravel(), 1.0)


RIG_FIELDS = ("f", "J_regressor", "weights", "kintree_table", "joint_names", "landmark_names", "landmark_faces",
              "landmark_bary", "keypoint_names", "keypoint_faces", "keypoint_bary", "part_labels", "part_names")


def _same(got: np.ndarray, want: np.ndarray, name: str) -> None:
    """Integer and text fields exactly, floats to 1e-9 (BLAS kernels differ between CPUs in the last bits)."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.dtype == want.dtype and got.shape == want.shape, name
    if np.issubdtype(want.dtype, np.floating):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9, err_msg=name)
    else:
        np.testing.assert_array_equal(got, want, err_msg=name)


def test_shipped_rig_regenerates_and_records_its_space(model_data: ModelData) -> None:
    """`goatlab template` rebuilds the shipped rig exactly, and a space from a small wide herd the same
    way; the shipped file records the build (plan, seed, herd size, populations). The full rebuild
    (about 6 minutes) is opt-in: GOATLAB_CHECK_MODEL_REBUILD=1."""
    rig = build_template(TemplateConfig())
    for name in RIG_FIELDS:
        _same(getattr(rig, name), getattr(model_data, name), name)
    _same(rig.v_template, model_data.rig_template, "rig_template")
    for name in ("anatomy_dirs", "base_vertices", "base_faces", "template_seed"):
        _same(rig.extras[name], model_data.extras[name], name)
    ex = model_data.extras
    assert str(ex["herd_plan"]) == "wide" and int(ex["shape_space_seed"]) == TemplateConfig().seed
    assert int(ex["shape_space_herd_size"]) == TemplateConfig().does == len(ex["shape_space_goat_ids"])
    assert [str(p) for p in ex["shape_space_populations"]] == list(TRAINING_POPULATIONS)
    assert model_data.num_betas == TemplateConfig().components
    small = learn_wide_space(rig, 12, 0, 6)
    again, _ = space_from_rest(rig, small.rest, small.goats, 6, 0)
    for name in ("v_template", "shapedirs", "shape_std"):
        _same(getattr(again, name), getattr(small.model, name), name)
    assert small.model.num_betas == 6 and abs(small.model.v_template[:, 2].min()) < 1e-7


@pytest.fixture(scope="module")
def rebuilt_model(tmp_path_factory) -> Path:
    """The template rebuilt from code with the default seed, saved as the CLI saves it."""
    return save_model(shipped_model(TemplateConfig()), tmp_path_factory.mktemp("template") / "rebuilt.npz")


@pytest.mark.skipif(not os.environ.get("GOATLAB_CHECK_MODEL_REBUILD"),
                    reason="opt-in (GOATLAB_CHECK_MODEL_REBUILD=1): about 6 minutes on 2 cores")  # fmt: skip
@pytest.mark.slow
def test_shipped_model_regenerates(rebuilt_model: Path) -> None:
    """`goatlab template --out ...` with the default seed rebuilds the shipped file: integer and text
    fields exactly, floats to 1e-9 (metres, or the field's own unit). Bytes are not compared: BLAS
    kernels differ between CPUs in the last bits (4.5e-13 seen on an AMD EPYC)."""
    rebuilt = load_model(rebuilt_model).to_arrays()
    shipped = load_model(DEFAULT_MODEL_PATH).to_arrays()
    assert sorted(rebuilt) == sorted(shipped)
    for name in sorted(shipped):
        _same(rebuilt[name], shipped[name], name)


@pytest.mark.skipif(not os.environ.get("GOATLAB_CHECK_MODEL_BYTES"),
                    reason="opt-in (GOATLAB_CHECK_MODEL_BYTES=1): the bytes of floats differ between CPUs")  # fmt: skip
@pytest.mark.slow
def test_shipped_model_regenerates_bit_for_bit(rebuilt_model: Path) -> None:
    """On the machine that built the shipped file, the rebuild is the same bytes."""
    assert hashlib.sha256(rebuilt_model.read_bytes()).hexdigest() == \
        hashlib.sha256(DEFAULT_MODEL_PATH.read_bytes()).hexdigest()
