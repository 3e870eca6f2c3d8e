"""Exports people use and their imports: 3D Slicer Markups (.mrk.json), CSV, and the dataset-wide
table; each round-trips through its reader, in the library and through ``goatlab landmarks``."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
import trimesh

from goatlab.cli import main
from goatlab.io.errors import GoatlabInputError
from goatlab.io.landmark_csv import read_landmarks_csv, write_landmarks_csv
from goatlab.io.landmark_formats import read_landmark_file, read_landmarks_any
from goatlab.io.landmarks import Landmark, LandmarkSet, Review, read_landmarks, write_landmarks
from goatlab.io.slicer_markups import read_mrk, write_mrk
from goatlab.model import LANDMARK_NAMES

from conftest import REPO


def _sample() -> LandmarkSet:
    """All 32 landmarks, every status and source, with an annotator and a review."""
    rng = np.random.default_rng(4)
    statuses, sources = ("placed", "unsure", "occluded"), ("clicked", "proposed-accepted", "imported")
    lms = [Landmark(n, statuses[i % 3], None if i % 3 == 2 else rng.normal(size=3) * 0.4, sources[i % 3 - 1])
           for i, n in enumerate(LANDMARK_NAMES)]  # fmt: skip
    return LandmarkSet(lms, "m", "scan.ply", "anna", Review("bob", "2026-05-01T09:30:00+00:00"))


def _assert_same(a: LandmarkSet, b: LandmarkSet, header: bool = True) -> None:
    """Same landmarks (names, statuses, sources; positions to 1e-12 m), and the same scan, annotator
    and review when ``header``."""
    assert [(lm.name, lm.status, lm.source) for lm in a] == [(lm.name, lm.status, lm.source) for lm in b]
    np.testing.assert_allclose(a.positions(), b.positions(), atol=1e-12, rtol=0)
    if header:
        assert (a.scan, a.annotator, a.review) == (b.scan, b.annotator, b.review)


@pytest.mark.parametrize("system", ["LPS", "RAS"])
def test_slicer_markups_round_trip_with_the_real_schema_fields(tmp_path, system) -> None:
    first = _sample()
    path = write_mrk(tmp_path / "goat.mrk.json", first, system)
    data = json.loads(path.read_text())
    assert data["@schema"].endswith("/Markups/Resources/Schema/markups-schema-v1.0.3.json#")
    (markup,) = data["markups"]
    assert (markup["type"], markup["coordinateSystem"], markup["coordinateUnits"]) == ("Fiducial", system, "mm")
    points = markup["controlPoints"]
    assert [p["label"] for p in points] == list(LANDMARK_NAMES)
    assert [p["positionStatus"] for p in points[:3]] == ["defined", "defined", "undefined"]
    flip = np.array([-1.0, -1.0, 1.0]) if system == "RAS" else np.ones(3)
    np.testing.assert_allclose(points[0]["position"], first["nose"].position * 1000.0 * flip)  # mm
    _assert_same(read_mrk(path), first)
    _assert_same(read_landmark_file(path), first)  # register and measure read it too


def test_a_point_list_slicer_wrote_reads_as_imported(tmp_path) -> None:
    path = tmp_path / "F.mrk.json"  # as Slicer saves a point list (trimmed), in RAS and micrometres
    path.write_text(json.dumps({
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/"
                   "Schema/markups-schema-v1.0.3.json#",
        "markups": [{"type": "Fiducial", "coordinateSystem": "RAS", "coordinateUnits": ["um", "UCUM", "micrometer"],
                     "controlPoints": [
                         {"id": "1", "label": "withers", "description": "", "position": [-10.0, 20.0, 700000.0],
                          "positionStatus": "defined"},
                         {"id": "2", "label": "nose", "position": [0.0, 0.0, 0.0], "positionStatus": "undefined"},
                         {"id": "3", "label": "sacrum", "position": [1.0, 2.0, 3.0], "positionStatus": "preview"}]},
                    {"type": "Line", "controlPoints": []}]}))  # fmt: skip
    lms = read_mrk(path)
    np.testing.assert_allclose(lms["withers"].position, [1e-5, -2e-5, 0.7])
    assert [(lm.status, lm.source) for lm in lms] == [("placed", "imported"), ("occluded", "imported"),
                                                       ("unsure", "imported")]  # fmt: skip
    data = json.loads(path.read_text())
    data["markups"][0]["controlPoints"][0]["label"] = "snout"
    path.write_text(json.dumps(data))
    with pytest.raises(GoatlabInputError, match="F.mrk.json.*unknown landmark names 'snout'"):
        read_mrk(path)
    path.write_text(json.dumps({"@schema": data["@schema"], "markups": [data["markups"][0]] * 2}))
    with pytest.raises(GoatlabInputError, match="one point list.*found 2"):
        read_mrk(path)
    path.write_text(json.dumps({"markups": []}))
    with pytest.raises(GoatlabInputError, match="not a 3D Slicer markups file"):
        read_mrk(path)


def test_csv_round_trip_and_a_spreadsheets_csv(tmp_path) -> None:
    first = _sample()
    for units in ("mm", "m"):
        path = write_landmarks_csv(tmp_path / f"goat_{units}.csv", first, units)
        rows = list(csv.reader(path.open()))
        assert rows[0] == ["name", "x", "y", "z", "status", "units", "frame", "source"]
        assert rows[3][1:4] == ["", "", ""] and rows[1][5:7] == [units, "scan.ply"]
        _assert_same(read_landmarks_csv(path), first, header=False)
        assert read_landmarks_any(path).scan == "scan.ply"
    sheet = tmp_path / "sheet.csv"  # saved by a spreadsheet: a byte-order mark, no source column
    sheet.write_text("\ufeffname,x,y,z,status,units,frame\nwithers,10,0,700,placed,mm,goat.ply\n"
                     "teat_l,,,,occluded,mm,goat.ply\n", encoding="utf-8")  # fmt: skip
    lms = read_landmarks_csv(sheet)
    assert lms.scan == "goat.ply" and [lm.source for lm in lms] == ["imported", "imported"]
    np.testing.assert_allclose(lms["withers"].position, [0.01, 0.0, 0.7])
    sheet.write_text("name,x,y,z,status,units,frame\nwithers,10,zero,700,placed,mm,goat.ply\n")
    with pytest.raises(GoatlabInputError, match="sheet.csv: line 2: landmark 'withers': x, y, z must be numbers"):
        read_landmarks_csv(sheet)
    sheet.write_text("name,x,y,z,status,units\nwithers,10,0,700,placed,mm\nnose,0,0,1,placed,m\n")
    with pytest.raises(GoatlabInputError, match="several units"):
        read_landmarks_csv(sheet)
    sheet.write_text("label,x,y,z\n")
    with pytest.raises(GoatlabInputError, match="no column name, status, units"):
        read_landmarks_csv(sheet)


def test_landmarks_export_and_import_commands_round_trip(tmp_path, capsys) -> None:
    scan_dir = tmp_path / "g"
    scan_dir.mkdir()
    trimesh.creation.icosphere(subdivisions=3, radius=0.4).export(scan_dir / "scan.ply")
    on_sphere = [lm.moved(None if lm.position is None else 0.4 * lm.position / np.linalg.norm(lm.position))
                 for lm in _sample()]  # fmt: skip
    write_landmarks(scan_dir / "scan.landmarks.json", LandmarkSet(on_sphere, "m", "scan.ply"))
    truth = read_landmarks(scan_dir / "scan.landmarks.json")
    for fmt, name in (("mrk", "goat.mrk.json"), ("csv", "goat.csv")):
        out = tmp_path / name
        assert main(["landmarks", "export", str(scan_dir / "scan.ply"), "--format", fmt, "--out", str(out)]) == 0
        back = tmp_path / f"{fmt}.landmarks.json"
        assert main(["landmarks", "import", str(out), "--out", str(back), "--scan", str(scan_dir / "scan.ply")]) == 0
        _assert_same(read_landmarks(back), truth, header=False)
        assert read_landmarks(back).scan == "scan.ply"
    capsys.readouterr()
    # refusals: a format the name does not match, an input as output, points off the given scan
    assert main(["landmarks", "export", str(scan_dir / "scan.ply"), "--format", "mrk", "--out", str(tmp_path / "x.csv")]) == 2
    assert "x.csv" in capsys.readouterr().err
    assert main(["landmarks", "import", str(back), "--out", str(back)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    moved = read_landmarks(scan_dir / "scan.landmarks.json")
    moved = LandmarkSet([lm.moved(lm.position, 1000.0) for lm in moved], "m", "scan.ply")  # mm numbers read as m
    write_landmarks_csv(tmp_path / "mm_as_m.csv", moved, units="m")
    assert main(["landmarks", "import", str(tmp_path / "mm_as_m.csv"), "--out", str(tmp_path / "no.landmarks.json"),
                 "--scan", str(scan_dir / "scan.ply")]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "mm_as_m.csv" in err and "off the scan" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "no.landmarks.json").exists()


def test_an_import_without_a_scan_still_refuses_a_set_of_no_goat_size(tmp_path, capsys) -> None:
    truth = read_landmarks(REPO / "sample_data/synth/goat_000/standing_00/scan.landmarks.json").in_units("m")
    write_landmarks_csv(tmp_path / "fine.csv", truth, units="m")
    assert main(["landmarks", "import", str(tmp_path / "fine.csv"), "--out", str(tmp_path / "ok.landmarks.json")]) == 0
    for scale, name in ((1e6, "huge.csv"), (1e-3, "tiny.csv")):  # a million times too large; metres read as km
        scaled = LandmarkSet([lm.moved(lm.position, scale) for lm in truth], "m", "scan.ply")
        write_landmarks_csv(tmp_path / name, scaled, units="m")
        out = tmp_path / f"{name}.landmarks.json"
        assert main(["landmarks", "import", str(tmp_path / name), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert name in err and "wrong units" in err and len(err.strip().splitlines()) == 1
        assert not out.exists()


def test_dataset_table_of_every_set_round_trips(tmp_path, capsys) -> None:
    from goatlab.annotate.dataset import landmarks_path_for
    from goatlab.annotate.table import TABLE_COLUMNS, read_table

    frame = tmp_path / "data" / "goat_007" / "walking_00"
    (frame / "gt").mkdir(parents=True)
    trimesh.creation.icosphere(subdivisions=2, radius=0.4).export(frame / "scan.ply")
    truth_m = dict(zip(("body_length", "body_height", "hip_height", "chest_width", "hip_width", "chest_girth"),
                       (801.5, 722.0, 751.25, 220.0, 240.0, 990.0)))  # fmt: skip
    (frame / "gt" / "measurements.json").write_text(json.dumps({"format": "goatlab.measurements/1", "units": "mm",
                                                                **truth_m}))  # fmt: skip
    main_set = dataclasses.replace(_sample(), annotator="", review=None)
    anna = _sample()
    write_landmarks(landmarks_path_for(frame / "scan.ply"), main_set)
    write_landmarks(landmarks_path_for(frame / "scan.ply", "anna"), anna.in_units("mm"))
    out = tmp_path / "table.csv"
    assert main(["table", str(tmp_path / "data"), "--out", str(out)]) == 0
    assert "2 landmark sets of 1 scans" in capsys.readouterr().out
    header = out.read_text().splitlines()[0].split(",")
    assert tuple(header) == TABLE_COLUMNS and "nose_x_mm" in header and "chest_girth_mm" in header
    main_row, anna_row = read_table(out)
    assert (main_row.scan, main_row.goat, main_row.frame, main_row.main) == ("goat_007/walking_00/scan.ply", "goat_007",
                                                                           "walking_00", True)  # fmt: skip
    _assert_same(main_row.landmarks, main_set)
    _assert_same(anna_row.landmarks, anna)  # annotator and review too
    assert anna_row.truth == truth_m and all(v is None for v in anna_row.measurements.values())
    assert main(["table", str(tmp_path / "data"), "--out", str(tmp_path / "t.csv"), "--fits", str(tmp_path / "no")]) == 2
    assert "no such folder of fits" in capsys.readouterr().err
