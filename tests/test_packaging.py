"""Packaging: ui/ and plugins/ install under the goatlab namespace, never as top-level names, and
the library never imports them."""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_wheel_has_no_generic_top_level_names(tmp_path) -> None:
    pytest.importorskip("setuptools")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(REPO)],
                   check=True, capture_output=True)  # fmt: skip
    wheel = next(tmp_path.glob("goatlab-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert tops == {"goatlab"}, tops
    assert "goatlab/ui/__init__.py" in names and "goatlab/plugins/__init__.py" in names
    assert "goatlab/data/goat_model.npz" in names
    assert {f"goatlab/data/demo_frame/{f}" for f in ("depth.png", "color.png", "intrinsics.json", "truth.json")} <= set(names)


def test_namespaced_packages_resolve_to_the_repository_folders() -> None:
    assert Path(importlib.util.find_spec("goatlab.ui").origin).parent.name == "ui"
    assert Path(importlib.util.find_spec("goatlab.plugins").origin).parent.name == "plugins"


def test_library_never_imports_ui_or_plugins() -> None:
    for path in (REPO / "goatlab").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            for m in mods:
                assert m.split(".")[:2] not in (["goatlab", "ui"], ["goatlab", "plugins"]) and m.split(".")[0] not in (
                    "ui", "plugins"), f"{path}: imports {m}"  # fmt: skip
