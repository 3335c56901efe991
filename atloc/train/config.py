"""Typed, nested training configuration; the ``atloc train`` flags are generated from it.

Defaults are the paper's hyperparameters for real datasets (DESIGN §5): Adam,
lr 5e-5, weight decay 5e-4, batch 64, dropout 0.5, no schedule, 256x256 crops.
The demo sets its own values (``atloc.demo``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Literal, Optional

from atloc.errors import AtLocError
from atloc.fileio import write_json_atomic


@dataclass
class DataConfig:
    dataset: Optional[Literal["7scenes", "robotcar"]] = field(
        default=None, metadata={"help": "dataset format; none: the embedded street scene (generated if absent)"})
    root: Optional[Path] = field(default=None, metadata={"help": "dataset root folder"})
    scene: Optional[str] = field(default=None, metadata={"help": "scene folder under the root (loop, chess, ...)"})
    val_seqs: Optional[list[str]] = field(
        default=None, metadata={"help": "validation sequences or aliases (default: the test split)"})
    resize: int = field(default=256, metadata={"help": "short side of the stored images, pixels"})
    crop_size: int = field(default=256, metadata={"help": "side of the square training/test crop"})
    random_crop: bool = field(default=True, metadata={
        "help": "random crops in training (the paper); --no-random-crop: the centre crop, as at test time"})
    jitter: Optional[bool] = field(default=None, metadata={
        "help": "colour jitter in training (default: on for RobotCar, off for 7-Scenes)"})
    # the RobotCar recipe of the original release: ColorJitter(0.7, 0.7, 0.7, 0.5)
    jitter_brightness: float = field(default=0.7, metadata={"help": "colour jitter: brightness factor range 1 +- x"})
    jitter_contrast: float = field(default=0.7, metadata={"help": "colour jitter: contrast factor range 1 +- x"})
    jitter_saturation: float = field(default=0.7, metadata={"help": "colour jitter: saturation factor range 1 +- x"})
    jitter_hue: float = field(default=0.5, metadata={"help": "colour jitter: hue shift range +- x (of a full turn)"})
    workers: int = field(default=1, metadata={"help": "DataLoader worker processes"})
    cache_dir: Optional[Path] = field(default=None, metadata={"help": "image store folder (default ~/.cache/atloc)"})


@dataclass
class OptimConfig:
    epochs: int = field(default=100, metadata={"help": "training epochs"})
    batch_size: int = field(default=64, metadata={"help": "images (AtLoc+: tuples) per batch, over all processes"})
    lr: float = field(default=5e-5, metadata={"help": "Adam learning rate"})
    weight_decay: float = field(default=5e-4, metadata={"help": "weight decay of the network (not the loss weights)"})
    schedule: Literal["none", "cosine"] = field(
        default="none", metadata={"help": "learning-rate schedule: none (the paper) or cosine decay to 0"})
    warmup_epochs: float = field(default=0.0, metadata={"help": "linear learning-rate warm-up, epochs"})


@dataclass
class TrainConfig:
    out: Path = field(default=Path("runs/atloc"), metadata={"help": "run directory"})
    model: Literal["atloc", "atloc-basic", "atloc-lstm", "atloc-plus"] = field(
        default="atloc", metadata={"help": "network"})
    pretrained: Literal["auto", "on", "off"] = field(
        default="auto", metadata={"help": "ImageNet encoder weights from the torch hub cache"})
    precision: Literal["auto", "bf16", "fp32"] = field(
        default="auto", metadata={"help": "auto: bf16 where the CPU/GPU runs it fast"})
    seed: int = field(default=0, metadata={"help": "seed of every random number generator"})
    dropout: float = field(default=0.5, metadata={"help": "dropout on the attended feature"})
    beta: float = field(default=0.0, metadata={"help": "initial translation loss weight"})
    gamma: float = field(default=-3.0, metadata={"help": "initial rotation loss weight"})
    relative: Literal["difference", "pose"] = field(
        default="difference", metadata={"help": "AtLoc+ relative term: the paper's difference or a true relative pose"})
    val_every: int = field(default=1, metadata={"help": "validate every N epochs (and at the last)"})
    max_minutes: Optional[float] = field(
        default=None, metadata={"help": "stop after the epoch that passes this wall time"})
    resume: bool = field(default=False, metadata={"help": "continue the run in --out from checkpoints/last.pt"})
    progress: bool = field(default=True, metadata={"help": "progress bars"})
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)

    def to_dict(self) -> dict:
        return _jsonable(asdict(self))

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        return _from_dict(cls, d)

    def save(self, path: Path) -> None:
        write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: Path) -> "TrainConfig":
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except FileNotFoundError:
            raise AtLocError(f"{path}: no such run configuration (is this a run directory?)") from None
        except (ValueError, TypeError, KeyError) as exc:
            raise AtLocError(f"{path}: not a valid run configuration ({exc})") from None


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _from_dict(cls, d: dict):
    known = {f.name: f for f in fields(cls)}
    unknown = set(d) - set(known)
    if unknown:
        raise KeyError(f"unknown keys {sorted(unknown)}")
    kwargs = {}
    defaults = cls()
    for name, value in d.items():
        default = getattr(defaults, name)
        if is_dataclass(default):
            kwargs[name] = _from_dict(type(default), value)
        elif value is not None and ("Path" in str(known[name].type)):
            kwargs[name] = Path(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)
