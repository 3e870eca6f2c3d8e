"""Shared fixtures: the shipped model (loaded once) and paths to third-party data."""

from __future__ import annotations

from pathlib import Path

import pytest

from goatlab.model import DEFAULT_MODEL_PATH, ModelData, load_model

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def model_data() -> ModelData:
    """The shipped goat model."""
    return load_model(DEFAULT_MODEL_PATH)
