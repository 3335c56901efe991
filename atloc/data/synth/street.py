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

import datetime as dt
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atloc.data.rigid import euler_zyx_to_matrix
from atloc.data.robotcar_camera import CENTRE_INTRINSICS, OPTICAL_TO_BODY
from atloc.data.robotcar_images import IMAGE_FOLDER
from atloc.data.robotcar_ins import INS_BAD, INS_FILE, INS_GOOD
from atloc.data.robotcar_poses import TIMESTAMPS_FILE
from atloc.data.synth import writers
from atloc.data.synth.annotations import frame_record, save_annotations, stack_records
from atloc.data.synth.distractors import WALK_FRAMES, paint_colours
from atloc.data.synth.light import FrameLight, add_flare, glare_strength, sensor
from atloc.data.synth.street_world import (LANE_HALF, N_SPRITE_PEOPLE, PARKING_HALF, ROAD_HALF, Distractors,
                                           StreetWorld, yaw_rotation)
from atloc.errors import AtLocError

log = logging.getLogger(__name__)

DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_FRAMES = 160, 120, 240
IMAGE_PERIOD_US = 62_500  # 16 Hz, RobotCar's stereo rate
INS_PERIOD_US = 20_000  # 50 Hz
LEAD_US = 500_000  # the INS log starts this long before the first image and ends after the last
UTM_ORIGIN = np.array([5736000.0, 620000.0, 60.0])  # northing, easting, altitude of the local origin
UTM_ZONE = "30U"
LATLON_ORIGIN = (51.761980, -1.261028)  # about where UTM_ORIGIN lies (Oxford)
#: The formats the street is written in, its own first.
FORMATS = ("robotcar", "cambridge")
CAMERA_HEIGHT = 1.6
KEEPOUT_S, KEEPOUT_OFF = 8.0, 1.5  # half length along the road and half width across it, metres
PARKED_OFFSET = -(ROAD_HALF + PARKING_HALF) / 2  # the inner parking strip


@dataclass(frozen=True)
class SeqSpec:
    """One traversal: its name, role and what it looks like."""

    name: str
    role: str  # "train" | "test" | "probe"
    alias: str | None
    frames: int
    camera: str  # "drive" (one lap) | "parked" | "slow" (along the first straight)
    sun_az: float  # degrees from north towards east
    sun_el: float  # degrees above the horizon
    level: float
    ambient: float
    exposure: float
    glare: float
    sky: str
    clouds: float = 0.0  # depth of the cloud modulation of the sun, 0..1
    swing: float = 0.03  # relative amplitude of the exposure changes
    density: float = 1.0  # distractor density
    start: float = 0.0  # where on the loop the lap starts, fraction of its length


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


def _start_us(name: str) -> int:
    t = dt.datetime.strptime(name, "%Y-%m-%d-%H-%M-%S").replace(tzinfo=dt.timezone.utc)
    return int(t.timestamp()) * 1_000_000


class Traversal:
    """A sequence's camera path, light and distractors as functions of time (seconds from its INS start)."""

    def __init__(self, spec: SeqSpec, index: int, world: StreetWorld, seed: int):
        rng = np.random.default_rng([seed, 101, index])
        self.spec, self.index, self.loop = spec, index, world.loop
        self.t0_us = _start_us(spec.name)
        jitter = rng.integers(-40, 41, spec.frames)
        self.image_ts = self.t0_us + LEAD_US + np.arange(spec.frames) * IMAGE_PERIOD_US + jitter
        self.duration = (self.image_ts[-1] - self.t0_us + LEAD_US) / 1e6
        T = spec.frames * IMAGE_PERIOD_US / 1e6
        L = self.loop.length
        self.phase = rng.uniform(0, 2 * np.pi, 8)
        if spec.camera == "drive":
            self.s0, self.speed = spec.start * L, 0.97 * L / T
        elif spec.camera == "slow":
            self.s0, self.speed = 8.0, 5.0
        else:
            self.s0, self.speed = 20.0, 0.0
        sun_az, sun_el = np.radians(spec.sun_az), np.radians(spec.sun_el)
        self.to_sun = np.array([np.cos(sun_el) * np.cos(sun_az), np.cos(sun_el) * np.sin(sun_az), -np.sin(sun_el)])
        self._make_distractors(rng)

    # ------------------------------------------------------------ camera

    def lane(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre-line arc length and lateral offset of the vehicle. (T,) -> ((T,), (T,))."""
        t = np.asarray(t, np.float64)
        ph = self.phase
        if self.spec.camera == "parked":
            return np.full_like(t, self.s0), np.full_like(t, PARKED_OFFSET)
        w = 2 * np.pi / max(self.duration, 1e-3)
        s = self.s0 + self.speed * (t - LEAD_US / 1e6) + 0.08 * self.speed / (2 * w) * np.sin(2 * w * t + ph[0])
        off = -LANE_HALF + 0.15 * np.sin(2 * np.pi * t / 7.0 + ph[1])
        return s, off

    def position(self, t: np.ndarray) -> np.ndarray:
        """Camera centre (body origin) in NED. (T,) -> (T, 3)."""
        s, off = self.lane(t)
        ne = self.loop.frame(s, off)[0]
        bounce = 0.01 * np.sin(2 * np.pi * 1.3 * t + self.phase[2]) if self.speed else 0.0 * t
        return np.concatenate([ne, -(CAMERA_HEIGHT + bounce)[:, None]], 1)

    def state(self, t: np.ndarray):
        """Body pose at times ``t`` (T,): position NED (T, 3), velocity NED (T, 3), roll/pitch/yaw (T, 3)."""
        t = np.asarray(t, np.float64)
        h = 1e-3
        p = self.position(t)
        v = (self.position(t + h) - self.position(t - h)) / (2 * h)
        if self.speed:
            yaw = np.arctan2(v[:, 1], v[:, 0])
            ph = self.phase
            roll = 0.006 * np.sin(2 * np.pi * t / 2.3 + ph[3]) + 0.003 * np.sin(2 * np.pi * t / 0.9 + ph[4])
            pitch = -0.004 + 0.005 * np.sin(2 * np.pi * t / 1.7 + ph[5])
        else:
            v = np.zeros_like(p)
            tan = self.loop.frame(self.lane(t)[0])[1]
            yaw = np.arctan2(tan[:, 1], tan[:, 0])
            roll, pitch = np.full_like(t, 0.012), np.full_like(t, -0.006)  # parked on the camber
        return p, v, np.stack([roll, pitch, yaw], 1)

    def body_poses(self, t: np.ndarray) -> np.ndarray:
        """Body-to-NED poses (T, 4, 4) in the local frame."""
        p, _, rpy = self.state(t)
        T = np.tile(np.eye(4), (len(p), 1, 1))
        # NumPy's sin and cos, as the reader's: torch's differ in the last bit for some angles, and the
        # generated bytes are pinned to these
        T[:, :3, :3] = euler_zyx_to_matrix(rpy[:, 0], rpy[:, 1], rpy[:, 2])
        T[:, :3, 3] = p
        return T

    def seconds(self, ts_us: np.ndarray) -> np.ndarray:
        return (np.asarray(ts_us, np.int64) - self.t0_us) / 1e6

    # ------------------------------------------------------------ light

    def light(self, t: float) -> FrameLight:
        sp, ph = self.spec, self.phase
        w = 2 * np.pi / max(self.duration, 1e-3)
        cloud = 0.5 + 0.5 * np.sin(3 * w * t + ph[6]) * np.cos(1.3 * w * t + ph[7])
        level = sp.level * (1 - sp.clouds * cloud)
        exposure = sp.exposure * (1 + sp.swing * np.sin(w * t + ph[6] + 1.0))
        return FrameLight(level=float(level), ambient=sp.ambient, exposure=float(exposure),
                          glare_gain=float(sp.glare * level / max(sp.level, 1e-6)))

    # ------------------------------------------------------------ distractors

    def _make_distractors(self, rng: np.random.Generator) -> None:
        sp, L = self.spec, self.loop.length
        f = sp.density
        T = self.duration
        s_cam = float(self.lane(np.array([T / 2]))[0][0])
        cars: list[tuple] = []  # (mode, s0, off, v, gap_mean, gap_amp, hl, hw, hh)

        def dims() -> tuple[float, float, float]:
            r = rng.random()
            if r < 0.1:
                return 5.5, 1.25, 1.5  # bus
            if r < 0.3:
                return rng.uniform(2.5, 3.0), 1.0, 1.1  # van
            return rng.uniform(2.0, 2.4), rng.uniform(0.85, 0.95), rng.uniform(0.7, 0.8)

        if sp.camera == "parked":  # traffic in both lanes passes the parked camera during the probe
            for _ in range(int(round(10 * f))):
                v = rng.uniform(7, 12)
                lane = rng.choice([-1, 1])
                t_pass = rng.uniform(-0.5, T)
                cars.append((0, s_cam + lane * v * t_pass, lane * LANE_HALF, -lane * v, 0, 0, *dims()))
        else:
            for _ in range(int(round(8 * f))):  # oncoming lane, clockwise
                cars.append((0, rng.uniform(0, L), LANE_HALF, -rng.uniform(7, 13), 0, 0, *dims()))
            for k in range(int(round(1 * f))):  # lead vehicles in the camera's own lane, well ahead
                cars.append((1, 0, -LANE_HALF, 0, rng.uniform(18, 30) + 25 * k, rng.uniform(2, 5), *dims()[:1],
                             rng.uniform(0.85, 0.95), rng.uniform(0.7, 0.8)))
        n_parked = int(round(10 * f)) if sp.camera != "slow" else 6
        for _ in range(n_parked):
            cars.append((2, rng.uniform(0, L), rng.choice([-1, 1]) * -PARKED_OFFSET, 0, 0, 0,
                         rng.uniform(2.0, 2.4), rng.uniform(0.85, 0.95), rng.uniform(0.7, 0.8)))
        people = []  # (s0, off, v, height)
        n_people = int(round(14 * f)) if sp.camera != "parked" else 10
        for _ in range(n_people):
            side = rng.choice([-1, 1])
            s0 = rng.uniform(0, L) if sp.camera != "parked" else s_cam + rng.uniform(-12, 30)
            people.append((s0, side * rng.uniform(6.0, 8.5), rng.choice([-1, 1]) * rng.uniform(0.8, 1.6),
                           rng.uniform(1.6, 1.9)))
        self.car_p = np.array(cars, np.float64).reshape(-1, 9)
        self.car_phase = rng.uniform(0, 2 * np.pi, len(self.car_p))
        self.car_paint = paint_colours(rng, len(self.car_p))
        self.people_p = np.array(people, np.float64).reshape(-1, 4)
        self.people_look = rng.integers(0, N_SPRITE_PEOPLE, len(self.people_p))
        self.people_phase = rng.uniform(0, 1, len(self.people_p))
        # keep-out: drop any distractor whose footprint ever enters the camera's zone
        t = self.seconds(self.image_ts)
        s_c, off_c = self.lane(t)
        cs, coff = self._car_lane(t)
        bad = (np.abs(self.loop.wrap(cs - s_c[:, None])) < KEEPOUT_S + self.car_p[:, 6]) & \
            (np.abs(coff - off_c[:, None]) < KEEPOUT_OFF + self.car_p[:, 7])
        keep = ~bad.any(0)
        self.car_p, self.car_phase, self.car_paint = self.car_p[keep], self.car_phase[keep], self.car_paint[keep]
        ps = self._people_s(t)
        bad = (np.abs(self.loop.wrap(ps - s_c[:, None])) < KEEPOUT_S + 0.3) & \
            (np.abs(self.people_p[:, 1] - off_c[:, None]) < KEEPOUT_OFF + 0.3)
        keep = ~bad.any(0)
        self.people_p, self.people_look, self.people_phase = \
            self.people_p[keep], self.people_look[keep], self.people_phase[keep]

    def _car_lane(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and offset of every vehicle. (T,) -> ((T, C), (T, C))."""
        c = self.car_p
        t = np.asarray(t, np.float64)[:, None]
        s_cam = self.lane(t[:, 0])[0][:, None]
        follow = s_cam + c[:, 4] + c[:, 5] * np.sin(2 * np.pi * t / 9.0 + self.car_phase)
        s = np.where(c[:, 0] == 1, follow, c[:, 1] + c[:, 3] * t)
        return s, np.broadcast_to(c[:, 2], s.shape)

    def _people_s(self, t: np.ndarray) -> np.ndarray:
        return self.people_p[:, 0] + self.people_p[:, 2] * np.asarray(t, np.float64)[:, None]

    def distractors(self, t: float) -> Distractors:
        """Boxes and billboards at time ``t``."""
        c = self.car_p
        s, off = (x[0] for x in self._car_lane(np.array([t])))
        ne, tan, _ = self.loop.frame(s, off)
        yaw = np.arctan2(tan[:, 1], tan[:, 0]) + np.where(c[:, 3] < 0, np.pi, 0.0)
        if len(c):
            yaw = yaw + np.where(c[:, 0] == 2, np.where(self.car_phase > np.pi, np.pi, 0.0), 0.0)
        centre = np.concatenate([ne, -c[:, 8:9]], 1)
        p = self.people_p
        ps = self._people_s(np.array([t]))[0]
        pne = self.loop.frame(ps, p[:, 1])[0]
        foot = np.concatenate([pne, np.zeros((len(p), 1))], 1)
        step = (np.floor(2.0 * t + 2 * self.people_phase) % WALK_FRAMES).astype(np.int64)
        return Distractors(centre=centre, rot=yaw_rotation(yaw), half=c[:, 6:9].copy(), paint=self.car_paint,
                           foot=foot, width=np.full(len(p), 0.55), height=p[:, 3].copy(),
                           sprite=self.people_look * WALK_FRAMES + step)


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


def check_size(width: int, height: int, frames: int) -> None:
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise AtLocError(f"image size {width}x{height}: width and height must be even and at least 16")
    if frames < 5:
        raise AtLocError(f"--frames {frames}: at least 5 frames per training sequence")


def main(out: Path, seed: int = 0, frames: int = DEFAULT_FRAMES, width: int = DEFAULT_WIDTH,
         height: int = DEFAULT_HEIGHT, scene: str = "street", overwrite: bool = False,
         workers: int | None = None, format: str = FORMATS[0]) -> Path:
    """Generate the street loop under ``<out>/<scene>`` in the RobotCar format (``format``: or ``cambridge``);
    returns that folder."""
    check_size(width, height, frames)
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
