"""``atloc.data.robotcar_ins``: the INS log read and interpolated at given timestamps (the coverage policy
through the reader: tests/atloc/data/test_robotcar.py)."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from atloc.data.robotcar_ins import InsLog, interpolate_ins, read_ins
from atloc.geometry import euler_zyx_to_matrix, matrix_to_quat, rotation_error_deg

from tests.atloc.data.test_robotcar import SEQ_A


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    return rotation_error_deg(matrix_to_quat(Ra), matrix_to_quat(Rb))


def test_yaw_convention_is_rz_ry_rx():
    roll, pitch, yaw = np.array([0.3, -0.1]), np.array([0.2, 0.05]), np.array([6.1, 1.0])
    expected = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], -1)).as_matrix()
    np.testing.assert_allclose(euler_zyx_to_matrix(roll, pitch, yaw), expected, atol=1e-12)


def test_interpolation_at_ins_timestamps_reproduces_the_rows(robotcar):
    root, _ = robotcar
    ins = read_ins(root / "loop" / SEQ_A / "gps" / "ins.csv")
    poses, keep = interpolate_ins(ins, ins.timestamps)
    assert keep.all()
    np.testing.assert_allclose(poses[:, :3, 3], ins.positions, atol=1e-9)
    np.testing.assert_allclose(poses[:, :3, :3], ins.rotations, atol=1e-9)


def _two_row_log(p0, p1, R0, R1, dt_us: int) -> InsLog:
    return InsLog(
        path=None, timestamps=np.array([1_000_000, 1_000_000 + dt_us], np.int64),
        positions=np.stack([p0, p1]), velocities=np.zeros((2, 3)), rotations=np.stack([R0, R1]),
        lines=np.array([2, 3]), rows=2,
    )


@settings(max_examples=40, deadline=None)
@given(
    p=st.lists(st.floats(-1e3, 1e3), min_size=6, max_size=6),
    q=st.lists(st.floats(-1, 1), min_size=8, max_size=8).filter(
        lambda v: np.linalg.norm(v[:4]) > 0.1 and np.linalg.norm(v[4:]) > 0.1),
    frac=st.floats(0, 1),
    dt_us=st.integers(1_000, 4_000_000),
)
def test_interpolation_between_two_good_rows_lies_on_the_segment(p, q, frac, dt_us):
    p0, p1 = np.array(p[:3]), np.array(p[3:])
    R0, R1 = Rotation.from_quat(q[:4]).as_matrix(), Rotation.from_quat(q[4:]).as_matrix()
    log = _two_row_log(p0, p1, R0, R1, dt_us)
    t = log.timestamps[0] + int(round(frac * dt_us))
    s = (t - log.timestamps[0]) / dt_us
    poses, keep = interpolate_ins(log, np.array([t]))
    assert keep.all()
    np.testing.assert_allclose(poses[0, :3, 3], p0 + s * (p1 - p0), atol=1e-6)
    # slerp: the rotation splits the angle from R0 to R1 in proportion s : 1 - s
    total = _angle_deg(R0, R1)
    assert abs(_angle_deg(R0, poses[0, :3, :3]) - s * total) < 1e-4
    assert abs(_angle_deg(poses[0, :3, :3], R1) - (1 - s) * total) < 1e-4


# ---------------------------------------------------------------- the real LOOP files


@pytest.mark.parametrize("rows, count, not_good", [("all", 10219, 802), ("good", 9417, 0)])
def test_real_interpolation_reproduces_the_rows_read(real_robotcar_root, rows, count, not_good):
    ins = read_ins(real_robotcar_root / "loop" / SEQ_A / "gps" / "ins.csv", rows)
    df = pd.read_csv(real_robotcar_root / "loop" / SEQ_A / "gps" / "ins.csv")
    used = df if rows == "all" else df[df.ins_status == "INS_SOLUTION_GOOD"]
    assert len(ins) == len(used) == count and ins.rows == 10219 and ins.not_good == not_good
    poses, keep = interpolate_ins(ins, used.timestamp.to_numpy())
    assert keep.all()
    np.testing.assert_allclose(poses[:, :3, 3], used[["northing", "easting", "altitude"]].to_numpy(), atol=1e-6)
    R = euler_zyx_to_matrix(*(used[c].to_numpy(copy=True) for c in ("roll", "pitch", "yaw")))
    np.testing.assert_allclose(poses[:, :3, :3], R, atol=1e-9)
