"""Shared fixtures: the shipped model (loaded once), paths to third-party data, and the viser apps'
servers and headless browser (``tests/browser.py``)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import pytest
import torch
from browser import Browser, Served, chromium_missing

from goatlab.model import DEFAULT_MODEL_PATH, ModelData, load_model

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


def pytest_configure(config: pytest.Config) -> None:
    """The test session is an entry point, and sets its thread count once, as the CLI and the apps
    do: one torch thread for every test (the fits run so in the CLI and the apps), so that no test
    depends on another's setting and a loaded machine is not slowed further by oversubscribed
    threads."""
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def model_data() -> ModelData:
    """The shipped goat model."""
    return load_model(DEFAULT_MODEL_PATH)


@pytest.fixture(scope="session")
def rig_walk(model_data: ModelData) -> list:
    """Three captures of one doe walking under a side + overhead rig, 0.2 m apart (a fast walk):
    ``goatlab.synth.rig_views.RigCase`` objects, rendered once for the rig tests."""
    import numpy as np

    from goatlab.synth.herd import sample_herd
    from goatlab.synth.rig_views import rig_cases

    rng = np.random.default_rng(3)
    return list(rig_cases(model_data, sample_herd(1, rng, model_data), ["walking"], 3, rng, "side+overhead"))


@pytest.fixture(scope="module")
def browser(request: pytest.FixtureRequest) -> Iterator[Browser]:
    """Headless chromium for a test module, its viewport the module's ``BROWSER_SIZE`` (width,
    height; default 900 x 640, small: WebGL draws in software). Skips, saying why, without one."""
    missing = chromium_missing()
    if missing is not None:
        pytest.skip(f"no headless browser: {missing}")
    width, height = getattr(request.module, "BROWSER_SIZE", (900, 640))
    with Browser(width=width, height=height) as b:
        yield b


@pytest.fixture
def served() -> Iterator[Served]:
    """A viser server on a free port for one test (no browser), stopped at its end."""
    with closing(Served()) as s:
        yield s


@pytest.fixture
def gui(browser: Browser) -> Iterator[Served]:
    """A viser server on a free port for one test, with the module's browser to open pages on it
    (:meth:`Served.open`); the pages closed and the server stopped at its end."""
    with closing(Served(browser)) as s:
        yield s
