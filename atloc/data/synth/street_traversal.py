"""One traversal of the street loop (``atloc.data.synth.street``) as functions of time: the vehicle's path
along the loop and its body pose, the light, and the traffic and people that pass (``Traversal``).

Pose conventions (docs/design.md §4): the body pose is x forward, y right, z down, ``R = Rz(yaw) Ry(pitch)
Rx(roll)`` from body to the local north-east-down frame (``street_world``); the camera centre is the body origin.
Times are seconds from the traversal's INS start, ``LEAD_US`` before its first image.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np

from atloc.data.rigid import euler_zyx_to_matrix
from atloc.data.synth.distractors import WALK_FRAMES, paint_colours
from atloc.data.synth.light import FrameLight
from atloc.data.synth.street_world import (LANE_HALF, N_SPRITE_PEOPLE, PARKING_HALF, ROAD_HALF, Distractors,
                                           StreetWorld, yaw_rotation)

IMAGE_PERIOD_US = 62_500  # 16 Hz, RobotCar's stereo rate
LEAD_US = 500_000  # the INS log starts this long before the first image and ends after the last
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
