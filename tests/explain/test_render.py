"""explain.render: how maps are drawn (dimmed crop, perceptual colour map blended by value, smooth upsampling,
blur named in the caption, the colour bar, the video), against answers computed another way."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import explain.render as render
from atloc.errors import AtLocError


def _crops(n: int = 2, size: int = 16, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def _cubic(images: np.ndarray, size: int) -> np.ndarray:
    return np.stack([cv2.resize(i, (size, size), interpolation=cv2.INTER_CUBIC) for i in images]).astype(np.float64)


def test_render_of_zero_leaves_the_dimmed_crop_and_of_one_the_colour_maps_top_at_its_weight():
    from matplotlib import colormaps

    images = _crops()
    shown = render.Display(size=64, dim=0.5, alpha=0.7)
    zero = render.render_saliency(images, np.zeros((2, 16, 16), np.float32), shown)
    assert zero.shape == (2, 64, 64, 3) and zero.dtype == np.uint8
    grey = _cubic(images, 64) @ np.array([0.299, 0.587, 0.114])
    dimmed = np.repeat((0.5 * grey + 0.5 * 128)[..., None], 3, axis=-1)
    np.testing.assert_allclose(zero, dimmed, atol=0.51)  # no saliency: the crop in grey, half way to mid grey
    colour = render.Display(size=64, dim=0.5, greyscale=False)
    np.testing.assert_allclose(render.render_saliency(images, np.zeros((2, 16, 16)), colour),
                               0.5 * _cubic(images, 64) + 64, atol=0.51)
    one = render.render_saliency(images, np.ones((2, 16, 16), np.float32), shown)
    top = np.array(colormaps["inferno"](1.0)[:3]) * 255  # pale yellow, in RGB order
    np.testing.assert_allclose(one, 0.3 * dimmed + 0.7 * top, atol=1.0)
    full = render.render_saliency(images, np.ones((2, 16, 16)), render.Display(size=64, alpha=1.0))
    np.testing.assert_allclose(full, np.broadcast_to(top, full.shape), atol=0.51)
    with pytest.raises(ValueError, match="differ in size"):
        render.render_saliency(images, np.zeros((2, 8, 8)))


def test_render_follows_the_map_value_and_upsamples_smoothly():
    images = _crops(1, 32)
    maps = np.zeros((1, 32, 32), np.float32)
    maps[:, :, :12] = 1.0  # the left part salient
    shown = render.Display(size=128, percentile=100)
    out = render.render_saliency(images, maps, shown).astype(np.float64)
    base = render.render_saliency(images, np.zeros_like(maps), shown).astype(np.float64)
    assert np.abs(out[:, :, :40] - base[:, :, :40]).mean() > 40  # where the map is 1 the colour shows
    np.testing.assert_array_equal(out[:, :, 56:], base[:, :, 56:])  # where it is 0 the crop is as it was
    # smooth upsampling: the drawn value passes through the edge in steps (bicubic), not one jump (nearest)
    values = render.display_values(maps, shown)[0, 64]
    assert values.shape == (128,) and 2 <= np.sum((values > 0.02) & (values < 0.98)) <= 8
    raw = render.display_values(maps, render.Display(size=128, percentile=100, raw=True))[0, 64]
    assert set(np.unique(raw)) == {0.0, 1.0} and int(raw.sum()) == 48  # nearest: crop pixels as 4x4 blocks
    # raw: the colour map alone, whatever the crop
    np.testing.assert_array_equal(render.render_saliency(images, maps, render.Display(size=128, raw=True)),
                                  render.render_saliency(255 - images, maps, render.Display(size=128, raw=True)))


def test_blur_is_a_display_option_in_crop_pixels_named_in_the_caption():
    maps = np.zeros((1, 32, 32), np.float32)
    maps[0, 16, 16] = 1.0
    sharp = render.display_values(maps, render.Display(size=32, percentile=100))
    blurred = render.display_values(maps, render.Display(size=32, percentile=100, blur_sigma=2.0))
    assert sharp[0, 16, 19] < 1e-3 and blurred[0, 16, 19] > 0.2  # 3 px away: exp(-9/8) of the peak
    assert np.argmax(blurred[0]) == 16 * 32 + 16
    assert "blur sigma 2 crop px" in render.Display(blur_sigma=2.0).caption()
    assert "no blur" in render.Display().caption() and "no blur" in render.Display(blur_sigma=2.0, raw=True).caption()
    with pytest.raises(AtLocError, match="blur sigma -1"):
        render.Display(blur_sigma=-1)
    with pytest.raises(AtLocError, match="colour map 'nope'"):
        render.Display(colormap="nope")


def test_colour_bar_is_drawn_as_the_overlay_draws_and_lies_under_every_panel():
    from matplotlib import colormaps

    shown = render.Display(size=64, colormap="magma")
    fig = render.colorbar_figure(shown)
    assert "99th" in fig.axes[0].get_title() and "frame" in fig.axes[0].get_title()
    # the bar's colour at value v: mid grey (a mid-grey crop, dimmed) blended toward the colour map's v by 0.8 v,
    # worked out here from the colour map itself
    v = np.linspace(0, 1, 256)
    want = 128 * (1 - 0.8 * v[:, None]) + np.array(colormaps["magma"](v))[:, :3] * 255 * 0.8 * v[:, None]
    np.testing.assert_allclose(render.bar_colours(shown), want, atol=1.0)  # the colour map rounded to uint8 first
    raw = render.bar_colours(render.Display(colormap="magma", raw=True))
    np.testing.assert_allclose(raw, np.array(colormaps["magma"](v))[:, :3] * 255, atol=0.51)  # raw: the map alone
    images, maps = _crops(2, 16), np.random.default_rng(1).random((2, 16, 16)).astype(np.float32)
    bar = render.colorbar_image(shown, 64)
    panels = render.saliency_panels(images, maps, shown)
    assert panels.shape == (2, 64 + bar.shape[0], 64 + 4 + 64, 3) and panels.dtype == np.uint8
    np.testing.assert_array_equal(panels[:, :64, :64], render.upsampled_images(images, shown))  # the crop, cubic
    np.testing.assert_array_equal(panels[:, :64, 68:], render.render_saliency(images, maps, shown))
    np.testing.assert_array_equal(panels[0, 64:, 68:], bar)
    # the drawn bar holds the overlay's ends (grey at 0, at 1 the top colour at weight 0.8) and its faint low
    # values, not the colour map's black
    row = bar[round(bar.shape[0] * 0.48), 8:-8].astype(np.float64)  # inside the bar (axes 0.40-0.64 up, 5-95% across)
    x = (np.arange(8, 64 - 8) + 0.5) / 64
    at = np.interp((x - 0.05) / 0.9, v, np.arange(256)).round().astype(int)
    np.testing.assert_allclose(row, want[at], atol=25)  # each pixel the overlay's colour of its value
    assert np.abs(row - np.array(colormaps["magma"](0.0)[:3]) * 255).sum(axis=1).min() > 60  # never the map's black
    alone = render.saliency_panels(images, maps, shown, with_image=False, titles=[["a"], ["b", "c"]])
    assert alone.shape[2] == 64 and alone.shape[1] > 64 + bar.shape[0]


def test_one_scale_for_a_sequence_keeps_a_weak_frame_weak_and_says_so():
    raw = np.zeros((2, 8, 8), np.float32)
    raw[0, :4], raw[1, :4] = 2.0, 1.0  # the second frame's saliency half the first's, in the method's units
    on_one, top = render.sequence_scale(raw, percentile=100)
    assert top == 2.0
    np.testing.assert_allclose(on_one[:, 0, 0], [1.0, 0.5])
    sequence = render.Display(size=8, percentile=100, scale="sequence")
    np.testing.assert_allclose(render.display_values(on_one, sequence)[:, 0, 0], [1.0, 0.5], atol=1e-6)
    frame = render.Display(size=8, percentile=100)
    np.testing.assert_allclose(render.display_values(raw / 2, frame)[:, 0, 0], [1.0, 1.0])  # each its own 1
    assert "each frame its own scale" in frame.caption() and "one scale for every frame" in sequence.caption()
    assert "sequence's" in sequence.bar_label()
    with pytest.raises(AtLocError, match="display scale 'video'"):
        render.Display(scale="video")


def test_video_is_vp9_webm_in_rgb(tmp_path):
    frames = np.zeros((6, 32, 48, 3), np.uint8)
    frames[..., 0] = 220  # red
    path = render.write_video(tmp_path / "v.webm", frames)
    cap = cv2.VideoCapture(str(path))
    read = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        read.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    assert len(read) == 6 and read[0].shape == (32, 48, 3)
    assert read[2][..., 0].mean() > 180 and read[2][..., 2].mean() < 40
    assert path.read_bytes()[:4] == b"\x1a\x45\xdf\xa3"  # EBML: Matroska/WebM
    streamed = render.write_video(tmp_path / "g.webm", (f for f in frames))  # frames drawn as they are written
    cap = cv2.VideoCapture(str(streamed))
    assert sum(1 for _ in iter(lambda: cap.read()[0], False)) == 6
    assert streamed.read_bytes()[:4] == b"\x1a\x45\xdf\xa3"
    with pytest.raises(AtLocError, match="no frames"):
        render.write_video(tmp_path / "none.webm", iter([]))


def test_display_stretch_lifts_faint_maps_and_keeps_their_order():
    maps = np.linspace(0, 1, 200, dtype=np.float32).reshape(2, 10, 10) ** 4
    shown = render.stretch(maps, percentile=90)
    assert shown.max() == 1 and (shown >= maps).all()
    flat, orig = shown.reshape(2, -1), maps.reshape(2, -1)
    assert (np.diff(flat, axis=1) >= 0).all() and (np.diff(orig, axis=1) >= 0).all()  # order kept
    assert (flat[:, -10:] == 1).all() and (flat[:, :-10] < 1).all()  # the top 10% saturate, the rest do not
    assert (render.stretch(np.zeros((1, 3, 3))) == 0).all()
