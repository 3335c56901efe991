"""Explain writes its caches into the run directory: tests work on private copies of the session runs."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def atloc_run(trained_run, copy_run) -> Path:
    """A private copy of the tiny ``atloc`` run (explain may write its caches there)."""
    return copy_run(trained_run)


@pytest.fixture
def basic_run(trained_basic_run, copy_run) -> Path:
    """A private copy of the tiny ``atloc-basic`` run."""
    return copy_run(trained_basic_run)
