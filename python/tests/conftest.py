"""Shared fixtures: the repository's shipped model and golden cases."""

from pathlib import Path

import pytest

import structformer as sf

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def model() -> sf.Model:
    return sf.Model(REPO / "models" / "default.sfw")
