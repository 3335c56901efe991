"""Helpers the tests share: plain functions, classes and constants, imported as ``from tests.helpers import ...``.

Fixtures live in the conftest.py files (which call these); no test module
imports a conftest or another test module. What is here:

- paths: ``REPO``, ``APP`` (app/main.py), the real data (``SHARED_DATA``,
  ``REAL_ROBOTCAR``, ``REAL_SEQ``, ``REAL_LOOP_TRAIN``; the skip is the
  ``real_robotcar_root`` fixture of tests/conftest.py);
- tiny runs: ``tiny_args`` / ``tiny_config`` (a run of a few steps on the
  tiny street), ``link_copy`` (a private copy of a run),
  ``evaluated_copies`` (copies of the session runs, evaluated);
- writers of tiny datasets in the real on-disk formats (7-Scenes and RobotCar)
  and ``raises_dataset_error``; ``textured_sevenscenes_scene`` / ``textured_robotcar_loop``: the scenes the
  import tests score networks on, with textured images;
- the faults tests' ``World`` and ``snapshot`` / ``changes``;
- ``free_port``, ``viser_opens``, ``app_on_runs`` / ``each_app_view_opens`` (the app's AppTest on a runs
  folder), ``ins_heading_enu``, the Rerun readers ``rrd_entities`` /
  ``logged``, ``RESUME_ATOL``, ``TIMING_KEYS``;
- ``direct_trustworthiness`` / ``direct_own_group_share``: the embedding
  numbers written out point by point, to check explain.embedding_metrics.

Heavy modules (torch, cv2, pandas, scipy) are imported where they are used:
every pytest session imports this module through tests/conftest.py.

The RobotCar writer follows a known analytic trajectory (a circle in the
northing/easting plane at UTM-sized coordinates, heading along the motion,
small roll/pitch, altitude wobble), with INS rows at 50 Hz, images at 16 Hz
and a few non-GOOD rows whose positions are deliberately ``BAD_OFFSET_M`` off, so
which rows a reader's policy used shows in its poses.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import socket
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

if TYPE_CHECKING:
    import pandas as pd

    from atloc.runs.config import TrainConfig

# ---------------------------------------------------------------- paths

REPO = Path(__file__).resolve().parents[1]
#: The Streamlit app's entry point.
APP = REPO / "app" / "main.py"
#: Real data lies beside the repository: ``<repo>/../shared/data``.
SHARED_DATA = REPO.parent / "shared" / "data"
REAL_ROBOTCAR = SHARED_DATA / "robotcar"
#: The real LOOP training sequences and their image counts (``real_robotcar_root`` skips unless both are there).
REAL_LOOP_TRAIN = {"2014-06-26-08-53-56": 3040, "2014-06-26-09-24-58": 3164}
#: The real sequence the viewers' tests show.
REAL_SEQ = "2014-06-26-08-53-56"


# ---------------------------------------------------------------- tiny runs


def tiny_args(root: Path, out: Path, cache: Path, *extra: str) -> list[str]:
    """``atloc train`` flags for a run of a few steps on the tiny street."""
    return ["train", "--dataset", "robotcar", "--root", str(root), "--scene", "street", "--out", str(out),
            "--epochs", "2", "--batch-size", "8", "--resize", "48", "--crop-size", "32", "--lr", "1e-3",
            "--pretrained", "off", "--workers", "0", "--cache-dir", str(cache), "--no-progress", *extra]


def tiny_config(root: Path, out: Path, cache: Path, **overrides) -> TrainConfig:
    """The TrainConfig of ``tiny_args``; ``overrides`` set fields of the config, its data or its optimiser."""
    from atloc.runs.config import TrainConfig

    cfg = TrainConfig(out=out, pretrained="off", progress=False)
    cfg.data.dataset, cfg.data.root, cfg.data.scene = "robotcar", root, "street"
    cfg.data.resize, cfg.data.crop_size, cfg.data.workers, cfg.data.cache_dir = 48, 32, 0, cache
    cfg.optim.epochs, cfg.optim.batch_size, cfg.optim.lr = 2, 8, 1e-3
    for k, v in overrides.items():
        target = cfg.optim if hasattr(cfg.optim, k) else cfg.data if hasattr(cfg.data, k) else cfg
        if not hasattr(target, k):
            raise AttributeError(f"no config field {k!r}")
        setattr(target, k, v)
    return cfg


def link_copy(run: Path, dst: Path, ignore=None) -> Path:
    """A private copy of run folder ``run`` at ``dst`` that a test may change.

    Checkpoints (``*.pt``) are hard links to the original's (a copy would be
    ~400 MB per run): the code never writes into a checkpoint, it replaces one
    by rename, so the original stays as it was; a test that changes a
    checkpoint must do the same (``atloc.fileio.atomic_path``). Everything
    else is copied. ``ignore``: as for ``shutil.copytree``.
    """
    def copy(src: str, target: str) -> str:
        if src.endswith(".pt"):
            try:
                os.link(src, target)
                return target
            except OSError:  # another file system
                pass
        return shutil.copy2(src, target)

    shutil.copytree(run, dst, copy_function=copy, ignore=ignore)
    return dst


def evaluated_copies(runs: dict[str, Path], folder: Path,
                     sequences: tuple[str, ...] = ("LOOP1", "LOOP2")) -> dict[str, Path]:
    """Copies of session runs (``link_copy``) at ``folder / name``, each evaluated on ``sequences``.

    ``runs``: name -> run folder. Returns name -> the evaluated copy (metrics.json, predictions/), in the
    order given. Evaluation runs in-process, without loader workers or progress bars.
    """
    from atloc.evaluate import evaluate_run

    out = {}
    for name, src in runs.items():
        out[name] = link_copy(src, folder / name)
        evaluate_run(out[name], sequences=list(sequences), workers=0, progress=False)
    return out


# Resume must continue exactly: on CPU with the same thread count the weights
# come out bit-identical; the bound allows for a different reduction order.
RESUME_ATOL = 1e-6
#: Metrics-row fields that measure time: they differ between two runs of the same training.
TIMING_KEYS = frozenset({"images_per_s", "epoch_s", "wall_s"})


# ---------------------------------------------------------------- 7-Scenes


def write_pose_txt(path: Path, T: np.ndarray) -> None:
    """A 4x4 matrix in the 7-Scenes style (tab separated, trailing tab)."""
    path.write_text("".join("\t".join(f"{v:.7e}" for v in row) + "\t\n" for row in T))


def random_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    T[:, :3, 3] = rng.normal(0, 1.5, (n, 3))
    return T


def write_color_png(path: Path, rgb: np.ndarray) -> None:
    import cv2

    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def textured(rng: np.random.Generator, shape=(480, 640)) -> np.ndarray:
    """Smooth random structure plus noise: a one-pixel shift of the crop changes what a network sees."""
    import cv2

    small = rng.integers(0, 256, (12, 16, 3)).astype(np.uint8)
    big = cv2.resize(small, shape[::-1], interpolation=cv2.INTER_CUBIC).astype(np.int16)
    return np.clip(big + rng.integers(-40, 41, big.shape), 0, 255).astype(np.uint8)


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


def write_pseudo_gt(folder: Path, scene: str, splits: dict[str, dict[str, np.ndarray]], focal: float = 525.0,
                    similarity: tuple[float, np.ndarray, np.ndarray] | None = None) -> Path:
    """Write ``<folder>/<scene>_<split>.txt`` as visloc_pseudo_gt_limitations ships them, from camera-to-world
    poses (``splits[split][sequence folder]``, (N, 4, 4), frame i numbered i): ``rgb_file qw qx qy qz tx ty tz f``,
    world-to-camera, converted with SciPy. ``similarity`` (s, R, t): the poses moved into another frame first
    (centre ``s R c + t``, rotation ``R R_cw``). Returns ``folder``."""
    from scipy.spatial.transform import Rotation

    folder.mkdir(parents=True, exist_ok=True)
    for split, seqs in splits.items():
        lines = []
        for name, T in seqs.items():
            for i, pose in enumerate(T):
                R_cw, c = pose[:3, :3], pose[:3, 3]
                if similarity is not None:
                    s, R, t = similarity
                    R_cw, c = R @ R_cw, s * R @ c + t
                R_wc = R_cw.T
                x, y, z, w = Rotation.from_matrix(R_wc).as_quat()
                tx, ty, tz = -R_wc @ c
                numbers = " ".join(repr(float(v)) for v in (w, x, y, z, tx, ty, tz))
                lines.append(f"{name}/frame-{i:06d}.color.png {numbers} {focal}")
        (folder / f"{scene}_{split}.txt").write_text("\n".join(lines) + "\n")
    return folder


# ---------------------------------------------------------------- RobotCar

INS_HEADER = (
    "timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
    "velocity_north,velocity_east,velocity_down,roll,pitch,yaw"
).split(",")
N0, E0 = 5_736_300.0, 620_250.0  # Oxford-sized UTM coordinates
#: How far (each axis, metres) the non-GOOD rows lie off the true path: a policy's choice of rows shows.
BAD_OFFSET_M = 2.0
T0 = 1_403_772_868_980_061  # a real-looking microsecond timestamp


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
        from atloc.geometry import euler_zyx_to_matrix

        return euler_zyx_to_matrix(*self.rpy(s))


def make_ins(
    circle: Circle,
    times_s: np.ndarray,
    bad: np.ndarray | None = None,
) -> pd.DataFrame:
    """INS rows at ``times_s`` (seconds after T0) with all 15 published columns.

    ``bad`` (bool per row) marks rows INS_BAD_GPS_AGREEMENT, ``BAD_OFFSET_M`` off the truth.
    """
    import pandas as pd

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
        import cv2

        from atloc.data.bayer import mosaic_gbrg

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
    from atloc.data.index import DatasetMetadata

    DatasetMetadata(format=fmt, intrinsics=intrinsics, aliases=aliases or {}, generator={"by": "tests"}).write(scene_dir)


def raises_dataset_error(path: Path, fn, *args, line: int | None = None, **kwargs) -> str:
    """Call ``fn``: it must raise a one-line ``DatasetError`` naming ``path`` (and ``line``). Returns the message."""
    from atloc.errors import DatasetError

    with pytest.raises(DatasetError) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    if line is not None:
        assert f"{path}:{line}:" in msg, msg
    return msg


# ---------------------------------------------------------------- faults: a private world and snapshots


@dataclass
class World:
    """A fault test's private world (the ``world`` fixture of tests/faults/conftest.py)."""

    root: Path
    data: Path  # the dataset root (scene folder ``street`` below it)
    run: Path  # an ``atloc`` run, evaluated on LOOP1
    cache: Path  # the run's image stores

    @property
    def scene(self) -> Path:
        return self.data / "street"

    def seq(self, alias: str = "LOOP1") -> Path:
        """A sequence folder by alias."""
        meta = json.loads((self.scene / "atloc_dataset.json").read_text())
        return self.scene / meta["aliases"][alias]

    def images(self, alias: str = "LOOP1") -> list[Path]:
        return sorted((self.seq(alias) / "stereo" / "centre").glob("*.png"))

    def edit_config(self, **changes) -> None:
        """Set top-level (``model=...``) or nested (``data__crop_size=...``) fields of the run's config.json."""
        path = self.run / "config.json"
        config = json.loads(path.read_text())
        for key, value in changes.items():
            *parents, leaf = key.split("__")
            target = config
            for p in parents:
                target = target[p]
            target[leaf] = value
        path.write_text(json.dumps(config, indent=2))


def _fingerprint(path: Path) -> tuple:
    if path.suffix == ".pt":  # hundreds of MB, and only ever replaced by rename: a new inode
        st = path.stat()
        return st.st_size, st.st_mtime_ns, st.st_ino
    return (hashlib.sha256(path.read_bytes()).hexdigest(),)


def snapshot(root: Path) -> dict[str, tuple]:
    """Relative path -> fingerprint (content hash; size, mtime and inode for checkpoints) of every file."""
    return {p.relative_to(root).as_posix(): _fingerprint(p) for p in sorted(root.rglob("*")) if p.is_file()}


def changes(before: dict[str, tuple], root: Path, allowed_new: tuple[str, ...] = ()) -> list[str]:
    """What differs from ``before``: files lost or changed, and new files not under ``allowed_new`` prefixes."""
    after = snapshot(root)
    out = [f"lost {k}" for k in before if k not in after]
    out += [f"changed {k}" for k in before if k in after and after[k] != before[k]]
    out += [f"new {k}" for k in after if k not in before and not k.startswith(allowed_new)]
    return out


# ---------------------------------------------------------------- servers and viewers


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that was free a moment ago (bound to port 0, then released)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def ins_heading_enu(seq_dir: Path, timestamps: np.ndarray) -> np.ndarray:
    """The vehicle's heading at each image (east, north, up unit vectors) straight from ins.csv's yaw column.

    Independent of the code under test: yaw is measured from north towards
    east, so the heading is (sin yaw, cos yaw, 0); the INS row nearest each
    timestamp is used.
    """
    import pandas as pd

    ins = pd.read_csv(seq_dir / "gps" / "ins.csv", usecols=["timestamp", "yaw"])
    t = ins["timestamp"].to_numpy()
    k = np.clip(np.searchsorted(t, timestamps), 0, len(t) - 1)
    yaw = ins["yaw"].to_numpy()[k]
    return np.stack([np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=1)


def rrd_entities(path) -> set[str]:
    """Entity paths ``rerun rrd print`` lists (the CLI's own reading of the file)."""
    out = subprocess.run(["rerun", "rrd", "print", str(path)], capture_output=True, text=True, check=True).stdout
    return set(re.findall(r" - (/[^ ]*) - data columns", out))


def logged(path, entity: str, component: str) -> list:
    """Every row of ``component`` logged at ``entity`` (static rows first, then by frame), read back from the file."""
    from rerun.chunk import RrdReader

    rows = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        frames = batch.column("frame").to_pylist() if "frame" in batch.schema.names else [-1] * batch.num_rows
        rows += list(zip(frames, batch.column(component).to_pylist()))
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def loop_poses(n: int = 40, radius: float = 10.0, phase: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Frames around a circle, looking along it: positions (n, 3), quaternions (n, 4)."""
    from atloc.geometry import euler_zyx_to_matrix, matrix_to_quat

    a = phase + np.linspace(0, 2 * np.pi, n, endpoint=False)
    t = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], axis=1)
    q = matrix_to_quat(euler_zyx_to_matrix(np.zeros(n), np.zeros(n), a + np.pi / 2))
    return t, q


def count_calls(monkeypatch, calls: dict[str, int], key: str, owner, name: str) -> None:
    """Replace ``owner.name`` by a wrapper that counts its calls in ``calls[key]`` (and still calls it)."""
    real = getattr(owner, name)

    def counted(*args, **kwargs):
        calls[key] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(owner, name, counted)


def record_saliency_computations(monkeypatch) -> list[tuple]:
    """Make ``explain.saliency.compute_sequence_saliency`` record each call as (method, target, rows, options),
    still computing; returns the list it appends to (what the cache did not serve)."""
    from explain import saliency as sal

    calls: list[tuple] = []
    real = sal.compute_sequence_saliency

    def recorded(ref, method, target, rows, batch_size, options, progress):
        calls.append((method, target, list(rows), options))
        return real(ref, method, target, rows, batch_size, options, progress)

    monkeypatch.setattr(sal, "compute_sequence_saliency", recorded)
    return calls


def direct_trustworthiness(original: np.ndarray, embedded: np.ndarray, k: int, groups: np.ndarray | None = None
                           ) -> float:
    """Trustworthiness point by point from its definition (Venna and Kaski 2001), each point's candidates those
    of other groups when ``groups`` is given: 1 - sum of (input-space rank - k) over the false neighbours / the
    largest that sum can be. For points without ties in distance (ranks by a stable sort)."""
    x, e = np.asarray(original, np.float64), np.asarray(embedded, np.float64)
    n = len(x)
    penalty = worst = 0.0
    for i in range(n):
        others = [j for j in range(n) if j != i and (groups is None or groups[j] != groups[i])]
        by_input = sorted(others, key=lambda j: float(np.linalg.norm(x[i] - x[j])))
        rank = {j: r + 1 for r, j in enumerate(by_input)}
        near = sorted(others, key=lambda j: float(np.linalg.norm(e[i] - e[j])))[:k]
        penalty += sum(max(0, rank[j] - k) for j in near)
        worst += sum(max(0, r - k) for r in range(len(others) - k + 1, len(others) + 1))
    return 1.0 - penalty / worst


def direct_own_group_share(embedded: np.ndarray, groups: np.ndarray, k: int) -> float:
    """The mean over points of the share of their k nearest others (L2 in ``embedded``) that are of their group."""
    e = np.asarray(embedded, np.float64)
    shares = []
    for i in range(len(e)):
        near = sorted((j for j in range(len(e)) if j != i), key=lambda j: float(np.linalg.norm(e[i] - e[j])))[:k]
        shares.append(np.mean([groups[j] == groups[i] for j in near]))
    return float(np.mean(shares))


def textured_sevenscenes_scene(root: Path, scene: str, frames: dict[int, int], train: list[int], test: list[int],
                               pose_seed: int = 0, image_seed: int = 3) -> Path:
    """A 7-Scenes-format scene (``write_sevenscenes_scene``'s poses) with 640x480 ``textured`` colour images: what
    the import tests score a network on. Returns ``root``."""
    write_sevenscenes_scene(root, scene, frames=frames, train=train, test=test, images=False, seed=pose_seed)
    rng = np.random.default_rng(image_seed)
    for seq in sorted((root / scene).glob("seq-*")):
        for pose in sorted(seq.glob("*.pose.txt")):
            write_color_png(seq / pose.name.replace(".pose.txt", ".color.png"), textured(rng))
    return root


#: The sequence folders of LOOP1 and LOOP2.
LOOP1_FOLDER, LOOP2_FOLDER = "2014-06-23-15-41-25", "2014-06-23-15-36-04"


def textured_robotcar_loop(root: Path, train: list[str], test: list[str], image_seed: int) -> dict[str, np.ndarray]:
    """A RobotCar ``loop`` scene of LOOP1 and LOOP2 (``LOOP1_FOLDER``, ``LOOP2_FOLDER``; half a second each) with
    Bayer-mosaicked 48x64 ``textured`` images; ``train``/``test``: the split files' folders. Returns the image
    timestamps per sequence folder."""
    import cv2

    from atloc.data.bayer import mosaic_gbrg

    stamps = write_robotcar_scene(root, "loop", sequences=(LOOP1_FOLDER, LOOP2_FOLDER), images=False, duration_s=0.5,
                                  split_files={"train": train, "test": test})
    rng = np.random.default_rng(image_seed)
    for name, ts in stamps.items():
        folder = root / "loop" / name / "stereo" / "centre"
        folder.mkdir(parents=True)
        for t in ts:
            cv2.imwrite(str(folder / f"{t}.png"), mosaic_gbrg(textured(rng, (48, 64))))
    return stamps


#: The app's views (app/main.py's VIEWS), in the sidebar's order.
APP_VIEWS = ("Runs", "Frames", "Feature distance", "Embeddings", "Trajectories")


def viser_opens(runs: list[Path], seq: str) -> None:
    """``atloc view viser`` on ``runs`` starts a scene (on a free local port), which is stopped again."""
    from views import viser_view

    scene = viser_view.main(runs=list(runs), seq=seq, port=free_port(), block=False)
    try:
        assert scene is not None
    finally:
        scene.stop()


def app_on_runs(runs: dict[str, Path], folder: Path, monkeypatch, timeout: int = 300):
    """The app (streamlit's AppTest of app/main.py, run once) on a runs folder holding copies of ``runs`` under
    their names."""
    from streamlit.testing.v1 import AppTest

    for name, run in runs.items():
        shutil.copytree(run, folder / name)
    monkeypatch.setenv("ATLOC_APP_RUNS", str(folder))
    return AppTest.from_file(str(APP), default_timeout=timeout).run()


def each_app_view_opens(at) -> None:
    """Every view of the app draws without an exception or an error box."""
    for view in APP_VIEWS:
        at.sidebar.radio(key="view").set_value(view).run()
        assert not at.exception, (view, [e.value for e in at.exception])
        assert not at.error, (view, [e.value for e in at.error])


def fake_package_tree(root: Path, packages: tuple[str, ...], files: dict[str, str]) -> Path:
    """A source tree under ``root`` for the import scans' controls: each of ``packages`` with an empty
    ``__init__.py``, then ``files`` (path -> text)."""
    for package in packages:
        (root / package).mkdir(exist_ok=True)
        (root / package / "__init__.py").write_text("")
    for path, text in files.items():
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).write_text(text)
    return root
