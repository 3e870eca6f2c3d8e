"""Shared fixtures: the shipped model (loaded once) and paths to third-party data."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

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
