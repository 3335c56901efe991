"""The RobotCar ground truths side by side on real sequences, and the shift of the release's image-pose pairing.

For each sequence: frames, and per frame the difference between each pair of
ground truths (sdk, sdk-good, release): position (m) and rotation (degrees),
median, mean, p99 and max. For the split: the translation mean and population
std under each ground truth, against the published ``pose_stats.txt`` files.
Then the release's pairing over the sequences in the order given (each one
frame more behind than the one before): the distance between the pose each
image is scored against and the image's own pose, under each ground truth.

    python benchmarks/ground_truth_policies.py [--root ../shared/data/robotcar] [--scene loop] [--split train]
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

from atloc.data.pairing import release_pairing
from atloc.data.robotcar import read_robotcar
from atloc.data.robotcar_poses import GROUND_TRUTHS
from atloc.geometry import matrix_to_quat, rotation_error_deg

#: ``data/RobotCar/loop/pose_stats.txt`` (mean, std): NVlabs/geomapnet e9a7a88, ronferens/hyperatloc d31eded.
PUBLISHED = {
    "MapNet": np.array([[5736292.7439845, 620252.9973381, 110.5609640], [110.9041306, 98.5296895, 1.3837798]]),
    "hyperatloc": np.array([[5736292.9798940, 620253.0268159, 110.5618121], [110.8581091, 98.5418615, 1.3818518]]),
}


def summary(values: np.ndarray) -> str:
    return (f"median {np.median(values):.4f}, mean {values.mean():.4f}, p99 {np.percentile(values, 99):.4f}, "
            f"max {values.max():.4f}")


def pose_differences(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: position distance (m) and rotation angle (degrees) between poses (N, 4, 4)."""
    return (np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1),
            rotation_error_deg(matrix_to_quat(a[:, :3, :3]), matrix_to_quat(b[:, :3, :3])))


def main(root: Path, scene: str, split: str) -> None:
    indexes = {gt: read_robotcar(root, scene, split, require_images=False, ground_truth=gt) for gt in GROUND_TRUTHS}
    names = [s.name for s in indexes["sdk"].sequences]
    for k, name in enumerate(names):
        seqs = {gt: index.sequences[k] for gt, index in indexes.items()}
        print(f"{name}: " + ", ".join(f"{gt} {len(s)} frames ({s.dropped} dropped)" for gt, s in seqs.items()))
        for a, b in itertools.combinations(GROUND_TRUTHS, 2):
            if not np.array_equal(seqs[a].frame_ids, seqs[b].frame_ids):
                print(f"  {a} vs {b}: not the same frames")
                continue
            t, r = pose_differences(seqs[a].poses, seqs[b].poses)
            print(f"  {a} vs {b}: position m {summary(t)}; rotation deg {summary(r)}")
    print(f"\n{scene} {split} split ({len(indexes['sdk'])} frames): translation mean and population std, m")
    for gt, index in indexes.items():
        stats = np.stack([index.positions.mean(axis=0), index.positions.std(axis=0)])
        off = "; ".join(f"{ref}: largest axis {np.abs(stats - v).max():.7f}, means "
                        f"{np.linalg.norm(stats[0] - v[0]):.7f} apart" for ref, v in PUBLISHED.items())
        mean, std = (" ".join(f"{x:.7f}" for x in row) for row in stats)
        print(f"  {gt:8s} mean {mean}, std {std}")
        print(f"           against {off}")
    print(f"\nrelease pairing over {', '.join(names)} (in this order): scored pose vs the paired image's own pose")
    for gt, index in indexes.items():
        poses = index.poses
        starts = np.concatenate([[0], np.cumsum([len(s) for s in index.sequences])[:-1]])
        pairs = release_pairing([len(s) for s in index.sequences])
        image_row = starts[pairs[:, 0]] + pairs[:, 1]
        t, r = pose_differences(poses, poses[image_row])
        for k, name in enumerate(names):
            own = index.sequence_index == k
            first = ", ".join(f"pose {j}: image {names[pairs[starts[k] + j, 0]]}[{pairs[starts[k] + j, 1]}] "
                              f"{t[starts[k] + j]:.3f} m" for j in range(k + 1))
            print(f"  {gt:8s} {name} ({k + 1} frame{'s' if k else ''} behind): position m {summary(t[own])}; "
                  f"rotation deg {summary(r[own])}; {first}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[2] / "shared/data/robotcar")
    parser.add_argument("--scene", default="loop")
    parser.add_argument("--split", default="train")
    args = parser.parse_args()
    main(args.root, args.scene, args.split)
