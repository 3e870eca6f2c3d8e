"""The apps' path arguments (``goatlab ui studio|annotate|rig``): a file where a folder must be, a
folder where a file must be, a path that is not there, each refused through ``goatlab.cli.main``
in one line naming the path, exit 2, before any server starts (no browser needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from goatlab.cli import main as cli_main

REPO = Path(__file__).resolve().parents[1]
SYNTH = REPO / "sample_data" / "synth"


@pytest.fixture
def no_server(monkeypatch) -> None:
    """A server started would fail the test: every app serves through viser.ViserServer."""

    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("a server was started before the arguments were checked")

    monkeypatch.setattr("goatlab.ui.common.viser.ViserServer", refuse)


@pytest.mark.parametrize("argv, named", [
    (["studio", str(SYNTH), "--fits", "{file}"], "{file}: exists and is not a folder"),
    (["studio", "{file}"], "{file}: not a folder"),
    (["studio", str(SYNTH), "--model", "{folder}"], "{folder}: a folder, not a model file"),
    (["studio", str(SYNTH), "--fits", "{file}/fits"], "is a file, not a folder"),
    (["annotate", str(SYNTH), "--model", "{folder}"], "{folder}: a folder, not a model file"),
    (["annotate", str(SYNTH), "--hotkeys", "{folder}"], "{folder}"),
    (["annotate", "{folder}/none"], "{folder}/none"),
    (["rig", "--model", "{folder}"], "{folder}: a folder, not a model file"),
    (["rig", "--model", "{file}"], "{file}: not a readable .npz model file"),
    (["live", "--breed", "nubian"], "goat_model.npz: unknown breed 'nubian'; the model knows saanen_adult"),
    (["live", "--goat", " ", "--herd", "{folder}/herd.sqlite"], "goat ID ' ': expected 1-64 printable characters"),
    (["live", "--herd", "{file}"], "{file}: not a goatlab herd file"),
])  # fmt: skip
def test_a_path_of_the_wrong_kind_is_refused_before_serving(argv, named, no_server, tmp_path, capsys) -> None:
    file, folder = tmp_path / "a_file.txt", tmp_path / "a_folder"
    file.write_text("not a folder\n")
    folder.mkdir()
    fill = {"file": str(file), "folder": str(folder)}
    assert cli_main(["ui", *[a.format(**fill) for a in argv]]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named.format(**fill) in err, err
