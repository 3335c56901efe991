"""Writers of tiny datasets in the real on-disk formats, and fixtures that use them.

The RobotCar writer follows a known analytic trajectory (a circle in the
northing/easting plane at UTM-sized coordinates, heading along the motion,
small roll/pitch, altitude wobble), with INS rows at 50 Hz, images at 16 Hz
and a few non-GOOD rows whose positions are deliberately ``BAD_OFFSET_M`` off, so
which rows a reader's policy used shows in its poses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from atloc.data.bayer import mosaic_gbrg
from atloc.data.index import DatasetMetadata
from atloc.errors import DatasetError
from atloc.geometry import euler_zyx_to_matrix

INS_HEADER = (
    "timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
    "velocity_north,velocity_east,velocity_down,roll,pitch,yaw"
).split(",")
N0, E0 = 5_736_300.0, 620_250.0  # Oxford-sized UTM coordinates
#: How far (each axis, metres) the non-GOOD rows lie off the true path: a policy's choice of rows shows.
BAD_OFFSET_M = 2.0
T0 = 1_403_772_868_980_061  # a real-looking microsecond timestamp


# ---------------------------------------------------------------- 7-Scenes


def write_pose_txt(path: Path, T: np.ndarray) -> None:
    """A 4x4 matrix in the 7-Scenes style (tab separated, trailing tab)."""
    path.write_text("".join("\t".join(f"{v:.7e}" for v in row) + "\t\n" for row in T))


def random_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    T[:, :3, 3] = rng.normal(0, 1.5, (n, 3))
    return T


def write_color_png(path: Path, rgb: np.ndarray) -> None:
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def write_sevenscenes_scene(
    root: Path,
    scene: str = "chess",
    frames: dict[int, int] | None = None,
    train: list[int] | None = (1, 2),
    test: list[int] | None = (3,),
    images: bool = True,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Write ``<root>/<scene>`` with ``frames[seq_number]`` frames per sequence.

    Returns the written poses by folder name, (N, 4, 4) each. A split given as
    None is not written.
    """
    frames = frames or {1: 4, 2: 3, 3: 3}
    rng = np.random.default_rng(seed)
    scene_dir = root / scene
    scene_dir.mkdir(parents=True, exist_ok=True)
    for name, split in (("TrainSplit.txt", train), ("TestSplit.txt", test)):
        if split is not None:
            (scene_dir / name).write_text("".join(f"sequence{n}\n" for n in split))
    out = {}
    for n, count in frames.items():
        seq = scene_dir / f"seq-{n:02d}"
        seq.mkdir()
        T = random_poses(count, rng)
        for i in range(count):
            write_pose_txt(seq / f"frame-{i:06d}.pose.txt", T[i])
            if images:
                rgb = np.zeros((6, 8, 3), np.uint8)
                rgb[..., 0], rgb[..., 1], rgb[..., 2] = 200, 10 * n, i  # R, G, B distinct
                write_color_png(seq / f"frame-{i:06d}.color.png", rgb)
        out[seq.name] = T
    return out


# ---------------------------------------------------------------- RobotCar


@dataclass
class Circle:
    """Analytic vehicle motion: pose and velocity at any time (seconds from T0)."""

    radius: float = 40.0
    period: float = 8.0  # one loop: the heading passes through every value, yaw wraps at 2 pi

    def position(self, s: np.ndarray) -> np.ndarray:
        w = 2 * np.pi / self.period
        return np.stack([N0 + self.radius * np.sin(w * s), E0 + self.radius * (1 - np.cos(w * s)),
                         100.0 + 0.5 * np.sin(s)], -1)

    def velocity(self, s: np.ndarray) -> np.ndarray:
        w = 2 * np.pi / self.period
        return np.stack([self.radius * w * np.cos(w * s), self.radius * w * np.sin(w * s), 0.5 * np.cos(s)], -1)

    def rpy(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = 2 * np.pi / self.period
        yaw = np.mod(w * s, 2 * np.pi)  # heading from north towards east, in [0, 2 pi) like the real files
        return 0.02 * np.sin(3 * s), 0.01 * np.cos(2 * s), yaw

    def rotation(self, s: np.ndarray) -> np.ndarray:
        return euler_zyx_to_matrix(*self.rpy(s))


def make_ins(
    circle: Circle,
    times_s: np.ndarray,
    bad: np.ndarray | None = None,
) -> pd.DataFrame:
    """INS rows at ``times_s`` (seconds after T0) with all 15 published columns.

    ``bad`` (bool per row) marks rows INS_BAD_GPS_AGREEMENT, ``BAD_OFFSET_M`` off the truth.
    """
    s = np.asarray(times_s, dtype=np.float64)
    p, v = circle.position(s), circle.velocity(s)
    roll, pitch, yaw = circle.rpy(s)
    bad = np.zeros(len(s), bool) if bad is None else bad
    p = p + bad[:, None] * BAD_OFFSET_M
    return pd.DataFrame({
        "timestamp": T0 + np.round(s * 1e6).astype(np.int64),
        "ins_status": np.where(bad, "INS_BAD_GPS_AGREEMENT", "INS_SOLUTION_GOOD"),
        "latitude": 51.76, "longitude": -1.25, "altitude": p[:, 2],
        "northing": p[:, 0], "easting": p[:, 1], "down": -p[:, 2], "utm_zone": "30U",
        "velocity_north": v[:, 0], "velocity_east": v[:, 1], "velocity_down": -v[:, 2],
        "roll": roll, "pitch": pitch, "yaw": yaw,
    })[INS_HEADER]


def write_robotcar_sequence(
    seq_dir: Path,
    image_times_s: np.ndarray,
    ins: pd.DataFrame,
    images: bool = True,
) -> np.ndarray:
    """Write one sequence folder; returns the image timestamps (int64 us)."""
    (seq_dir / "gps").mkdir(parents=True, exist_ok=True)
    ins.to_csv(seq_dir / "gps" / "ins.csv", index=False, float_format="%.6f")
    ts = T0 + np.round(np.asarray(image_times_s) * 1e6).astype(np.int64)
    (seq_dir / "stereo.timestamps").write_text("".join(f"{t} 1\n" for t in ts))
    if images:
        centre = seq_dir / "stereo" / "centre"
        centre.mkdir(parents=True, exist_ok=True)
        rgb = np.zeros((6, 8, 3), np.uint8)
        rgb[:] = (200, 100, 30)
        raw = mosaic_gbrg(rgb)
        for t in ts:
            cv2.imwrite(str(centre / f"{t}.png"), raw)
    return ts


def default_ins(circle: Circle, duration_s: float = 4.0, seed: int = 0) -> pd.DataFrame:
    """50 Hz INS over ``duration_s`` with every 13th row non-GOOD."""
    times = np.arange(0.0, duration_s + 1e-9, 0.02)
    bad = np.zeros(len(times), bool)
    bad[5::13] = True
    return make_ins(circle, times, bad)


def write_robotcar_scene(
    root: Path,
    scene: str = "loop",
    sequences: tuple[str, ...] = ("2014-06-26-08-53-56", "2014-06-26-09-24-58"),
    images: bool = True,
    duration_s: float = 4.0,
    split_files: dict[str, list[str]] | None = None,
) -> dict[str, np.ndarray]:
    """A scene whose sequences all follow ``Circle()``; images at 16 Hz inside the INS span.

    Returns image timestamps by sequence name.
    """
    circle = Circle()
    out = {}
    for k, name in enumerate(sequences):
        image_s = np.arange(0.001 + 0.003 * k, duration_s - 0.01, 0.0625)
        out[name] = write_robotcar_sequence(root / scene / name, image_s, default_ins(circle, duration_s), images)
    for split, names in (split_files or {}).items():
        (root / scene / f"{split}_split.txt").write_text("# written by the tests\n" + "".join(n + "\n" for n in names))
    return out


def write_metadata(scene_dir: Path, fmt: str, aliases: dict[str, str] | None = None, intrinsics: dict | None = None) -> None:
    DatasetMetadata(format=fmt, intrinsics=intrinsics, aliases=aliases or {}, generator={"by": "tests"}).write(scene_dir)


# ---------------------------------------------------------------- fixtures


@pytest.fixture
def sevenscenes(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    """(root, poses by sequence folder) of a 3-sequence ``chess`` scene with images."""
    return tmp_path, write_sevenscenes_scene(tmp_path)


@pytest.fixture
def robotcar(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    """(root, image timestamps by sequence) of a ``loop`` scene with the paper's two training folders."""
    return tmp_path, write_robotcar_scene(tmp_path)


def _shared_data() -> Path:
    # tests/atloc/data/conftest.py -> repo root is parents[3]; shared/ lies beside the repo
    return Path(__file__).resolve().parents[3].parent / "shared" / "data"


REAL_ROBOTCAR = _shared_data() / "robotcar"
REAL_LOOP_TRAIN = {"2014-06-26-08-53-56": 3040, "2014-06-26-09-24-58": 3164}


@pytest.fixture(scope="session")
def real_robotcar_root() -> Path:
    """The real LOOP ground-truth files, or a skip saying where they were looked for."""
    missing = [s for s in REAL_LOOP_TRAIN if not (REAL_ROBOTCAR / "loop" / s / "gps" / "ins.csv").is_file()]
    if missing:
        pytest.skip(f"real RobotCar LOOP files not found under {REAL_ROBOTCAR / 'loop'} (expected <repo>/../shared/data)")
    return REAL_ROBOTCAR


def raises_dataset_error(path: Path, fn, *args, line: int | None = None, **kwargs) -> str:
    """Call ``fn``: it must raise a one-line ``DatasetError`` naming ``path`` (and ``line``). Returns the message."""
    with pytest.raises(DatasetError) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    if line is not None:
        assert f"{path}:{line}:" in msg, msg
    return msg


@pytest.fixture(scope="session")
def helpers():
    """The helpers of this file, as a fixture, so test modules need not import conftest
    (which depends on how pytest imports the test folders)."""
    from types import SimpleNamespace

    return SimpleNamespace(
        write_pose_txt=write_pose_txt, random_poses=random_poses, write_color_png=write_color_png,
        write_sevenscenes_scene=write_sevenscenes_scene, Circle=Circle, make_ins=make_ins,
        write_robotcar_sequence=write_robotcar_sequence, default_ins=default_ins,
        write_robotcar_scene=write_robotcar_scene, write_metadata=write_metadata,
        raises=raises_dataset_error, T0=T0, INS_HEADER=INS_HEADER, REAL_LOOP_TRAIN=REAL_LOOP_TRAIN,
        BAD_OFFSET_M=BAD_OFFSET_M,
    )
