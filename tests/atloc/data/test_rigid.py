"""The readers' NumPy transforms agree with ``atloc.geometry`` (the model's, torch-based) and need no torch."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from atloc import geometry
from atloc.data import rigid


def test_the_same_matrices_as_geometry():
    rng = np.random.default_rng(0)
    roll, pitch, yaw = rng.uniform(-np.pi, np.pi, (3, 4, 5))
    R = rigid.euler_zyx_to_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(R, geometry.euler_zyx_to_matrix(roll, pitch, yaw), atol=1e-12)
    t = rng.normal(size=(4, 5, 3))
    np.testing.assert_allclose(rigid.make_pose(R, t), geometry.make_pose(R, t), atol=0)
    for a, b in zip(rigid.rotation_deviation(R), geometry.rotation_deviation(R)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    # a scaled matrix is not a rotation, by the same numbers
    dev, det = rigid.rotation_deviation(R * 1.1)
    assert np.allclose(dev, 0.21) and np.allclose(det, 1.331)


def test_yaw_alone_turns_north_to_east():
    R = rigid.euler_zyx_to_matrix(0.0, 0.0, np.pi / 2)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_bad_shapes():
    with pytest.raises(ValueError, match="expected R"):
        rigid.make_pose(np.eye(4), np.zeros(3))
    with pytest.raises(ValueError, match=r"R: expected shape \(\.\.\., 3, 3\)"):
        rigid.rotation_deviation(np.eye(4))


def test_reading_a_dataset_imports_no_torch(tiny_street):
    code = ("import sys; from atloc.data.robotcar import read_robotcar; "
            f"i = read_robotcar({str(tiny_street)!r}, 'street', 'test', require_images=False); "
            "assert len(i) > 0; print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
