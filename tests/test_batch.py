"""Fit folders (write, read, refuse, completeness) and resumable batches on a local Dask cluster."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _batch_jobs import TETRA_FACES, TETRA_VERTICES, echo_fit, tiny_fit

from goatlab.fit.batch import Job, discover_scans, local_cluster, run_batch
from goatlab.fit.fit_dir import find_fit_dirs, is_complete, read_fit_dir, write_fit_dir
from goatlab.io.errors import GoatlabInputError

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def scheduler() -> str:
    """Address of a local cluster of two single-threaded worker processes on 127.0.0.1."""
    with local_cluster(2) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address


def test_fit_dir_round_trip_and_refusals(tmp_path: Path) -> None:
    fit = tiny_fit("goat_7", "walking_00")
    write_fit_dir(tmp_path / "fit", fit, TETRA_VERTICES + 1.0, TETRA_VERTICES, TETRA_FACES)
    back = read_fit_dir(tmp_path / "fit")
    assert back.to_json_dict() == fit.to_json_dict() and back.source.goat_id == "goat_7"
    assert is_complete(tmp_path / "fit")
    # Rewriting first takes fit.json away (kept as fit.prev.json): never old json over new meshes.
    write_fit_dir(tmp_path / "fit", fit, TETRA_VERTICES, TETRA_VERTICES, TETRA_FACES)
    assert (tmp_path / "fit" / "fit.prev.json").is_file() and is_complete(tmp_path / "fit")
    fit.quality = {"flag": "ok", "residuals_mm": np.array([1.0, 2.0]), "iterations": np.int64(7)}  # numpy goes in too
    fit.metrics = {"chamfer": np.float32(1.5)}
    write_fit_dir(tmp_path / "fit", fit, TETRA_VERTICES, TETRA_VERTICES, TETRA_FACES)
    assert read_fit_dir(tmp_path / "fit").quality == {"flag": "ok", "residuals_mm": [1.0, 2.0], "iterations": 7}

    def refused(path: Path, words: str) -> None:
        with pytest.raises(GoatlabInputError, match=words) as e:
            read_fit_dir(path)
        assert "\n" not in str(e.value) and not is_complete(path)

    refused(tmp_path / "nowhere", "fit folder not found")
    (tmp_path / "empty").mkdir()
    refused(tmp_path / "empty", "not a fit folder")
    half = tmp_path / "half"
    half.mkdir()
    (half / "rest.ply").write_bytes((tmp_path / "fit" / "rest.ply").read_bytes())
    refused(half, "unfinished fit")
    for data, words in ((b"{", "not valid JSON"), (json.dumps({"format": "goatlab.fit/9"}).encode(), "a version this goatlab does not read"),
                        (json.dumps({"format": "other/1"}).encode(), "not a goatlab.fit/1 file"),
                        (json.dumps({**fit.to_json_dict(), "pose": [1, 2]}).encode(), "'pose' must be n x 3")):  # fmt: skip
        (half / "fit.json").write_bytes(data)
        refused(half, words)
    (half / "fit.json").write_text(json.dumps(fit.to_json_dict()))
    refused(half, "no posed.ply")
    with pytest.raises(GoatlabInputError, match="no fit folders"):
        find_fit_dirs([tmp_path / "empty"])


def test_default_local_cluster_resumes_and_captures_failures(tmp_path: Path, scheduler: str) -> None:
    jobs = [Job(f"j{i}", tmp_path / "out" / f"j{i}", {"value": i, "fail": i == 2}) for i in range(5)]
    first = run_batch(jobs, echo_fit, workers=2, progress=False)
    assert [r.id for r in first] == [j.id for j in jobs]
    assert [r.status for r in first] == ["done", "done", "failed", "done", "done"]
    assert [r.value for r in first if r.status == "done"] == [0, 2, 6, 8]
    failed = first[2]
    assert failed.error == "ValueError: bad scan 2" and "Traceback" in failed.traceback
    # The failed job left nothing behind: no output folder, no temporary one.
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["j0", "j1", "j3", "j4"]
    assert find_fit_dirs([tmp_path / "out"]) == [tmp_path / "out" / n for n in ("j0", "j1", "j3", "j4")]
    stamp = (tmp_path / "out" / "j0" / "fit.json").stat().st_mtime_ns
    jobs[2] = Job("j2", jobs[2].out_dir, {"value": 2})
    second = run_batch(jobs, echo_fit, scheduler=scheduler, progress=False)  # a running cluster, by address
    assert [r.status for r in second] == ["skipped", "skipped", "done", "skipped", "skipped"]
    assert (tmp_path / "out" / "j0" / "fit.json").stat().st_mtime_ns == stamp
    assert read_fit_dir(tmp_path / "out" / "j2").source.frame_id == "2"


def test_killed_job_leaves_no_finished_looking_fit(tmp_path: Path, scheduler: str) -> None:
    out = tmp_path / "fits" / "goat_a"
    code = ("from pathlib import Path; from _batch_jobs import write_then_die; from goatlab.fit.batch import Job, run_job; "
            f"run_job(write_then_die, Job('a', Path({str(out)!r})))")  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], cwd=TESTS, capture_output=True)
    assert proc.returncode < 0  # killed by its signal, with a whole fit in its temporary folder
    leftovers = list(out.parent.iterdir())
    assert len(leftovers) == 1 and leftovers[0].name.startswith(".goat_a.tmp-") and is_complete(leftovers[0])
    assert not out.exists() and not is_complete(out)
    with pytest.raises(GoatlabInputError, match="no fit folders"):
        find_fit_dirs([tmp_path / "fits"])  # hidden temporary folders are not fits
    # An unfinished folder at the output (meshes, no fit.json) is redone and replaced too.
    half = tmp_path / "fits" / "goat_b"
    half.mkdir()
    (half / "rest.ply").write_bytes(b"half")
    results = run_batch([Job("a", out, {"value": 1}), Job("b", half, {"value": 3})], echo_fit,
                        scheduler=scheduler, progress=False)  # fmt: skip
    assert [r.status for r in results] == ["done", "done"]
    assert sorted(p.name for p in (tmp_path / "fits").iterdir()) == ["goat_a", "goat_b"]
    assert is_complete(out) and is_complete(half)


def test_batch_refusals(tmp_path: Path) -> None:
    with pytest.raises(GoatlabInputError, match="two jobs have the id"):
        run_batch([Job("a", tmp_path / "x"), Job("a", tmp_path / "y")], echo_fit, progress=False)
    with pytest.raises(GoatlabInputError, match="two jobs have the output folder"):
        run_batch([Job("a", tmp_path / "x"), Job("b", tmp_path / "x")], echo_fit, progress=False)
    with pytest.raises(GoatlabInputError, match="give one or the other"):
        run_batch([Job("a", tmp_path / "x")], echo_fit, scheduler="tcp://127.0.0.1:1", workers=2, progress=False)


def test_discover_synthetic_dataset() -> None:
    scans = discover_scans(REPO / "sample_data" / "synth")
    index = json.loads((REPO / "sample_data" / "synth" / "index.json").read_text())
    assert [s.job_id for s in scans] == [f["path"] for f in index["frames"]]
    splits = {g["id"]: (g["split"], g["shape_split"]) for g in index["goats"]}
    for s in scans:
        assert s.scan.name == "scan.ply" and s.scan.is_file() and s.landmarks.name == "scan.landmarks.json"
        assert (s.split, s.shape_split) == splits[s.goat_id] and s.frame_id.startswith(s.category)


def test_discover_folder_of_scans(tmp_path: Path) -> None:
    from goatlab.io.meshes import save_mesh

    for name in ("b.ply", "a.obj", ".hidden.ply", "a.prev.obj"):
        save_mesh(tmp_path / name, TETRA_VERTICES, TETRA_FACES)
    (tmp_path / "a.landmarks.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("x")
    scans = discover_scans(tmp_path)
    assert [(s.scan.name, s.landmarks and s.landmarks.name, s.goat_id, s.job_id) for s in scans] == [
        ("a.obj", "a.landmarks.json", None, "a"), ("b.ply", None, None, "b")]  # fmt: skip
    save_mesh(tmp_path / "a.ply", TETRA_VERTICES, TETRA_FACES)
    with pytest.raises(GoatlabInputError, match="two scans named 'a'"):
        discover_scans(tmp_path)
    (tmp_path / "empty").mkdir()
    for path, words in ((tmp_path / "empty", "no scans in it"), (tmp_path / "missing", "folder not found")):
        with pytest.raises(GoatlabInputError, match=words):
            discover_scans(path)
