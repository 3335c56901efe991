"""The files of a run directory, and the normalisation statistics a run was trained with.

A run directory holds everything about one trained model (docs/design.md §5)::

    config.json            the TrainConfig it was trained with (atloc.runs.config)
    stats.json             translation and image normalisation, training mean position
    checkpoints/last.pt    after every epoch, everything resuming needs
    checkpoints/best.pt    by validation median position error, what inference needs
    metrics.jsonl          one line per epoch
    metrics.json           from ``atloc eval``: per sequence and overall
    predictions/<seq>.csv  from ``atloc eval``: per frame
    trajectory_<seq>.png   from ``atloc eval``
    .lock                  held by the trainer writing the run (``atloc.runs.lock``)

File names of a sequence with an alias carry both (``LOOP1_2014-06-23-15-41-25``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from atloc.data.stats import PoseStats
from atloc.errors import AtLocError, first_line
from atloc.fileio import file_digest, write_json_atomic, write_text_atomic

if TYPE_CHECKING:  # the image statistics' module imports torch; the CLI's parsers read this module without it
    from atloc.data.transforms import ImageStats


class RunDir:
    """Paths inside a run directory."""

    def __init__(self, path: Path):
        self.path = Path(path)

    config = property(lambda self: self.path / "config.json")
    stats = property(lambda self: self.path / "stats.json")
    checkpoints = property(lambda self: self.path / "checkpoints")
    last = property(lambda self: self.path / "checkpoints" / "last.pt")
    best = property(lambda self: self.path / "checkpoints" / "best.pt")
    metrics_log = property(lambda self: self.path / "metrics.jsonl")
    metrics = property(lambda self: self.path / "metrics.json")
    predictions = property(lambda self: self.path / "predictions")

    def trajectory_plot(self, stem: str) -> Path:
        """``stem``: the sequence's file stem (``atloc.data.aliases.sequence_stem``)."""
        return self.path / f"trajectory_{stem}.png"

    def predictions_csv(self, stem: str) -> Path:
        return self.predictions / f"{stem}.csv"

    def checkpoint(self, which: str) -> Path:
        """``best``, ``last`` or a path."""
        if which in ("best", "last"):
            return getattr(self, which)
        return Path(which)

    def ensure_writable(self) -> None:
        """Create the folder, or fail with one line before any work starts."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            probe = self.path / f".write-test-{os.getpid()}"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise AtLocError(f"{self.path}: run directory is not writable ({exc.strerror})") from None

    def read_eval_metrics(self) -> dict | None:
        """``metrics.json`` (what ``atloc eval`` wrote), or None before any evaluation; AtLocError naming a
        damaged file."""
        if not self.metrics.is_file():
            return None
        try:
            data = json.loads(self.metrics.read_text())
        except ValueError as exc:
            raise AtLocError(f"{self.metrics}: not JSON ({first_line(exc)}); write it again with "
                             f"`atloc eval {self.path}`") from None
        if not isinstance(data, dict) or not isinstance(data.get("sequences", {}), dict):
            raise AtLocError(f"{self.metrics}: not the metrics `atloc eval` writes; write it again with "
                             f"`atloc eval {self.path}`")
        return data

    def predictions_not_in_metrics(self, metrics: dict | None = None) -> list[Path]:
        """Predictions CSVs that differ from the ones ``metrics.json`` was computed with (an ``atloc eval``
        killed after writing some of its CSVs, or another eval since): their numbers are not in the table.

        ``metrics``: ``read_eval_metrics()`` when the caller has it already (else it is read here; a damaged
        metrics.json describes no CSV).
        """
        if metrics is None:
            try:
                metrics = self.read_eval_metrics()
            except AtLocError:
                metrics = None
        data = metrics or {}
        out = []
        for seq in data.get("sequences", {}).values():
            name, digest = seq.get("predictions_file"), seq.get("predictions_digest")
            path = self.predictions / name if name else None
            if path is not None and digest and (not path.is_file() or file_digest(path) != digest):
                out.append(path)
        return out

    def read_metrics_log(self) -> list[dict]:
        """The rows of metrics.jsonl; a last line cut short by a killed writer is left out."""
        return self._metrics_rows(self.metrics_log.read_text() if self.metrics_log.is_file() else "")

    def _metrics_rows(self, text: str) -> list[dict]:
        lines = [line for line in text.splitlines() if line.strip()]
        rows = []
        for i, line in enumerate(lines):
            try:
                rows.append(json.loads(line))
            except ValueError:
                if i == len(lines) - 1:
                    break
                raise AtLocError(f"{self.metrics_log}: line {i + 1} is not JSON") from None
        return rows

    def keep_metrics_through(self, epoch: int, last_row: dict | None = None) -> None:
        """Make metrics.jsonl hold exactly the rows of epochs 1..``epoch``, what a resume from the checkpoint of
        ``epoch`` continues from (rewritten atomically, only when it differs).

        A trainer killed after writing last.pt but before logging its row leaves that row out (``last_row``,
        which last.pt holds, puts it back); one killed while logging leaves a torn last line (dropped).
        """
        current = self.metrics_log.read_text() if self.metrics_log.is_file() else ""
        kept = [r for r in self._metrics_rows(current) if r.get("epoch", 0) <= epoch]
        if last_row is not None and last_row.get("epoch") == epoch and (not kept or kept[-1].get("epoch") != epoch):
            kept.append(last_row)
        text = "".join(json.dumps(r) + "\n" for r in kept)
        if text != current:
            write_text_atomic(self.metrics_log, text)

    def append_metrics(self, row: dict) -> None:
        with self.metrics_log.open("a") as fh:
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


@dataclass
class RunStats:
    """Normalisation a run was trained with; reused unchanged at test time."""

    kind: str
    pose: PoseStats
    image: ImageStats
    train_mean_m: np.ndarray  # (3,) mean training position, metres: the "always predict the mean" baseline

    def to_dict(self) -> dict:
        return {"kind": self.kind, "pose": self.pose.to_dict(), "image": self.image.to_dict(),
                "train_mean_m": np.asarray(self.train_mean_m, dtype=float).tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "RunStats":
        from atloc.data.transforms import ImageStats

        return cls(d["kind"], PoseStats.from_dict(d["pose"]), ImageStats.from_dict(d["image"]),
                   np.asarray(d["train_mean_m"], dtype=np.float64))

    def save(self, path: Path) -> None:
        write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: Path) -> "RunStats":
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except FileNotFoundError:
            raise AtLocError(f"{path}: no normalisation statistics (is this a run directory?)") from None
        except (ValueError, KeyError, TypeError, AtLocError) as exc:
            raise AtLocError(f"{path}: not a valid statistics file ({exc})") from None
