"""The viser scene of a sequence and its controls: what ``views.viser_view`` serves (its docstring lists the nodes).

``ViserScene`` draws a ``Source``'s sequence (a run's prediction, or a dataset's
ground truth alone) into a running viser server: both paths coloured by error,
strided frustums with thumbnails, the highlighted cameras of the slider's frame,
a second run beside the first, and the GUI that switches them.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from atloc.data.readers import choose_scene
from atloc.errors import AtLocError
from views import frames as fr
from views.error_scale import ErrorScale
from views.trajectory import (
    SequenceView,
    dataset_labels,
    open_dataset_view,
    open_run_view,
    same_frames,
    sequence_labels,
    strided_rows,
)

log = logging.getLogger(__name__)

#: Ground-truth frustums along the path in the viser scene by default.
DEFAULT_CAMERAS = 100
TRUTH_COLOR = (40, 200, 80)
CAMERA_COLOR = (110, 110, 110)
PRED_COLOR = (255, 140, 0)
COMPARE_COLOR = (150, 60, 220)
ERROR_COLOR = (230, 40, 40)
THUMBNAIL_SIDE = 96


@dataclass
class Source:
    """Something the scene can show: a run (with predictions) or a dataset scene (ground truth alone)."""

    name: str
    run: object | None = None  # atloc.runs.Run, opened without its weights
    dataset: str | None = None
    root: Path | None = None
    scene: str | None = None

    def sequences(self) -> dict[str, str]:
        """``{label: folder}`` of what there is to show: sequences with predictions, or the scene's sequences."""
        if self.run is not None:
            return sequence_labels(self.run)

        base, scene = choose_scene(self.dataset, self.root, self.scene)
        return dataset_labels(self.dataset, base / scene)

    def view(self, seq: str) -> SequenceView:
        if self.run is not None:
            return open_run_view(self.run, seq)
        return open_dataset_view(self.dataset, self.root, seq, self.scene)


def _segments(points: np.ndarray) -> np.ndarray:
    """A polyline (N, 3) as segments (N-1, 2, 3) (one zero-length segment for N == 1)."""
    if len(points) < 2:
        return np.repeat(points[:1, None], 2, axis=1) if len(points) else np.zeros((0, 2, 3))
    return np.stack([points[:-1], points[1:]], axis=1)


def _segment_colors(scale: ErrorScale, errors: np.ndarray) -> np.ndarray:
    """Colours (N-1, 2, 3) uint8 of the segments of a path by the larger error of their two frames."""
    e = np.asarray(errors, np.float64)
    seg = np.maximum(e[:-1], e[1:]) if len(e) > 1 else e[:1]
    c = scale.colors(seg)
    return np.repeat(c[:, None], 2, axis=1)


def _thumbnail(image: np.ndarray, side: int = THUMBNAIL_SIDE) -> np.ndarray:
    h, w = image.shape[:2]
    s = side / max(h, w)
    if s >= 1:
        return image
    return cv2.resize(image, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA)


class ViserScene:
    """A running viser server with the scene and controls (module docstring); ``stop()`` ends it."""

    def __init__(self, server, sources: list[Source], cameras: int = DEFAULT_CAMERAS):
        self.server = server
        self.sources = {s.name: s for s in sources}
        self.cameras = cameras
        self.view: SequenceView | None = None
        self.compare: SequenceView | None = None
        self.frame = 0
        self._lock = threading.RLock()
        self._nodes: list = []
        self._compare_nodes: list = []
        self._current: dict = {}
        self._views: dict[tuple[str, str], SequenceView] = {}
        self._build_gui()

    # ---------------------------------------------------------------- access

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def node(self, name: str):
        """The scene node ``name`` (e.g. ``/current/truth``), or None."""
        return self.server.scene.get_handle_by_name(name)

    def load(self, source: str, seq: str) -> SequenceView:
        key = (source, seq)
        if key not in self._views:
            self._views[key] = self.sources[source].view(seq)
        return self._views[key]

    # ---------------------------------------------------------------- GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        names = list(self.sources)
        self._quiet = False  # set while the scene itself changes GUI values (their callbacks then do nothing)
        self._labels: dict[str, str] = {}  # sequence dropdown: label -> folder
        self.run_choice = gui.add_dropdown("run", names, initial_value=names[0])
        self.seq_choice = gui.add_dropdown("sequence", ["-"], initial_value="-")
        others = names[1:] or ["-"]
        self.compare_toggle = gui.add_checkbox("show second run", False, disabled=len(names) < 2,
                                               hint="draw another run's prediction beside the first")
        self.compare_choice = gui.add_dropdown("second run", others, initial_value=others[0], disabled=len(names) < 2)
        self.slider = gui.add_slider("frame", min=0, max=1, step=1, initial_value=0)
        self.info = gui.add_markdown("")
        self.image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="image")
        self.saliency_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="saliency", visible=False)
        self.legend = gui.add_markdown("")

        def user(fn):
            def callback(_event) -> None:
                if not self._quiet:
                    try:
                        fn()
                    except AtLocError as exc:
                        self.info.content = f"**error**: {exc}"
            return callback

        self.run_choice.on_update(user(lambda: self._switch_run(self.run_choice.value)))
        self.seq_choice.on_update(user(lambda: self.show(self.run_choice.value, self._labels[self.seq_choice.value])))
        self.compare_toggle.on_update(user(
            lambda: self.set_compare(self.compare_choice.value if self.compare_toggle.value else None)))
        self.compare_choice.on_update(user(
            lambda: self.set_compare(self.compare_choice.value) if self.compare_toggle.value else None))
        self.slider.on_update(user(lambda: self.set_frame(int(self.slider.value))))

    def _set_quietly(self, handle, **values) -> None:
        was, self._quiet = self._quiet, True
        try:
            for k, v in values.items():
                setattr(handle, k, v)
        finally:
            self._quiet = was

    def _switch_run(self, source: str) -> None:
        """The run (or dataset) dropdown changed: show its sequence of the same name, else its first."""
        seqs = self.sources[source].sequences()
        if not seqs:
            self.info.content = f"**{source}** has no predictions (run `atloc eval` on it)"
            return
        current = self.view.name if self.view is not None else None
        self.show(source, current if current in seqs.values() else next(iter(seqs.values())))

    # ---------------------------------------------------------------- scene

    def show(self, source: str, seq: str) -> SequenceView:
        """Show sequence ``seq`` of ``source`` (a run or dataset name of the GUI), frame 0."""
        with self._lock:
            view = self.load(source, seq)
            for h in self._nodes:
                h.remove()
            self._nodes = []
            self.view = view
            scene = self.server.scene
            scene.set_up_direction(fr.up_name(view.up))
            depth = view.frustum_depth()
            width = max(depth * 0.08, 1e-3)
            truth_t = view.truth[:, :3, 3]
            self._nodes.append(scene.add_line_segments("/truth/path", _segments(truth_t), TRUTH_COLOR,
                                                       thickness=2.0, thickness_units="screen"))
            scale = view.error_scale()
            if view.has_prediction:
                pred_t = view.prediction[:, :3, 3]
                self._nodes.append(scene.add_line_segments(
                    "/prediction/path", _segments(pred_t), _segment_colors(scale, view.t_error_m),
                    thickness=2.0, thickness_units="screen"))
            rows = strided_rows(len(view), self.cameras)
            thumbs = view.images(rows) if view.has_images else None
            fov, aspect = fr.vertical_fov(view.intrinsics), view.intrinsics.width / view.intrinsics.height
            q = fr.rotation_wxyz(view.truth[rows])
            for k, i in enumerate(rows):
                self._nodes.append(scene.add_camera_frustum(
                    f"/cameras/{int(i)}", fov=fov, aspect=aspect, scale=depth, thickness=1.0, thickness_units="screen",
                    color=CAMERA_COLOR, image=None if thumbs is None else _thumbnail(thumbs[k]), wxyz=q[k],
                    position=truth_t[i]))
            self._current = {
                "truth": scene.add_camera_frustum("/current/truth", fov=fov, aspect=aspect, scale=1.6 * depth,
                                                  thickness=3.0, thickness_units="screen", color=TRUTH_COLOR),
            }
            if view.has_prediction:
                self._current["prediction"] = scene.add_camera_frustum(
                    "/current/prediction", fov=fov, aspect=aspect, scale=1.6 * depth, thickness=3.0,
                    thickness_units="screen", color=PRED_COLOR)
                self._current["error"] = scene.add_line_segments(
                    "/current/error", np.zeros((1, 2, 3)), ERROR_COLOR, thickness=width)
            self._nodes += list(self._current.values())
            self._set_quietly(self.slider, value=0, max=max(len(view) - 1, 1), disabled=len(view) < 2)
            self.legend.content = (scale.legend_markdown("/prediction/path") if scale is not None
                                   else "Ground truth only (no run): the green path and its cameras.")
            self.saliency_image.visible = view.saliency_name is not None
            labels = self.sources[source].sequences()
            self._labels = labels if view.label in labels else {view.label: view.name, **labels}
            self._set_quietly(self.run_choice, value=source)
            self._set_quietly(self.seq_choice, options=list(self._labels), value=view.label)
            others = [n for n in self.sources if n != source] or ["-"]
            keep = self.compare_choice.value if self.compare_choice.value in others else others[0]
            self._set_quietly(self.compare_choice, options=others, value=keep)
            self.frame = 0
            self.set_compare(keep if self.compare_toggle.value else None)
            self.set_frame(0)
            return view

    def set_compare(self, source: str | None) -> SequenceView | None:
        """Draw ``source``'s prediction of the current sequence beside the first (None: remove it)."""
        with self._lock:
            for h in self._compare_nodes:
                h.remove()
            self._compare_nodes, self.compare = [], None
            self._current.pop("compare", None)
            view = self.view
            if source is None or view is None or source not in self.sources:
                self._update_info()
                return None
            try:
                other = self.load(source, view.name)
            except AtLocError as exc:
                self.info.content = f"**second run**: {exc}"
                return None
            if not other.has_prediction or not same_frames(view, other):
                self.info.content = f"**second run**: {source} has no prediction of the same frames of {view.label}"
                return None
            scale = view.error_scale() or other.error_scale()
            scene = self.server.scene
            self._compare_nodes.append(scene.add_line_segments(
                "/compare/path", _segments(other.prediction[:, :3, 3]), _segment_colors(scale, other.t_error_m),
                thickness=1.0, thickness_units="screen"))
            fov, aspect = fr.vertical_fov(view.intrinsics), view.intrinsics.width / view.intrinsics.height
            self._current["compare"] = scene.add_camera_frustum(
                "/current/compare", fov=fov, aspect=aspect, scale=1.6 * view.frustum_depth(), thickness=3.0,
                thickness_units="screen", color=COMPARE_COLOR)
            self._compare_nodes.append(self._current["compare"])
            self.compare = other
            self.set_frame(self.frame)
            return other

    def set_frame(self, i: int) -> None:
        """Move the highlighted cameras to frame row ``i`` and show its image and errors."""
        with self._lock:
            view = self.view
            if view is None:
                return
            i = int(np.clip(i, 0, len(view) - 1))
            self.frame = i
            self._set_quietly(self.slider, value=i)
            T = view.truth[i]
            cur = self._current
            cur["truth"].position, cur["truth"].wxyz = T[:3, 3], fr.rotation_wxyz(T)
            if view.has_images:
                img = view.images(np.array([i]))[0]
                cur["truth"].image = img
                self.image.image = img
                if view.saliency_name:
                    over, held = view.saliency(np.array([i]))
                    self.saliency_image.image = over[0] if held[0] else np.zeros_like(img)
            if view.has_prediction:
                P = view.prediction[i]
                cur["prediction"].position, cur["prediction"].wxyz = P[:3, 3], fr.rotation_wxyz(P)
                cur["error"].points = np.stack([T[:3, 3], P[:3, 3]])[None].astype(np.float32)
            if self.compare is not None and "compare" in cur:
                C = self.compare.prediction[i]
                cur["compare"].position, cur["compare"].wxyz = C[:3, 3], fr.rotation_wxyz(C)
            self._update_info()

    def _update_info(self) -> None:
        view = self.view
        if view is None:
            return
        i = self.frame
        lines = [f"**{view.model or 'ground truth'}** on **{view.label}**, frame {i} of {len(view)} "
                 f"(id {int(view.frame_ids[i])})"]
        if view.has_prediction:
            lines.append(f"- position error **{view.t_error_m[i]:.2f} m**, rotation error "
                         f"**{view.r_error_deg[i]:.1f}°** (median {np.median(view.t_error_m):.2f} m)")
        if self.compare is not None:
            c = self.compare
            lines.append(f"- second run ({c.model}): {c.t_error_m[i]:.2f} m, {c.r_error_deg[i]:.1f}° "
                         f"(median {np.median(c.t_error_m):.2f} m)")
        for name, values in view.attention.items():
            lines.append(f"- attention {name}: {values[i]:.3g}")
        self.info.content = "\n".join(lines)

    def stop(self) -> None:
        self.server.stop()
