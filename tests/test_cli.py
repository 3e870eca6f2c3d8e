"""The `goatlab` command: info, measure (model topology, fit folder, foreign topology + landmarks),
and one-line errors for user mistakes."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from goatlab.cli import main
from goatlab.fit.fit_dir import FitResult, FitSource, write_fit_dir
from goatlab.io.landmarks import Landmark, LandmarkSet, write_landmarks, write_pp
from goatlab.io.meshes import save_mesh
from goatlab.measure.goat import measure_model_mesh
from goatlab.model import ModelData
from goatlab.synth.wide_herd import POPULATIONS, TRAINING_POPULATIONS

from conftest import REPO, SHARED_DATA


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_info_json(capsys) -> None:
    code, out, _ = _run(capsys, "info", "--json")
    info = json.loads(out)
    assert code == 0 and info["joints"] == 41 and info["landmarks"] == 32 and info["shape_components"] > 0
    assert 12_000 <= info["vertices"] <= 16_000 and len(info["joint_names"]) == 41 and len(info["landmark_names"]) == 32
    mm = info["mean_measurements"]
    assert mm["format"] == "goatlab.measurements/1" and mm["units"] == "mm"
    # The shipped mean is the wide training herd's: between its populations' mean withers heights.
    heights = [POPULATIONS[p].means_mm["body_height"] for p in TRAINING_POPULATIONS]
    assert min(heights) < mm["body_height"] < max(heights)


def test_console_script_runs() -> None:
    r = subprocess.run([sys.executable, "-m", "goatlab.cli", "info"], capture_output=True, text=True, check=True)
    assert "41 joints" in r.stdout


def _template_landmarks(model: ModelData, vertices: np.ndarray) -> LandmarkSet:
    pts = model.landmark_positions(vertices)
    return LandmarkSet([Landmark(str(n), "placed", p.astype(float)) for n, p in zip(model.landmark_names, pts)], "m", "x")


def test_measure_model_mesh_fit_folder_and_foreign_mesh(capsys, tmp_path, model_data: ModelData) -> None:
    save_mesh(tmp_path / "rest.ply", model_data.v_template, model_data.f)
    _, out, _ = _run(capsys, "info", "--json")
    mean = json.loads(out)["mean_measurements"]
    code, out, _ = _run(capsys, "measure", str(tmp_path / "rest.ply"), "--json", "--out", str(tmp_path / "m.json"))
    m = json.loads(out)
    assert code == 0 and m == json.loads((tmp_path / "m.json").read_text())
    for k in ("body_length", "body_height", "hip_height", "chest_width", "hip_width", "chest_girth"):
        assert m[k] == pytest.approx(mean[k], abs=0.01)
    # A fit folder (its rest.ply) measures the same; an unfinished one (no fit.json) is refused.
    fit = FitResult(np.zeros(model_data.num_betas), np.zeros((model_data.num_joints, 3)), np.zeros(3), 1.0,
                    FitSource("scan.ply"))  # fmt: skip
    write_fit_dir(tmp_path / "fit", fit, model_data.v_template, model_data.v_template, model_data.f)
    code, out, _ = _run(capsys, "measure", str(tmp_path / "fit"), "--json")
    assert json.loads(out)["body_height"] == pytest.approx(m["body_height"], abs=0.01)
    (tmp_path / "fit" / "fit.json").unlink()
    code, _, err = _run(capsys, "measure", str(tmp_path / "fit"))
    assert code == 2 and "unfinished fit" in err
    # The rig template's base mesh before subdivision is another topology: measured from the rig
    # template's landmarks, in millimetres, it measures as the rig template on the model's topology.
    base = trimesh.Trimesh(model_data.extras["base_vertices"] * 1000.0, model_data.extras["base_faces"], process=False)
    save_mesh(tmp_path / "scan_mm.ply", base.vertices, base.faces)
    lms = _template_landmarks(model_data, model_data.rig_template)
    rig = measure_model_mesh(model_data, model_data.rig_template).as_dict()
    write_landmarks(tmp_path / "scan.landmarks.json", lms.in_units("mm"))
    write_pp(tmp_path / "scan.pp", lms)
    for lmk_file in ("scan.landmarks.json", "scan.pp"):
        code, out, _ = _run(capsys, "measure", str(tmp_path / "scan_mm.ply"), "--landmarks", str(tmp_path / lmk_file), "--json")
        other = json.loads(out)
        assert code == 0
        for k in ("body_length", "body_height", "hip_height", "chest_width", "hip_width", "chest_girth"):
            assert other[k] == pytest.approx(rig[k], rel=0.03), (lmk_file, k)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["measure", "nope.ply"], "not found"),
        (["measure", "{tmp}"], "no rest.ply"),
        (["measure", "{tmp}/box.ply"], "--landmarks"),
        (["measure", "{tmp}/box.ply", "--landmarks", "{tmp}/bad.landmarks.json"], "unknown landmark"),
        (["measure", "{tmp}/empty.ply"], "empty.ply"),
        (["info", "--model", "{tmp}/box.ply"], "box.ply"),
        (["measure", "{tmp}/box.ply", "--landmarks", "{tmp}/box.ply"], "box.ply"),
    ],
)
def test_user_mistakes_give_one_line(capsys, tmp_path, argv: list[str], message: str) -> None:
    trimesh.creation.box((1.0, 0.3, 0.7)).export(tmp_path / "box.ply")
    (tmp_path / "empty.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    (tmp_path / "bad.landmarks.json").write_text(json.dumps({"format": "goatlab.landmarks/1", "units": "m", "scan": "box.ply",
        "landmarks": [{"name": "horn", "status": "placed", "position": [0, 0, 0]}]}))  # fmt: skip
    code, out, err = _run(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("goatlab: error:") and message in lines[0], err


def test_measure_never_overwrites_its_input(capsys, tmp_path, model_data: ModelData) -> None:
    save_mesh(tmp_path / "rest.ply", model_data.v_template, model_data.f)
    before = (tmp_path / "rest.ply").read_bytes()
    code, _, err = _run(capsys, "measure", str(tmp_path / "rest.ply"), "--out", str(tmp_path / "rest.ply"))
    assert code == 2 and "overwrite" in err and (tmp_path / "rest.ply").read_bytes() == before


def test_synth_command(capsys, tmp_path) -> None:
    code, out, _ = _run(capsys, "synth", str(tmp_path / "s"), "--goats", "1", "--frames", "1", "--views", "1",
                        "--categories", "standing", "--no-fusion", "--json")  # fmt: skip
    summary = json.loads(out)
    assert code == 0 and summary["frames"] == 1
    assert (tmp_path / "s" / "goat_000" / "standing_00" / "views" / "top" / "depth.png").is_file()
    for argv, message in (
        (["synth", str(tmp_path / "s")], "not empty"),
        (["synth", str(tmp_path / "t"), "--views", "9"], "--views"),
        (["synth", str(tmp_path / "t"), "--categories", "grazing"], "unknown pose category"),
    ):
        code, out, err = _run(capsys, *argv)
        assert code == 2 and len(err.strip().splitlines()) == 1 and message in err, err


SYNTH = REPO / "sample_data" / "synth"
MUG = SHARED_DATA / "azure_kinect_pyk4a_recording" / "recording.mkv"


def test_register_refuses_a_scan_without_landmarks(capsys, tmp_path) -> None:
    scan = tmp_path / "scan.ply"
    scan.write_bytes((SYNTH / "goat_000" / "standing_00" / "scan.ply").read_bytes())
    code, _, err = _run(capsys, "register", str(scan), "--out", str(tmp_path / "fit"))
    assert code == 2 and "landmark file not found" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "fit").exists()


def test_fit_rgbd_measures_a_synthetic_view(capsys, tmp_path) -> None:
    view = SYNTH / "goat_000" / "standing_00" / "views" / "left"
    code, out, _ = _run(capsys, "fit-rgbd", str(view), "--out", str(tmp_path / "fit"), "--json")
    m = json.loads(out)
    assert code == 0 and m["format"] == "goatlab.measurements/1" and set(m["std"]) >= {"body_length", "chest_girth"}
    truth = json.loads((SYNTH / "goat_000" / "standing_00" / "gt" / "measurements.json").read_text())
    assert abs(m["body_height"] - truth["body_height"]) < 30.0
    assert (tmp_path / "fit" / "rest.ply").is_file() and (tmp_path / "fit" / "posed.ply").is_file()


@pytest.mark.skipif(not MUG.is_file(), reason="shared/data recording not present")
def test_fit_rgbd_refuses_a_recording_without_a_goat(capsys, tmp_path) -> None:
    code, _, err = _run(capsys, "fit-rgbd", str(MUG), "--out", str(tmp_path / "fit"))
    assert code == 2 and "no goat in view" in err
    assert not (tmp_path / "fit" / "fit.json").exists()


def test_synth_view_writes_a_sequence_of_frame_folders(capsys, tmp_path) -> None:
    code, out, _ = _run(capsys, "synth-view", str(tmp_path / "seq"), "--frames", "2", "--seed", "1", "--no-meshes")
    frames = sorted((tmp_path / "seq").iterdir())
    assert code == 0 and [f.name for f in frames] == ["frame_000", "frame_001"]
    assert (frames[0] / "depth.png").is_file() and not (frames[0] / "mask.png").exists()
    truth = json.loads((frames[1] / "gt" / "measurements.json").read_text())
    assert 500 < truth["body_length"] < 1000 and not (frames[1] / "gt" / "mesh.ply").exists()
    code, _, err = _run(capsys, "synth-view", str(tmp_path / "seq"))
    assert code == 2 and "not empty" in err
