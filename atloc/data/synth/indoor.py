"""``atloc synth indoor``: a furnished room written in the 7-Scenes format (or, ``--format cambridge``, in the
Cambridge Landmarks one: ``seqN/frameNNNNN.png`` RGB images, no depth, and the same camera-to-world poses in
``dataset_train.txt`` / ``dataset_test.txt`` / ``dataset_probe.txt``).

Six hand-held sequences of one room (``indoor_world``): seq-01 and seq-02 for
training (lamp on, some daylight, one person), seq-03 (TEST1: lamp off, bright
window, glare) and seq-04 (TEST2: dim flickering lamp, exposure swings) for
testing with more people walking about, and two probes: seq-05
(PROBE_STATIC: a camera on a tripod while people pass) and seq-06
(PROBE_LIGHT: a slow pan while lamp, daylight and exposure change).

Poses are camera-to-world with optical axes x right, y down, z forward
(7-Scenes' convention), metres, in the room frame (z up).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atloc.data.index import Intrinsics
from atloc.data.synth import writers
from atloc.data.synth.annotations import frame_record, save_annotations, stack_records
from atloc.data.synth.distractors import WALK_FRAMES
from atloc.data.synth.indoor_world import N_SPRITE_PEOPLE, WINDOW, IndoorWorld, People
from atloc.data.synth.light import FrameLight, add_flare, glare_strength, sensor
from atloc.errors import AtLocError

log = logging.getLogger(__name__)

DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_FRAMES = 160, 120, 400
FPS = 30.0  # the Kinect's frame rate
FOCAL_640 = 525.0  # focal length at 640x480 (docs/design.md §4), scaled with the width
KEEPOUT = 1.0  # people never come nearer to the camera centre than this (horizontal), metres
FREE = (np.array([1.8, 1.6, 1.15]), np.array([4.2, 3.4, 1.75]))  # where the hand-held camera may be
WINDOW_CENTRE = np.array([(WINDOW[0] + WINDOW[1]) / 2, 5.0, (WINDOW[2] + WINDOW[3]) / 2])
#: The formats the room is written in, its own first.
FORMATS = ("7scenes", "cambridge")


@dataclass(frozen=True)
class SeqSpec:
    """One sequence: folder number, role, light and people."""

    number: int
    role: str  # "train" | "test" | "probe"
    alias: str | None
    frames: int
    camera: str  # "handheld" | "tripod" | "pan"
    lamp: float
    daylight: float
    ambient: float
    exposure: float
    glare: float
    people: int
    swing: float = 0.03  # relative exposure change
    flicker: float = 0.0  # depth of the lamp's dimming
    day_change: float = 0.0  # depth of the daylight's change
    look: float | None = None  # yaw (degrees) the hand-held sweep is centred on; None: anywhere

    @property
    def name(self) -> str:
        return f"seq-{self.number:02d}"


def sequence_specs(frames: int) -> list[SeqSpec]:
    """The six sequences; test sequences get 2/5 and probes 1/5 of ``frames`` (the training length)."""
    n_test, n_probe = max(2, frames * 2 // 5), max(2, frames // 5)
    return [
        SeqSpec(1, "train", None, frames, "handheld", 0.9, 0.5, 0.35, 1.0, 0.5, 1),
        SeqSpec(2, "train", None, frames, "handheld", 1.0, 0.3, 0.3, 1.05, 0.5, 1),
        SeqSpec(3, "test", "TEST1", n_test, "handheld", 0.0, 1.3, 0.3, 1.0, 1.5, 4, swing=0.1, look=55.0),
        SeqSpec(4, "test", "TEST2", n_test, "handheld", 0.6, 0.2, 0.25, 1.3, 0.8, 4, swing=0.2, flicker=0.6),
        SeqSpec(5, "probe", "PROBE_STATIC", n_probe, "tripod", 0.9, 0.5, 0.35, 1.0, 0.5, 4, swing=0.0),
        SeqSpec(6, "probe", "PROBE_LIGHT", n_probe, "pan", 0.6, 0.7, 0.3, 1.0, 1.2, 0, swing=0.35, flicker=0.9,
                day_change=0.8),
    ]


def look_rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Camera-to-world rotations (z-up world) looking along yaw/pitch, rolled about the optical axis.

    Columns are the optical x (right), y (down), z (forward) axes. (T,) x3 -> (T, 3, 3).
    """
    f = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], -1)
    r = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], -1)  # f x up, normalised
    dn = np.cross(f, r)
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    r2, d2 = c * r + s * dn, -s * r + c * dn
    return np.stack([r2, d2, f], -1)


class Recording:
    """A sequence's camera path, light and people as functions of time (seconds from its first frame)."""

    def __init__(self, spec: SeqSpec, index: int, world: IndoorWorld, seed: int):
        rng = np.random.default_rng([seed, 111, index])
        self.spec, self.index, self.world = spec, index, world
        self.times = np.arange(spec.frames) / FPS
        self.duration = max(self.times[-1], 1e-3)
        self.amp = rng.uniform([0.6, 0.45, 0.1], [0.7, 0.5, 0.12])[:, None] * np.array([1.0, 0.55])  # (3, 2)
        self.freq = 2 * np.pi / rng.uniform(5, 12, (3, 2))
        self.phase = rng.uniform(0, 2 * np.pi, (3, 2))
        self.ang_phase = rng.uniform(0, 2 * np.pi, 6)
        self.yaw0 = rng.uniform(0, 2 * np.pi)
        self.yaw_rate = rng.choice([-1, 1]) * rng.uniform(0.4, 0.55)  # rad/s: a training sequence turns about once
        if spec.look is not None:  # sweep across the given direction (TEST1: into the bright window)
            self.yaw0 = np.radians(spec.look) - self.yaw_rate * self.duration / 2 + rng.uniform(-0.3, 0.3)
        self._make_people(rng)

    def poses(self, t: np.ndarray) -> np.ndarray:
        """Camera-to-world (T, 4, 4) at times ``t`` (T,)."""
        t = np.asarray(t, np.float64)
        ap = self.ang_phase
        if self.spec.camera == "tripod":
            pos = np.tile([3.4, 2.5, 1.45], (len(t), 1))
            yaw, pitch, roll = np.full_like(t, np.pi), np.full_like(t, -0.08), np.zeros_like(t)
        elif self.spec.camera == "pan":
            a = t / self.duration
            pos = np.array([2.2, 2.0, 1.4]) + a[:, None] * np.array([1.4, 0.8, 0.1])
            yaw, pitch = 1.15 + 0.85 * a, 0.02 + 0.04 * np.sin(2 * np.pi * a)
            roll = 0.01 * np.sin(2.1 * t + ap[0])
        else:
            centre = (FREE[0] + FREE[1]) / 2
            wave = (self.amp[None] * np.sin(self.freq[None] * t[:, None, None] + self.phase[None])).sum(-1)
            tremor = 0.004 * np.sin(2 * np.pi * np.array([2.7, 3.1, 2.3]) * t[:, None] + ap[:3])
            pos = centre + wave + tremor
            yaw = self.yaw0 + self.yaw_rate * t + 0.35 * np.sin(0.9 * t + ap[3])
            pitch = -0.12 + 0.12 * np.sin(0.7 * t + ap[4])
            roll = 0.035 * np.sin(0.5 * t + ap[5]) + 0.006 * np.sin(2 * np.pi * 2.9 * t)
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3] = look_rotation(yaw, pitch, roll)
        T[:, :3, 3] = pos
        return T

    def light(self, t: float) -> tuple[FrameLight, float]:
        """The frame's light and its daylight level."""
        sp = self.spec
        w = 2 * np.pi / self.duration
        ap = self.ang_phase
        flick = 0.5 + 0.5 * np.sin(2.3 * w * t + ap[0]) * np.cos(0.7 * w * t + ap[1])
        lamp = sp.lamp * (1 - sp.flicker * flick)
        day = sp.daylight * (1 - sp.day_change * (0.5 + 0.5 * np.cos(w * t + ap[2])))
        exposure = sp.exposure * (1 + sp.swing * np.sin(w * t + ap[3]))
        return FrameLight(level=float(lamp), ambient=sp.ambient, exposure=float(exposure),
                          glare_gain=float(sp.glare * day / max(sp.daylight, 1e-6))), float(day)

    # ------------------------------------------------------------ people

    def _make_people(self, rng: np.random.Generator) -> None:
        """Simulate people walking between waypoints who step aside when the camera comes near.

        Positions are simulated frame by frame (so they are fixed for the
        sequence and any frame can be rendered alone); a person who still
        ends up inside the keep-out (cornered) is dropped and drawn again.
        """
        poses = self.poses(self.times)
        cams = poses[:, :2, 3]
        ahead = cams[np.minimum(np.arange(len(cams)) + 6, len(cams) - 1)]  # where the camera is about to be
        tracks, looks = [], []
        for _ in range(self.spec.people):
            for _try in range(20):
                if self.spec.camera == "tripod":  # to and fro across the tripod's view, starting in it
                    x = rng.uniform(1.7, 2.1)
                    way = np.array([[x, rng.uniform(1.7, 3.3)], *np.array([[x, 1.3], [x, 3.7]])[rng.permutation(2)]])
                else:  # towards places the camera looks at, in time order, so people walk into the view
                    way = []
                    for i in np.sort(rng.integers(0, len(cams), 12)):
                        f = poses[i, :2, 2] / max(np.linalg.norm(poses[i, :2, 2]), 1e-9)
                        p = cams[i] + f * rng.uniform(1.8, 3.2) + np.array([-f[1], f[0]]) * rng.uniform(-0.7, 0.7)
                        if self._free(p):
                            way.append(p)
                    way = np.array(way).reshape(-1, 2)
                track = self._walk(way, rng.uniform(0.7, 1.2), cams, ahead)
                if track is not None:
                    tracks.append(track)
                    looks.append((rng.uniform(1.55, 1.9), int(rng.integers(N_SPRITE_PEOPLE)), rng.uniform(0, 2)))
                    break
        self.people_xy = np.stack(tracks, 1) if tracks else np.zeros((len(self.times), 0, 2))  # (N, Q, 2)
        self.people_look = looks

    def _free(self, p: np.ndarray, margin: float = 0.3) -> bool:
        """Whether a floor point is inside the room and clear of the furniture."""
        w = self.world
        lo = w.box_centre[:, :2] - w.box_half[:, :2] - margin
        hi = w.box_centre[:, :2] + w.box_half[:, :2] + margin
        in_room = np.all(p > 0.35) and p[0] < 6.0 - 0.35 and p[1] < 5.0 - 0.35
        return bool(in_room and not ((p > lo) & (p < hi)).all(-1).any())

    def _walk(self, way: np.ndarray, speed: float, cams: np.ndarray, ahead: np.ndarray) -> np.ndarray | None:
        """Positions (N, 2) of one person, or None if they could not keep out of the camera's way."""
        if len(way) < 2:
            return None
        step = speed / FPS
        p, k = way[0].copy(), 1
        out = np.empty((len(cams), 2))
        for i in range(len(cams)):
            goal = way[k % len(way)]
            to_goal = goal - p
            if np.linalg.norm(to_goal) < step:
                k += 1
            move = to_goal / max(np.linalg.norm(to_goal), 1e-9)
            for c in (cams[i], ahead[i]):
                away = p - c
                dist = np.linalg.norm(away)
                if dist < KEEPOUT + 0.6:  # yield: walk away from the camera, sideways along the goal
                    move = 0.3 * move + away / max(dist, 1e-9)
                    move /= max(np.linalg.norm(move), 1e-9)
            nxt = p + step * move
            if self._free(nxt, 0.25):
                p = nxt
            out[i] = p
        if np.linalg.norm(out - cams, axis=1).min() <= KEEPOUT:
            return None
        return out

    def people_at(self, frame: int) -> People:
        xy = self.people_xy[frame]
        t = frame / FPS
        foot = np.concatenate([xy, np.zeros((len(xy), 1))], 1)
        step = [int(np.floor(2.0 * t + look[2])) % WALK_FRAMES for look in self.people_look]
        return People(foot=foot, width=np.full(len(xy), 0.5), height=np.array([look[0] for look in self.people_look]),
                      sprite=np.array([look[1] * WALK_FRAMES + s for look, s in zip(self.people_look, step)], np.int64))


class IndoorJob:
    """Everything needed to render and write any frame; forked into the workers."""

    def __init__(self, root: Path, seed: int, frames: int, width: int, height: int, fmt: str = FORMATS[0]):
        self.root, self.seed, self.width, self.height, self.format = root, seed, width, height, fmt
        f = FOCAL_640 * width / 640
        self.intr = Intrinsics(f, f, width / 2, height / 2, width, height)
        self.K = self.intr.matrix()
        self.world = IndoorWorld(np.random.default_rng([seed, 11]))
        self.seqs = [Recording(spec, i, self.world, seed) for i, spec in enumerate(sequence_specs(frames))]

    def render_rgb(self, seq: int, frame: int):
        """RGB uint8 (H, W, 3), z-depth (H, W), owner (H, W), light, daylight, glare (strength, xy)."""
        rec = self.seqs[seq]
        t = float(rec.times[frame])
        cam = rec.poses(np.array([t]))[0]
        light, day = rec.light(t)
        rad, depth, owner = self.world.render(self.K, self.width, self.height, cam, light, day, rec.people_at(frame))
        to_win = WINDOW_CENTRE - cam[:3, 3]
        visible = self.world.window_visible(cam[:3, 3], WINDOW_CENTRE)
        g, xy = glare_strength(self.K, cam, to_win / np.linalg.norm(to_win), self.width, self.height,
                               light.glare_gain, visible)
        add_flare(rad, xy, g)
        rgb = sensor(rad, light.exposure, np.random.default_rng([self.seed, 212, seq, frame]))
        return rgb, depth, owner, light, day, (g, xy)

    def folder(self, seq: int) -> Path:
        """The sequence's folder: 7-Scenes' ``seq-NN``, Cambridge's ``seqN``."""
        name = writers.cambridge_folder(seq) if self.format == "cambridge" else self.seqs[seq].spec.name
        return self.root / name

    def render_frame(self, seq: int, frame: int) -> dict:
        rgb, depth, owner, light, day, (g, xy) = self.render_rgb(seq, frame)
        if self.format == "cambridge":
            writers.write_color_png(self.folder(seq) / writers.cambridge_image(frame), rgb)
        else:
            stem = self.folder(seq) / f"frame-{frame:06d}"
            writers.write_color_png(stem.with_name(stem.name + ".color.png"), rgb)
            writers.write_depth_png(stem.with_name(stem.name + ".depth.png"), depth)
        return frame_record(owner, light, g, xy, daylight=day)


def _write_sequence(job: IndoorJob, rec: Recording, results: list[dict]) -> list[str]:
    """The poses and annotations of one sequence; returns its Cambridge pose file lines (none for 7-Scenes)."""
    seq_dir = job.folder(rec.index)
    poses = rec.poses(rec.times)
    cambridge = job.format == "cambridge"
    if not cambridge:
        for i, T in enumerate(poses):
            (seq_dir / f"frame-{i:06d}.pose.txt").write_text(writers.format_pose_txt(T))
    ids = np.arange(len(poses), dtype=np.int64) + (1 if cambridge else 0)  # Cambridge's frame00001.png is 1
    save_annotations(
        seq_dir, np.stack([r["mask"] for r in results]),
        frame_ids=ids, poses=poses, cam_to_world=poses, K=job.K,
        **stack_records(results), markers=job.world.markers, marker_corners=job.world.marker_corners,
    )
    return ([writers.cambridge_pose_line(f"{seq_dir.name}/{writers.cambridge_image(i)}", T)
             for i, T in enumerate(poses)] if cambridge else [])


def main(out: Path, seed: int = 0, frames: int = DEFAULT_FRAMES, width: int = DEFAULT_WIDTH,
         height: int = DEFAULT_HEIGHT, scene: str = "indoor", overwrite: bool = False,
         workers: int | None = None, format: str = FORMATS[0]) -> Path:
    """Generate the room under ``<out>/<scene>`` in the 7-Scenes format (``format``: or ``cambridge``); returns
    that folder."""
    writers.check_size(width, height, frames)
    if format not in FORMATS:
        raise AtLocError(f"--format {format}: the room is written as {' or '.join(FORMATS)}")
    out = Path(out)
    with writers.staging(out, scene, overwrite) as tmp:
        job = IndoorJob(tmp, seed, frames, width, height, format)
        for rec in job.seqs:
            job.folder(rec.index).mkdir()
        specs = [rec.spec for rec in job.seqs]
        results = writers.render_sequences(job, [s.frames for s in specs], workers, desc=f"indoor {scene}")
        lines = [_write_sequence(job, rec, res) for rec, res in zip(job.seqs, results)]
        generator = writers.generator_record("indoor", out, scene, seed, frames, width, height,
                                             format if format != FORMATS[0] else None, fps=FPS)
        if format == "cambridge":
            aliases = writers.write_cambridge_scene(tmp, job.intr, specs, lines, generator,
                                                    [job.folder(rec.index).name for rec in job.seqs])
        else:
            aliases = writers.write_scene_files(
                tmp, "7scenes", job.intr, specs,
                {"TrainSplit.txt": [f"sequence{s.number}" for s in specs if s.role == "train"],
                 "TestSplit.txt": [f"sequence{s.number}" for s in specs if s.role == "test"]}, generator)
    target = out / scene
    log.info("wrote %s: %d sequences, %d frames (%dx%d), %s format; aliases %s", target, len(specs),
             sum(s.frames for s in specs), width, height, "Cambridge Landmarks" if format == "cambridge" else
             "7-Scenes", aliases)
    return target
