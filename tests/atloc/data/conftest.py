"""Tiny datasets in the real on-disk formats, as fixtures (the writers are in tests/helpers.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers import write_robotcar_scene, write_sevenscenes_scene


@pytest.fixture
def sevenscenes(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    """(root, poses by sequence folder) of a 3-sequence ``chess`` scene with images."""
    return tmp_path, write_sevenscenes_scene(tmp_path)


@pytest.fixture
def robotcar(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    """(root, image timestamps by sequence) of a ``loop`` scene with the paper's two training folders."""
    return tmp_path, write_robotcar_scene(tmp_path)
