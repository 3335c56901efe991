"""``atloc synth street``: a street loop written in the Oxford RobotCar format (or, ``--format cambridge``,
in the Cambridge Landmarks one: ``seqN/frameNNNNN.png`` RGB images and the optical cameras' poses in the local
north-east-down frame, metres, in ``dataset_train.txt`` / ``dataset_test.txt`` / ``dataset_probe.txt``).

Eight traversals of one closed loop (``street_world``): four for training
(two clear, two overcast, each starting at another place on the loop),
LOOP1 (dusk, low sun, glare) and LOOP2 (broken cloud) for testing with more
traffic, and two probes for the feature-distance
study: PROBE_STATIC (parked while traffic and people pass) and PROBE_LIGHT
(driving slowly into a low sun while clouds and exposure change).

Pose conventions (docs/design.md §4): the INS row is the vehicle body pose, body x
forward, y right, z down, ``R = Rz(yaw) Ry(pitch) Rx(roll)`` from body to
north-east-down, position (northing, easting, altitude). The camera centre is
the body origin and its optical axis is body x. INS rows are written at every
image timestamp (and at 50 Hz between), so the reader's interpolation
returns the render pose exactly (to the 1e-6 rounding of the CSV).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from atloc.data.robotcar_camera import CENTRE_INTRINSICS, OPTICAL_TO_BODY
from atloc.data.robotcar_images import IMAGE_FOLDER
from atloc.data.robotcar_ins import INS_BAD, INS_FILE, INS_GOOD
from atloc.data.robotcar_poses import TIMESTAMPS_FILE
from atloc.data.synth import writers
from atloc.data.synth.annotations import frame_record, save_annotations, stack_records
from atloc.data.synth.light import add_flare, glare_strength, sensor
from atloc.data.synth.street_traversal import SeqSpec, Traversal
from atloc.data.synth.street_world import StreetWorld
from atloc.errors import AtLocError

log = logging.getLogger(__name__)

DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_FRAMES = 160, 120, 240
INS_PERIOD_US = 20_000  # 50 Hz
UTM_ORIGIN = np.array([5736000.0, 620000.0, 60.0])  # northing, easting, altitude of the local origin
UTM_ZONE = "30U"
LATLON_ORIGIN = (51.761980, -1.261028)  # about where UTM_ORIGIN lies (Oxford)
#: The formats the street is written in, its own first.
FORMATS = ("robotcar", "cambridge")


def sequence_specs(frames: int) -> list[SeqSpec]:
    """The eight traversals; test sequences get 4/5 and probes 2/5 of ``frames`` (one training lap's length).

    Four shorter training laps rather than two long ones: each place is seen
    under four lights and traffic states, so a model can tell the static
    street from what passes through it.
    """
    n_test, n_probe = max(2, frames * 4 // 5), max(2, frames * 2 // 5)
    return [
        SeqSpec("2026-01-05-09-12-31", "train", None, frames, "drive", 130, 24, 1.0, 0.45, 1.0, 0.6, "clear"),
        # two training laps are overcast, so training sees two kinds of light; the test laps add a
        # low sun with glare, heavier cloud, exposure swings and 2.5x the traffic
        SeqSpec("2026-01-06-14-47-05", "train", None, frames, "drive", 230, 34, 0.9, 0.5, 1.0, 0.6, "grey",
                clouds=0.4, swing=0.08, start=0.5),
        SeqSpec("2026-01-07-11-02-13", "train", None, frames, "drive", 170, 40, 1.05, 0.5, 1.0, 0.6, "clear",
                start=0.25),
        SeqSpec("2026-01-08-15-40-52", "train", None, frames, "drive", 260, 20, 0.85, 0.45, 1.05, 0.8, "grey",
                clouds=0.25, swing=0.05, start=0.75),
        SeqSpec("2026-01-12-16-03-44", "test", "LOOP1", n_test, "drive", 195, 16, 0.9, 0.4, 1.1, 1.0, "clear",
                swing=0.08, density=2.5, start=0.25),
        SeqSpec("2026-01-13-11-25-19", "test", "LOOP2", n_test, "drive", 110, 26, 1.0, 0.55, 0.9, 0.8, "grey",
                clouds=0.55, swing=0.12, density=2.5, start=0.75),
        SeqSpec("2026-01-14-10-30-00", "probe", "PROBE_STATIC", n_probe, "parked", 130, 24, 1.0, 0.45, 1.0, 0.6,
                "clear", swing=0.0, density=1.0),
        SeqSpec("2026-01-14-10-41-27", "probe", "PROBE_LIGHT", n_probe, "slow", 40, 12, 1.3, 0.4, 0.95, 1.4, "clear",
                clouds=0.85, swing=0.4, density=0.0),
    ]


def ned_to_utm(p: np.ndarray) -> np.ndarray:
    """Local NED (..., 3) -> (northing, easting, altitude) (..., 3)."""
    p = np.asarray(p, np.float64)
    return np.stack([UTM_ORIGIN[0] + p[..., 0], UTM_ORIGIN[1] + p[..., 1], UTM_ORIGIN[2] - p[..., 2]], -1)


def utm_to_ned(nea: np.ndarray) -> np.ndarray:
    """(northing, easting, altitude) (..., 3) -> local NED (..., 3)."""
    nea = np.asarray(nea, np.float64)
    return np.stack([nea[..., 0] - UTM_ORIGIN[0], nea[..., 1] - UTM_ORIGIN[1], UTM_ORIGIN[2] - nea[..., 2]], -1)


def body_to_camera(body_to_ned: np.ndarray) -> np.ndarray:
    """Body pose(s) in NED (..., 4, 4) -> optical camera-to-NED (..., 4, 4) (same centre)."""
    out = np.array(body_to_ned, np.float64, copy=True)
    out[..., :3, :3] = out[..., :3, :3] @ np.array(OPTICAL_TO_BODY)
    return out


class StreetJob:
    """Everything needed to render and write any frame; forked into the workers."""

    def __init__(self, root: Path, seed: int, frames: int, width: int, height: int, fmt: str = FORMATS[0]):
        self.root, self.seed, self.width, self.height, self.format = root, seed, width, height, fmt
        self.intr = CENTRE_INTRINSICS.scaled(width, height)  # the RobotCar centre camera at this size
        self.K = self.intr.matrix()
        self.world = StreetWorld(np.random.default_rng([seed, 7]))
        self.seqs = [Traversal(spec, i, self.world, seed) for i, spec in enumerate(sequence_specs(frames))]

    def render_rgb(self, seq: int, frame: int):
        """RGB uint8 (H, W, 3), distractor owner map (H, W), light, glare (strength, (2,) xy), distractor count."""
        tr = self.seqs[seq]
        t = float(tr.seconds(tr.image_ts[frame : frame + 1])[0])
        cam = body_to_camera(tr.body_poses(np.array([t]))[0])
        light, dyn = tr.light(t), tr.distractors(t)
        rad, _, owner = self.world.render(self.K, self.width, self.height, cam, tr.to_sun, light, tr.spec.sky, dyn)
        visible = self.world.sun_visible(cam[:3, 3], tr.to_sun, dyn)
        g, xy = glare_strength(self.K, cam, tr.to_sun, self.width, self.height, light.glare_gain, visible)
        add_flare(rad, xy, g)
        rgb = sensor(rad, light.exposure, np.random.default_rng([self.seed, 202, seq, frame]))
        return rgb, owner, light, (g, xy), dyn.count

    def folder(self, seq: int) -> Path:
        """The sequence's folder: the RobotCar one by date, Cambridge's ``seqN``."""
        name = writers.cambridge_folder(seq) if self.format == "cambridge" else self.seqs[seq].spec.name
        return self.root / name

    def render_frame(self, seq: int, frame: int) -> dict:
        tr = self.seqs[seq]
        rgb, owner, light, (g, xy), _ = self.render_rgb(seq, frame)
        if self.format == "cambridge":
            writers.write_color_png(self.folder(seq) / writers.cambridge_image(frame), rgb)
        else:
            writers.write_bayer_png(self.folder(seq) / IMAGE_FOLDER / f"{int(tr.image_ts[frame])}.png", rgb)
        return frame_record(owner, light, g, xy)


def _ins_rows(tr: Traversal, rng: np.random.Generator):
    """INS timestamps and status: every image timestamp plus a 50 Hz grid, a few bursts of bad rows."""
    grid = tr.t0_us + np.arange(0, int(tr.duration * 1e6) + 1, INS_PERIOD_US) + rng.integers(-300, 301)
    near = np.abs(grid[:, None] - tr.image_ts[None]).min(1) < 3000
    grid = grid[~near]
    ts = np.concatenate([grid, tr.image_ts])
    is_image = np.concatenate([np.zeros(len(grid), bool), np.ones(len(tr.image_ts), bool)])
    order = np.argsort(ts, kind="stable")
    ts, is_image = ts[order], is_image[order]
    bad = np.zeros(len(ts), bool)
    for _ in range(max(2, len(ts) // 400)):
        k = rng.integers(5, max(6, len(ts) - 10))
        run = np.arange(k, min(k + rng.integers(2, 6), len(ts) - 5))
        bad[run[~is_image[run]]] = True  # image rows stay GOOD: the reader interpolates from them exactly
    return ts, bad


def _write_sequence(job: StreetJob, tr: Traversal, results: list[dict]) -> np.ndarray:
    """Timestamps, INS, VO and annotations of one traversal; returns its reader-convention poses (N, 4, 4)."""
    seq_dir = job.root / tr.spec.name
    rng = np.random.default_rng([job.seed, 303, tr.index])
    writers.write_stereo_timestamps(seq_dir / TIMESTAMPS_FILE, tr.image_ts)
    ts, bad = _ins_rows(tr, rng)
    p, v, rpy = tr.state(tr.seconds(ts))
    p = p + bad[:, None] * rng.normal(0, 0.6, p.shape) * np.array([1, 1, 0.3])  # bad GPS agreement drifts
    nea = ned_to_utm(p)
    lat = LATLON_ORIGIN[0] + (nea[:, 0] - UTM_ORIGIN[0]) / 111_250.0
    lon = LATLON_ORIGIN[1] + (nea[:, 1] - UTM_ORIGIN[1]) / (111_320.0 * np.cos(np.radians(LATLON_ORIGIN[0])))
    status = np.where(bad, INS_BAD, INS_GOOD)
    writers.write_ins_csv(seq_dir / INS_FILE, ts, status, lat, lon, nea[:, 0], nea[:, 1], nea[:, 2], v, rpy,
                          UTM_ZONE)
    t_img = tr.seconds(tr.image_ts)
    body = tr.body_poses(t_img)
    rel = np.linalg.inv(body[:-1]) @ body[1:]  # pose of each source image in the previous (destination) image
    R = rel[:, :3, :3]
    vo_rpy = np.stack([np.arctan2(R[:, 2, 1], R[:, 2, 2]), -np.arcsin(np.clip(R[:, 2, 0], -1, 1)),
                       np.arctan2(R[:, 1, 0], R[:, 0, 0])], 1)
    writers.write_vo_csv(seq_dir / "vo" / "vo.csv", tr.image_ts[1:], tr.image_ts[:-1], rel[:, :3, 3], vo_rpy)
    poses = body.copy()
    poses[:, :3, 3] = ned_to_utm(body[:, :3, 3])  # the reader's pairing: NED rotation, (N, E, altitude)
    save_annotations(
        seq_dir, np.stack([r["mask"] for r in results]),
        frame_ids=tr.image_ts.astype(np.int64), poses=poses, cam_to_world=body_to_camera(body), K=job.K,
        **stack_records(results), utm_origin=UTM_ORIGIN, markers=job.world.markers,
        marker_corners=job.world.marker_corners,
    )
    return poses


def _write_cambridge_sequence(job: StreetJob, tr: Traversal, results: list[dict]) -> list[str]:
    """The annotations of one traversal in the Cambridge layout; returns its pose file lines (the optical
    cameras in the local north-east-down frame, where the renderer put them)."""
    seq_dir = job.folder(tr.index)
    cams = body_to_camera(tr.body_poses(tr.seconds(tr.image_ts)))
    ids = np.arange(1, len(cams) + 1, dtype=np.int64)  # the reader's frame ids: frame00001.png is 1
    save_annotations(
        seq_dir, np.stack([r["mask"] for r in results]), frame_ids=ids, poses=cams, cam_to_world=cams, K=job.K,
        **stack_records(results), markers=job.world.markers, marker_corners=job.world.marker_corners,
    )
    return [writers.cambridge_pose_line(f"{seq_dir.name}/{writers.cambridge_image(i)}", T) for i, T in enumerate(cams)]


def main(out: Path, seed: int = 0, frames: int = DEFAULT_FRAMES, width: int = DEFAULT_WIDTH,
         height: int = DEFAULT_HEIGHT, scene: str = "street", overwrite: bool = False,
         workers: int | None = None, format: str = FORMATS[0]) -> Path:
    """Generate the street loop under ``<out>/<scene>`` in the RobotCar format (``format``: or ``cambridge``);
    returns that folder."""
    writers.check_size(width, height, frames)
    if format not in FORMATS:
        raise AtLocError(f"--format {format}: the street is written as {' or '.join(FORMATS)}")
    out = Path(out)
    with writers.staging(out, scene, overwrite) as tmp:
        job = StreetJob(tmp, seed, frames, width, height, format)
        for tr in job.seqs:
            (job.folder(tr.index) / ("" if format == "cambridge" else IMAGE_FOLDER)).mkdir(parents=True)
        specs = [tr.spec for tr in job.seqs]
        results = writers.render_sequences(job, [s.frames for s in specs], workers, desc=f"street {scene}")
        generator = writers.generator_record("street", out, scene, seed, frames, width, height,
                                             format if format != FORMATS[0] else None,
                                             utm_origin=UTM_ORIGIN.tolist(), utm_zone=UTM_ZONE)
        if format == "cambridge":
            lines = [_write_cambridge_sequence(job, tr, res) for tr, res in zip(job.seqs, results)]
            aliases = writers.write_cambridge_scene(tmp, job.intr, specs, lines, generator,
                                                    [job.folder(tr.index).name for tr in job.seqs])
        else:
            for tr, res in zip(job.seqs, results):
                _write_sequence(job, tr, res)
            aliases = writers.write_scene_files(
                tmp, "robotcar", job.intr, specs,
                {"train_split.txt": [s.name for s in specs if s.role == "train"],
                 "test_split.txt": [s.name for s in specs if s.role == "test"]}, generator)
    target = out / scene
    log.info("wrote %s: %d sequences, %d images (%dx%d), %s format; aliases %s", target, len(specs),
             sum(s.frames for s in specs), width, height, "Cambridge Landmarks" if format == "cambridge" else
             "RobotCar", aliases)
    return target
