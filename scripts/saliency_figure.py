"""The README's saliency figure: frames in rows; the crop, then each run's map drawn by ``explain.render``.

    python scripts/saliency_figure.py --run runs/demo/atloc --run runs/demo/atloc-basic \
        --frame LOOP1:40 --frame LOOP1:glare --frame PROBE_STATIC:0 --frame PROBE_STATIC:30 \
        --out docs/img/saliency_demo.png

A frame is ``SEQ:INDEX`` or ``SEQ:glare`` (the frame of the sequence whose annotations give the strongest
glare in the crop). Maps are read through the explain cache (computed when missing).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def pick_frame(ref, which: str) -> int:
    """``which``: a frame index, or ``glare`` (the strongest glare in the crop the run sees)."""
    if which != "glare":
        return int(which)
    from explain.annotations import sequence_annotations

    notes = sequence_annotations(ref)
    data = ref.run.config.data
    glare = None if notes is None else notes.crop_glare(data.resize, data.crop_size, data.preprocess)
    if glare is None:
        raise SystemExit(f"{ref.name}: no glare annotations to pick a frame by")
    return int(np.argmax(glare))


def main(runs: list[Path], frames: list[str], out: Path, method: str = "gradxinput", target: str | None = None,
         size: int = 192, blur: float = 0.0) -> Path:
    import cv2

    from atloc.fileio import atomic_path
    from atloc.runs import open_run
    from explain.cache import open_sequence
    from explain.render import Display, colorbar_image, render_saliency, upsampled_images
    from explain.saliency import sequence_images, sequence_saliency

    display = Display(size=size, blur_sigma=blur)
    opened = [open_run(r, "last") for r in runs]
    rows = []
    for spec in frames:
        seq, _, which = spec.partition(":")
        refs = [open_sequence(r, seq) for r in opened]
        i = pick_frame(refs[0], which or "0")
        image = sequence_images(refs[0], np.array([i]))
        cells = [upsampled_images(image, display)[0]]
        for ref in refs:
            maps = sequence_saliency(ref, method, target, frames=[i])
            cells.append(render_saliency(sequence_images(ref, np.array([i])), maps, display)[0])
        gap = np.full((cells[0].shape[0], 4, 3), 255, np.uint8)
        rows.append(np.concatenate(sum(([c, gap] for c in cells), [])[:-1], axis=1))
        print(f"{seq} frame {i}")
    width = rows[0].shape[1]
    bar = colorbar_image(display, size)
    bar_row = np.full((bar.shape[0], width, 3), 255, np.uint8)
    bar_row[:, width - size:] = bar
    spacer = np.full((4, width, 3), 255, np.uint8)
    grid = np.concatenate(sum(([r, spacer] for r in rows), []) + [bar_row], axis=0)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        cv2.imwrite(str(tmp), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))  # the temporary keeps the .png suffix
    print(f"wrote {out} ({grid.shape[1]}x{grid.shape[0]})")
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", dest="runs", type=Path, action="append", required=True)
    parser.add_argument("--frame", dest="frames", action="append", required=True, metavar="SEQ:INDEX|SEQ:glare")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--method", default="gradxinput")
    parser.add_argument("--target", default=None)
    parser.add_argument("--size", type=int, default=192, help="display size of each panel, pixels")
    parser.add_argument("--blur", type=float, default=0.0, help="Gaussian blur of the drawn map, crop pixels")
    return parser


if __name__ == "__main__":
    a = build_parser().parse_args()
    main(a.runs, a.frames, a.out, a.method, a.target, a.size, a.blur)
