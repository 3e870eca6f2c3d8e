"""Stages as data: the stage loop's stopping rule, stage validation, stage files (write, read, refuse),
and ``--stages`` through ``goatlab register`` and ``goatlab fit-rgbd`` (fit.json records the stages
run with their loss per iteration)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from goatlab.cli import main
from goatlab.fit.fit_dir import FitResult, FitSource, read_fit_dir
from goatlab.fit.optimise import FitParams, StageLog, loss_curve, run_stage
from goatlab.fit.register import register_job
from goatlab.fit.stages import (
    PARAMETERS, REGISTRATION_STAGES, RGBD_STAGES, SINGLE_VIEW_PARAMETERS, SINGLE_VIEW_TERMS, STAGES_FORMAT, TRACK_STAGE,
    Stage, check_part_names, read_stage_file, single_view_stages, stages_from_json, write_stage_file,
)  # fmt: skip
from goatlab.io.errors import GoatlabInputError

from conftest import REPO

FRAME = REPO / "sample_data" / "synth" / "goat_000" / "standing_00"
SCAN, LANDMARKS, VIEW = FRAME / "scan.ply", FRAME / "scan.landmarks.json", FRAME / "views" / "left"


# --- the stopping rule ------------------------------------------------------------------------------


def _params() -> FitParams:
    """Parameters of no model: what run_stage optimises is only what the terms below look at."""
    z = torch.zeros
    return FitParams(z(1, 3), z(1, 0, 3), z(1, 3), z(1, 1), z(1, 2), z(1, 0, 3))


def _run(stage: Stage, loss) -> tuple[StageLog, FitParams]:
    params = _params()
    return run_stage(lambda p, s: None, params, stage, lambda out, p, s, refresh: {"landmark": loss(p)}), params


def _flat(p: FitParams) -> torch.Tensor:
    return (p.transl * 0.0).sum() + 1.0  # a constant loss that still depends on the free parameter


@pytest.mark.parametrize(("patience", "match_every", "stops_at"), [
    (3, 1000, 5),  # iteration 1 refreshes (not judged), 2 sets the best, 3, 4, 5 fail to beat it
    (6, 5, 9),  # iteration 6 refreshes too: it does not count, so three more after it
])  # fmt: skip
def test_a_stage_whose_loss_does_not_improve_stops_after_its_patience(patience, match_every, stops_at) -> None:
    stage = Stage("flat", ("transl",), {"landmark": 1.0}, max_iters=100, patience=patience, match_every=match_every)
    log, _ = _run(stage, _flat)
    assert log.converged and log.iterations == stops_at
    assert log.history == [1.0] * stops_at and log.loss == 1.0 and log.stage is stage


def test_a_quadratic_stops_once_it_is_solved() -> None:
    """relu(1 - x)^2 from x = 0: the loss improves every step until it is exactly 0, then cannot
    improve; the stage must stop ``patience`` iterations after the first 0."""
    tol, patience = 1e-3, 7
    stage = Stage("solve", ("transl",), {"landmark": 2.0}, lr=0.1, max_iters=200, patience=patience, tol=tol,
                  match_every=1000)  # fmt: skip
    log, params = _run(stage, lambda p: torch.relu(1.0 - p.transl[0, 0]) ** 2)
    h = log.history
    solved = h.index(0.0) + 1  # the iteration whose loss is the first 0 (its own improvement)
    assert all(h[i] < h[i - 1] * (1 - tol) for i in range(2, solved))  # every judged step before improved
    assert log.converged and log.iterations == solved + patience == len(h) < stage.max_iters
    assert h[solved:] == [0.0] * patience and float(params.transl[0, 0]) >= 1.0
    assert h[0] == pytest.approx(2.0)  # the weighted loss: 2 * (1 - 0)^2


def test_a_stage_that_keeps_improving_runs_to_its_iteration_cap() -> None:
    """(x - 10)^2 from x = 0 with steps of about 0.01: each step improves the loss by about 0.2 %,
    far more than tol, so the stage never converges."""
    stage = Stage("far", ("transl",), {"landmark": 1.0}, lr=0.01, max_iters=50, patience=3, tol=1e-4,
                  match_every=1000)  # fmt: skip
    log, params = _run(stage, lambda p: (p.transl[0, 0] - 10.0) ** 2)
    assert not log.converged and log.iterations == 50 == len(log.history)
    assert all(b < a for a, b in zip(log.history, log.history[1:]))
    assert 0.3 < float(params.transl[0, 0]) < 0.6
    assert log.terms["landmark"] == pytest.approx(log.loss) and log.loss == log.history[-1]


def test_a_free_scale_moves_the_log_scale_and_nothing_else() -> None:
    stage = Stage("size", ("scale",), {"landmark": 1.0}, lr=0.05, max_iters=30, match_every=1000)
    log, params = _run(stage, lambda p: (p.log_scale[0, 0] - 0.5) ** 2 + (p.transl**2).sum())
    assert float(params.log_scale[0, 0]) > 0.2 and float(params.transl.abs().max()) == 0.0
    assert set(params.tensors()) == {"orient", "pose", "transl", "log_scale", "betas", "displacements", "detail"}
    as_json = params.to_json()
    assert as_json["transl"] == [0.0, 0.0, 0.0] and as_json["scale"] == pytest.approx(float(params.log_scale.exp()))


def test_loss_curve_runs_the_stages_end_to_end() -> None:
    logs = [StageLog("a", 2, False, 0.0, 1.0, {}, [3.0, 1.0]), StageLog("b", 3, True, 0.0, 0.0, {}, [2.0, 1.0, 0.0])]
    x, loss, starts = loss_curve(logs)
    assert x.tolist() == [1, 2, 3, 4, 5] and loss[:4].tolist() == [3.0, 1.0, 2.0, 1.0] and 0 < loss[4] <= 1e-12
    assert starts == {"a": 1, "b": 3}


# --- validation ------------------------------------------------------------------------------------

GOOD = {"name": "pose", "free": ["orient", "pose"], "weights": {"landmark": 1.0, "pose_l2": 0.0}}


@pytest.mark.parametrize(("change", "message"), [
    ({"name": None}, "'name' must be a non-empty string"),
    ({"name": " "}, "'name' must be a non-empty string"),
    ({"name": "total"}, "name 'total' is taken"),
    ({"lrr": 0.01}, "unknown key 'lrr'"),
    ({"weights": None}, "'weights' must be an object"),
    ({"free": "pose"}, "'free' must be a non-empty list"),
    ({"free": []}, "'free' must be a non-empty list"),
    ({"free": ["pose", "bones"]}, "'free' names 'bones'"),
    ({"free": ["pose", "pose"]}, "names a parameter twice"),
    ({"weights": {"landmarks": 1.0}}, "'weights' names 'landmarks', not a term"),
    ({"weights": {"landmark": -0.1}}, "'weights.landmark' must be a number of at least 0, got -0.1"),
    ({"weights": {"landmark": True}}, "'weights.landmark' must be a number"),
    ({"weights": {"landmark": "1"}}, "'weights.landmark' must be a number"),
    ({"weights": {"landmark": float("nan")}}, "'weights.landmark' must be a number"),
    ({"lr": 0}, "'lr' must be a positive number"),
    ({"lr": -0.01}, "'lr' must be a positive number"),
    ({"lr": "0.01"}, "'lr' must be a positive number"),
    ({"max_iters": 0}, "'max_iters' must be a whole number of at least 1"),
    ({"max_iters": 2.5}, "'max_iters' must be a whole number"),
    ({"max_iters": True}, "'max_iters' must be a whole number"),
    ({"patience": 0}, "'patience' must be a whole number of at least 1"),
    ({"match_every": -1}, "'match_every' must be a whole number of at least 1"),
    ({"tol": 1.0}, "'tol' (a relative improvement) must be below 1"),
    ({"tol": -0.1}, "'tol' must be a number of at least 0"),
    ({"sigma": 0.0}, "'sigma' must be a positive number"),
    ({"max_distance": -1}, "'max_distance' must be a positive number"),
    ({"num_betas": -1}, "'num_betas' must be a whole number of at least 0"),
    ({"lr_scale": {"betas": 0}}, "'lr_scale.betas' must be a positive number"),
    ({"lr_scale": {"bones": 2.0}}, "'lr_scale' names 'bones', not a parameter"),
    ({"part_stiffness": {"ears": -1.0}}, "'part_stiffness.ears' must be a number of at least 0"),
    ({"part_stiffness": [1.0]}, "'part_stiffness' must be an object"),
])  # fmt: skip
def test_a_bad_stage_is_refused_in_one_line_naming_it(change, message) -> None:
    data = {**GOOD, **change}
    with pytest.raises(GoatlabInputError) as e:
        Stage.from_json(data, "my.json: stage 2")
    text = str(e.value)
    assert message in text and text.startswith("my.json: stage 2") and "\n" not in text


def test_stage_validation_names_what_is_missing_and_what_is_not_an_object() -> None:
    with pytest.raises(GoatlabInputError, match=r"^s: stage 'pose': lacks 'free' and 'weights'$"):
        Stage.from_json({"name": "pose"}, "s: stage")
    with pytest.raises(GoatlabInputError, match="a stage must be a JSON object, got a list"):
        Stage.from_json([GOOD], "s")
    assert Stage.from_json(GOOD) == Stage("pose", ("orient", "pose"), {"landmark": 1.0, "pose_l2": 0.0})


def test_a_single_view_stage_file_refuses_what_that_fit_does_not_compute() -> None:
    with pytest.raises(GoatlabInputError, match="'weights' names 'landmark', not a term of this fit"):
        Stage.from_json(GOOD, "s", SINGLE_VIEW_TERMS, SINGLE_VIEW_PARAMETERS)
    with pytest.raises(GoatlabInputError, match="'free' names 'displacements'"):
        Stage.from_json({**GOOD, "free": ["displacements"], "weights": {}}, "s", SINGLE_VIEW_TERMS,
                        SINGLE_VIEW_PARAMETERS)  # fmt: skip
    assert "displacements" in PARAMETERS


def test_part_stiffness_must_name_the_models_parts() -> None:
    stage = Stage("detail", ("displacements",), {"laplacian": 1.0}, part_stiffness={"hooves": 2.0})
    with pytest.raises(GoatlabInputError, match="s.json: stage 'detail': part_stiffness names 'hooves'"):
        check_part_names([stage], ["body", "fore_legs"], "s.json")
    check_part_names(REGISTRATION_STAGES, ["body", "fore_legs", "hind_legs", "ears", "tail"])


# --- stage files -----------------------------------------------------------------------------------


def test_a_stage_file_round_trips(tmp_path) -> None:
    path = tmp_path / "stages.json"
    stages = (*REGISTRATION_STAGES, *RGBD_STAGES[:1], TRACK_STAGE)
    write_stage_file(path, stages[:2])
    assert write_stage_file(path, stages, "all of them") == path
    assert (tmp_path / "stages.prev.json").is_file()  # the file it replaced is kept
    data = json.loads(path.read_text())
    assert data["format"] == STAGES_FORMAT and data["description"] == "all of them"
    assert read_stage_file(path) == stages
    # The optional fields take their defaults.
    assert stages_from_json({"format": STAGES_FORMAT, "stages": [GOOD]}) == (Stage.from_json(GOOD),)


@pytest.mark.parametrize(("text", "message"), [
    ("{", "not valid JSON"),
    ("[]", "not a goatlab.stages/1 file"),
    ('{"format": "goatlab.fit/1", "stages": []}', "not a goatlab.stages/1 file (format tag 'goatlab.fit/1')"),
    ('{"format": "goatlab.stages/2", "stages": []}', "a version this goatlab does not read"),
    ('{"format": "goatlab.stages/1"}', "'stages' must be a non-empty list of stages, got null"),
    ('{"format": "goatlab.stages/1", "stages": []}', "'stages' must be a non-empty list"),
    ('{"format": "goatlab.stages/1", "stages": [], "notes": 1}', "unknown key 'notes'"),
    (json.dumps({"format": STAGES_FORMAT, "stages": [GOOD, GOOD]}), "two stages are named 'pose'"),
    (json.dumps({"format": STAGES_FORMAT, "stages": [GOOD, {**GOOD, "name": "b", "lr": -1}]}),
     "stage 2 'b': 'lr' must be a positive number, got -1"),
    ('{"format": "goatlab.stages/1", "stages": [{"name": "a", "free": ["pose"], "weights": {"shape": NaN}}]}',
     "'weights.shape' must be a number"),
])  # fmt: skip
def test_a_bad_stage_file_is_refused_naming_it(tmp_path, text, message) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(GoatlabInputError) as e:
        read_stage_file(path)
    assert str(e.value).startswith(str(path)) and message in str(e.value) and "\n" not in str(e.value)


def test_a_missing_stage_file_is_refused() -> None:
    with pytest.raises(GoatlabInputError, match="no_such.json: file not found"):
        read_stage_file("no_such.json")


def test_single_view_stage_rule() -> None:
    """A stage named "track" replaces the tracking stage; the others, two at least, the cold ones."""
    short = tuple(dataclasses.replace(s, max_iters=3) for s in RGBD_STAGES)
    track = dataclasses.replace(TRACK_STAGE, max_iters=4)
    assert single_view_stages((*short, track)) == (short, track)
    assert single_view_stages(short) == (short, TRACK_STAGE)
    assert single_view_stages((track,)) == (RGBD_STAGES, track)
    with pytest.raises(GoatlabInputError, match="my.json: one cold stage \\('place'\\)"):
        single_view_stages((short[0], track), "my.json")


def test_fit_json_stages_are_optional() -> None:
    fit = FitResult(np.zeros(3), np.zeros((2, 3)), np.zeros(3), 1.0, FitSource("scan.ply"))
    old = fit.to_json_dict()
    assert "stages" not in old and FitResult.from_json_dict(old).stages is None  # a fit.json of before
    with_stages = {**old, "stages": [{"name": "a", "run": {"history": [1.0]}}]}
    assert FitResult.from_json_dict(with_stages).stages == with_stages["stages"]
    with pytest.raises(GoatlabInputError, match="fit.json: 'stages' must be a list of stage objects"):
        FitResult.from_json_dict({**old, "stages": {"a": 1}})


# --- through the command ---------------------------------------------------------------------------


def _short(stages, iters: int) -> tuple[Stage, ...]:
    return tuple(dataclasses.replace(s, max_iters=iters) for s in stages)


def _check_recorded(fit_dir: Path, stages: tuple[Stage, ...]) -> None:
    """fit.json holds the stages run, each with a loss per iteration it ran."""
    data = json.loads((fit_dir / "fit.json").read_text())
    assert [e["name"] for e in data["stages"]] == [s.name for s in stages]
    for entry, stage in zip(data["stages"], stages):
        run = entry.pop("run")
        assert Stage.from_json(entry) == stage
        assert len(run["history"]) == run["iterations"] <= stage.max_iters and run["loss"] == run["history"][-1]
        assert set(run) == {"iterations", "converged", "seconds", "loss", "terms", "history"} and run["terms"]
    assert [s["name"] for s in data["quality"]["stages"]] == [s.name for s in stages]  # the summary as before
    assert read_fit_dir(fit_dir).stages is not None


def test_register_runs_the_stages_of_a_file(capsys, tmp_path) -> None:
    stages = _short(REGISTRATION_STAGES, 4)
    write_stage_file(tmp_path / "short.json", stages)
    out = tmp_path / "fit"
    code = main(["register", str(SCAN), "--landmarks", str(LANDMARKS), "--out", str(out), "--stages",
                 str(tmp_path / "short.json"), "--json"])  # fmt: skip
    fit = json.loads(capsys.readouterr().out)
    assert code == 0 and [len(e["run"]["history"]) for e in fit["stages"]] == [4, 4, 4, 4]
    _check_recorded(out, stages)
    # A batch passes the stages to each job.
    register_job(tmp_path / "job", str(SCAN), str(LANDMARKS), stages=stages[:2])
    _check_recorded(tmp_path / "job", stages[:2])


@pytest.mark.parametrize(("command", "stages", "message"), [
    ("register", {"format": STAGES_FORMAT, "stages": [{**GOOD, "weights": {"landmark": -1}}]}, "'weights.landmark'"),
    ("register", {"format": STAGES_FORMAT, "stages": [{**GOOD, "weights": {"depth": 1.0}}]}, "'depth', not a term"),
    ("register", {"format": STAGES_FORMAT, "stages": [{**GOOD, "part_stiffness": {"wings": 2.0}}]},
     "part_stiffness names 'wings', not a part of the model"),
    ("fit-rgbd", {"format": STAGES_FORMAT, "stages": [GOOD]}, "'landmark', not a term of this fit"),
    ("fit-rgbd", {"format": STAGES_FORMAT, "stages": [{**GOOD, "weights": {"depth": 1.0}}]}, "one cold stage"),
    ("fit-rgbd", [], "not a goatlab.stages/1 file"),
])  # fmt: skip
def test_a_bad_stage_file_is_refused_before_any_work(capsys, tmp_path, command, stages, message) -> None:
    bad = tmp_path / "bad stages.json"
    bad.write_text(json.dumps(stages))
    src = SCAN if command == "register" else VIEW
    out = tmp_path / "fit"
    code = main([command, str(src), "--out", str(out), "--stages", str(bad)])
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"goatlab: error: {bad}") and message in lines[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad stages.json"]


def test_fit_rgbd_runs_the_stages_of_a_file(capsys, tmp_path) -> None:
    cold = _short(RGBD_STAGES, 3)
    write_stage_file(tmp_path / "short.json", (dataclasses.replace(TRACK_STAGE, max_iters=2), *cold))
    out = tmp_path / "fit"
    code = main(["fit-rgbd", str(VIEW), "--out", str(out), "--stages", str(tmp_path / "short.json"), "--keep-failed"])
    capsys.readouterr()
    assert code == 0
    _check_recorded(out, cold)  # one frame: a cold fit, the tracking stage unused
