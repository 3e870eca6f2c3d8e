"""Each class of user fault, through the `goatlab` command: output paths that cannot be written
(checked before any work, nothing left behind), impossible arguments, wrong units, damaged model
files and inputs. Every refusal is one line on stderr that names the file, with exit status 2;
third-party warnings stay off the terminal."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest

from goatlab.cli import main
from goatlab.io.meshes import save_mesh
from goatlab.measure.goat import measure_model_mesh
from goatlab.model import ModelData

from conftest import REPO

FRAME = REPO / "sample_data" / "synth" / "goat_000" / "standing_00"
SCAN = FRAME / "scan.ply"
VIEW = FRAME / "views" / "left"


def _refusal(capsys, argv: list[str], names: str | None) -> str:
    """Run the command; it must refuse in one line (naming ``names`` when given); return the line."""
    code = main(argv)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("goatlab"), err
    if names is not None:
        assert names in lines[0], lines[0]
    return lines[0]


def _tree(root: Path) -> set[Path]:
    return {p.relative_to(root) for p in root.rglob("*")}


# --- output paths -------------------------------------------------------------------------------

FOLDER_WRITERS = {  # command -> argv with OUT for its output folder
    "register": ["register", str(SCAN), "--out", "OUT"],
    "fit-rgbd": ["fit-rgbd", str(VIEW), "--out", "OUT"],
    "synth": ["synth", "OUT", "--goats", "1", "--frames", "1"],
    "synth-view": ["synth-view", "OUT", "--frames", "1"],
    "pictures": ["pictures", "--out", "OUT"],
    "demo": ["demo", "--out", "OUT"],
}
FILE_WRITERS = {  # command -> argv with OUT for its output file
    "measure": ["measure", "MESH", "--out", "OUT"],
    "shape-space": ["shape-space", "FITS", "--out", "OUT"],
    "template": ["template", "--out", "OUT"],
}


def _fill(argv: list[str], out: Path, tmp: Path) -> list[str]:
    return [{"OUT": str(out), "MESH": str(tmp / "rest.ply"), "FITS": str(tmp / "fits")}.get(a, a) for a in argv]


@pytest.fixture
def inputs(tmp_path, model_data: ModelData) -> Path:
    save_mesh(tmp_path / "rest.ply", model_data.v_template, model_data.f)
    (tmp_path / "fits").mkdir()
    (tmp_path / "blocker").write_text("a file where a folder would be\n")
    return tmp_path


@pytest.mark.parametrize("command", sorted(FOLDER_WRITERS))
@pytest.mark.parametrize("fault", ["file_at_output", "file_above_output"])
def test_folder_outputs_are_checked_first(capsys, inputs: Path, command: str, fault: str) -> None:
    out = inputs / "blocker" if fault == "file_at_output" else inputs / "blocker" / "sub" / "out"
    before = _tree(inputs)
    _refusal(capsys, _fill(FOLDER_WRITERS[command], out, inputs), "blocker")
    assert _tree(inputs) == before


@pytest.mark.parametrize("command", sorted(FILE_WRITERS))
@pytest.mark.parametrize("fault", ["folder_at_output", "file_above_output"])
def test_file_outputs_are_checked_first(capsys, inputs: Path, command: str, fault: str) -> None:
    (inputs / "taken.npz").mkdir()
    out = inputs / "taken.npz" if fault == "folder_at_output" else inputs / "blocker" / "m.npz"
    before = _tree(inputs)
    _refusal(capsys, _fill(FILE_WRITERS[command], out, inputs), out.parent.name if "above" in fault else out.name)
    assert _tree(inputs) == before


def test_unwritable_outputs_are_refused(capsys, inputs: Path, monkeypatch) -> None:
    """A folder without write permission (simulated: root may write anywhere)."""
    locked = inputs / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == locked else real_access(p, mode))
    for argv in (_fill(FILE_WRITERS["measure"], locked / "m.json", inputs),
                 _fill(FOLDER_WRITERS["synth-view"], locked / "seq", inputs),
                 _fill(FOLDER_WRITERS["fit-rgbd"], locked, inputs)):  # fmt: skip
        assert "permission" in _refusal(capsys, argv, "locked")
    assert not any(locked.iterdir())


# --- arguments ----------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, names", [
    (["fit-rgbd", str(VIEW), "--out", "x", "--max-frames", "-1"], "--max-frames"),
    (["fit-rgbd", str(VIEW), "--out", "x", "--max-frames", "0"], "--max-frames"),
    (["synth", "x", "--frames", "-1"], "--frames"),
    (["synth", "x", "--goats", "0"], "--goats"),
    (["synth", "x", "--views", "0"], "--views"),
    (["synth-view", "x", "--frames", "0"], "--frames"),
    (["synth-view", "x", "--seed", "-3"], "--seed"),
    (["synth-view", "x", "--view", "upside-down"], "view"),
    (["shape-space", "x", "--out", "m.npz", "--components", "0"], "--components"),
    (["register", "x", "--out", "y", "--workers", "0"], "--workers"),
    (["template", "--out", "m.npz", "--herd", "1"], "--herd"),
    (["measure", "x.ply", "--units", "km"], "--units"),
])  # fmt: skip
def test_impossible_arguments_are_refused(capsys, tmp_path, monkeypatch, argv: list[str], names: str) -> None:
    monkeypatch.chdir(tmp_path)  # restored after the test
    with pytest.raises(SystemExit) as done:  # argparse's own refusal (one line, exit 2)
        code = main(argv)
        raise SystemExit(code)
    err = capsys.readouterr().err
    assert done.value.code == 2 and len(err.strip().splitlines()) == 1 and names in err, err
    assert not any(tmp_path.iterdir())


# --- units and models ---------------------------------------------------------------------------

def test_wrong_units_are_refused_not_measured(capsys, tmp_path, model_data: ModelData) -> None:
    mm = tmp_path / "rest_mm.ply"
    save_mesh(mm, model_data.v_template * 1000.0, model_data.f)
    assert main(["measure", str(mm), "--json"]) == 0  # millimetres are recognised from the size
    mean = measure_model_mesh(model_data, model_data.v_template).body_length
    assert json.loads(capsys.readouterr().out)["body_length"] == pytest.approx(mean, abs=5)
    assert "wrong units" in _refusal(capsys, ["measure", str(mm), "--units", "m"], "rest_mm.ply")
    tiny = tmp_path / "rest_km.ply"
    save_mesh(tiny, model_data.v_template * 1e-3, model_data.f)
    _refusal(capsys, ["measure", str(tiny)], "rest_km.ply")
    huge = tmp_path / "rest_um.ply"
    save_mesh(huge, model_data.v_template * 1e6, model_data.f)
    _refusal(capsys, ["measure", str(huge)], "rest_um.ply")


@pytest.mark.parametrize("index", [10**6, -3])
def test_a_face_index_outside_the_vertices_is_refused(capsys, tmp_path, model_data: ModelData, index: int) -> None:
    faces = model_data.f.astype(np.int64)
    faces[10, 1] = index  # past the end: an IndexError once; negative: wrapped round silently once
    lines = ["ply", "format ascii 1.0", f"element vertex {model_data.num_vertices}", *(f"property float {c}" for c in "xyz"),
             f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header",
             *(f"{x} {y} {z}" for x, y, z in model_data.v_template), *(f"3 {a} {b} {c}" for a, b, c in faces)]  # fmt: skip
    mesh = tmp_path / "bad_faces.ply"
    mesh.write_text("\n".join(lines) + "\n")
    landmarks = str(FRAME / "scan.landmarks.json")  # a real set: the mesh is what is wrong
    assert "refer to missing vertices" in _refusal(capsys, ["measure", str(mesh), "--landmarks", landmarks], "bad_faces.ply")


@pytest.mark.parametrize("field, damage", [
    ("shapedirs", "nan"), ("J_regressor", "nan"), ("shapedirs", "2d"), ("v_template", "text"),
    ("f", "float"), ("keypoint_faces", "float"), ("v_template", "millimetres"), ("part_labels", "range"),
])  # fmt: skip
def test_damaged_model_files_are_refused(capsys, tmp_path, model_data: ModelData, field: str, damage: str) -> None:
    arrays = model_data.to_arrays()
    a = np.asarray(arrays[field])
    arrays[field] = {"nan": lambda: np.where(np.arange(a.size).reshape(a.shape) == 7, np.nan, a),
                     "2d": lambda: a[:, :, 0], "text": lambda: np.array("not numbers"), "float": lambda: a + 0.5,
                     "millimetres": lambda: a * 1000.0, "range": lambda: a + 100}[damage]()  # fmt: skip
    path = tmp_path / "damaged.npz"
    np.savez(path, **arrays)
    assert field in _refusal(capsys, ["info", "--model", str(path)], "damaged.npz")


@pytest.mark.parametrize("content", [b"", b"PK\x05\x06" + bytes(18), b"not a zip at all"])
def test_unreadable_model_files_are_refused(capsys, tmp_path, content: bytes) -> None:
    path = tmp_path / "broken.npz"
    path.write_bytes(content)
    _refusal(capsys, ["info", "--model", str(path)], "broken.npz")


# --- register inputs ----------------------------------------------------------------------------

def test_register_refuses_damaged_inputs(capsys, tmp_path) -> None:
    bad_json = tmp_path / "scan.landmarks.json"
    bad_json.write_text("{ this is not json")
    _refusal(capsys, ["register", str(SCAN), "--landmarks", str(bad_json), "--out", str(tmp_path / "fit")],
             "scan.landmarks.json")  # fmt: skip
    nan_scan = tmp_path / "nan_scan.ply"
    nan_scan.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                        "property float z\nend_header\n0 0 0\nnan 0 0\n1 1 1\n")  # fmt: skip
    _refusal(capsys, ["register", str(nan_scan), "--landmarks", str(FRAME / "scan.landmarks.json"),
                      "--out", str(tmp_path / "fit")], "nan_scan.ply")  # fmt: skip
    gt = tmp_path / "frame" / "gt"
    gt.mkdir(parents=True)
    for name in ("scan.ply", "scan.landmarks.json"):
        (gt.parent / name).write_bytes((FRAME / name).read_bytes())
    (gt / "mesh.ply").write_bytes((FRAME / "gt" / "mesh.ply").read_bytes())
    (gt / "params.json").write_text(json.dumps({"betas": []}))  # no joints
    _refusal(capsys, ["register", str(gt.parent / "scan.ply"), "--out", str(tmp_path / "fit")], "params.json")
    assert not (tmp_path / "fit").exists()


def test_library_warnings_stay_quiet_unless_verbose(capsys, monkeypatch) -> None:
    import warnings

    from goatlab import cli

    def noisy(args) -> None:
        warnings.warn("a library's deprecation notice", DeprecationWarning)

    parser = cli.build_parser

    def with_noisy():
        p = parser()
        commands = next(a for a in p._actions if a.dest == "command")
        commands.add_parser("noisy").set_defaults(func=noisy)
        return p

    monkeypatch.setattr(cli, "build_parser", with_noisy)
    assert main(["noisy"]) == 0 and capsys.readouterr().err == ""
    assert main(["--verbose", "noisy"]) == 0 and "deprecation notice" in capsys.readouterr().err


# --- faults of the source: a stream stops instead of retrying ---------------------------------------

def test_a_fault_every_frame_repeats_stops_the_stream(tmp_path, capsys) -> None:
    from goatlab.capture.cameras import read_intrinsics, write_intrinsics
    from goatlab.capture.segment import WrongIntrinsics
    from goatlab.capture.sources import open_source
    from goatlab.fit.rgbd import FrameFitter
    from goatlab.fit.sequence import fit_frames
    from goatlab.model import GoatModel

    seq = tmp_path / "walk"
    for i in range(3):
        frame = seq / f"frame_{i}"
        frame.mkdir(parents=True)
        for name in ("depth.png", "color.png"):
            (frame / name).write_bytes((VIEW / name).read_bytes())
        k = read_intrinsics(VIEW / "intrinsics.json")
        write_intrinsics(frame / "intrinsics.json", dataclasses.replace(k, fx=k.fx * 10, fy=k.fy * 10))
    read = []

    def frames():
        with open_source(seq) as source:
            for f in source:
                read.append(f.name)
                yield f.name, f.frame

    with pytest.raises(WrongIntrinsics, match="focal length"):
        list(fit_frames(frames(), FrameFitter(GoatModel.load())))
    assert read == ["frame_0"]  # not retried on the next frames
    line = _refusal(capsys, ["fit-rgbd", str(seq), "--out", str(tmp_path / "fit")], "walk")
    assert "focal length" in line and not (tmp_path / "fit").exists()


def test_a_failed_fit_is_refused_and_leaves_nothing_unless_kept(tmp_path, capsys) -> None:
    """A frame of a flat wall 2 m away, with the mask of a goat that is not there: no goat fits it."""
    import cv2

    frame = tmp_path / "wall"
    frame.mkdir()
    for name in ("intrinsics.json", "color.png", "mask.png"):
        (frame / name).write_bytes((VIEW / name).read_bytes())
    depth = cv2.imread(str(VIEW / "depth.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(frame / "depth.png"), np.full_like(depth, 2000))
    code = main(["fit-rgbd", str(frame), "--out", str(tmp_path / "fit")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "wall" in err[0], err
    assert not (tmp_path / "fit").exists()
    assert "the fit failed" in err[0]
    assert main(["fit-rgbd", str(frame), "--out", str(tmp_path / "fit"), "--keep-failed"]) == 2  # kept for inspection
    assert (tmp_path / "fit" / "fit.json").is_file()
