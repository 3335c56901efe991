"""The embedded default scenes (``atloc synth street|indoor``): geometry, formats, distractors, determinism.

The checks read the written files with their own small parsers and apply the
conventions of docs/design.md §4 independently of the generator, so a convention
slip on either side shows.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial.transform import Rotation, Slerp

from atloc.data.bayer import demosaic_gbrg, mosaic_gbrg
from atloc.data.index import ANNOTATIONS_FILE, METADATA_FILE, Intrinsics
from atloc.data.synth import indoor, load_annotations, street, street_traversal
from atloc.data.synth.annotations import save_annotations
from atloc.data.synth.distractors import point_box_distance
from atloc.errors import AtLocError, DatasetError

INS_HEADER = ("timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
              "velocity_north,velocity_east,velocity_down,roll,pitch,yaw")
W, H, FRAMES, SEED = 128, 96, 20, 3


@pytest.fixture(scope="module")
def street_scene(tmp_path_factory) -> Path:
    return street.main(tmp_path_factory.mktemp("street"), seed=SEED, frames=FRAMES, width=W, height=H, workers=1)


@pytest.fixture(scope="module")
def indoor_scene(tmp_path_factory) -> Path:
    return indoor.main(tmp_path_factory.mktemp("indoor"), seed=SEED, frames=FRAMES, width=W, height=H, workers=1)


def metadata(scene: Path) -> dict:
    return json.loads((scene / METADATA_FILE).read_text())


def read_ins(seq: Path) -> dict[str, np.ndarray]:
    lines = (seq / "gps" / "ins.csv").read_text().splitlines()
    cols = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    out = {c: np.array([r[i] for r in rows]) for i, c in enumerate(cols)}
    for c in cols:
        if c not in ("ins_status", "utm_zone"):
            out[c] = out[c].astype(np.int64 if c == "timestamp" else np.float64)
    return out


def image_timestamps(seq: Path) -> np.ndarray:
    return np.array([int(line.split()[0]) for line in (seq / "stereo.timestamps").read_text().splitlines()])


def rz_ry_rx(roll, pitch, yaw) -> np.ndarray:
    return Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], -1)).as_matrix()


def street_sequences(scene: Path) -> list[Path]:
    return sorted(p for p in scene.iterdir() if p.is_dir())


def body_poses_at_images(seq: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image timestamps, R body->NED (N, 3, 3), (northing, easting, altitude) (N, 3) from the rows at those times."""
    ins, ts = read_ins(seq), image_timestamps(seq)
    row = np.searchsorted(ins["timestamp"], ts)
    assert np.array_equal(ins["timestamp"][row], ts), "every image timestamp has its own INS row"
    R = rz_ry_rx(ins["roll"][row], ins["pitch"][row], ins["yaw"][row])
    nea = np.stack([ins["northing"][row], ins["easting"][row], ins["altitude"][row]], 1)
    return ts, R, nea


def magenta_blob(rgb: np.ndarray, near: np.ndarray, reach: float) -> tuple[np.ndarray, int] | None:
    """Centroid (2,) and pixel count of the magenta blob whose centroid is nearest ``near``, within ``reach``."""
    img = rgb.astype(np.int32)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    lab, n = ndimage.label((r - g > 60) & (b - g > 60) & (np.abs(r - b) < 70))
    best = None
    for k in range(1, n + 1):
        ys, xs = np.nonzero(lab == k)
        c = np.array([xs.mean(), ys.mean()])
        dist = np.linalg.norm(c - near)
        if dist < reach and (best is None or dist < np.linalg.norm(best[0] - near)):
            best = (c, len(xs))
    return best


def polygon_centroid_area(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid and area of a simple polygon (V, 2) (shoelace)."""
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    c = np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * area)
    return c, abs(area)


def check_markers(rgb: np.ndarray, corners_cam: np.ndarray, K: np.ndarray, hidden: np.ndarray | None = None,
                  size: tuple[int, int] = (W, H)) -> list[int]:
    """For every marker (M, 4, 3) in the optical frame that is fully and clearly in view, the drawn magenta
    square's centroid is within a pixel of its projection. Returns the indices of the markers checked."""
    checked = []
    for k, quad in enumerate(corners_cam):
        if (quad[:, 2] < 0.3).any():
            continue
        uv = quad[:, :2] / quad[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        if not ((uv > 1).all() and (uv[:, 0] < size[0] - 2).all() and (uv[:, 1] < size[1] - 2).all()):
            continue
        centre, area = polygon_centroid_area(uv)
        if area < 12:
            continue
        lo, hi = np.floor(uv.min(0)).astype(int) - 2, np.ceil(uv.max(0)).astype(int) + 3
        if hidden is not None and hidden[lo[1]:hi[1], lo[0]:hi[0]].any():
            continue  # a distractor is in front of or next to it
        found = magenta_blob(rgb, centre, np.ptp(uv, axis=0).max())
        if found is None or not 0.7 * area <= found[1] <= 1.5 * area + 4:
            continue  # partly hidden by a building
        assert np.linalg.norm(found[0] - centre) < 1.0, (found, centre, area)
        checked.append(k)
    return checked


# ---------------------------------------------------------------- street: geometry


def optical_from_ins(R: np.ndarray, nea: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """docs/design.md §4 by hand: INS row (R body->NED, (northing, easting, altitude)) -> optical camera-to-NED (4, 4)."""
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = R[:, 1], R[:, 2], R[:, 0]  # optical x = body y, y = body z, z = body x
    T[:3, 3] = [nea[0] - origin[0], nea[1] - origin[1], origin[2] - nea[2]]  # altitude up -> down
    return T


def test_street_markers_project_where_drawn(street_scene):
    """Markers' known 3D corners, projected with K and the INS pose, land on the drawn markers (< 1 px).

    Rendered at 320x240 from the poses in ins.csv (the 128x96 Bayer frames
    make markers too small to measure); ``test_street_frames_are_renders``
    ties the written frames to the same renderer and poses.
    """
    meta = metadata(street_scene)
    origin = np.array(meta["generator"]["utm_origin"])
    job = street.StreetJob(street_scene, SEED, FRAMES, 320, 240)
    K = job.K
    checked, rendered = 0, 0
    for s, seq in enumerate(job.seqs):
        ts, R, nea = body_poses_at_images(street_scene / seq.spec.name)
        for i in range(len(ts)):
            cam = optical_from_ins(R[i], nea[i], origin)
            quads = (job.world.marker_corners - cam[:3, 3]) @ cam[:3, :3]
            z = quads[..., 2].min(1)
            if not (z > 1).any() or rendered >= 12:
                continue
            t = seq.seconds(ts[i:i + 1])[0]
            rad, _, owner = job.world.render(K, 320, 240, cam, seq.to_sun, seq.light(t), seq.spec.sky,
                                             seq.distractors(t))
            rendered += 1
            rgb = (np.clip(rad, 0, 1) * 255).astype(np.uint8)
            checked += len(check_markers(rgb, quads, K, owner >= 0, size=(320, 240)))
    assert checked >= 5, (checked, rendered)


def test_street_frames_are_renders(street_scene):
    """The written Bayer frames are the renders at the camera the INS row gives (docs/design.md §4 conventions)."""
    origin = np.array(metadata(street_scene)["generator"]["utm_origin"])
    job = street.StreetJob(street_scene, SEED, FRAMES, W, H)
    for s in (0, 2, 4, 5):
        tr = job.seqs[s]
        ts, R, nea = body_poses_at_images(street_scene / tr.spec.name)
        for i in (0, len(ts) // 2):
            ours = optical_from_ins(R[i], nea[i], origin)
            theirs = street.body_to_camera(tr.body_poses(tr.seconds(ts[i:i + 1])))[0]
            assert np.abs(ours - theirs).max() < 1e-5
            png = street_scene / tr.spec.name / "stereo" / "centre" / f"{ts[i]}.png"
            raw = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
            np.testing.assert_array_equal(raw, mosaic_gbrg(job.render_rgb(s, i)[0]))


def test_street_camera_looks_along_travel(street_scene):
    """Body x (= optical z) points along the motion between neighbouring frames."""
    for seq in street_sequences(street_scene):
        ts, R, nea = body_poses_at_images(seq)
        if np.ptp(nea[:, 0]) + np.ptp(nea[:, 1]) < 1e-3:
            continue  # the parked probe
        ne = nea[:, :2]
        chord = ne[2:] - ne[:-2]
        chord /= np.linalg.norm(chord, axis=1, keepdims=True)
        forward = R[1:-1, :2, 0]  # body x in (north, east)
        assert (np.sum(chord * forward, 1) > 0.9).all(), seq.name
        cam = street.body_to_camera(_pose(R, nea))
        assert np.allclose(cam[:, :3, 2], R[:, :, 0])  # optical z = body x


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, t
    return T


def test_street_interpolated_poses_match_ground_truth(street_scene):
    """Interpolating GOOD rows (linear position, slerp rotation) at image times gives the render poses."""
    for seq in street_sequences(street_scene):
        ins, ts = read_ins(seq), image_timestamps(seq)
        good = ins["ins_status"] == "INS_SOLUTION_GOOD"
        t = ins["timestamp"][good].astype(np.float64)
        rot = Rotation.from_matrix(rz_ry_rx(ins["roll"][good], ins["pitch"][good], ins["yaw"][good]))
        pos = np.stack([np.interp(ts, t, ins[c][good]) for c in ("northing", "easting", "altitude")], 1)
        R = Slerp(t, rot)(ts.astype(np.float64)).as_matrix()
        gt = load_annotations(seq)["poses"]
        assert np.abs(pos - gt[:, :3, 3]).max() < 1e-3
        ang = Rotation.from_matrix(np.swapaxes(R, 1, 2) @ gt[:, :3, :3]).magnitude()
        assert np.degrees(ang).max() < 0.01


# ---------------------------------------------------------------- street: formats


def test_street_layout_splits_and_metadata(street_scene):
    meta = metadata(street_scene)
    assert meta["format"] == "robotcar"
    assert set(meta["aliases"]) == {"LOOP1", "LOOP2", "PROBE_STATIC", "PROBE_LIGHT"}
    assert meta["intrinsics"]["width"] == W and meta["intrinsics"]["height"] == H
    assert meta["generator"]["seed"] == SEED and meta["generator"]["frames"] == FRAMES
    train = (street_scene / "train_split.txt").read_text().split()
    test = (street_scene / "test_split.txt").read_text().split()
    assert len(train) == 4 and sorted(test) == sorted([meta["aliases"]["LOOP1"], meta["aliases"]["LOOP2"]])
    probes = {meta["aliases"]["PROBE_STATIC"], meta["aliases"]["PROBE_LIGHT"]}
    assert not probes & set(train + test)
    names = [p.name for p in street_sequences(street_scene)]
    assert sorted(names) == sorted(train + test + list(probes))
    for name in names:  # RobotCar-style folder names
        assert len(name) == 19 and name[4] == name[7] == name[10] == name[13] == name[16] == "-"


def test_street_ins_csv_format(street_scene):
    for seq in street_sequences(street_scene):
        assert (seq / "gps" / "ins.csv").read_text().splitlines()[0] == INS_HEADER
        ins, ts = read_ins(seq), image_timestamps(seq)
        assert (np.diff(ins["timestamp"]) > 0).all() and (np.diff(ts) > 0).all()
        ins_rate = (len(ins["timestamp"]) - 1) / (np.ptp(ins["timestamp"]) / 1e6)
        img_rate = (len(ts) - 1) / (np.ptp(ts) / 1e6)
        assert ins_rate > 2 * img_rate and 15 < img_rate < 17
        status = ins["ins_status"]
        assert set(status) == {"INS_SOLUTION_GOOD", "INS_BAD_GPS_AGREEMENT"}
        good = status == "INS_SOLUTION_GOOD"
        assert status[0] == status[-1] == "INS_SOLUTION_GOOD"
        assert ins["timestamp"][good][0] < ts[0] and ins["timestamp"][good][-1] > ts[-1]
        assert np.allclose(ins["down"], -ins["altitude"])
        assert set(ins["utm_zone"]) == {"30U"}
        assert np.all(np.abs(ins["northing"] - 5_736_000) < 1000) and np.all(np.abs(ins["easting"] - 620_000) < 1000)
        assert np.all(np.abs(ins["latitude"] - 51.76) < 0.05) and np.all(np.abs(ins["longitude"] + 1.26) < 0.05)
        # velocities agree with the motion between GOOD rows
        t = ins["timestamp"][good] / 1e6
        vel = np.stack([ins["velocity_north"], ins["velocity_east"], ins["velocity_down"]], 1)[good]
        pos = np.stack([ins["northing"], ins["easting"], -ins["altitude"]], 1)[good]
        fd = np.diff(pos, axis=0) / np.diff(t)[:, None]
        mid = (vel[1:] + vel[:-1]) / 2
        assert np.median(np.linalg.norm(fd - mid, axis=1)) < 0.02 * max(1.0, np.median(np.linalg.norm(mid, axis=1)))


def test_street_images_are_bayer(street_scene):
    for seq in street_sequences(street_scene):
        ts = image_timestamps(seq)
        lines = (seq / "stereo.timestamps").read_text().splitlines()
        assert all(len(line.split()) == 2 for line in lines)
        files = sorted((seq / "stereo" / "centre").glob("*.png"))
        assert sorted(int(f.stem) for f in files) == list(ts)
        raws = [cv2.imread(str(f), cv2.IMREAD_UNCHANGED) for f in files[:: max(1, len(files) // 4)]]
        assert all(r.ndim == 2 and r.dtype == np.uint8 and r.shape == (H, W) for r in raws)
        # a GBRG mosaic of a colourful scene: the red and blue sites differ from the green ones
        # (over a few frames: one frame under a grey sky can be nearly neutral on average)
        rgb = np.stack([demosaic_gbrg(r) for r in raws]).astype(float)
        assert (rgb.max(-1) - rgb.min(-1)).mean() > 5  # colour comes back out of the mosaic


# ---------------------------------------------------------------- indoor


def test_indoor_markers_and_depth(indoor_scene):
    """Wall markers project where drawn with K and pose.txt; the depth map holds their z-depth."""
    meta = metadata(indoor_scene)
    K = Intrinsics(**meta["intrinsics"]).matrix()
    checked = 0
    for seq in sorted(indoor_scene.glob("seq-*")):
        ann = load_annotations(seq)
        for i in range(len(ann["frame_ids"])):
            T = np.loadtxt(seq / f"frame-{i:06d}.pose.txt")
            rgb = cv2.cvtColor(cv2.imread(str(seq / f"frame-{i:06d}.color.png")), cv2.COLOR_BGR2RGB)
            optical = (ann["marker_corners"] - T[:3, 3]) @ T[:3, :3]  # camera frame: x right, y down, z forward
            seen = check_markers(rgb, optical, K, ann["distractor_mask"][i])
            checked += len(seen)
            if seen:
                depth = cv2.imread(str(seq / f"frame-{i:06d}.depth.png"), cv2.IMREAD_UNCHANGED) / 1000.0
                for c in (ann["markers"][seen] - T[:3, 3]) @ T[:3, :3]:
                    u, v = K[0, 0] * c[0] / c[2] + K[0, 2], K[1, 1] * c[1] / c[2] + K[1, 2]
                    # the pixel nearest the centre sees the wall within half a pixel of it
                    assert abs(depth[int(round(v)), int(round(u))] - c[2]) < 0.03 * c[2] + 0.002
    assert checked >= 5


def test_indoor_layout_and_files(indoor_scene):
    meta = metadata(indoor_scene)
    assert meta["format"] == "7scenes"
    assert meta["aliases"] == {"TEST1": "seq-03", "TEST2": "seq-04", "PROBE_STATIC": "seq-05", "PROBE_LIGHT": "seq-06"}
    assert (indoor_scene / "TrainSplit.txt").read_text().split() == ["sequence1", "sequence2"]
    assert (indoor_scene / "TestSplit.txt").read_text().split() == ["sequence3", "sequence4"]
    for seq in sorted(indoor_scene.glob("seq-*")):
        n = len(list(seq.glob("*.pose.txt")))
        assert n == len(list(seq.glob("*.color.png"))) == len(list(seq.glob("*.depth.png"))) > 0
        rgb = cv2.imread(str(seq / "frame-000000.color.png"), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
        assert np.abs(rgb[..., 0].astype(int) - rgb[..., 2]).mean() > 2  # colour, not grey
        depth = cv2.imread(str(seq / "frame-000000.depth.png"), cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.uint16 and depth.shape == (H, W) and 200 < np.median(depth) < 8000
        text = (seq / "frame-000000.pose.txt").read_text()
        assert len(text.splitlines()) == 4 and all(len(line.split()) == 4 for line in text.splitlines())
        for i in range(n):
            T = np.loadtxt(seq / f"frame-{i:06d}.pose.txt")
            assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
            assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6)
            assert abs(np.linalg.det(T[:3, :3]) - 1) < 1e-6
            assert np.all((T[:3, 3] > 0) & (T[:3, 3] < [6, 5, 2.7]))  # inside the room


# ---------------------------------------------------------------- distractors


def test_street_distractors_keep_out_of_the_camera(street_scene):
    job = street.StreetJob(street_scene, SEED, FRAMES, W, H)
    for tr in job.seqs:
        t = tr.seconds(tr.image_ts)
        cams = tr.position(t)
        s_c, off_c = tr.lane(t)
        for i, ti in enumerate(t):
            dyn = tr.distractors(ti)
            if len(dyn.centre):
                assert point_box_distance(cams[i:i + 1], dyn.centre, dyn.rot, dyn.half).min() > 1.5
            if len(dyn.foot):
                assert np.linalg.norm(dyn.foot[:, :2] - cams[i, :2], axis=1).min() > 1.5
        cs, coff = tr._car_lane(t)
        ds = np.abs(tr.loop.wrap(cs - s_c[:, None]))
        inside = (ds < street_traversal.KEEPOUT_S + tr.car_p[:, 6]) & \
            (np.abs(coff - off_c[:, None]) < street_traversal.KEEPOUT_OFF + tr.car_p[:, 7])
        assert not inside.any()


def test_indoor_people_keep_out_of_the_camera(indoor_scene):
    job = indoor.IndoorJob(indoor_scene, SEED, FRAMES, W, H)
    assert sum(r.people_xy.shape[1] for r in job.seqs) > 0
    for rec in job.seqs:
        cams = rec.poses(rec.times)[:, :2, 3]
        if rec.people_xy.shape[1]:
            assert np.linalg.norm(rec.people_xy - cams[:, None], axis=2).min() > indoor.KEEPOUT


@pytest.mark.parametrize("which", ["street", "indoor"])
def test_test_sequences_have_more_distractors(which, street_scene, indoor_scene):
    scene = street_scene if which == "street" else indoor_scene
    meta = metadata(scene)
    split = ("train_split.txt", "test_split.txt") if which == "street" else ("TrainSplit.txt", "TestSplit.txt")
    frac = {}
    for role, fname in zip(("train", "test"), split):
        names = (scene / fname).read_text().split()
        if which == "indoor":
            names = [f"seq-{int(n.removeprefix('sequence')):02d}" for n in names]
        frac[role] = np.concatenate([load_annotations(scene / n)["distractor_fraction"] for n in names]).mean()
    assert frac["test"] > frac["train"], frac
    static = load_annotations(scene / meta["aliases"]["PROBE_STATIC"])
    assert static["distractor_count"].max() > 0


def test_light_and_glare_vary(street_scene):
    meta = metadata(street_scene)
    light = load_annotations(street_scene / meta["aliases"]["PROBE_LIGHT"])
    assert np.ptp(light["exposure"]) > 0.2 and np.ptp(light["light_level"]) > 0.2
    test = np.concatenate([load_annotations(street_scene / meta["aliases"][a])["glare_strength"]
                           for a in ("LOOP1", "LOOP2")])
    assert test.max() > 0.1


# ---------------------------------------------------------------- annotations


def test_annotations_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    masks = rng.random((5, 7, 9)) < 0.3
    eye = np.tile(np.eye(4), (5, 1, 1))
    arrays = dict(frame_ids=np.arange(5), poses=eye, cam_to_world=eye,
                  K=np.eye(3), distractor_fraction=masks.mean((1, 2)).astype(np.float32),
                  distractor_count=np.ones(5, np.int64), light_level=np.ones(5), ambient=np.ones(5),
                  exposure=np.ones(5), glare_strength=np.zeros(5), glare_xy=np.full((5, 2), np.nan))
    save_annotations(tmp_path, masks, **arrays)
    back = load_annotations(tmp_path)
    assert np.array_equal(back["distractor_mask"], masks)
    for k, v in arrays.items():
        np.testing.assert_array_equal(back[k], v)
    (tmp_path / ANNOTATIONS_FILE).unlink()
    with pytest.raises(DatasetError):
        load_annotations(tmp_path)


def test_generated_annotations_are_consistent(street_scene, indoor_scene):
    for seq in street_sequences(street_scene) + sorted(indoor_scene.glob("seq-*")):
        a = load_annotations(seq)
        n = len(a["frame_ids"])
        assert a["distractor_mask"].shape == (n, H, W) and a["poses"].shape == (n, 4, 4)
        np.testing.assert_allclose(a["distractor_mask"].mean((1, 2)), a["distractor_fraction"], atol=1e-6)
        assert a["glare_xy"].shape == (n, 2) and (a["glare_strength"] >= 0).all()


# ---------------------------------------------------------------- determinism, output safety, CLI


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.suffix in (".png", ".txt", ".csv", ".timestamps")}


@pytest.mark.parametrize("module", [street, indoor])
def test_same_seed_same_bytes(module, tmp_path):
    a = module.main(tmp_path / "a", seed=5, frames=5, width=32, height=24, workers=1)
    b = module.main(tmp_path / "b", seed=5, frames=5, width=32, height=24, workers=2)  # workers do not matter
    c = module.main(tmp_path / "c", seed=6, frames=5, width=32, height=24, workers=1)
    ta, tb, tc = _tree_bytes(a), _tree_bytes(b), _tree_bytes(c)
    assert ta == tb
    # paths sort by sequence and then frame order (street timestamps jitter with the seed)
    img_a = [v for k, v in ta.items() if k.endswith(".png")]
    img_c = [v for k, v in tc.items() if k.endswith(".png")]
    assert len(img_a) == len(img_c) and sum(x != y for x, y in zip(img_a, img_c)) > len(img_a) // 2


def test_output_safety_and_cli(tmp_path, monkeypatch):
    from atloc.cli import main as cli

    argv = ["synth", "street", "--out", str(tmp_path), "--frames", "5", "--width", "32", "--height", "24",
            "--workers", "1"]
    assert cli(argv) == 0
    scene = tmp_path / "street"
    assert (scene / METADATA_FILE).is_file()
    assert cli(argv) == 2  # exists: refuse without --overwrite
    assert cli(argv + ["--overwrite", "--seed", "1"]) == 0
    assert metadata(scene)["generator"]["seed"] == 1
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("not a generated dataset")
    with pytest.raises(AtLocError, match="not a generated dataset"):
        indoor.main(tmp_path, frames=5, width=32, height=24, scene="mine", overwrite=True)
    assert (tmp_path / "mine" / "notes.txt").is_file()
    with pytest.raises(AtLocError, match="even"):
        street.main(tmp_path, frames=5, width=33, height=24)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("atloc.data.synth.writers.run_frames", interrupted)
    with pytest.raises(KeyboardInterrupt):
        indoor.main(tmp_path, frames=5, width=32, height=24, workers=1)
    assert not (tmp_path / "indoor").exists() and not (tmp_path / ".indoor.partial").exists()


@pytest.mark.parametrize("module", [street, indoor], ids=["street", "indoor"])
@pytest.mark.parametrize("size, named", [((33, 24, 5), "33x24"), ((32, 14, 5), "32x14"), ((32, 24, 4), "--frames 4")])
def test_both_generators_refuse_a_size_the_mosaic_or_the_splits_cannot_take_before_writing(module, size, named,
                                                                                           tmp_path):
    width, height, frames = size
    with pytest.raises(AtLocError, match=named):
        module.main(tmp_path, frames=frames, width=width, height=height)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- the real readers


def test_readers_load_generated_scenes(street_scene, indoor_scene):
    from atloc.data import readers
    from atloc.geometry import pose_errors

    n_sequences = {("robotcar", "train"): 4, ("robotcar", "test"): 2, ("7scenes", "train"): 2, ("7scenes", "test"): 2}
    for kind, scene in (("robotcar", street_scene), ("7scenes", indoor_scene)):
        meta = metadata(scene)
        for split in ("train", "test"):
            idx = readers.open_index(kind, scene.parent, scene.name, split, None, True)
            assert idx.intrinsics == Intrinsics(**meta["intrinsics"])
            assert len(idx.sequences) == n_sequences[kind, split] and idx.dropped == 0
            for s in idx.sequences:
                ann = load_annotations(scene / s.name)
                np.testing.assert_array_equal(s.frame_ids, ann["frame_ids"])
                assert all(Path(p).is_file() for p in s.image_paths)
                pos, rot = pose_errors(s.poses, ann["poses"])
                assert pos.max() < 1e-3 and rot.max() < 0.01
        for alias in ("PROBE_STATIC", "PROBE_LIGHT"):
            idx = readers.open_index(kind, scene.parent, scene.name, "test", [alias], True)
            assert [s.name for s in idx.sequences] == [meta["aliases"][alias]]
