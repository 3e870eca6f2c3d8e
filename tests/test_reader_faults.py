"""Every reader fed damaged files (Hypothesis): random truncation, byte flips and insertions, NaN
injection, and dtype, shape and type changes of each field. Each read ends in a success with sane
output or in one line (a GoatlabInputError) naming the file, never in another exception.

The examples are derandomised (the same on every machine and run) and kept small, so the module
takes about a minute.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from goatlab.capture.cameras import read_cameras, read_intrinsics
from goatlab.capture.frames import read_frame
from goatlab.capture.recording import open_recording
from goatlab.fit.fit_dir import read_fit_dir
from goatlab.fit.keypoints2d import read_keypoints
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmarks import read_landmarks, read_pp, write_pp
from goatlab.io.meshes import load_scan
from goatlab.model import DEFAULT_MODEL_PATH, GoatModel, ModelData, load_model

REPO = Path(__file__).resolve().parents[1]
FRAME = REPO / "sample_data" / "synth" / "goat_000" / "standing_00"
VIEW = FRAME / "views" / "left"
RECORDING = REPO.parent / "shared" / "data" / "azure_kinect_pyk4a_recording" / "recording.mkv"

FAULTS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])  # fmt: skip


def refused_or_sane(read: Callable[[Path], Any], path: Path, sane: Callable[[Any], None]) -> None:
    """Read ``path``: a GoatlabInputError must be one line naming the file (or its folder); a
    success must pass ``sane``. Any other exception fails the test."""
    try:
        result = read(path)
    except GoatlabInputError as e:
        message = str(e)
        assert "\n" not in message, message
        assert path.name in message or path.parent.name in message, message
        return
    sane(result)


# --- byte damage --------------------------------------------------------------------------------

@st.composite
def damaged(draw: st.DrawFn, data: bytes) -> bytes:
    """``data`` truncated, with bytes flipped or inserted (one to three edits)."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["truncate", "flip", "insert"]))
        at = draw(st.integers(0, max(len(out) - 1, 0)))
        if op == "truncate":
            del out[at:]
        elif op == "flip" and out:
            out[at] ^= draw(st.integers(1, 255))
        else:
            out[at:at] = draw(st.binary(min_size=1, max_size=8))
    return bytes(out)


# --- JSON damage --------------------------------------------------------------------------------

JUNK = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12), st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0]),
    st.text(max_size=5), st.lists(st.floats(allow_nan=True), max_size=4), st.just({}), st.just([[1, 2], [3]]),
)  # fmt: skip


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key/index path into a JSON value, the root's children first."""
    out = []
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for k, v in items:
        out.append((*prefix, k))
        if len(out) < 400:
            out += _paths(v, (*prefix, k))
    return out


@st.composite
def json_edited(draw: st.DrawFn, doc: Any) -> Any:
    """``doc`` with one to three values replaced by junk or deleted."""
    doc = json.loads(json.dumps(doc))
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if draw(st.booleans()) and isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent[path[-1]] = copy.deepcopy(draw(JUNK))  # st.just gives one shared object
    return doc


def _finite(*arrays: Any) -> None:
    for a in arrays:
        assert np.isfinite(np.asarray(a, dtype=np.float64)).all()


# --- model files --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def model_arrays(model_data: ModelData) -> dict[str, np.ndarray]:
    return model_data.to_arrays()


def _sane_model(model: ModelData) -> None:
    out = GoatModel(model)(betas=torch.zeros(1, model.num_betas))
    assert torch.isfinite(out.vertices).all() and out.vertices.shape == (1, model.num_vertices, 3)


FIELD_EDITS = ["nan", "inf", "to_float", "to_int", "to_text", "to_bool", "drop_row", "add_axis", "flatten", "scalar",
               "empty", "delete", "huge_index"]  # fmt: skip


def _edit_field(a: np.ndarray, edit: str) -> np.ndarray | None:
    """``a`` changed by ``edit`` (None: delete the field)."""
    if edit == "delete":
        return None
    if edit in ("nan", "inf"):
        b = a.astype(np.float64) if a.dtype.kind in "fiu" else a.copy()
        if b.size and b.dtype.kind == "f":
            b.flat[b.size // 2] = np.nan if edit == "nan" else np.inf
        return b
    casts = {"to_float": np.float32, "to_int": np.int64, "to_text": np.str_, "to_bool": np.bool_}
    if edit in casts:
        try:
            return a.astype(casts[edit])
        except (ValueError, TypeError):
            return np.array(["x"] * max(a.size, 1))
    if edit == "drop_row":
        return a[:-1] if a.ndim and len(a) else a
    if edit == "add_axis":
        return a[None]
    if edit == "flatten":
        return a.reshape(-1)
    if edit == "scalar":
        return np.asarray(a.flat[0] if a.size else 0)
    if edit == "empty":
        return a[:0] if a.ndim else np.zeros(0)
    b = a.copy()  # huge_index
    if b.size and b.dtype.kind in "iu":
        b.flat[0] = np.iinfo(b.dtype).max
    return b


@settings(FAULTS, max_examples=120)
@given(field=st.sampled_from(sorted(ModelData.__dataclass_fields__.keys() - {"extras"}) + ["format"]),
       edit=st.sampled_from(FIELD_EDITS))  # fmt: skip
def test_model_fields_damaged(tmp_path, model_arrays, field: str, edit: str) -> None:
    arrays = dict(model_arrays)
    if field == "posedirs":  # optional: give the model one, then damage it
        arrays["posedirs"] = np.zeros((len(arrays["v_template"]), 3, 9 * (len(arrays["joint_names"]) - 1)), np.float32)
    changed = _edit_field(np.asarray(arrays[field]), edit)
    if changed is None:
        del arrays[field]
    else:
        arrays[field] = changed
    path = tmp_path / "damaged_model.npz"
    np.savez(path, **arrays)
    refused_or_sane(load_model, path, _sane_model)


@FAULTS
@given(data=st.data())
def test_model_bytes_damaged(tmp_path, data) -> None:
    path = tmp_path / "damaged_model.npz"
    path.write_bytes(data.draw(damaged(DEFAULT_MODEL_PATH.read_bytes())))
    refused_or_sane(load_model, path, _sane_model)


# --- meshes and landmark files ------------------------------------------------------------------

@FAULTS
@given(data=st.data(), binary=st.booleans())
def test_scan_bytes_damaged(tmp_path, data, binary: bool) -> None:
    goat_sized = trimesh.creation.icosphere(subdivisions=1, radius=0.5)
    ply = goat_sized.export(file_type="ply", encoding="binary" if binary else "ascii")
    path = tmp_path / "damaged_scan.ply"
    path.write_bytes(data.draw(damaged(ply)))

    def sane(scan: Any) -> None:
        _finite(scan.vertices if isinstance(scan, trimesh.Trimesh) else scan)

    refused_or_sane(load_scan, path, sane)


def _sane_landmarks(lms: Any) -> None:
    assert lms.units == "m"
    _finite(*[lm.position for lm in lms if lm.position is not None])


@FAULTS
@given(data=st.data())
def test_landmarks_json_damaged(tmp_path, data) -> None:
    doc = json.loads((FRAME / "scan.landmarks.json").read_text())
    path = tmp_path / "damaged.landmarks.json"
    if data.draw(st.booleans()):
        path.write_text(json.dumps(data.draw(json_edited(doc))))
    else:
        path.write_bytes(data.draw(damaged(json.dumps(doc).encode())))
    refused_or_sane(read_landmarks, path, _sane_landmarks)


@FAULTS
@given(data=st.data())
def test_pp_damaged(tmp_path, data) -> None:
    good = tmp_path / "good.pp"
    write_pp(good, read_landmarks(FRAME / "scan.landmarks.json"))
    path = tmp_path / "damaged.pp"
    path.write_bytes(data.draw(damaged(good.read_bytes())))
    refused_or_sane(read_pp, path, _sane_landmarks)


# --- fit folders, keypoints, cameras --------------------------------------------------------------

@pytest.fixture(scope="module")
def fit_json(model_data: ModelData) -> dict:
    k, j = model_data.num_betas, model_data.num_joints
    return {"format": "goatlab.fit/1", "betas": [0.1] * k, "pose": [[0.0, 0.0, 0.0]] * j, "transl": [0, 0, 1.5],
            "scale": 1.0, "metrics": {"chamfer": 5.0}, "timings_s": {"total": 1.0}, "quality": {"flag": "good"},
            "measurements": {"format": "goatlab.measurements/1", "units": "mm", "body_length": 780.0,
                             "body_height": 715.0, "hip_height": 740.0, "chest_width": 214.0, "hip_width": 231.0,
                             "chest_girth": 945.0, "chest_girth_ellipse": 950.0},
            "source": {"scan": "scan.ply", "goat_id": "g", "frame_id": "f"}}  # fmt: skip


@FAULTS
@given(data=st.data())
def test_fit_folder_damaged(tmp_path, data, fit_json: dict, model_data: ModelData) -> None:
    folder = tmp_path / "damaged_fit"
    folder.mkdir(exist_ok=True)
    for name in ("posed.ply", "rest.ply"):
        (folder / name).write_bytes(b"ply\n")  # read_fit_dir only checks that they are there
    if data.draw(st.booleans()):
        (folder / "fit.json").write_text(json.dumps(data.draw(json_edited(fit_json))))
    else:
        (folder / "fit.json").write_bytes(data.draw(damaged(json.dumps(fit_json).encode())))

    def sane(fit: Any) -> None:
        _finite(fit.betas, fit.pose, fit.transl, fit.scale)
        assert fit.pose.shape[1:] == (3,) and fit.scale > 0

    refused_or_sane(read_fit_dir, folder, sane)


@FAULTS
@given(data=st.data())
def test_keypoints_damaged(tmp_path, data) -> None:
    doc = {"format": "goatlab.keypoints2d/1",
           "keypoints": [{"name": "withers", "uv": [320.5, 200.0], "confidence": 0.9},
                         {"name": "nose", "uv": [500.0, 150.0], "confidence": 0.8}]}  # fmt: skip
    path = tmp_path / "keypoints.json"
    path.write_text(json.dumps(data.draw(json_edited(doc))))

    def sane(kp: Any) -> None:
        _finite(kp.uv, kp.confidence)

    refused_or_sane(read_keypoints, path, sane)


def _sane_intrinsics(k: Any) -> None:
    _finite(k.fx, k.fy, k.cx, k.cy)
    assert k.width > 0 and k.height > 0 and k.fx > 0 and k.fy > 0


@FAULTS
@given(data=st.data())
def test_cameras_and_intrinsics_damaged(tmp_path, data) -> None:
    cams = tmp_path / "cameras.json"
    cams.write_text(json.dumps(data.draw(json_edited(json.loads((FRAME / "cameras.json").read_text())))))
    refused_or_sane(read_cameras, cams, lambda cameras: [_sane_intrinsics(c.intrinsics) for c in cameras])
    intr = tmp_path / "intrinsics.json"
    intr.write_text(json.dumps(data.draw(json_edited(json.loads((VIEW / "intrinsics.json").read_text())))))
    refused_or_sane(read_intrinsics, intr, _sane_intrinsics)


@FAULTS
@given(data=st.data(), which=st.sampled_from(["depth.png", "color.png", "mask.png", "intrinsics.json"]))
def test_frame_folder_damaged(tmp_path, data, which: str) -> None:
    folder = tmp_path / "damaged_frame"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(VIEW, folder)
    (folder / which).write_bytes(data.draw(damaged((VIEW / which).read_bytes())))

    def sane(frame: Any) -> None:
        assert frame.depth.ndim == 2 and frame.color.shape == (*frame.depth.shape, 3)
        _sane_intrinsics(frame.intrinsics)

    refused_or_sane(read_frame, folder, sane)


# --- recordings ---------------------------------------------------------------------------------

@pytest.mark.skipif(not RECORDING.is_file(), reason="the third-party recording is not beside this checkout")
@settings(FAULTS, max_examples=20)
@given(data=st.data())
def test_recording_damaged(tmp_path, data) -> None:
    path = tmp_path / "damaged.mkv"
    path.write_bytes(data.draw(damaged(RECORDING.read_bytes())))

    def read_all(p: Path) -> list:
        with open_recording(p) as rec:
            return [c.frame for c in rec]

    def sane(frames: list) -> None:
        for f in frames:
            assert f.depth.ndim == 2 and f.color.shape == (*f.depth.shape, 3)

    refused_or_sane(read_all, path, sane)
